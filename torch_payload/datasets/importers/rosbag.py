"""The ``rosbag`` format: ROS 1 bags (``.bag``) and ROS 2 bags (a bag folder, or one of its
``.db3`` / ``.mcap`` storage files) read directly (:func:`read_rosbag`), with the pure-Python
`rosbags <https://pypi.org/project/rosbags/>`_ package (``pip install torch_payload[ros]``;
imported when a bag is read, not with :mod:`torch_payload.datasets`).

The joint states (``sensor_msgs/JointState``) and the wrench
(``geometry_msgs/WrenchStamped``) are found by message type, or named by topic. Each
message is timed by its header stamp (``sec + 1e-9 nanosec``, as the ``ros`` format reads
``header.stamp.sec`` / ``header.stamp.nanosec`` columns), or with ``time_source="receive"``
by the bag's receive time (the time ``rosbag record`` wrote it: what CSV exports with one
``Time`` column, such as the published study's, carry), and the joint states go through
the same long-form reading as the CSV export (:func:`~torch_payload.datasets.importers.ros.
read_ros_joint_states_csv`): a bag and the CSV export of the same recording give the same
streams, and so the same dataset, to the sample. Messages name the bag, the topic and the
message's number in its topic (``x.bag:/joint_states ... at message 17``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from torch_payload.datasets.errors import DatasetError
from torch_payload.datasets.importers._core import (
    JointStream,
    WrenchStream,
    _Array,
    _check_clock,
    _drop_repeats,
)
from torch_payload.datasets.importers.ros import _long_form_stream

__all__ = ["JOINT_STATE_TYPE", "TIME_SOURCES", "WRENCH_TYPE", "read_rosbag"]

#: The message types looked for (ROS 2 spelling; ROS 1's ``sensor_msgs/JointState`` is the
#: same type: :mod:`rosbags` names both ``pkg/msg/Name``).
JOINT_STATE_TYPE: Final = "sensor_msgs/msg/JointState"
WRENCH_TYPE: Final = "geometry_msgs/msg/WrenchStamped"
#: The conventional joint-state topic, preferred when several topics carry joint states
#: (a gripper driver often publishes its own next to the arm's).
_JOINT_STATES_TOPIC: Final = "/joint_states"
_WRENCH_FIELDS: Final = ("wrench.force.x", "wrench.force.y", "wrench.force.z",
                         "wrench.torque.x", "wrench.torque.y", "wrench.torque.z")
_INSTALL: Final = "pip install torch_payload[ros]"
#: How messages are timed: ``header`` (the publisher's stamp: when the sample was taken)
#: or ``receive`` (when the bag recorder received it: a CSV export's ``Time``).
TIME_SOURCES: Final = ("header", "receive")


def _msgtype(name: str) -> str:
    """A message type in :mod:`rosbags`' spelling: ``pkg/Name`` -> ``pkg/msg/Name``."""
    parts = name.strip("/").split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else "/".join(parts)


def _open_path(path: Path) -> tuple[Path, bool, str | None]:
    """(what to open, whether it is a ROS 2 bag, a note) for the ``--input`` given."""
    if not path.exists():
        raise DatasetError(f"rosbag {str(path)!r}: no such file or folder; refused: pass a"
                           f" ROS 1 .bag file, a ROS 2 bag folder, or its .db3 / .mcap file")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise DatasetError(
                f"rosbag {str(path)!r}: a folder without metadata.yaml is not a ROS 2 bag;"
                f" refused: pass the bag folder that ros2 bag record wrote (with its"
                f" metadata.yaml), its .db3 / .mcap file, or a ROS 1 .bag file")
        return path, True, None
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return path, False, None
    if suffix in (".db3", ".mcap"):
        # the storage file of a bag folder: read the folder, whose metadata.yaml says how
        # (compression, split files); a storage file on its own is read as it is
        if (path.parent / "metadata.yaml").is_file():
            return (path.parent, True,
                    f"read the ROS 2 bag folder {str(path.parent)!r} that holds {path.name}")
        return path, True, None
    raise DatasetError(f"rosbag {str(path)!r}: expected a ROS 1 .bag file, a ROS 2 bag folder"
                       f" or its .db3 / .mcap file, got a {suffix or 'suffix-less'} file;"
                       f" refused: for a CSV export use --format ros")


