"""``torch-payload import --format rosbag``: ROS 1 and ROS 2 bags read directly.

One small recording (a rest, a smooth motion of the six arm joints, a rest) is written as
the robot would have recorded it, as a ROS 1 ``.bag``, as ROS 2 bags (sqlite3 and MCAP; the
folder, its storage file, and an MCAP file on its own), and as the CSV export that
``--format ros`` reads (long-form joint states, WrenchStamped with header stamps). The
joint states hold the six arm joints and two gripper finger joints in one message, and a
gripper driver publishes its fingers alone on the same topic in between; the F/T sensor
publishes at twice the rate, on other instants. The bag and the CSV export must give the
same dataset to the sample: tolerance zero, since both read the same float64 numbers
(the CSV writes each float exactly: pandas writes Python's repr, read back round-trip) and
go through the same long-form reader and pipeline.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import torch

from torch_payload.cli.importing import add_import_parser
from torch_payload.constants import GRAVITY
from torch_payload.datasets import WRENCH_COLUMNS, DatasetError, read_dataset
from torch_payload.datasets.importers import (
    ImportOptions,
    build_dataset,
    read_ros_joint_states_csv,
    read_rosbag,
    read_wrench_csv,
    urdf_joint_names,
)
from torch_payload.kinematics import SensorKinematics
from torch_payload.rigid_body import InertialParameters, regressor
from torch_payload.sim import default_urdf_path

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

URDF = default_urdf_path()
ARM = list(urdf_joint_names(URDF))
FINGERS = ["finger_joint", "right_outer_knuckle_joint"]
EPOCH_NS = 1_700_000_000_000_000_000  # a ROS clock [ns]
JOINT_HZ, WRENCH_HZ = 125, 250
REST_S, MOTION_S = 1.5, 4.0


# --------------------------------------------------------------------------- recording


def _ns(t: float) -> int:
    return EPOCH_NS + round(t * 1e9)


def _recording() -> dict[str, Any]:
    """Messages as (receive time [ns], stamp [ns], payload) per topic, in publish order."""
    dt = 1.0 / JOINT_HZ
    n = round((2 * REST_S + MOTION_S) * JOINT_HZ) + 1
    t = np.arange(n) * dt
    tau = np.clip((t - REST_S) / MOTION_S, 0.0, 1.0)
    amp = np.array([0.6, -0.4, 0.5, 0.8, -0.7, 0.9])
    freq = np.array([1.0, 1.5, 2.0, 1.0, 2.5, 3.0])
    q0 = np.array([0.1, -1.2, 1.4, -1.6, -1.5, 0.2])
    q = q0 + amp * np.sin(np.pi * tau[:, None]) ** 2 * np.sin(2 * np.pi * freq * tau[:, None])
    qd = np.gradient(q, dt, axis=0)
    qd[(tau == 0) | (tau == 1)] = 0.0  # at rest the driver reads exactly zero
    effort = 20.0 * np.sin(q) + 2.0 * qd
    joints = []
    for k in range(n):
        stamp = _ns(t[k])
        fingers = 0.3 + 0.1 * np.sin(t[k])
        joints.append((stamp + 700_000, stamp, ARM + FINGERS,
                       np.concatenate((q[k], [fingers, -fingers])),
                       np.concatenate((qd[k], [0.0, 0.0])),
                       np.concatenate((effort[k], [0.0, 0.0]))))
        if k % 5 == 2:  # the gripper driver alone, between arm messages, no efforts
            g = stamp + 3_000_000
            joints.append((g + 400_000, g, FINGERS, np.array([fingers, -fingers]),
                           np.array([0.0, 0.0]), np.array([])))
    joints.sort(key=lambda m: m[0])
    # the sensor as many real ones report it: the body's wrench on the sensor (import with
    # --wrench-sign -1), here the static wrench of a 1.2 kg body 5 cm out along MF z
    tw = np.arange(round((2 * REST_S + MOTION_S) * WRENCH_HZ) + 2) / WRENCH_HZ - 0.002
    qw = np.stack([np.interp(tw, t, q[:, i]) for i in range(6)], 1)
    R, _ = SensorKinematics(URDF).pose(torch.as_tensor(qw))
    g = (R.mT @ torch.tensor([0.0, 0.0, -GRAVITY], dtype=torch.float64)).numpy()
    zero = torch.zeros(len(tw), 3, dtype=torch.float64)
    phi = InertialParameters.from_mass_com_inertia(
        torch.tensor(1.2, dtype=torch.float64), torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64),
        1e-3 * torch.eye(3, dtype=torch.float64)).phi
    w = -(regressor(zero, zero, zero, torch.as_tensor(g)) @ phi).numpy()
    wrench = [(_ns(x) + 250_000, _ns(x), w[k]) for k, x in enumerate(tw)]
    return {"joints": joints, "wrench": wrench}


REC = _recording()


def _sec_nsec(stamp: int) -> tuple[int, int]:
    return stamp // 1_000_000_000, stamp % 1_000_000_000


def write_csv(root: Path) -> tuple[Path, Path]:
    """The CSV export of the recording, as ``--format ros`` reads it."""
    rows = []
    for _, stamp, names, pos, vel, eff in REC["joints"]:
        sec, nsec = _sec_nsec(stamp)
        for k, name in enumerate(names):
            rows.append((sec, nsec, name, pos[k], vel[k] if len(vel) else np.nan,
                         eff[k] if len(eff) else np.nan))
    js = root / "joint_states.csv"
    pd.DataFrame(rows, columns=["header.stamp.sec", "header.stamp.nanosec", "name",
                                "position", "velocity", "effort"]).to_csv(js, index=False)
    wrows = [(*_sec_nsec(stamp), *w) for _, stamp, w in REC["wrench"]]
    wp = root / "wrench.csv"
    pd.DataFrame(wrows, columns=["header.stamp.sec", "header.stamp.nanosec", "wrench.force.x",
                                 "wrench.force.y", "wrench.force.z", "wrench.torque.x",
                                 "wrench.torque.y", "wrench.torque.z"]).to_csv(wp, index=False)
    return js, wp


def _messages(ts: Any, ros1: bool, extra: dict[str, str]) -> list[tuple[str, str, int, Any]]:
    """(topic, type, receive time, message) of the recording, plus ``extra`` topics (a copy
    of the wrench or joint states under another name: ``{topic: "wrench"|"joints"}``)."""
    JointState = ts.types["sensor_msgs/msg/JointState"]
    WrenchStamped = ts.types["geometry_msgs/msg/WrenchStamped"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Wrench = ts.types["geometry_msgs/msg/Wrench"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]

    def header(stamp: int) -> Any:
        sec, nsec = _sec_nsec(stamp)
        kw = {"seq": 0} if ros1 else {}
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="ft_frame", **kw)

    joints = [(when, JointState(header=header(stamp), name=list(names), position=pos,
                                velocity=vel, effort=np.asarray(eff, dtype=np.float64)))
              for when, stamp, names, pos, vel, eff in REC["joints"]]
    wrench = [(when, WrenchStamped(header=header(stamp), wrench=Wrench(
        force=Vector3(x=w[0], y=w[1], z=w[2]), torque=Vector3(x=w[3], y=w[4], z=w[5]))))
        for when, stamp, w in REC["wrench"]]
    out = [("/joint_states", JointState.__msgtype__, when, m) for when, m in joints]
    out += [("/ft_sensor/wrench", WrenchStamped.__msgtype__, when, m) for when, m in wrench]
    for topic, what in extra.items():
        source = joints if what == "joints" else wrench
        kind = JointState if what == "joints" else WrenchStamped
        out += [(topic, kind.__msgtype__, when, m) for when, m in source]
    out.sort(key=lambda x: x[2])
    return out


def write_bag(path: Path, *, ros: int, storage: str = "sqlite3",
              extra: dict[str, str] | None = None) -> Path:
    """The recording as a ROS 1 ``.bag`` (``ros=1``) or a ROS 2 bag folder (``ros=2``)."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    msgs = _messages(ts, ros == 1, extra or {})
    if ros == 1:
        writer: Any = Writer1(path)
        serialize: Callable[[Any, str], bytes] = ts.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
        serialize = ts.serialize_cdr
    with writer:
        conns = {}
        for topic, msgtype, _, _ in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        for topic, msgtype, when, msg in msgs:
            writer.write(conns[topic], when, serialize(msg, msgtype))
    return path


