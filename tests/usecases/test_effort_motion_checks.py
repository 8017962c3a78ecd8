"""The effort route's checks of the motions it is given: a robot-alone recording must move
each joint that the payload recording moves (a share of its travel,
``check_calibration_covers``), and a payload mass that the motion does not identify, with a
std above a tenth of the arm's mass, is refused (``_refuse_unidentified_mass``)."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from torch_payload.datasets import Q_COLUMNS, Dataset, read_dataset
from torch_payload.sim import GenerationConfig, default_urdf_path, generate_dataset
from torch_payload.usecases._inputs import (
    COVER_RAD,
    COVER_SHARE,
    MOVES_RAD,
    arm_mass,
    check_calibration_covers,
)
from torch_payload.usecases.identify import (
    UNIDENTIFIED_MASS_SHARE,
    Z_WARN,
    _refuse_unidentified_mass,
)


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    path = tmp_path_factory.mktemp("covers") / "rec.parquet"
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=3,
                                      excitation_duration=1.0), path, progress=False)
    return read_dataset(path)


def _with_travel(base: Dataset, travel: list[float]) -> Dataset:
    """``base`` with joint j sweeping exactly ``travel[j]`` rad (what the check reads)."""
    frame = base.frame.copy()
    s = np.linspace(0.0, 1.0, len(frame))
    for c, t in zip(Q_COLUMNS, travel, strict=True):
        frame[c] = 0.3 + t * s
    return Dataset(frame, base.metadata)


def test_a_calibration_that_covers_the_motion_passes(base: Dataset) -> None:
    data = _with_travel(base, [1.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    check_calibration_covers(data, data)
    # just the share of each joint's travel; a joint the data holds still needs nothing
    cal = _with_travel(base, [1.001 * COVER_SHARE, 2.002 * COVER_SHARE, 1.0, 1.0, 1.0, 0.0])
    check_calibration_covers(_with_travel(base, [1.0, 2.0, 1.0, 1.0, 1.0, 0.5 * MOVES_RAD]),
                             cal)


def test_a_joint_held_still_in_the_calibration_is_named(base: Dataset) -> None:
    data = _with_travel(base, [1.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    cal = _with_travel(base, [1.0, 0.0, 0.9 * COVER_SHARE, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"^--calibration: expected .* found "
                       r"J2 0\.00 of 2\.00 rad, J3 0\.23 of 1\.00 rad of travel: "):
        check_calibration_covers(data, cal)
    # the joint that the data moves too little to count is not asked of the calibration
    check_calibration_covers(_with_travel(base, [1.0, 0.5 * MOVES_RAD, 0.0, 1.0, 1.0, 1.0]),
                             _with_travel(base, [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]))


def _result(mass: float, std: float) -> SimpleNamespace:
    """What the check reads of an identification result."""
    return SimpleNamespace(parameters=SimpleNamespace(mass=torch.tensor(mass)),
                           std=torch.tensor([std] + [0.0] * 9))


def test_a_mass_the_motion_does_not_identify_is_refused(base: Dataset) -> None:
    text = default_urdf_path().read_text()
    arm = arm_mass(text, "base", "ft_frame")
    assert 15 < arm < 25  # the UR5's moving links, ~18 kg (not the gripper behind the sensor)
    big = 1.5 * UNIDENTIFIED_MASS_SHARE * arm
    held = _with_travel(base, [1.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    with pytest.raises(ValueError, match=r"^--data: expected a motion that identifies the "
                       r"payload's mass, found -2\.\d+ \+- 2\.\d+ kg .* with J2, J3, J4, "
                       r"J6 held still: record a motion"):
        _refuse_unidentified_mass(_result(-0.8 * big, big), text, "base", "ft_frame", held)
    # answered: a mass that stands out of its std, however wide, and a payload-free run
    # whose std is small (its mass near zero is the answer)
    _refuse_unidentified_mass(_result(1.01 * Z_WARN * big, big), text, "base", "ft_frame",
                              held)
    small = 0.9 * UNIDENTIFIED_MASS_SHARE * arm
    _refuse_unidentified_mass(_result(0.5 * small, small), text, "base", "ft_frame", held)


def test_a_long_travel_asks_a_radian_of_the_calibration(base: Dataset) -> None:
    """A log that turns J1 through 8 rad is covered by a calibration that sweeps it through
    COVER_RAD, not a quarter of 8 rad."""
    data = _with_travel(base, [8.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    check_calibration_covers(data, _with_travel(base, [1.001 * COVER_RAD, 1, 1, 1, 1, 1]))
    with pytest.raises(ValueError, match=r"found J1 0\.90 of 8\.00 rad of travel"):
        check_calibration_covers(data, _with_travel(base, [0.9 * COVER_RAD, 1, 1, 1, 1, 1]))


def test_an_online_stream_says_when_the_mass_is_not_identified(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """identify-online is not refused at the end of a stream: its notes say it. A
    payload-free stream's mass is near zero, an answer, unless the std's scale is made 0."""
    import torch_payload.usecases.identify as ident
    from torch_payload.usecases.online import run_online

    paths = {}
    for name, seed in (("cal", 3), ("data", 4)):
        paths[name] = tmp_path / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=seed,
                                          excitation_duration=4.0, noise="realistic"),
                         paths[name], progress=False)

    def said() -> bool:
        run = run_online(paths["data"], calibration=paths["cal"], source="effort")
        return any("does not identify the payload's mass" in n for n in run.notes)

    assert not said()
    monkeypatch.setattr(ident, "UNIDENTIFIED_MASS_SHARE", 0.0)
    assert said()


def test_a_calibration_made_beforehand_is_checked_against_the_stream(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A robot-alone excitation of a sixth of the amplitude calibrates (its joints move)
    but covers too little of a full excitation's travel: run_online refuses it, given as a
    file or as the Calibration made from it (which keeps the travel)."""
    import dataclasses

    from torch_payload.sim import TrajectoryPlanner
    from torch_payload.usecases.online import calibrate, run_online

    plan = TrajectoryPlanner.plan_excitation

    def small(self: TrajectoryPlanner, *args: object, **kw: object) -> object:
        tr = plan(self, *args, **kw)
        return dataclasses.replace(tr, a=tr.a / 6, b=tr.b / 6)

    cal, data = tmp_path / "small.parquet", tmp_path / "data.parquet"
    monkeypatch.setattr(TrajectoryPlanner, "plan_excitation", small)
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=61,
                                      noise="realistic", excitation_duration=6.0), cal,
                     progress=False)
    monkeypatch.undo()
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=4,
                                      excitation_duration=4.0, noise="realistic"), data,
                     progress=False)
    made = calibrate(cal)
    assert made.joint_travel is not None and made.friction is not None
    for given, named in ((cal, f"--calibration {cal}: "), (made, "--calibration: ")):
        with pytest.raises(ValueError, match=f"^{re.escape(named)}expected a robot-alone"):
            run_online(data, calibration=given, source="effort")
    # the F/T route does not use the robot model: not asked
    run_online(data, calibration=made, source="wrench")
