"""The learned effort route on a real UR10e: effort GPs, tested on runs they never saw, and
the payload isolated through them.

    .venv/bin/python benchmarks/real_ur10e_gp.py                 # ~10-15 min on 2 cores
    .venv/bin/python benchmarks/real_ur10e_gp.py --import-only   # the data step alone
    .venv/bin/python benchmarks/real_ur10e_gp.py --max-epochs 2  # a quick look

Reads the recordings of ``../shared/reference/real_ur10e/`` (not part of the project; the
script says so and exits 0 when they are absent). Steps:

1. **Import** (``--import-only`` stops here): every payload-free run and the 2.805 kg pair,
   through the command line as a user would (``import --format wide`` with ``header=none``,
   ``--torque-constants controller``, ``--no-wrench``, ``urdf/ur10e.urdf`` from ``base`` to
   ``tool0``) into ``data/real_ur10e/*.parquet`` (git-ignored); files already there are
   kept (``--reimport`` redoes them).
2. **Fit** ``configs/effort_ur10e_real.yaml`` through the Lightning CLI (``torch-payload
   fit``) once per prior (``none``, ``rigid_body``, ``rigid_body_calibrated``), each in its
   own temporary root; wall time of each fit.
3. **Test on unseen runs**: the config's test files (whole runs left out by its file
   split) and the pair's unloaded run (never in the config): RMSE and R^2 per joint of the
   three GPs, of the URDF's physics alone and of the calibrated physics alone (the
   calibrated GP's prior, fitted to the same training rows); the fraction of samples
   inside each GP's 2-sigma band (predictive, with the likelihood's noise), with the
   model's own std and with the std recalibrated on the config's validation run (the
   scale ``fit`` stores in the checkpoint, ``calibrate_std``; see
   :mod:`torch_payload.models.predictor`).
4. **The payload through the learned model**: on the pair's loaded run, measured efforts
   minus the calibrated GP's prediction of the robot alone are the payload's joint
   torques; its mass and first moment (4 parameters; the inertia is not identifiable on
   these runs) are regressed from them with the payload joint-torque regressor, both
   sides low-passed at 10 Hz as ``identify`` does
   (:func:`torch_payload.usecases.effort_isolation.isolate_payload`). Its std sums the
   noise (Newey–West over the run's residuals), the controller's gain uncertainty (5 % per
   joint) and the GP's calibrated error, correlated as its posterior says; the white std
   of before is kept beside it. Beside it the calibrated physics alone (its validation
   run's rms as its variance), the physics route, ``identify --source effort
   --effort-model urdf`` with the unloaded run as calibration (as
   ``benchmarks/real_ur10e.py``); and the same isolation
   on the unloaded run itself (truth 0). Each run also cut in halves at its excitation's
   middle, as ``real_ur10e.py`` cuts the pair for its reference cases (here no reference:
   the models know the payload-free runs only). Last, the calibrated physics fitted on the
   unloaded twin alone (what ``identify --calibration`` is given), on the loaded run and
   its halves.
5. **Replay**: the loaded run streamed through the calibrated GP one sample at a time, as
   ``torch-payload replay --effort CKPT --data loaded.parquet`` runs it
   (:func:`torch_payload.usecases.replay.replay_recording`: the deployed TorchScript GP,
   its bounded rank-32 variance, the prior by compiled code, one thread, the collector
   paused): latency per sample (wall and thread CPU), the stream against the batch
   prediction, and the payload identified from the streamed isolated torques.

Writes ``benchmarks/results/real_ur10e_gp.json`` and its table into
``benchmarks/README.md`` and prints it; a short run (``--max-epochs``) prints its table and
writes its JSON to a temporary file instead, leaving the config's run in place.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "reference" / "real_ur10e"
DATA = ROOT / "data" / "real_ur10e"
CONFIG = ROOT / "configs" / "effort_ur10e_real.yaml"
URDF = ROOT / "urdf" / "ur10e.urdf"
MASS_KG = 2.805
COLUMNS = ("header=none,t=1,q=2:3:4:5:6:7,qd=8:9:10:11:12:13,effort=14:15:16:17:18:19,"
           "target_current=20:21:22:23:24:25,target_moment=26:27:28:29:30:31")
ROBOT = ["--robot", str(URDF), "--base-frame", "base", "--sensor-frame", "tool0"]
PRIORS = ("none", "rigid_body", "rigid_body_calibrated")
LOADED, UNLOADED = "ur-20_01_31-load", "ur-20_01_31-unload"
#: the controller's torque constants' relative std, as identify's (importers.gains)
GAIN_STD = 0.05
CUTOFF_HZ = 10.0


def _cli(*argv: str) -> None:
    from torch_payload.cli import main

    code = main(list(argv))
    if code != 0:
        raise SystemExit(f"torch-payload {argv[0]} failed with status {code}")


def import_all(reimport: bool) -> list[Path]:
    """Import every CSV of the payload-free runs and the pair into :data:`DATA`."""
    DATA.mkdir(parents=True, exist_ok=True)
    out = []
    for csv in sorted((SHARED / "unloaded").glob("*.csv")) + sorted(
            (SHARED / "pair_2805g").glob("*.csv")):
        dst = DATA / f"{csv.stem}.parquet"
        if reimport or not dst.exists():
            _cli("import", "--format", "wide", "--columns", COLUMNS, "--torque-constants",
                 "controller", "--no-wrench", *ROBOT, "--input", str(csv), "--out", str(dst),
                 "--quiet")
        out.append(dst)
    return out


def fit(prior: str, root: Path, max_epochs: int | None) -> tuple[Path, float]:
    """``torch-payload fit`` of the config with ``prior`` (a child process: one Lightning
    run each, as a user runs it); returns the checkpoint and the wall time."""
    exe = Path(sys.executable).parent / "torch-payload"
    argv = [str(exe), "fit", "--config", str(CONFIG),
            "--model.init_args.prior", prior, "--trainer.default_root_dir", str(root),
            "--trainer.enable_progress_bar", "false"]
    if max_epochs is not None:
        argv += ["--trainer.max_epochs", str(max_epochs)]
    t0 = time.perf_counter()
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"fit {prior} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    folder = root / "lightning_logs" / "checkpoints" / "effort_ur10e_real"
    # the config's ModelCheckpoint keeps the epoch of the best validation RMSE (hp_metric,
    # on the validation run, never a test run) beside last.ckpt: that one is judged
    best = sorted(folder.glob("epoch*.ckpt"))
    return (best[-1] if best else folder / "last.ckpt"), wall


def _test_files() -> tuple[list[Path], list[Path], list[Path]]:
    """The config's training, test and validation files (its file split, its seed)."""
    import yaml

    from torch_payload.lightning import PayloadDataModule

    cfg = yaml.safe_load(CONFIG.read_text())["data"]
    cfg["paths"] = [str(ROOT / p) for p in cfg["paths"]]
    cfg["robot"] = str(ROOT / cfg["robot"])
    dm = PayloadDataModule(**cfg, features="effort")
    dm.setup("fit")
    test = sorted({s for s, _ in dm.split_trajectories("test")})
    train = sorted({s for s, _ in dm.split_trajectories("train")})
    val = sorted({s for s, _ in dm.split_trajectories("val")})
    return ([dm.paths[i] for i in train], [dm.paths[i] for i in test],
            [dm.paths[i] for i in val])


