"""Live evaluation: new trajectories in the simulator, one sample at a time, as a robot would.

    torch-payload live --effort EFFORT.ckpt --wrench WRENCH.ckpt --dataset cartesian \\
        --trajectories 100 --seed 7 [--payload SPEC] [--noise realistic] [--plant perturbed] \\
        [--tare rest|none] [--identify]

The study's decisive test. New trajectories (a seed the models were not trained on) are
simulated; at every recorded sample the serial predictor gets that one sample (streaming,
the same timestamp for both models, the precomputed fast path) and returns the predicted
gripper wrench and the isolated payload wrench, with the wall time of each call. The
Newton–Euler baseline runs in the same loop, with the gripper's phi *identified* from a
gripper-only excitation recording of the same plant (the baseline knows no ground truth
either). Metrics (MAE/MSE/RMSE/R^2) per model and for the isolation, latency p50/p99, and,
with a payload, the payload identified from each isolated wrench.

By default the F/T sensor is re-zeroed at each trajectory's starting rest (``--tare rest``;
a recording without one is refused, ``--tare none`` opts out), and the offsets it zeroed
are then known: neither the payload from the isolated wrench nor the online estimators
estimate them again (a Cartesian path hardly turns the sensor, so it cannot tell them from
the mass and the centre of mass; the notes name such a motion). The isolation is scored
against the exact payload wrench of the simulator's noise-free twin of the run, force [N]
and torque [N m] apart. The GPs' inputs are rebuilt sample by sample the way their training
data was (:class:`~torch_payload.models.features.InputPreprocessing`, from the checkpoints),
and the per-sample loop runs on one torch thread.

With ``identify=True`` (``live --identify``) the online estimator
(:func:`torch_payload.usecases.online.run_online`) also runs over the live stream, sample by sample:
on the F/T route with the gripper calibrated on the gripper-only recording, and on the
serial GP's isolated payload wrench (the study's learned route: the GPs give the gripper's
wrench, the recursion identifies what is left). Its running estimate and the times until
the mass stayed within 2 % and 1 % and the centre of mass within 5 mm are printed and
saved. The GP route's std knows only the F/T sensor's noise, not the GPs' error, which is
smooth and goes into the estimate instead: it is not an uncertainty of that route.

The models do not act on the robot, so executing a trajectory and then streaming its
samples is the same as predicting while it runs; the samples are fed one by one all the
same, so that the latency is a controller's.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_payload.datasets import (
    EFFORT_COLUMNS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
    Dataset,
    read_dataset,
)
from torch_payload.models import NewtonEulerPredictor, SerialPredictor, regression_metrics
from torch_payload.models.fast import num_threads
from torch_payload.models.features import CausalInputs, InputPreprocessing
from torch_payload.rigid_body import InertialParameters, regressor

__all__ = ["KNOWN_OFFSET_STD", "TARES", "LiveResult", "check_models", "payload_from_isolated",
           "run_live", "stream"]

#: ``live --tare``: ``rest`` (the default) re-zeroes the F/T sensor at each trajectory's
#: starting rest; ``none`` keeps the recorded wrench (offsets unknown).
TARES = ("rest", "none")
#: Prior std [N x3, N m x3] of the F/T offsets once a tare has zeroed them: "known", i.e.
#: fixed at zero. A million times below the sensor's noise (0.1 N, 0.005 N m), so the data
#: cannot move them (in the recursion's scaled unknowns their information from N samples is
#: ~1e-12 N, against the prior's 1), while the unknowns stay the F/T route's sixteen
#: (the online driver reopens columns 10-15 after an alarm at a recording's start: a boost
#: scaled by this prior, i.e. nothing).
KNOWN_OFFSET_STD: tuple[float, ...] = (1e-7, 1e-7, 1e-7, 5e-9, 5e-9, 5e-9)


@dataclass
class LiveResult:
    """Everything ``live`` measured (see :meth:`to_dict` for the JSON)."""

    metrics: dict[str, dict[str, float]]
    latency_ms: dict[str, dict[str, float]]
    payload_identified: dict[str, dict[str, float]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    #: ``live --identify``: the online runs
    #: (:class:`~torch_payload.usecases.online.OnlineRun`) by name
    online: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain values for JSON; a metric that is undefined (R^2 of an isolation whose
        truth is zero) is None, so that the file is strict JSON."""
        from torch_payload.usecases._inputs import json_safe

        return json_safe({"metrics": self.metrics, "latency_ms": self.latency_ms,
                           "payload_identified": self.payload_identified, "info": self.info,
                           "online": {name: run.to_dict() for name, run in self.online.items()}})

    def table(self) -> str:
        lines = [f"{'':<28}{'MAE':>10}{'RMSE':>10}{'R^2':>10}"]
        for name, m in self.metrics.items():
            lines.append(f"{name:<28}{m['mae']:>10.4f}{m['rmse']:>10.4f}{m['r2']:>10.4f}")
        for name, lat in self.latency_ms.items():
            lines.append(f"latency {name}: p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms")
        for j, e in enumerate(self.info.get("effort_per_joint", []), start=1):
            if e["noise_std_Nm"]:
                lines.append(f"effort joint {j}: RMSE {e['rmse_Nm']:.3f} N m = "
                             f"{e['rmse_over_noise']:.2f} x its noise {e['noise_std_Nm']:g} N m;"
                             f" R^2 {e['r2']:.4f} (ceiling {e['r2_ceiling']:.4f})")
        iso = self.info.get("isolation_rmse", {})
        if iso:
            truth = self.info.get("isolation_truth", "")
            lines.append(f"isolated payload wrench against {truth or 'the truth'}:")
            for name, e in iso.items():
                lines.append(f"  {name:<26}force RMSE {e['force_rmse_N']:.4f} N, torque RMSE "
                             f"{e['torque_rmse_Nm']:.5f} N m")
        for name, err in self.payload_identified.items():
            how = err.get("offsets", "offsets estimated")
            if not err.get("identified", True):
                lines.append(f"payload from {name} ({how}): not identified: {err['reason']}")
                continue
            com = (f"centre of mass across gravity error "
                   f"{err['com_across_gravity_error_mm']:.1f} mm (along gravity not "
                   "identified: static motion)" if "com_across_gravity_error_mm" in err
                   else f"centre of mass error {err['com_error_mm']:.1f} mm")
            lines.append(f"payload from {name} ({how}): mass {err['mass_kg']:.4f} kg "
                         f"(error {err['mass_error_pct']:.2f} %), {com}")
        lines += [f"note: {n}" for n in self.info.get("notes", [])]
        for name, run in self.online.items():
            lines += ["", f"online identification, {name}:", run.running(every_s=1.0),
                      run.summary()]
        return "\n".join(lines)


