"""Our GPyTorch SVGP against the study's library (GPy), and the serial predictor's latency.

    nice .venv/bin/python benchmarks/gp.py [--rows 7000] [--steps 1500] [--gpy-iters 1000]
        [--gpy-independent-iters 200] [--skip-gpy] [--skip-latency | --latency-only]
        [--lr 0.1] [--lr-schedule constant|cosine] [--batch-size 256] [--resolve-every 0]
        [--q-start closed_form|prior] [--order-seed K]  (K: our mini-batch order only, the
        run-to-run spread on the same rows)

Needs GPy (``pip install GPy``, an optional benchmark dependency) unless ``--skip-gpy``.

Part 1, training: the effort model (x = q, qd, qdd -> the 6 efforts) on ``--rows`` random
training rows of a simulated ``cartesian`` dataset (nominal plant, no noise, no payload),
tested on held-out trajectories of the same file (``PayloadDataModule(split="trajectory")``:
no test trajectory has a row in training). All models see the same rows, standardized by
the same statistics (our :class:`~torch_payload.models.Standardizer`, fitted on the training
rows), start from the same k-means inducing points (3 % of the rows), the same length-scale
(sqrt(D)) and the same noise floor (1e-4 of a unit target variance), and run on one CPU
thread each (torch and BLAS). Times are CPU seconds of this process (``time.process_time``),
which a shared machine's other load disturbs far less than wall seconds; wall seconds are
recorded too.

- ours: :class:`~torch_payload.models.GPPredictor` (independent outputs, each with its own
  ARD-RBF kernel, inducing points and noise), float32, Adam on the mini-batch ELBO, the
  ELBO and optimizer of :class:`~torch_payload.lightning.GPModule` without Lightning's loop.
  Held-out RMSE is evaluated every ``--eval-every`` steps with the clock stopped.
- GPy shared: one ``GPy.models.SparseGPRegression`` with all 6 outputs as columns of Y: one
  ARD-RBF kernel, one set of inducing points and one noise for all six outputs. This is
  what GPy offers for a multi-output sparse GP and how the study's 18 -> 6 models are built.
  Default optimizer (L-BFGS-B), ``--gpy-iters`` iterations at most (GPy's default 1000).
- GPy independent: six single-output ``SparseGPRegression`` models, one per effort: the
  same model class as ours (independent kernels, inducing points and noises), Titsias'
  collapsed bound instead of the SVGP ELBO. ``--gpy-independent-iters`` each.

The speed-up is GPy's optimisation time over the time our model took to first reach a
held-out RMSE equal to or better than GPy's final one (issue target: >= 15x).

``--recipe conjugate`` trains ours as ``GPModule(variational="conjugate")`` does
(a ``--hyper-inducing``-point model learns the kernel, mean and noise by NGD + Adam; every
``--eval-every`` of its steps the full model's q(u) and noise are solved in closed form on
all rows, inside the clock); ``--recipe adam`` (the default) is Adam on everything. At
7,000 rows and 210 inducing points Adam is the faster of the two to GPy's RMSE: the
conjugate recipe's inducing points stay at their k-means places, and at this M that costs
more accuracy than its closed-form q(u) saves time (measured: held-out RMSE 1.41 after
600 small-model steps / 21 s CPU, 1.25 after 1,500 steps with lr 0.1 / 68 s, against GPy
independent's 1.114 and Adam's 1.053).
``--recipe natural`` is NGD (``--ngd-lr``) on q(u) and Adam on the rest (learnt inducing
points), ``GPModule(variational="natural")``; it was not faster here either (measured
2026-12-17, load 2.4: held-out RMSE 2.34 after 25 steps, 2.11 after 325 steps / 38 s CPU,
0.11 s a step against Adam's 0.06; stopped there).
Also tried for the adam recipe, to reach GPy's RMSE in fewer CPU seconds (measured
2026-12-17, load 2, one thread, ``--gpy-from``; first reach of 1.114, CPU s / step):
``--lr-schedule cosine`` (``GPModule(lr_schedule="cosine")``) over 1,500 steps 63 s /
1,175, over 1,000 steps never (1.30 at the end), over 1,000 steps from ``--lr 0.2`` never
(1.15); ``--batch-size 128`` 69 s / 1,875 (a step 37 ms against 49 ms at 256: the cost is
mostly K_ZZ's factor and its gradient, O(T M^3), not the batch, while progress per step
falls); ``--resolve-every 100`` (q(u) and the noise set to their closed-form optimum over
all rows every 100 Adam steps) 74 s / 1,200. The constant rate 0.1 at 256 rows stays the
recipe: the held-out RMSE is limited by how fast the kernel and inducing points move.
``--q-start closed_form`` (the default) starts q(u) and the noise at their closed-form
optimum over the training rows (``GPModule(q_start="closed_form")``, inside the clock);
``--q-start prior`` is GPyTorch's start. Measured 2026-12-18 over four ``--order-seed``
(the mini-batch order only): first reach of GPy's RMSE at steps 675-900 against 1,175-1,325.

``--gpy-from results/gp.json`` reuses GPy's results of an earlier run on the same rows
(checked) instead of refitting GPy; the table marks them "recorded run".

Part 2, latency: one sample at a time through the serial predictor (effort GP, then wrench
GP) at 2,100 inducing points per output, one CPU thread: the precomputed fast path with the
mean only and with the variance, and GPyTorch's own path for reference. The models and the
timing loop are those of ``tests/models/test_latency.py`` (imported, not copied); their
parameters are random, which does not change the cost (only the shapes do). Target: p99
under 2 ms.

Results: ``results/gp.json`` and the ``gp`` block of the README (a run with ``--skip-*`` or
``--latency-only`` writes ``results/gp_partial.json`` and leaves the README alone).
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

from torch_payload.datasets import read_dataset
from torch_payload.lightning import PayloadDataModule
from torch_payload.lightning.modules import LR_SCHEDULES, lr_scheduler
from torch_payload.models import (
    FastSVGP,
    GPPredictor,
    RegressionMetrics,
    SerialPredictor,
    regression_metrics,
)
from torch_payload.models._settings import DEFAULT_NOISE_FLOOR
from torch_payload.models.svgp import adam
from torch_payload.sim import GenerationConfig, generate_dataset

REPO = Path(__file__).resolve().parents[1]

#: The training recipe of our SVGP here and in gp_sweep.py: Adam at 0.1 on mini-batches
#: of 256 rows. Measured on 7,000 cartesian rows (210 inducing points): lr 0.2 diverges
#: (held-out RMSE back up after 800 steps), lr 0.05 needs twice the steps of 0.1; the
#: held-out RMSE per step is nearly the same for batches of 256, 512 and the full 7,000
#: rows (Adam's step size, not the gradient noise, limits the pace), and a step costs
#: ~ batch x M^2 x outputs, so the smallest of those batches is the fastest.
LEARNING_RATE = 0.1
BATCH_SIZE = 256
#: The conjugate recipe's small model (GPyTorch's NGD example step 0.1; Adam 0.05 for the
#: kernel, mean and noise, as the study-size configs) and its inducing points.
CONJUGATE_LR = 0.05
CONJUGATE_NGD_LR = 0.1
HYPER_INDUCING = 64
#: Rows per chunk when predicting many rows through the fast path: a chunk holds
#: rows x outputs x M kernel values (4,096 x 6 x 2,100 float64 = 413 MB at the largest M).
EVAL_CHUNK_ROWS = 4096
#: The issue's targets.
SPEEDUP_TARGET = 15.0
LATENCY_TARGET_MS = 2.0


# ---------------------------------------------------------------------- data


def dataset_path(data_dir: Path, kind: str, trajectories: int, seed: int) -> Path:
    """Where the benchmarks keep a simulated dataset (never a name the configs use)."""
    return data_dir / f"gp_{kind}_seed{seed}_n{trajectories}.parquet"


def ensure_dataset(data_dir: Path, kind: str, trajectories: int, seed: int) -> Path:
    """Simulate ``trajectories`` gripper-only, noise-free trajectories of ``kind`` on the
    nominal plant into ``data_dir`` unless a file with exactly that content is there."""
    path = dataset_path(data_dir, kind, trajectories, seed)
    cfg = GenerationConfig(dataset=kind, trajectories=trajectories, seed=seed,
                           payload="none", noise="none", plant="nominal")
    if path.exists():
        meta = read_dataset(path).metadata
        if (meta.kind, meta.seed, meta.noise_model, meta.extra.get("trajectories"),
                meta.extra.get("plant")) == (kind, seed, "none", trajectories, "nominal"):
            return path
    t0 = time.perf_counter()
    summary = generate_dataset(cfg, path, progress=False)
    print(f"{summary.line()} [{time.perf_counter() - t0:.0f} s]", flush=True)
    return path


# ---------------------------------------------------------------------- metrics


def predict_mean(fast: FastSVGP, x: torch.Tensor, chunk: int = EVAL_CHUNK_ROWS) -> torch.Tensor:
    """``fast.predict_mean`` over ``x: (N, D)`` in chunks (bounded memory)."""
    return torch.cat([fast.predict_mean(x[i : i + chunk]) for i in range(0, len(x), chunk)])


def metrics_record(m: RegressionMetrics, names: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """The study's four metrics averaged over outputs, and per output, as plain floats."""
    out: dict[str, Any] = {k: m.average(k) for k in ("mae", "mse", "rmse", "r2")}
    out["rows"] = m.n
    out["per_output"] = {name: {k: float(getattr(m, k)[j]) for k in ("mae", "mse", "rmse", "r2")}
                         for j, name in enumerate(names)}
    return out


