"""Online identification over simulated recordings: equal to the batch answer on noise-free
data, causal, and a payload swap while the robot moves is noticed and followed.

Recordings: 8 s ``excitation`` motions (seeded), noise-free for the comparisons with the
batch solvers, ``realistic`` for the swap (the F/T offsets are then unknowns as well).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from torch_payload.datasets import Dataset, read_dataset, write_dataset
from torch_payload.kinematics import SensorKinematics
from torch_payload.rigid_body import InertialParameters, regressor, solve_ols, with_offsets
from torch_payload.signal import (
    DEFAULT_CUTOFF_HZ,
    StreamingLowpass,
    causal_lowpass,
    filter_variance_inflation,
    start_up_time,
)
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.sim.robot import default_urdf_path
from torch_payload.usecases.identify import identify_payload
from torch_payload.usecases.online import (
    MIN_WRENCH_NOISE_STD,
    Calibration,
    calibrate,
    causal_preprocess,
    run_online,
    swap_payload,
    time_to_stay_within,
)

BOX = "box:mass=1.0,size=0.1x0.1x0.1"
CYL = "cylinder:mass=2.0,radius=0.05,length=0.2,offset=0.02,-0.01,0.03"


def _record(root: Path, name: str, payload: str, noise: str, seed: int, duration: float
            ) -> Path:
    out = root / f"{name}.parquet"
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=seed,
                                      payload=payload, noise=noise,
                                      excitation_duration=duration), out, progress=False)
    return out


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("online")
    return {
        "cal": _record(root, "cal", "none", "none", 41, 8.0),
        "box": _record(root, "box", BOX, "none", 42, 8.0),
        # the swap: same seed and motion for both, so the motion continues across it (with
        # seed 45 the planner picks the same motion for both payloads' sizes; with 44 not)
        "cal_r": _record(root, "cal_r", "none", "realistic", 43, 8.0),
        "a_r": _record(root, "a_r", BOX, "realistic", 45, 12.0),
        "b_r": _record(root, "b_r", CYL, "realistic", 45, 12.0),
        "b_44": _record(root, "b_44", CYL, "realistic", 44, 12.0),
    }


def test_streaming_filter_is_the_vectorised_causal_filter() -> None:
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(size=(300, 4)), 0)
    batch = causal_lowpass(x, 125.0, 10.0)
    f = StreamingLowpass(4, 125.0, 10.0)
    stream = np.stack([f(v) for v in x])
    # the same recursion in another order of operations: rounding only
    np.testing.assert_allclose(stream, batch, rtol=0, atol=1e-10)
    # causal: changing the future does not change the past
    y = x.copy()
    y[200:] += 100.0
    np.testing.assert_array_equal(causal_lowpass(y, 125.0, 10.0)[:200], batch[:200])
    # started at rest: a constant passes unchanged from the first sample
    np.testing.assert_allclose(causal_lowpass(np.full((50, 2), 3.0), 125.0), 3.0, atol=1e-12)


def test_recursive_estimate_is_the_batch_estimate_on_noise_free_data(rec: dict[str, Path]
                                                                     ) -> None:
    """Same rows, same weights, no forgetting, a prior 1e4 times wider than the units:
    the recursive estimate after the last sample is the batch weighted least squares."""
    ds = read_dataset(rec["box"])
    phi_g = InertialParameters(torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64))
    sigma = [0.1, 0.1, 0.1, 0.005, 0.005, 0.005]
    run = run_online(ds, phi_gripper=phi_g, memory_s=math.inf, detect=False, cutoff_hz=None,
                     noise_std=sigma, prior_std=[1e4] * 16)
    sig = causal_preprocess(ds, cutoff_hz=None)
    kin = SensorKinematics(default_urdf_path().read_text())
    s = kin(*(torch.from_numpy(v) for v in (sig.q, sig.qd, sig.qdd)))
    Y = regressor(s.w, s.al, s.a, s.g)
    y = torch.from_numpy(sig.wrench) - Y @ phi_g.phi
    batch = solve_ols(with_offsets(Y), y, weights=1 / torch.tensor(sigma) ** 2)
    torch.testing.assert_close(torch.from_numpy(run.estimate[-1]), batch.estimate,
                               rtol=1e-8, atol=1e-10)
    # and both are the truth to the simulation's accuracy (identification targets)
    err = run.convergence[0]
    assert err["final_mass_error_pct"] < 0.1 and err["final_com_error_mm"] < 0.5


def test_parallel_filtering_keeps_the_equation_on_noise_free_data(rec: dict[str, Path]
                                                                   ) -> None:
    """Causal parallel filtering (the default) at 10 Hz on noise-free data: the rows and the
    wrench pass through one linear filter, so the estimate is the truth up to the central
    difference's error in qdd (the recorded qdd here is MuJoCo's exact one; online it is
    differentiated from qd, as a robot has it). The filtered-signals way is several times
    further off (0.017 % / 0.05 mm measured), from the filter meeting the nonlinearity."""
    ds = read_dataset(rec["box"])
    phi_g = InertialParameters(torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64))
    kw = dict(phi_gripper=phi_g, memory_s=math.inf, detect=False,
              noise_std=[0.1, 0.1, 0.1, 0.005, 0.005, 0.005], prior_std=[1e4] * 16)
    par = run_online(ds, **kw).convergence[0]  # type: ignore[arg-type]
    sig = run_online(ds, filtering="signals", **kw).convergence[0]  # type: ignore[arg-type]
    assert par["final_mass_error_pct"] < 0.01 and par["final_com_error_mm"] < 0.02, par
    assert par["final_com_error_mm"] < sig["final_com_error_mm"] / 2, (par, sig)


def test_recursive_estimate_with_parallel_filtering_is_the_batch_estimate_of_its_rows(
        rec: dict[str, Path]) -> None:
    """The default preprocessing (causal parallel filtering at 10 Hz): after the last sample,
    with no forgetting and a weak prior, the recursion equals batch weighted least squares
    of the same filtered rows (built here from the signals with the library's regressor and
    filtered by a plain scipy filter started from zero, the first row zero)."""
    from scipy import signal as sps

    ds = read_dataset(rec["box"])
    phi_g = InertialParameters(torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64))
    sigma = [0.1, 0.1, 0.1, 0.005, 0.005, 0.005]
    run = run_online(ds, phi_gripper=phi_g, memory_s=math.inf, detect=False, noise_std=sigma,
                     prior_std=[1e4] * 16)
    sig = causal_preprocess(ds)
    kin = SensorKinematics(default_urdf_path().read_text())
    s = kin(*(torch.from_numpy(v) for v in (sig.q, sig.qd, sig.qdd)))
    Y = regressor(s.w, s.al, s.a, s.g)
    A = with_offsets(Y).numpy()
    y = (torch.from_numpy(sig.wrench) - Y @ phi_g.phi).numpy()
    sos = sps.butter(4, DEFAULT_CUTOFF_HZ, fs=ds.metadata.sample_rate_hz, output="sos")
    A[0], y[0] = 0.0, 0.0
    Af, yf = sps.sosfilt(sos, A, axis=0), sps.sosfilt(sos, y, axis=0)
    batch = solve_ols(torch.from_numpy(Af), torch.from_numpy(yf),
                      weights=1 / torch.tensor(sigma) ** 2)
    torch.testing.assert_close(torch.from_numpy(run.estimate[-1]), batch.estimate,
                               rtol=1e-7, atol=1e-9)


def test_row_filter_is_the_streaming_filter_from_zero(rec: dict[str, Path]) -> None:
    """What OnlineSignals.filter_rows does to the stream's rows (vectorised) is what a
    StreamingLowpass started from zero does sample by sample, the first row counted zero."""
    sig = causal_preprocess(read_dataset(rec["box"]))
    assert sig.pending_cutoff_hz == DEFAULT_CUTOFF_HZ
    x = np.concatenate((sig.effort, sig.wrench), 1)[:300]
    sig_short = type(sig)(**{**sig.__dict__, **{k: getattr(sig, k)[:300] for k in (
        "t", "q", "qd", "qdd", "effort", "wrench", "trajectory_id", "index")}})
    f = StreamingLowpass(12, sig.rate_hz, start="zero")
    loop = np.stack([f(np.zeros(12) if i == 0 else x[i]) for i in range(len(x))])
    np.testing.assert_allclose(sig_short.filter_rows(x), loop, rtol=1e-12, atol=1e-12)
    assert np.abs(loop[-1]).max() > 1.0  # not all zeros
    # two trajectories: the filter restarts from zero at the second, its first row dropped
    tids = np.where(np.arange(300) < 170, 3, 5)
    two = replace(sig_short, trajectory_id=tids)
    parts = []
    for sel in (slice(0, 170), slice(170, 300)):
        f = StreamingLowpass(12, sig.rate_hz, start="zero")
        xs = x[sel]
        parts.append(np.stack([f(np.zeros(12) if i == 0 else xs[i]) for i in range(len(xs))]))
    np.testing.assert_allclose(two.filter_rows(x), np.concatenate(parts), rtol=1e-12,
                               atol=1e-12)
    assert not np.allclose(two.filter_rows(x)[170:], loop[170:])


def test_effort_calibration_finds_the_simulated_friction(rec: dict[str, Path]) -> None:
    """Parallel filtering of the calibration's rows: the joints' Coulomb friction comes out
    as MuJoCo's frictionloss of the compiled model (the oracle), the viscous term as no
    correction to the URDF's damping. Filtering the signals first gives 5.4 N m for 6."""
    from torch_payload.sim.model import build_model
    from torch_payload.sim.robot import RobotDescription

    cal = calibrate(rec["cal"])
    assert cal.friction is not None and cal.filtering == "regressor"
    fr = np.asarray(cal.friction)
    truth = build_model(RobotDescription.load()).model.dof_frictionloss
    np.testing.assert_allclose(fr[1::2], truth, rtol=5e-3)
    assert np.abs(fr[0::2]).max() < 0.05  # [N m s/rad], against a URDF damping of 1.2-6
    # MuJoCo's frictionloss is a soft constraint: a smoothed Coulomb term fits it better
    assert cal.coulomb_velocity > 0.0


