"""The verdict of an F/T identification (issue 15): residual rms per axis beside the noise
the model expects, the std scaled where rigid-body physics does not explain the recording,
static recordings named and reduced to what they identify, F/T offsets only where the
motion separates them from the weight.

Simulated recordings under ``realistic`` noise (FT 300: 0.1 N, 0.005 N m); the calibration
and payload recordings share a seed, so their F/T offsets are the same (one sensor, not
re-zeroed).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_payload.datasets import (
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    WRENCH_COLUMNS,
    Dataset,
    read_dataset,
)
from torch_payload.description.paths import default_urdf_path
from torch_payload.rigid_body import regressor
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.identify import (
    MISFIT_RATIO,
    Identified,
    _sensor_kinematics,
    format_table,
    identify_payload,
)

MASS = 1.2


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Dataset]:
    root = tmp_path_factory.mktemp("verdict")
    out = {}
    for name, spec in {"calibration": "none", "box": f"box:mass={MASS},size=0.1x0.1x0.1"
                       }.items():
        path = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=21,
                                          payload=spec, noise="realistic",
                                          excitation_duration=10.0), path, progress=False)
        out[name] = read_dataset(path)
    return out


def _with_artefact(ds: Dataset) -> Dataset:
    """A low-frequency F/T artefact (a 0.3 Hz swing of a few N, as a cable or a thermally
    drifting sensor gives) added to the force columns."""
    fr = ds.frame.copy()
    t = fr["t"].to_numpy()
    fr["fz"] += 3.0 * np.sin(2 * np.pi * 0.3 * t)
    fr["fx"] += 2.0 * np.sin(2 * np.pi * 0.3 * t + 1.0)
    return Dataset(fr, ds.metadata)


def _static(ds: Dataset, cal: Dataset, offset_change: np.ndarray | None = None) -> Dataset:
    """The robot holding the payload still at the recording's first pose for its whole
    length: the wrench the weights give there, the calibration's F/T offset (the same
    sensor; plus ``offset_change`` where it was re-zeroed in between), FT 300 noise, and
    the controller's velocity noise on qd (qdd its difference)."""
    kin = _sensor_kinematics(default_urdf_path().read_text(), "base", "ft_frame")
    md = ds.metadata
    assert md.phi_gripper is not None and md.phi_payload is not None
    phi_g = torch.tensor(md.phi_gripper, dtype=torch.float64)
    phi = phi_g + torch.tensor(md.phi_payload, dtype=torch.float64)

    def wrench_of(d: Dataset, body: torch.Tensor) -> torch.Tensor:
        f = d.frame
        s = kin(*(torch.tensor(f[c].to_numpy(), dtype=torch.float64)
                  for c in (Q_COLUMNS, QD_COLUMNS, QDD_COLUMNS)))
        return regressor(s.w, s.al, s.a, s.g) @ body

    measured = torch.tensor(cal.frame[WRENCH_COLUMNS].to_numpy(), dtype=torch.float64)
    offset = (measured - wrench_of(cal, phi_g)).mean(0).numpy()
    if offset_change is not None:
        offset = offset + offset_change
    rng = np.random.default_rng(3)
    fr = ds.frame.copy()
    n = len(fr)
    for c in Q_COLUMNS:
        fr[c] = fr[c].iloc[0]
    fr[QD_COLUMNS] = 0.0
    fr[QDD_COLUMNS] = 0.0
    w = wrench_of(Dataset(fr, md), phi).numpy() + offset  # the weights at rest
    w += rng.normal(0.0, 1.0, (n, 6)) * np.array([0.1] * 3 + [0.005] * 3)
    fr[WRENCH_COLUMNS] = w
    qd = rng.normal(0.0, 3e-3, (n, 6))  # what the controller's velocity estimate reads
    fr[QD_COLUMNS] = qd
    fr[QDD_COLUMNS] = np.gradient(qd, 1.0 / md.sample_rate_hz, axis=0)
    return Dataset(fr, md)


def _mass_z(ident: Identified) -> float:
    return abs(float(ident.parameters.mass) - MASS) / float(ident.result.std[0])


