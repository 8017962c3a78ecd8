"""``torch-payload identify`` and ``tare``: batch identification of a payload, and the
F/T sensor re-zeroed at rest against the identified gripper."""

from __future__ import annotations

import argparse
from typing import Any

from torch_payload.cli._args import (
    CommandError,
    StoreExplicit,
    add_robot_arguments,
    check_output_file,
    check_recording,
    check_robot_file,
    positive_float,
    refuse_cutoff_with_no_filter,
    relative_std,
)

__all__ = ["add_parsers"]


def _cmd_identify(args: argparse.Namespace) -> int:
    import json

    from torch_payload.datasets import DatasetError
    from torch_payload.rigid_body.identification import IdentificationError
    from torch_payload.usecases.identify import format_table, identify_payload

    refuse_cutoff_with_no_filter(args)
    check_robot_file(args.robot, args.base_frame, args.sensor_frame)
    frames = (args.base_frame, args.sensor_frame) if args.source == "wrench" else None
    for flag in ("data", "calibration", "reference", "reference_calibration"):
        check_recording(getattr(args, flag), "--" + flag.replace("_", "-"), frames=frames)
    cutoff = None if args.no_filter else args.cutoff
    try:
        ident = identify_payload(
            args.data, calibration=args.calibration, source=args.source, method=args.method,
            robot=args.robot, base_frame=args.base_frame, sensor_frame=args.sensor_frame,
            offsets=not args.no_offsets, cutoff_hz=cutoff,
            filtering=args.filtering, reference=args.reference,
            reference_mass=args.reference_mass,
            reference_calibration=args.reference_calibration, gain_std=args.gain_std,
            allow_uncertain_gains=args.allow_uncertain_gains, effort_model=args.effort_model)
    except (DatasetError, IdentificationError, FileNotFoundError, ValueError) as err:
        raise CommandError(str(err).replace("\n", " ")) from err
    if args.json:
        print(json.dumps(ident.to_dict()))
    else:
        print(format_table(ident))
    return 0


