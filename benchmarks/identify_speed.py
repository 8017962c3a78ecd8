"""The batch identification end to end, both routes: a 50 s recording and its 40 s calibration.

    nice .venv/bin/python benchmarks/identify_speed.py [--repeats 5] [--rate 100] \
        [--baseline OTHER_CHECKOUT]

Simulates (once, cached in ``data/identify_speed/``) a 50 s ``excitation`` recording of the
nominal UR5 holding a 1.2 kg box and a 40 s gripper-only one, ``realistic`` noise, resampled
to ``--rate`` Hz as a robot's log would be (the simulator records at 125 Hz), and times
``identify_payload`` on them as ``torch-payload identify`` runs it: the files read, the
calibration included, one thread (torch and BLAS limited before they are imported). Both the
wall clock and the process's CPU time, median and worst of ``--repeats`` (the first call of
each route warms the caches of the URDF readers and is not counted; it is reported apart).
Issue 20's target: under 0.5 s on both routes. On a shared machine the wall clock carries
the other load; the CPU time much less so.

``--baseline DIR`` also times the package of another checkout (e.g. ``git worktree add
/tmp/base <commit>``) on the same files, side by side: each round runs one process of this
tree and one of the other, alternately, ``--repeats`` calls each after a warm-up call, and
the table gives both medians and their ratio (the load moves both alike).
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


def _child(tree: Path, data: Path, cal: Path, repeats: int) -> dict[str, list[float]]:
    """CPU seconds of ``repeats`` calls per route in a fresh process importing the package
    of ``tree`` (after one warm-up call each)."""
    import json
    import subprocess

    code = ("import os, sys, json, time\n"
            "import torch\n"
            "torch.set_num_threads(1)\n"
            "from torch_payload.usecases.identify import identify_payload\n"
            "d, c, n = sys.argv[1], sys.argv[2], int(sys.argv[3])\n"
            "out = {}\n"
            "for src in ('wrench', 'effort'):\n"
            "    identify_payload(d, calibration=c, source=src)\n"
            "    ts = []\n"
            "    for _ in range(n):\n"
            "        t = time.process_time()\n"
            "        identify_payload(d, calibration=c, source=src)\n"
            "        ts.append(time.process_time() - t)\n"
            "    out[src] = ts\n"
            "print(json.dumps(out))\n")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, "-c", code, str(data), str(cal), str(repeats)],
                          env=env, cwd=str(tree), capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _side_by_side(base: Path, data: Path, cal: Path, repeats: int, rounds: int = 3
                  ) -> dict[str, Any]:
    if not (base / "torch_payload" / "__init__.py").exists():
        raise SystemExit(f"--baseline: expected a checkout with torch_payload/, got {base}")
    times: dict[str, dict[str, list[float]]] = {"this": {}, "baseline": {}}
    for _ in range(rounds):
        for name, tree in (("baseline", base), ("this", ROOT)):
            for src, ts in _child(tree, data, cal, repeats).items():
                times[name].setdefault(src, []).extend(ts)
    import subprocess

    commit = subprocess.run(["git", "-C", str(base), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True, check=False).stdout.strip()
    out: dict[str, Any] = {"baseline": str(base), "commit": commit or "?", "rounds": rounds,
                           "cpu_s": times}
    for src in ("wrench", "effort"):
        a, b = (statistics.median(times[k][src]) for k in ("this", "baseline"))
        out[src] = {"this_median_s": a, "baseline_median_s": b, "ratio": b / a,
                    "this_worst_s": max(times["this"][src]),
                    "baseline_worst_s": max(times["baseline"][src])}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout to time side by side (its package, same files)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    data, cal = _recordings(args.rate)
    rows = [_time(data, cal, source, args.repeats) for source in ("wrench", "effort")]
    side = (None if args.baseline is None
            else _side_by_side(args.baseline.resolve(), data, cal, args.repeats))
    load = os.getloadavg()
    write_result("identify_speed", {"args": {**vars(args), "baseline": str(args.baseline)},
                                    "rows": rows, "load_avg": load, "target_s": TARGET_S,
                                    "side_by_side": side})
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
    if side is not None:
        lines += ["", f"Side by side with the package of commit {side['commit']} (the same "
                  f"files; {side['rounds']} rounds of one process each, alternately, "
                  f"{args.repeats} calls a process): CPU s median (worst).", "",
                  "| route | this tree | baseline | baseline / this |", "|---|---|---|---|"]
        for src in ("wrench", "effort"):
            r = side[src]
            lines.append(f"| {src} | {r['this_median_s']:.3f} ({r['this_worst_s']:.3f}) | "
                         f"{r['baseline_median_s']:.3f} ({r['baseline_worst_s']:.3f}) | "
                         f"{r['ratio']:.2f}x |")
    text = "\n".join(lines)
    print(text)
    update_readme("identify_speed", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