def test_the_verdict_does_not_fire_on_a_clean_recording(recordings: dict[str, Dataset]
                                                         ) -> None:
    ident = identify_payload(recordings["box"], calibration=recordings["calibration"])
    fq = ident.fit_quality
    assert fq is not None and not fq.fired and fq.scale == 1.0
    # the residual is what the sensor's and the joints' noise explain: within 0.5-1.5x
    assert all(0.5 < r < 1.5 for r in fq.ratio), fq.ratio
    assert "rigid-body physics explains" in format_table(ident)
    d = json.loads(json.dumps(ident.to_dict()))
    q = d["fit_quality"]
    assert q["verdict_fired"] is False and q["std_scale"] == 1.0
    assert q["sensor_noise_std"] == [0.1, 0.1, 0.1, 0.005, 0.005, 0.005]
    assert len(q["residual_rms"]) == len(q["expected_noise"]) == len(q["ratio"]) == 6
    assert "realistic" in q["expected_noise_source"]
    assert d["static"] is False and d["motion"]["offsets_separated"] is True
    assert _mass_z(ident) < 3.0


def test_the_verdict_fires_on_a_low_frequency_artefact(recordings: dict[str, Dataset]
                                                       ) -> None:
    art = _with_artefact(recordings["box"])
    clean = identify_payload(recordings["box"], calibration=recordings["calibration"])
    ident = identify_payload(art, calibration=recordings["calibration"])
    fq = ident.fit_quality
    assert fq is not None and fq.fired
    assert fq.ratio[2] > 5 * MISFIT_RATIO and fq.ratio[0] > 5 * MISFIT_RATIO
    assert fq.scale == pytest.approx(fq.chi2_reduced ** 0.5) and fq.scale > 3.0
    # the std is scaled up by the misfit and covers the error
    assert float(ident.result.std[0]) > 3.0 * float(clean.result.std[0])
    assert _mass_z(ident) < 3.0
    text = format_table(ident)
    assert "rigid-body physics does not explain this recording" in text
    d = ident.to_dict()
    assert d["fit_quality"]["verdict_fired"] is True
    assert d["fit_quality"]["std_scale"] == pytest.approx(fq.scale)
    # the warnings judge significance by the std the table shows (the scaled one)
    phi, std = ident.result.parameters.phi, ident.result.std
    for j, name in ((0, "m"), (4, "Jxx"), (7, "Jyy"), (9, "Jzz")):
        weak = abs(float(phi[j])) < 3.0 * float(std[j])
        said = any(w.startswith(f"{name} is not significantly identified")
                   for w in ident.result.warnings)
        assert weak == said, (name, float(phi[j]), float(std[j]), ident.result.warnings)


def test_a_static_recording_is_named_and_reduced(recordings: dict[str, Dataset]) -> None:
    cal = recordings["calibration"]
    still = _static(recordings["box"], cal)
    ident = identify_payload(still, calibration=cal)
    assert ident.static and ident.motion is not None and ident.motion.static
    assert not ident.motion.rotates
    fq = ident.fit_quality
    assert fq is not None and not fq.fired
    st = ident.static_summary()
    # each reported number with a std that covers its error
    assert abs(st["mass_kg"] - MASS) / st["mass_std_kg"] < 3.0
    assert st["mass_std_kg"] > 1e-5
    truth = ident.truth
    assert truth is not None
    u = torch.tensor(st["gravity_direction"], dtype=torch.float64)
    tc = (truth.com - (truth.com @ u) * u).numpy()
    err = np.abs(np.asarray(st["com_across_gravity_m"]) - tc)
    assert (err < 3.0 * np.asarray(st["com_across_gravity_std_m"]) + 1e-9).all()
    # the inertia and the centre of mass along gravity are not claimed
    assert torch.isnan(ident.result.std[4:10]).all()
    text = format_table(ident)
    assert "static recording" in text and "across gravity" in text
    assert "offsets not estimated" in text
    # strict JSON: the std of what is not identified is null, not NaN
    d = json.loads(json.dumps(ident.to_dict(), allow_nan=False))
    assert d["static"] is True and d["identified"]["not_identified"]
    assert d["std"][4:10] == [None] * 6 and d["std"][0] > 0


