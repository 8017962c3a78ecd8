"""check_calibration_covers: a robot-alone recording must move each joint that the payload
recording moves (a share of its travel), or the effort route refuses it."""

from __future__ import annotations

import numpy as np
import pytest

from torch_payload.datasets import Q_COLUMNS, Dataset, read_dataset
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases._inputs import COVER_SHARE, MOVES_RAD, check_calibration_covers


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
    with pytest.raises(ValueError, match=r"^--reference-calibration: expected .* found "
                       r"J2 0\.00 of 2\.00 rad, J3 0\.23 of 1\.00 rad of travel: "):
        check_calibration_covers(data, cal, "reference_calibration")
    # the joint that the data moves too little to count is not asked of the calibration
    check_calibration_covers(_with_travel(base, [1.0, 0.5 * MOVES_RAD, 0.0, 1.0, 1.0, 1.0]),
                             _with_travel(base, [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]))
