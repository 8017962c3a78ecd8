"""Learned models on new trajectories: the study's GPs, the same with a physics prior, and
the Newton–Euler baseline, all streamed sample by sample (``torch_payload.usecases.live.stream``).

    nice .venv/bin/python benchmarks/live.py [--quick] [--no-perturbed] [--retrain]

For each dataset kind (``cartesian``, ``cartesian_oc``) and plant:

- training data: ``--train-trajectories`` gripper-only trajectories (seed 0) of that plant;
  every GP trains on a random ``--rows`` of them under the study's shuffled-row split
  (the split decides what the study *reported*, not what the model learns), with
  ``--inducing`` inducing points, ``--epochs`` epochs. Its shuffled-row test R^2 (rows of
  the training trajectories; what the study's Tables 1, 3, 5, 7 report) is measured on at
  most 5,000 of its test rows;
- live data: ``--live-trajectories`` *new* trajectories (seed ``--live-seed``, not a
  training seed), once gripper-only and once holding a 1.0 kg 10 cm box, the same
  trajectories for every model; the Newton–Euler baseline's gripper is identified from a
  20 s gripper-only excitation of the same plant (it knows no ground truth either);
- every variant's effort and wrench models run in series on one sample at a time (the
  predictor ``live`` runs, ``LivePredictor``: the deployed TorchScript GPs with their bounded
  rank-32 float32 variance, the physics prior by compiled straight-line code; one thread, the
  garbage collector paused; the older paths timed beside it on 2,000 samples of the same
  run): effort R^2 (gripper-only run), wrench R^2 against the
  gripper's wrench, isolation RMSE (measured minus predicted against the payload's true
  wrench; force and torque, the RMS over the three axes) without and with the payload,
  the payload identified from the isolated wrench (OLS with offsets, as ``torch-payload
  live``), latency p99 of one serial call, and training time.

The perturbed plant (``--plant-seed``) is a unit that is not its URDF: the prior is wrong
there and the GP has to learn the difference from that unit's gripper-only recordings.

Noise (``--noise-models``): ``none`` (the study's simulation had none) for the rows above,
and ``realistic`` (F/T white noise and offsets, encoder and qd noise, current noise; qdd
the logger's difference of the noisy qd) for the README's recommended model
(``--realistic-variants``) on both plants and both datasets, as ``torch-payload live`` runs
by default: the F/T sensor re-zeroed at each trajectory's starting rest (training data of
the wrench model, calibration of the baseline untouched: its offsets are estimated by the
excitation), the offsets then known (not estimated again) in the payload from the isolated
wrench (the batch F/T route of ``live``: static motions named, the centre of mass across
gravity scored), the isolation judged against the simulator's noise-free twin of each live
run (its exact payload wrench). ``--inputs causal`` trains the GPs on the causal inputs
(``InputPreprocessing``) that live then rebuilds sample by sample; ``--inputs parallel`` on
parallel filtering (every signal, inputs and targets, through one causal low-pass, in
training and live alike): the GPs then predict the filtered effort and wrench, and their
effort error, isolation and payload are scored against the same filter of the measurement
and of the truth, with the baseline's isolation through that filter beside it
(``ne_same_filter``). Rows of another ``--inputs`` are labelled with it and kept apart by
``--merge``. Each realistic row reports per joint the effort RMSE, the effort noise (raw and
filtered), their ratios and the R^2 ceiling that noise allows.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

from torch_payload.datasets import SENSOR_COLUMNS, WRENCH_COLUMNS, read_dataset
from torch_payload.kinematics import SensorKinematics
from torch_payload.models import NewtonEulerPredictor, SerialPredictor, regression_metrics
from torch_payload.models.features import InputPreprocessing
from torch_payload.rigid_body import InertialParameters, identify, predict_wrench, regressor
from torch_payload.usecases.live import (
    LivePredictor,
    check_models,
    deployed_predictor,
    payload_from_isolated,
    stream,
)

REPO = Path(__file__).resolve().parents[1]
STUDY_CSV = REPO.parent / "shared" / "reference" / "study_results.csv"
DATA = REPO / "data" / "live_bench"
DATASETS = ("cartesian", "cartesian_oc")
PAYLOAD_NAME, PAYLOAD = "box 1.0 kg 10 cm", "box:mass=1.0,size=0.1x0.1x0.1"
TRAIN_SEED = 0

#: variant -> ((effort features, prior), (wrench features, prior)). The study's wrench
#: inputs have no qd, so the prior (a function of q, qd, qdd) cannot serve them.
VARIANTS: dict[str, tuple[tuple[str, str], tuple[str, str]]] = {
    "study (features, no prior)": (("effort", "none"), ("wrench", "none")),
    "study + qd in the wrench model": (("effort", "none"), ("wrench_qd", "none")),
    "study features, effort with prior": (("effort", "rigid_body"), ("wrench", "none")),
    "prior on both (wrench_qd)": (("effort", "rigid_body"), ("wrench_qd", "rigid_body")),
    "calibrated prior on both (wrench_qd)": (("effort", "rigid_body_calibrated"),
                                             ("wrench_qd", "rigid_body_calibrated")),
}

#: On the perturbed unit: the study's models and the priors on both (the other two rows of
#: the nominal plant are ablations; they would add a third to the benchmark's time).
PERTURBED_VARIANTS = ["study (features, no prior)", "prior on both (wrench_qd)",
                      "calibrated prior on both (wrench_qd)"]

#: The issue's targets on new trajectories.
TARGETS = {"effort_r2": 0.95, "wrench_r2": 0.9, "iso_force_N": 0.5, "iso_torque_Nm": 0.05,
           "mass_pct": 2.0}

log = logging.getLogger("live_bench")


@dataclass(frozen=True)
class Setup:
    train_trajectories: int
    rows: int
    inducing: int
    epochs: int
    batch_size: int
    lr: float
    live_trajectories: int
    live_seed: int
    #: the GPs' input preprocessing (``InputPreprocessing.kind``)
    inputs: str = "recorded"


#: ``--inputs``: a label -> the GPs' input preprocessing (kind, where qd comes from)
INPUTS: dict[str, tuple[str, str]] = {
    "recorded": ("recorded", "recorded"), "causal": ("causal", "recorded"),
    "parallel": ("parallel", "recorded"), "parallel_from_q": ("parallel", "from_q")}


def _prep(inputs: str) -> InputPreprocessing:
    kind, velocity = INPUTS[inputs]
    return InputPreprocessing(kind, velocity=velocity)


def _inputs_label(inputs: str) -> str:
    return {"parallel_from_q": "parallel inputs, qd from q"}.get(inputs, f"{inputs} inputs")


def _quiet() -> None:
    for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
        logging.getLogger(name).setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", category=UserWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)


def _generate(path: Path, **fields: Any) -> Path:
    from torch_payload.sim import GenerationConfig, generate_dataset

    if not path.exists():
        t0 = time.perf_counter()
        summary = generate_dataset(GenerationConfig(**fields), path, progress=False)
        log.info("%s (%.0f s)", summary.line(), time.perf_counter() - t0)
    return path


def _plant_args(plant: str, plant_seed: int) -> dict[str, Any]:
    return {"plant": plant, "plant_seed": plant_seed if plant != "nominal" else 0}


def train_model(kind: str, features: str, prior: str, train_path: Path, setup: Setup,
                out: Path, retrain: bool) -> dict[str, Any]:
    """Train one GP (shuffled-row split), save it to ``out``; returns its record."""
    import lightning.pytorch as pl

    from torch_payload.lightning import EffortGP, PayloadDataModule, WrenchGP

    meta_path = out.with_suffix(".json")
    if out.exists() and meta_path.exists() and not retrain:
        return json.loads(meta_path.read_text())
    cls = EffortGP if kind == "effort" else WrenchGP
    dm = PayloadDataModule(str(train_path), split="shuffled_rows", val_fraction=0.1,
                           test_fraction=0.1, subsample=setup.rows, batch_size=setup.batch_size,
                           seed=0, generate_missing=False,
                           input_preprocessing=INPUTS[setup.inputs][0],
                           input_velocity=INPUTS[setup.inputs][1])
    pl.seed_everything(0, verbose=False)
    model = cls(features=features, num_inducing=setup.inducing, lr=setup.lr, prior=prior,
                plot_trajectory=None)
    trainer = pl.Trainer(accelerator="cpu", devices=1, max_epochs=setup.epochs, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, num_sanity_val_steps=0,
                         limit_val_batches=0, default_root_dir=str(out.parent))
    t0 = time.perf_counter()
    trainer.fit(model, datamodule=dm)
    train_s = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    trainer.save_checkpoint(out)
    # The study's protocol: rows of the training trajectories (shuffled-row test split).
    rows = dm.split_rows("test")
    rows = np.random.default_rng(0).choice(rows, size=min(5000, len(rows)), replace=False)
    ds_train = read_dataset(train_path)
    frame = _prep(setup.inputs).apply(
        ds_train.frame, ds_train.metadata.sample_rate_hz).iloc[np.sort(rows)]
    fs = model.feature_set
    x = torch.from_numpy(frame[list(fs.inputs)].to_numpy(dtype=np.float64, copy=True))
    y = torch.from_numpy(frame[list(fs.targets)].to_numpy(dtype=np.float64, copy=True))
    model.eval()
    with torch.no_grad():
        pred = model.gp.fast(variance=False).predict_mean(x)
    m = regression_metrics(pred, y)
    record = {"kind": kind, "features": features, "prior": prior, "train_s": train_s,
              "train_rows": setup.rows, "num_inducing": setup.inducing,
              "epochs": setup.epochs, "checkpoint": str(out),
              "shuffled_row_test": {"r2": m.average("r2"), "rmse": m.average("rmse"),
                                    "r2_per_output": m.r2.tolist()}}
    meta_path.write_text(json.dumps(record, indent=1))
    return record


def tared(path: Path) -> Path:
    """A copy of ``path`` with the perturbed unit's F/T offset drift removed.

    The drift is the simulation's own (``extra["plant_true"]["ft_drift_per_s"]``, clock
    ``DRIFT_SLOT_S * trajectory_id + t``): an ideal tare, as if the sensor were re-zeroed
    continuously. It separates what the models can learn from (q, qd, qdd) from a sensor
    offset that changes with time, which none of them can.
    """
    from torch_payload.datasets import write_dataset
    from torch_payload.sim.plant import DRIFT_SLOT_S

    out = path.with_name(path.stem + "_tared.parquet")
    if out.exists():
        return out
    ds = read_dataset(path)
    rate = np.asarray(ds.metadata.extra["plant_true"]["ft_drift_per_s"], dtype=np.float64)
    frame = ds.frame.copy()
    clock = DRIFT_SLOT_S * frame["trajectory_id"].to_numpy(np.float64) + frame["t"].to_numpy()
    cols = list(WRENCH_COLUMNS)
    frame[cols] = frame[cols].to_numpy() - clock[:, None] * rate[None, :]
    write_dataset(frame, ds.metadata, out, durable=False)
    return out


def rezeroed(path: Path, phi_gripper: Any, offsets_from: Path | None = None) -> Path:
    """A copy of ``path`` re-zeroed at rest (:func:`torch_payload.usecases.tare.tare_at_rest`): per
    trajectory, the offset at its starting rest from the calibrated gripper alone, what a
    real cell can do (no truth read). ``offsets_from``: the gripper-only run of the same
    trajectories (the rest before the grasp), for a run with the payload."""
    from torch_payload.datasets import write_dataset
    from torch_payload.usecases.tare import tare_at_rest

    out = path.with_name(path.stem + "_rezeroed.parquet")
    src = None if offsets_from is None else read_dataset(offsets_from)
    ds = tare_at_rest(read_dataset(path), phi_gripper, offsets_from=src)
    write_dataset(ds.frame, ds.metadata, out, durable=False)
    return out


def _tare_label(tare: Any, noise: str = "none") -> str:
    """Row label of a tare mode: False (none), True (the ideal one), "rest"; and the noise."""
    label = {False: "", True: ", F/T drift removed", "rest": ", F/T re-zeroed at rest"}[tare]
    return label + ("" if noise == "none" else f", {noise} noise")


def _noise_tag(noise: str) -> str:
    return "" if noise == "none" else f"_{noise}"


def baseline_for(plant: str, plant_seed: int, urdf_text: str, tare: Any, noise: str = "none"
                 ) -> tuple[NewtonEulerPredictor, Any]:
    """The Newton–Euler baseline with the gripper identified from a 20 s excitation."""
    from torch_payload.usecases.identify import identify_payload

    cal = _generate(DATA / f"calibration_{plant}{plant_seed}{_noise_tag(noise)}.parquet",
                    dataset="excitation", trajectories=1, seed=10_000,
                    excitation_duration=20.0, noise=noise, **_plant_args(plant, plant_seed))
    phi = identify_payload(tared(cal) if tare is True else cal).parameters
    baseline = NewtonEulerPredictor(phi.phi, urdf_text)
    # Same model, the analytic Jdot qd (tested equal to the AD one to 1e-12, ~10x faster
    # for one sample): the baseline runs in every stream below, ~20,000 samples each.
    baseline.kinematics = SensorKinematics(urdf_text, jdot="analytic")
    return baseline, phi


def _as_metrics(pred: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    m = regression_metrics(pred, target)
    return {k: m.average(k) for k in ("mae", "mse", "rmse", "r2")}


def _percentiles(times_s: list[float]) -> dict[str, float]:
    a = np.asarray(times_s) * 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "mean": float(a.mean()), "n": float(len(a))}


def _payload_from(isolated: torch.Tensor, regressor_rows: torch.Tensor, *, offsets: bool = True
                  ) -> InertialParameters:
    """OLS of the isolated wrench on the Newton–Euler regressor, with F/T offsets by default
    (what ``torch-payload live`` does)."""
    return identify(regressor_rows, isolated.to(torch.float64), offsets=offsets).parameters


#: Samples of the gripper-only live file on which the other serial paths are timed beside
#: live's (the first ones; 2,000 give a p99 from 20 samples over it)
COMPARE_SAMPLES = 2000


def evaluate(serial: Any, baseline: NewtonEulerPredictor, live_path: Path,
             kin: SensorKinematics, urdf_effort: Any = None, *, twin: Path | None = None,
             offsets_known: bool = False, inputs: str = "recorded",
             compare: dict[str, tuple[Any, bool]] | None = None) -> dict[str, Any]:
    """Stream one live file; the metrics of ``torch-payload live`` for both predictors.

    ``urdf_effort``: the nominal URDF's joint-torque model (a ``RigidBodyPrior`` on the
    efforts), evaluated in batch beside the baseline's wrench: the physics' own effort R^2.
    ``twin``: the noise-free twin of a noisy live file, whose exact motion gives the
    payload's true wrench. ``offsets_known``: the file was re-zeroed at rest; the payload
    from the isolated wrench then comes from ``live``'s batch route without offsets
    (``mass_error_pct``; the OLS with offsets stays beside it as ``mass_error_pct_ols``).
    ``inputs``: the GPs' input preprocessing, rebuilt sample by sample. ``serial`` runs
    with its variance (``LivePredictor``: what ``live`` runs). ``compare``: other serial
    predictors ``name -> (predictor, variance)`` timed on the first
    :data:`COMPARE_SAMPLES` samples in the same run, alternating with ``serial`` there
    (``latency_compare_ms``).
    """
    ds = read_dataset(live_path)
    twin_ds = None if twin is None else read_dataset(twin)
    sensors = torch.from_numpy(ds.frame[list(SENSOR_COLUMNS)].to_numpy(dtype=np.float64,
                                                                       copy=True))
    tids = ds.frame["trajectory_id"].to_numpy()
    rate = ds.metadata.sample_rate_hz
    prep = _prep(inputs)
    res = stream(serial, baseline, sensors, inputs=prep.stream(rate),
                 trajectory_id=tids, variance=True)
    compared: dict[str, dict[str, float]] = {}
    if compare:
        k = min(COMPARE_SAMPLES, len(sensors))
        for _ in range(2):  # alternating, twice: the same load for every path
            for name, (pred, var) in {"live (LivePredictor, variance)": (serial, True),
                                      **compare}.items():
                r = stream(pred, baseline, sensors[:k], variance=var, trajectory_id=tids[:k],
                           inputs=_prep(inputs).stream(rate))
                got = compared.setdefault(name, {"times": [], "cpu": []})
                got["times"] += r["t_serial"]
                got["cpu"] += r["t_serial_cpu"]
        compared = {name: {**_percentiles(v["times"]),
                           "cpu": _percentiles(v["cpu"])} for name, v in compared.items()}
    T = ds.tensors()
    s = kin(T["q"], T["qd"], T["qdd"])
    Y = regressor(s.w, s.al, s.a, s.g)
    if ds.metadata.phi_payload is not None:
        s_true = s
        if twin_ds is not None:
            Tt = twin_ds.tensors()
            if Tt["q"].shape != T["q"].shape:
                raise RuntimeError(f"{twin}: not the noise-free twin of {live_path}")
            s_true = kin(Tt["q"], Tt["qd"], Tt["qdd"])
        truth = predict_wrench(torch.tensor(ds.metadata.phi_payload, dtype=torch.float64),
                               s_true.w, s_true.al, s_true.a, s_true.g)
    else:
        truth = torch.zeros_like(T["wrench"])
    gripper = T["wrench"] - truth

    def filtered(x: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(prep.lowpass(x.numpy(), rate, tids))

    # the GPs' side: under parallel filtering the recording, the truth and hence the
    # gripper's wrench as the GPs see them (the filter of each; identity otherwise)
    ds_gp = ds
    if prep.filters_targets:
        from torch_payload.datasets import Dataset

        ds_gp = Dataset(prep.apply(ds.frame, rate), ds.metadata)
    T_gp = ds_gp.tensors()
    truth_gp = filtered(truth) if prep.filters_targets else truth
    gripper_gp = T_gp["wrench"] - truth_gp
    Y_gp = Y
    if prep.filters_targets:
        s_gp = kin(T_gp["q"], T_gp["qd"], T_gp["qdd"])
        Y_gp = regressor(s_gp.w, s_gp.al, s_gp.a, s_gp.g)
    out: dict[str, Any] = {}
    for name, key in (("gp", "serial"), ("ne", "ne")):
        gp_side = name == "gp"
        tr, grip = (truth_gp, gripper_gp) if gp_side else (truth, gripper)
        iso = res[f"{key}_isolated"].to(tr)
        err = (iso - tr).pow(2).mean(0).sqrt()
        wm = regression_metrics(res[f"{key}_wrench"].to(grip), grip)
        out[name] = {
            "samples": len(sensors),
            "wrench": _as_metrics(res[f"{key}_wrench"].to(grip), grip),
            "wrench_r2_per_output": wm.r2.tolist(),
            "iso_force_N": float(err[:3].norm() / np.sqrt(3)),
            "iso_torque_Nm": float(err[3:].norm() / np.sqrt(3)),
        }
        if not gp_side and prep.filters_targets:
            err_f = (filtered(iso) - truth_gp).pow(2).mean(0).sqrt()
            out[name]["iso_same_filter"] = {"iso_force_N": float(err_f[:3].norm() / np.sqrt(3)),
                                            "iso_torque_Nm": float(err_f[3:].norm()
                                                                   / np.sqrt(3))}
        if ds.metadata.phi_payload is not None:
            ds_k, Y_k = (ds_gp, Y_gp) if gp_side else (ds, Y)
            est = _payload_from(iso, Y_k)
            true_p = InertialParameters(torch.tensor(ds.metadata.phi_payload,
                                                     dtype=torch.float64))
            if offsets_known:
                out[name]["mass_error_pct_ols"] = float(
                    100 * abs(est.mass - true_p.mass) / true_p.mass)
                found = payload_from_isolated(iso, ds_k, offsets=False)
                est = found.parameters
                d_com = est.com - true_p.com
                out[name]["com_error_mm"] = float(1000 * d_com.norm())
                if found.static and found.motion is not None:
                    u = torch.tensor(found.motion.gravity_dir, dtype=torch.float64)
                    out[name]["com_across_gravity_error_mm"] = float(
                        1000 * (d_com - (d_com @ u) * u).norm())
            out[name]["mass_kg"] = float(est.mass)
            out[name]["mass_error_pct"] = float(100 * abs(est.mass - true_p.mass) / true_p.mass)
            # Without offsets: on paths that keep the MF's orientation, an offset and m g
            # are nearly collinear, and the offsets absorb part of a model's bias.
            est0 = _payload_from(iso, Y_k, offsets=False)
            out[name]["mass_error_pct_no_offsets"] = float(
                100 * abs(est0.mass - true_p.mass) / true_p.mass)
    target = T_gp["effort"]  # the measured effort, filtered under parallel filtering
    em = regression_metrics(res["serial_effort"].to(target), target)
    out["gp"]["effort"] = _as_metrics(res["serial_effort"].to(target), target)
    out["gp"]["effort_r2_per_output"] = em.r2.tolist()
    out["gp"]["effort_per_joint"] = _effort_per_joint(
        res["serial_effort"].to(target), target, ds, noise_gain=prep.noise_gain(rate),
        raw=T["effort"])
    exact_effort = None
    if twin_ds is not None:
        # the model's error without the noise: against the noise-free twin's effort (the
        # same motion), through the GPs' filter where they are parallel-filtered
        exact_effort = twin_ds.tensors()["effort"]
        exact_gp = filtered(exact_effort) if prep.filters_targets else exact_effort
        err = (res["serial_effort"].to(exact_gp) - exact_gp).pow(2).mean(0).sqrt()
        # and the same model fed the twin's inputs (the same preprocessing, in batch: equal
        # to the stream, tests/test_parallel_filtering.py): its error with no sensor noise
        # at all; what lies between the two is what the noisy inputs cost
        s_tw = torch.from_numpy(prep.apply(twin_ds.frame, rate)[list(SENSOR_COLUMNS)].to_numpy(
            dtype=np.float64, copy=True))
        with torch.no_grad():
            e_tw = serial(s_tw, variance=False).effort
        assert e_tw is not None
        err_in = (e_tw.to(exact_gp) - exact_gp).pow(2).mean(0).sqrt()
        for e, v, v_in in zip(out["gp"]["effort_per_joint"], err.tolist(), err_in.tolist(),
                              strict=True):
            e["rmse_against_noise_free_Nm"] = v
            e["rmse_noise_free_inputs_Nm"] = v_in
    if not prep.filters_targets:
        # the counterfactual: this model's prediction low-passed *afterwards* by the same
        # causal filter, against the measured effort through it (what parallel filtering
        # scores against): how much of its gain a post-filter alone gives
        post = InputPreprocessing("parallel")
        pf = torch.from_numpy(post.lowpass(res["serial_effort"].numpy(), rate, tids))
        mf = torch.from_numpy(post.lowpass(T["effort"].numpy(), rate, tids))
        out["gp"]["effort_post_filtered_per_joint"] = _effort_per_joint(
            pf, mf, ds, noise_gain=post.noise_gain(rate), raw=T["effort"])
        if exact_effort is not None:
            exact_f = torch.from_numpy(post.lowpass(exact_effort.numpy(), rate, tids))
            err = (pf - exact_f).pow(2).mean(0).sqrt()
            for e, v in zip(out["gp"]["effort_post_filtered_per_joint"], err.tolist(),
                            strict=True):
                e["rmse_against_noise_free_Nm"] = v
    if urdf_effort is not None:
        with torch.no_grad():
            pe = urdf_effort(torch.cat((T["q"], T["qd"], T["qdd"]), -1)).to(T["effort"])
        out["ne"]["effort"] = _as_metrics(pe, T["effort"])
        out["ne"]["effort_r2_per_output"] = regression_metrics(pe, T["effort"]).r2.tolist()
    out["gp"]["latency_ms"] = _percentiles(res["t_serial"])
    out["gp"]["latency_cpu_ms"] = _percentiles(res["t_serial_cpu"])
    out["gp"]["predictor"] = getattr(serial, "info", {"predictor": type(serial).__name__})
    out["gp"]["wrench_std_median"] = res["serial_wrench_std"].median(0).values.tolist()
    if compared:
        out["gp"]["latency_compare_ms"] = compared
    out["ne"]["latency_ms"] = _percentiles(res["t_ne"])
    return out


def _effort_per_joint(pred: torch.Tensor, target: torch.Tensor, ds: Any, *,
                      noise_gain: float, raw: torch.Tensor) -> list[dict[str, Any]]:
    """``torch-payload live``'s per-joint effort record (RMSE, noise raw and filtered, their
    ratios, R^2 and its ceiling; :func:`torch_payload.usecases.live._effort_per_joint`)."""
    from torch_payload.usecases.live import _effort_per_joint as per_joint

    return per_joint(pred, target, ds, noise_gain=noise_gain, raw=raw)


def study_rows() -> dict[str, dict[str, float]]:
    """Best R^2 of the study's 10 models per table (study_results.csv); empty, with a
    message, where ../shared is not there."""
    best: dict[str, dict[str, Any]] = {}
    if not STUDY_CSV.is_file():
        log.warning("%s not found: the study's rows are left out of the table", STUDY_CSV)
        return best
    with STUDY_CSV.open() as f:
        reader = csv.reader(f)
        header = next(reader)
        n_tail = len(header) - header.index("model")  # model, rows, MAE, MSE, RMSE, R2
        for fields in reader:
            # The evaluation "live, new trajectories" holds an unquoted comma.
            table, kind, dataset = fields[:3]
            evaluation = ",".join(fields[3:-n_tail])
            model, rows, _, _, rmse, r2 = fields[-n_tail:]
            key = f"{dataset}|{kind}|{evaluation}"
            if key not in best or float(r2) > best[key]["r2"]:
                best[key] = {"r2": float(r2), "rmse": float(rmse), "model": model,
                             "rows": int(rows), "table": int(table)}
    return best


def run(args: argparse.Namespace) -> dict[str, Any]:
    from torch_payload.lightning import EffortGP, WrenchGP
    from torch_payload.sim import RobotDescription

    setup = Setup(args.train_trajectories, args.rows, args.inducing, args.epochs,
                  args.batch_size, args.lr, args.live_trajectories, args.live_seed, args.inputs)
    robot = RobotDescription.load(None)
    kin = SensorKinematics(robot.text, jdot="analytic")
    from torch_payload.models import RigidBodyPrior, resolve_features

    urdf_effort = RigidBodyPrior(
        resolve_features({"inputs": ["q", "qd", "qdd"], "targets": ["effort"]}), robot.text)
    # (dataset, plant, plant seed, F/T drift removed, variants, noise)
    noises = args.noise_models
    conditions: list[tuple[str, str, int, Any, list[str], str]] = []
    if "none" in noises:
        conditions += ([] if args.no_nominal
                       else [(ds, "nominal", 0, False, list(VARIANTS), "none")
                             for ds in DATASETS])
        if not args.no_perturbed:
            for ds in args.perturbed_datasets:
                conditions += [(ds, "perturbed", args.plant_seed, tare, PERTURBED_VARIANTS,
                                "none") for tare in args.tare_modes]
    if "realistic" in noises:  # as `live` runs by default: re-zeroed at rest
        plants = ([] if args.no_nominal else [("nominal", 0)]) + (
            [] if args.no_perturbed else [("perturbed", args.plant_seed)])
        conditions += [(ds, plant, seed, "rest", list(args.realistic_variants), "realistic")
                       for plant, seed in plants for ds in args.realistic_datasets]
    cfg = f"r{setup.rows}_m{setup.inducing}_e{setup.epochs}" + (
        "" if setup.inputs == "recorded" else f"_{setup.inputs}")
    results: list[dict[str, Any]] = []
    for dataset, plant, plant_seed, tare, variants, noise in conditions:
        baseline, phi_gripper = baseline_for(plant, plant_seed, robot.text, tare, noise)
        tag = f"{dataset}_{plant}{plant_seed}{_noise_tag(noise)}"
        raw = _generate(DATA / f"train_{tag}_n{setup.train_trajectories}.parquet",
                        dataset=dataset, trajectories=setup.train_trajectories,
                        seed=TRAIN_SEED, noise=noise, **_plant_args(plant, plant_seed))
        live: dict[str, Path] = {}
        raw_live: dict[str, Path] = {}
        twins: dict[str, Path | None] = {}
        for p in ("none", PAYLOAD):
            stem = f"live_{tag}_s{setup.live_seed}_n{setup.live_trajectories}_{p.split(':')[0]}"
            path = _generate(DATA / f"{stem}.parquet", dataset=dataset,
                             trajectories=setup.live_trajectories, seed=setup.live_seed,
                             payload=p, noise=noise, **_plant_args(plant, plant_seed))
            twins[p] = None if noise == "none" else _generate(
                DATA / f"{stem}_twin_none.parquet", dataset=dataset,
                trajectories=setup.live_trajectories, seed=setup.live_seed, payload=p,
                noise="none", **_plant_args(plant, plant_seed))
            raw_live[p] = path
            live[p] = (tared(path) if tare is True
                       else rezeroed(path, phi_gripper,
                                     None if p == "none" else raw_live["none"])
                       if tare == "rest" else path)
        trained: dict[tuple[str, str, str], dict[str, Any]] = {}
        for name in variants:
            (ef, ep), (wf, wp) = VARIANTS[name]
            for kind, feats, prior in (("effort", ef, ep), ("wrench", wf, wp)):
                key = (kind, feats, prior)
                if key in trained:
                    continue
                # Efforts do not drift: the effort models are the same with and without tare.
                suffix = {True: "_tared", "rest": "_rezeroed"}.get(tare, "")
                wtag = f"{tag}{suffix}" if kind == "wrench" else tag
                train = raw
                if kind == "wrench" and tare is True:
                    train = tared(raw)
                elif kind == "wrench" and tare == "rest":
                    train = rezeroed(raw, phi_gripper)
                ckpt = DATA / "ckpt" / f"{wtag}_{kind}_{feats}_{prior}_{cfg}.ckpt"
                trained[key] = train_model(kind, feats, prior, train, setup, ckpt, args.retrain)
                log.info("%s %s: trained %s/%s in %.0f s, shuffled-row R^2 %.4f", wtag, kind,
                         feats, prior, trained[key]["train_s"],
                         trained[key]["shuffled_row_test"]["r2"])
        common = {"dataset": dataset, "plant": plant, "plant_seed": plant_seed, "ft_tare": tare,
                  "noise": noise}
        ne_done: dict[str, Any] = {}
        for name in variants:
            (ef, ep), (wf, wp) = VARIANTS[name]
            e_rec, w_rec = trained[("effort", ef, ep)], trained[("wrench", wf, wp)]
            effort = EffortGP.load_from_checkpoint(e_rec["checkpoint"])
            wrench = WrenchGP.load_from_checkpoint(w_rec["checkpoint"])
            check_models(effort, wrench, robot_hash=robot.sha256, dataset=dataset,
                         seed=setup.live_seed)
            # live's per-sample path: the deployed low-rank GPs, the prior by compiled code
            serial = LivePredictor(effort.gp, wrench.gp)
            compare = {"SerialPredictor.precompute, mean only (before)": (
                SerialPredictor(effort.gp, wrench.gp).precompute(variance=False), False),
                       "deployed file, prior traced, variance": (
                deployed_predictor(effort.gp, wrench.gp), True)}
            label = (name if setup.inputs == "recorded"
                     else f"{name}, {_inputs_label(setup.inputs)}")
            row: dict[str, Any] = {"variant": label, **common, "inputs": setup.inputs,
                                   "effort_model": e_rec, "wrench_model": w_rec}
            for p, path in live.items():
                ev = evaluate(serial, baseline, path, kin, urdf_effort, twin=twins[p],
                              offsets_known=tare is not False, inputs=setup.inputs,
                              compare=compare if p == "none" else None)
                row["none" if p == "none" else "payload"] = ev["gp"]
                ne_done["none" if p == "none" else "payload"] = ev["ne"]
                log.info("%s tare=%s %s payload=%s: %s", tag, tare, name, p.split(":")[0],
                         {k: v for k, v in ev["gp"].items() if "per_output" not in k})
            results.append(row)
        results.append({"variant": "Newton-Euler (identified gripper) / URDF efforts",
                        **common, "inputs": setup.inputs,
                        "phi_gripper_identified": phi_gripper.phi.tolist(), **ne_done})
    return {"setup": setup.__dict__, "payload": {"name": PAYLOAD_NAME, "spec": PAYLOAD},
            "noise": noises, "rows": results, "study_best": study_rows(), "targets": TARGETS}


def prior_cost(urdf_text: str, live_path: Path, n: int = 400) -> dict[str, float]:
    """Median wall time [ms] of one sample, one thread: the prior's two physics, their
    reference implementations, and a 256-point GP mean for scale."""
    from torch_payload.kinematics import RobotDynamics
    from torch_payload.models import GPPredictor, RigidBodyPrior, resolve_features

    ds = read_dataset(live_path)
    T = ds.tensors()
    x = torch.cat((T["q"], T["qd"], T["qdd"]), -1)[:n]
    fe = resolve_features({"inputs": ["q", "qd", "qdd"], "targets": ["effort"]})
    fw = resolve_features({"inputs": ["q", "qd", "qdd"], "targets": ["wrench"]})
    p_e, p_w = RigidBodyPrior(fe, urdf_text), RigidBodyPrior(fw, urdf_text)
    dyn = RobotDynamics(urdf_text)
    kin_jvp, kin_an = SensorKinematics(urdf_text), SensorKinematics(urdf_text, jdot="analytic")
    phi = dyn.phi_behind_sensor().phi
    gp = GPPredictor(fe, 256)
    gp.initialize(x, dyn.joint_torques(x[:, :6], x[:, 6:12], x[:, 12:]))
    fast = gp.precompute(variance=False)

    def ne(kin: SensorKinematics, r: torch.Tensor) -> torch.Tensor:
        s = kin(r[:, :6], r[:, 6:12], r[:, 12:])
        return predict_wrench(phi, s.w, s.al, s.a, s.g)

    calls: dict[str, Callable[[torch.Tensor], Any]] = {
        "effort_prior (RigidBodyPrior, one RNEA pass)": p_e,
        "wrench_prior (RigidBodyPrior)": p_w,
        "reference: RobotDynamics.joint_torques": lambda r: dyn.joint_torques(
            r[:, :6], r[:, 6:12], r[:, 12:]),
        "reference: SensorKinematics(jdot='jvp') + predict_wrench": lambda r: ne(kin_jvp, r),
        "SensorKinematics(jdot='analytic') + predict_wrench": lambda r: ne(kin_an, r),
        "GP mean alone (FastSVGP, 256 inducing, 6 outputs)": fast.predict_mean,
    }
    out = {}
    with torch.no_grad():
        for name, f in calls.items():
            m = 40 if "joint_torques" in name or "jvp" in name else n
            for i in range(5):
                f(x[i:i + 1])
            times = []
            for i in range(m):
                t0 = time.perf_counter()
                f(x[i:i + 1])
                times.append(time.perf_counter() - t0)
            out[name] = float(np.median(times) * 1e3)
    return out


# ---------------------------------------------------------------------- report


def _f(x: float | None, fmt: str = ".3f") -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


def _target(value: float | None, limit: float, higher: bool) -> str:
    if value is None:
        return "–"
    ok = value >= limit if higher else value <= limit
    if ok:
        return "met"
    miss = limit - value if higher else value - limit
    return f"**miss** by {miss:.3g}"


def markdown(payload: dict[str, Any]) -> str:
    s = payload["setup"]
    lines = [
        "## Live: learned models on new trajectories (`live.py`)",
        "",
        f"Every model was trained on {s['rows']:,} random rows of {s['train_trajectories']}"
        f" gripper-only trajectories (seed 0) under the study's shuffled-row split,"
        f" {s['inducing']} inducing points, {s['epochs']} epochs; live: {s['live_trajectories']}"
        f" new trajectories (seed {s['live_seed']}), the same for every row, streamed one sample"
        f" at a time (fast path, one thread), gripper only and holding a"
        f" {payload['payload']['name']}. Noise `none`, except the rows whose plant says"
        " *realistic noise*: there training and live data are `--noise realistic`, the F/T"
        " sensor re-zeroed at each trajectory's starting rest (as `torch-payload live` does"
        " by default), the isolation judged against the noise-free twin of each live run"
        " (its exact payload wrench) and the mass identified with the offsets known (the"
        " batch F/T route; the OLS with offsets estimated again in the JSON as"
        " `mass_error_pct_ols`). *Shuffled-row R^2* is the study's"
        " protocol (rows of the training trajectories) and is **not** a test on new"
        " trajectories; all other columns are. Wrench R^2 is the serial prediction (effort"
        " model, then wrench model) against the gripper's wrench. Isolation RMSE: measured"
        " minus predicted wrench against the payload's true wrench, RMS over the three axes."
        " Mass: the payload identified from the isolated wrench (see below)."
        f" Whole benchmark: {payload.get('wall_s', float('nan')):.0f} s wall.",
        "",
        "| variant | dataset | plant | shuffled-row R^2 effort / wrench | live effort R^2 |"
        " live wrench R^2 | iso. no payload N / N m | iso. with payload N / N m |"
        " mass error % (offsets / none) | latency p50 / p99 ms | train s (effort + wrench) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        n, p = r.get("none", {}), r.get("payload", {})
        if "effort_model" in r:
            sr = (f"{r['effort_model']['shuffled_row_test']['r2']:.3f} / "
                  f"{r['wrench_model']['shuffled_row_test']['r2']:.3f}")
            eff = _f(n["effort"]["r2"])
            train = f"{r['effort_model']['train_s']:.0f} + {r['wrench_model']['train_s']:.0f}"
        else:
            sr, train = "–", "– (20 s excitation)"
            eff = _f(n["effort"]["r2"]) if "effort" in n else "–"
        plant = r["plant"] + _tare_label(r.get("ft_tare", False), r.get("noise", "none"))
        variant = r["variant"]
        if "effort_model" not in r and r.get("inputs", "recorded") != "recorded":
            variant += f" (beside the GPs of {_inputs_label(r['inputs'])}, the same run)"
        lines.append(
            f"| {variant} | {r['dataset']} | {plant} | {sr} | {eff} |"
            f" {_f(n['wrench']['r2'])} | {_f(n['iso_force_N'])} / {_f(n['iso_torque_Nm'], '.4f')} |"
            f" {_f(p['iso_force_N'])} / {_f(p['iso_torque_Nm'], '.4f')} |"
            f" {_f(p.get('mass_error_pct'), '.2f')} /"
            f" {_f(p.get('mass_error_pct_no_offsets'), '.2f')}"
            f" | {_f(n['latency_ms']['p50'], '.2f')} / {_f(n['latency_ms']['p99'], '.2f')}"
            f"{'' if 'predictor' in n or 'effort_model' not in r else ' (older path)'} |"
            f" {train} |")
    lines += _per_joint_lines(payload)
    best = payload["study_best"]
    def b(ds: str, kind: str, ev: str) -> str:
        v = best.get(f"{ds}|{kind}|{ev}")
        return "–" if v is None else f"{v['r2']:.3f}"

    for ds in DATASETS:
        lines.append(
            f"| the study's best of 10 (study_results.csv) | {ds} | (Gazebo) |"
            f" {b(ds, 'effort', 'shuffled-row test')} / {b(ds, 'wrench', 'shuffled-row test')} |"
            f" {b(ds, 'effort', 'live, new trajectories')} |"
            f" {b(ds, 'wrench', 'live, new trajectories')}"
            f" (wrench model alone) | – | – | – | – | – |")
    lines += [
        "",
        "Mass: OLS of the isolated wrench on the payload's regressor, with F/T offsets (as"
        " `torch-payload live` does) and without. On paths that keep the MF's orientation"
        " (`cartesian`) an offset and m g are nearly collinear: the offsets take up the"
        " gravity force and the mass is left to the accelerations (< 0.5 m/s^2 against g), so"
        " a model bias of a few 0.01 N correlated with the motion moves it by tens of percent"
        " (the study's models: ~60 % with offsets, 0.01 % without, at 0.03 N isolation RMSE)."
        " Rows re-zeroed (F/T drift removed or re-zeroed at rest): the first number is the"
        " mass with the offsets known, from `torch-payload live`'s batch F/T route"
        " (`payload_from_isolated`: filtered rows, a static motion named and scored on the"
        " centre of mass across gravity, `com_across_gravity_error_mm` in the JSON); the OLS"
        " with offsets estimated again is `mass_error_pct_ols` there.",
    ]
    samples = {f"{r['dataset']} {r['plant']}": (r["none"].get("samples"),
                                                 r["payload"].get("samples"))
               for r in payload["rows"] if "effort_model" in r}
    lines += [
        "",
        "Notes. The *perturbed* unit (`--plant perturbed --plant-seed"
        f" {next((r['plant_seed'] for r in payload['rows'] if r['plant'] == 'perturbed'), '-')}`)"
        " differs from its URDF in links, friction, motor gains, gripper and an F/T offset"
        " that drifts with time (up to 0.3 N/min, accumulating over the training recording's"
        " trajectories); its gripper-only recordings are the GPs' training data and the"
        " baseline's calibration. *F/T drift removed* subtracts the simulation's true drift"
        " from every wrench (training, calibration and live): an ideal tare, which separates"
        " what a model can learn from (q, qd, qdd) from a time-varying sensor offset that none"
        " can. *F/T re-zeroed at rest* is what a real cell can do instead"
        " (`torch_payload.usecases.tare.tare_at_rest`, no truth read): at each trajectory's"
        " starting rest"
        " the wrench minus the calibrated gripper's predicted one is that trajectory's offset"
        " (for the payload runs, from the gripper-only rest before the grasp); what drifts"
        " during one trajectory (<= 20 s, <= 0.1 N) stays. With the payload, the planner"
        " rejects targets where the box would collide, so"
        f" the payload runs' trajectories can differ from the gripper-only ones (samples"
        f" gripper-only / payload: {samples}); within a run every model sees the same ones."
        " Latency is one serial call (input preprocessing, effort model, then wrench model)"
        " on a CPU shared with other jobs, so its p99 is noisy. Rows whose JSON has"
        " `predictor` ran `live`'s path (`LivePredictor`: the deployed TorchScript GPs, their"
        " variance the bounded rank-32 float32 factor, the physics prior by compiled"
        " straight-line code, one thread, garbage collector paused), variance included; those"
        " marked *older path* were measured in an earlier run on the mean-only"
        " `SerialPredictor.precompute` path (kept by `--merge`).",
    ]
    cmp_rows = [r for r in payload["rows"] if "latency_compare_ms" in r.get("none", {})]
    if cmp_rows:
        lines += ["", "Serial latency side by side (the first 2,000 gripper-only samples of each"
                  " live run, the paths alternating twice in the same run; wall p50 / p99 ms,"
                  " then the call's thread CPU time p50 / p99 ms: the work without what other"
                  " processes took; load average at the end of the run:"
                  f" {payload.get('load_end', '-')}):", ""]
        names = list(cmp_rows[0]["none"]["latency_compare_ms"])
        lines += ["| dataset | plant | " + " | ".join(names) + " |",
                  "|---|---|" + "---|" * len(names)]
        for r in cmp_rows:
            c = r["none"]["latency_compare_ms"]
            inputs = r.get("inputs", "recorded")
            plant = r["plant"] + ("" if inputs == "recorded" else f", {_inputs_label(inputs)}")
            lines.append(f"| {r['dataset']} | {plant} | " + " | ".join(
                f"{c[n]['p50']:.2f} / {c[n]['p99']:.2f} (CPU {c[n]['cpu']['p50']:.2f} /"
                f" {c[n]['cpu']['p99']:.2f})" for n in names) + " |")
    lines += ["", "Targets (issue, on new trajectories; best learned model per condition; the"
              " issue states them for the nominal plant, the perturbed lines are for"
              " information):", ""]
    lines += _target_lines(payload)
    if "prior_cost_ms" in payload:
        lines += ["", "Cost of one sample of the prior (median, one thread, ms):", "",
                  "| computation | ms |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in payload["prior_cost_ms"].items()]
    return "\n".join(lines)


def _per_joint_lines(payload: dict[str, Any]) -> list[str]:
    """The realistic rows' effort model per joint (noise, ratios, R^2 and its ceiling) and
    their isolation beside the baseline's, raw and through the GPs' filter."""
    rows = [r for r in payload["rows"]
            if "effort_model" in r and "effort_per_joint" in r.get("none", {})]
    if not rows:
        return []

    def j6(rec: list[dict[str, Any]], key: str, fmt: str = ".3f") -> str:
        return " / ".join(_f(e.get(key), fmt) for e in rec)

    out = ["", "Realistic rows, the effort model per joint (joints 1 / ... / 6; gripper-only"
           " live run). Under *parallel inputs* the model predicts the filtered effort and is"
           " scored against the measured effort through the same causal filter; its noise"
           " is then the filtered noise (the raw std times the filter's noise gain,"
           " sqrt(sum h^2) = 0.40 at 10 Hz), the floor of a perfect model, and the ceiling"
           " of R^2 is 1 - that noise^2 / var(target). *Recorded model, low-passed after*:"
           " the recorded-input model's prediction through the same filter, scored the same"
           " way (what a post-filter alone gives). Target: RMSE <= 1.3 x the effort noise.",
           " *Against the noise-free twin*: the same prediction against the effort of the"
           " run's noise-free twin (same motion), through the same filter where the model"
           " is filtered: the model's error without the effort's noise. *From the twin's"
           " inputs*: the model fed the twin's q, qd (through the same preprocessing),"
           " against the same: its error with no sensor noise at all (the rest of the"
           " column before is what the noisy q, qd cost; empty where not measured).",
           "", "| variant | dataset | plant | RMSE N m | effort noise N m (filtered) |"
           " RMSE / noise | RMSE / filtered noise | R^2 | R^2 ceiling | RMSE against the"
           " raw measured effort N m | RMSE against the noise-free twin N m | the same,"
           " from the twin's inputs N m |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        variants = [(r["variant"], r["none"]["effort_per_joint"])]
        if "effort_post_filtered_per_joint" in r["none"]:
            variants.append((f"{r['variant']}, low-passed after",
                             r["none"]["effort_post_filtered_per_joint"]))
        plant = r["plant"] + _tare_label(r.get("ft_tare", False), r.get("noise", "none"))
        for name, rec in variants:
            out.append(
                f"| {name} | {r['dataset']} | {plant} | {j6(rec, 'rmse_Nm')} |"
                f" {j6(rec, 'noise_std_Nm', 'g')} ({j6(rec, 'filtered_noise_std_Nm', '.3g')}) |"
                f" {j6(rec, 'rmse_over_noise', '.2f')} |"
                f" {j6(rec, 'rmse_over_filtered_noise', '.2f')} | {j6(rec, 'r2', '.4f')} |"
                f" {j6(rec, 'r2_ceiling', '.4f')} | {j6(rec, 'rmse_against_raw_Nm')} |"
                f" {j6(rec, 'rmse_against_noise_free_Nm')} |"
                f" {j6(rec, 'rmse_noise_free_inputs_Nm')} |")
    out += ["", "Their isolation without payload (N / N m), the serial route against the"
            " truth through the GPs' filter (zero here), the baseline raw and through the"
            " same filter:", "", "| variant | dataset | plant | serial | Newton–Euler |"
            " Newton–Euler, same filter |", "|---|---|---|---|---|---|"]
    ne = {(r["dataset"], r["plant"], r.get("noise"), r.get("inputs", "recorded")): r
          for r in payload["rows"] if "effort_model" not in r}
    for r in rows:
        n = r["none"]
        b = ne.get((r["dataset"], r["plant"], r.get("noise"), r.get("inputs", "recorded")),
                   {}).get("none", {})
        same = b.get("iso_same_filter", {})
        plant = r["plant"] + _tare_label(r.get("ft_tare", False), r.get("noise", "none"))
        out.append(f"| {r['variant']} | {r['dataset']} | {plant} |"
                   f" {_f(n['iso_force_N'])} / {_f(n['iso_torque_Nm'], '.4f')} |"
                   f" {_f(b.get('iso_force_N'))} / {_f(b.get('iso_torque_Nm'), '.4f')} |"
                   f" {_f(same.get('iso_force_N'))} / {_f(same.get('iso_torque_Nm'), '.4f')} |")
    return out


def _target_lines(payload: dict[str, Any]) -> list[str]:
    t = payload["targets"]
    out = []
    def cond(r: dict[str, Any]) -> tuple[str, str, Any, str, str]:
        return (r["dataset"], r["plant"], r.get("ft_tare", False), r.get("noise", "none"),
                r.get("inputs", "recorded"))

    conditions = sorted({cond(r) for r in payload["rows"]},
                        key=lambda c: (c[3], c[1] != "nominal", str(c[2]),
                                       DATASETS.index(c[0]), c[4]))
    for ds, plant, tare, noise, inputs in conditions:
        rows = [r for r in payload["rows"] if cond(r) == (ds, plant, tare, noise, inputs)
                and "effort_model" in r]
        if not rows:
            continue
        label = f"{ds}, {plant}" + _tare_label(tare, noise) + (
            "" if inputs == "recorded" else f", {inputs} inputs (effort R^2 against the"
            " filtered effort)")

        def best(get: Any, higher: bool, rows: list[dict[str, Any]] = rows
                 ) -> tuple[float, str]:
            vals = [(get(r), r["variant"]) for r in rows]
            return max(vals) if higher else min(vals)

        e, ev = best(lambda r: r["none"]["effort"]["r2"], True)
        w, wv = best(lambda r: r["none"]["wrench"]["r2"], True)
        f, fv = best(lambda r: r["none"]["iso_force_N"], False)
        tq, tv = best(lambda r: r["none"]["iso_torque_Nm"], False)
        m, mv = best(lambda r: r["payload"]["mass_error_pct"], False)
        m0, mv0 = best(lambda r: r["payload"]["mass_error_pct_no_offsets"], False)
        iso_note = "" if ds == "cartesian" else " (target stated for cartesian)"
        out.append(
            f"- {label}: best effort R^2 {e:.4f} ({ev}) vs >= {t['effort_r2']}:"
            f" {_target(e, t['effort_r2'], True)}; best wrench R^2 {w:.4f} ({wv}) vs >="
            f" {t['wrench_r2']}: {_target(w, t['wrench_r2'], True)}; isolation without payload"
            f" {f:.3f} N ({fv}) vs <= {t['iso_force_N']}: {_target(f, t['iso_force_N'], False)},"
            f" {tq:.4f} N m ({tv}) vs <= {t['iso_torque_Nm']}:"
            f" {_target(tq, t['iso_torque_Nm'], False)}{iso_note}; payload mass {m:.2f} % ({mv})"
            f" vs <= {t['mass_pct']} %: {_target(m, t['mass_pct'], False)} (without offsets"
            f" {m0:.2f} %, {mv0}).")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train-trajectories", type=int, default=100)
    ap.add_argument("--rows", type=int, default=5000)
    ap.add_argument("--inducing", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--batch-size", type=int, default=500)
    ap.add_argument("--lr", type=float, default=0.02)
    ap.add_argument("--live-trajectories", type=int, default=20)
    ap.add_argument("--live-seed", type=int, default=7_007)
    ap.add_argument("--plant-seed", type=int, default=1)
    ap.add_argument("--perturbed-datasets", nargs="+", default=["cartesian"],
                    choices=DATASETS)
    ap.add_argument("--no-perturbed", action="store_true")
    ap.add_argument("--no-nominal", action="store_true", help="only the perturbed unit")
    ap.add_argument("--tare-modes", nargs="+", default=["none", "ideal", "rest"],
                    choices=["none", "ideal", "rest"],
                    help="F/T tare on the perturbed unit: none, ideal (the simulation's drift"
                         " removed) or rest (re-zeroed at each trajectory's starting rest)")
    ap.add_argument("--noise-models", nargs="+", default=["none", "realistic"],
                    choices=["none", "realistic"],
                    help="noise-free rows (all variants) and/or realistic-noise rows")
    ap.add_argument("--realistic-variants", nargs="+",
                    default=["calibrated prior on both (wrench_qd)"], choices=list(VARIANTS),
                    help="the variants of the realistic-noise rows (both plants, re-zeroed)")
    ap.add_argument("--realistic-datasets", nargs="+", default=list(DATASETS),
                    choices=DATASETS)
    ap.add_argument("--inputs", default="recorded", choices=list(INPUTS),
                    help="the GPs' input preprocessing (InputPreprocessing): the recorded "
                         "columns, qdd rebuilt causally, or parallel filtering (every signal, "
                         "inputs and targets, through one causal low-pass), or that with qd "
                         "the backward difference of q (parallel_from_q); training and live "
                         "alike")
    ap.add_argument("--merge", action="store_true",
                    help="keep the rows of results/live.json of the conditions not run now")
    ap.add_argument("--retrain", action="store_true", help="ignore cached checkpoints")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: 20 training trajectories, 1,000 rows, 3 live ones")
    ap.add_argument("--no-readme", action="store_true")
    ap.add_argument("--from-json", action="store_true",
                    help="reuse results/live.json (no training or streaming); re-measure the"
                         " prior's per-sample cost and rewrite the README section")
    args = ap.parse_args(argv)
    args.tare_modes = [{"none": False, "ideal": True, "rest": "rest"}[m] for m in args.tare_modes]
    if args.quick:
        args.train_trajectories, args.rows, args.inducing = 20, 1000, 64
        args.epochs, args.live_trajectories = 5, 3
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    _quiet()
    torch.set_num_threads(1)  # the latency is one thread's; small tensors gain nothing
    name = "live_quick" if args.quick else "live"
    t0 = time.perf_counter()
    if args.from_json:  # re-measure the prior's cost and rewrite the report only
        from _common import RESULTS

        payload = json.loads((RESULTS / f"{name}.json").read_text())
        payload.pop("machine", None)
    else:
        payload = run(args)
        payload["wall_s"] = time.perf_counter() - t0
        payload["load_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
        if args.merge:
            from _common import RESULTS

            old = json.loads((RESULTS / f"{name}.json").read_text())

            def key(r: dict[str, Any]) -> tuple[Any, ...]:
                return (r["dataset"], r["plant"], r.get("ft_tare", False),
                        r.get("noise", "none"), r.get("inputs", "recorded"))

            ran = {key(r) for r in payload["rows"]}
            kept = [r for r in old["rows"] if key(r) not in ran]
            payload["rows"] = kept + payload["rows"]
            payload["wall_s"] = old.get("wall_s", 0.0)
            payload["merged_wall_s"] = time.perf_counter() - t0
    from torch_payload.sim import RobotDescription

    # a nominal noise-free live run if there is one (a --no-nominal run may have none)
    live_files = (sorted(DATA.glob("live_cartesian_nominal0_*_none.parquet"))
                  or sorted(DATA.glob("live_*_none.parquet")))
    payload["prior_cost_ms"] = prior_cost(RobotDescription.load(None).text, live_files[0])
    path = write_result(name, payload)
    print(markdown(payload))
    print(f"wrote {path} ({payload['wall_s']:.0f} s)")
    if not args.quick and not args.no_readme:
        update_readme("live", markdown(payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