def test_online_with_a_calibration_agrees_with_identify_payload(rec: dict[str, Path]) -> None:
    """End to end (default preprocessing: causal here, zero-phase there; batch-calibrated
    gripper), noise-free: the two answers agree to a small fraction of the targets, and
    the detector raises no alarm. Without sensor noise the calibration sees its model
    error alone (2e-3 N); the floor of the noise std (online.MIN_WRENCH_NOISE_STD) keeps
    the differentiated qdd's short errors at friction reversals (~0.1 N) from looking like
    a payload change (3 false alarms in these 8 s without it)."""
    cal = calibrate(rec["cal"])
    assert cal.wrench_noise_std == MIN_WRENCH_NOISE_STD  # noise-free: at the floor
    run = run_online(rec["box"], calibration=cal)
    batch = identify_payload(rec["box"], calibration=rec["cal"])
    assert run.body == "payload" and batch.body == "payload"
    m_on, m_b = float(run.final.mass), float(batch.parameters.mass)
    assert abs(m_on - m_b) / m_b < 1e-3
    assert float(torch.linalg.vector_norm(run.final.com - batch.parameters.com)) < 1e-4
    seg = run.convergence[0]
    assert seg["mass_2pct_s"] is not None and seg["mass_2pct_s"] < 3.0
    assert run.alarms == [] and run.false_alarms == 0
    assert run.update_us.shape == run.t.shape