def check_models(effort: Any, wrench: Any, *, robot_hash: str, dataset: str, seed: int
                 ) -> None:
    """Refuse models that do not fit the live run, with the reason.

    Args:
        effort, wrench: loaded :class:`~torch_payload.lightning.GPModule` s.
        robot_hash: the hash of the robot description the live run simulates.
        dataset, seed: the live trajectories' kind and seed.
    """
    if tuple(wrench.feature_set.targets) != tuple(WRENCH_COLUMNS):
        raise ValueError(f"--wrench: expected a model predicting {WRENCH_COLUMNS}, got one "
                         f"predicting {list(wrench.feature_set.targets)}; swapped --effort "
                         "and --wrench?")
    if not set(effort.feature_set.targets) <= set(EFFORT_COLUMNS):
        raise ValueError(f"--effort: expected a model predicting efforts, got one predicting "
                         f"{list(effort.feature_set.targets)}")
    for flag, model in (("--effort", effort), ("--wrench", wrench)):
        if model.robot_hash is not None and model.robot_hash != robot_hash:
            raise ValueError(f"{flag}: the model was trained on another robot description "
                             f"(hash {model.robot_hash[:12]}...) than the live run's "
                             f"({robot_hash[:12]}...); pass the --robot it was trained on")
        data = getattr(model, "data_summary", None) or {}
        kinds, seeds = data.get("kinds", []), data.get("dataset_seeds", [])
        for kind, s in zip(kinds, seeds, strict=False):
            if kind == dataset and s == seed:
                raise ValueError(f"--seed: {seed} is a seed of the {flag[2:]} model's "
                                 f"training data ({kind}); live trajectories must be new: "
                                 "pick another seed")


