"""``torch-payload live``: the study's live test of the learned route."""

from __future__ import annotations

import argparse
from typing import Any

from torch_payload.cli._args import (
    CommandError,
    add_robot_arguments,
    check_input_file,
    check_output_dir,
    check_robot_file,
    non_negative_int,
    payload_spec,
    positive_int,
)

__all__ = ["add_parser"]


def _cmd_live(args: argparse.Namespace) -> int:
    from torch_payload.lightning.checkpoint import CheckpointError
    from torch_payload.usecases.live import run_live

    check_input_file(args.effort, "--effort")
    check_input_file(args.wrench, "--wrench")
    check_robot_file(args.robot, args.base_frame, args.sensor_frame)
    check_output_dir(args.out_dir, "--out-dir")
    try:
        result = run_live(args.effort, args.wrench, dataset=args.dataset,
                          trajectories=args.trajectories, seed=args.seed, payload=args.payload,
                          noise=args.noise, plant=args.plant, plant_seed=args.plant_seed,
                          robot=args.robot, base_frame=args.base_frame,
                          sensor_frame=args.sensor_frame, out_dir=args.out_dir,
                          progress=not args.quiet, tare=args.tare, identify=args.identify)
    except (CheckpointError, ValueError, FileNotFoundError) as err:
        raise CommandError(str(err).replace("\n", " ")) from err
    print(result.table())
    print(f"wrote {args.out_dir}/live.json and {args.out_dir}/live.png")
    return 0


def add_parser(sub: Any) -> None:
    p = sub.add_parser("live", help="stream new simulated trajectories through the models",
                       description="The study's live test: new trajectories, one sample at a "
                                   "time, serial GP predictor (the deployable low-rank path, "
                                   "with its std; one thread) beside the Newton-Euler "
                                   "baseline; prints the latency p50/p99 it measured. The F/T "
                                   "sensor is re-zeroed at each trajectory's starting rest by "
                                   "default, and its offsets are then known.")
    p.add_argument("--effort", required=True, help="EffortGP checkpoint")
    p.add_argument("--wrench", required=True, help="WrenchGP checkpoint")
    p.add_argument("--dataset", default="cartesian")
    p.add_argument("--trajectories", type=positive_int, default=100)
    p.add_argument("--seed", type=non_negative_int, default=1,
                   help="must differ from the training seeds")
    p.add_argument("--payload", type=payload_spec, default="none")
    p.add_argument("--noise", default="none")
    p.add_argument("--plant", default="nominal")
    p.add_argument("--plant-seed", type=non_negative_int, default=0)
    add_robot_arguments(p)
    p.add_argument("--out-dir", default="data/live")
    p.add_argument("--tare", default="rest", choices=("rest", "none"),
                   help="rest (default): re-zero the F/T sensor at each trajectory's starting "
                        "rest (a recording without one is refused, naming --tare none); its "
                        "offsets are then known and not estimated again, online neither; "
                        "none: keep the recorded wrench (offsets estimated)")
    p.add_argument("--identify", action="store_true",
                   help="also identify the payload online over the live stream (F/T route "
                        "and from the GP-isolated wrench): running estimate, convergence")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_live)
