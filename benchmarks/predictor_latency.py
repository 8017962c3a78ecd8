"""One sample through the serial predictor at the study's size, each path side by side.

    .venv/bin/python benchmarks/predictor_latency.py [--samples 1000] [--ranks 16,32,64,128]
        [--trained-inducing 256 --trained-steps 300]

The shapes are those of ``tests/models/test_latency.py``: two 6-output GPs (effort, then
wrench, 18 inputs each) with 2,100 inducing points per output, standardizers fitted and a
non-trivial q(u) (random: only the shapes set the cost). One sample at a time, variance
included, the process left at torch's default thread count (every path sets one thread
for one row itself, which is what is being shown). p50 and p99 of:

- the GPyTorch path (``SerialPredictor`` of the two ``GPPredictor``);
- ``FastSVGP`` with the exact variance (``serial.precompute()``);
- the exported TorchScript file (``SerialPredictor.export``, ``load_predictor``) at each
  variance rank of ``--ranks``, and its mean alone.

Then the variance's error: the max and median relative error of the predicted std (with
the observation noise, as the predictor returns it) against the exact variance, per rank,
on held-out inputs, for (a) the latency model above (held-out: fresh draws from the
distribution its inducing points were drawn from) and (b) an effort GP trained on
simulated gripper-only Cartesian trajectories (``--trained-inducing`` points,
``--trained-steps`` Adam steps; held-out: a trajectory not trained on). Writes
``benchmarks/results/predictor_latency.json`` and prints a markdown table.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result

from torch_payload.models import FastSVGP, GPPredictor, SerialPredictor
from torch_payload.models.export import load_predictor

M = 2100  # the study's largest model (tests/models/test_latency.py)


def _test_module() -> Any:
    """tests/models/test_latency.py, loaded by path: its models are the shapes measured."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "tests" / "models" / "test_latency.py"
    spec = importlib.util.spec_from_file_location("_test_latency", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def latency_model(name: str, g: torch.Generator) -> GPPredictor:
    """The latency test's model (``tests/models/test_latency.py``): real sizes, fitted
    standardizers, a non-trivial q(u)."""
    model: GPPredictor = _test_module()._model(name, g)
    return model


def percentiles(f: Callable[[torch.Tensor], object], samples: torch.Tensor) -> dict[str, float]:
    times = []
    with torch.no_grad():
        for s in samples:
            t0 = time.perf_counter()
            f(s)
            times.append(time.perf_counter() - t0)
    ms = np.array(times[5:]) * 1e3  # the first calls warm caches and allocators
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "samples": int(ms.size)}


def std_errors(model: GPPredictor, x: torch.Tensor, ranks: list[int]) -> list[dict[str, Any]]:
    """Relative error of the rank-r std against the exact one at the rows ``x``."""
    def fast(rank: int | None) -> FastSVGP:
        return FastSVGP.from_svgp(
            model.svgp, variance=True, variance_rank=rank, x_mean=model.x_scaler.mean,
            x_std=model.x_scaler.std, y_mean=model.y_scaler.mean, y_std=model.y_scaler.std)

    _, exact = fast(None).predict(x)
    _, latent = fast(None).predict(x, observation_noise=False)
    out = []
    for r in ranks:
        _, var = fast(r).predict(x)
        rel = (var.sqrt() / exact.sqrt() - 1).abs()
        out.append({"rank": r, "max_rel_std_error": float(rel.max()),
                    "median_rel_std_error": float(rel.median())})
    out.append({"exact_std_range": [float(exact.sqrt().min()), float(exact.sqrt().max())],
                "latent_over_total_var_median": float((latent / exact).median())})
    return out