def _pick_topic(topics: dict[str, str], counts: dict[str, int], msgtype: str,
                given: str | None, flag: str, source: str, notes: list[str], *,
                prefer: str | None = None) -> str | None:
    """The topic to read for ``msgtype``: ``given``, or the only one of that type (or
    ``prefer`` among several); ``None`` when there is none."""
    listing = ", ".join(f"{t} ({topics[t]}, {counts[t]} messages)" for t in sorted(topics))
    if given is not None:
        name = given if given.startswith("/") or given in topics else f"/{given}"
        if name not in topics:
            raise DatasetError(f"{flag} {given}: no such topic in the bag {source!r}; its topics:"
                               f" {listing or 'none'}; refused: name one of them")
        if _msgtype(topics[name]) != msgtype:
            raise DatasetError(f"{flag} {given}: the topic carries {topics[name]}, expected"
                               f" {msgtype} (bag {source!r}); refused: name a topic of that"
                               f" type")
        return name
    found = sorted(t for t, ty in topics.items() if _msgtype(ty) == msgtype)
    if len(found) > 1:
        if prefer in found:
            notes.append(f"read {prefer}; other {msgtype} topics left out:"
                         f" {', '.join(t for t in found if t != prefer)} ({flag} picks one)")
            return prefer
        raise DatasetError(f"bag {source!r}: {len(found)} topics carry {msgtype}"
                           f" ({', '.join(found)}); refused: pick one with {flag} TOPIC")
    return found[0] if found else None


def _stamp(header: Any) -> float:
    """A header stamp [s]: ``sec + 1e-9 nanosec`` (the ``ros`` CSV reader's sum)."""
    stamp = header.stamp
    return float(np.float64(stamp.sec) + 1e-9 * np.float64(stamp.nanosec))


def _times(stamps: list[float], received: list[int], source: str, notes: list[str],
           time_source: str = "header") -> _Array:
    """Header stamps [s], or the bag's receive times where no message was stamped (or
    ``time_source="receive"``: as a CSV export of the bag's receive times reads them, the
    nanoseconds over 1e9)."""
    if time_source == "receive":
        # ns / 1e9 is correctly rounded (both exact in float64): the double that a CSV's
        # decimal "127.562" parses to, where ns * 1e-9 may be an ulp off
        return np.asarray(received, dtype=np.float64) / 1e9
    t = np.asarray(stamps, dtype=np.float64)
    if len(t) and not t.any():
        notes.append(f"{source}: every header stamp is zero; timed by the bag's receive"
                     f" times instead")
        return np.asarray(received, dtype=np.float64) * 1e-9
    return t