def _bag(root: Path, kind: str) -> Path:
    """A bag of the recording in one of the layouts the importer takes."""
    if kind == "ros1":
        return write_bag(root / "rec.bag", ros=1)
    if kind == "ros2_folder":
        return write_bag(root / "rec2", ros=2)
    if kind == "ros2_db3":
        folder = write_bag(root / "rec2", ros=2)
        (db3,) = folder.glob("*.db3")
        return db3
    folder = write_bag(root / "rec2m", ros=2, storage="mcap")
    (mcap,) = folder.glob("*.mcap")
    alone = root / "alone" / "rec.mcap"  # no metadata.yaml next to it
    alone.parent.mkdir()
    shutil.copy(mcap, alone)
    return alone


# --------------------------------------------------------------------------- the same data


OPTS = ImportOptions(wrench_sign=-1)


@pytest.fixture(scope="module")
def csv_import(tmp_path_factory: pytest.TempPathFactory) -> Any:
    js, wp = write_csv(tmp_path_factory.mktemp("csv"))
    return build_dataset(read_ros_joint_states_csv(js), read_wrench_csv(wp), robot=URDF,
                         options=OPTS, source_format="ros")


@pytest.mark.parametrize("kind", ["ros1", "ros2_folder", "ros2_db3", "ros2_mcap_alone"])
def test_bag_and_its_csv_export_give_the_same_dataset(kind: str, tmp_path: Path,
                                                      csv_import: Any) -> None:
    joints, wrench = read_rosbag(_bag(tmp_path, kind))
    assert wrench is not None and wrench.source.endswith(":/ft_sensor/wrench")
    assert joints.names is not None and set(joints.names) == set(ARM + FINGERS)
    res = build_dataset(joints, wrench, robot=URDF, options=OPTS, source_format="rosbag")
    # tolerance zero: the same float64 numbers through the same code
    pd.testing.assert_frame_equal(res.dataset.frame, csv_import.dataset.frame,
                                  check_exact=True)
    md, md_csv = res.dataset.metadata, csv_import.dataset.metadata
    assert md.robot_hash == md_csv.robot_hash
    for key in ("joint_names", "dropped_joints", "segments_source_clock", "repairs"):
        assert md.extra[key] == md_csv.extra[key], key
    assert md.extra["dropped_joints"] == FINGERS
    assert md.extra["source_format"] == "rosbag"
    # the rests were trimmed, and the import says so
    assert any(n.startswith("trimmed ") and "2 rest(s)" in n for n in res.report.notes)
    assert any(n.startswith("trimmed ") for n in csv_import.report.notes)