def test_the_estimate_at_a_sample_uses_no_later_sample(rec: dict[str, Path]) -> None:
    ds = read_dataset(rec["box"])
    frame = ds.frame.copy()
    cols = [c for c in frame.columns if c not in ("trajectory_id", "t")]
    frame.loc[600:, cols] += 1.0  # corrupt the future
    other = Dataset(frame, ds.metadata)
    g = InertialParameters(torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64))
    a = run_online(ds, phi_gripper=g, detect=False)
    b = run_online(other, phi_gripper=g, detect=False)
    # sample n of the stream is row n + 1 (one sample of differentiation delay), so the
    # estimates up to stream index 598 saw rows <= 599 only
    np.testing.assert_array_equal(a.estimate[:599], b.estimate[:599])
    assert not np.array_equal(a.estimate[599:], b.estimate[599:])


@pytest.fixture(scope="module")
def swap_run(rec: dict[str, Path]) -> tuple[Dataset, object]:
    ds = swap_payload(rec["a_r"], rec["b_r"], 6.0)
    return ds, run_online(ds, calibration=rec["cal_r"])


def test_a_payload_swap_while_moving_is_detected_and_followed(swap_run: tuple[Dataset, object]
                                                              ) -> None:
    ds, run = swap_run
    assert ds.metadata.extra["payload_swap"]["payload"] == CYL
    assert len(run.truth) == 2 and run.swaps == [pytest.approx(run.truth[1][0])]
    (det,) = run.detections
    assert det["delay_s"] is not None and 0 <= det["delay_s"] < 0.2, det
    assert run.false_alarms == 0
    before, after = run.convergence
    for seg in (before, after):
        assert seg["mass_2pct_s"] is not None and seg["mass_2pct_s"] < 3.0, seg
        assert seg["final_mass_error_pct"] < 1.0 and seg["final_com_error_mm"] < 2.0, seg
    assert after["truth"]["mass_kg"] == pytest.approx(2.0)
    assert abs(float(run.final.mass) - 2.0) < 0.02


