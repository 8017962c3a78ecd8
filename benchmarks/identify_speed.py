"""The batch identification end to end, both routes: a 50 s recording and its 40 s calibration.

    nice .venv/bin/python benchmarks/identify_speed.py [--repeats 5] [--rate 100]

Simulates (once, cached in ``data/identify_speed/``) a 50 s ``excitation`` recording of the
nominal UR5 holding a 1.2 kg box and a 40 s gripper-only one, ``realistic`` noise, resampled
to ``--rate`` Hz as a robot's log would be (the simulator records at 125 Hz), and times
``identify_payload`` on them as ``torch-payload identify`` runs it: the files read, the
calibration included, one thread (torch and BLAS limited before they are imported). Both the
wall clock and the process's CPU time, median and worst of ``--repeats`` (the first call of
each route warms the caches of the URDF readers and is not counted; it is reported apart).
Issue 20's target: under 0.5 s on both routes. On a shared machine the wall clock carries
the other load; the CPU time much less so.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: before numpy and torch are imported

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result  # noqa: E402

from torch_payload.datasets import Dataset, read_dataset, write_dataset  # noqa: E402
from torch_payload.sim import GenerationConfig, generate_dataset  # noqa: E402
from torch_payload.usecases.identify import identify_payload  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "identify_speed"
TARGET_S = 0.5
MASS = 1.2


def _resampled(ds: Dataset, rate: float) -> Dataset:
    """Every column linearly interpolated onto a ``rate`` Hz clock per trajectory."""
    import dataclasses

    import pandas as pd

    parts = []
    for _, g in ds.frame.groupby("trajectory_id", sort=False):
        t = g["t"].to_numpy()
        tn = np.arange(t[0], t[-1], 1.0 / rate)
        cols = {c: np.interp(tn, t, g[c].to_numpy()) for c in g.columns
                if c not in ("t", "trajectory_id")}
        parts.append(pd.DataFrame({"t": tn, **cols, "trajectory_id": g["trajectory_id"].iloc[0]
                                   })[list(g.columns)])
    frame = pd.concat(parts, ignore_index=True)
    return Dataset(frame, dataclasses.replace(ds.metadata, sample_rate_hz=rate))


def _recordings(rate: float) -> tuple[Path, Path]:
    DATA.mkdir(parents=True, exist_ok=True)
    out = []
    for name, payload, seed, duration in (("payload", f"box:mass={MASS},size=0.1x0.1x0.1", 3,
                                           50.0), ("gripper", "none", 4, 40.0)):
        path = DATA / f"{name}_{rate:g}hz.parquet"
        if not path.exists():
            raw = DATA / f"{name}_raw.parquet"
            if not raw.exists():
                generate_dataset(GenerationConfig(dataset="excitation", trajectories=1,
                                                  seed=seed, payload=payload,
                                                  noise="realistic",
                                                  excitation_duration=duration), raw,
                                 progress=False)
            ds = _resampled(read_dataset(raw), rate)
            write_dataset(ds.frame, ds.metadata, path)
        out.append(path)
    return out[0], out[1]


def _time(data: Path, cal: Path, source: str, repeats: int) -> dict[str, Any]:
    t0, c0 = time.perf_counter(), time.process_time()
    first = identify_payload(data, calibration=cal, source=source)
    cold = (time.perf_counter() - t0, time.process_time() - c0)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        identify_payload(data, calibration=cal, source=source)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    mass = float(first.parameters.mass)
    return {"source": source, "first_call_wall_s": cold[0], "first_call_cpu_s": cold[1],
            "wall_s": wall, "cpu_s": cpu, "wall_median_s": statistics.median(wall),
            "wall_worst_s": max(wall), "cpu_median_s": statistics.median(cpu),
            "cpu_worst_s": max(cpu), "mass_kg": mass, "mass_std_kg": float(first.result.std[0]),
            "samples": int(first.result.n_samples)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    data, cal = _recordings(args.rate)
    rows = [_time(data, cal, source, args.repeats) for source in ("wrench", "effort")]
    load = os.getloadavg()
    write_result("identify_speed", {"args": vars(args), "rows": rows, "load_avg": load,
                                    "target_s": TARGET_S})
    lines = ["## Batch identification end to end (`identify_speed.py`, nominal plant)", "",
             f"A 50 s `excitation` recording (1.2 kg box, `realistic` noise, resampled to "
             f"{args.rate:g} Hz) and its 40 s gripper-only calibration, `identify_payload` as "
             "the command runs it (files read, calibration included), one thread; median "
             f"(worst) of {args.repeats}, after a first call that warms the URDF caches. "
             f"Load average during the run {load[0]:.1f} (2 shared cores). Target (issue "
             f"20): under {TARGET_S} s.", "",
             "| route | wall s | CPU s | first call wall / CPU s | mass kg (truth 1.2) | "
             "target |", "|---|---|---|---|---|---|"]
    for r in rows:
        met = "met" if r["cpu_median_s"] < TARGET_S else "**missed**"
        lines.append(f"| {r['source']} | {r['wall_median_s']:.2f} ({r['wall_worst_s']:.2f}) "
                     f"| {r['cpu_median_s']:.2f} ({r['cpu_worst_s']:.2f}) | "
                     f"{r['first_call_wall_s']:.2f} / {r['first_call_cpu_s']:.2f} | "
                     f"{r['mass_kg']:.4f} +- {r['mass_std_kg']:.4f} | {met} (CPU) |")
    text = "\n".join(lines)
    print(text)
    update_readme("identify_speed", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