def _percentiles(times_s: list[float]) -> dict[str, float]:
    a = np.asarray(times_s) * 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "mean": float(a.mean()), "n": float(len(a))}


def _as_metrics(pred: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    m = regression_metrics(pred, target)
    return {k: m.average(k) for k in ("mae", "mse", "rmse", "r2")}


def _recorded_regressor(ds: Dataset, urdf: str, frames: tuple[str, str]) -> torch.Tensor:
    """The Newton–Euler regressor ``(N, 6, 10)`` of the recorded q, qd, qdd (what a user
    has: with ``--noise realistic`` qdd is the logger's difference of the noisy qd)."""
    from torch_payload.usecases.identify import _sensor_kinematics

    T = ds.tensors()
    s = _sensor_kinematics(urdf, *frames)(T["q"], T["qd"], T["qdd"])
    return regressor(s.w, s.al, s.a, s.g)


def payload_from_isolated(
    isolated: torch.Tensor,
    ds: Dataset,
    *,
    offsets: bool,
    robot: str | Path | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
) -> Any:
    """The payload from an isolated wrench by the batch F/T route.

    :func:`torch_payload.usecases.identify.identify_payload` on ``ds`` with its wrench
    replaced by ``isolated`` (nothing left to subtract: the body is the payload): the
    zero-phase parallel filtering of the rows and measurements, the verdict on the motion
    (a recording that barely turns the sensor is named static: only the mass and the
    centre of mass across gravity are identified) and its notes.

    Args:
        isolated: ``(N, 6)`` [N, N m] the isolated wrench, MF, rows of ``ds``.
        ds: the live recording (its q, qd, qdd as recorded).
        offsets: also estimate six constant F/T offsets (unknown sensor zero); ``False``
            once a tare has zeroed them (known).

    Returns:
        the :class:`~torch_payload.usecases.identify.Identified`.

    Raises:
        IdentificationError: offsets unknown and a motion that does not separate them
            (the message says so and what to do).
    """
    from torch_payload.usecases.identify import identify_payload

    frame = ds.frame.copy()
    frame[list(WRENCH_COLUMNS)] = isolated.to(torch.float64).cpu().numpy()
    meta = dataclasses.replace(ds.metadata, phi_payload=None)
    return identify_payload(Dataset(frame, meta), offsets=offsets, robot=robot,
                            base_frame=base_frame, sensor_frame=sensor_frame)


def _ols_payload(isolated: torch.Tensor, Y: torch.Tensor, *, offsets: bool
                 ) -> InertialParameters:
    """Plain OLS of an isolated wrench on the unfiltered regressor ``Y: (N, 6, 10)``, with or
    without offsets (what ``live`` did before it knew the tare's offsets; kept to compare)."""
    from torch_payload.rigid_body.identification import identify

    return identify(Y, isolated.to(torch.float64), offsets=offsets).parameters


def stream(serial: SerialPredictor, baseline: NewtonEulerPredictor, sensors: torch.Tensor,
           *, inputs: CausalInputs | None = None,
           trajectory_id: np.ndarray | None = None) -> dict[str, Any]:
    """Feed ``sensors: (N, 30)`` one row at a time to both predictors.

    Args:
        inputs: the GPs' input preprocessing built sample by sample
            (:meth:`InputPreprocessing.stream
            <torch_payload.models.features.InputPreprocessing.stream>`, the one their
            training data had), restarted where ``trajectory_id: (N,)`` changes; its cost
            is in the serial latency. ``None``: the recorded columns. The Newton–Euler
            baseline always gets the recorded row.

    Returns the stacked predictions (``serial_wrench``, ``serial_isolated``,
    ``serial_effort``, ``ne_wrench``, ``ne_isolated``: (N, 6)) and the per-call times.

    The loop runs on one torch thread (:func:`~torch_payload.models.fast.num_threads`; the
    caller's count is restored after): one sample is too little work to share, and
    switching the count per call (the predictor does so for one row) between calls that run
    on the default count cost tens of milliseconds at p99 on a loaded machine.
    """
    out: dict[str, list[torch.Tensor]] = {k: [] for k in (
        "serial_wrench", "serial_isolated", "serial_effort", "ne_wrench", "ne_isolated")}
    t_serial, t_ne = [], []
    n = len(sensors)
    tid = np.zeros(n, dtype=np.int64) if trajectory_id is None else np.asarray(trajectory_id)
    new = np.r_[True, tid[1:] != tid[:-1]] if n else np.zeros(0, dtype=bool)
    with torch.no_grad(), num_threads(1):
        for i, row in enumerate(sensors):
            x = row[None]
            t0 = time.perf_counter()
            if inputs is not None:
                if new[i]:
                    inputs.start()
                p = serial(inputs(x), variance=False)
            else:
                p = serial(x, variance=False)
            t1 = time.perf_counter()
            b = baseline(x)
            t2 = time.perf_counter()
            t_serial.append(t1 - t0)
            t_ne.append(t2 - t1)
            out["serial_wrench"].append(p.wrench[0])
            out["serial_isolated"].append(p.isolated[0])
            assert p.effort is not None
            out["serial_effort"].append(p.effort[0])
            out["ne_wrench"].append(b.wrench[0])
            out["ne_isolated"].append(b.isolated[0])
    result: dict[str, Any] = {k: torch.stack(v) for k, v in out.items()}
    result["t_serial"], result["t_ne"] = t_serial, t_ne
    return result


def run_live(
    effort_ckpt: str | Path,
    wrench_ckpt: str | Path,
    *,
    dataset: str = "cartesian",
    trajectories: int = 100,
    seed: int = 1,
    payload: str = "none",
    noise: str = "none",
    plant: str = "nominal",
    plant_seed: int = 0,
    robot: str | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
    out_dir: str | Path = "data/live",
    progress: bool = True,
    calibration_s: float = 20.0,
    tare: str = "rest",
    identify: bool = False,
) -> LiveResult:
    """Run the live evaluation (module docstring) and write ``live.json`` + ``live.png``.

    ``calibration_s`` is the length of the gripper-only excitation from which the
    baseline's gripper phi is identified.

    ``tare="rest"`` (the default) re-zeroes the F/T sensor at each live trajectory's
    starting rest against that gripper (:mod:`torch_payload.usecases.tare`; with a payload,
    from a gripper-only run of the same trajectories, the rest before the grasp); a
    trajectory without a rest is refused (``ValueError``) with what to do. The offsets are
    then *known* (zero): the payload from each isolated wrench and, with ``identify``, the
    online estimators (F/T route and GP route) do not estimate them again
    (:data:`KNOWN_OFFSET_STD`); the notes say so. ``tare="none"`` keeps the recorded wrench
    and estimates the offsets, and the notes say when the motion cannot separate them from
    the payload's mass and centre of mass (a Cartesian path hardly turns the sensor). The
    wrench model should be trained on data re-zeroed the same way (``torch-payload tare``);
    where its training summary shows otherwise, a note says so.

    The isolation is judged against the payload's exact wrench: with ``noise`` other than
    ``none``, from the simulator's noise-free twin of the run (same trajectories, seed and
    plant; the noise is added after the simulation, so the motion is the same), not from
    the recorded, differentiated qdd. ``info["isolation_rmse"]`` gives force [N] and torque
    [N m] RMSE apart (each the RMS over its three axes).

    ``identify=True`` adds the online identification over the live stream (module
    docstring; :attr:`LiveResult.online`).
    """
    if tare not in TARES:
        raise ValueError(f"--tare: expected none or rest, got {tare!r}")
    from torch_payload.lightning import EffortGP, WrenchGP
    from torch_payload.sim import GenerationConfig, RobotDescription, generate_dataset
    from torch_payload.usecases.identify import (
        OFFSET_MAX_INFLATION,
        _offset_inflation,
        identify_payload,
    )

    robot_desc = RobotDescription.load(robot)
    effort = EffortGP.load_from_checkpoint(str(effort_ckpt))
    wrench = WrenchGP.load_from_checkpoint(str(wrench_ckpt))
    check_models(effort, wrench, robot_hash=robot_desc.sha256, dataset=dataset, seed=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    common: dict[str, Any] = {"plant": plant, "plant_seed": plant_seed, "robot": robot}
    tag = f"{dataset}_s{seed}_n{trajectories}_{plant}{plant_seed}"
    pay = "".join(c if c.isalnum() else "_" for c in payload)[:60]

    def simulate(what: str, noise_: str, payload_: str) -> Path:
        path = out / f"live_{tag}_{noise_}_{what}.parquet"
        generate_dataset(GenerationConfig(dataset=dataset, trajectories=trajectories, seed=seed,
                                          payload=payload_, noise=noise_, **common), path,
                         progress=progress and what == pay)
        return path

    live_path = simulate(pay, noise, payload)
    cal_path = out / f"calibration_{plant}{plant_seed}_{noise}_{calibration_s:g}s.parquet"
    if not cal_path.exists():
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1,
                                          seed=10_000 + seed, excitation_duration=calibration_s,
                                          noise=noise, **common), cal_path, progress=False)
    frames = (base_frame, sensor_frame)
    phi_gripper = identify_payload(cal_path, robot=robot, base_frame=base_frame,
                                   sensor_frame=sensor_frame).parameters
    ds = read_dataset(live_path)
    notes: list[str] = []
    offsets_known = tare == "rest"
    if offsets_known:
        from torch_payload.usecases.tare import tare_at_rest

        rest_from = None
        if payload != "none":
            rest_from = read_dataset(simulate("gripper_only", noise, "none"))
        try:
            ds = tare_at_rest(ds, phi_gripper, offsets_from=rest_from, robot=robot,
                              base_frame=base_frame, sensor_frame=sensor_frame)
        except ValueError as err:
            raise ValueError(f"--tare rest (the default): {err}; pass --tare none to run "
                             "without re-zeroing (the F/T offsets are then estimated)") from err
        notes.append("F/T sensor re-zeroed at each trajectory's starting rest (--tare rest): "
                     "the offsets are known (zero) and not estimated again, neither in the "
                     "payload from the isolated wrench nor online")
    notes += _training_tare_notes(wrench, tare, noise)
    urdf_text = robot_desc.text
    serial = SerialPredictor(effort.gp, wrench.gp).precompute(variance=False)
    baseline = NewtonEulerPredictor(phi_gripper.phi, urdf_text, base_frame=base_frame,
                                    sensor_frame=sensor_frame)
    sensors = torch.from_numpy(ds.frame[SENSOR_COLUMNS].to_numpy(dtype=np.float64, copy=True))
    prep = _input_preprocessing(effort, wrench)
    res = stream(serial, baseline, sensors,
                 inputs=prep.stream(ds.metadata.sample_rate_hz),
                 trajectory_id=ds.frame["trajectory_id"].to_numpy())
    if prep.kind != "recorded":
        notes.append(f"GP inputs built causally, sample by sample, as in training: qdd from "
                     f"the backward difference of qd, low-passed at {prep.cutoff_hz} Hz "
                     "(the baseline gets the recorded qdd)")

    T = ds.tensors()
    Y = _recorded_regressor(ds, urdf_text, frames)
    inflation = _offset_inflation(Y)
    separated = inflation <= OFFSET_MAX_INFLATION
    motion = (f"the motion {'separates' if separated else 'does not separate'} F/T offsets "
              f"from the payload's mass and centre of mass (freeing them inflates the std of "
              f"m, m c {inflation:.0f}x; at most {OFFSET_MAX_INFLATION:g}x counts as "
              "separated)")
    if offsets_known:
        notes.append(f"{motion}; with the tare they are not unknowns")
    elif not separated:
        notes.append(f"{motion}: with the offsets unknown, the mass and centre of mass from "
                     "the isolated wrench (and online) are not identified by this motion; "
                     "re-zero at rest (--tare rest, the default) or turn the sensor against "
                     "gravity (an excitation)")
    else:
        notes.append(motion)
    truth_source = "the recorded signals (noise-free)"
    if ds.metadata.phi_payload is not None:
        if noise == "none":
            Y_exact = Y
        else:
            twin = read_dataset(simulate(pay, "none", payload))
            if len(twin.frame) != len(ds.frame):
                raise RuntimeError(f"the noise-free twin of the live run has {len(twin.frame)} "
                                   f"samples, the run {len(ds.frame)}: not the same motion")
            Y_exact = _recorded_regressor(twin, urdf_text, frames)
            truth_source = "the noise-free twin of the run (exact)"
        truth_payload = Y_exact @ torch.tensor(ds.metadata.phi_payload, dtype=torch.float64)
    else:
        truth_payload = torch.zeros_like(T["wrench"])
        truth_source = "zero (no payload)"
    gripper_wrench = T["wrench"] - truth_payload
    metrics = {
        "effort (serial, 1st model)": _as_metrics(res["serial_effort"], T["effort"]),
        "wrench (serial)": _as_metrics(res["serial_wrench"].to(gripper_wrench),
                                       gripper_wrench),
        "wrench (Newton-Euler)": _as_metrics(res["ne_wrench"], gripper_wrench),
        "isolation (serial)": _as_metrics(res["serial_isolated"].to(truth_payload),
                                          truth_payload),
        "isolation (Newton-Euler)": _as_metrics(res["ne_isolated"], truth_payload),
    }
    per_joint = _effort_per_joint(res["serial_effort"].to(T["effort"]), T["effort"], ds)
    iso_rmse = {}
    for name, key in (("serial", "serial_isolated"), ("Newton-Euler", "ne_isolated")):
        rms = (res[key].to(truth_payload) - truth_payload).pow(2).mean(0).sqrt()
        iso_rmse[name] = {"force_rmse_N": float(rms[:3].norm() / np.sqrt(3)),
                          "torque_rmse_Nm": float(rms[3:].norm() / np.sqrt(3)),
                          "per_axis": rms.tolist()}
    result = LiveResult(
        metrics=metrics,
        latency_ms={"serial": _percentiles(res["t_serial"]),
                    "Newton-Euler": _percentiles(res["t_ne"])},
        info={"dataset": dataset, "trajectories": trajectories, "seed": seed,
              "payload": payload, "noise": noise, "plant": plant, "plant_seed": plant_seed,
              "samples": len(sensors), "effort_ckpt": str(effort_ckpt), "tare": tare,
              "wrench_ckpt": str(wrench_ckpt), "isolation_rmse": iso_rmse,
              "isolation_truth": truth_source, "offsets_known": offsets_known,
              "offset_std_inflation": inflation, "offsets_separated_by_motion": separated,
              "threads": 1, "input_preprocessing": prep.to_dict(),
              "effort_per_joint": per_joint,
              "phi_gripper_identified": phi_gripper.phi.tolist(),
              "notes": notes,
              "note": "effort metrics compare the gripper-only effort model with the "
                      "measured effort, which contains the payload when there is one"},
    )
    if ds.metadata.phi_payload is not None:
        from torch_payload.rigid_body.identification import IdentificationError

        truth = InertialParameters(torch.tensor(ds.metadata.phi_payload, dtype=torch.float64))

        def scored(est: InertialParameters, gravity: Any = None) -> dict[str, Any]:
            d_com = est.com - truth.com
            out_: dict[str, Any] = {
                "mass_kg": float(est.mass),
                "mass_error_pct": float(100 * abs(est.mass - truth.mass) / truth.mass),
                "com_error_mm": float(1000 * torch.linalg.vector_norm(d_com))}
            if gravity is not None:  # static: what is identified is across gravity
                u = torch.tensor(gravity, dtype=torch.float64)
                across = d_com - (d_com @ u) * u
                out_["com_across_gravity_error_mm"] = float(1000 * across.norm())
            return out_

        for name, key in (("serial", "serial_isolated"), ("Newton-Euler", "ne_isolated")):
            entry: dict[str, Any]
            try:
                found = payload_from_isolated(res[key], ds, offsets=not offsets_known,
                                              robot=robot, base_frame=base_frame,
                                              sensor_frame=sensor_frame)
            except IdentificationError as err:
                entry = {"identified": False, "reason": str(err)}
            else:
                static = bool(found.static) and found.motion is not None
                entry = scored(found.parameters,
                               found.motion.gravity_dir if static else None)
                entry.update(identified=True, static=static, notes=list(found.notes))
            entry["offsets"] = "offsets known (tare)" if offsets_known else "offsets estimated"
            # the plain OLS with the offsets estimated again (what live did before), to compare
            entry["ols_offsets_estimated"] = scored(_ols_payload(res[key], Y, offsets=True))
            result.payload_identified[name] = entry
    if identify:
        result.online = _online(ds, res["serial_isolated"], cal_path, robot, frames,
                                offsets_known=offsets_known, motion_note=notes[-1])
    from torch_payload.datasets.io import write_atomically

    text = json.dumps(result.to_dict(), indent=1).encode()
    write_atomically(out / "live.json", lambda f: f.write(text))
    _figure(ds, res, truth_payload, out / "live.png")
    return result