def _add_identify(sub: Any) -> None:
    from torch_payload.signal import DEFAULT_CUTOFF_HZ

    p = sub.add_parser("identify", help="identify the payload's inertial parameters",
                       description="Newton-Euler least-squares identification of the 10 "
                                   "inertial parameters from a recording.")
    p.add_argument("--data", required=True, help="recording with the payload (Parquet)")
    p.add_argument("--calibration", default=None,
                   help="gripper-only recording: identify the payload alone")
    p.add_argument("--source", default="wrench", choices=("wrench", "effort"))
    p.add_argument("--method", default="ols", choices=("ols", "tls", "consistent"))
    add_robot_arguments(p)
    p.add_argument("--cutoff", type=positive_float, default=DEFAULT_CUTOFF_HZ,
                   action=StoreExplicit,
                   help=f"low-pass cut-off [Hz] (default {DEFAULT_CUTOFF_HZ:g})")
    p.add_argument("--no-filter", action="store_true", help="use the recorded signals as they are")
    p.add_argument("--filtering", default="regressor", choices=("regressor", "signals"),
                   help="regressor (default): build the regressor from the recorded signals "
                        "and low-pass its columns and the measurements alike (exact on "
                        "noise-free data); signals: low-pass q, qd, wrench, efforts first and "
                        "differentiate qd")
    p.add_argument("--no-offsets", action="store_true", help="do not identify F/T offsets")
    p.add_argument("--reference", default=None,
                   help="effort source: a recording holding a known mass (any day, any "
                        "motion) that calibrates the drive gains")
    p.add_argument("--reference-mass", type=positive_float, default=None,
                   help="the reference's known payload mass [kg]")
    p.add_argument("--reference-calibration", default=None,
                   help="the robot alone on the reference's day (default: --calibration)")
    p.add_argument("--gain-std", type=relative_std, default=None,
                   help="relative std of uncalibrated drive gains (default 0.1 for efforts "
                        "imported as currents times given constants, 0.05 for the "
                        "controller's own, 0 for torques)")
    p.add_argument("--allow-uncertain-gains", action="store_true",
                   help="effort source without --reference: give the estimate even where "
                        "the uncalibrated gains alone leave the mass more than 5 %% "
                        "uncertain (refused by default)")
    p.add_argument("--effort-model", default="auto", choices=("auto", "urdf", "calibrated"),
                   help="effort source: urdf (friction, link corrections and the payload in "
                        "one solve over both recordings, the gains as given), calibrated "
                        "(the robot alone calibrated on --calibration first, its drive gains "
                        "from the arm's own weight; then the payload isolated through it, "
                        "the model's held-out error in the std) or auto (default: calibrated "
                        "for currents times torque constants, urdf for torques)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_identify)


def _cmd_tare(args: argparse.Namespace) -> int:
    from torch_payload.datasets import DatasetError, read_dataset, write_dataset
    from torch_payload.description.paths import urdf_text
    from torch_payload.rigid_body.identification import IdentificationError
    from torch_payload.usecases._inputs import check_gripper_only, check_robot
    from torch_payload.usecases.identify import identify_payload
    from torch_payload.usecases.tare import tare_at_rest

    check_robot_file(args.robot, args.base_frame, args.sensor_frame)
    for flag in ("data", "calibration", "offsets_from"):
        check_recording(getattr(args, flag), "--" + flag.replace("_", "-"),
                        frames=(args.base_frame, args.sensor_frame))
    check_output_file(args.out, "--out",
                      inputs=(args.data, args.calibration, args.offsets_from, args.robot))
    try:
        cal = read_dataset(args.calibration)
        ds = read_dataset(args.data)
        src = None if args.offsets_from is None else read_dataset(args.offsets_from)
        # the gripper is identified from the calibration (and the offsets from
        # --offsets-from): both of the gripper alone, both of this robot
        check_gripper_only(calibration=cal, offsets_from=src)
        if src is not None:
            check_robot(src, urdf_text(args.robot), "--offsets-from")
        phi = identify_payload(cal, robot=args.robot, base_frame=args.base_frame,
                               sensor_frame=args.sensor_frame).parameters
        out = tare_at_rest(ds, phi, offsets_from=src, robot=args.robot,
                           base_frame=args.base_frame, sensor_frame=args.sensor_frame)
        write_dataset(out.frame, out.metadata, args.out)
    except (DatasetError, IdentificationError, FileNotFoundError, ValueError) as err:
        raise CommandError(str(err).replace("\n", " ")) from err
    n = len(out.metadata.extra["ft_tare"]["offsets"])
    print(f"wrote {args.out}: {n} trajectories re-zeroed at rest against the gripper "
          f"identified from {args.calibration} (mass {float(phi.mass):.4f} kg)")
    return 0


def _add_tare(sub: Any) -> None:
    p = sub.add_parser("tare", help="re-zero the F/T sensor at each trajectory's rest",
                       description="Re-zero a drifting F/T sensor: at each trajectory's "
                                   "starting rest, measured minus the calibrated gripper's "
                                   "predicted wrench is that trajectory's offset.")
    p.add_argument("--data", required=True, help="recording to correct (Parquet)")
    p.add_argument("--calibration", required=True,
                   help="gripper-only excitation recording: the gripper is identified from it")
    p.add_argument("--offsets-from", default=None,
                   help="gripper-only recording of the same trajectories (the rest before "
                        "the grasp), for a recording with a payload")
    p.add_argument("--out", required=True, help="the corrected recording (Parquet)")
    add_robot_arguments(p)
    p.set_defaults(func=_cmd_tare)


def add_parsers(sub: Any) -> None:
    """Add ``identify`` and ``tare`` to the sub-command parser ``sub``."""
    _add_identify(sub)
    _add_tare(sub)