def test_the_csv_export_is_read_exactly(tmp_path: Path, csv_import: Any) -> None:
    """The arm's positions come back bit for bit from the CSV (round-trip parsing)."""
    js, _ = write_csv(tmp_path)
    joints = read_ros_joint_states_csv(js)
    assert joints.names is not None
    arm = [joints.names.index(n) for n in ARM]
    first = next(m for m in REC["joints"] if len(m[2]) > 2)
    np.testing.assert_array_equal(joints.q[0, arm], first[3][:6])


# --------------------------------------------------------------------------- the CLI


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="torch-payload")
    add_import_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


def test_cli_imports_a_bag_as_its_csv_export(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "rec.bag", ros=1)
    js, wp = write_csv(tmp_path)
    common = ["--wrench-sign", "-1", "--robot", str(URDF)]
    assert _cli(["import", "--format", "rosbag", "--input", str(bag), *common,
                 "--out", str(tmp_path / "bag.parquet")]) == 0
    out = capsys.readouterr().out
    assert "from rosbag" in out and "note: trimmed" in out and "np.float64" not in out
    assert "warning" not in out  # the sign is right: the force follows gravity as it should
    assert _cli(["import", "--format", "ros", "--input", str(js), "--wrench", str(wp),
                 *common, "--out", str(tmp_path / "csv.parquet")]) == 0
    pd.testing.assert_frame_equal(read_dataset(tmp_path / "bag.parquet").frame,
                                  read_dataset(tmp_path / "csv.parquet").frame,
                                  check_exact=True)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert _cli(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("torch-payload import: error:") and err.count("\n") == 1, err
    return err


def test_cli_topics_by_type_and_by_name(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "two.bag", ros=1,
                    extra={"/ft_sensor/wrench_raw": "wrench", "/gripper/joint_states": "joints"})
    out = str(tmp_path / "x.parquet")
    base = ["import", "--format", "rosbag", "--input", str(bag), "--wrench-sign", "-1",
            "--out", out]
    err = _refused(base, capsys)
    assert "2 topics carry geometry_msgs/msg/WrenchStamped" in err
    assert "/ft_sensor/wrench, /ft_sensor/wrench_raw" in err and "--wrench-topic" in err
    assert _cli([*base, "--wrench-topic", "/ft_sensor/wrench_raw"]) == 0
    text = capsys.readouterr().out
    assert "note: read /joint_states; other sensor_msgs/msg/JointState topics left out:" \
           " /gripper/joint_states" in text
    err = _refused([*base, "--wrench-topic", "/joint_states"], capsys)
    assert "carries sensor_msgs/msg/JointState, expected geometry_msgs/msg/WrenchStamped" in err
    err = _refused([*base, "--wrench-topic", "/nope"], capsys)
    assert "no such topic" in err and "/ft_sensor/wrench_raw" in err
    err = _refused([*base, "--joint-states-topic", "/nope", "--wrench-topic",
                    "/ft_sensor/wrench"], capsys)
    assert "--joint-states-topic /nope" in err


def test_cli_refusals_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "x.parquet")
    err = _refused(["import", "--format", "rosbag", "--input", str(tmp_path / "none.bag"),
                    "--out", out], capsys)
    assert "no such file or folder" in err
    (tmp_path / "empty").mkdir()
    err = _refused(["import", "--format", "rosbag", "--input", str(tmp_path / "empty"),
                    "--out", out], capsys)
    assert "without metadata.yaml" in err
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all\n" * 10)
    err = _refused(["import", "--format", "rosbag", "--input", str(junk), "--out", out], capsys)
    assert "not a readable ROS bag" in err and str(junk) in err
    js, wp = write_csv(tmp_path)
    err = _refused(["import", "--format", "ros", "--input", str(js), "--wrench", str(wp),
                    "--wrench-topic", "/w", "--out", out], capsys)
    assert "--wrench-topic: topics are read from ROS bags only" in err
    assert not Path(out).exists()


