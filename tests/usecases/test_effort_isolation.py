"""The payload isolated through an effort model, with a std that knows the model's error
(:mod:`torch_payload.usecases.effort_isolation`).

Simulated data only: the perturbed UR5 unit (links, friction, rotor inertia off its URDF;
its drive gains and F/T drift left nominal, so ``gain_std`` 0 is the truth), 8 s
excitation runs with realistic noise. The effort model is a GP with the calibrated prior,
fitted (friction, rotor inertia, offsets) on two runs and recalibrated on a third, with no
gradient steps: its mean is the calibrated physics, its variance the prior kernel's over
the training residuals, scaled on the held-out run. The unit's link errors act on the
joints partly as a payload would, so the model isolates a false mass on a payload-free run
that is systematic, not noise: the white std of before puts it 10 std off.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from torch_payload.datasets import Dataset, read_dataset
from torch_payload.models import GPPredictor, resolve_features
from torch_payload.models.prior import DEFAULT_CALIBRATION_TERMS
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.effort_isolation import (
    andrews_bandwidth,
    gp_error_covariance,
    isolate_payload,
    newey_west,
)

URDF = Path(__file__).resolve().parents[2] / "urdf" / "ur5.urdf"
PLANT = {"plant": "perturbed", "plant_seed": 2, "plant_without": ("motor_gain", "ft_drift")}
BOX = "box:mass=1.5,size=0.1x0.1x0.1,offset=0,0.02,0.05"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Dataset]:
    """Four robot-alone runs (seeds 1-4) and the loaded twin of run 4 (same motion)."""
    d = tmp_path_factory.mktemp("effort_isolation")
    out = {}
    for name, seed, payload in (("a1", 1, None), ("a2", 2, None), ("a3", 3, None),
                                ("a4", 4, None), ("l4", 4, BOX)):
        kw = {} if payload is None else {"payload": payload}
        path = d / f"{name}.parquet"
        generate_dataset(GenerationConfig(
            dataset="excitation", trajectories=1, seed=seed, noise="realistic",
            excitation_duration=8.0, **PLANT, **kw), path, progress=False)  # type: ignore[arg-type]
        out[name] = read_dataset(path)
    return out


def _xy(ds: Dataset) -> tuple[torch.Tensor, torch.Tensor]:
    fs = resolve_features("effort")
    x = torch.from_numpy(ds.frame[list(fs.inputs)].to_numpy("float64", copy=True))
    y = torch.from_numpy(ds.frame[list(fs.targets)].to_numpy("float64", copy=True))
    return x, y


#: The calibrated prior's terms without ``gain``: its factor on the rigid-body torque takes
#: part of the unit's link errors too (the false mass below drops from 0.12 to 0.011 kg),
#: and this test needs a model with a systematic error to show what the std must cover.
TERMS = tuple(t for t in DEFAULT_CALIBRATION_TERMS if t != "gain")


def _model(runs: dict[str, Dataset], terms: tuple[str, ...]) -> GPPredictor:
    gp = GPPredictor("effort", 16, prior="rigid_body_calibrated", urdf=URDF,
                     calibration_terms=terms)
    (x1, y1), (x2, y2) = _xy(runs["a1"]), _xy(runs["a2"])
    gp.initialize(torch.cat([x1, x2]), torch.cat([y1, y2]))
    gp.calibrate_std(*_xy(runs["a3"]))
    return gp


@pytest.fixture(scope="module")
def model(runs: dict[str, Dataset]) -> GPPredictor:
    return _model(runs, TERMS)


def test_the_default_prior_with_its_gain_isolates_less_false_mass(
        runs: dict[str, Dataset], model: GPPredictor) -> None:
    """With the default terms (``gain`` among them) the payload-free run's false mass is
    smaller than without, the box's error not larger, both within 3 std."""
    gained = _model(runs, DEFAULT_CALIBRATION_TERMS)
    assert gained.prior is not None and model.prior is not None
    truth = 1.5
    free, free0 = (isolate_payload(runs["a4"], m, m.prior) for m in (gained, model))
    box, box0 = (isolate_payload(runs["l4"], m, m.prior) for m in (gained, model))
    assert abs(free.mass_kg) < 0.5 * abs(free0.mass_kg), (free.mass_kg, free0.mass_kg)
    assert abs(box.mass_kg - truth) < abs(box0.mass_kg - truth) + 0.01
    assert abs(free.z(0.0)) <= 3.0 and abs(box.z(truth)) <= 3.0


