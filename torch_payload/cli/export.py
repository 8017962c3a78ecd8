"""``torch-payload export``: the serial predictor of two checkpoints as one deployable file.

    torch-payload export --effort-ckpt effort.ckpt --wrench-ckpt wrench.ckpt \\
        --out predictor.pt [--rank 32 | --rank full]

The file is TorchScript with the predictor's mean (float64) and variance: by default of
low rank with a bound on what the rank leaves out, so the std it reports is never below
the exact one (float32 factors; :mod:`torch_payload.models.export`); it runs with torch
alone (:func:`torch_payload.models.export.load_predictor`, or ``torch.jit.load``).
Bad checkpoints are refused in one line, as ``live`` refuses them; the file is written to
a temporary name and renamed.
"""

from __future__ import annotations

import argparse
from typing import Any

from torch_payload.cli._args import (
    DEFAULT_RANK,
    CommandError,
    check_input_file,
    check_output_file,
    variance_rank,
)

__all__ = ["add_parser"]

def _cmd_export(args: argparse.Namespace) -> int:
    check_input_file(args.effort_ckpt, "--effort-ckpt")
    check_input_file(args.wrench_ckpt, "--wrench-ckpt")
    check_output_file(args.out, "--out", inputs=[args.effort_ckpt, args.wrench_ckpt],
                      example="predictor.pt")
    from torch_payload.lightning.checkpoint import CheckpointError
    from torch_payload.models import GPPredictor, SerialPredictor

    try:
        serial = SerialPredictor.from_checkpoints(args.effort_ckpt, args.wrench_ckpt)
    except (CheckpointError, ValueError) as err:
        raise CommandError(" ".join(str(err).split())) from err
    sizes = {role: model.svgp.num_inducing
             for role, model in (("effort", serial.effort_model), ("wrench", serial.wrench_model))
             if isinstance(model, GPPredictor)}
    if args.rank is not None and (bad := {r: m for r, m in sizes.items() if args.rank > m}):
        role, m = next(iter(bad.items()))
        raise CommandError(f"--rank {args.rank}: the {role} model has {m} inducing points per "
                           f"output; give at most {m}, or --rank full for the exact variance")
    path = serial.export(args.out, rank=args.rank)
    variance = ("exact" if args.rank is None
                else f"rank {args.rank} per output, bounded from below by the exact one")
    size = path.stat().st_size / 1e6
    print(f"wrote {path} ({size:.1f} MB): effort GP ({sizes['effort']} inducing points) -> "
          f"wrench GP ({sizes['wrench']}), mean and variance ({variance}); load it with "
          "torch_payload.models.export.load_predictor")
    return 0


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "export", help="write the serial predictor of two checkpoints as one TorchScript file",
        description="The serial predictor (effort GP -> wrench GP -> isolated payload wrench) "
                    "with mean and variance as one TorchScript file that runs without "
                    "Lightning or GPyTorch.")
    p.add_argument("--effort-ckpt", required=True, help="EffortGP checkpoint")
    p.add_argument("--wrench-ckpt", required=True, help="WrenchGP checkpoint")
    p.add_argument("--out", required=True, help="the file to write, e.g. predictor.pt")
    p.add_argument("--rank", type=variance_rank, default=DEFAULT_RANK,
                   help=f"variance rank per output (default {DEFAULT_RANK}; the reported std "
                        "is never below the exact one; the latency and how far above it "
                        "lies per rank: benchmarks/README.md), or 'full' for the exact "
                        "variance (O(M^2) per sample)")
    p.set_defaults(func=_cmd_export)