def _effort_per_joint(pred: torch.Tensor, measured: torch.Tensor, ds: Dataset
                      ) -> list[dict[str, float | None]]:
    """Per joint: the effort model's RMSE [N m] and R^2 against the measured effort, beside
    the recording's effort noise std (its noise model, ``extra["noise"]``) and the R^2
    that noise allows, :math:`1 - \\sigma^2 / \\mathrm{var}(\\tau)` (a perfect model of the
    noise-free effort scores that, not 1); ``None`` where the noise is unknown."""
    noise = (ds.metadata.extra.get("noise") or {}).get("effort_std")
    err = (pred - measured).pow(2).mean(0).sqrt()
    var = measured.var(0, correction=0)
    r2 = 1 - (pred - measured).pow(2).mean(0) / var.clamp_min(1e-300)
    out: list[dict[str, float | None]] = []
    for j in range(measured.shape[1]):
        sd = None if noise is None else float(noise[j])
        out.append({"rmse_Nm": float(err[j]), "r2": float(r2[j]), "noise_std_Nm": sd,
                    "rmse_over_noise": None if not sd else float(err[j]) / sd,
                    "r2_ceiling": None if sd is None else float(1 - sd**2 / var[j])})
    return out


def _input_preprocessing(effort: Any, wrench: Any) -> InputPreprocessing:
    """The input preprocessing both GPs were trained with (their checkpoints' data
    summaries; one that predates the record: the recorded columns)."""
    preps = [InputPreprocessing.from_dict((getattr(m, "data_summary", None) or {})
                                          .get("input_preprocessing")) for m in (effort, wrench)]
    if preps[0] != preps[1]:
        raise ValueError(f"--effort, --wrench: the models' inputs were built differently "
                         f"({preps[0].to_dict()} and {preps[1].to_dict()}); in series they "
                         "read the same sample: train both with the same input_preprocessing")
    return preps[0]


