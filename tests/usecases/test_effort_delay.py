"""The effort lag's estimate recovers the lag that a simulated unit's current loop has."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from torch_payload.datasets import EFFORT_COLUMNS, Dataset, read_dataset
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.sim import generate as generate_module
from torch_payload.sim.plant import PlantParameters
from torch_payload.usecases.effort_delay import (
    EffortDelay,
    estimate_effort_delay,
    shift_effort,
)

#: the lag given to the simulated units [s]: of the size of the few ms (either sign) that
#: the real UR10e's recordings show (benchmarks/real_ur10e.py, ablation)
LAG_S = 0.008
#: an excitation with a 1 kg payload
BASE = GenerationConfig(dataset="excitation", trajectories=1, seed=9, excitation_duration=12.0,
                        payload="box:mass=1.0,size=0.1x0.1x0.1", plant="perturbed")


def _record(tmp: Path, name: str, unit: PlantParameters, **changes: object) -> Dataset:
    """``BASE`` (with ``changes``) simulated on ``unit``, which make() does not draw."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(generate_module.PlantParameters, "make",
                   classmethod(lambda cls, kind="nominal", seed=0: unit))
        generate_dataset(dataclasses.replace(BASE, **changes),  # type: ignore[arg-type]
                         tmp / f"{name}.parquet", progress=False)
    return read_dataset(tmp / f"{name}.parquet")


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Dataset]:
    """The URDF's own robot with only the lag, noise-free; and the perturbed unit 6 (its
    links, friction, Stribeck, load-dependent friction, gains, ripple) with the lag and
    without it, realistic noise (the twins share every draw)."""
    tmp = tmp_path_factory.mktemp("delay")
    exact = PlantParameters(kind="perturbed", effort_delay_s=LAG_S)
    unit = dataclasses.replace(PlantParameters.make("perturbed", 6), effort_delay_s=LAG_S)
    return {
        "exact": _record(tmp, "exact", exact),
        "lag": _record(tmp, "lag", unit, noise="realistic"),
        "plain": _record(tmp, "plain", unit, noise="realistic",
                         plant_without=("effort_delay",)),
    }


@pytest.fixture(scope="module")
def estimates(recordings: dict[str, Dataset]) -> dict[str, EffortDelay]:
    return {k: estimate_effort_delay(v) for k, v in recordings.items()}


def test_recovers_the_lag_of_a_robot_the_model_describes(recordings: dict[str, Dataset],
                                                         estimates: dict[str, EffortDelay]
                                                         ) -> None:
    """Noise-free, the robot the model describes: the lag to 0.1 ms (an eightieth of the
    8 ms sample period; interpolating the 1 kHz torques and the 125 Hz efforts is what
    is left), with a std that says so."""
    assert recordings["exact"].metadata.extra["plant_true"]["effort_delay_s"] == LAG_S
    est = estimates["exact"]
    assert not est.at_bound
    assert abs(est.delay_s - LAG_S) < 1e-4, est
    assert est.z > 10
    assert est.rss_ratio < 0.1  # the shift explains nearly all that the model leaves


def test_the_lag_of_a_unit_as_its_twins_differ(recordings: dict[str, Dataset],
                                               estimates: dict[str, EffortDelay]) -> None:
    """On the perturbed unit with realistic noise, the effects the model lacks or has only
    nominally bias the estimate by a few ms (module docstring), the same with and without
    the lag: the difference of the twins is the lag, within 3 std of the two."""
    lag, plain = estimates["lag"], estimates["plain"]
    assert recordings["plain"].metadata.extra["plant_true"]["effort_delay_s"] == 0.0
    assert not lag.at_bound and not plain.at_bound
    diff = lag.delay_s - plain.delay_s
    assert abs(diff - LAG_S) < 3 * math.hypot(lag.std_s, plain.std_s), (lag, plain)


def test_shifting_back_undoes_the_lag(recordings: dict[str, Dataset],
                                      estimates: dict[str, EffortDelay]) -> None:
    """The noise-free lagged recording shifted back by its estimate has no lag left, and
    its efforts are nearer the lag-free robot's (its recorded torques) than before."""
    exact = recordings["exact"]
    back = shift_effort(exact, estimates["exact"].delay_s)
    assert len(back) < len(exact)  # the samples whose shifted time leaves the run are gone
    again = estimate_effort_delay(back)
    assert abs(again.delay_s) < 1e-4
    e = exact.frame[EFFORT_COLUMNS].to_numpy()
    eb = back.frame[EFFORT_COLUMNS].to_numpy()
    # the efforts shifted back equal those of LAG_S later, to the interpolation at 125 Hz
    t = exact.frame["t"].to_numpy()
    later = np.stack([np.interp(back.frame["t"].to_numpy() + LAG_S, t, e[:, j])
                      for j in range(6)], 1)
    assert np.abs(eb - later).max() < 0.02 * np.abs(e).max()
    assert not np.allclose(eb, e[:len(eb)])


def test_several_recordings_share_the_lag(recordings: dict[str, Dataset],
                                          estimates: dict[str, EffortDelay]) -> None:
    """Two recordings, each with its own unknowns: the two halves of one run give the lag
    together, with a std below the larger of theirs (noise-free, what is left is the
    interpolation's systematic error, so not below both); two runs of different lags give
    one between theirs."""
    exact = recordings["exact"]
    f = exact.frame
    halves = [Dataset(part.reset_index(drop=True), exact.metadata)
              for part in (f[f["t"] < 6.0], f[f["t"] >= 6.0])]
    one, two = (estimate_effort_delay(h) for h in halves)
    both = estimate_effort_delay(halves)
    assert abs(both.delay_s - LAG_S) < 1e-4
    assert min(one.delay_s, two.delay_s) - 1e-5 < both.delay_s < max(one.delay_s,
                                                                     two.delay_s) + 1e-5
    assert both.std_s < max(one.std_s, two.std_s)
    other = shift_effort(exact, -0.002)  # 2 ms more lag
    mixed = estimate_effort_delay([exact, other])
    assert estimates["exact"].delay_s < mixed.delay_s < estimate_effort_delay(other).delay_s


def test_refusals(recordings: dict[str, Dataset]) -> None:
    lag = recordings["exact"]
    with pytest.raises(ValueError, match="max_delay_s: expected a delay > 0 s"):
        estimate_effort_delay(lag, max_delay_s=0.0)
    with pytest.raises(ValueError, match="step_s: expected 0 < step <= max_delay_s"):
        estimate_effort_delay(lag, step_s=1.0)
    with pytest.raises(ValueError, match="recordings: expected at least one recording"):
        estimate_effort_delay([])
    with pytest.raises(ValueError, match="delay_s: expected a finite delay"):
        shift_effort(lag, math.nan)
    with pytest.raises(ValueError, match="leaves trajectory 0"):
        shift_effort(lag, 100.0)
    short = lag.frame[lag.frame["t"] < 0.2].reset_index(drop=True)
    with pytest.raises(ValueError, match="no trajectory long enough"):
        estimate_effort_delay(Dataset(short, lag.metadata))
    ur10e = Path(__file__).resolve().parents[2] / "urdf" / "ur10e.urdf"
    with pytest.raises(ValueError, match="another robot description"):
        estimate_effort_delay(lag, robot=ur10e, sensor_frame="tool0")