def test_an_offset_change_since_the_calibration_is_in_the_std(recordings: dict[str, Dataset]
                                                               ) -> None:
    """A sensor re-zeroed between the calibration and a static recording: its new offset
    hides partly in the payload's weight (force along gravity, torque across it), which
    no residual shows; the part that shows sizes the std of the rest."""
    cal = recordings["calibration"]
    same = identify_payload(_static(recordings["box"], cal), calibration=cal)
    assert not any("offsets seem to have changed" in n for n in same.notes)
    # the same-zeroing std stays useful: well under 1 % of the mass
    assert float(same.result.std[0]) < 0.01 * MASS
    truth = same.truth
    assert truth is not None
    for change in ([0.4, -0.3, 0.35, 0.015, -0.01, 0.012], [-0.2, 0.45, -0.4, -0.02, 0.018, 0.0]):
        ident = identify_payload(_static(recordings["box"], cal, np.array(change)),
                                 calibration=cal)
        assert any("offsets seem to have changed" in n for n in ident.notes), ident.notes
        st = ident.static_summary()
        assert abs(st["mass_kg"] - MASS) / st["mass_std_kg"] < 3.0
        u = torch.tensor(st["gravity_direction"], dtype=torch.float64)
        tc = (truth.com - (truth.com @ u) * u).numpy()
        err = np.abs(np.asarray(st["com_across_gravity_m"]) - tc)
        std = np.asarray(st["com_across_gravity_std_m"])
        assert (err < 3.0 * std + 1e-9).all(), (err, std)
        # the error the change makes is far above the same-zeroing std: the widening matters
        assert abs(st["mass_kg"] - MASS) > 3.0 * float(same.result.std[0])


def test_a_static_recording_without_calibration_asks_for_one(recordings: dict[str, Dataset]
                                                             ) -> None:
    still = _static(recordings["box"], recordings["calibration"])
    with pytest.raises(ValueError, match="--calibration"):
        identify_payload(still)
    # a freshly zeroed sensor (no offsets): the mass and the first moment across gravity
    ident = identify_payload(still, offsets=False)
    assert ident.static and ident.body == "effective"


