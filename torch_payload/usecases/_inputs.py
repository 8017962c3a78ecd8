"""What every use case does with its inputs: read a recording, check that it was made with
the robot description given and that a calibration recording holds no payload, write JSON
that is strict (no NaN)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from torch_payload.datasets import Dataset, read_dataset, robot_hash

__all__ = ["COVER_RAD", "COVER_SHARE", "MOVES_RAD", "arm_mass", "as_dataset",
           "check_calibration_covers", "check_gripper_only", "check_robot", "joint_travel",
           "json_safe", "lacks_signal", "robot_alone"]

#: A joint moves in a recording when its angle travels at least this far [rad] (max - min
#: over the whole recording): a joint held still is far below it (the real UR10e's
#: joint-by-joint runs: <= 3e-3 rad on the joints they hold), an excitation far above
#: (1.8-3.2 rad on J2).
MOVES_RAD: float = 0.1
#: ... and a calibration covers a joint that the payload recording moves when its angle
#: travels at least this share of the payload recording's, or :data:`COVER_RAD`. On the
#: real UR10e the eight payload-free runs cover the pair's loaded run at a share of 0.41 or
#: more (J1 of the 5-harmonic run, whose calibration also covers J2 least, 0.65, and gave
#: the largest miss with a reference, +3.4 %); the joint-by-joint runs as the calibration
#: give 0.80 +- 0.54 kg for 2.805 kg (z -3.7), two stds of 6 and 73 kg, three within 6 %
#: (``benchmarks/real_ur10e.py``, the check switched off): the robot model has seen those
#: joints at one angle, and its std need not know it.
COVER_SHARE: float = 0.25
#: ... a travel [rad] that covers whatever the payload recording does: a joint swept
#: through a radian has shown its friction and drive gain (an assumption; it keeps a long
#: log that turns a joint several times from asking the calibration to do the same).
COVER_RAD: float = 1.0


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


def robot_alone(calibration: Dataset | str | Path, text: str) -> Dataset:
    """The robot-alone recording ``calibration`` (``--calibration``) as a dataset, checked
    to be of the robot ``text`` (:func:`check_robot`) and to hold no payload
    (:func:`check_gripper_only`)."""
    ds = as_dataset(calibration, "calibration")
    check_robot(ds, text, "calibration")
    check_gripper_only(calibration=ds)
    return ds


def joint_travel(ds: Dataset) -> np.ndarray:
    """``(6,)`` [rad] each joint's travel in ``ds`` (max - min of its angle; 0 when empty)."""
    from torch_payload.datasets import Q_COLUMNS

    q = ds.frame[list(Q_COLUMNS)].to_numpy("float64")
    return q.max(0) - q.min(0) if len(q) else np.zeros(len(Q_COLUMNS))


def arm_mass(text: str, base: str, sensor: str) -> float:
    """The moving arm's mass [kg]: the URDF ``text``'s links on the path from ``base`` to
    ``sensor`` (those behind the sensor, the gripper and payload, not)."""
    from torch_payload.description.urdf import read_urdf

    model = read_urdf(text)
    return float(sum(i.mass for j in model.path(base, sensor)
                     if (i := model.inertials.get(j.child)) is not None))


def check_calibration_covers(ds: Dataset, cal: Dataset | Sequence[float]) -> None:
    """Refuse a robot-alone recording ``cal`` (``--calibration``; or its joints' travel,
    :func:`joint_travel`, as a calibration made from it keeps it) that holds still a joint
    the payload recording ``ds`` moves (:data:`MOVES_RAD`, :data:`COVER_SHARE`,
    :data:`COVER_RAD`): the robot model calibrated on it knows that joint's friction, drive
    gain and the arm's weight on it at one angle only, and the payload's torques come out
    of what it then mispredicts (with a std that does not know it).

    Raises:
        ValueError: ``--calibration FILE: expected a robot-alone motion that moves each
            joint the payload recording moves ..., found J2 0.00 of 2.81 rad ... of travel
            (the payload recording FILE): ...``, saying what to record.
    """
    data = joint_travel(ds)
    own = joint_travel(cal) if isinstance(cal, Dataset) else np.asarray(cal, dtype=np.float64)
    short = [j for j in range(len(data)) if data[j] >= MOVES_RAD
             and not own[j] >= min(COVER_SHARE * data[j], COVER_RAD)]
    if not short:
        return
    where = f" {cal.path}" if isinstance(cal, Dataset) and cal.path is not None else ""
    of = f" (the payload recording {ds.path})" if ds.path is not None else ""
    joints = ", ".join(f"J{j + 1} {own[j]:.2f} of {data[j]:.2f} rad" for j in short)
    raise ValueError(
        f"--calibration{where}: expected a robot-alone motion that moves each joint the "
        f"payload recording moves (at least {100 * COVER_SHARE:g} % of its travel or "
        f"{COVER_RAD:g} rad), found {joints} of travel{of}: a robot model calibrated there "
        "knows those joints at one angle only; record the robot alone over the payload "
        "recording's motion")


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