# ---------------------------------------------------------------------- our SVGP


def first_reach(trace: list[dict[str, Any]], rmse: float) -> dict[str, Any] | None:
    """The first evaluation of a training ``trace`` at or below held-out ``rmse``, or None."""
    return next((r for r in trace if r["rmse"] <= rmse), None)


def train_svgp(
    gp: GPPredictor,
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    steps: int,
    evaluate: Callable[[GPPredictor], dict[str, Any]],
    eval_every: int,
    batch_size: int = BATCH_SIZE,
    lr: float = LEARNING_RATE,
    ngd_lr: float | None = None,
    seed: int = 0,
    reference_elbo: bool = False,
    schedule: str = "constant",
    resolve_every: int = 0,
    q_start: str = "prior",
) -> list[dict[str, Any]]:
    """Adam on the mini-batch ELBO of an initialised ``gp``; ``evaluate`` every
    ``eval_every`` steps (and at the end) with the clocks stopped. With ``ngd_lr`` (a
    natural-gradient ``gp``): NGD of that step on q(u) and Adam on the rest, as
    ``GPModule(variational="natural")`` trains. ``reference_elbo``: GPyTorch's
    ``VariationalELBO`` itself rather than the direct computation of the same ELBO that
    :meth:`MultitaskSVGP.elbo <torch_payload.models.MultitaskSVGP.elbo>` runs.

    Args:
        x: ``(N, D)``, y: ``(N, T)`` training rows, physical units.

    Returns:
        one record per evaluation: ``step``, ``cpu_s``, ``wall_s`` (training only), the
        batch ``elbo`` and what ``evaluate`` returned.
    """
    xs, ys = gp.standardize(x, y)
    assert ys is not None
    n = xs.shape[0]
    batch_size = min(batch_size, n)
    import gpytorch

    svgp = gp.svgp
    opts: list[torch.optim.Optimizer] = (
        [adam(gp.parameters(), lr=lr)] if ngd_lr is None else
        [gpytorch.optim.NGD(svgp.variational_parameters(), num_data=n, lr=ngd_lr),
         adam(svgp.hyperparameters(), lr=lr)])
    scheds = [lr_scheduler(opts[-1], schedule, steps)]
    g = torch.Generator().manual_seed(seed)
    order, pos = torch.randperm(n, generator=g), 0
    trace: list[dict[str, Any]] = []
    cpu = wall = 0.0
    if q_start == "closed_form":  # GPModule(q_start="closed_form"), inside the clock
        c0, w0 = time.process_time(), time.perf_counter()
        gp.solve_variational(x, y)
        cpu += time.process_time() - c0
        wall += time.perf_counter() - w0
    gp.train()
    for step in range(1, steps + 1):
        c0, w0 = time.process_time(), time.perf_counter()
        if pos + batch_size > n:  # a new epoch: reshuffle (the last partial batch is dropped)
            order, pos = torch.randperm(n, generator=g), 0
        idx = order[pos : pos + batch_size]
        pos += batch_size
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        loss = -svgp.elbo(xs[idx], ys[idx], n, reference=reference_elbo)
        loss.backward()
        for opt in opts:
            opt.step()
        for sched in scheds:
            sched.step()
        if resolve_every and (step == 1 or step % resolve_every == 0):
            gp.solve_variational(x, y, chunk_rows=n)  # one chunk: all rows at once
            svgp.base_strategy._clear_cache()
        cpu += time.process_time() - c0
        wall += time.perf_counter() - w0
        if step % eval_every == 0 or step == steps:
            if ngd_lr is not None:
                svgp.base_strategy._clear_cache()  # q(u) memoised before the last NGD step
            with torch.no_grad():
                record = {"step": step, "cpu_s": cpu, "wall_s": wall,
                          "elbo": -float(loss.detach()), **evaluate(gp)}
            trace.append(record)
            print(f"  ours step {step:5d}  cpu {cpu:7.1f} s  held-out RMSE {record['rmse']:.4f}"
                  f"  R^2 {record['r2']:.4f}", flush=True)
            gp.train()
    return trace


