r"""Replay of a recording through an effort model, sample by sample, as the robot would run it.

    torch-payload replay --effort EFFORT.ckpt --data run.parquet [--out-dir data/replay] \\
        [--stream-parquet] [--trajectory K] [--gain-std S] [--rank R | --rank full]

The learned route of a robot without an F/T sensor (issue 17): an
:class:`~torch_payload.lightning.EffortGP` of the robot alone, and a recording (a Parquet
written by ``torch-payload import``; effort-only, ``--no-wrench``, is what it needs). Every
row of the recording, in time order, is given to the model alone, one call per sample
(:func:`stream_efforts`), as a controller would call it while the robot moves; each call
returns the predicted efforts and their std, and the payload's joint torques are

.. math:: \tau_{p}(t) = \tau_{measured}(t) - \hat\tau_{robot}(t)

(the study's serial isolation, for efforts). The model runs as it would be deployed
(:class:`EffortStreamPredictor`: the GP as :func:`~torch_payload.models.export.deploy_gp`
builds it, the TorchScript of the exported file, its mean the fast path's in float64 and
its variance the bounded rank-r float32 form, never below the exact one; a physics prior
by the compiled straight-line recursions; one torch thread, Python's garbage collector
paused), the same effort half as ``live``'s :class:`~torch_payload.usecases.live.LivePredictor`.
Each call's wall time and thread CPU time are kept (p50/p99). A model built with causal
inputs (``--data.input_preprocessing causal`` or ``parallel``) gets them rebuilt sample by
sample, as in training; under ``parallel`` (every signal, the efforts too, through one causal
low-pass) the model predicts the filtered effort, so the isolated torque is the filtered
measured effort from the same stream minus it, and the payload is fitted on the recording
filtered the same way.

At the end the payload (mass, first moment, centre of mass and their std) is identified
from the streamed isolated torques of one trajectory (the longest, or ``trajectory_id``) by
:func:`~torch_payload.usecases.effort_isolation.isolate_payload`, whose std sums the noise
(Newey–West), the drive gains (``gain_std``; by default as ``identify`` sets it from the
import's record) and the GP's calibrated error correlated as its posterior says. For that
error the model's exact variance is computed in one batch once the run is over: the
streamed std is the deployed bound, never below the exact one but far above it where the
rank is far below the inducing points (on the real UR10e, rank 32 of 256, it put the
payload's std at 1.11 kg against 0.26 kg), which would drown the payload's std.

Why a module of its own and not ``live``: ``live`` simulates new trajectories and runs the
serial pair (effort -> wrench) beside a Newton–Euler baseline; a replay reads a recording
and needs no simulator, wrench model or F/T sensor. What they share (the compiled prior,
the paused collector, the percentiles) is imported from :mod:`~torch_payload.usecases.live`.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from torch_payload._validation import check_shape
from torch_payload.datasets import (
    EFFORT_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    Dataset,
    read_dataset,
)
from torch_payload.models.export import DEFAULT_RANK
from torch_payload.models.fast import num_threads, threads_for_rows
from torch_payload.models.features import CausalInputs, InputPreprocessing
from torch_payload.usecases.effort_isolation import DEFAULT_CUTOFF_HZ

__all__ = [
    "REPLAY_JSON",
    "STREAM_PARQUET",
    "EffortStreamPredictor",
    "ReplayResult",
    "check_effort_model",
    "replay_recording",
    "stream_efforts",
]

#: The file names written into ``out_dir``.
REPLAY_JSON = "replay.json"
STREAM_PARQUET = "replay_stream.parquet"


class EffortStreamPredictor:
    """An effort GP as a robot runs it, one sample per call: the GP's part as the
    deployable file's TorchScript (:func:`~torch_payload.models.export.deploy_gp` of the
    model without its physics prior: kernel row, mean, bounded rank-``rank`` float32
    variance), the prior by the compiled straight-line recursions
    (:class:`~torch_payload.usecases.live.LivePredictor`'s effort half, the same code)
    added to the mean.

    A prior only shifts the mean, so the variance is the deployed one: never below the
    exact one (but for the float32 factors' rounding,
    :data:`~torch_payload.models.export.VARIANCE_RTOL`); ``rank=None`` makes it exact.

    Args:
        gp: the fitted :class:`~torch_payload.models.GPPredictor` (``EffortGP.gp``).
        rank: variance rank per output (at most the model's inducing points: a smaller
            model gets its count, its variance then exact), or ``None`` (exact).

    Call it with ``x: (*batch, D)`` (physical units, columns ``feature_set.inputs``);
    returns ``mean, var``: ``(*batch, T)`` float64 [N m], [N m]^2 (observation noise and
    the std's recalibration included). A call of one row runs on one thread.
    """

    def __init__(self, gp: Any, *, rank: int | None = DEFAULT_RANK) -> None:
        from torch_payload.models.export import deploy_gp
        from torch_payload.usecases.live import FastPrior

        m = int(gp.svgp.num_inducing)
        bare = gp
        if gp.prior is not None:
            bare = copy.deepcopy(gp)
            bare.prior = None
        rank = None if rank is None else min(rank, m)
        self.deployed = deploy_gp(bare, rank=rank, name="--effort")
        self._module = self.deployed.module
        self._prior = None if gp.prior is None else FastPrior(gp.prior)
        self.feature_set = gp.feature_set
        #: what runs, for the records
        self.info = {"predictor": "deployed TorchScript GP (models.export.deploy_gp)"
                                  + (", physics prior by compiled straight-line code "
                                     "(FastChain)" if gp.prior is not None else ""),
                     "variance_rank": rank, "num_inducing": m,
                     "variance_factor_dtype": None if rank is None else "float32",
                     "prior": getattr(gp, "prior_name", None)}

    @torch.no_grad()
    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d = self.feature_set.input_dim
        check_shape("x", x, (d,))
        batch = x.shape[:-1]
        flat = x.reshape(-1, d).to(torch.float64)
        with threads_for_rows(len(flat)):
            mean, var = self._module(flat, True)
            if self._prior is not None:
                mean = mean + torch.from_numpy(self._prior(flat.numpy()))
        t = self.feature_set.num_tasks
        return mean.reshape(*batch, t), var.reshape(*batch, t)


def check_effort_model(model: Any, ds: Dataset, *, data_name: str = "--data") -> None:
    """Refuse an effort model that does not fit the recording, with the reason (one line,
    naming the input).

    Args:
        model: a loaded :class:`~torch_payload.lightning.EffortGP`.
        ds: the recording.
        data_name: how the recording is named in the message.

    Raises:
        ValueError: a model that predicts other targets than efforts, one trained on
            another robot description (its or its prior's hash against the recording's
            ``robot_hash``), or a recording without the model's input or target columns
            (absent, or imported without a source: ``--no-wrench`` zeros).
    """
    fs = model.feature_set
    if not set(fs.targets) <= set(EFFORT_COLUMNS):
        raise ValueError(f"--effort: expected a model predicting efforts, got one predicting "
                         f"{list(fs.targets)}")
    prior = getattr(model.gp, "prior", None)
    for what, h in (("the model", model.robot_hash),
                    ("its physics prior", None if prior is None else prior.robot_hash)):
        if h is not None and h != ds.metadata.robot_hash:
            raise ValueError(f"{data_name}: recorded on robot description "
                             f"{ds.metadata.robot_hash[:12]}..., but {what} was trained on "
                             f"{h[:12]}...; a GP does not transfer between robots: replay a "
                             "recording of the robot the model was trained on")
    from torch_payload.datasets import WRENCH_COLUMNS
    from torch_payload.usecases._inputs import lacks_signal

    need = list(dict.fromkeys([*fs.inputs, *fs.targets, "trajectory_id", "t"]))
    missing = [c for c in need if c not in ds.frame.columns]
    # an import without a source has the columns, as zeros (--no-wrench, --effort none)
    for signal, cols in (("wrench", WRENCH_COLUMNS), ("effort", EFFORT_COLUMNS)):
        if lacks_signal(ds, signal):
            missing += [c for c in need if c in cols and c not in missing]
    if missing:
        raise ValueError(f"{data_name}: lacks the column(s) {missing} that the effort model "
                         f"reads ({fs.describe()}; imported without them or absent); replay a "
                         "recording that has them, or a model trained without them")


def stream_efforts(predictor: Any, rows: torch.Tensor, *, input_index: torch.Tensor | None = None,
                   inputs: CausalInputs | None = None, trajectory_id: np.ndarray | None = None
                   ) -> dict[str, Any]:
    """Feed ``rows: (N, C)`` one at a time to ``predictor`` (an
    :class:`EffortStreamPredictor`, or anything mapping ``x: (1, D)`` to ``mean, var``).

    Args:
        rows: the recording's values, physical units, in time order.
        input_index: ``(D,)`` the model's input columns in ``rows``; ``None``: all of them.
        inputs: the model's causal input preprocessing over ``rows``' columns
            (:meth:`InputPreprocessing.stream
            <torch_payload.models.features.InputPreprocessing.stream>`), restarted where
            ``trajectory_id: (N,)`` changes; its cost is in the latency. ``None``: the
            recorded values.

    Returns:
        ``mean``, ``var``: ``(N, T)`` stacked per-sample predictions; with ``inputs``,
        ``built``: ``(N, C)`` the rows as ``inputs`` built them; and the per-call
        times [s]: ``t_wall`` (wall clock) and ``t_cpu`` (the thread's CPU time: the work
        alone; the wall time adds what the machine's other processes take from it).

    The loop runs on one torch thread, with Python's cyclic garbage collector paused, as
    :func:`torch_payload.usecases.live.stream` does (and for its reasons).
    """
    from torch_payload.usecases.live import _gc_paused

    n = len(rows)
    idx = None if input_index is None else torch.as_tensor(input_index)
    tid = np.zeros(n, dtype=np.int64) if trajectory_id is None else np.asarray(trajectory_id)
    new = np.r_[True, tid[1:] != tid[:-1]] if n else np.zeros(0, dtype=bool)
    means: list[torch.Tensor] = []
    variances: list[torch.Tensor] = []
    t_wall: list[float] = []
    t_cpu: list[float] = []
    built: list[torch.Tensor] = []
    cpu, wall = time.thread_time, time.perf_counter
    with torch.no_grad(), num_threads(1), _gc_paused():
        for i in range(n):
            row = rows[i:i + 1]
            c0 = cpu()
            t0 = wall()
            if inputs is not None:
                if new[i]:
                    inputs.start()
                row = inputs(row)
                built.append(row[0])
            mean, var = predictor(row if idx is None else row[:, idx])
            t1 = wall()
            t_cpu.append(cpu() - c0)
            t_wall.append(t1 - t0)
            means.append(mean[0])
            variances.append(var[0])
    t = int(getattr(getattr(predictor, "feature_set", None), "num_tasks", 0) or 0)
    empty = torch.zeros(0, t, dtype=torch.float64)
    out: dict[str, Any] = {"mean": torch.stack(means) if means else empty,
                           "var": torch.stack(variances) if variances else empty,
                           "t_wall": t_wall, "t_cpu": t_cpu}
    if built:
        out["built"] = torch.stack(built)
    return out


@dataclass
class ReplayResult:
    """What a replay measured (:meth:`to_dict` is the JSON).

    Attributes:
        stream: one row per sample: ``trajectory_id``, ``t``, and per joint
            ``effort_j`` (measured), ``effort_j_pred``, ``effort_j_std`` and
            ``effort_j_isolated`` (measured - predicted: the payload's torque) [N m], and
            ``latency_ms`` (the call's wall time).
        latency_ms: ``wall`` and ``thread CPU``: p50, p99, max, mean, n [ms].
        per_joint: per target: RMSE and R^2 of the prediction against the measurement
            (the robot-alone model's error on a payload-free recording; with a payload it
            holds the payload's torques), the mean predicted std, the fraction of samples
            within 2 std, and the rms of the isolated torque [N m].
        payload: :meth:`EffortIsolation.to_dict
            <torch_payload.usecases.effort_isolation.EffortIsolation.to_dict>` plus
            ``identified: True``, or ``identified: False`` and the ``reason``.
        info: the inputs, the predictor, the notes.
    """

    stream: pd.DataFrame
    latency_ms: dict[str, dict[str, float]]
    per_joint: dict[str, dict[str, float]]
    payload: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain values for strict JSON (an undefined number is ``None``)."""
        from torch_payload.usecases._inputs import json_safe

        return json_safe({"latency_ms": self.latency_ms, "per_joint": self.per_joint,
                          "payload": self.payload, "info": self.info})

    def table(self) -> str:
        """A short table: per joint, latency, payload."""
        lines = [f"{'joint':<10}{'RMSE N m':>10}{'R^2':>9}{'std N m':>10}{'in 2 std':>10}"
                 f"{'isolated rms':>14}"]
        for name, m in self.per_joint.items():
            lines.append(f"{name:<10}{m['rmse_Nm']:>10.4f}{m['r2']:>9.4f}"
                         f"{m['std_mean_Nm']:>10.4f}{m['within_2std']:>10.3f}"
                         f"{m['isolated_rms_Nm']:>14.4f}")
        n = int(self.latency_ms["wall"]["n"])
        for what, lat in self.latency_ms.items():
            lines.append(f"latency per sample ({what}, {n} samples): p50 {lat['p50']:.3f} ms, "
                         f"p99 {lat['p99']:.3f} ms, max {lat['max']:.3f} ms")
        p = self.payload
        if p.get("identified"):
            com = p.get("com_m")
            com_txt = ("centre of mass not defined (mass under 1 g)"
                       if com is None or any(c is None or not np.isfinite(c) for c in com)
                       else "centre of mass [" + ", ".join(
                           f"{1000 * c:.1f} +- {1000 * s:.1f}" for c, s in
                           zip(com, p["com_std_m"], strict=True)) + "] mm")
            lines.append(f"payload (trajectory {p['trajectory_id']}, {p['rows']} rows): mass "
                         f"{p['mass_kg']:.4f} +- {p['mass_std']:.4f} kg, {com_txt}")
        else:
            lines.append(f"payload: not identified: {p.get('reason')}")
        lines += [f"note: {note}" for note in self.info.get("notes", [])]
        return "\n".join(lines)


def _percentiles(times_s: list[float]) -> dict[str, float]:
    a = np.asarray(times_s, dtype=np.float64) * 1e3
    if not len(a):
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"),
                "mean": float("nan"), "n": 0.0}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mean": float(a.mean()), "n": float(len(a))}


def _chain(model: Any, ds: Dataset, robot: str | Path | None, base_frame: str,
           sensor_frame: str) -> Any:
    """The payload regressor of the recording's robot: the model's own physics prior where
    it has one, else the URDF ``robot`` (checked against the recording's hash)."""
    prior = getattr(model.gp, "prior", None)
    if prior is not None:
        return prior
    from torch_payload.description.paths import default_urdf_path
    from torch_payload.models import RigidBodyPrior, resolve_features

    path = Path(robot) if robot is not None else default_urdf_path()
    chain = RigidBodyPrior(resolve_features("effort"), path, base_frame=base_frame,
                           sensor_frame=sensor_frame)
    if chain.robot_hash is not None and chain.robot_hash != ds.metadata.robot_hash:
        flag = f"--robot {path}" if robot is not None else f"the shipped {path.name}"
        raise ValueError(f"{flag}: another robot description than the recording's "
                         f"({ds.metadata.robot_hash[:12]}...); the model has no physics prior, "
                         "so the payload's regressor comes from --robot: pass the URDF the "
                         "recording was made with")
    return chain


def replay_recording(
    effort_ckpt: str | Path,
    data: str | Path,
    *,
    out_dir: str | Path | None = "data/replay",
    stream_parquet: bool = False,
    trajectory_id: int | None = None,
    gain_std: float | None = None,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    rank: int | None = DEFAULT_RANK,
    robot: str | Path | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
) -> ReplayResult:
    """Replay ``data`` through the effort model of ``effort_ckpt`` (module doc).

    Args:
        effort_ckpt: an :class:`~torch_payload.lightning.EffortGP` checkpoint.
        data: the recording (Parquet; effort-only imports are fine).
        out_dir: where :data:`REPLAY_JSON` (and, with ``stream_parquet``,
            :data:`STREAM_PARQUET`, the per-sample stream) are written, each to a temporary
            name and renamed; ``None``: nothing written.
        trajectory_id: the trajectory whose isolated torques identify the payload; default
            the longest.
        gain_std: the drive gains' relative std in the payload's std; default as
            ``identify`` sets it from the recording's import record (5 % for the
            controller's constants, 0 for torques).
        cutoff_hz: the isolation's low-pass [Hz].
        rank: the deployed variance's rank (:class:`EffortStreamPredictor`), ``None``
            exact.
        robot, base_frame, sensor_frame: the URDF and chain of the payload regressor, for
            a model without a physics prior (one with a prior uses the prior's own).

    Returns:
        :class:`ReplayResult`.

    Raises:
        ValueError: naming the input (:class:`~torch_payload.lightning.checkpoint.
            CheckpointError` for a checkpoint of another kind, a refused recording,
            :func:`check_effort_model`, a ``trajectory_id`` not in it, a bad ``gain_std``).
        FileNotFoundError: a missing file.
    """
    from torch_payload.lightning import EffortGP
    from torch_payload.usecases.effort_isolation import isolate_payload
    from torch_payload.usecases.identify import gain_std_default

    if gain_std is not None and not (np.isfinite(gain_std) and gain_std >= 0):
        raise ValueError(f"--gain-std: expected a relative std >= 0, got {gain_std}")
    model = EffortGP.load_from_checkpoint(str(effort_ckpt))
    ds = read_dataset(Path(data))
    check_effort_model(model, ds, data_name=f"--data {data}")
    frame = ds.frame
    tid = frame["trajectory_id"].to_numpy()
    if trajectory_id is not None and trajectory_id not in set(tid.tolist()):
        raise ValueError(f"--trajectory {trajectory_id}: not in {data} (its trajectories: "
                         f"{sorted(set(tid.tolist()))[:10]})")
    chain = _chain(model, ds, robot, base_frame, sensor_frame)
    fs = model.feature_set
    prep = InputPreprocessing.from_dict(
        (getattr(model, "data_summary", None) or {}).get("input_preprocessing"))
    # the targets ride in the stream too: parallel filtering low-passes them with the inputs
    columns = list(dict.fromkeys([*fs.inputs, *QD_COLUMNS, *QDD_COLUMNS, *fs.targets]))
    rows = torch.from_numpy(frame[columns].to_numpy(np.float64, copy=True))
    index = torch.tensor([columns.index(c) for c in fs.inputs])
    predictor = EffortStreamPredictor(model.gp, rank=rank)
    res = stream_efforts(predictor, rows, input_index=index, trajectory_id=tid,
                         inputs=prep.stream(ds.metadata.sample_rate_hz, columns))
    mean, var = res["mean"], res["var"]
    measured = torch.from_numpy(frame[list(fs.targets)].to_numpy(np.float64, copy=True))
    if prep.filters_targets:  # the same filtered measurement the stream built
        measured = res["built"][:, [columns.index(c) for c in fs.targets]].to(measured)
    isolated = measured - mean
    std = var.clamp_min(0).sqrt()

    notes: list[str] = []
    if prep.kind != "recorded":
        notes.append(f"inputs built causally, sample by sample, as in training: "
                     f"{prep.describe()}")
    if prep.filters_targets:
        notes.append("the model predicts the filtered effort: RMSE, R^2 and the isolated "
                     "torques are against the measured effort through the same filter")
    if ds.metadata.phi_payload is not None:
        notes.append("the recording holds a payload: RMSE and R^2 measure the payload's "
                     "torques with the model's error, not the model alone")
    per_joint: dict[str, dict[str, float]] = {}
    var_y = measured.var(0, correction=0).clamp_min(1e-300)
    err = isolated
    for j, name in enumerate(fs.targets):
        per_joint[name] = {
            "rmse_Nm": float(err[:, j].square().mean().sqrt()),
            "r2": float(1 - err[:, j].square().mean() / var_y[j]),
            "std_mean_Nm": float(std[:, j].mean()),
            "within_2std": float((err[:, j].abs() <= 2 * std[:, j]).to(torch.float64).mean()),
            "isolated_rms_Nm": float(isolated[:, j].square().mean().sqrt()),
        }

    gstd = gain_std_default(ds) if gain_std is None else float(gain_std)
    payload: dict[str, Any]
    if list(fs.targets) != list(EFFORT_COLUMNS):
        payload = {"identified": False, "reason": f"the model predicts {list(fs.targets)}, "
                   "not the six joint efforts the payload's regressor needs"}
    else:
        # the streamed torques; the model's exact calibrated variance (batch, once the run
        # is over), not the deployed bound, which at rank r << M over-reports
        x_all = rows[:, index]
        data_fit = ds
        if prep.kind != "recorded":
            built = prep.apply(frame, ds.metadata.sample_rate_hz)
            x_all = torch.from_numpy(built[list(fs.inputs)].to_numpy(np.float64, copy=True))
            if prep.filters_targets:  # rows and efforts in phase with the filtered model
                data_fit = Dataset(built, ds.metadata)
        with torch.no_grad():
            _, var_exact = model.predict(x_all)
        try:
            iso = isolate_payload(data_fit, model, chain, cutoff_hz=cutoff_hz, gain_std=gstd,
                                  trajectory_id=trajectory_id, predicted=(mean, var_exact))
        except ValueError as exc:  # a trajectory too short for the filter's edges
            payload = {"identified": False, "reason": " ".join(str(exc).split())}
        else:
            payload = {"identified": True, **iso.to_dict(), "gain_std": gstd,
                       "cutoff_hz": cutoff_hz}
    notes.append("the payload from the streamed isolated torques; its std: Newey-West over "
                  f"the residuals, the drive gains ({gstd:g} relative per joint) and the GP's "
                  "calibrated error (its exact variance, computed once the run is over) "
                  "correlated as its posterior says (isolate_payload)")

    out = {"trajectory_id": tid, "t": frame["t"].to_numpy(np.float64)}
    for j, name in enumerate(fs.targets):
        out[name] = measured[:, j].numpy()
        out[f"{name}_pred"] = mean[:, j].numpy()
        out[f"{name}_std"] = std[:, j].numpy()
        out[f"{name}_isolated"] = isolated[:, j].numpy()
    out["latency_ms"] = np.asarray(res["t_wall"]) * 1e3
    stream_frame = pd.DataFrame(out)
    result = ReplayResult(
        stream=stream_frame,
        latency_ms={"wall": _percentiles(res["t_wall"]),
                    "thread CPU": _percentiles(res["t_cpu"])},
        per_joint=per_joint, payload=payload,
        info={"effort_ckpt": str(effort_ckpt), "data": str(data), "samples": len(rows),
              "trajectories": len(set(tid.tolist())),
              "sample_rate_hz": ds.metadata.sample_rate_hz,
              "threads": 1, "gc_paused": True, **predictor.info,
              "input_preprocessing": prep.to_dict(), "notes": notes})
    if out_dir is not None:
        _write(result, Path(out_dir), stream_parquet)
    return result


def _write(result: ReplayResult, folder: Path, stream_parquet: bool) -> None:
    """The JSON (and the stream's Parquet), each to a temporary name, then renamed."""
    from torch_payload.datasets.io import write_atomically

    folder.mkdir(parents=True, exist_ok=True)
    if stream_parquet:
        write_atomically(folder / STREAM_PARQUET,
                         lambda f: result.stream.to_parquet(f, index=False))
        result.info["stream_parquet"] = str(folder / STREAM_PARQUET)
    text = json.dumps(result.to_dict(), indent=1).encode()
    write_atomically(folder / REPLAY_JSON, lambda f: f.write(text))