def _xy(paths: list[Path]) -> tuple[Any, Any, Any]:
    import pandas as pd
    import torch

    from torch_payload.datasets import read_dataset
    from torch_payload.models import resolve_features

    fs = resolve_features("effort")
    frame = pd.concat([read_dataset(p).frame for p in paths], ignore_index=True)
    x = torch.from_numpy(frame[list(fs.inputs)].to_numpy("float64", copy=True))
    y = torch.from_numpy(frame[list(fs.targets)].to_numpy("float64", copy=True))
    return x, y, frame


def _scores(pred: Any, y: Any) -> dict[str, list[float]]:
    e = pred - y
    rmse = e.square().mean(0).sqrt()
    r2 = 1 - e.square().sum(0) / (y - y.mean(0)).square().sum(0)
    return {"rmse_Nm": rmse.tolist(), "r2": r2.tolist()}


def ripple_scan(x_tr: Any, r_tr: Any, x_te: Any, r_te: Any, *, top: int = 3,
                step: float = 0.5, highest: float = 1400.0) -> list[list[dict[str, float]]]:
    """Torque ripple locked to a joint's angle: per joint, the spatial frequencies w
    [1/rad] whose a sin(w q) + b cos(w q), fitted to the training runs' residual ``r_tr``,
    best predicts the unseen runs' ``r_te`` (out-of-sample R^2 of the centred residual).
    A scan of w in [2, ``highest``) at ``step`` (a peak is ~2 pi / (range of q) wide);
    ``top`` peaks per joint, at least 5 / rad apart."""
    import numpy as np

    q_tr, q_te = np.asarray(x_tr[:, :6]), np.asarray(x_te[:, :6])
    r_tr, r_te = np.asarray(r_tr), np.asarray(r_te)
    out = []
    for j in range(6):
        a, b = r_tr[:, j] - r_tr[:, j].mean(), r_te[:, j] - r_te[:, j].mean()
        e0 = float((b * b).mean())
        found = []
        for w in np.arange(2.0, highest, step):
            A = np.stack((np.sin(w * q_tr[:, j]), np.cos(w * q_tr[:, j])), 1)
            c = np.linalg.lstsq(A, a, rcond=None)[0]
            At = np.stack((np.sin(w * q_te[:, j]), np.cos(w * q_te[:, j])), 1)
            found.append((1.0 - float(((b - At @ c) ** 2).mean()) / e0, float(w),
                          float(np.hypot(*c))))
        found.sort(reverse=True)
        peaks: list[dict[str, float]] = []
        for r2, w, amp in found:
            if all(abs(w - p["w_per_rad"]) >= 5.0 for p in peaks):
                peaks.append({"w_per_rad": w, "r2_unseen": r2, "amplitude_Nm": amp})
            if len(peaks) == top:
                break
        out.append(peaks)
    return out