def _training_tare_notes(wrench: Any, tare: str, noise: str) -> list[str]:
    """A note where the wrench model's training data was re-zeroed otherwise than the live
    run (from its checkpoint's data summary; older checkpoints do not record it)."""
    data = getattr(wrench, "data_summary", None) or {}
    tared, noises = data.get("ft_tared"), data.get("noise_models")
    if tared is None or noises is None:
        return []
    raw = [n for n, t in zip(noises, tared, strict=False) if n != "none" and not t]
    if tare == "rest" and raw:
        return ["the wrench model was trained on F/T data with sensor offsets (noise "
                f"{raw[0]}, not re-zeroed); the live run is re-zeroed: train it on data "
                "re-zeroed at rest (torch-payload tare) or its offset stays in the isolation"]
    if tare == "none" and noise != "none" and any(tared):
        return ["the wrench model was trained on re-zeroed F/T data, the live run is not "
                "(--tare none): the sensor's offset stays in the isolation"]
    return []


def _online(ds: Dataset, isolated: torch.Tensor, cal_path: Path, robot: str | None,
            frames: tuple[str, str], *, offsets_known: bool, motion_note: str
            ) -> dict[str, Any]:
    """The online estimator over the live stream: the F/T route with the calibrated gripper,
    and the GP-isolated payload wrench (the wrench column replaced by it, no gripper left to
    subtract). F/T offsets: known (fixed at zero by :data:`KNOWN_OFFSET_STD`) after a tare,
    else unknowns (the GPs' own offset is a mean of their training data's)."""
    from torch_payload.rigid_body.recursive import PHI_PRIOR_STD
    from torch_payload.usecases.online import calibrate, run_online

    base_frame, sensor_frame = frames
    kw: dict[str, Any] = {"robot": robot, "base_frame": base_frame,
                          "sensor_frame": sensor_frame}
    if offsets_known:
        kw["prior_std"] = list(PHI_PRIOR_STD) + list(KNOWN_OFFSET_STD)
    cal = calibrate(cal_path, effort=False, **{k: kw[k] for k in ("robot", "base_frame",
                                                                  "sensor_frame")})
    frame = ds.frame.copy()
    frame[list(WRENCH_COLUMNS)] = isolated.to(torch.float64).numpy()
    iso = Dataset(frame, ds.metadata)
    nothing = InertialParameters(torch.zeros(10, dtype=torch.float64))
    runs = {
        "F/T, calibrated gripper subtracted": run_online(ds, calibration=cal, **kw),
        "the GP-isolated payload wrench (std without the GPs' error)": run_online(
            iso, calibration=cal, phi_gripper=nothing, **kw),
    }
    what = ("F/T offsets known after the tare: fixed at zero (prior std "
            f"{KNOWN_OFFSET_STD[0]:g} N, {KNOWN_OFFSET_STD[3]:g} N m), not estimated"
            if offsets_known else "F/T offsets estimated (no tare)")
    for run in runs.values():
        run.notes += [what, motion_note]
    return runs


def _figure(ds: Dataset, res: dict[str, Any], truth: torch.Tensor, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = ds.frame["trajectory_id"].to_numpy() == ds.trajectory_ids()[0]
    t = ds.frame["t"].to_numpy()[first]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for j, ax in enumerate(axes.ravel()):
        ax.plot(t, truth[first, j].numpy(), "k", lw=1.5, label="truth")
        ax.plot(t, res["serial_isolated"][first, j].numpy(), label="GP effort -> GP wrench")
        ax.plot(t, res["ne_isolated"][first, j].numpy(), "--", label="Newton-Euler")
        ax.set_title(f"isolated {WRENCH_COLUMNS[j]} [{'N' if j < 3 else 'N m'}]")
    axes[1, 0].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    from torch_payload.datasets.io import write_atomically

    write_atomically(path, lambda f: fig.savefig(f, dpi=80, format="png"), durable=False)
    plt.close(fig)