def test_cli_prints_the_verdict(recordings: dict[str, Dataset], tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli import main
    from torch_payload.datasets import write_dataset

    art = _with_artefact(recordings["box"])
    paths = {}
    for name, d in (("art", art), ("cal", recordings["calibration"])):
        paths[name] = tmp_path / f"{name}.parquet"
        write_dataset(d.frame, d.metadata, paths[name])
    assert main(["identify", "--data", str(paths["art"]), "--calibration",
                 str(paths["cal"]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fit_quality"]["verdict_fired"] is True


def test_offsets_follow_what_the_motion_separates(recordings: dict[str, Dataset],
                                                  tmp_path: Path) -> None:
    """A Cartesian recording holds the tool's orientation and moves slowly: for the F/T
    sensor it is nearly static (the weights' wrench in one orientation), so the offsets
    are not told from the weight: shared with a calibration recording that turns the
    wrist, and without one the route asks for it."""
    path = tmp_path / "cart.parquet"
    generate_dataset(GenerationConfig(dataset="cartesian", trajectories=2, seed=21,
                                      payload=f"box:mass={MASS},size=0.1x0.1x0.1",
                                      noise="realistic"), path, progress=False)
    cart = read_dataset(path)
    ident = identify_payload(cart, calibration=recordings["calibration"])
    assert ident.motion is not None and not ident.motion.rotates and ident.static
    assert any("offsets not estimated from this recording" in n for n in ident.notes)
    assert ident.result.extra is not None  # the shared offsets, reported
    st = ident.static_summary()
    assert abs(st["mass_kg"] - MASS) / st["mass_std_kg"] < 3.0
    with pytest.raises(ValueError, match="--calibration"):
        identify_payload(cart)
    # the excitation turns the wrist: its own offsets
    full = identify_payload(recordings["box"], calibration=recordings["calibration"])
    assert full.motion is not None and full.motion.rotates
    assert full.motion.offset_inflation < 3.0
    # the output says which path it took
    assert any("offsets estimated from this recording" in n for n in full.notes)
    assert not any("offsets not estimated" in n for n in full.notes)


def _with_damping(ds: Dataset, per_kg: float) -> tuple[Dataset, torch.Tensor]:
    """The recording with a viscously damped body behind the sensor (every particle of
    gripper + payload pulled back by ``per_kg`` N s/m per kg of its velocity: a simulator's
    link damping), and that damping's 10 unknowns (phi's layout, DAMPING_NAMES)."""
    kin = _sensor_kinematics(default_urdf_path().read_text(), "base", "ft_frame")
    md = ds.metadata
    assert md.phi_gripper is not None and md.phi_payload is not None
    phi = torch.tensor(md.phi_gripper, dtype=torch.float64) + torch.tensor(
        md.phi_payload, dtype=torch.float64)
    beta = per_kg * phi  # damping density proportional to mass density
    f = ds.frame.copy()
    s = kin(*(torch.tensor(f[c].to_numpy(), dtype=torch.float64)
              for c in (Q_COLUMNS, QD_COLUMNS, QDD_COLUMNS)))
    zero = torch.zeros_like(s.v)
    f[WRENCH_COLUMNS] += (regressor(zero, s.w, s.v, zero) @ beta).numpy()
    return Dataset(f, md), beta


def test_a_damped_body_is_named_and_identified_with_the_payload(
        recordings: dict[str, Dataset]) -> None:
    """A misfit that a viscously damped body explains (Gazebo's link damping: the study's
    recordings) is named, identified beside phi, and the mass is as without it."""
    box = recordings["box"]
    damped, beta = _with_damping(box, per_kg=60.0)
    md = box.metadata
    assert md.phi_gripper is not None and md.phi_payload is not None
    mass = float(md.phi_gripper[0] + md.phi_payload[0])
    clean = identify_payload(box)
    ident = identify_payload(damped)
    assert ident.damping is not None
    assert any(n.startswith("misfit named: a force proportional to the sensor's velocity")
               for n in ident.notes)
    # the rigid fit's residual was many times the noise; the damped fit's is the noise's
    assert max(ident.damping.residual_rms_rigid[:3]) > 10 * max(
        ident.damping.residual_rms_damped[:3])
    fq = ident.fit_quality
    assert fq is not None and not fq.fired, fq.ratio
    # B within 2 % (the motion's velocities excite it well; noise sets the rest)
    assert ident.damping.values[0] == pytest.approx(float(beta[0]), rel=0.02)
    m = float(ident.parameters.mass)
    assert abs(m - mass) / float(ident.result.std[0]) < 3.0
    # the mass as close as without the damping: within 3 std of the clean estimate's std
    assert abs(m - float(clean.parameters.mass)) < 3.0 * float(clean.result.std[0]) + abs(
        float(clean.parameters.mass) - mass)
    d = json.loads(json.dumps(ident.to_dict()))
    assert d["damping"]["names"][0] == "damping_B" and len(d["damping"]["values"]) == 10
    assert identify_payload(box).damping is None  # nothing to explain: not tried


def test_a_misfit_the_damping_does_not_explain_is_left_to_the_verdict(
        recordings: dict[str, Dataset]) -> None:
    """The 0.3 Hz swing is not a damped body: no damping is adopted, the std is scaled."""
    ident = identify_payload(_with_artefact(recordings["box"]))
    assert ident.damping is None
    assert ident.fit_quality is not None and ident.fit_quality.fired


def test_an_imported_recording_carries_the_local_gravity_in_its_std(
        recordings: dict[str, Dataset]) -> None:
    """A static recording made under another gravity (9.78 m/s^2, the equator's): its mass
    is 0.3 % low, which the std of an imported recording covers (the local gravity's spread)
    and the std of the library's own simulation (its gravity is the model's) does not need."""
    cal = recordings["calibration"]
    still = _static(recordings["box"], cal)
    low = still.frame.copy()
    md = dataclasses.replace(still.metadata, kind="imported")
    assert md.phi_gripper is not None and md.phi_payload is not None
    kin = _sensor_kinematics(default_urdf_path().read_text(), "base", "ft_frame")
    q = torch.tensor(low[Q_COLUMNS].to_numpy(), dtype=torch.float64)  # the first pose
    s = kin(q, torch.zeros_like(q), torch.zeros_like(q))
    zero = torch.zeros_like(s.g)
    weight = regressor(zero, zero, zero, s.g * 9.78 / 9.81) @ (  # a lower gravity's weights
        torch.tensor(md.phi_gripper, dtype=torch.float64)
        + torch.tensor(md.phi_payload, dtype=torch.float64))
    noise = np.random.default_rng(5).normal(0.0, 1.0, (len(low), 6)) * np.array(
        [0.1] * 3 + [0.005] * 3)
    low[WRENCH_COLUMNS] = weight.numpy() + noise  # a zeroed sensor, FT 300 noise
    imported = Dataset(low, md)
    ident = identify_payload(imported, offsets=False)
    sim = identify_payload(Dataset(low, still.metadata), offsets=False)
    total = float((torch.tensor(md.phi_gripper) + torch.tensor(md.phi_payload))[0])
    m = float(ident.parameters.mass)
    assert m == pytest.approx(total * 9.78 / 9.81, rel=2e-3)
    assert abs(m - total) / float(ident.result.std[0]) < 3.0
    assert float(ident.result.std[0]) > 5 * float(sim.result.std[0])
    assert any("local gravity" in n for n in ident.notes)
    assert not any("local gravity" in n for n in sim.notes)