def test_a_known_box_and_a_payload_free_run_are_within_3_std(
        runs: dict[str, Dataset], model: GPPredictor) -> None:
    assert model.prior is not None
    truth = float(runs["l4"].metadata.phi_payload[0])  # type: ignore[index]
    assert truth == pytest.approx(1.5)
    loaded = isolate_payload(runs["l4"], model, model.prior)
    free = isolate_payload(runs["a4"], model, model.prior)
    # (i) the box, (ii) the held-out payload-free run: within 3 std (the std's promise)
    assert abs(loaded.z(truth)) <= 3.0, loaded.to_dict()
    assert abs(free.z(0.0)) <= 3.0, free.to_dict()
    # ... where the white std of before is exceeded: the false mass is the model's
    # systematic error (measured 0.12 kg at 10 white std), not noise
    assert abs(free.mass_kg) > 3.0 * free.mass_std_white, free.to_dict()
    assert abs(loaded.mass_kg - truth) > 3.0 * loaded.mass_std_white, loaded.to_dict()
    # the model's correlated error is what covers it; the residuals alone do not
    # (Newey–West over them: measured 9 std), as the module doc says
    assert float(free.covariance_model[0, 0]) > float(free.covariance_hac[0, 0])
    assert abs(free.mass_kg) > 3.0 * float(free.covariance_hac[0, 0].sqrt())
    # the isolation is not vacuous: the box is seen, many std away from nothing
    assert loaded.mass_kg > 5.0 * loaded.mass_std
    assert abs(loaded.mass_kg - truth) < 0.2 * truth
    # the covariance is a covariance
    for iso in (loaded, free):
        ev = torch.linalg.eigvalsh(iso.covariance)
        assert float(ev.min()) > 0, ev
        assert torch.allclose(iso.covariance, iso.covariance.T, rtol=0, atol=1e-15)
    # a payload-free run has no centre of mass to give
    assert abs(free.mass_kg) >= 1e-3 or bool(torch.isnan(free.com_m).all())
    assert torch.isfinite(loaded.com_std).all()


def test_gain_uncertainty_adds_quadratically(runs: dict[str, Dataset],
                                            model: GPPredictor) -> None:
    assert model.prior is not None
    a = isolate_payload(runs["l4"], model, model.prior, gain_std=0.0)
    b = isolate_payload(runs["l4"], model, model.prior, gain_std=0.05)
    c = isolate_payload(runs["l4"], model, model.prior, gain_std=0.10)
    assert float(a.covariance_gain.abs().max()) == 0.0
    # the gain part is quadratic in gain_std; the other parts do not depend on it
    # (1e-10 relative: the same arithmetic in another order)
    torch.testing.assert_close(c.covariance_gain, 4 * b.covariance_gain, rtol=1e-10, atol=0)
    torch.testing.assert_close(b.covariance - b.covariance_gain, a.covariance,
                               rtol=1e-10, atol=1e-18)
    # 5 % of a 1.5 kg box's torques: about 5 % of its mass
    assert 0.02 * 1.5 < b.to_dict()["mass_std_gain"] < 0.1 * 1.5


def test_a_predictor_without_a_posterior_uses_the_bandwidth(
        runs: dict[str, Dataset], model: GPPredictor) -> None:
    """Any object with ``predict(x) -> (mean, var)``: the correlation is the Bartlett
    triangle over the Newey–West bandwidth (weaker: the module doc)."""
    prior = model.prior
    assert prior is not None

    class Plain:
        def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            mean, var = model.predict(x)
            return mean, var

    gp = isolate_payload(runs["a4"], model, prior)
    plain = isolate_payload(runs["a4"], Plain(), prior)
    # same mean, same solve
    torch.testing.assert_close(plain.x, gp.x, rtol=0, atol=1e-12)
    torch.testing.assert_close(plain.covariance_hac, gp.covariance_hac, rtol=0, atol=1e-15)
    assert float(plain.covariance_model[0, 0]) > float(plain.covariance_hac[0, 0]) > 0
    # the posterior sees the error shared over the whole run; the triangle does not
    assert float(gp.covariance_model[0, 0]) > float(plain.covariance_model[0, 0])


