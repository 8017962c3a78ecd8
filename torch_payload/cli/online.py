"""The ``identify-online`` and ``report`` sub-commands of ``torch-payload``.

    torch-payload identify-online --data data/payload.parquet \\
        --calibration data/gripper.parquet [--method rtls] [--memory 10] [--per-sample] [--json]
    torch-payload report --data data/payload.parquet --calibration data/gripper.parquet \\
        --out report.html

``cli.py`` adds them with :func:`add_parsers`; heavy imports happen in the run functions, so
that ``torch-payload --help`` stays fast. Errors in the arguments or the data print one line
``torch-payload COMMAND: error: ...`` and return exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from torch_payload.cli._args import (
    CommandError,
    StoreExplicit,
    add_robot_arguments,
    check_output_file,
    check_recording,
    check_robot_file,
    non_negative_float,
    non_negative_int,
    positive_float,
    refuse_cutoff_with_no_filter,
    relative_std,
)

__all__ = ["add_parsers", "run_identify_online", "run_report"]

DEFAULT_CUTOFF = 10.0  # = torch_payload.signal.DEFAULT_CUTOFF_HZ (not imported: --help fast)


#: The finest ``--every`` [s]: the table prints times to 0.01 s, and the marks are laid out
#: over the stream (a 1e-9 would lay out 1e9 of them a second and fill the memory).
MIN_EVERY_S = 0.01


def _every(text: str) -> float:
    """``--every``: 0 (the summary only) or at least :data:`MIN_EVERY_S` seconds."""
    value = non_negative_float(text)
    if 0 < value < MIN_EVERY_S:
        raise argparse.ArgumentTypeError(f"expected 0 or at least {MIN_EVERY_S:g} s, got "
                                         f"{text!r}")
    return value


def _fail(command: str, err: BaseException) -> int:
    print(f"torch-payload {command}: error: {str(err).replace(chr(10), ' ')}", file=sys.stderr)
    return 2


def _errors() -> tuple[type[BaseException], ...]:
    from torch_payload.datasets import DatasetError
    from torch_payload.rigid_body.identification import IdentificationError

    return (CommandError, DatasetError, IdentificationError, FileNotFoundError, ValueError)


def run_identify_online(args: argparse.Namespace) -> int:
    """``identify-online``: run the recursive estimator over recordings, print the result."""
    import json

    from torch_payload.usecases.online import run_online

    cutoff = None if args.no_filter else args.cutoff
    try:
        refuse_cutoff_with_no_filter(args)
        check_robot_file(args.robot, args.base_frame, args.sensor_frame)
        frames = (args.base_frame, args.sensor_frame) if args.source == "wrench" else None
        for path in args.data:
            check_recording(path, "--data", frames=frames)
        check_recording(args.calibration, "--calibration", frames=frames)
        run = run_online(
            args.data if len(args.data) > 1 else args.data[0], calibration=args.calibration,
            source=args.source, method=args.method,
            memory_s=math.inf if args.memory <= 0 else args.memory, detect=not args.no_detect,
            robot=args.robot, base_frame=args.base_frame, sensor_frame=args.sensor_frame,
            cutoff_hz=cutoff, filtering=args.filtering, per_sample=args.per_sample,
            gain_std=args.gain_std, effort_model=args.effort_model)
    except _errors() as err:
        return _fail("identify-online", err)
    if args.json:
        print(json.dumps(run.to_dict(history=args.history)))
    else:
        if args.every > 0:
            print(run.running(args.every))
        print(run.summary())
    return 0


def run_report(args: argparse.Namespace) -> int:
    """``report``: write the HTML report of a recording."""
    from torch_payload.usecases.report import write_report

    try:
        check_robot_file(args.robot, args.base_frame, args.sensor_frame)
        frames = (args.base_frame, args.sensor_frame)
        check_recording(args.data, "--data", frames=frames)
        check_recording(args.calibration, "--calibration", frames=frames)
        check_output_file(args.out, "--out", create_parents=True, example="report.html",
                          inputs=(args.data, args.calibration, args.robot))
        out = write_report(args.data, out=args.out, calibration=args.calibration,
                           robot=args.robot, trajectory=args.trajectory,
                           base_frame=args.base_frame, sensor_frame=args.sensor_frame)
    except _errors() as err:
        return _fail("report", err)
    print(f"wrote {out}")  # written atomically: an interrupted run leaves no half report
    return 0


def add_parsers(subparsers: Any) -> None:
    """Add ``identify-online`` and ``report`` to an ``argparse`` sub-parsers object.

    Each parser's ``func`` default is its run function (``args.func(args) -> int``).
    """
    p = subparsers.add_parser(
        "identify-online", help="recursive identification, sample by sample, with "
                                "payload-change detection",
        description="Run the online (recursive) estimator over one or more recordings as a "
                    "robot would (causal filtering), and report when the mass and centre of "
                    "mass settled and when payload changes were noticed.")
    p.add_argument("--data", required=True, nargs="+",
                   help="recording(s) with the payload (Parquet); several are played back to "
                        "back")
    p.add_argument("--calibration", default=None,
                   help="gripper-only recording: subtract the gripper (batch-calibrated)")
    p.add_argument("--source", default="wrench", choices=("wrench", "effort"))
    p.add_argument("--method", default="rls", choices=("rls", "rtls"))
    p.add_argument("--memory", type=non_negative_float, default=10.0,
                   help="forgetting memory [s]; 0 for no forgetting (default 10)")
    p.add_argument("--no-detect", action="store_true", help="no payload-change detection")
    add_robot_arguments(p)
    p.add_argument("--cutoff", type=positive_float, default=DEFAULT_CUTOFF,
                   action=StoreExplicit,
                   help=f"causal low-pass cut-off [Hz] (default {DEFAULT_CUTOFF:g})")
    p.add_argument("--no-filter", action="store_true", help="use the recorded signals as they are")
    p.add_argument("--filtering", default="regressor", choices=("regressor", "signals"),
                   help="regressor (default): causal parallel filtering of the rows and the "
                        "measurements; signals: low-pass the signals first (the older way)")
    p.add_argument("--per-sample", action="store_true",
                   help="drive each sample through the whole online step (physics, rows, "
                        "filter, update) as a controller would, and time that step; the "
                        "same numbers to rounding, slower")
    p.add_argument("--gain-std", type=relative_std, default=None,
                   help="effort route: relative std of the drive gains, carried into the std "
                        "(default 0.1 for efforts imported as currents times given "
                        "constants, 0.05 for the controller's own, 0 for torques)")
    p.add_argument("--effort-model", default="auto", choices=("auto", "urdf", "calibrated"),
                   help="effort source: urdf (the efforts minus the URDF's torques, the "
                        "joints' friction as unknowns), calibrated (minus the robot model "
                        "calibrated on --calibration, its drive gains from the arm's own "
                        "weight, which scale the payload's torques too) or auto (default: "
                        "calibrated for currents times torque constants, urdf for torques)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--every", type=_every, default=1.0,
                   help="print the running estimate every this many seconds (default 1; "
                        f"0: only the summary at the end; else at least {MIN_EVERY_S:g})")
    p.add_argument("--history", action="store_true",
                   help="with --json: include the running estimate")
    p.set_defaults(func=run_identify_online)

    r = subparsers.add_parser(
        "report", help="write an HTML report of a recording",
        description="A self-contained HTML report: metadata, TCP paths, measured vs "
                    "predicted wrench and efforts, the identified payload against the ground "
                    "truth, and the online estimate's convergence.")
    r.add_argument("--data", required=True, help="the recording (Parquet)")
    r.add_argument("--calibration", default=None, help="gripper-only recording")
    r.add_argument("--out", default="report.html", help="the HTML file to write")
    add_robot_arguments(r)
    r.add_argument("--trajectory", type=non_negative_int, default=None,
                   help="trajectory id of the wrench/effort comparison (default: the first)")
    r.set_defaults(func=run_report)
