"""The online estimator one sample at a time (usecases.online.step: OnlineStep, RowFilter),
as a controller runs it, against the driver's rows built over the whole recording and the
driver itself, on short simulated recordings (two trajectories each, so the filter's
restarts count)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from torch_payload.datasets import read_dataset
from torch_payload.description.paths import urdf_text
from torch_payload.rigid_body.recursive import (
    RecursiveEstimator,
    effort_estimator,
    wrench_estimator,
)
from torch_payload.signal import causal_lowpass
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.online import calibrate, causal_preprocess, run_online
from torch_payload.usecases.online.calibration import (
    _effort_stream_rows,
    _fast_chain,
    _fast_kinematics,
    _friction_rows,
    _wrench_stream_rows,
)
from torch_payload.usecases.online.step import OnlineStep, RowFilter, as_lists

BOX = "box:mass=1.0,size=0.1x0.1x0.1"


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("step")
    out = {}
    for name, payload, seed in (("cal", "none", 43), ("box", BOX, 45)):
        out[name] = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=2, seed=seed,
                                          payload=payload, noise="realistic",
                                          excitation_duration=4.0), out[name],
                         progress=False)
    return out


def test_row_filter_is_the_causal_filter_from_zero() -> None:
    x = np.cumsum(np.random.default_rng(0).normal(size=(400, 7)), 0)
    f = RowFilter(7, 125.0, 10.0)
    out = []
    for v in x:
        f.input[:] = v
        out.append(f.step().copy())
    np.testing.assert_allclose(np.array(out), causal_lowpass(x, 125.0, 10.0, start="zero"),
                               rtol=0, atol=1e-10)
    f.reset()
    f.input[:] = x[0]
    np.testing.assert_allclose(f.step(), causal_lowpass(x[:1], 125.0, 10.0, start="zero")[0],
                               rtol=0, atol=1e-14)
    odd = RowFilter(2, 125.0, 10.0, order=3)  # a first-order section too
    y = []
    for v in x[:100, :2]:
        odd.input[:] = v
        y.append(odd.step().copy())
    np.testing.assert_allclose(np.array(y), causal_lowpass(x[:100, :2], 125.0, 10.0, order=3,
                                                           start="zero"), rtol=0, atol=1e-10)


@pytest.mark.parametrize("source", ["wrench", "effort"])
@pytest.mark.parametrize("filtering", ["regressor", "signals", None])
def test_step_rows_are_the_driver_rows(rec: dict[str, Path], source: str,
                                       filtering: str | None) -> None:
    text = urdf_text(None)
    cutoff = None if filtering is None else 10.0
    sig = causal_preprocess(read_dataset(rec["box"]), cutoff_hz=cutoff,
                            filtering=filtering or "regressor")
    phi = np.linspace(0.1, 1.0, 10)
    if source == "wrench":
        fast = _fast_kinematics(text, "base", "ft_frame")
        import torch

        A, y = _wrench_stream_rows(fast, sig, torch.from_numpy(phi))
        est = wrench_estimator(noise_std=[0.2] * 3 + [0.01] * 3)
        kw = {"phi_gripper": phi.tolist()}
    else:
        from torch_payload.usecases.identify import _robot_dynamics

        fast = _fast_chain(text, "base", "ft_frame")
        Yp, y, moving = _effort_stream_rows(fast, sig)
        A = np.concatenate((Yp, _friction_rows(_robot_dynamics(text, "base", "ft_frame"), sig,
                                               moving, 0.01)), -1)
        est = effort_estimator(noise_std=[0.3] * 6, friction_mean=[0.0] * 12,
                               friction_std=[1.0] * 12)
        kw = {"coulomb_velocity": 0.01}
    step = OnlineStep(est, fast, source=source, rate_hz=sig.rate_hz,
                      cutoff_hz=sig.pending_cutoff_hz, **kw)
    meas = as_lists(getattr(sig, source))
    q, qd, qdd = (as_lists(getattr(sig, k)) for k in ("q", "qd", "qdd"))
    tid = sig.trajectory_id
    assert len(np.unique(tid)) == 2
    for i in range(len(tid)):
        if i == 0 or tid[i] != tid[i - 1]:
            step.start()
        step(q[i], qd[i], qdd[i], meas[i])
        np.testing.assert_allclose(step.A, A[i], rtol=0, atol=1e-10, err_msg=str(i))
        np.testing.assert_allclose(step.y, y[i], rtol=0, atol=1e-10, err_msg=str(i))
    assert np.abs(A).max() > 1.0


@pytest.mark.parametrize("source", ["wrench", "effort"])
def test_driver_per_sample_is_the_driver(rec: dict[str, Path], source: str) -> None:
    cal = calibrate(rec["cal"], effort=source == "effort")
    data = [rec["box"], rec["cal"]]  # a release between recordings
    a = run_online(data, calibration=cal, source=source)
    b = run_online(data, calibration=cal, source=source, per_sample=True)
    assert (a.timed, b.timed) == ("update", "step")
    assert b.to_dict()["timed"] == "step"
    assert a.alarms == b.alarms and a.alarms
    np.testing.assert_allclose(b.estimate[-1], a.estimate[-1], rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.std[-1], a.std[-1], rtol=0, atol=1e-10)
    # on the way, where the estimate is still poorly determined (the first samples, right
    # after an alarm's boost), rounding in the rows is amplified by the conditioning:
    # rows changed by 1e-15 relative move it by ~1e-10 of its std
    scale = np.abs(a.estimate) + a.std
    assert (np.abs(b.estimate - a.estimate) / scale).max() < 1e-8
    # what each run timed is said by ``timed`` (above); comparing the two runs' clocks
    # (the step's minimum above the update's) failed once on a fresh clone, 22.5 against
    # 25.9 us: a wall-clock comparison, which no test may make
    assert np.isfinite(b.update_us).all() and bool((b.update_us > 0).all())


def test_step_refuses_what_does_not_fit(rec: dict[str, Path]) -> None:
    fast = _fast_kinematics(urdf_text(None), "base", "ft_frame")
    est = wrench_estimator(noise_std=[0.2] * 3 + [0.01] * 3)
    with pytest.raises(ValueError, match="source"):
        OnlineStep(est, fast, source="ft", rate_hz=125.0)
    with pytest.raises(ValueError, match="phi_gripper"):
        OnlineStep(est, fast, source="wrench", rate_hz=125.0, phi_gripper=[1.0])
    with pytest.raises(ValueError, match="effort route"):
        OnlineStep(est, fast, source="effort", rate_hz=125.0)
    with pytest.raises(ValueError, match="cutoff_hz"):
        OnlineStep(est, fast, source="wrench", rate_hz=125.0, cutoff_hz=100.0)


@pytest.mark.parametrize("source", ["wrench", "effort"])
def test_native_backend_is_the_python_kernel(rec: dict[str, Path], source: str) -> None:
    """The machine-code kernel (kinematics.native) gives the Python kernel's rows, and the
    estimator fed by either the same estimates, sample by sample (the same IEEE operations
    in the same order: equal to the last bit on this machine; 1e-12 allowed for another
    compiler's libm)."""
    text = urdf_text(None)
    sig = causal_preprocess(read_dataset(rec["box"]))
    if source == "wrench":
        fast = _fast_kinematics(text, "base", "ft_frame")
        kw: dict[str, Any] = {"phi_gripper": np.linspace(0.1, 1.0, 10).tolist()}

        def est() -> RecursiveEstimator:
            return wrench_estimator(noise_std=[0.2] * 3 + [0.01] * 3)
    else:
        fast = _fast_chain(text, "base", "ft_frame")
        kw = {"coulomb_velocity": 0.01}

        def est() -> RecursiveEstimator:
            return effort_estimator(noise_std=[0.3] * 6, friction_mean=[0.0] * 12,
                                    friction_std=[1.0] * 12)
    steps = [OnlineStep(est(), fast, source=source, rate_hz=sig.rate_hz,
                        cutoff_hz=sig.pending_cutoff_hz, native=nat, **kw)
             for nat in (True, False)]
    if steps[0].backend != "c":
        pytest.skip("no C compiler here: the native kernel is not available")
    assert steps[1].backend == "python"
    meas = as_lists(getattr(sig, source))
    q, qd, qdd = (as_lists(getattr(sig, k)) for k in ("q", "qd", "qdd"))
    tid = sig.trajectory_id
    for i in range(len(tid)):
        for s in steps:
            if i == 0 or tid[i] != tid[i - 1]:
                s.start()
            s(q[i], qd[i], qdd[i], meas[i])
        np.testing.assert_allclose(steps[0].Ay, steps[1].Ay, rtol=0, atol=1e-12,
                                   err_msg=str(i))
    np.testing.assert_allclose(steps[0].estimator.estimate_numpy,
                               steps[1].estimator.estimate_numpy, rtol=0, atol=1e-12)
    assert np.abs(steps[0].A).max() > 1.0
