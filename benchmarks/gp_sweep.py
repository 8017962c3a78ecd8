"""The study's GP sweep in one command, scored on shuffled rows AND on new trajectories.

    nice .venv/bin/python benchmarks/gp_sweep.py [--size 70000] [--trajectories 1000]
        [--variational conjugate|adam] [--hyper-steps 500] [--epochs 1] [--steps 600]
        [--live-trajectories 100] [--datasets cartesian cartesian_oc] [--no-readme]

For each dataset kind (gripper only, no payload, no noise, nominal plant; simulated into
``data/`` when missing):

- ``seed 0``, ``--trajectories`` trajectories: the training file;
- ``seed 1``, ``--live-trajectories`` trajectories: new trajectories (the study's "live"
  test, its 100 new trajectories of the same pattern);
- ``seed 2``, ``--val-trajectories`` trajectories: more new trajectories, used only to
  pick the best models for the serial test (so that the live test is not used to pick them).

Ten effort models (q, qd, qdd -> effort) and ten wrench models (q, qdd, effort -> F/T) per
dataset, model k on a random subsample of ``k * size / 10`` rows with 3 % as many inducing
points (the study's sizes by default: 7,000 ... 70,000 rows of 1,000 trajectories and
210 ... 2,100 inducing points; ``--size 7000 --trajectories 100`` is the tenth-size sweep
of earlier runs). Training follows the study's
protocol: the training file's rows are shuffled and split 80/20 (``PayloadDataModule(split=
"shuffled_rows")``), the model trains on its subsample of the 80 %. Each model is then
scored twice, with the same weights:

- shuffled-row test (the study's protocol, Tables 1, 3, 5, 7): the 20 % of rows held out of
  the training file. Their trajectories are in training, so this measures interpolation
  between neighbouring samples of known trajectories;
- new trajectories (the honest test, the study's live Tables 2, 4, 6, 8): the seed-1 file,
  no row of which was seen.

Models are trained with :class:`~torch_payload.lightning.EffortGP` /
:class:`~torch_payload.lightning.WrenchGP` under a Lightning ``Trainer``: by default with
``variational="conjugate"`` (per epoch ``--hyper-steps`` NGD + Adam steps of a small model
of at most 256 inducing points learn the kernel, mean and noise, then q(u) and the noise of
the full model are solved in closed form over all its rows; ``--epochs`` epochs), or with
``--variational adam`` (Adam at 0.1, batches of 256 rows, ``--steps`` steps; see gp.py),
scored by the modules' own test step (fast-path means, metrics averaged over the six
outputs as the study does).

Serial test (the study's Sec. 5.3): per dataset, the effort and wrench models with the best
mean R^2 on the seed-2 trajectories are run in series (:class:`~torch_payload.lightning.
SerialModule`: effort GP, then wrench GP fed with the predicted efforts) on the new
trajectories; the isolated wrench (measured minus predicted) is scored against the truth,
which is zero without a payload, next to the Newton–Euler baseline (phi_gripper from the
data's metadata) on the same rows.

Results: ``results/gp_sweep.json`` and the ``gp_sweep`` block of the README, beside the
study's numbers (``shared/reference/study_results.csv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, update_readme, write_result
from gp import BATCH_SIZE, CONJUGATE_LR, CONJUGATE_NGD_LR, LEARNING_RATE, REPO, ensure_dataset

from torch_payload.datasets import EFFORT_COLUMNS, WRENCH_COLUMNS
from torch_payload.lightning import EffortGP, PayloadDataModule, SerialModule, WrenchGP

MODELS = {"effort": (EffortGP, EFFORT_COLUMNS), "wrench": (WrenchGP, WRENCH_COLUMNS)}
#: ``--prior``: the feature set each model kind needs with a physics prior (the prior
#: needs q, qd, qdd among the inputs; the study's wrench features have no qd).
PRIOR_FEATURES = {"effort": "effort", "wrench": "wrench_qd"}
METRICS = ("mae", "mse", "rmse", "r2")
STUDY_CSV = REPO.parent / "shared" / "reference" / "study_results.csv"
#: The conjugate recipe's small model: at most this many inducing points (the study-size
#: configs' hyper_inducing), and rows per closed-form batch (bounds memory only:
#: 6 x 2,100 x 4,096 float64 kernel values = 413 MB at the largest model).
HYPER_INDUCING = 256
CONJUGATE_BATCH_ROWS = 4096


def _trainer(max_steps: int, max_epochs: int | None = None) -> pl.Trainer:
    return pl.Trainer(
        accelerator="cpu", devices=1, max_steps=max_steps, max_epochs=max_epochs, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        limit_val_batches=0, num_sanity_val_steps=0,
    )


def _scores(
    logged: dict[str, float], prefix: str, columns: list[str], *, sep: str = "/"
) -> dict[str, Any]:
    """The per-output metrics logged under ``{prefix}{sep}`` (each in its own unit,
    :func:`torch_payload.lightning.naming.per_output`) and, as the study reports them, their
    averages over the outputs."""
    from torch_payload.lightning import naming

    cols = naming.per_output(logged, columns, prefix=prefix + sep)
    out: dict[str, Any] = {k: float(np.nanmean([cols[c][k] for c in columns]))
                           for k in METRICS}
    out["per_output"] = cols
    return out


def sweep_dataset(kind: str, args: argparse.Namespace,
                  save: Callable[[dict[str, Any]], None] | None = None,
                  done: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """One dataset's sweep; ``save(partial)`` after every model (a crash keeps what ran).
    ``done``: rows of an earlier, stopped run of the same arguments (``--resume``); a model
    whose row and checkpoint are there is not trained again."""
    earlier = {(r["model_kind"], r["model"]): r for r in done or []
               if Path(r["checkpoint"]).exists() or (REPO / r["checkpoint"]).exists()}
    paths = {role: ensure_dataset(args.data_dir, kind, n, seed) for role, n, seed in (
        ("train", args.trajectories, 0), ("new", args.live_trajectories, 1),
        ("selection", args.val_trajectories, 2))}
    ckpt_dir = args.checkpoint_dir / kind
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    best: dict[str, tuple[float, Path, int]] = {}

    def keep(row: dict[str, Any], k: int) -> None:
        """Add a model's row; the best on the selection trajectories so far per kind."""
        rows.append(row)
        r2_sel, ckpt = row["selection_trajectories"]["r2"], Path(row["checkpoint"])
        if row["model_kind"] not in best or r2_sel > best[row["model_kind"]][0]:
            best[row["model_kind"]] = (r2_sel, ckpt if ckpt.is_absolute() else REPO / ckpt, k)

    for model_kind, (cls, columns) in MODELS.items():
        # Whole files as test sets; one per model kind (a data module serves one feature set).
        features = model_kind if args.prior == "none" else PRIOR_FEATURES[model_kind]
        new_dm, sel_dm = (PayloadDataModule(str(paths[role]), features=features,
                                            split="trajectory", val_fraction=0.0,
                                            test_fraction=1.0, seed=args.seed)
                          for role in ("new", "selection"))
        for k in args.model_indices or range(1, args.models + 1):
            if (model_kind, f"Model_{k}") in earlier:
                keep(earlier[(model_kind, f"Model_{k}")], k)
                print(f"{kind:<13} {model_kind:<6} Model_{k:<2} from the earlier run", flush=True)
                continue
            n_rows = round(k * args.size / args.models)
            num_inducing = max(1, round(args.inducing_fraction * n_rows))
            conjugate = args.variational == "conjugate"
            dm = PayloadDataModule(str(paths["train"]), features=features,
                                   split="shuffled_rows", val_fraction=0.0, test_fraction=0.2,
                                   subsample=n_rows, seed=args.seed,
                                   batch_size=CONJUGATE_BATCH_ROWS if conjugate else BATCH_SIZE)
            if conjugate:
                module = cls(num_inducing=num_inducing, variational="conjugate",
                             hyper_inducing=min(HYPER_INDUCING, num_inducing),
                             hyper_steps=args.hyper_steps, lr=CONJUGATE_LR,
                             ngd_lr=CONJUGATE_NGD_LR, plot_trajectory=None,
                             kmeans_seed=args.seed, features=features, prior=args.prior)
                trainer = _trainer(-1, args.epochs)
            else:
                module = cls(num_inducing=num_inducing, lr=LEARNING_RATE, plot_trajectory=None,
                             kmeans_seed=args.seed, features=features, prior=args.prior)
                trainer = _trainer(args.steps)
            t0 = time.perf_counter()
            trainer.fit(module, datamodule=dm)
            train_s = time.perf_counter() - t0
            shuffled = trainer.test(module, datamodule=dm, verbose=False)[0]
            new = trainer.test(module, datamodule=new_dm, verbose=False)[0]
            sel = trainer.test(module, datamodule=sel_dm, verbose=False)[0]
            ckpt = ckpt_dir / f"{model_kind}_model{k}.ckpt"
            trainer.save_checkpoint(ckpt)
            row = {"dataset": kind, "model_kind": model_kind, "model": f"Model_{k}",
                   "features": features, "prior": args.prior,
                   "subsample_rows": n_rows, "num_inducing": num_inducing,
                   "variational": args.variational,
                   "steps": args.hyper_steps * args.epochs if conjugate else args.steps,
                   "train_wall_s": train_s,
                   "shuffled_row_test": _scores(shuffled, "test_shuffled_rows", list(columns)),
                   "new_trajectories": _scores(new, "test", list(columns)),
                   "selection_trajectories": _scores(sel, "test", list(columns)),
                   "checkpoint": str(ckpt.relative_to(REPO)) if ckpt.is_relative_to(REPO)
                   else str(ckpt)}
            keep(row, k)
            if save is not None:
                save({"dataset": kind, "models": rows, "serial": None})
            print(f"{kind:<13} {model_kind:<6} Model_{k:<2} {n_rows:6d} rows M={num_inducing:4d}"
                  f" {train_s:6.1f} s | shuffled-row R^2 {row['shuffled_row_test']['r2']:.4f}"
                  f" RMSE {row['shuffled_row_test']['rmse']:.4f} | new trajectories R^2"
                  f" {row['new_trajectories']['r2']:.4f}"
                  f" RMSE {row['new_trajectories']['rmse']:.4f}",
                  flush=True)

    serial = SerialModule(effort_checkpoint=str(best["effort"][1]),
                          wrench_checkpoint=str(best["wrench"][1]))
    serial_dm = PayloadDataModule(str(paths["new"]), split="trajectory", val_fraction=0.0,
                                  test_fraction=1.0, seed=args.seed)
    logged = _trainer(1).test(serial, datamodule=serial_dm, verbose=False)[0]
    serial_out: dict[str, Any] = {
        "effort_model": f"Model_{best['effort'][2]}", "wrench_model": f"Model_{best['wrench'][2]}",
        "selected_by": "best mean R^2 on the seed-2 trajectories (not the test trajectories)",
        "truth": "zero isolated wrench (no payload)",
    }
    for part in ("serial/isolated", "newton_euler/isolated", "serial/gripper",
                 "newton_euler/gripper"):
        # SerialModule logs test/{part}_{metric} and test/{part}_{metric}_{output}.
        serial_out[part] = _scores(logged, f"test/{part}", list(WRENCH_COLUMNS), sep="_")
    print(f"{kind:<13} serial (effort {serial_out['effort_model']}, wrench"
          f" {serial_out['wrench_model']}) on new trajectories: isolated-wrench RMSE"
          f" {serial_out['serial/isolated']['rmse']:.4f}, Newton–Euler"
          f" {serial_out['newton_euler/isolated']['rmse']:.4f}", flush=True)
    return {"dataset": kind,
            "files": {role: str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)
                      for role, p in paths.items()},
            "trajectories": {"train": args.trajectories, "new": args.live_trajectories,
                             "selection": args.val_trajectories},
            "models": rows, "serial": serial_out}