class _PhysicsAlone:
    """The calibrated physics as an effort model for :func:`isolate_payload`: its mean, and
    each joint's squared rms on the config's validation run (a run neither trained on nor
    isolated) as a constant variance; without a GP posterior the isolation correlates it
    over its Newey–West bandwidth only (see its module doc)."""

    def __init__(self, prior: Any, x_val: Any, y_val: Any) -> None:
        import torch

        self.prior = prior
        with torch.no_grad():
            self.var = (prior(x_val) - y_val).square().mean(0)

    def predict(self, x: Any) -> tuple[Any, Any]:
        mean = self.prior(x)
        return mean, self.var.expand_as(mean).clone()


def _halves(frame: Any) -> tuple[Any, Any]:
    """The longest trajectory of ``frame`` (the excitation) cut in two at its middle sample's
    time, as ``real_ur10e.py`` cuts the pair: (first half, second half)."""
    tid = frame["trajectory_id"].value_counts().idxmax()
    f = frame[frame["trajectory_id"] == tid]
    cut = float(f["t"].iloc[len(f) // 2])
    return f[f["t"] < cut].reset_index(drop=True), f[f["t"] >= cut].reset_index(drop=True)


def isolate(frame: Any, model: Any, chain: Any) -> dict[str, Any]:
    """The payload of the longest trajectory of ``frame`` through ``model``
    (:func:`torch_payload.usecases.effort_isolation.isolate_payload`, 10 Hz, the
    controller's gains' 5 %)."""
    from torch_payload.usecases.effort_isolation import isolate_payload

    return isolate_payload(frame, model, chain, cutoff_hz=CUTOFF_HZ,
                           gain_std=GAIN_STD).to_dict()


def replay(ckpt: Path, model: Any) -> dict[str, Any]:
    """The loaded run replayed as a user replays it (``torch-payload replay``'s use case,
    :func:`torch_payload.usecases.replay.replay_recording`), its stream against the batch
    prediction of the same checkpoint."""
    import torch

    from torch_payload.usecases.replay import replay_recording

    path = DATA / f"{LOADED}.parquet"
    res = replay_recording(ckpt, path, out_dir=None, gain_std=GAIN_STD, cutoff_hz=CUTOFF_HZ)
    x, _, _ = _xy([path])
    with torch.no_grad():
        batch, _ = model.predict(x)
    cols = [f"{c}_pred" for c in model.feature_set.targets]
    streamed = torch.from_numpy(res.stream[cols].to_numpy("float64", copy=True))
    wall, cpu = res.latency_ms["wall"], res.latency_ms["thread CPU"]
    return {"samples": len(x), "latency_ms_median": wall["p50"],
            "latency_ms_p99": wall["p99"], "latency_ms_max": wall["max"],
            "cpu_ms_median": cpu["p50"], "cpu_ms_p99": cpu["p99"],
            "streamed_equals_batch_Nm": float((streamed - batch).abs().max()),
            "payload": res.payload, "predictor": res.info["predictor"],
            "variance_rank": res.info["variance_rank"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--import-only", action="store_true")
    parser.add_argument("--reimport", action="store_true")
    parser.add_argument("--max-epochs", type=int, default=None,
                        help="override the config's max_epochs (a quick look)")
    args = parser.parse_args(argv)
    if not SHARED.is_dir():
        print(f"real_ur10e_gp: {SHARED} is absent; nothing measured (the real recordings are "
              "not part of the project)")
        return 0
    t0 = time.perf_counter()
    import_all(args.reimport)
    import_s = time.perf_counter() - t0
    if args.import_only:
        print(f"imported into {DATA} ({import_s:.0f} s)")
        return 0

    import os

    import torch

    from torch_payload.lightning import EffortGP
    from torch_payload.models import RigidBodyPrior, resolve_features
    from torch_payload.usecases.identify import identify_payload

    train_files, test_files, val_files = _test_files()
    unseen = [*test_files, DATA / f"{UNLOADED}.parquet"]
    x_te, y_te, _frame_te = _xy(unseen)
    _, _, frame_ld = _xy([DATA / f"{LOADED}.parquet"])
    x_ul, y_ul, frame_ul = _xy([DATA / f"{UNLOADED}.parquet"])
    load = os.getloadavg()
    models: dict[str, Any] = {}
    fit_s: dict[str, float] = {}
    chosen: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as d:
        for prior in PRIORS:
            ckpt, fit_s[prior] = fit(prior, Path(d) / prior, args.max_epochs)
            models[prior] = EffortGP.load_from_checkpoint(ckpt)
            chosen[prior] = ckpt.stem
            print(f"fit {prior}: {fit_s[prior]:.0f} s, judged {ckpt.name}", flush=True)
            if prior == "rigid_body_calibrated":  # while its checkpoint is there
                rep = replay(ckpt, models[prior])
    fs = resolve_features("effort")
    urdf_physics = RigidBodyPrior(fs, URDF, base_frame="base", sensor_frame="tool0")
    cal = models["rigid_body_calibrated"]
    assert cal.gp.prior is not None
    rows: dict[str, Any] = {}
    with torch.no_grad():
        rows["URDF physics alone"] = _scores(urdf_physics(x_te), y_te)
        rows["calibrated physics alone"] = _scores(cal.gp.prior(x_te), y_te)
        for prior, model in models.items():
            mean, var = model.predict(x_te)
            _, var_own = model.predict(x_te, calibrated=False)
            sc = _scores(mean, y_te)
            inside = ((mean - y_te).abs() <= 2 * var.sqrt()).to(torch.float64).mean(0)
            own = ((mean - y_te).abs() <= 2 * var_own.sqrt()).to(torch.float64).mean(0)
            sc["within_2sigma"] = inside.tolist()
            sc["within_2sigma_uncalibrated"] = own.tolist()
            sc["std_scale"] = model.gp.std_scale.tolist()
            rows[f"GP, prior {prior}"] = sc
        # the torque ripple (a calibration term, not a default): the calibrated physics
        # fitted on the training runs without and with it, side by side
        from torch_payload.models.prior import DEFAULT_CALIBRATION_TERMS

        x_tr, y_tr, _ = _xy(train_files)
        ripple: dict[str, Any] = {}
        for label, terms in (("default terms", DEFAULT_CALIBRATION_TERMS),
                             ("default terms + ripple", (*DEFAULT_CALIBRATION_TERMS,
                                                         "ripple"))):
            p = RigidBodyPrior(fs, URDF, base_frame="base", sensor_frame="tool0")
            c0 = time.process_time()
            p.calibrate(x_tr, y_tr, terms=terms)
            ripple[label] = {**_scores(p(x_te), y_te), "cpu_s": time.process_time() - c0}
            if label == "default terms":
                ripple["peaks"] = ripple_scan(x_tr, y_tr - p(x_tr), x_te, y_te - p(x_te))
            else:
                ripple["amplitude_Nm"] = p.ripple.norm(dim=-1).tolist()
                ripple["frequency_per_rad"] = p.ripple_frequency.tolist()
        x_va, y_va, _ = _xy(val_files)
        physics = _PhysicsAlone(cal.gp.prior, x_va, y_va)
        iso = {}
        ld_a, ld_b = _halves(frame_ld)
        ul_a, ul_b = _halves(frame_ul)
        for name, frame in {"loaded": frame_ld, "loaded, first half": ld_a,
                            "loaded, second half": ld_b, "unloaded (truth 0)": frame_ul,
                            "unloaded, first half (truth 0)": ul_a,
                            "unloaded, second half (truth 0)": ul_b}.items():
            iso[f"GP calibrated, {name}"] = isolate(frame, cal, cal.gp.prior)
            iso[f"calibrated physics, {name}"] = isolate(frame, physics, cal.gp.prior)
        # the same physics calibrated on the loaded run's payload-free twin alone (what
        # identify --calibration is given), its variance from the validation run as above
        twin = RigidBodyPrior(fs, URDF, base_frame="base", sensor_frame="tool0")
        twin.calibrate(x_ul, y_ul)
        twin_model = _PhysicsAlone(twin, x_va, y_va)
        for name, frame in {"loaded": frame_ld, "loaded, first half": ld_a,
                            "loaded, second half": ld_b}.items():
            iso[f"calibrated physics fitted on the unloaded twin only, {name}"] = isolate(
                frame, twin_model, twin)
    t1 = time.perf_counter()
    phys = identify_payload(DATA / f"{LOADED}.parquet", calibration=DATA / f"{UNLOADED}.parquet",
                            source="effort", robot=URDF, base_frame="base",
                            sensor_frame="tool0", allow_uncertain_gains=True,
                            effort_model="urdf").to_dict()
    iso["physics route (identify --source effort --effort-model urdf)"] = {
        "mass_kg": phys["mass_kg"], "mass_std": phys["std"][0], "com_m": phys["com_m"],
        "time_s": time.perf_counter() - t1}
    result = {
        "train_files": [p.name for p in train_files], "test_files": [p.name for p in unseen],
        "val_files": [p.name for p in val_files],
        "test_rows": len(x_te), "train_rows": int(models["none"].num_data),
        "fit_s": fit_s, "import_s": import_s, "load_avg_at_fit": load,
        "max_epochs": args.max_epochs, "checkpoint_judged": chosen, "scores": rows,
        "isolation": iso, "replay": rep, "ripple": ripple,
        "calibration": cal.gp.prior.calibration,
    }
    print(table(result))
    if args.max_epochs is None:
        write_result("real_ur10e_gp", result)
        update_readme("real_ur10e_gp", table(result))
    else:  # a quick look does not replace the config's run in results/ and the README
        import json

        fd, path = tempfile.mkstemp(prefix="real_ur10e_gp_short_", suffix=".json")
        with os.fdopen(fd, "w") as f:
            json.dump(result, f, indent=1, default=str)
        print(f"--max-epochs {args.max_epochs}: a short run; benchmarks/results and "
              f"benchmarks/README.md keep the config's run; this one is in {path}")
    return 0


def table(r: dict[str, Any]) -> str:
    """The markdown of ``benchmarks/README.md``'s section."""
    lines = [
        "## A real UR10e: effort GPs on runs they never saw (`real_ur10e_gp.py`)",
        "",
        f"Trained on {len(r['train_files'])} payload-free runs ({r['train_rows']:,} rows, "
        "`configs/effort_ur10e_real.yaml`, 256 inducing points, file split); tested on "
        f"{len(r['test_files'])} other runs ({r['test_rows']:,} rows: "
        f"{', '.join(r['test_files'])}). Efforts = currents x the controller's torque "
        "constants. RMSE N m / R^2 per joint. Trained "
        + (f"**{r['max_epochs']} epochs only** (`--max-epochs`; the config's 30 were not run)"
           if r.get("max_epochs") else "the config's epochs")
        + (", each judged at its best validation epoch (" + ", ".join(
            f"{k} {v}" for k, v in r["checkpoint_judged"].items()) + ")"
           if r.get("checkpoint_judged") else "") + ".",
        "",
        "| model | " + " | ".join(f"J{j}" for j in range(1, 7)) + " | mean R^2 | fit s |",
        "|---|" + "---|" * 8,
    ]
    for name, s in r["scores"].items():
        prior = name.removeprefix("GP, prior ")
        fit_s = f"{r['fit_s'][prior]:.0f}" if prior in r["fit_s"] else "–"
        cells = " | ".join(f"{a:.2f} / {b:.3f}" for a, b in zip(s["rmse_Nm"], s["r2"],
                                                                 strict=True))
        lines.append(f"| {name} | {cells} | {sum(s['r2']) / 6:.3f} | {fit_s} |")
    lines += ["", "Fraction of unseen samples inside the GP's 2-sigma band (target 0.9-0.99), "
              "with the model's own std (before) and with the std recalibrated on the "
              "config's validation run (after: one scale per joint, the 95 % quantile of "
              "|residual| / std at 1.96, at least 1; `calibrate_std`, stored in the "
              "checkpoint); the scale below:",
              "", "| GP prior | " + " | ".join(f"J{j}" for j in range(1, 7)) + " |",
              "|---|" + "---|" * 6]
    for name, s in r["scores"].items():
        if "within_2sigma" in s:
            prior = name.removeprefix("GP, prior ")
            before = s.get("within_2sigma_uncalibrated")
            coverage = (s["within_2sigma"] if before is None else
                        [f"{b:.3f} -> {a:.3f}" for b, a in zip(before, s["within_2sigma"],
                                                              strict=True)])
            lines.append(f"| {prior} | " + " | ".join(
                c if isinstance(c, str) else f"{c:.3f}" for c in coverage) + " |")
            if "std_scale" in s:
                lines.append(f"| {prior}: std scale | "
                             + " | ".join(f"{v:.2f}" for v in s["std_scale"]) + " |")
    lines += ["", "The 2.805 kg payload of the pair's loaded run, whole and each half (its "
              "excitation cut at the middle, 11-12 s each, as `real_ur10e.py` cuts it; "
              "no reference: the models know the payload-free runs only; in the last rows the "
              "calibrated physics fitted on the unloaded twin alone, what `identify "
              "--calibration` is given; mass and first moment "
              "from the isolated joint torques, "
              "`torch_payload.usecases.effort_isolation.isolate_payload`). Its std sums "
              "Newey–West over the run's residuals (the noise through the 10 Hz filter; "
              "bandwidth from the data), 5 % per drive gain and the model's calibrated "
              "error correlated as the GP's posterior says (the calibrated physics alone: "
              "its validation run's rms, correlated over the bandwidth only); `white std` "
              "is the std of before (white residuals times the filter's inflation), "
              "shown for comparison, with its |z|:", "",
              "| route | mass kg | std kg | error | \\|z\\| | white std kg | \\|z\\| white "
              "| com mm |", "|---|---|---|---|---|---|---|---|"]
    for name, v in r["isolation"].items():
        truth = 0.0 if "truth 0" in name else MASS_KG
        err = (f"{1000 * v['mass_kg']:+.0f} g" if truth == 0
               else f"{100 * (v['mass_kg'] - truth) / truth:+.1f} %")
        com = ", ".join(f"{1000 * c:.0f}" for c in v["com_m"]) if truth else "–"
        z = abs(v["mass_kg"] - truth) / v["mass_std"]
        white = v.get("mass_std_white")
        wcells = ("– | –" if white is None else
                  f"{white:.3f} | {abs(v['mass_kg'] - truth) / white:.1f}")
        lines.append(f"| {name} | {v['mass_kg']:.3f} | {v['mass_std']:.3f} | {err} | "
                     f"{z:.2f} | {wcells} | {com} |")
    rep = r["replay"]
    text = (f"Replay of the loaded run through the calibrated GP, one sample at a time, as "
            f"`torch-payload replay` runs it ({rep.get('predictor', 'fast path')}; variance "
            f"rank {rep.get('variance_rank')}, one thread): {rep['samples']} samples, wall "
            f"median {rep['latency_ms_median']:.3f} ms, p99 {rep['latency_ms_p99']:.3f} ms")
    if "cpu_ms_median" in rep:
        text += (f" (thread CPU median {rep['cpu_ms_median']:.3f} ms, p99 "
                 f"{rep['cpu_ms_p99']:.3f} ms)")
    text += f"; streamed = batch to {rep['streamed_equals_batch_Nm']:.1e} N m"
    pay = rep.get("payload") or {}
    if pay.get("identified"):
        text += (f"; the payload from the streamed torques {pay['mass_kg']:.3f} +- "
                 f"{pay['mass_std']:.3f} kg (truth {MASS_KG})")
    lines += ["", text + f". Load average at the fits {r['load_avg_at_fit'][0]:.1f} "
              "(2 shared cores)."]
    rip = r.get("ripple")
    if rip:
        lines += ["", "Torque ripple locked to the joint angle (residual of the calibrated "
                  "physics, fitted on the training runs, judged on the unseen ones): the "
                  "three spatial frequencies w per joint whose a sin(w q) + b cos(w q) best "
                  "predicts the unseen runs' residual, w [1/rad] (w / 101, the harmonic of "
                  "the motor angle) R^2 on the unseen runs, amplitude N m:", "",
                  "| joint | peaks |", "|---|---|"]
        for j, peaks in enumerate(rip["peaks"]):
            lines.append(f"| J{j + 1} | " + "; ".join(
                f"{p['w_per_rad']:.1f} ({p['w_per_rad'] / 101:.2f}) R^2 {p['r2_unseen']:+.3f},"
                f" {p['amplitude_Nm']:.2f}" for p in peaks) + " |")
        lines += ["", "The calibrated physics alone with the `ripple` term (harmonics 1-12 of "
                  "101 q) against without it, on the unseen runs, RMSE N m / R^2 (fitted on "
                  "the training runs here, beside each other):", "",
                  "| terms | " + " | ".join(f"J{j}" for j in range(1, 7)) + " | CPU s |",
                  "|---|" + "---|" * 7]
        for label in ("default terms", "default terms + ripple"):
            sc = rip[label]
            lines.append(f"| {label} | " + " | ".join(
                f"{a:.2f} / {b:.3f}" for a, b in zip(sc["rmse_Nm"], sc["r2"], strict=True))
                + f" | {sc['cpu_s']:.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