@pytest.mark.parametrize("source", ["wrench", "effort"])
def test_no_false_alarm_while_holding_one_body(rec: dict[str, Path], source: str) -> None:
    """``realistic`` noise, one body held for 12 s (the 2 kg cylinder, whose model error in
    the differentiated acceleration is larger than the gripper's): no alarm."""
    run = run_online(rec["b_r"], calibration=rec["cal_r"], source=source)
    assert run.alarms == [], run.alarms
    assert run.convergence[0]["final_mass_error_pct"] < 1.0


def test_back_to_back_recordings_are_a_swap(rec: dict[str, Path]) -> None:
    run = run_online([rec["a_r"], rec["b_r"]], calibration=rec["cal_r"], method="rtls")
    assert len(run.swaps) == 1 and len(run.truth) == 2
    assert run.detections[0]["delay_s"] is not None
    assert run.convergence[1]["final_mass_error_pct"] < 1.0
    # the stream's time runs on across the recordings
    assert np.all(np.diff(run.t) > 0)


def test_a_new_recording_reopens_the_offsets_at_its_alarm(rec: dict[str, Path]) -> None:
    """Two recordings of other seeds back to back: another payload *and* other F/T offsets
    (the simulator draws them per recording, as a re-zeroed sensor). The alarm at the
    change reopens the offsets too, so they are learnt anew instead of absorbing part of
    the change: the centre of mass ends 0.03 mm off (0.70 mm when only the body reopens)."""
    run = run_online([rec["a_r"], rec["b_44"]], calibration=rec["cal_r"])
    assert len(run.detections) == 1 and run.detections[0]["delay_s"] is not None
    after = run.convergence[1]
    assert after["final_com_error_mm"] < 0.2 and after["final_mass_error_pct"] < 0.2, after


def test_std_follows_the_residuals_when_the_weights_are_too_small(rec: dict[str, Path]
                                                                  ) -> None:
    """Weights that claim 100 times less noise than there is: the reported std is scaled
    by the residuals' reduced chi-square, so the final error stays within a few of it (it
    would be ~100 std off otherwise); weights 10 times too large are not scaled down. The
    gripper is given (the truth), so that no calibration covariance hides the recursion's."""
    md = read_dataset(rec["b_r"]).metadata
    truth, phi_g = md.phi_payload, md.phi_gripper
    assert truth is not None and phi_g is not None
    gripper = InertialParameters(torch.tensor(phi_g, dtype=torch.float64))
    zs = []
    for factor in (0.01, 10.0):
        noise = [0.05 * factor] * 3 + [0.0025 * factor] * 3
        run = run_online(rec["b_r"], phi_gripper=gripper, noise_std=noise)
        zs.append(np.abs((run.estimate[-1, :4] - np.asarray(truth[:4])) / run.std[-1, :4]))
    assert zs[0].max() < 4.0, zs[0]
    assert zs[1].max() < zs[0].max(), zs  # conservative, not rescaled to fit


