"""The perturbed plant: reproducible units that differ from the URDF the estimators know."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_payload.datasets import Dataset, DatasetMetadata, read_dataset
from torch_payload.kinematics import SensorKinematics
from torch_payload.rigid_body import predict_wrench
from torch_payload.sim import GenerationConfig, default_urdf_path, generate_dataset
from torch_payload.sim import generate as generate_module
from torch_payload.sim.plant import EFFECTS, PlantParameters
from torch_payload.usecases.identify import identify_payload

BASE = GenerationConfig(dataset="excitation", trajectories=2, seed=4, excitation_duration=5.0,
                        payload="box:mass=1.5,size=0.1x0.1x0.1,offset=0.01,0,0.02")


def _make(tmp_path: Path, name: str, **changes: object) -> Dataset:
    out = tmp_path / name
    generate_dataset(dataclasses.replace(BASE, **changes), out, progress=False)  # type: ignore[arg-type]
    return read_dataset(out)


def test_units_are_reproducible_and_differ() -> None:
    a, b = PlantParameters.make("perturbed", 3), PlantParameters.make("perturbed", 3)
    assert a == b and a != PlantParameters.make("perturbed", 4)
    assert PlantParameters.make("nominal").is_nominal
    with pytest.raises(ValueError, match="--plant: expected one of nominal, perturbed"):
        PlantParameters.make("broken", 0)


def test_identity_perturbation_reproduces_the_nominal_data(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """A 'perturbed' unit whose differences are all zero goes through every perturbed code
    path (inertial rewrite, second pass with applied torques, gain, drift) and must give
    the nominal rows; only the inertia's round trip through the second moment rounds."""
    nominal = _make(tmp_path, "nominal.parquet").frame
    identity = PlantParameters(kind="perturbed", seed=None)
    monkeypatch.setattr(generate_module.PlantParameters, "make",
                        classmethod(lambda cls, kind="nominal", seed=0: identity))
    same = _make(tmp_path, "identity.parquet", plant="perturbed").frame
    np.testing.assert_allclose(same.to_numpy(), nominal.to_numpy(), rtol=1e-9, atol=1e-9)


def test_same_seed_same_bytes_other_seed_differs(tmp_path: Path) -> None:
    a = tmp_path / "a.parquet"
    b = tmp_path / "b.parquet"
    c = tmp_path / "c.parquet"
    for out, seed in ((a, 1), (b, 1), (c, 2)):
        generate_dataset(dataclasses.replace(BASE, plant="perturbed", plant_seed=seed), out,
                         progress=False)
    assert a.read_bytes() == b.read_bytes() != c.read_bytes()


def test_wrench_is_newton_euler_of_the_units_true_bodies(tmp_path: Path) -> None:
    """Friction, motor gain and ripple act on the joints, not behind the sensor: the F/T
    signal minus the recorded drift is Newton–Euler of the unit's true gripper + payload
    (to 1e-9 relative), and visibly not of the datasheet gripper."""
    ds = _make(tmp_path, "p.parquet", plant="perturbed", plant_seed=7)
    md = ds.metadata
    unit = PlantParameters.from_dict(md.extra["plant_true"])
    assert unit == PlantParameters.make("perturbed", 7)
    T = ds.tensors()
    drift = torch.cat([torch.as_tensor(unit.ft_drift(i, f["t"].to_numpy()))
                       for i, f in ds.trajectories()])
    s = SensorKinematics(default_urdf_path())(T["q"], T["qd"], T["qdd"])
    assert md.phi_gripper is not None and md.phi_payload is not None
    payload = torch.tensor(md.phi_payload, dtype=torch.float64)
    true = torch.tensor(md.phi_gripper, dtype=torch.float64) + payload
    nominal = torch.tensor(md.extra["nominal_phi_gripper"], dtype=torch.float64) + payload
    measured = T["wrench"] - drift
    scale = measured.abs().max()
    err_true = (predict_wrench(true, s.w, s.al, s.a, s.g) - measured).abs().max() / scale
    err_nominal = (predict_wrench(nominal, s.w, s.al, s.a, s.g) - measured).abs().max() / scale
    assert float(err_true) < 1e-9
    assert float(err_nominal) > 1e-3
    assert float(drift.abs().max()) > 0


def test_effort_differs_from_the_nominal_robot(tmp_path: Path) -> None:
    """Same trajectories (the planner sees the same geometry), other efforts."""
    nominal = _make(tmp_path, "n.parquet")
    unit = _make(tmp_path, "u.parquet", plant="perturbed", plant_seed=1)
    assert nominal.frame["t"].equals(unit.frame["t"])
    e_n = nominal.tensors()["effort"]
    e_u = unit.tensors()["effort"]
    rel = (e_u - e_n).abs().amax(0) / e_n.abs().amax(0)
    assert float(rel.max()) > 0.02  # gains of +-5 %, friction x0.7-1.5, links +-10 %


