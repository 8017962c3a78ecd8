"""The ``torch-payload`` command line: thin over the library.

    torch-payload demo                          # the main job end to end, small defaults
    torch-payload simulate --dataset cartesian --trajectories 100 --seed 0 \\
        --payload box:mass=1.2,size=0.1x0.1x0.1 --noise realistic --out data/c.parquet
    torch-payload identify --data data/payload.parquet --calibration data/gripper.parquet
    torch-payload identify-online --data data/payload.parquet --calibration data/gripper.parquet
    torch-payload report --data data/payload.parquet --calibration data/gripper.parquet \\
        --out report.html
    torch-payload tare --data data/g.parquet --calibration data/gripper.parquet --out g0.parquet
    torch-payload import --format rtde --input log.csv --robot urdf/ur5e.urdf \\
        --torque-constants k1,...,k6 --out data/p.parquet
    torch-payload fit --config configs/effort_cartesian.yaml     # LightningCLI
    torch-payload test --config configs/serial_cartesian.yaml --ckpt_path ...

Errors in the arguments exit with status 2 and a one-line message naming the argument.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from torch_payload._cli_args import add_robot_arguments
from torch_payload.import_cli import add_import_parser  # argparse only at import

__all__ = ["main"]

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")


class _ArgumentError(Exception):
    """A bad argument: printed as one line, exit status 2."""


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/n such as 0/4, got {text!r}") from None
    return i, n


def _cmd_simulate(args: argparse.Namespace) -> int:
    from torch_payload.sim import GenerationConfig, generate_dataset

    cfg = GenerationConfig(
        dataset=args.dataset, trajectories=args.trajectories, seed=args.seed,
        payload=args.payload, noise=args.noise, rate_hz=args.rate,
        chain_length=args.chain_length, excitation_duration=args.duration,
        robot=args.robot, shard=args.shard, plant=args.plant, plant_seed=args.plant_seed,
        plant_without=tuple(args.plant_without),
    )
    try:
        cfg.validate()
    except ValueError as err:
        raise _ArgumentError(str(err)) from err
    summary = generate_dataset(cfg, args.out, progress=not args.quiet)
    print(summary.line())
    return 0


def _add_simulate(sub: Any) -> None:
    p = sub.add_parser("simulate", help="simulate trajectories and record a dataset",
                       description="Simulate the UR5 along random trajectories and record "
                                   "the 30 sensor columns to a Parquet dataset.")
    p.add_argument("--dataset", default="cartesian",
                   help="cartesian | cartesian_oc | excitation (default cartesian)")
    p.add_argument("--trajectories", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--payload", default="none",
                   help="none | box:mass=KG,size=XxYxZ[,offset=x,y,z] | "
                        "cylinder:mass=KG,radius=R,length=L[,offset=x,y,z] | FILE.json")
    p.add_argument("--noise", default="none", help="none | realistic")
    p.add_argument("--rate", type=float, default=125.0, help="recording rate [Hz]")
    p.add_argument("--duration", type=float, default=20.0,
                   help="length of each excitation trajectory [s]")
    p.add_argument("--chain-length", type=int, default=10,
                   help="trajectories per chain (a chain starts at a random rest pose)")
    p.add_argument("--robot", default=None, help="URDF (default: the shipped urdf/ur5.urdf)")
    p.add_argument("--shard", type=_shard, default=(0, 1), help="i/n: make only shard i of n")
    p.add_argument("--plant", default="nominal",
                   help="nominal | perturbed: the simulated unit differs from the URDF")
    p.add_argument("--plant-seed", type=int, default=0, help="which perturbed unit")
    p.add_argument("--plant-without", nargs="+", default=[], metavar="EFFECT",
                   help="effects of the perturbed unit put back to nominal, for ablations: "
                        "links friction stribeck motor_gain ripple gripper ft_drift")
    p.add_argument("--out", required=True, help="the Parquet file to write")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_simulate)


def _cmd_identify(args: argparse.Namespace) -> int:
    import json

    from torch_payload.datasets import DatasetError
    from torch_payload.identify import format_table, identify_payload
    from torch_payload.rigid_body.identification import IdentificationError

    try:
        ident = identify_payload(
            args.data, calibration=args.calibration, source=args.source, method=args.method,
            robot=args.robot, base_frame=args.base_frame, sensor_frame=args.sensor_frame,
            offsets=not args.no_offsets, cutoff_hz=None if args.no_filter else args.cutoff,
            filtering=args.filtering)
    except (DatasetError, IdentificationError, FileNotFoundError, ValueError) as err:
        raise _ArgumentError(str(err).replace("\n", " ")) from err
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
    p.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF_HZ,
                   help=f"low-pass cut-off [Hz] (default {DEFAULT_CUTOFF_HZ:g})")
    p.add_argument("--no-filter", action="store_true", help="use the recorded signals as they are")
    p.add_argument("--filtering", default="regressor", choices=("regressor", "signals"),
                   help="regressor (default): build the regressor from the recorded signals "
                        "and low-pass its columns and the measurements alike (exact on "
                        "noise-free data); signals: low-pass q, qd, wrench, efforts first and "
                        "differentiate qd")
    p.add_argument("--no-offsets", action="store_true", help="do not identify F/T offsets")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_identify)


def _cmd_live(args: argparse.Namespace) -> int:
    from torch_payload.lightning.checkpoint import CheckpointError
    from torch_payload.live import run_live

    try:
        result = run_live(args.effort, args.wrench, dataset=args.dataset,
                          trajectories=args.trajectories, seed=args.seed, payload=args.payload,
                          noise=args.noise, plant=args.plant, plant_seed=args.plant_seed,
                          robot=args.robot, base_frame=args.base_frame,
                          sensor_frame=args.sensor_frame, out_dir=args.out_dir,
                          progress=not args.quiet, tare=args.tare, identify=args.identify)
    except (CheckpointError, ValueError, FileNotFoundError) as err:
        raise _ArgumentError(str(err).replace("\n", " ")) from err
    print(result.table())
    print(f"wrote {args.out_dir}/live.json and {args.out_dir}/live.png")
    return 0


def _add_live(sub: Any) -> None:
    p = sub.add_parser("live", help="stream new simulated trajectories through the models",
                       description="The study's live test: new trajectories, one sample at a "
                                   "time, serial GP predictor beside the Newton-Euler baseline.")
    p.add_argument("--effort", required=True, help="EffortGP checkpoint")
    p.add_argument("--wrench", required=True, help="WrenchGP checkpoint")
    p.add_argument("--dataset", default="cartesian")
    p.add_argument("--trajectories", type=int, default=100)
    p.add_argument("--seed", type=int, default=1, help="must differ from the training seeds")
    p.add_argument("--payload", default="none")
    p.add_argument("--noise", default="none")
    p.add_argument("--plant", default="nominal")
    p.add_argument("--plant-seed", type=int, default=0)
    add_robot_arguments(p)
    p.add_argument("--out-dir", default="data/live")
    p.add_argument("--tare", default="none", choices=("none", "rest"),
                   help="rest: re-zero the F/T sensor at each trajectory's starting rest "
                        "(a drifting sensor, --plant perturbed)")
    p.add_argument("--identify", action="store_true",
                   help="also identify the payload online over the live stream (F/T route "
                        "and from the GP-isolated wrench): running estimate, convergence")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_live)


def _cmd_tare(args: argparse.Namespace) -> int:
    from torch_payload.datasets import DatasetError, read_dataset, write_dataset
    from torch_payload.identify import identify_payload
    from torch_payload.rigid_body.identification import IdentificationError
    from torch_payload.tare import tare_at_rest

    try:
        phi = identify_payload(args.calibration, robot=args.robot, base_frame=args.base_frame,
                               sensor_frame=args.sensor_frame).parameters
        ds = read_dataset(args.data)
        src = None if args.offsets_from is None else read_dataset(args.offsets_from)
        out = tare_at_rest(ds, phi, offsets_from=src, robot=args.robot,
                           base_frame=args.base_frame, sensor_frame=args.sensor_frame)
        write_dataset(out.frame, out.metadata, args.out)
    except (DatasetError, IdentificationError, FileNotFoundError, ValueError) as err:
        raise _ArgumentError(str(err).replace("\n", " ")) from err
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


def _cmd_demo(args: argparse.Namespace) -> int:
    from torch_payload.demo import run_demo

    return run_demo(out_dir=args.out_dir, quick=not args.full)


def _add_demo(sub: Any) -> None:
    p = sub.add_parser("demo", help="run the main job end to end on small defaults")
    p.add_argument("--out-dir", default="data/demo", help="where the demo writes its files")
    p.add_argument("--full", action="store_true", help="larger defaults (minutes)")
    p.set_defaults(func=_cmd_demo)


def _run_lightning(argv: Sequence[str]) -> int:
    from torch_payload.lightning.cli import run_cli

    run_cli(list(argv))  # LightningCLI exits by itself (status 2) on bad arguments
    return 0


def _add_online(sub: Any) -> None:
    from torch_payload.online_cli import add_parsers

    add_parsers(sub)


SUBCOMMANDS: tuple[Callable[[Any], None], ...] = (
    _add_demo, _add_simulate, _add_identify, _add_live, _add_tare, add_import_parser,
    _add_online)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torch-payload", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    for name in LIGHTNING_COMMANDS:
        sub.add_parser(name, help=f"LightningCLI {name} (see torch-payload {name} --help)",
                       add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in LIGHTNING_COMMANDS:
        return _run_lightning(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result: int = args.func(args)
    except _ArgumentError as err:
        print(f"torch-payload {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"torch-payload {args.command}: interrupted; finished work is kept, "
              "rerun the same command to resume", file=sys.stderr)
        return 130
    return result


if __name__ == "__main__":
    sys.exit(main())