def train_conjugate(
    gp: GPPredictor,
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    steps: int,
    evaluate: Callable[[GPPredictor], dict[str, Any]],
    eval_every: int,
    hyper_inducing: int,
    batch_size: int = BATCH_SIZE,
    lr: float = CONJUGATE_LR,
    ngd_lr: float = CONJUGATE_NGD_LR,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """``GPModule(variational="conjugate")``'s recipe without Lightning's loop: a small
    model (``hyper_inducing`` of ``gp``'s k-means points) learns the kernel, mean and noise
    by NGD + Adam; every ``eval_every`` of its steps they are copied into ``gp``, whose q(u)
    and noise are solved in closed form over all rows (clock running), then ``evaluate``
    runs with the clocks stopped.

    Returns:
        one record per evaluation, as :func:`train_svgp`'s (``step``: the small model's).
    """
    from torch_payload.models.svgp import MultitaskSVGP

    xs, ys = gp.standardize(x, y)
    assert ys is not None
    svgp = gp.svgp
    g = torch.Generator().manual_seed(seed)
    pick = torch.randperm(svgp.num_inducing, generator=g)[:hyper_inducing]
    small = MultitaskSVGP(min(hyper_inducing, svgp.num_inducing), svgp.input_dim,
                          svgp.num_tasks, natural_gradient=True,
                          inducing_points=svgp.inducing_points[:, pick].detach())
    trace: list[dict[str, Any]] = []
    cpu = wall = 0.0
    done = 0
    while done < steps:
        chunk = min(eval_every, steps - done)
        c0, w0 = time.process_time(), time.perf_counter()
        small.fit_minibatch(xs, ys, steps=chunk, batch_size=batch_size, lr=lr, ngd_lr=ngd_lr,
                            seed=seed + done)
        svgp.copy_hyperparameters_(small)
        elbo = gp.solve_variational(x, y, chunk_rows=EVAL_CHUNK_ROWS)
        cpu += time.process_time() - c0
        wall += time.perf_counter() - w0
        done += chunk
        with torch.no_grad():
            record = {"step": done, "cpu_s": cpu, "wall_s": wall, "elbo": elbo, **evaluate(gp)}
        trace.append(record)
        print(f"  ours step {done:5d}  cpu {cpu:7.1f} s  held-out RMSE {record['rmse']:.4f}"
              f"  R^2 {record['r2']:.4f}", flush=True)
    return trace


# ---------------------------------------------------------------------- GPy


def fit_gpy(
    xs: np.ndarray, ys: np.ndarray, z: np.ndarray, *, max_iters: int
) -> tuple[Any, dict[str, Any]]:
    """One ``GPy.models.SparseGPRegression`` on standardized ``xs: (N, D)``, ``ys: (N, T)``
    (T columns share its kernel), inducing points starting at ``z: (M, D)``, ARD-RBF kernel
    starting at length-scale sqrt(D), noise bounded below by our noise floor."""
    try:
        import GPy
    except ImportError as exc:  # an optional benchmark dependency
        raise SystemExit(
            "GPy: not installed; `.venv/bin/pip install GPy` (or run with --skip-gpy)"
        ) from exc
    d = xs.shape[1]
    kernel = GPy.kern.RBF(d, ARD=True, lengthscale=np.full(d, np.sqrt(d)), variance=1.0)
    model = GPy.models.SparseGPRegression(xs, ys, kernel=kernel, Z=z.copy())
    # The same start and floor as ours (MultitaskSVGP: noise 1e-2, floor 1e-4, unit targets).
    model.Gaussian_noise.variance = 1e-2
    model.Gaussian_noise.variance.constrain_bounded(DEFAULT_NOISE_FLOOR, 10.0, warning=False)
    c0, w0 = time.process_time(), time.perf_counter()
    model.optimize("lbfgsb", max_iters=max_iters, messages=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    run = model.optimization_runs[-1]
    info = {"cpu_s": cpu, "wall_s": wall, "max_iters": max_iters,
            "function_evaluations": int(getattr(run, "funct_eval", -1)),
            "status": str(run.status), "noise_variance": float(model.Gaussian_noise.variance[0])}
    return model, info


def gpy_predict(models: list[Any], xs: np.ndarray) -> np.ndarray:
    """Predictive means of the models' outputs, side by side: ``(N, sum of outputs)``."""
    means = []
    for model in models:
        parts = [model.predict(xs[i : i + EVAL_CHUNK_ROWS])[0]
                 for i in range(0, len(xs), EVAL_CHUNK_ROWS)]
        means.append(np.concatenate(parts))
    return np.concatenate(means, axis=1)


def recorded_gpy(path: Path, *, train_rows: int, test_rows: int, num_inducing: int, seed: int,
                 trace: list[dict[str, Any]]) -> dict[str, Any]:
    """GPy's results from an earlier run of this script (``results/gp.json``), on the same
    rows (checked: training and test rows, inducing points, seed), with our speed-up
    recomputed against this run's trace. GPy is float64 L-BFGS-B from fixed starts on
    fixed rows, so its result does not change between runs; its CPU seconds were measured
    on the machine of that run (recorded with it)."""
    import json

    old = json.loads(Path(path).read_text())
    cmp = old.get("comparison") or {}
    same = (cmp.get("train_rows"), cmp.get("test_rows"), cmp.get("num_inducing"),
            cmp.get("dataset", {}).get("seed"))
    if same != (train_rows, test_rows, num_inducing, seed) or not cmp.get("gpy"):
        raise SystemExit(
            f"--gpy-from {path}: its GPy run was on (train rows, test rows, inducing, seed)"
            f" {same}, this one on {(train_rows, test_rows, num_inducing, seed)}; rerun GPy"
        )
    out: dict[str, Any] = {}
    for key, g in cmp["gpy"].items():
        reach = first_reach(trace, g["test"]["rmse"])
        speedup = None if reach is None else g["cpu_s"] / max(reach["cpu_s"], 1e-9)
        out[key] = {**g, "recorded": {"from": str(path), "date": old.get("machine", {}).get("date"),
                                      "machine": old.get("machine")},
                    "ours_reaches_rmse_at": None if reach is None else
                    {k: reach[k] for k in ("step", "cpu_s", "wall_s", "rmse", "r2")},
                    "speedup_to_equal_rmse": speedup,
                    "speedup_full_budget": g["cpu_s"] / trace[-1]["cpu_s"],
                    "meets_target": speedup is not None and speedup >= SPEEDUP_TARGET}
        at = "never" if reach is None else f"{reach['cpu_s']:.1f} s cpu"
        print(f"  {key} (recorded): held-out RMSE {g['test']['rmse']:.4f}, {g['cpu_s']:.1f} s"
              f" cpu; ours reaches it after {at}: speed-up {speedup}", flush=True)
    return out


# ---------------------------------------------------------------------- part 1


def compare_with_gpy(args: argparse.Namespace) -> dict[str, Any]:
    path = ensure_dataset(args.data_dir, "cartesian", args.trajectories, args.seed)
    dm = PayloadDataModule(str(path), features="effort", split="trajectory",
                           val_fraction=0.0, test_fraction=args.test_fraction,
                           subsample=args.rows, seed=args.seed)
    dm.setup()
    x, y = dm.train_arrays()
    test = dm.trajectories("test")
    xt = torch.cat([b["x"] for b in test])
    yt = torch.cat([b["y"] for b in test])
    assert dm.feature_set is not None
    names = dm.feature_set.targets
    num_inducing = max(1, round(args.inducing_fraction * args.rows))
    print(f"effort model: {len(x)} training rows, {num_inducing} inducing points; held-out"
          f" test: {len(test)} trajectories, {len(xt)} rows", flush=True)

    torch.manual_seed(args.seed)
    gp = GPPredictor("effort", num_inducing, natural_gradient=args.recipe == "natural")
    c0 = time.process_time()
    gp.initialize(x, y, seed=args.seed)
    init_cpu = time.process_time() - c0

    def evaluate(model: GPPredictor) -> dict[str, Any]:
        m = regression_metrics(predict_mean(model.precompute(variance=False), xt), yt)
        return {"rmse": m.average("rmse"), "r2": m.average("r2"), "mae": m.average("mae"),
                "mse": m.average("mse")}

    # Standardized copies for GPy: the same statistics as our model's (fitted on the
    # training rows), the same k-means start of the inducing points.
    xs = gp.x_scaler.transform(x).numpy()
    ys = gp.y_scaler.transform(y).numpy()
    xts = gp.x_scaler.transform(xt).numpy()
    z0 = gp.svgp.inducing_points[0].detach().to(torch.float64).numpy().copy()

    gp_reference = copy.deepcopy(gp) if args.compare_reference_elbo else None
    print(f"ours (GPyTorch SVGP, {args.recipe}):", flush=True)
    reference: dict[str, Any] | None = None
    if args.recipe == "adam":
        trace = train_svgp(gp, x, y, steps=args.steps, evaluate=evaluate,
                           eval_every=args.eval_every, seed=args.order_seed, lr=args.lr,
                           schedule=args.lr_schedule, batch_size=args.batch_size,
                           resolve_every=args.resolve_every, q_start=args.q_start)
        how = ("Adam, mini-batch ELBO (computed directly: MultitaskSVGP.elbo)"
               + ("; q(u) and the noise started at their closed-form optimum (GPModule"
                  " q_start='closed_form', in the clock)" if args.q_start == "closed_form"
                  else ""))
        if gp_reference is not None:
            print("ours again, on GPyTorch's VariationalELBO (side by side):", flush=True)
            ref_trace = train_svgp(gp_reference, x, y, steps=args.steps, evaluate=evaluate,
                                   eval_every=args.eval_every, seed=args.seed, lr=args.lr,
                                   reference_elbo=True, schedule=args.lr_schedule,
                                   batch_size=args.batch_size)
            reference = {"elbo": "GPyTorch VariationalELBO", "cpu_s": ref_trace[-1]["cpu_s"],
                         "wall_s": ref_trace[-1]["wall_s"], "trace": ref_trace}
    elif args.recipe == "natural":
        trace = train_svgp(gp, x, y, steps=args.steps, evaluate=evaluate,
                           eval_every=args.eval_every, ngd_lr=args.ngd_lr, seed=args.seed,
                           lr=args.lr, schedule=args.lr_schedule, batch_size=args.batch_size)
        how = (f"NGD (step {args.ngd_lr}) on q(u), Adam on the rest, mini-batch ELBO (GPModule "
               "variational='natural')")
    else:
        trace = train_conjugate(gp, x, y, steps=args.steps, evaluate=evaluate,
                                eval_every=args.eval_every, hyper_inducing=args.hyper_inducing,
                                lr=args.hyper_lr, seed=args.seed)
        how = (f"kernel, mean and noise by NGD + Adam on a {args.hyper_inducing}-point model,"
               " then q(u) and noise of the full model in closed form (GPModule"
               " variational='conjugate'); k-means inducing points")
    final = trace[-1]
    ours = {"library": "torch_payload (GPyTorch SVGP)", "model": "6 independent outputs, ARD-RBF"
            f" each, own inducing points and noise; float32; {how}", "recipe": args.recipe,
            "steps": args.steps, "batch_size": args.batch_size,
            "lr": args.hyper_lr if args.recipe == "conjugate" else args.lr,
            "lr_schedule": args.lr_schedule, "q_start": args.q_start,
            "ngd_lr": args.ngd_lr if args.recipe == "natural" else None,
            "hyper_inducing": args.hyper_inducing if args.recipe == "conjugate" else None,
            "kmeans_cpu_s": init_cpu, "cpu_s": final["cpu_s"], "wall_s": final["wall_s"],
            "test": metrics_record(regression_metrics(
                predict_mean(gp.precompute(variance=False), xt), yt), names),
            "trace": trace, "reference_elbo": reference}

    gpy: dict[str, Any] = {}
    if args.gpy_from is not None:
        gpy = recorded_gpy(args.gpy_from, train_rows=len(x), test_rows=len(xt),
                           num_inducing=num_inducing, seed=args.seed, trace=trace)
    elif not args.skip_gpy:
        import GPy

        variants = {"shared": ("GPy SparseGPRegression, one model, 6 outputs sharing one"
                               " ARD-RBF kernel, inducing points and noise (the study's set-up)",
                               [list(range(len(names)))], args.gpy_iters),
                    "independent": ("GPy SparseGPRegression, 6 single-output models (the same"
                                    " model class as ours)", [[j] for j in range(len(names))],
                                    args.gpy_independent_iters)}
        for key, (label, groups, iters) in variants.items():
            if iters <= 0:
                continue
            print(f"{label}: at most {iters} L-BFGS-B iterations per model", flush=True)
            models, infos = [], []
            for cols in groups:
                model, info = fit_gpy(xs, ys[:, cols], z0, max_iters=iters)
                models.append(model)
                infos.append(info)
                print(f"  outputs {cols}: {info['cpu_s']:.1f} s cpu, {info['status']}", flush=True)
            mean = torch.as_tensor(gpy_predict(models, xts))
            pred = gp.y_scaler.inverse(mean)
            test_m = metrics_record(regression_metrics(pred, yt), names)
            cpu = sum(i["cpu_s"] for i in infos)
            reach = first_reach(trace, test_m["rmse"])
            speedup = None if reach is None else cpu / max(reach["cpu_s"], 1e-9)
            gpy[key] = {"library": f"GPy {GPy.__version__}", "model": label, "max_iters": iters,
                        "cpu_s": cpu, "wall_s": sum(i["wall_s"] for i in infos),
                        "models": infos, "test": test_m,
                        "ours_reaches_rmse_at": None if reach is None else
                        {k: reach[k] for k in ("step", "cpu_s", "wall_s", "rmse", "r2")},
                        "speedup_to_equal_rmse": speedup,
                        "speedup_full_budget": cpu / final["cpu_s"],
                        "meets_target": speedup is not None and speedup >= SPEEDUP_TARGET}
            at = "never" if reach is None else f"{reach['cpu_s']:.1f} s cpu"
            print(f"  {key}: held-out RMSE {test_m['rmse']:.4f} R^2 {test_m['r2']:.4f},"
                  f" {cpu:.1f} s cpu; ours reaches it after {at}: speed-up {speedup}",
                  flush=True)
    return {"dataset": {"path": str(path.relative_to(REPO)) if path.is_relative_to(REPO)
                        else str(path), "kind": "cartesian", "trajectories": args.trajectories,
                        "seed": args.seed, "plant": "nominal", "noise": "none",
                        "payload": "none"},
            "split": dm.protocol, "train_rows": len(x), "test_rows": len(xt),
            "test_trajectories": len(test), "num_inducing": num_inducing, "threads": 1,
            "timing": "CPU seconds of this process (time.process_time), one thread",
            "ours": ours, "gpy": gpy, "speedup_target": SPEEDUP_TARGET}


# ---------------------------------------------------------------------- part 2


def _latency_module() -> Any:
    """``tests/models/test_latency.py`` as a module (its model builder and timing loop)."""
    path = REPO / "tests" / "models" / "test_latency.py"
    spec = importlib.util.spec_from_file_location("_test_latency", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def latency(samples: int, reference_samples: int) -> dict[str, Any]:
    lat = _latency_module()
    g = torch.Generator().manual_seed(0)
    serial = SerialPredictor(lat._model("effort", g), lat._model("wrench", g))
    sensors = torch.randn(samples + 5, 30, generator=g, dtype=torch.float64)
    out: dict[str, Any] = {"num_inducing": lat.M, "threads": torch.get_num_threads(),
                           "samples": samples, "target_p99_ms": LATENCY_TARGET_MS}
    fast_mean = serial.precompute(variance=False)
    p50, p99 = lat._percentiles(lambda s: fast_mean(s, variance=False), sensors)
    out["fast_mean"] = {"p50_ms": p50, "p99_ms": p99, "meets_target": p99 < LATENCY_TARGET_MS}
    # 2 models x 6 outputs x 2,100^2 float64 = 423 MB of variance matrices
    fast_var = serial.precompute(variance=True)
    p50, p99 = lat._percentiles(lambda s: fast_var(s, variance=True), sensors)
    out["fast_mean_and_variance"] = {"p50_ms": p50, "p99_ms": p99,
                                     "meets_target": p99 < LATENCY_TARGET_MS}
    serial(sensors[0])  # GPyTorch caches its Cholesky factors on the first eval call
    p50, p99 = lat._percentiles(lambda s: serial(s), sensors[: reference_samples + 5])
    out["gpytorch_mean_and_variance"] = {"p50_ms": p50, "p99_ms": p99,
                                         "samples": reference_samples}
    for key in ("fast_mean", "fast_mean_and_variance", "gpytorch_mean_and_variance"):
        print(f"latency {key}: p50 {out[key]['p50_ms']:.3f} ms, p99 {out[key]['p99_ms']:.3f} ms",
              flush=True)
    return out


# ---------------------------------------------------------------------- report


def markdown(result: dict[str, Any]) -> str:
    lines: list[str] = []
    cmp = result.get("comparison")
    if cmp:
        d = cmp["dataset"]
        lines += [
            f"Effort model, {cmp['train_rows']:,} training rows of `{d['kind']}`"
            f" ({d['trajectories']} simulated trajectories, nominal plant, no noise, no payload),"
            f" {cmp['num_inducing']}"
            f" inducing points; test: {cmp['test_trajectories']} held-out trajectories"
            f" ({cmp['test_rows']:,} rows). One thread each, CPU seconds"
            + (f"; ours measured {result['comparison_measured'][:10]}"
               if result.get("comparison_measured") else "")
            + ("; GPy's recorded run reused (`--gpy-from`: its fit is deterministic)"
               if any("recorded" in g for g in cmp["gpy"].values()) else "") + ".",
            "",
            "| model | training CPU s | held-out RMSE [N m] | held-out R^2 | ours reaches that RMSE"
            f" after | speed-up | target >= {cmp['speedup_target']:.0f}x |",
            "|---|---|---|---|---|---|---|",
        ]
        o = cmp["ours"]
        recipe = o.get("recipe", "adam")
        start = (", q(u) started in closed form (`q_start='closed_form'`)"
                 if o.get("q_start") == "closed_form" else "")
        what = {"adam": f"{o['steps']} Adam steps{start}",
                "natural": f"{o['steps']} NGD + Adam steps"}.get(
                    recipe, f"conjugate, {o['steps']} small-model steps")
        lines.append(f"| ours: GPyTorch SVGP, {what} | {o['cpu_s']:.1f} |"
                     f" {o['test']['rmse']:.3f} | {o['test']['r2']:.3f} | | | |")
        for key, g in cmp["gpy"].items():
            reach = g["ours_reaches_rmse_at"]
            at = "never" if reach is None else f"{reach['cpu_s']:.1f} s (step {reach['step']})"
            sp = "-" if g["speedup_to_equal_rmse"] is None else f"{g['speedup_to_equal_rmse']:.1f}x"
            met = "**met**" if g["meets_target"] else "**not met**"
            iters = ", ".join(sorted({m["status"] for m in g["models"]}))
            rec = " (recorded run)" if "recorded" in g else ""
            lines.append(f"| GPy {key}{rec} ({len(g['models'])} model(s), <= {g['max_iters']}"
                         " L-BFGS-B"
                         f" iterations each: {iters}) | {g['cpu_s']:.1f} | {g['test']['rmse']:.3f}"
                         f" | {g['test']['r2']:.3f} | {at} | {sp} | {met} |")
        ref = o.get("reference_elbo")
        if ref:
            last = ref["trace"][-1]
            parts = []
            for key, g in cmp["gpy"].items():
                reach = first_reach(ref["trace"], g["test"]["rmse"])
                parts.append(f"GPy {key}'s RMSE " + ("never" if reach is None else
                             f"after {reach['cpu_s']:.1f} s (step {reach['step']}),"
                             f" {g['cpu_s'] / max(reach['cpu_s'], 1e-9):.1f}x"))
            lines += ["", f"Side by side in the same run, the same start trained on GPyTorch's"
                      f" own `VariationalELBO` (the step before the direct ELBO):"
                      f" {ref['cpu_s']:.1f} s CPU for the {o['steps']} steps against"
                      f" {o['cpu_s']:.1f} s ({ref['cpu_s'] / max(o['cpu_s'], 1e-9):.2f}x),"
                      f" final held-out RMSE {last['rmse']:.3f} against {o['test']['rmse']:.3f};"
                      f" it reaches " + "; ".join(parts) + "."]
        lines.append("")
    lat = result.get("latency")
    if lat:
        lines += [
            (f"(Measured {result['latency_measured'][:10]}; the deployed predictor's latency"
             " today is `predictor_latency.py`'s.) " if result.get("latency_measured") else "")
            + f"Serial predictor (effort GP then wrench GP), one sample, {lat['num_inducing']:,}"
            f" inducing points per output, {lat['threads']} thread:",
            "",
            "| path | p50 ms | p99 ms | target p99 < 2 ms |",
            "|---|---|---|---|",
        ]
        for key, label in (("fast_mean", "fast path, mean only"),
                           ("fast_mean_and_variance", "fast path, mean and variance"),
                           ("gpytorch_mean_and_variance", "GPyTorch's own path (reference)")):
            v = lat[key]
            met = "" if "meets_target" not in v else ("met" if v["meets_target"] else "**not met**")
            lines.append(f"| {label} | {v['p50_ms']:.3f} | {v['p99_ms']:.3f} | {met} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rows", type=int, default=7000, help="training rows (default 7000)")
    p.add_argument("--inducing-fraction", type=float, default=0.03)
    p.add_argument("--trajectories", type=int, default=100,
                   help="simulated cartesian trajectories (default 100, ~10 s)")
    p.add_argument("--test-fraction", type=float, default=0.2,
                   help="share of the trajectories held out for the test (default 0.2)")
    p.add_argument("--steps", type=int, default=None,
                   help="our steps (default: 1500 Adam steps, or 600 of the small model)")
    p.add_argument("--eval-every", type=int, default=25)
    p.add_argument("--batch-size", type=int, default=BATCH_SIZE,
                   help=f"rows per Adam step, adam and natural recipes (default {BATCH_SIZE})")
    p.add_argument("--resolve-every", type=int, default=0,
                   help="adam recipe: every this many steps (and after the first) set q(u)"
                   " and the noise to their closed-form optimum over all rows (0: never)")
    p.add_argument("--lr", type=float, default=LEARNING_RATE,
                   help=f"Adam's rate, adam and natural recipes (default {LEARNING_RATE})")
    p.add_argument("--lr-schedule", choices=LR_SCHEDULES, default="constant",
                   help="Adam's rate over the steps (GPModule's lr_schedule; adam recipe)")
    p.add_argument("--gpy-iters", type=int, default=1000,
                   help="L-BFGS-B iterations of the shared GPy model (GPy's default 1000)")
    p.add_argument("--gpy-independent-iters", type=int, default=200,
                   help="iterations of each of the 6 single-output GPy models (0: skip)")
    p.add_argument("--skip-gpy", action="store_true")
    p.add_argument("--gpy-from", type=Path, default=None,
                   help="take GPy's results from an earlier run's JSON on the same rows"
                   " (GPy's fit is deterministic) instead of rerunning GPy (~20 min CPU)")
    p.add_argument("--ngd-lr", type=float, default=0.1,
                   help="NGD's step of the natural recipe (GPyTorch's example value 0.1)")
    p.add_argument("--recipe", choices=["conjugate", "adam", "natural"], default="adam",
                   help="our training: Adam on everything (default: measured best at these"
                   " sizes, its inducing points learnt) or the conjugate recipe")
    p.add_argument("--hyper-inducing", type=int, default=HYPER_INDUCING,
                   help="inducing points of the conjugate recipe's small model")
    p.add_argument("--hyper-lr", type=float, default=CONJUGATE_LR,
                   help="Adam's step for the conjugate recipe's small model")
    p.add_argument("--no-readme", action="store_true", help="do not update the README")
    p.add_argument("--compare-reference-elbo", action="store_true",
                   help="adam: train the same start again on GPyTorch's VariationalELBO, side"
                   " by side (the step's cost before the direct ELBO)")
    p.add_argument("--skip-latency", action="store_true")
    p.add_argument("--latency-only", action="store_true")
    p.add_argument("--latency-samples", type=int, default=2000)
    p.add_argument("--q-start", choices=["prior", "closed_form"], default="closed_form",
                   help="q(u) at the start (GPModule(q_start=...)); default closed_form")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--order-seed", type=int, default=None,
                   help="seed of our mini-batch order only (default --seed)")
    p.add_argument("--data-dir", type=Path, default=REPO / "data")
    args = p.parse_args()
    if args.order_seed is None:
        args.order_seed = args.seed
    if args.steps is None:
        args.steps = 600 if args.recipe == "conjugate" else 1500
    torch.set_num_threads(1)
    result: dict[str, Any] = {"plant": "nominal"}
    with threadpool_limits(limits=1):
        if not args.latency_only:
            result["comparison"] = compare_with_gpy(args)
        if not args.skip_latency:
            result["latency"] = latency(args.latency_samples, 45)
    # Only a full run (both parts, GPy included) replaces the recorded result and README.
    full = "latency" in result and "comparison" in result and bool(result["comparison"]["gpy"])
    print(write_result("gp" if full else "gp_partial", result))
    text = markdown(result)
    print(text)
    if full and not args.no_readme:
        print(update_readme("gp", text))


if __name__ == "__main__":
    main()