def test_estimators_do_not_read_the_plants_truth(tmp_path: Path) -> None:
    """The identification of a perturbed unit is the same number whether or not the file
    carries the unit's true parameters: only the evaluation (errors()) uses them."""
    cal = _make(tmp_path, "cal.parquet", plant="perturbed", plant_seed=2, payload="none")
    pay = _make(tmp_path, "pay.parquet", plant="perturbed", plant_seed=2)

    def scrub(ds: Dataset) -> Dataset:
        md = ds.metadata
        extra = {k: v for k, v in md.extra.items()
                 if k not in ("plant_true", "nominal_phi_gripper", "plant_seed")}
        clean = DatasetMetadata(**{**dataclasses.asdict(md), "phi_gripper": None,
                                   "phi_payload": None, "extra": extra})
        return Dataset(ds.frame, clean)

    for source in ("wrench", "effort"):
        # (a perturbed unit's efforts are currents times constants 10 % uncertain: the
        # estimate is what is compared, also where the route would refuse it)
        kw = {"allow_uncertain_gains": True} if source == "effort" else {}
        with_truth = identify_payload(pay, calibration=cal, source=source, **kw)
        without = identify_payload(scrub(pay), calibration=scrub(cal), source=source, **kw)
        if source == "wrench":
            assert torch.equal(with_truth.parameters.phi, without.parameters.phi)
        else:
            # the calibrated effort model (currents: the default) differs from call to call
            # in the last bits, the same file twice too (4e-15 measured; the cause is not
            # found: its prior's fit and the isolation alone repeat exactly); what reading
            # the truth would change is many orders above that
            torch.testing.assert_close(with_truth.parameters.phi, without.parameters.phi,
                                       rtol=1e-12, atol=1e-13)
        assert without.truth is None and with_truth.truth is not None


def test_without_puts_effects_back_to_nominal(tmp_path: Path) -> None:
    unit = PlantParameters.make("perturbed", 3)
    nominal = PlantParameters()
    ablated = unit.without(("motor_gain", "ripple"))
    assert ablated.torque_gain == nominal.torque_gain
    assert ablated.ripple_fraction == nominal.ripple_fraction
    assert ablated.link_mass_scale == unit.link_mass_scale != nominal.link_mass_scale
    assert ablated.kind == "perturbed" and unit.without(()) is unit
    with pytest.raises(ValueError, match="--plant-without: expected effects among links"):
        unit.without(("gears",))
    with pytest.raises(ValueError, match="--plant-without: only for --plant perturbed"):
        dataclasses.replace(BASE, plant_without=("ripple",)).validate()
    ds = _make(tmp_path, "ablated.parquet", trajectories=1, excitation_duration=3.0,
               plant="perturbed", plant_seed=3, plant_without=("motor_gain",))
    assert ds.metadata.extra["plant_without"] == ["motor_gain"]
    assert ds.metadata.extra["plant_true"]["torque_gain"] == [1.0] * 6


def test_a_units_ripple_is_drawn_from_the_real_spectrum() -> None:
    """Each joint's ripple: two distinct harmonics among the real UR10e's peaks, each at
    0.05-0.35 % of the rated torque (``sim.plant``), summed as sines of the motor angle;
    the other effects of a seed are those it had before the ripple was redrawn (seed 1's
    gains are the ones ``benchmarks/README.md`` quotes)."""
    from torch_payload.sim.plant import GEAR_RATIO, RIPPLE_HARMONICS

    rated = np.array([150.0] * 3 + [28.0] * 3)
    q = np.random.default_rng(0).uniform(-3, 3, (50, 6))
    for seed in range(20):
        unit = PlantParameters.make("perturbed", seed)
        frac, harm = np.asarray(unit.ripple_fraction), np.asarray(unit.ripple_harmonic)
        assert frac.shape == harm.shape == np.shape(unit.ripple_phase) == (6, 2)
        assert ((frac >= 0.0005) & (frac <= 0.0035)).all()
        assert all(set(h) <= set(RIPPLE_HARMONICS) and h[0] != h[1] for h in harm)
        want = sum(frac[:, k] * rated * np.sin(harm[:, k] * GEAR_RATIO * q
                                                + np.asarray(unit.ripple_phase)[:, k])
                   for k in range(2))
        np.testing.assert_allclose(unit.ripple(q, rated), want, rtol=1e-12, atol=1e-12)
        assert not unit.without(("ripple",)).ripple(q, rated).any()
    np.testing.assert_allclose(PlantParameters.make("perturbed", 1).torque_gain,
                               [0.912, 1.005, 1.118, 0.919, 0.859, 0.876], atol=5e-4)
    assert PlantParameters.from_dict(
        PlantParameters.make("perturbed", 4).to_dict()) == PlantParameters.make("perturbed", 4)


def test_load_friction_leaves_the_weights_gain_identifiable(tmp_path: Path) -> None:
    """A unit with drive gains and load-dependent friction only (noise-free): the calibrated
    robot model finds the gains of J2 / J3 from the arm's weight within 0.4 % and mu within
    0.01 of the unit's. The friction acts on the torque the links load the gear with; when it
    took the motor's whole torque (the joint's own friction and damping in it), it added a
    torque even in qd that the real UR10e's currents do not show, and the gains came out
    1.6 / 2.3 % high."""
    from torch_payload.description.paths import urdf_text
    from torch_payload.usecases.effort_calibrated import fit_robot_model

    out = tmp_path / "cal.parquet"
    keep = ("motor_gain", "load_friction")
    generate_dataset(GenerationConfig(
        dataset="excitation", trajectories=1, seed=11, noise="none", excitation_duration=20.0,
        plant="perturbed", plant_seed=1,
        plant_without=tuple(e for e in EFFECTS if e not in keep)), out, progress=False)
    ds = read_dataset(out)
    unit = PlantParameters.from_dict(ds.metadata.extra["plant_true"])
    model = fit_robot_model(ds, urdf_text(None), "base", "ft_frame")
    assert model.gain_joints[:2] == [2, 3]
    for j in (1, 2):
        g = unit.torque_gain[j]
        assert abs(float(model.gain[j]) / g - 1) < 0.004, (model.gain, unit.torque_gain)
        assert abs(float(model.prior.load_friction[j]) - g * unit.load_friction[j]) < 0.01