def trained_effort(inducing: int, steps: int, root: Path) -> tuple[GPPredictor, torch.Tensor]:
    """An effort GP trained on 7 simulated trajectories; the rows of an 8th, held out."""
    from torch_payload.datasets import read_dataset
    from torch_payload.sim import GenerationConfig, generate_dataset

    path = root / "gripper.parquet"
    generate_dataset(GenerationConfig(trajectories=8, chain_length=4, seed=3), path,
                     progress=False)
    frame = read_dataset(path).frame
    last = frame.trajectory_id.max()
    train, held = frame[frame.trajectory_id != last], frame[frame.trajectory_id == last]
    torch.manual_seed(0)
    model = GPPredictor("effort", inducing)
    fs = model.feature_set
    x = torch.as_tensor(train[list(fs.inputs)].to_numpy(copy=True))
    y = torch.as_tensor(train[list(fs.targets)].to_numpy(copy=True))
    model.initialize(x, y)
    opt = torch.optim.Adam(model.parameters(), lr=0.02)
    g = torch.Generator().manual_seed(0)
    model.train()
    for _ in range(steps):
        idx = torch.randint(0, x.shape[0], (512,), generator=g)
        opt.zero_grad()
        (-model.elbo(x[idx], y[idx], x.shape[0])).backward()
        opt.step()
    model.eval()
    return model, torch.as_tensor(held[list(fs.inputs)].to_numpy(copy=True))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--gpytorch-samples", type=int, default=60)
    p.add_argument("--exact-samples", type=int, default=200)
    p.add_argument("--ranks", default="16,32,64,128")
    p.add_argument("--trained-inducing", type=int, default=256)
    p.add_argument("--trained-steps", type=int, default=300)
    args = p.parse_args()
    ranks = [int(r) for r in args.ranks.split(",")]
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(f"load: {load}; torch threads {torch.get_num_threads()}", flush=True)

    g = torch.Generator().manual_seed(0)
    effort, wrench = latency_model("effort", g), latency_model("wrench", g)
    serial = SerialPredictor(effort, wrench).eval()
    sensors = torch.randn(args.samples + 5, 30, generator=g, dtype=torch.float64)
    rows: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        exported = {}
        for r in ranks:
            t0 = time.perf_counter()
            path = serial.export(Path(tmp) / f"rank{r}.pt", rank=r)
            print(f"exported rank {r} in {time.perf_counter() - t0:.1f} s"
                  f" ({path.stat().st_size / 1e6:.1f} MB)", flush=True)
            exported[r] = load_predictor(path)
        fast = serial.precompute(variance=True)
        serial(sensors[0])  # GPyTorch caches its Cholesky factors on the first eval call
        rows["GPyTorch (SerialPredictor of GPPredictor)"] = percentiles(
            lambda s: serial(s), sensors[: args.gpytorch_samples])
        rows["FastSVGP, exact variance"] = percentiles(
            lambda s: fast(s), sensors[: args.exact_samples])
        rows["FastSVGP, mean only"] = percentiles(
            lambda s: fast(s, variance=False), sensors)
        for r in ranks:
            predictor = exported[r]
            rows[f"exported, rank {r}"] = percentiles(lambda s, f=predictor: f(s), sensors)
        rows[f"exported, rank {ranks[0]}, mean only"] = percentiles(
            lambda s, f=exported[ranks[0]]: f(s, variance=False), sensors)
        # one exported file checked against the fast path on the samples (same formula)
        out = exported[ranks[-1]](sensors[:50])
        ref = fast(sensors[:50])
        mean_diff = float((out.wrench - ref.wrench).abs().max())

    held = torch.randn(2000, effort.feature_set.input_dim, generator=g, dtype=torch.float64)
    held = effort.x_scaler.inverse(held)
    err_latency = std_errors(effort, held, ranks)
    print("latency model std errors:", err_latency, flush=True)
    err_trained: list[dict[str, Any]] = []
    if args.trained_steps > 0:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            model, x_held = trained_effort(args.trained_inducing, args.trained_steps, Path(tmp))
            print(f"trained effort GP (M={args.trained_inducing}) in"
                  f" {time.perf_counter() - t0:.0f} s", flush=True)
            trained_ranks = sorted({r for r in ranks if r < args.trained_inducing}
                                   | {args.trained_inducing // 2, args.trained_inducing})
            err_trained = std_errors(model, x_held, trained_ranks)
    load_after = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()

    lines = [f"One sample, serial (effort -> wrench), M = {M} per output, variance included"
             " unless said; every path sets one thread for one row.", "",
             "| path | p50 ms | p99 ms |", "| --- | ---: | ---: |"]
    lines += [f"| {k} | {v['p50_ms']:.3f} | {v['p99_ms']:.3f} |" for k, v in rows.items()]
    lines += ["", "Relative error of the std (with observation noise) against the exact"
              " variance, held-out inputs:", "",
              "| model | rank | max | median |", "| --- | ---: | ---: | ---: |"]
    for label, errs in ((f"latency model (M={M}, random q(u))", err_latency),
                        (f"trained effort GP (M={args.trained_inducing})", err_trained)):
        lines += [f"| {label} | {e['rank']} | {e['max_rel_std_error']:.2e} |"
                  f" {e['median_rel_std_error']:.2e} |" for e in errs if "rank" in e]
    table = "\n".join(lines)
    print(table)
    print(f"exported vs FastSVGP mean, max abs difference: {mean_diff:.2e}")
    print(f"load before: {load}\nload after: {load_after}")
    write_result("predictor_latency", {
        "command": " ".join(["benchmarks/predictor_latency.py", *sys.argv[1:]]),
        "load_before": load, "load_after": load_after, "inducing": M, "latency": rows,
        "mean_max_abs_difference_exported_vs_fast": mean_diff,
        "std_error_latency_model": err_latency, "std_error_trained_effort": err_trained,
        "trained_inducing": args.trained_inducing, "trained_steps": args.trained_steps})


if __name__ == "__main__":
    main()
