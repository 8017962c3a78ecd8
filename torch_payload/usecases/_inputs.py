"""What every use case does with its inputs: read a recording, check that it was made with
the robot description given and that a calibration recording holds no payload, write JSON
that is strict (no NaN)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from torch_payload.datasets import Dataset, read_dataset, robot_hash

__all__ = ["as_dataset", "check_gripper_only", "check_robot", "json_safe", "lacks_signal"]


def as_dataset(data: Dataset | pd.DataFrame | str | Path, name: str) -> Dataset:
    """``data`` as a :class:`~torch_payload.datasets.Dataset` (read when it is a path)."""
    if isinstance(data, Dataset):
        return data
    if isinstance(data, pd.DataFrame):
        raise TypeError(f"{name}: pass a Dataset (read_dataset) or a path; a bare DataFrame "
                        "has no sample rate or metadata — wrap it as Dataset(frame, metadata)")
    return read_dataset(data)


def check_robot(ds: Dataset, text: str, name: str) -> None:
    """Refuse a recording made with another robot description than the URDF ``text``."""
    if ds.metadata.robot_hash != robot_hash(text):
        raise ValueError(
            f"{name}: the recording was made with another robot description (hash "
            f"{ds.metadata.robot_hash[:12]}…) than the one given ({robot_hash(text)[:12]}…); "
            "pass the URDF it was recorded with (--robot)")


def payload_mass(ds: Dataset) -> float | None:
    """The payload mass [kg] that ``ds``'s metadata records (``phi_payload[0]``, or an
    imported recording's ``extra["payload_mass"]``), or ``None`` where it names none."""
    md = ds.metadata
    if md.phi_payload is not None:
        return float(md.phi_payload[0])
    mass = md.extra.get("payload_mass")
    return float(mass) if isinstance(mass, int | float) and not isinstance(mass, bool) else None


def check_gripper_only(**recordings: Dataset | None) -> None:
    """Refuse a calibration recording (keyword: its argument's name, e.g.
    ``calibration=``, ``reference_calibration=``; ``None``: not given) whose metadata says
    that it holds a payload: the robot-alone model calibrated on it would take the payload
    for part of the gripper (or of the links) and the payload would come out near zero.

    Raises:
        ValueError: ``--NAME FILE: the recording holds a payload ...``, saying what to pass.
    """
    for name, ds in recordings.items():
        if ds is None:
            continue
        mass = payload_mass(ds)
        if mass is None or not mass > 0:
            continue
        flag = "--" + name.replace("_", "-")
        where = f" {ds.path}" if ds.path is not None else ""
        raise ValueError(
            f"{flag}{where}: the recording holds a payload (its metadata: {mass:g} kg); a "
            "calibration recording must be of the gripper (robot) alone: pass the "
            "recording made without the payload")


def lacks_signal(ds: Dataset, signal: str) -> bool:
    """Whether ``signal`` (``"wrench"`` or ``"effort"``) was imported without a source: its
    columns are zeros (``extra["<signal>_source"]`` starts with ``none``)."""
    return str(ds.metadata.extra.get(f"{signal}_source", "")).startswith("none")


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float (a segment without payload has no errors) as None,
    so that ``json.dumps`` writes strict JSON (null, not NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    return x