def test_effort_route(rec: dict[str, Path]) -> None:
    """Efforts only, noise-free: within the batch effort route's targets (mass 3 %, com
    10 mm) by far, and the mass within 2 % in under the 2 s the issue asks of the online
    estimate (0.26 s measured; 3.4 s with the signals filtered first)."""
    run = run_online(rec["box"], calibration=rec["cal"], source="effort")
    seg = run.convergence[0]
    assert seg["final_mass_error_pct"] < 0.3 and seg["final_com_error_mm"] < 1.0, seg
    assert seg["mass_2pct_s"] is not None and seg["mass_2pct_s"] < 2.0, seg
    assert run.names[10:] == tuple(n for j in ("shoulder_pan_joint", "shoulder_lift_joint",
                                               "elbow_joint", "wrist_1_joint",
                                               "wrist_2_joint", "wrist_3_joint")
                                   for n in (f"viscous_{j}", f"coulomb_{j}"))


def test_errors_name_the_problem(rec: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--calibration: the effort source needs"):
        run_online(rec["box"], source="effort")
    with pytest.raises(ValueError, match="--source"):
        run_online(rec["box"], source="vision")
    other = tmp_path / "other.urdf"
    other.write_text(default_urdf_path().read_text() + "\n<!-- edited -->")
    with pytest.raises(ValueError, match="another robot description"):
        run_online(rec["box"], robot=other)
    with pytest.raises(ValueError, match="t_swap"):
        swap_payload(rec["a_r"], rec["b_r"], 100.0)
    with pytest.raises(ValueError, match="follow different motions"):
        swap_payload(rec["a_r"], rec["b_44"], 6.0)


def test_weighted_fit_is_weighted_least_squares() -> None:
    """calibrate()'s two-pass fit against a plain weighted least squares with the variances
    it reports, on rows of two kinds with 10x different noise (only counted rows count)."""
    from torch_payload.usecases.online.calibration import _weighted_fit

    rng = np.random.default_rng(0)
    A = rng.normal(size=(400, 2, 3))
    theta = np.array([1.0, -2.0, 0.5])
    sd = np.array([0.1, 1.0])
    y = A @ theta + rng.normal(size=(400, 2)) * sd
    counted = np.ones((400, 2))
    counted[:50, 1] = 0.0
    est, var, cov = _weighted_fit(A, y, counted)
    # the reference: ordinary LS, its residual variance per row kind over the counted rows,
    # weighted LS with those; the reported variance and covariance from that fit
    t0 = np.linalg.lstsq(A.reshape(-1, 3), y.reshape(-1), rcond=None)[0]
    var0 = ((y - A @ t0) ** 2 * counted).sum(0) / counted.sum(0)
    w0 = np.sqrt(1.0 / var0)
    ref = np.linalg.lstsq((A * w0[None, :, None]).reshape(-1, 3), (y * w0).reshape(-1),
                          rcond=None)[0]
    np.testing.assert_allclose(est, ref, rtol=1e-12)
    Aw = (A * np.sqrt(1.0 / var)[None, :, None]).reshape(-1, 3)
    np.testing.assert_allclose(cov, np.linalg.inv(Aw.T @ Aw), rtol=1e-10)
    np.testing.assert_allclose(np.sqrt(var), sd, rtol=0.15)
    res = y - A @ est
    np.testing.assert_allclose(var[1], (res[50:, 1] ** 2).mean(), rtol=1e-12)


def test_a_calibration_for_other_filtering_is_refused(rec: dict[str, Path]) -> None:
    cal = calibrate(rec["cal"], effort=False, filtering="signals")
    assert cal.filtering == "signals"
    with pytest.raises(ValueError, match="calibration: made for filtering='signals'"):
        run_online(rec["box"], calibration=cal)
    with pytest.raises(ValueError, match="--filtering"):
        run_online(rec["box"], calibration=rec["cal"], filtering="both")
    run = run_online(rec["box"], calibration=cal, filtering="signals")  # its own: fine
    assert run.convergence[0]["final_mass_error_pct"] < 0.5
    # a gripper given without noise std carries no preprocessing: any filtering will do
    given = Calibration(phi_gripper=cal.phi_gripper, source="given", filtering="signals")
    run = run_online(rec["box"], calibration=given, noise_std=[0.1] * 3 + [0.005] * 3)
    assert run.body == "payload"
    with pytest.raises(ValueError, match="start: expected"):
        causal_lowpass(np.zeros(5), 125.0, start="middle")
    with pytest.raises(ValueError, match="every_s"):
        run.running(0.0)
    # an every_s far below the sample period: one line per update, no mark per 1e-12 s
    lines = run.running(1e-12).splitlines()
    assert len(lines) == 1 + len(run.t)
    coarse = run.running(1.0).splitlines()
    assert 2 <= len(coarse) <= 2 + int(float(run.t[-1]))


def test_calibration_object_and_json(rec: dict[str, Path]) -> None:
    cal = calibrate(rec["cal"], effort=False)
    assert cal.friction is None and cal.phi_gripper is not None
    truth = read_dataset(rec["cal"]).metadata.phi_gripper
    assert truth is not None
    assert abs(float(cal.phi_gripper.mass) - truth[0]) < 1e-3
    run = run_online(rec["box"], calibration=cal, memory_s=math.inf)
    out = json.loads(json.dumps(run.to_dict()))
    assert out["body"] == "payload" and out["forgetting"] == 1.0
    assert len(out["final_phi"]) == 10 and "mass_1pct_s" in out["convergence"][0]


def test_time_to_stay_within() -> None:
    t = np.arange(6) * 0.5
    err = np.array([5.0, 1.0, 3.0, 1.0, 0.5, 0.2])
    assert time_to_stay_within(t, err, 2.0, 0.0) == 1.5
    assert time_to_stay_within(t, err, 0.1, 0.0) is None
    assert time_to_stay_within(t, np.zeros(6), 1.0, -1.0) == 1.0


def test_cli_identify_online(rec: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli.online import add_parsers

    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["identify-online", "--data", str(rec["box"]), "--calibration",
                              str(rec["cal"]), "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["body"] == "payload" and abs(out["final_mass_kg"] - 1.0) < 0.01
    args = parser.parse_args(["identify-online", "--data", str(rec["box"]), "--source",
                              "effort"])
    assert args.func(args) == 2
    assert "identify-online: error: --calibration" in capsys.readouterr().err
    assert parser.parse_args(["report", "--data", "x"]).out == "report.html"
    # the --cutoff default is the library's (not imported there, to keep --help fast)
    assert parser.parse_args(["identify-online", "--data", "x"]).cutoff == DEFAULT_CUTOFF_HZ
    args = parser.parse_args(["identify-online", "--data", str(rec["box"]), "--calibration",
                              str(rec["cal"]), "--every", "2"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    table = [ln.split() for ln in text.splitlines()[1:]
             if ln[:8].strip().replace(".", "").isdigit()]
    assert [row[0] for row in table] == ["0.00", "2.00", "4.00", "6.00"], text  # 8 s long
    assert abs(float(table[-1][1]) - 1.0) < 0.01 and "segment 0 from" in text
    args = parser.parse_args(["identify-online", "--data", str(rec["box"]), "--calibration",
                              str(rec["cal"]), "--filtering", "signals", "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert any("of the signals" in n for n in out["notes"]), out["notes"]


def test_filter_variance_inflation_is_what_filtered_noise_hides() -> None:
    """The mean of N causally filtered white-noise samples varies like the mean of the
    unfiltered ones (the filter adds no information), not like N independent samples of
    the filtered variance: the ratio is the inflation. 400 draws: the variance of a
    variance estimate is ~7 % here, so 25 % is > 3 sd."""
    rate, cutoff = 125.0, DEFAULT_CUTOFF_HZ
    kappa = filter_variance_inflation(rate, cutoff)
    assert 4.0 < kappa < 9.0  # about rate / (2 x noise bandwidth)
    assert filter_variance_inflation(rate, None) == 1.0
    # the zero-phase filter passes less noise than one causal pass (|H|^2, not |H|)
    assert filter_variance_inflation(rate, cutoff, zero_phase=True) > kappa
    rng = np.random.default_rng(0)
    n = 2000
    e = rng.normal(size=(400, n))
    f = causal_lowpass(e.T, rate, cutoff).T
    naive = f.var(1).mean() / n  # what a recursion weighing each sample alike reports
    actual = f.mean(1).var()
    assert abs(actual / naive / kappa - 1.0) < 0.25


def _scaled_effort(path: Path, joint: int, factor: float, out: Path) -> Path:
    ds = read_dataset(path)
    fr = ds.frame.copy()
    fr[f"effort_{joint + 1}"] *= factor
    write_dataset(fr, ds.metadata, out)
    return out


def test_gain_uncertainty_in_the_online_std_is_the_gains_effect(rec: dict[str, Path],
                                                                tmp_path: Path) -> None:
    """The effort route's std carries what uncertain drive gains do to the estimate: with
    ``gain_std`` g, the added variance is g^2 times the sum over joints of the squared
    response to a unit relative gain error. Checked against finite differences of whole
    runs with one joint's efforts scaled (the recursion is linear in the measurements)."""
    kw: dict[str, Any] = {"calibration": rec["cal"], "source": "effort", "detect": False}
    base = run_online(rec["box"], gain_std=0.0, **kw)
    with_gains = run_online(rec["box"], gain_std=0.1, **kw)
    np.testing.assert_array_equal(with_gains.estimate, base.estimate)
    added = np.sqrt(with_gains.std[-1] ** 2 - base.std[-1] ** 2) / 0.1
    delta = 1e-3
    fd = np.zeros_like(added)
    for j in range(6):
        run = run_online(_scaled_effort(rec["box"], j, 1.0 + delta, tmp_path / f"g{j}.parquet"),
                         gain_std=0.0, **kw)
        fd += ((run.estimate[-1] - base.estimate[-1]) / delta) ** 2
    fd = np.sqrt(fd)
    assert fd[0] > 1e-3  # a gain error moves the mass: the check compares something
    np.testing.assert_allclose(added[:10], fd[:10], rtol=1e-5, atol=1e-9)
    assert any("drive gains taken as 10 %" in n for n in with_gains.notes)


def test_cli_gain_std_reaches_the_std(rec: dict[str, Path],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """``identify-online --gain-std``: the effort route's std grows with it."""
    from torch_payload.cli import main

    stds = []
    for g in ("0", "0.1"):
        assert main(["identify-online", "--data", str(rec["box"]), "--calibration",
                     str(rec["cal"]), "--source", "effort", "--gain-std", g, "--json"]) == 0
        stds.append(json.loads(capsys.readouterr().out)["final_std"][0])
    assert stds[1] > 2 * stds[0] > 0


def test_a_static_recording_is_named(rec: dict[str, Path], tmp_path: Path) -> None:
    """identify-online on a robot holding still says that only the mass and the centre of
    mass across gravity are in the data (batch identify reduces its answer the same way);
    a moving recording says nothing of it."""
    from torch_payload.datasets import Q_COLUMNS, QD_COLUMNS, QDD_COLUMNS

    ds = read_dataset(rec["box"])
    fr = ds.frame.copy()
    fr[list(Q_COLUMNS)] = fr[list(Q_COLUMNS)].iloc[0].to_numpy()
    fr[list(QD_COLUMNS) + list(QDD_COLUMNS)] = 0.0
    still = write_dataset(fr, ds.metadata, tmp_path / "still.parquet")
    run = run_online(still, calibration=rec["cal"])
    assert any(n.startswith("static or nearly static recording") for n in run.notes)
    moving = run_online(rec["box"], calibration=rec["cal"])
    assert not any("static" in n for n in moving.notes)


def test_start_up_time_is_when_a_first_sample_error_has_decayed() -> None:
    """The filter started at rest on a first sample off by 1, then fed 0: the streaming
    filter (its own implementation) stays above 1 % of its peak until start_up_time, not
    after it; with two stages, the same error through a second filter from zero."""
    rate, cutoff = 125.0, 10.0
    for stages in (1, 2):
        t_s = start_up_time(rate, cutoff, stages=stages)
        lp = StreamingLowpass(1, rate, cutoff, start="rest")
        y = np.array([lp([1.0 if k == 0 else 0.0])[0] for k in range(300)])
        if stages == 2:
            lp2 = StreamingLowpass(1, rate, cutoff, start="zero")
            y = np.array([lp2([v])[0] for v in y])
        tol = 0.01 * np.abs(y).max()
        k = round(t_s * rate)
        assert abs(y[k - 1]) > tol and np.all(np.abs(y[k:]) <= tol), (stages, k)
    assert 0.1 < start_up_time(rate, cutoff) < start_up_time(rate, cutoff, stages=2) < 0.4
    assert start_up_time(rate, None) == 0.0
    assert start_up_time(rate, cutoff, tol=0.1) < start_up_time(rate, cutoff)
    with pytest.raises(ValueError, match="stages: expected >= 1"):
        start_up_time(rate, cutoff, stages=0)


@pytest.fixture(scope="module")
def restarted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Dataset, Path]:
    """Three 5 s excitations holding the box (``realistic`` noise) as a parallel-filtered
    GP route hands them on: every signal through the GPs' causal low-pass, restarted at rest
    on each trajectory's first sample, whose wrench is 0.6 N off (one noisy sample: the
    effort noise through the wrench model); and a gripper-only calibration."""
    from torch_payload.models.features import InputPreprocessing

    root = tmp_path_factory.mktemp("restarted")
    path = root / "box3.parquet"
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=3, seed=46,
                                      payload=BOX, noise="realistic",
                                      excitation_duration=5.0), path, progress=False)
    ds = read_dataset(path)
    frame = ds.frame.copy()
    tid = frame["trajectory_id"].to_numpy()
    first = np.flatnonzero(np.r_[True, tid[1:] != tid[:-1]])
    frame.loc[frame.index[first], "fz"] += 0.6
    prep = InputPreprocessing("parallel")
    out = Dataset(prep.apply(frame, ds.metadata.sample_rate_hz), ds.metadata)
    return out, _record(root, "cal", "none", "realistic", 47, 8.0)


def test_skipping_each_start_keeps_a_restarted_filter_from_alarming(
    restarted: tuple[Dataset, Path],
) -> None:
    """The start-up transient at each trajectory's start is no change of the body: used as
    data, the detector takes it for one; skipped for the start-up time of the two filters
    (the GPs', this run's row filter), no alarm, and the mass is right. The per-sample
    driver skips the same samples (equal to the vectorised run)."""
    from torch_payload.models.features import InputPreprocessing

    ds, cal = restarted
    prep = InputPreprocessing("parallel")
    skip = start_up_time(ds.metadata.sample_rate_hz, prep.cutoff_hz, prep.order, stages=2)
    plain = run_online(ds, calibration=cal)
    used = run_online(ds, calibration=cal, skip_after_start_s=skip)
    assert plain.false_alarms >= 1, plain.alarms
    assert used.alarms == [], used.alarms
    assert used.convergence[0]["final_mass_error_pct"] < 1.0, used.convergence
    n = round(skip * ds.metadata.sample_rate_hz)
    # the stream holds each trajectory one sample short (central differences)
    lengths = ds.frame.groupby("trajectory_id", sort=False).size().to_numpy() - 1
    assert len(used.t) == lengths.sum()
    starts = np.r_[0, np.cumsum(lengths)[:-1]]
    for i0 in starts:  # nothing learnt in the skipped samples, the timing marks them
        assert np.isnan(used.update_us[i0 : i0 + n]).all()
        assert np.isfinite(used.update_us[i0 + n])
        if i0 > 0:
            assert (used.estimate[i0 : i0 + n] == used.estimate[i0 - 1]).all()
    assert math.isfinite(used.update_us_median)
    step = run_online(ds, calibration=cal, skip_after_start_s=skip, per_sample=True)
    np.testing.assert_allclose(step.estimate, used.estimate, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="skip_after_start_s: expected seconds >= 0"):
        run_online(ds, calibration=cal, skip_after_start_s=-1.0)


def test_com_across_gravity_is_the_error_off_the_gravity_line(rec: dict[str, Path]) -> None:
    run = run_online(rec["b_r"], calibration=rec["cal_r"])
    u = np.array([0.3, -0.2, 0.93])
    run.score_com_across_gravity(u)
    (seg,) = run.convergence
    body = run.truth[0][2]
    assert body is not None
    d = run.com()[-1] - body.com.numpy()
    expected = 1000 * np.linalg.norm(np.cross(d, u / np.linalg.norm(u)))
    assert seg["final_com_across_gravity_error_mm"] == pytest.approx(expected, rel=1e-9)
    assert seg["final_com_across_gravity_error_mm"] <= seg["final_com_error_mm"] + 1e-12
    assert "across gravity" in run.summary()
