"""``torch-payload import``: external recordings to the dataset schema (thin over
:mod:`torch_payload.datasets.importers`).

    # Universal Robots RTDE log with an external F/T sensor logged into the same file
    torch-payload import --format rtde --input log.csv --robot urdf/ur5e.urdf \\
        --torque-constants 13.2,13.2,9.3,4.6,4.6,4.6 --out data/payload.parquet
    # ROS: long-form joint states plus a WrenchStamped stream of the opposite sign
    torch-payload import --format ros --input joint_states.csv --wrench wrench.csv \\
        --wrench-sign -1 --robot urdf/ur5e.urdf --out data/payload.parquet
    # a ROS 1 bag, or a ROS 2 bag (folder, .db3 or .mcap): topics found by message type
    # (pip install torch_payload[ros])
    torch-payload import --format rosbag --input recording.bag --robot urdf/ur5e.urdf \\
        --wrench-topic /ft_sensor/wrench --wrench-sign -1 --out data/payload.parquet
    # any wide CSV with a column mapping (text or YAML)
    torch-payload import --format wide --input log.csv --wrench ft.csv \\
        --columns "t=time,q=pos_{i},qd=vel_{i},effort=tau_{i},time_unit=ms,angle_unit=deg" \\
        --robot urdf/ur5e.urdf --out data/payload.parquet

Wiring (in :mod:`torch_payload.cli`): ``add_import_parser(sub)`` adds the sub-command and
sets ``func=run_import``; ``run_import(args)`` returns the exit status (2 with a one-line
message on a refused import).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from torch_payload.cli._args import (
    CommandError,
    add_robot_arguments,
    check_input_file,
    check_output_file,
    check_robot_file,
    finite_float,
    non_negative_float,
    positive_float,
)
from torch_payload.usecases.wrench_frames import tcp_wrench_to_sensor, wrench_sign_check

if TYPE_CHECKING:

    pass

__all__ = ["add_import_parser", "run_import"]

FORMATS = ("rtde", "ros", "rosbag", "wide")


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}"
                                         ) from None


def _constants(text: str) -> tuple[float, ...] | str:
    """``--torque-constants``: six finite numbers > 0 [N m/A], or ``controller``."""
    if text.strip().lower() == "controller":
        return "controller"
    values = _floats(text)
    if len(values) != 6 or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected 6 numbers [N m/A], each finite and > 0 "
                                         f"(joints 1 to 6), or 'controller'; got {text!r}")
    return values


def _names(text: str) -> tuple[str, ...]:
    """``--wrench-columns``: the six column names fx, fy, fz, tx, ty, tz."""
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if len(names) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 column names (fx,fy,fz,tx,ty,tz), got "
                                         f"{len(names)} in {text!r}")
    return names


def add_import_parser(subparsers: Any) -> None:
    """Add ``import`` to a ``parser.add_subparsers()`` object (``func=run_import``)."""
    from torch_payload.signal import DEFAULT_CUTOFF_HZ

    p: argparse.ArgumentParser = subparsers.add_parser(
        "import", help="turn an external recording (RTDE / ROS CSV or bag / wide CSV) into a "
                       "dataset",
        description="Import a robot recording into the dataset schema: joints ordered as "
                    "the URDF, the wrench resampled onto the joint-state times, split into "
                    "trajectories at rests, qdd derived with the identification's filter.",
        epilog=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="rtde: UR RTDE CSV log; ros: long-form JointState CSV (+ --wrench); "
                        "rosbag: a ROS 1 .bag or a ROS 2 bag (folder, .db3, .mcap); "
                        "wide: one row per sample with --columns")
    p.add_argument("--input", required=True,
                   help="the joint-state file (rtde: the RTDE log; ros: the JointState CSV; "
                        "rosbag: the bag)")
    p.add_argument("--joint-states-topic", default=None,
                   help="rosbag: the sensor_msgs/JointState topic (default: the only one, "
                        "or /joint_states among several)")
    p.add_argument("--wrench-topic", default=None,
                   help="rosbag: the geometry_msgs/WrenchStamped topic (default: the only "
                        "one)")
    p.add_argument("--bag-time", choices=("header", "receive"), default=None,
                   help="rosbag: time each message by its header stamp (default) or by the "
                        "bag's receive time (what a CSV export with one Time column "
                        "carries: use it to get the export's dataset from the bag)")
    p.add_argument("--wrench", default=None,
                   help="a separate wrench CSV (time + force x/y/z + torque x/y/z); "
                        "required for ros unless --no-wrench")
    add_robot_arguments(
        p, robot_help="the URDF the recording was made with (default: urdf/ur5.urdf)")
    p.add_argument("--out", required=True, help="the Parquet file to write (atomically)")
    p.add_argument("--columns", default=None,
                   help="wide: the column mapping, 'key=value,...' or a YAML file (keys t, q, "
                        "qd, effort, wrench, joints, time_unit, angle_unit, effort_scale)")
    p.add_argument("--time-unit", default="s", choices=("s", "ms", "us", "ns"),
                   help="unit of the time columns of --input (rtde, ros) and --wrench")
    p.add_argument("--effort", default="auto",
                   choices=("auto", "actual_current_as_torque", "actual_current",
                            "target_moment", "none"),
                   help="rtde: which field gives the efforts (target_moment is the "
                        "controller's model, never chosen by auto; none: zero efforts)")
    p.add_argument("--torque-constants", type=_constants, default=None,
                   help="6 link-side torque constants [N m/A] for efforts logged as currents "
                        "(rtde actual_current, wide effort columns); UR publishes none. "
                        "'controller' (wide): fit the controller's own from its target "
                        "current and target moment columns")
    p.add_argument("--wrench-columns", type=_names, default=None,
                   help="the 6 wrench columns fx,fy,fz,tx,ty,tz (default: found by name)")
    p.add_argument("--tcp-frame", default="tcp",
                   help="rtde actual_TCP_force: the URDF link of the controller's TCP")
    p.add_argument("--wrench-sign", type=int, default=1, choices=(1, -1),
                   help="-1: the sensor reports the body's wrench on the sensor (negate)")
    p.add_argument("--wrench-time-offset", type=finite_float, default=0.0,
                   help="seconds added to the wrench times before alignment")
    p.add_argument("--rest-velocity", type=positive_float, default=0.01,
                   help="|qd| below this [rad/s] on every joint is rest (default 0.01)")
    p.add_argument("--rest-duration", type=positive_float, default=1.0,
                   help="a rest this long [s] splits the recording (default 1.0)")
    p.add_argument("--keep-rest", type=non_negative_float, default=0.5,
                   help="stillness kept [s] on each side of a split (default 0.5)")
    p.add_argument("--max-gap", type=positive_float, default=2.5,
                   help="a step longer than this many sample periods is a gap (default 2.5)")
    p.add_argument("--on-gap", default="split", choices=("split", "refuse"))
    p.add_argument("--cutoff", type=positive_float, default=DEFAULT_CUTOFF_HZ,
                   help=f"low-pass cut-off [Hz] for the derived qdd (default "
                        f"{DEFAULT_CUTOFF_HZ:g}, the identification's)")
    p.add_argument("--no-wrench", action="store_true",
                   help="no F/T sensor: write zero wrench columns (identify --source effort)")
    p.add_argument("--no-effort", action="store_true",
                   help="no joint efforts: write zero effort columns (identify --source wrench)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run_import)


def run_import(args: argparse.Namespace) -> int:
    """Run ``torch-payload import``; 0 on success, 2 with a one-line message if refused."""
    from torch_payload.datasets import DatasetError
    from torch_payload.datasets import importers as imp

    try:
        if args.format == "rosbag":  # a ROS 2 bag may be a folder
            if not args.input.strip() or not Path(args.input).exists():
                raise CommandError(f"--input {args.input}: no such file or folder; check the "
                                   "path")
        else:
            check_input_file(args.input, "--input")
        check_input_file(args.wrench, "--wrench")
        check_robot_file(args.robot, args.base_frame, args.sensor_frame)
        check_output_file(args.out, "--out", create_parents=True,
                          inputs=(args.input, args.wrench, args.robot))
        _refuse_conflicts(args)
        robot = Path(args.robot) if args.robot is not None else _default_robot()
        wrench = None
        if args.format != "rosbag":
            for flag, value in (("--joint-states-topic", args.joint_states_topic),
                                ("--wrench-topic", args.wrench_topic),
                                ("--bag-time", args.bag_time)):
                if value is not None:
                    what = "the bag's clock applies to" if flag == "--bag-time" else \
                        "topics are read from"
                    raise DatasetError(f"{flag}: {what} ROS bags only "
                                       f"(--format rosbag); drop {flag} for --format "
                                       f"{args.format}")
        elif args.wrench is not None and args.wrench_topic is not None:
            raise DatasetError("--wrench and --wrench-topic: give the wrench once, from the "
                               "bag's topic or from a CSV file")
        if args.format == "rtde":
            if args.torque_constants == "controller":
                raise DatasetError("--torque-constants controller: fitted from the target "
                                   "current and target moment of a --format wide mapping "
                                   "(target_current=..., target_moment=...); give the rtde "
                                   "constants as numbers")
            joints, wrench = imp.read_rtde_csv(
                args.input, effort=args.effort, torque_constants=args.torque_constants,
                wrench_columns=args.wrench_columns if args.wrench is None else None,
                time_unit=args.time_unit)
        elif args.format == "ros":
            if args.torque_constants is not None:
                raise DatasetError("--torque-constants: ROS joint_states give efforts in N m "
                                   "already; drop --torque-constants")
            joints = imp.read_ros_joint_states_csv(args.input, time_unit=args.time_unit)
        elif args.format == "rosbag":
            if args.torque_constants is not None:
                raise DatasetError("--torque-constants: ROS joint_states give efforts in N m "
                                   "already; drop --torque-constants")
            joints, wrench = imp.read_rosbag(
                args.input, joint_states_topic=args.joint_states_topic,
                wrench_topic=args.wrench_topic,
                need_wrench=not (args.no_wrench or args.wrench is not None),
                time_source=args.bag_time or "header")
        else:
            if args.columns is None:
                raise DatasetError("--columns: the wide format needs a column mapping "
                                   "('t=...,q=...' or a YAML file)")
            mapping = imp.ColumnMapping.load(args.columns)
            if args.torque_constants == "controller":
                mapping = dataclasses.replace(mapping, controller_constants=True)
            elif args.torque_constants is not None:
                if mapping.effort is None:
                    raise DatasetError("--torque-constants: the --columns mapping names no "
                                       "effort columns to scale; add effort=... or drop "
                                       "--torque-constants")
                if any(s != 1.0 for s in mapping.effort_scale):
                    raise DatasetError("--torque-constants: the --columns mapping already "
                                       "gives effort_scale; give the constants once")
                if len(args.torque_constants) != 6:
                    raise DatasetError(f"--torque-constants: expected 6 numbers [N m/A], got "
                                       f"{len(args.torque_constants)}")
                mapping = dataclasses.replace(mapping,
                                              effort_scale=tuple(args.torque_constants))
            joints, wrench = imp.read_wide_csv(args.input, mapping)
        if args.wrench is not None:
            wrench = imp.read_wrench_csv(args.wrench, columns=args.wrench_columns,
                                         time_unit=args.time_unit)
        if args.no_wrench:
            wrench = None
        hook = None
        if wrench is not None and wrench.frame == "base_tcp":
            hook = tcp_wrench_to_sensor(robot, args.base_frame, args.sensor_frame,
                                        args.tcp_frame)
        options = imp.ImportOptions(
            rest_velocity_rad_s=args.rest_velocity, min_rest_s=args.rest_duration,
            keep_rest_s=args.keep_rest, max_gap_periods=args.max_gap, on_gap=args.on_gap,
            wrench_sign=args.wrench_sign, wrench_time_offset_s=args.wrench_time_offset,
            cutoff_hz=args.cutoff, allow_missing_wrench=args.no_wrench,
            allow_missing_effort=args.no_effort or args.effort == "none",
            wrench_to_sensor=hook)
        result = imp.build_dataset(joints, wrench, robot=robot, base_frame=args.base_frame,
                                   sensor_frame=args.sensor_frame, options=options,
                                   source_format=args.format)
        report = imp.write_import(result, args.out)
    except (CommandError, DatasetError, ValueError, FileNotFoundError) as err:
        print(f"torch-payload import: error: {str(err).replace(chr(10), ' ')}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(report.line())
        for line in report.repairs:
            print(f"  {line}")
        for line in report.notes:
            print(f"  note: {line}")
        if not args.no_wrench and (warning := wrench_sign_check(
                result.dataset, robot, args.base_frame, args.sensor_frame)) is not None:
            print(f"  warning: {warning}")
    return 0


def _refuse_conflicts(args: argparse.Namespace) -> None:
    """Flags that contradict each other, or a recording that would hold nothing."""
    if args.no_wrench and (args.wrench is not None or args.wrench_columns is not None):
        flag = "--wrench" if args.wrench is not None else "--wrench-columns"
        raise CommandError(f"--no-wrench and {flag}: give one of them (--no-wrench writes "
                           "zero wrench columns)")
    if args.no_wrench and (args.no_effort or args.effort == "none"):
        other = "--no-effort" if args.no_effort else "--effort none"
        raise CommandError(f"--no-wrench and {other}: the recording would hold neither a "
                           "wrench nor efforts, nothing to identify from; drop one of them")
    if (args.format == "wide" and args.wrench_columns is not None and args.wrench is None):
        raise CommandError("--wrench-columns: a --format wide recording names its wrench in "
                           "--columns (wrench=fx:fy:fz:tx:ty:tz); drop --wrench-columns")


def _default_robot() -> Path:
    from torch_payload.sim.robot import default_urdf_path

    return default_urdf_path()