def test_a_bag_without_a_wrench_topic(tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    bag = tmp_path / "joints_only.bag"
    with Writer1(bag) as writer:
        msgs = [m for m in _messages(ts, True, {}) if m[0] == "/joint_states"]
        conn = writer.add_connection("/joint_states", msgs[0][1], typestore=ts)
        for _, msgtype, when, msg in msgs:
            writer.write(conn, when, ts.serialize_ros1(msg, msgtype))
    with pytest.raises(DatasetError, match=r"no geometry_msgs/msg/WrenchStamped topic.*"
                                           r"/joint_states.*--wrench-topic.*--no-wrench"):
        read_rosbag(bag)
    joints, wrench = read_rosbag(bag, need_wrench=False)
    assert wrench is None and joints.effort is not None
    assert _cli(["import", "--format", "rosbag", "--input", str(bag), "--no-wrench",
                 "--out", str(tmp_path / "e.parquet")]) == 0
    ds = read_dataset(tmp_path / "e.parquet")
    assert not ds.frame[WRENCH_COLUMNS].to_numpy().any()


def test_without_rosbags_the_message_says_how_to_install(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = write_bag(tmp_path / "rec.bag", ros=1)
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # import fails
    with pytest.raises(DatasetError, match=r"needs the rosbags package.*"
                                           r"pip install torch_payload\[ros\]"):
        read_rosbag(bag)


def test_messages_name_the_message_and_print_plain_numbers(tmp_path: Path) -> None:
    """A gap in the joint states names the bag, the topic and the message; its times are
    numbers (not ``np.float64(...)``)."""
    bag = write_bag(tmp_path / "rec.bag", ros=1)
    joints, wrench = read_rosbag(bag)
    keep = (joints.t < joints.t[400]) | (joints.t > joints.t[460])
    gappy = dataclasses.replace(
        joints, t=joints.t[keep], q=joints.q[keep], lines=joints.lines[keep],
        qd=None if joints.qd is None else joints.qd[keep],
        effort=None if joints.effort is None else joints.effort[keep])
    with pytest.raises(DatasetError) as info:
        build_dataset(gappy, wrench, robot=URDF, options=ImportOptions(on_gap="refuse"))
    text = str(info.value)
    assert "np.float64" not in text and "rec.bag:/joint_states" in text
    assert re.search(r"gap of 0\.\d+ s in the joint states .* at message \d+ "
                     r"\(17000000\d\d\.\d{1,6} -> 17000000\d\d\.\d{1,6} s\)", text), text
    res = build_dataset(gappy, wrench, robot=URDF)
    assert any("repaired: split the recording at a gap of" in r and "np.float64" not in r
               for r in res.report.repairs)


def test_csv_messages_print_plain_numbers(tmp_path: Path) -> None:
    """The same for the CSV formats: a non-finite cell and the stream spans are numbers."""
    js, wp = write_csv(tmp_path)
    frame = pd.read_csv(wp)
    frame.loc[7, "wrench.force.y"] = np.inf
    bad = tmp_path / "bad_wrench.csv"
    frame.to_csv(bad, index=False)
    with pytest.raises(DatasetError, match=r"first at line 9: inf\); refused") as info:
        read_wrench_csv(bad)
    assert "np.float64" not in str(info.value)
    joints, wrench = read_ros_joint_states_csv(js), read_wrench_csv(wp)
    with pytest.raises(DatasetError, match=r"joint states .* span 1700000000 \.\. 1700000007 s,"
                                           r" the wrench .* spans 1700000099\.998 \.\."
                                           r" 1700000107\.002 s \(offset 100 s") as info:
        build_dataset(joints, wrench, robot=URDF,
                      options=ImportOptions(wrench_time_offset_s=100.0))
    assert "np.float64" not in str(info.value)


def write_receive_time_csv(root: Path) -> tuple[Path, Path]:
    """The recording exported as the published study's CSVs are: one ``Time`` column, the
    bag's receive time [s] (not the header stamp), long-form joint states."""
    rows = [(repr(when / 1e9), name, pos[k], vel[k] if len(vel) else np.nan,
             eff[k] if len(eff) else np.nan)
            for when, _, names, pos, vel, eff in REC["joints"] for k, name in enumerate(names)]
    js = root / "rx_jointstates.csv"
    pd.DataFrame(rows, columns=["Time", "Joint Name", "Position", "Velocity", "Effort"]
                 ).to_csv(js, index=False)
    wp = root / "rx_wrench.csv"
    pd.DataFrame([(repr(when / 1e9), *w) for when, _, w in REC["wrench"]],
                 columns=["Time", "Force X", "Force Y", "Force Z", "Torque X", "Torque Y",
                          "Torque Z"]).to_csv(wp, index=False)
    return js, wp


def test_bag_receive_times_give_a_receive_time_export(tmp_path: Path) -> None:
    """A CSV export timed by the bag's receive times (the study's) is the bag read with
    ``time_source="receive"`` (``--bag-time receive``) to the bit; by header stamps (0.25-0.7
    ms earlier here) it is not."""
    bag = write_bag(tmp_path / "rx.bag", ros=1)
    js, wp = write_receive_time_csv(tmp_path)
    csv = build_dataset(read_ros_joint_states_csv(js), read_wrench_csv(wp), robot=URDF,
                        options=OPTS, source_format="ros").dataset.frame
    joints, wrench = read_rosbag(bag, time_source="receive")
    rx = build_dataset(joints, wrench, robot=URDF, options=OPTS, source_format="rosbag")
    pd.testing.assert_frame_equal(rx.dataset.frame, csv, check_exact=True)
    assert any("receive times" in n for n in rx.dataset.metadata.extra["notes"])
    joints, wrench = read_rosbag(bag)
    stamped = build_dataset(joints, wrench, robot=URDF, options=OPTS,
                            source_format="rosbag").dataset.frame
    assert not stamped.equals(csv)
    with pytest.raises(DatasetError, match="--bag-time"):
        read_rosbag(bag, time_source="clock")


def test_cli_bag_time_is_for_bags_only(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    js, wp = write_csv(tmp_path)
    out = str(tmp_path / "o.parquet")
    err = _refused(["import", "--format", "ros", "--input", str(js), "--wrench", str(wp),
                    "--bag-time", "receive", "--out", out], capsys)
    assert "--bag-time" in err and "ROS bags only" in err
    assert not Path(out).exists()