def test_gp_error_covariance_diagonal_is_the_latent_variance(
        runs: dict[str, Dataset], model: GPPredictor) -> None:
    x, _ = _xy(runs["a3"])
    x = x[::50]
    fast = model.fast(variance=True, calibrated=True)
    _, var = fast.predict(x, observation_noise=False)
    for task in range(6):
        K = gp_error_covariance(fast, x, x, task)
        # float64 kernels: 1e-9 relative
        torch.testing.assert_close(K.diagonal(), var[:, task], rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(K, K.T, rtol=1e-12, atol=1e-15)
        assert float(torch.linalg.eigvalsh(K).min()) > -1e-9 * float(K.diagonal().max())
        # a block of rows against all is that block of the whole matrix
        torch.testing.assert_close(gp_error_covariance(fast, x[3:7], x, task), K[3:7],
                                   rtol=1e-12, atol=1e-15)


def test_newey_west_and_andrews_bandwidth() -> None:
    gen = torch.Generator().manual_seed(0)
    white = torch.randn(4000, 2, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(newey_west(white, 0), white.T @ white)
    # the long-run variance of an AR(1) with rho 0.9 and unit innovations: 1 / (1 - rho)^2
    rho = 0.9
    e = torch.randn(20000, generator=gen, dtype=torch.float64)
    ar = torch.zeros(20000, dtype=torch.float64)
    for i in range(1, 20000):
        ar[i] = rho * ar[i - 1] + e[i]
    L_ar = andrews_bandwidth(ar[:, None])
    L_white = andrews_bandwidth(white)
    assert L_white < 3 < L_ar  # white scores ask for almost no lags, persistent ones many
    lrv = float(newey_west(ar[:, None], int(np.ceil(L_ar)))[0, 0]) / 20000
    # Bartlett at Andrews' bandwidth is biased low by ~ sum_k |k| rho^k / L; within 25 %
    assert 0.75 * 100 < lrv < 1.1 * 100, lrv
    with pytest.raises(ValueError, match="lags"):
        newey_west(white, -1)


def test_the_whole_phi_when_asked(runs: dict[str, Dataset], model: GPPredictor) -> None:
    """``columns=10``: the box's inertia about the flange too, every entry within 3 of its
    std of the simulated box's phi (the oracle: the simulator's payload), and its mass and
    first moment the four-column solve's to within their std."""
    assert model.prior is not None
    truth = torch.as_tensor(runs["l4"].metadata.phi_payload, dtype=torch.float64)
    four = isolate_payload(runs["l4"], model, model.prior)
    whole = isolate_payload(runs["l4"], model, model.prior, columns=10)
    assert whole.x.shape == (10,) and whole.covariance.shape == (10, 10)
    assert float(torch.linalg.eigvalsh(whole.covariance).min()) > 0
    assert ((whole.x - truth).abs() <= 3 * whole.std).all(), (whole.x, truth, whole.std)
    assert ((whole.x[:4] - four.x).abs() <= whole.std[:4]).all(), (whole.x[:4], four.x)
    assert whole.to_dict()["first_moment_kgm"] == whole.x[1:4].tolist()
    with pytest.raises(ValueError, match=r"^columns: expected 4 \(m, m c\), 10 \(the whole "
                       r"phi\) or more .* got 7"):
        isolate_payload(runs["l4"], model, model.prior, columns=7)


def test_all_trajectories_are_used_each_filtered_on_its_own(
        runs: dict[str, Dataset], model: GPPredictor) -> None:
    """The loaded run cut in two trajectories (as an import cuts a run at a rest): with
    ``"all"`` both are used, each with its own filter edges, and the box is within 3 std;
    each alone is the same as the longest-only default on a frame of that one."""
    assert model.prior is not None
    truth = 1.5
    frame = runs["l4"].frame.copy()
    half = len(frame) // 2
    frame.loc[frame.index[half:], "trajectory_id"] = 1
    both = isolate_payload(frame, model, model.prior, trajectory_id="all")
    assert both.trajectories == (0, 1) or both.trajectories == (1, 0)
    one = isolate_payload(frame, model, model.prior, trajectory_id=0)
    alone = isolate_payload(frame[frame["trajectory_id"] == 0], model, model.prior)
    torch.testing.assert_close(one.x, alone.x, rtol=1e-12, atol=1e-12)
    edge = round(1.0 * both.rate_hz)
    assert both.rows == len(frame) - 4 * edge
    assert abs(both.z(truth)) <= 3.0 and abs(both.mass_kg - truth) < 0.2 * truth
    assert both.mass_std < one.mass_std
    # a trajectory too short for the filter's edges is left out, not an error
    frame.loc[frame.index[-50:], "trajectory_id"] = 2
    assert 2 not in isolate_payload(frame, model, model.prior,
                                    trajectory_id="all").trajectories


def test_bad_input_is_named(runs: dict[str, Dataset], model: GPPredictor) -> None:
    assert model.prior is not None
    frame = runs["a4"].frame
    with pytest.raises(ValueError, match="effort_3"):
        isolate_payload(frame.drop(columns=["effort_3"]), model, model.prior)
    with pytest.raises(ValueError, match="gain_std"):
        isolate_payload(frame, model, model.prior, gain_std=-0.1)
    with pytest.raises(ValueError, match="trajectory_id"):
        isolate_payload(frame, model, model.prior, trajectory_id=99)
    with pytest.raises(ValueError, match=r"trajectory_id: expected one of .* or 'all'"):
        isolate_payload(frame, model, model.prior, trajectory_id="some")
    with pytest.raises(ValueError, match="samples"):
        isolate_payload(frame.iloc[:150], model, model.prior)
    frozen = frame.copy()
    frozen["t"] = 0.0
    with pytest.raises(ValueError, match="not increasing"):
        isolate_payload(frozen, model, model.prior)
