"""``torch-payload replay``: a recording streamed through an effort model, sample by sample.

    torch-payload replay --effort EFFORT.ckpt --data run.parquet [--out-dir data/replay] \\
        [--stream-parquet] [--trajectory K] [--gain-std S] [--cutoff HZ] [--rank R|full]

(:mod:`torch_payload.usecases.replay`). Prints per joint the prediction's RMSE, R^2, std
and the isolated torque's rms, the latency p50/p99 per sample and the payload identified
from the isolated torques; writes ``replay.json`` (and with ``--stream-parquet`` the
per-sample ``replay_stream.parquet``) into ``--out-dir``, each to a temporary name and
renamed. A wrench model has no place here (``torch-payload live`` runs the serial pair on
simulated trajectories): ``--wrench`` is refused in one line.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from torch_payload.cli._args import (
    DEFAULT_RANK,
    CommandError,
    add_robot_arguments,
    check_input_file,
    check_output_dir,
    check_output_file,
    check_recording,
    check_robot_file,
    non_negative_int,
    positive_float,
    relative_std,
    variance_rank,
)

__all__ = ["add_parser"]

def _cmd_replay(args: argparse.Namespace) -> int:
    if args.wrench is not None:
        raise CommandError(f"--wrench {args.wrench}: replay streams an effort model alone (the "
                           "payload's joint torques are measured minus predicted efforts); a "
                           "wrench model needs F/T data: drop --wrench, or run torch-payload "
                           "live --effort E --wrench W for the serial pair on simulated runs")
    check_input_file(args.effort, "--effort")
    check_recording(args.data, "--data")
    if args.robot is not None:
        check_robot_file(args.robot, args.base_frame, args.sensor_frame)
    check_output_dir(args.out_dir, "--out-dir")
    out = Path(args.out_dir)
    for name in ("replay.json", "replay_stream.parquet"):
        check_output_file(out / name, "--out-dir", inputs=[args.data, args.effort],
                          create_parents=True, example=name)
    from torch_payload.lightning.checkpoint import CheckpointError
    from torch_payload.usecases.replay import replay_recording

    try:
        result = replay_recording(
            args.effort, args.data, out_dir=args.out_dir, stream_parquet=args.stream_parquet,
            trajectory_id=args.trajectory, gain_std=args.gain_std, cutoff_hz=args.cutoff,
            rank=args.rank, robot=args.robot, base_frame=args.base_frame,
            sensor_frame=args.sensor_frame)
    except CheckpointError as err:
        raise CommandError(f"--effort {args.effort}: " + " ".join(str(err).split())) from err
    except (ValueError, FileNotFoundError) as err:
        raise CommandError(" ".join(str(err).split())) from err
    print(result.table())
    wrote = [os.path.join(args.out_dir, "replay.json")]
    if args.stream_parquet:
        wrote.append(os.path.join(args.out_dir, "replay_stream.parquet"))
    print(f"wrote {' and '.join(wrote)}")
    return 0


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "replay", help="stream a recording through an effort model, sample by sample",
        description="Replay a recording (e.g. an effort-only import) through an EffortGP one "
                    "sample at a time, as the robot would run it (the deployable TorchScript "
                    "GP with its bounded std, the physics prior compiled, one thread): "
                    "predicted efforts and std, the payload's joint torques (measured - "
                    "predicted), the latency p50/p99, and the payload identified from them.")
    p.add_argument("--effort", required=True, help="EffortGP checkpoint")
    p.add_argument("--data", required=True,
                   help="the recording (Parquet from torch-payload import or simulate)")
    p.add_argument("--out-dir", default="data/replay")
    p.add_argument("--stream-parquet", action="store_true",
                   help="also write the per-sample stream (replay_stream.parquet)")
    p.add_argument("--trajectory", type=non_negative_int, default=None,
                   help="the trajectory whose isolated torques identify the payload "
                        "(default: the longest)")
    p.add_argument("--gain-std", type=relative_std, default=None,
                   help="relative std of each drive gain in the payload's std (default: as "
                        "identify sets it from the import: 0.05 for the controller's "
                        "constants, 0 for torques)")
    p.add_argument("--cutoff", type=positive_float, default=10.0,
                   help="low-pass of the isolation [Hz] (default 10)")
    p.add_argument("--rank", type=variance_rank, default=DEFAULT_RANK,
                   help=f"the deployed variance's rank per output (default {DEFAULT_RANK}; "
                        "never below the exact std), or 'full' (exact)")
    add_robot_arguments(p, robot_help="URDF of the payload regressor for a model without a "
                                      "physics prior (one with a prior uses its own)")
    p.add_argument("--wrench", default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=_cmd_replay)