def _array(values: Sequence[float] | npt.NDArray[Any], n: int, field: str, index: int,
           source: str) -> _Array | None:
    """A JointState array of ``n`` values, ``None`` when empty (not published)."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return None
    if a.shape != (n,):
        raise DatasetError(f"joint states {source!r}: message {index} has {n} joint names but"
                           f" {a.size} {field} values; refused: a JointState's {field} is"
                           f" empty or has one value per name")
    return a


def _joint_stream(messages: Iterable[tuple[int, Any]], source: str, notes: list[str],
                  time_source: str = "header") -> JointStream:
    """Long-form rows (one per joint per message) of JointState messages."""
    stamps: list[float] = []
    received: list[int] = []
    names: list[str] = []
    rows: list[tuple[float, float, float]] = []
    lines: list[int] = []
    has_vel = has_eff = False
    for index, (when, msg) in enumerate(messages, start=1):
        n = len(msg.name)
        pos = _array(msg.position, n, "position", index, source)
        if pos is None:
            if n:
                raise DatasetError(f"joint states {source!r}: message {index} names {n}"
                                   f" joints but gives no positions; refused")
            continue
        if not np.isfinite(pos).all():
            raise DatasetError(f"joint states {source!r}: message {index} has a position that"
                               f" is not a finite number ({pos.tolist()}); refused: drop or"
                               f" repair that message")
        vel = _array(msg.velocity, n, "velocity", index, source)
        eff = _array(msg.effort, n, "effort", index, source)
        has_vel |= vel is not None
        has_eff |= eff is not None
        stamp = _stamp(msg.header)
        for k, name in enumerate(msg.name):
            stamps.append(stamp)
            received.append(when)
            names.append(str(name).strip())
            rows.append((float(pos[k]), np.nan if vel is None else float(vel[k]),
                         np.nan if eff is None else float(eff[k])))
            lines.append(index)
    if not rows:
        raise DatasetError(f"joint states {source!r}: no messages with joint positions;"
                           f" refused: record the robot's joint states")
    t = _times(stamps, received, source, notes, time_source)
    values = np.asarray(rows, dtype=np.float64)
    keep = [0] + ([1] if has_vel else []) + ([2] if has_eff else [])
    return _long_form_stream(
        t, np.asarray(names, dtype=object), np.ascontiguousarray(values[:, keep]),
        np.asarray(lines, dtype=np.int64), source, velocity=has_vel, effort=has_eff,
        effort_source=f"ROS JointState effort (bag topic {source.rsplit(':', 1)[-1]})",
        record="message", notes=notes)


def _wrench_stream(messages: Iterable[tuple[int, Any]], source: str, notes: list[str],
                   time_source: str = "header") -> WrenchStream:
    what = "wrench stream"
    stamps: list[float] = []
    received: list[int] = []
    values: list[tuple[float, ...]] = []
    for when, msg in messages:
        f, tau = msg.wrench.force, msg.wrench.torque
        stamps.append(_stamp(msg.header))
        received.append(when)
        values.append((f.x, f.y, f.z, tau.x, tau.y, tau.z))
    if not values:
        raise DatasetError(f"{what} {source!r}: the topic has no messages; refused: record the"
                           f" F/T sensor, or --no-wrench for an efforts-only recording")
    t = _times(stamps, received, source, notes, time_source)
    w = np.asarray(values, dtype=np.float64)
    lines = np.arange(1, len(t) + 1, dtype=np.int64)
    if not np.isfinite(w).all():
        i = int(np.flatnonzero(~np.isfinite(w).all(axis=1))[0])
        raise DatasetError(f"{what} {source!r}: message {i + 1} has a value that is not a"
                           f" finite number ({w[i].tolist()}); refused: drop or repair it")
    _check_clock(t, lines, source, what, record="message")
    keep = _drop_repeats(t, [w], lines, source, what, [], record="message")
    return WrenchStream(t=t[keep], wrench=w[keep], lines=lines[keep], source=source,
                        columns=_WRENCH_FIELDS, record="message")


def read_rosbag(
    path: str | os.PathLike[str],
    *,
    joint_states_topic: str | None = None,
    wrench_topic: str | None = None,
    need_wrench: bool = True,
    time_source: str = "header",
) -> tuple[JointStream, WrenchStream | None]:
    """Read the joint states and the wrench of a ROS 1 or ROS 2 bag.

    Args:
        path: a ROS 1 ``.bag`` file; a ROS 2 bag folder (with ``metadata.yaml``), or its
            ``.db3`` / ``.mcap`` storage file (then the folder is read, when it is one).
        joint_states_topic: the ``sensor_msgs/JointState`` topic; default: the only topic
            of that type (``/joint_states`` among several).
        wrench_topic: the ``geometry_msgs/WrenchStamped`` topic (the F/T sensor in its
            measurement frame, torque about its origin, any sign convention: see
            :attr:`~torch_payload.datasets.importers.ImportOptions.wrench_sign`); default:
            the only topic of that type.
        need_wrench: refuse a bag without a wrench topic (``False``: return ``None`` for
            it, when the wrench comes from elsewhere or is not recorded).
        time_source: ``"header"`` (default: each message's header stamp, when the sample
            was taken) or ``"receive"`` (the bag's receive time, what a CSV export with one
            ``Time`` column carries: then the bag gives the export's dataset to the sample).

    Returns:
        The joint stream (every joint of the messages, arm and gripper: ``build_dataset``
        keeps the URDF's; times from the header stamps [s]) and the wrench stream (or
        ``None``).

    Raises:
        DatasetError: ``rosbags`` missing (the message says how to install it), an
            unreadable bag, a topic missing, ambiguous or of another type, a message whose
            arrays do not match its names, a clock that runs backwards (naming the message).
    """
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise DatasetError(f"--format rosbag: reading ROS bags needs the rosbags package,"
                           f" which is not installed; refused: {_INSTALL}") from None

    if time_source not in TIME_SOURCES:
        raise DatasetError(f"--bag-time: expected one of {', '.join(TIME_SOURCES)}, got"
                           f" {time_source!r}")
    given = Path(path)
    open_at, is2, opened_note = _open_path(given)
    notes: list[str] = [] if opened_note is None else [opened_note]
    source = str(given)
    store = get_typestore(Stores.ROS2_HUMBLE if is2 else Stores.ROS1_NOETIC)
    try:
        with AnyReader([open_at], default_typestore=store) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            counts = {t: sum(c.msgcount for c in reader.connections if c.topic == t)
                      for t in topics}
            js_topic = _pick_topic(topics, counts, JOINT_STATE_TYPE, joint_states_topic,
                                   "--joint-states-topic", source, notes,
                                   prefer=_JOINT_STATES_TOPIC)
            w_topic = _pick_topic(topics, counts, WRENCH_TYPE, wrench_topic, "--wrench-topic",
                                  source, notes)
            listing = ", ".join(f"{t} ({topics[t]})" for t in sorted(topics)) or "none"
            if js_topic is None:
                raise DatasetError(f"bag {source!r}: no {JOINT_STATE_TYPE} topic (its topics:"
                                   f" {listing}); refused: record the joint states, or name"
                                   f" their topic with --joint-states-topic")
            if w_topic is None and need_wrench:
                raise DatasetError(f"bag {source!r}: no {WRENCH_TYPE} topic (its topics:"
                                   f" {listing}); refused: name it with --wrench-topic, give"
                                   f" the wrench as a CSV (--wrench FILE), or --no-wrench for"
                                   f" an efforts-only recording")

            def read(topic: str) -> list[tuple[int, Any]]:
                conns = [c for c in reader.connections if c.topic == topic]
                return [(when, reader.deserialize(raw, con.msgtype))
                        for con, when, raw in reader.messages(connections=conns)]

            # the wrench first: its notes join the joint stream's, which the metadata keeps
            if time_source == "receive":
                notes.append("messages timed by the bag's receive times (--bag-time"
                             " receive), not their header stamps")
            wrench = (None if w_topic is None
                      else _wrench_stream(read(w_topic), f"{source}:{w_topic}", notes,
                                          time_source))
            joints = _joint_stream(read(js_topic), f"{source}:{js_topic}", notes, time_source)
    except (AnyReaderError, OSError, EOFError) as exc:  # a damaged or foreign file
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise DatasetError(f"rosbag {source!r}: not a readable ROS bag ({text}); refused:"
                           f" check the file, or export the topics to CSV (--format ros)"
                           ) from exc
    return joints, wrench
