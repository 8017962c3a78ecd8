"""The perturbed plant's current-loop lag: the recorded effort is the torque of earlier."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from torch_payload.datasets import EFFORT_COLUMNS, read_dataset
from torch_payload.sim import GenerationConfig, RobotDescription, Simulator, generate_dataset
from torch_payload.sim import generate as generate_module
from torch_payload.sim.plant import EFFECTS, PlantParameters
from torch_payload.sim.simulator import Recording
from torch_payload.sim.trajectories import TrajectoryPlanner


def test_recorded_effort_is_the_gained_torque_of_earlier() -> None:
    """On a smooth torque known at 1 kHz: the reading at t is gain x torque(t - delay); a
    sample before the first step holds the first value; without a delay the rows at the
    recording times come back bit for bit."""
    h = 1e-3
    steps = np.arange(2001) * h
    torque = np.stack([np.sin(2 * np.pi * (0.5 + j) * steps) + j for j in range(6)], 1)
    t = steps[::8]
    gain = (0.9, 1.0, 1.1, 0.95, 1.05, 1.2)
    unit = PlantParameters(kind="perturbed", torque_gain=gain, effort_delay_s=0.0073)
    got = unit.recorded_effort(t, steps, torque)
    want = np.stack([np.sin(2 * np.pi * (0.5 + j) * (t - 0.0073)) + j for j in range(6)], 1)
    want[t < 0.0073] = torque[0]
    # linear interpolation between 1 ms steps of a sine of at most 5.5 Hz:
    # error <= (2 pi f)^2 h^2 / 8 = 1.5e-4
    np.testing.assert_allclose(got, want * np.asarray(gain), rtol=0, atol=2e-4)
    plain = dataclasses.replace(unit, effort_delay_s=0.0)
    np.testing.assert_array_equal(plain.recorded_effort(t, steps, torque),
                                  torque[::8] * np.asarray(gain))


def test_units_draw_no_lag_and_without_removes_a_set_one() -> None:
    """make() draws no lag (not confirmed on the real UR10e, the module docstring) and
    leaves every other effect as it was; a lag set on a unit is what ``without`` resets."""
    assert all(PlantParameters.make("perturbed", s).effort_delay_s == 0.0 for s in range(5))
    assert PlantParameters.make("nominal").effort_delay_s == 0.0
    assert EFFECTS["effort_delay"] == ("effort_delay_s",)
    unit = dataclasses.replace(PlantParameters.make("perturbed", 3), effort_delay_s=0.004)
    assert unit.without(("effort_delay",)).effort_delay_s == 0.0
    assert unit.without(("effort_delay",)).torque_gain == unit.torque_gain
    assert unit.without(("motor_gain",)).effort_delay_s == 0.004


@pytest.fixture(scope="module")
def twin_runs(robot: RobotDescription) -> tuple[PlantParameters, Recording, Recording]:
    """One perturbed unit's trajectory recorded at the physics rate, with its lag set to 5
    physics steps and without it."""
    unit = dataclasses.replace(PlantParameters.make("perturbed", 2), effort_delay_s=0.005)
    runs = []
    for u in (unit, unit.without(("effort_delay",))):
        sim = Simulator(robot, None, record_rate_hz=1000.0, plant=u)
        planner = TrajectoryPlanner(sim.plant, "cartesian")
        rng = np.random.default_rng(11)
        runs.append(sim.run(planner.plan_line(planner.start_configuration(rng), rng)))
    return unit, runs[0], runs[1]


def test_the_lag_moves_the_effort_only(twin_runs: tuple[PlantParameters, Recording, Recording]
                                       ) -> None:
    """Motion and wrench are the same with and without the lag (it is in the reading, not
    in the physics); the effort is the other's, 5 samples later at 1 kHz, to rounding."""
    _unit, lag, plain = twin_runs
    for name in ("t", "q", "qd", "qdd", "wrench"):
        np.testing.assert_array_equal(getattr(lag, name), getattr(plain, name))
    e, e0 = lag.effort, plain.effort
    assert np.abs(e - e0).max() > 1e-3 * np.abs(e0).max()  # the lag shows
    np.testing.assert_allclose(e[5:], e0[:-5], rtol=0, atol=1e-9 * np.abs(e0).max())
    np.testing.assert_allclose(e[:5], np.broadcast_to(e0[0], (5, 6)), rtol=0,
                               atol=1e-9 * np.abs(e0).max())


def test_metadata_records_the_lag_and_without_removes_it(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    unit = dataclasses.replace(PlantParameters.make("perturbed", 5), effort_delay_s=0.006)
    monkeypatch.setattr(generate_module.PlantParameters, "make",
                        classmethod(lambda cls, kind="nominal", seed=0: unit))
    cfg = GenerationConfig(dataset="excitation", trajectories=1, seed=4,
                           excitation_duration=3.0, payload="none", plant="perturbed",
                           plant_seed=5)
    generate_dataset(cfg, tmp_path / "lag.parquet", progress=False)
    generate_dataset(dataclasses.replace(cfg, plant_without=("effort_delay",)),
                     tmp_path / "plain.parquet", progress=False)
    lag, plain = read_dataset(tmp_path / "lag.parquet"), read_dataset(tmp_path / "plain.parquet")
    assert lag.metadata.extra["plant_true"]["effort_delay_s"] == 0.006
    assert plain.metadata.extra["plant_true"]["effort_delay_s"] == 0.0
    assert plain.metadata.extra["plant_without"] == ["effort_delay"]
    cols = [c for c in lag.frame.columns if c not in EFFORT_COLUMNS]
    assert lag.frame[cols].equals(plain.frame[cols])
    assert not lag.frame[EFFORT_COLUMNS].equals(plain.frame[EFFORT_COLUMNS])