# ---------------------------------------------------------------------- report


def read_study() -> dict[tuple[str, str, str, str], dict[str, float]]:
    """The study's Tables 1-8: (model_kind, dataset, "shuffled"|"new", model) -> metrics."""
    out: dict[tuple[str, str, str, str], dict[str, float]] = {}
    if not STUDY_CSV.exists():
        return out
    with STUDY_CSV.open() as f:
        reader = csv.reader(f)
        next(reader)
        for row in reader:
            # "live, new trajectories" holds a comma: the metrics are the last 5 fields.
            _, model_kind, dataset, *evaluation, model, rows_, mae, mse, rmse, r2 = row
            split = "shuffled" if evaluation[0].startswith("shuffled") else "new"
            out[(model_kind, dataset, split, model)] = {
                "rows": int(rows_), "mae": float(mae), "mse": float(mse), "rmse": float(rmse),
                "r2": float(r2)}
    return out


def markdown(result: dict[str, Any]) -> str:
    study = read_study()
    a = result["args"]
    unit = {"effort": "N m", "wrench": "N, N m"}
    if a.get("variational", "adam") == "conjugate":
        how = (f"conjugate training ({a['epochs']} epoch(s): {a['hyper_steps']} NGD + Adam steps"
               " of a small model, then q(u) and noise in closed form)")
    else:
        how = f"{a['steps']} Adam steps each"
    study_like = (a["size"], a["trajectories"]) == (70000, 1000)
    lines = [
        (f"{a['models']} models per dataset and kind on {a['size'] // a['models']:,} ..."
         f" {a['size']:,} random training rows" if not a.get("model_indices") else
         ", ".join(f"Model_{k}" for k in a["model_indices"]) + f" of the {a['models']} per"
         " dataset and kind: " + ", ".join(f"{round(k * a['size'] / a['models']):,}"
                                           for k in a["model_indices"])
         + " random training rows")
        + " (inducing points"
        f" {100 * a.get('inducing_fraction', 0.03):.2g} %), {how};"
        f" training files of {a['trajectories']} simulated trajectories, tests on"
        f" {a['live_trajectories']} new trajectories; gripper only, no noise, nominal plant."
        + (" The study's sizes (7,000 ... 70,000 rows of 1,000 trajectories)." if study_like
           else " The study's models had 7,000 ... 70,000 rows from 1,000 trajectories.")
        + ("" if a.get("prior", "none") == "none" else
           f" GP mean: the `{a['prior']}` physics prior (the wrench model on `wrench_qd`, the"
           " study's features and qd, which the prior needs); the study's models had none.")
        + " The study columns are its Model_k. *train s*: wall seconds of the fit (one"
        " thread), data subsampling and k-means included.",
        "",
    ]
    if not result.get("complete", True):
        done = sum(len(ds["models"]) for ds in result["datasets"])
        lines += [f"**Incomplete run**: it stopped after {done} of"
                  f" {2 * len(a.get('model_indices') or range(a['models'])) * len(a['datasets'])}"
                  " models"
                  f" ({result.get('wall_s', 0) / 60:.0f} min); the tables hold what ran.", ""]
    for ds in result["datasets"]:
        for model_kind in MODELS:
            rows = [r for r in ds["models"] if r["model_kind"] == model_kind]
            if not rows:
                continue
            lines += [
                f"**{model_kind}, {ds['dataset']}** (MAE, RMSE in {unit[model_kind]}; MSE in"
                " their squares; averaged over the 6 outputs)",
                "",
                "| model | rows | M | train s | shuffled-row MAE | MSE | RMSE | R^2 |"
                " new-traj. MAE | MSE | RMSE | R^2 | study shuffled-row R^2 |"
                " study new-traj. R^2 |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for r in rows:
                s, n = r["shuffled_row_test"], r["new_trajectories"]
                st = study.get((model_kind, ds["dataset"], "shuffled", r["model"]), {})
                sn = study.get((model_kind, ds["dataset"], "new", r["model"]), {})
                lines.append(
                    f"| {r['model']} | {r['subsample_rows']:,} | {r['num_inducing']} |"
                    f" {r['train_wall_s']:.0f} | {s['mae']:.4f} | {s['mse']:.4f} |"
                    f" {s['rmse']:.4f} | {s['r2']:.4f} |"
                    f" {n['mae']:.4f} | {n['mse']:.4f} | {n['rmse']:.4f} | {n['r2']:.4f} |"
                    f" {st.get('r2', float('nan')):.4f} | {sn.get('r2', float('nan')):.4f} |")
            lines.append("")
    lines += [
        "**Best models (mean R^2 over outputs)**",
        "",
        "| model | dataset | ours shuffled-row | ours new trajectories | study shuffled-row |"
        " study new trajectories |",
        "|---|---|---|---|---|---|",
    ]
    for ds in result["datasets"]:
        for model_kind in MODELS:
            rows = [r for r in ds["models"] if r["model_kind"] == model_kind]
            if not rows:
                continue
            ours_s = max(r["shuffled_row_test"]["r2"] for r in rows)
            ours_n = max(r["new_trajectories"]["r2"] for r in rows)
            st = [v["r2"] for (mk, d, sp, _), v in study.items()
                  if (mk, d, sp) == (model_kind, ds["dataset"], "shuffled")]
            sn = [v["r2"] for (mk, d, sp, _), v in study.items()
                  if (mk, d, sp) == (model_kind, ds["dataset"], "new")]
            lines.append(f"| {model_kind} | {ds['dataset']} | {ours_s:.3f} | {ours_n:.3f} |"
                         f" {max(st) if st else float('nan'):.3f} |"
                         f" {max(sn) if sn else float('nan'):.3f} |")
    lines += [
        "",
        "**Serial test on the new trajectories** (no payload: the true isolated wrench is 0;"
        " models picked on other new trajectories, seed 2)",
        "",
        "| dataset | effort, wrench model | isolated RMSE serial GP [N, N m] | isolated RMSE"
        " Newton–Euler | gripper-wrench R^2 serial GP | gripper-wrench R^2 Newton–Euler |",
        "|---|---|---|---|---|---|",
    ]
    for ds in result["datasets"]:
        s = ds["serial"]
        if s is None:
            lines.append(f"| {ds['dataset']} | not run (the sweep stopped first) | | | | |")
            continue
        lines.append(
            f"| {ds['dataset']} | {s['effort_model']}, {s['wrench_model']} |"
            f" {s['serial/isolated']['rmse']:.4f} | {s['newton_euler/isolated']['rmse']:.2e} |"
            f" {s['serial/gripper']['r2']:.4f} | {s['newton_euler/gripper']['r2']:.4f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--size", type=int, default=70000,
                   help="rows of the largest model; model k has k/10 of them (the study's"
                   " 70000)")
    p.add_argument("--variational", choices=["conjugate", "adam"], default="conjugate",
                   help="training: GPModule's variational option (default conjugate)")
    p.add_argument("--hyper-steps", type=int, default=500,
                   help="conjugate: small-model steps per epoch")
    p.add_argument("--epochs", type=int, default=1, help="conjugate: epochs per model")
    p.add_argument("--models", type=int, default=10, help="models per dataset and kind")
    p.add_argument("--model-indices", type=int, nargs="+", default=None,
                   help="train only these of the models 1..--models (e.g. 10: the largest)")
    p.add_argument("--prior", choices=["none", "rigid_body", "rigid_body_calibrated"],
                   default="none",
                   help="the GPs' mean (default none: the study's); with a prior the wrench"
                   " model takes the wrench_qd features, which the prior needs")
    p.add_argument("--inducing-fraction", type=float, default=0.03)
    p.add_argument("--steps", type=int, default=600, help="adam: Adam steps per model")
    p.add_argument("--datasets", nargs="+", default=["cartesian", "cartesian_oc"])
    p.add_argument("--trajectories", type=int, default=1000,
                   help="training file (the study's 1000)")
    p.add_argument("--live-trajectories", type=int, default=100, help="new trajectories")
    p.add_argument("--val-trajectories", type=int, default=20,
                   help="new trajectories that pick the serial test's models")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: on a shared 2-core machine 2 threads ran"
                   " 10x slower, the OpenMP threads waiting on each other)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--data-dir", type=Path, default=REPO / "data")
    p.add_argument("--checkpoint-dir", type=Path, default=REPO / "lightning_logs" / "gp_sweep")
    p.add_argument("--no-readme", action="store_true", help="do not update the README")
    p.add_argument("--name", default="gp_sweep",
                   help="results/NAME.json and the README block NAME (default gp_sweep)")
    p.add_argument("--resume", action="store_true",
                   help="go on from results/NAME.json of a stopped run with the same"
                   " arguments: its models (rows and checkpoints) are kept, the rest trained")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    warnings.filterwarnings("ignore", ".*does not have many workers.*")
    warnings.filterwarnings("ignore", ".*GPU available but not used.*")
    warnings.filterwarnings("ignore", ".*treespec, LeafSpec.*")
    pl.seed_everything(args.seed, verbose=False)
    t0 = time.perf_counter()
    args_record = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                   if k != "resume"}
    datasets: list[dict[str, Any]] = []
    earlier: dict[str, list[dict[str, Any]]] = {}
    if args.resume:
        stopped = json.loads((RESULTS / f"{args.name}.json").read_text())
        # an argument the stopped run did not have yet had its default
        differ = {k: (stopped["args"].get(k, p.get_default(k)), v)
                  for k, v in args_record.items() if k not in ("no_readme", "datasets")
                  and stopped["args"].get(k, p.get_default(k)) != v}
        if differ:
            raise SystemExit(f"--resume: results/{args.name}.json ran with other arguments"
                             f" (earlier, now): {differ}")
        earlier = {ds["dataset"]: ds["models"] for ds in stopped["datasets"]}
        # The stopped run's time counts: wall_s is the whole sweep's.
        t0 -= stopped.get("wall_s", 0.0)

    def save(partial: dict[str, Any]) -> None:
        # Written after every model, marked incomplete: hours of training survive a crash.
        write_result(args.name, {"complete": False, "args": args_record,
                                 "wall_s": time.perf_counter() - t0,
                                 "datasets": [*datasets, partial]})

    for kind in args.datasets:
        datasets.append(sweep_dataset(kind, args, save, earlier.get(kind)))
    result = {"complete": True, "plant": "nominal", "noise": "none", "payload": "none",
              "args": args_record,
              "protocols": {"shuffled_row_test": PayloadDataModule(split="shuffled_rows").protocol,
                            "new_trajectories": "new trajectories (seed 1), none seen in"
                            " training: the study's live test"},
              "wall_s": time.perf_counter() - t0, "datasets": datasets}
    print(write_result(args.name, result))
    text = markdown(result)
    print(text)
    if not args.no_readme:
        print(update_readme(args.name, text))


if __name__ == "__main__":
    main()
