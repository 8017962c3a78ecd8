"""Live evaluation: new trajectories in the simulator, one sample at a time, as a robot would.

    torch-payload live --effort EFFORT.ckpt --wrench WRENCH.ckpt --dataset cartesian \\
        --trajectories 100 --seed 7 [--payload SPEC] [--noise realistic] [--plant perturbed] \\
        [--tare rest|none] [--identify]

The study's decisive test. New trajectories (a seed the models were not trained on) are
simulated; at every recorded sample the serial predictor gets that one sample (streaming,
the same timestamp for both models) and returns the predicted gripper wrench, its std and
the isolated payload wrench, with the wall time of each call. The predictor is
:class:`LivePredictor`: each GP as the deployable file of :mod:`torch_payload.models.export`
holds it (TorchScript; the mean the exact fast path's, float64; the variance the bounded
rank-32 float32 factor, whose std is never below the exact one), the physics prior of a
``rigid_body`` GP by the compiled straight-line recursions
(:class:`~torch_payload.kinematics.compiled.FastChain`) instead of a traced torch graph. The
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
and the per-sample loop runs on one torch thread with Python's cyclic garbage collector
paused (:func:`stream`); the latency p50/p99 printed is that loop's, input preprocessing
included. Under parallel filtering (``input_preprocessing="parallel"``: every signal, inputs
and targets, through one causal low-pass) the GPs predict the *filtered* effort and wrench,
so everything of theirs is scored on the recording through the same filter: the effort per
joint against the filtered measured effort, beside the raw noise, the filtered noise (raw
times :meth:`~torch_payload.models.features.InputPreprocessing.noise_gain`) and the R^2
ceiling that the filtered noise allows; the serial isolation (the filtered measured wrench
minus the prediction, from the same stream) against the same filter of the exact truth,
with the baseline's isolation through that filter beside it (``"Newton-Euler, same
filter"``, like with like); the payload from the serial isolation fitted on the filtered
recording, whose rows are then in phase with it.

With ``identify=True`` (``live --identify``) the online estimator
(:func:`torch_payload.usecases.online.run_online`) also runs over the live stream, sample by sample:
on the F/T route with the gripper calibrated on the gripper-only recording, and on the
serial GP's isolated payload wrench (the study's learned route: the GPs give the gripper's
wrench, the recursion identifies what is left). Its running estimate and the times until
the mass stayed within 2 % and 1 % and the centre of mass within 5 mm are printed and
saved. The GP route's std knows only the F/T sensor's noise, not the GPs' error, which is
smooth and goes into the estimate instead: it is not an uncertainty of that route. After the
tare the offsets are known there too (fixed at zero, :data:`KNOWN_OFFSET_STD`), and the
notes name the unknowns that the live motion does not separate from the others
(:func:`unseparated_unknowns`: on a Cartesian path, which holds the tool's orientation, the
centre of mass along gravity and the inertia).

The models do not act on the robot, so executing a trajectory and then streaming its
samples is the same as predicting while it runs; the samples are fed one by one all the
same, so that the latency is a controller's.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_payload._validation import check_shape
from torch_payload.datasets import (
    EFFORT_COLUMNS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
    Dataset,
    read_dataset,
)
from torch_payload.models import (
    NewtonEulerPredictor,
    SerialPredictor,
    WrenchPrediction,
    regression_metrics,
)
from torch_payload.models.export import DEFAULT_RANK, DeployedPredictor, RowGP
from torch_payload.models.fast import num_threads
from torch_payload.models.features import CausalInputs, InputPreprocessing
from torch_payload.rigid_body import InertialParameters, regressor

__all__ = [
    "KNOWN_OFFSET_STD",
    "PARAMETER_NAMES",
    "TARES",
    "FastPrior",
    "LivePredictor",
    "LiveResult",
    "check_models",
    "deployed_predictor",
    "payload_from_isolated",
    "run_live",
    "stream",
    "unseparated_unknowns",
]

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
#: The names of phi (DESIGN.md's order) and of the six F/T offsets, for the notes.
PARAMETER_NAMES: tuple[str, ...] = ("m", "m cx", "m cy", "m cz", "Jxx", "Jxy", "Jxz", "Jyy",
                                    "Jyz", "Jzz", "offset fx", "offset fy", "offset fz",
                                    "offset tx", "offset ty", "offset tz")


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
            if not e["noise_std_Nm"]:
                continue
            sd, sd_f = e["noise_std_Nm"], e.get("filtered_noise_std_Nm") or e["noise_std_Nm"]
            filt = ("" if sd_f == sd else
                    f", {e['rmse_over_filtered_noise']:.2f} x its filtered noise {sd_f:.3g} "
                    f"N m (target: the filtered effort)")
            lines.append(f"effort joint {j}: RMSE {e['rmse_Nm']:.3f} N m = "
                         f"{e['rmse_over_noise']:.2f} x its noise {sd:g} N m{filt};"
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
            why = ("static motion" if err.get("static") else
                   "the sensor does not turn against gravity")
            com = (f"centre of mass across gravity error "
                   f"{err['com_across_gravity_error_mm']:.1f} mm (along gravity not "
                   f"identified: {why})" if "com_across_gravity_error_mm" in err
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


def unseparated_unknowns(ds: Dataset, *, offsets_known: bool, robot: str | None = None,
                         base_frame: str = "base", sensor_frame: str = "ft_frame"
                         ) -> tuple[list[str], str, Any]:
    """Which unknowns of a wrench fit over ``ds`` its motion does not separate, from the
    batch F/T route's summary of the motion (:class:`~torch_payload.usecases.identify.Motion`,
    from the identification's low-passed signals and rows) and its thresholds:

    - the centre of mass along gravity, where the sensor does not turn against gravity
      (:attr:`Motion.rotates <torch_payload.usecases.identify.Motion.rotates>`: the same
      lever that separates the offsets from the weight; a Cartesian path holds the tool's
      orientation);
    - the inertia, where the sensor hardly rotates (rms angular velocity and acceleration
      below :data:`~torch_payload.usecases.identify.STATIC_ANG_VEL`,
      :data:`~torch_payload.usecases.identify.STATIC_ANG_ACCEL`);
    - with the offsets unknown (no tare) and a sensor that does not turn against gravity,
      the offsets, the mass and the centre of mass (they trade off).

    Args:
        ds: the live recording (its q, qd, qdd as recorded).
        offsets_known: the F/T offsets are known (a tare): not unknowns.

    Returns:
        the names of the unknowns not separated (:data:`PARAMETER_NAMES`, ``"m c along
        gravity"``), a one-line note that names them and why (or says that the motion
        separates every unknown), and the ``Motion``.
    """
    from torch_payload.description.paths import urdf_text
    from torch_payload.usecases.identify import (
        OFFSET_MAX_INFLATION,
        STATIC_ANG_ACCEL,
        STATIC_ANG_VEL,
        _batch_kinematics,
        _motion,
        _wrench_regressor,
        preprocess,
    )

    text = urdf_text(robot)
    sig = preprocess(ds, filtering="regressor")
    kin = _batch_kinematics(text, base_frame, sensor_frame)
    motion = _motion(kin, sig, sig.pending_cutoff_hz, _wrench_regressor(kin, sig))
    unknowns = "phi (the payload's 10 inertial parameters)" + (
        "" if offsets_known else " and the six F/T offsets")
    how = (f"the sensor turned {motion.tilt_deg:.1f} deg against gravity; rms angular "
           f"velocity {motion.ang_vel_rms:.2g} rad/s, angular acceleration "
           f"{motion.ang_accel_rms:.2g} rad/s^2, linear acceleration {motion.accel_rms:.2g} "
           "m/s^2")
    missing: list[str] = []
    why: list[str] = []
    if not motion.rotates:
        # the first moment along gravity shows in the torque through (m c) x (a - g): only
        # by turning the sensor against gravity, or by accelerations across it (~1 % of g
        # on a Cartesian path), the same lever that separates the offsets from the weight
        missing.append("m c along gravity")
        why.append("the sensor does not turn against gravity (offsets and the centre of mass "
                   "along gravity would inflate the std more than "
                   f"{OFFSET_MAX_INFLATION:g}x)")
    if motion.ang_vel_rms < STATIC_ANG_VEL and motion.ang_accel_rms < STATIC_ANG_ACCEL:
        missing += list(PARAMETER_NAMES[4:10])
        why.append("the sensor hardly rotates (below the static thresholds "
                   f"{STATIC_ANG_VEL:g} rad/s, {STATIC_ANG_ACCEL:g} rad/s^2): the inertia is "
                   "not seen")
    if not offsets_known and not motion.rotates:
        missing = ["m", "m cx", "m cy", "m cz", *missing, *PARAMETER_NAMES[10:]]
        why.append("with the offsets unknown they trade off against the mass and the centre "
                   "of mass")
    if not missing:
        return [], f"unknowns: {unknowns}; the motion separates all of them ({how})", motion
    note = (f"unknowns: {unknowns}; this motion does not separate {', '.join(missing)}: "
            f"{'; '.join(why)} ({how}); their estimate stays near its prior or trades off "
            "against the others; move the wrist through several orientations (an "
            "excitation) to identify them")
    return missing, note, motion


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


def deployed_predictor(effort_gp: Any, wrench_gp: Any, *, rank: int = DEFAULT_RANK
                       ) -> DeployedPredictor:
    """The serial predictor as one deployable file would run it: the TorchScript module of
    :func:`torch_payload.models.export.export_serial` (the mean the fast path's, float64;
    the variance the bounded rank-``rank`` float32 factor, never below the exact one, which
    the export checks on probe rows; a physics prior traced into the graph), built in
    memory (:func:`~torch_payload.models.export.deploy_serial`: the same module and record
    the file holds, nothing written to disk).

    Args:
        effort_gp, wrench_gp: the two fitted :class:`~torch_payload.models.GPPredictor`
            (``EffortGP.gp``, ``WrenchGP.gp``).
        rank: variance rank per output, at most the smaller model's inducing points (a
            smaller model gets that count: its variance is then exact).

    Returns:
        a :class:`~torch_payload.models.export.DeployedPredictor` over the 30
        :data:`~torch_payload.datasets.SENSOR_COLUMNS`.
    """
    from torch_payload.models.export import deploy_serial

    m = min(int(effort_gp.svgp.num_inducing), int(wrench_gp.svgp.num_inducing))
    return deploy_serial(SerialPredictor(effort_gp, wrench_gp), rank=min(rank, m))


class FastPrior:
    r"""A :class:`~torch_payload.models.prior.RigidBodyPrior`'s mean by the compiled
    straight-line recursions (:class:`~torch_payload.kinematics.compiled.FastChain` of the
    prior's own, calibrated, chain numbers): per row ``x: (B, D)`` -> ``(B, T)`` float64,

    .. math:: m_\tau = \tau_{rb} + I_{rotor} \ddot q + f_v \dot q
              + (f_c + \mu |\tau_{rb}|)\, s(\dot q) + o
              + \textstyle\sum_k c_k \tanh(\dot q / v_k), \qquad
              m_w = Y(\omega, \alpha, a - g)\, \phi_{gripper}

    (:meth:`RigidBodyPrior.physics <torch_payload.models.prior.RigidBodyPrior.physics>`;
    ``s`` is :func:`~torch_payload.kinematics.dynamics.coulomb_term`), tens of microseconds
    a sample where the traced torch graph takes about half a millisecond."""

    def __init__(self, prior: Any) -> None:
        from torch_payload.kinematics.compiled import FastChain

        self.chain = FastChain(prior)
        self.n = n = self.chain.n_joints
        self.kernel = self.chain.compile(
            lambda t, _: [*t.tau_rb, *(x for r in t.Y for x in r)], key="live_prior")

        def arr(name: str) -> np.ndarray:
            return getattr(prior, name).detach().cpu().to(torch.float64).numpy().copy()

        self.q, self.qd, self.qdd = (getattr(prior, k).tolist()
                                     for k in ("q_index", "qd_index", "qdd_index"))
        self.target = prior.target_index.tolist()
        self.rotor, self.damping = arr("rotor_inertia"), arr("damping")
        self.friction, self.mu, self.offset = (arr("friction"), arr("load_friction"),
                                               arr("effort_offset"))
        self.gain = arr("rigid_body_gain")
        self.shape, self.shape_vc = arr("friction_shape"), arr("friction_shape_velocity")
        self.ripple, self.ripple_w = arr("ripple"), arr("ripple_frequency")
        self._has_ripple = bool(np.any(self.ripple))
        vc = arr("coulomb_velocity")  # per joint; 0: sign
        self._smooth = vc > 0
        self._vc = np.where(self._smooth, vc, 1.0)
        self.phi_gripper = arr("phi_gripper")
        assert len(self.q) == n

    def __call__(self, x: np.ndarray) -> np.ndarray:
        q, qd, qdd = x[:, self.q], x[:, self.qd], x[:, self.qdd]
        effort, out = self._efforts(q, qd, qdd)
        wrench = out[:, self.n:].reshape(-1, 6, 10) @ self.phi_gripper
        return np.concatenate((effort, wrench), 1)[:, self.target]

    def efforts(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """The prior's efforts and the links' rigid-body torques ``tau_rb``, ``(B, n)``
        each, at ``q, qd, qdd`` ``(B, n)``."""
        effort, out = self._efforts(q, qd, qdd)
        return effort, out[:, :self.n]

    def _efforts(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        if len(q) == 1:
            out = np.asarray(self.kernel.scalar(*q[0].tolist(), *qd[0].tolist(),
                                                *qdd[0].tolist()))[None]
        else:
            out = self.kernel.columns(*np.ascontiguousarray(np.concatenate((q, qd, qdd), 1).T))
        n = self.n
        tau_rb = out[:, :n]
        shape = np.where(self._smooth, np.tanh(qd / self._vc), np.sign(qd))
        effort = (self.gain * tau_rb + self.rotor * qdd + self.damping * qd
                  + (self.friction + self.mu * np.abs(tau_rb)) * shape + self.offset
                  + (np.tanh(qd[..., None] / self.shape_vc) * self.shape).sum(-1))
        if self._has_ripple:  # sum_h a sin(w_h q) + b cos(w_h q)
            angle = q[..., None] * self.ripple_w
            effort = effort + (np.sin(angle) * self.ripple[..., 0]
                               + np.cos(angle) * self.ripple[..., 1]).sum(-1)
        return effort, out


class LivePredictor:
    """The serial predictor that ``live`` runs per sample: each GP's part as the
    deployable file's TorchScript (:func:`deployed_predictor` of the models without their
    physics prior: kernel row, mean, bounded rank-``rank`` float32 variance), the physics
    prior by :class:`FastPrior` (the same model, compiled straight-line code) added to
    each mean, in series as :meth:`SerialPredictor.forward
    <torch_payload.models.SerialPredictor.forward>` (the wrench model reads the predicted
    efforts, prior included).

    One row (``live``'s per-sample call) runs the same buffers and operations in numpy
    (:class:`~torch_payload.models.export.RowGP`: 0.38 ms a serial call against 0.78 ms
    through the TorchScript interpreter, whose per-operation cost dominates a single row;
    equal to it to 1e-12, the float32 variance to 1e-6, tested); a batch runs the
    TorchScript.

    A prior only shifts a GP's mean, so the variance is the file's: never below the exact
    one. The mean equals the exact (``SerialPredictor.precompute``) one to rounding
    (float64 both; tested to 1e-6 relative).

    Args:
        effort_gp, wrench_gp: the fitted :class:`~torch_payload.models.GPPredictor` s.
        rank: variance rank per output (:func:`deployed_predictor`).

    Call it with ``sensors: (*batch, 30)`` (:data:`~torch_payload.datasets.SENSOR_COLUMNS`)
    and ``variance``; returns a :class:`~torch_payload.models.WrenchPrediction` (float64).
    A call of one row runs on one thread.
    """

    def __init__(self, effort_gp: Any, wrench_gp: Any, *, rank: int = DEFAULT_RANK) -> None:
        import copy

        bare, priors = [], []
        for gp in (effort_gp, wrench_gp):
            priors.append(None if gp.prior is None else FastPrior(gp.prior))
            if gp.prior is not None:
                gp = copy.deepcopy(gp)
                gp.prior = None
            bare.append(gp)
        self.deployed = deployed_predictor(bare[0], bare[1], rank=rank)
        module = self.deployed.module
        self._effort, self._wrench = module.effort, module.wrench
        self._effort_prior, self._wrench_prior = priors
        ref = SerialPredictor(effort_gp, wrench_gp)
        self.columns = ref.columns
        self._effort_index = ref.effort_index.clone()
        self._from_sensors = ref.wrench_from_sensors.clamp_min(0)
        self._from_effort = ref.wrench_from_effort.clamp_min(0)
        self._use_effort = ref.wrench_from_effort >= 0
        self._measured = ref.measured_index.clone()
        ranks = [self.deployed.metadata[k]["variance_rank"] for k in ("effort", "wrench")]
        # one row (the per-sample call): the same GPs in numpy (RowGP), the indices as
        # numpy arrays; a batch runs the TorchScript
        self._row_effort, self._row_wrench = RowGP(self._effort), RowGP(self._wrench)
        self._np_effort_index = self._effort_index.numpy().copy()
        self._np_from_sensors = self._from_sensors.numpy().copy()
        self._np_from_effort = self._from_effort.numpy().copy()
        self._np_use_effort = self._use_effort.numpy().copy()
        self._np_measured = self._measured.numpy().copy()
        #: what runs, for the records
        self.info = {"predictor": "deployed TorchScript GPs (models.export; one row: the "
                                  "same GPs in numpy, RowGP), physics prior by compiled "
                                  "straight-line code (FastChain)",
                     "variance_rank": ranks, "variance_factor_dtype": "float32"}

    def _row(self, s: np.ndarray, variance: bool, batch: tuple[int, ...]) -> WrenchPrediction:
        """One row ``s: (c,)`` float64: :meth:`__call__`'s work in numpy, shaped
        ``(*batch, k)``."""
        x_e = s[self._np_effort_index]
        effort, effort_var = self._row_effort(x_e, variance)
        if self._effort_prior is not None:
            effort = effort + self._effort_prior(x_e[None])[0]
        x_w = np.where(self._np_use_effort, effort[self._np_from_effort],
                       s[self._np_from_sensors])
        wrench, wrench_var = self._row_wrench(x_w, variance)
        if self._wrench_prior is not None:
            wrench = wrench + self._wrench_prior(x_w[None])[0]
        isolated = s[self._np_measured] - wrench

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(a.reshape(*batch, -1))

        return WrenchPrediction(wrench=t(wrench), isolated=t(isolated),
                                wrench_var=None if wrench_var is None else t(wrench_var),
                                effort=t(effort),
                                effort_var=None if effort_var is None else t(effort_var))

    @torch.no_grad()
    def __call__(self, sensors: torch.Tensor, *, variance: bool = True) -> WrenchPrediction:
        from torch_payload.models.fast import threads_for_rows

        c = len(self.columns)
        check_shape("sensors", sensors, (c,))
        batch = sensors.shape[:-1]
        s = sensors.reshape(-1, c).to(torch.float64)
        if len(s) == 1:
            return self._row(s[0].numpy(), variance, batch)
        with threads_for_rows(len(s)):
            x_e = s[:, self._effort_index]
            effort, effort_var = self._effort(x_e, variance)
            if self._effort_prior is not None:
                effort = effort + torch.from_numpy(self._effort_prior(x_e.numpy()))
            x_w = torch.where(self._use_effort, effort[:, self._from_effort],
                              s[:, self._from_sensors])
            wrench, wrench_var = self._wrench(x_w, variance)
            if self._wrench_prior is not None:
                wrench = wrench + torch.from_numpy(self._wrench_prior(x_w.numpy()))
        measured = s[:, self._measured]
        return WrenchPrediction(
            wrench=wrench.reshape(*batch, 6), isolated=(measured - wrench).reshape(*batch, 6),
            wrench_var=wrench_var.reshape(*batch, 6) if variance else None,
            effort=effort.reshape(*batch, -1),
            effort_var=effort_var.reshape(*batch, -1) if variance else None)


@contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector in the block (reference counting still frees
    every tensor of the loop at once): a full collection walks every object the process
    holds (torch, pandas, Lightning: millions) and lands inside one sample's call, the
    loop's p99; re-enabled after, collecting what the block left."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def stream(serial: SerialPredictor | DeployedPredictor | LivePredictor,
           baseline: NewtonEulerPredictor, sensors: torch.Tensor, *,
           inputs: CausalInputs | None = None, trajectory_id: np.ndarray | None = None,
           variance: bool = False) -> dict[str, Any]:
    """Feed ``sensors: (N, 30)`` one row at a time to both predictors.

    Args:
        serial: the serial GP predictor (:class:`LivePredictor`, what ``live`` runs, or a
            :func:`deployed_predictor` or :class:`~torch_payload.models.SerialPredictor`).
        inputs: the GPs' input preprocessing built sample by sample
            (:meth:`InputPreprocessing.stream
            <torch_payload.models.features.InputPreprocessing.stream>`, the one their
            training data had), restarted where ``trajectory_id: (N,)`` changes; its cost
            is in the serial latency. ``None``: the recorded columns. The Newton–Euler
            baseline always gets the recorded row.
        variance: also the serial predictor's wrench std (its cost in the latency).

    Returns the stacked predictions (``serial_wrench``, ``serial_isolated``,
    ``serial_effort``, ``ne_wrench``, ``ne_isolated``: (N, 6); with ``variance``
    ``serial_wrench_std``: (N, 6) [N, N m]) and the per-call times [s]: wall clock
    (``t_serial``, ``t_ne``) and the serial call's thread CPU time (``t_serial_cpu``: the
    work alone; the wall time adds what the machine's other processes take from it).

    The loop runs on one torch thread (:func:`~torch_payload.models.fast.num_threads`; the
    caller's count is restored after): one sample is too little work to share, and
    switching the count per call (the predictor does so for one row) between calls that run
    on the default count cost tens of milliseconds at p99 on a loaded machine. Python's
    cyclic garbage collector is paused during the loop (:func:`_gc_paused`), as a
    controller loop would.
    """
    keys = ["serial_wrench", "serial_isolated", "serial_effort", "ne_wrench", "ne_isolated"]
    out: dict[str, list[torch.Tensor]] = {k: [] for k in [*keys, "serial_wrench_std"]}
    t_serial, t_ne, cpu_serial = [], [], []
    n = len(sensors)
    cpu = time.thread_time
    tid = np.zeros(n, dtype=np.int64) if trajectory_id is None else np.asarray(trajectory_id)
    new = np.r_[True, tid[1:] != tid[:-1]] if n else np.zeros(0, dtype=bool)
    with torch.no_grad(), num_threads(1), _gc_paused():
        for i, row in enumerate(sensors):
            x = row[None]
            c0 = cpu()
            t0 = time.perf_counter()
            if inputs is not None:
                if new[i]:
                    inputs.start()
                p = serial(inputs(x), variance=variance)
            else:
                p = serial(x, variance=variance)
            t1 = time.perf_counter()
            cpu_serial.append(cpu() - c0)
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
            if variance:
                assert p.wrench_var is not None
                out["serial_wrench_std"].append(p.wrench_var[0].clamp_min(0).sqrt())
    result: dict[str, Any] = {k: torch.stack(v) for k, v in out.items() if v or k in keys}
    result["t_serial"], result["t_ne"], result["t_serial_cpu"] = t_serial, t_ne, cpu_serial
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
    serial = LivePredictor(effort.gp, wrench.gp)
    baseline = NewtonEulerPredictor(phi_gripper.phi, urdf_text, base_frame=base_frame,
                                    sensor_frame=sensor_frame)
    sensors = torch.from_numpy(ds.frame[SENSOR_COLUMNS].to_numpy(dtype=np.float64, copy=True))
    prep = _input_preprocessing(effort, wrench)
    res = stream(serial, baseline, sensors,
                 inputs=prep.stream(ds.metadata.sample_rate_hz),
                 trajectory_id=ds.frame["trajectory_id"].to_numpy(), variance=True)
    if prep.kind != "recorded":
        notes.append(f"GP inputs built causally, sample by sample, as in training: "
                     f"{prep.describe()} (the baseline gets the recorded signals)")
    rate = ds.metadata.sample_rate_hz
    tid = ds.frame["trajectory_id"].to_numpy()
    # the recording as the GPs see it (parallel filtering: every signal low-passed; the
    # same values the stream built, tested equal): their isolation, the payload from it
    # and its truth are on these, in phase with the filtered prediction
    ds_gp = ds if not prep.filters_targets else Dataset(prep.apply(ds.frame, rate),
                                                        ds.metadata)
    if prep.filters_targets:
        notes.append("parallel filtering: the GPs predict the filtered effort and wrench; "
                     "the serial isolation is the filtered measured wrench minus that, judged "
                     "against the same filter of the truth; the payload from it is fitted on "
                     "the filtered recording; 'Newton-Euler, same filter' is the baseline's "
                     "isolation through that filter, to compare like with like")

    T = ds.tensors()
    Y = _recorded_regressor(ds, urdf_text, frames)
    Y_gp = Y if ds_gp is ds else _recorded_regressor(ds_gp, urdf_text, frames)
    inflation = _offset_inflation(Y)
    separated = inflation <= OFFSET_MAX_INFLATION
    motion = (f"the motion {'separates' if separated else 'does not separate'} F/T offsets "
              f"from the payload's mass and centre of mass (freeing them inflates the std of "
              f"m, m c {inflation:.0f}x; at most {OFFSET_MAX_INFLATION:g}x counts as "
              "separated)")
    unseen, unseen_note, seen_motion = unseparated_unknowns(ds, offsets_known=offsets_known,
                                                  robot=robot, base_frame=base_frame,
                                                  sensor_frame=sensor_frame)
    if offsets_known:
        notes.append(f"{motion}; with the tare they are not unknowns")
    elif not separated:
        notes.append(f"{motion}: with the offsets unknown, the mass and centre of mass from "
                     "the isolated wrench (and online) are not identified by this motion; "
                     "re-zero at rest (--tare rest, the default) or turn the sensor against "
                     "gravity (an excitation)")
    else:
        notes.append(motion)
    notes.append(unseen_note)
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

    def filtered(x: torch.Tensor) -> torch.Tensor:
        """``x: (N, C)`` through the GPs' filter (identity unless parallel)."""
        if not prep.filters_targets:
            return x
        return torch.from_numpy(prep.lowpass(x.numpy(), rate, tid))

    T_gp = ds_gp.tensors()
    truth_gp = filtered(truth_payload)
    gripper_gp = T_gp["wrench"] - truth_gp
    metrics = {
        "effort (serial, 1st model)": _as_metrics(res["serial_effort"].to(T_gp["effort"]),
                                                  T_gp["effort"]),
        "wrench (serial)": _as_metrics(res["serial_wrench"].to(gripper_gp), gripper_gp),
        "wrench (Newton-Euler)": _as_metrics(res["ne_wrench"], gripper_wrench),
        "isolation (serial)": _as_metrics(res["serial_isolated"].to(truth_gp), truth_gp),
        "isolation (Newton-Euler)": _as_metrics(res["ne_isolated"], truth_payload),
    }
    per_joint = _effort_per_joint(res["serial_effort"].to(T["effort"]), T_gp["effort"], ds,
                                  noise_gain=prep.noise_gain(rate), raw=T["effort"])
    iso_rmse = {}
    iso_pairs = [("serial", res["serial_isolated"], truth_gp),
                 ("Newton-Euler", res["ne_isolated"], truth_payload)]
    if prep.filters_targets:
        iso_pairs.append(("Newton-Euler, same filter", filtered(res["ne_isolated"]), truth_gp))
    for name, iso_, truth_ in iso_pairs:
        rms = (iso_.to(truth_) - truth_).pow(2).mean(0).sqrt()
        iso_rmse[name] = {"force_rmse_N": float(rms[:3].norm() / np.sqrt(3)),
                          "torque_rmse_Nm": float(rms[3:].norm() / np.sqrt(3)),
                          "per_axis": rms.tolist()}
    result = LiveResult(
        metrics=metrics,
        latency_ms={"serial": _percentiles(res["t_serial"]),
                    "serial (thread CPU time)": _percentiles(res["t_serial_cpu"]),
                    "Newton-Euler": _percentiles(res["t_ne"])},
        info={"dataset": dataset, "trajectories": trajectories, "seed": seed,
              "payload": payload, "noise": noise, "plant": plant, "plant_seed": plant_seed,
              "samples": len(sensors), "effort_ckpt": str(effort_ckpt), "tare": tare,
              "wrench_ckpt": str(wrench_ckpt), "isolation_rmse": iso_rmse,
              "isolation_truth": truth_source + (", through the GPs' filter for the "
                                                 "serial route" if prep.filters_targets
                                                 else ""),
              "offsets_known": offsets_known,
              "offset_std_inflation": inflation, "offsets_separated_by_motion": separated,
              "unknowns_not_separated_by_motion": unseen,
              "threads": 1, "gc_paused": True, **serial.info,
              "serial_wrench_std_median": res["serial_wrench_std"].median(0).values.tolist(),
              "input_preprocessing": prep.to_dict(),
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
            if gravity is not None:  # what is identified is across gravity
                u = torch.tensor(gravity, dtype=torch.float64)
                across = d_com - (d_com @ u) * u
                out_["com_across_gravity_error_mm"] = float(1000 * across.norm())
            return out_

        for name, key in (("serial", "serial_isolated"), ("Newton-Euler", "ne_isolated")):
            entry: dict[str, Any]
            ds_k, Y_k = (ds_gp, Y_gp) if key == "serial_isolated" else (ds, Y)
            try:
                found = payload_from_isolated(res[key], ds_k, offsets=not offsets_known,
                                              robot=robot, base_frame=base_frame,
                                              sensor_frame=sensor_frame)
            except IdentificationError as err:
                entry = {"identified": False, "reason": str(err)}
            else:
                static = bool(found.static) and found.motion is not None
                # across gravity where the motion does not show the centre of mass along
                # it: a static one, or one that does not turn the sensor against gravity
                gravity = (found.motion.gravity_dir if static and found.motion is not None
                           else seen_motion.gravity_dir if "m c along gravity" in unseen
                           else None)
                entry = scored(found.parameters, gravity)
                entry.update(identified=True, static=static, notes=list(found.notes))
            entry["offsets"] = "offsets known (tare)" if offsets_known else "offsets estimated"
            # the plain OLS with the offsets estimated again (what live did before), to compare
            entry["ols_offsets_estimated"] = scored(_ols_payload(res[key], Y_k, offsets=True))
            result.payload_identified[name] = entry
    if identify:
        from torch_payload.signal import start_up_time

        result.online = _online(ds, res["serial_isolated"], cal_path, robot, frames,
                                offsets_known=offsets_known, motion_note=unseen_note,
                                ds_gp=ds_gp, skip_s=start_up_time(
                                    rate, prep.cutoff_hz, prep.order, stages=2)
                                if prep.filters_targets else 0.0)
        if "m c along gravity" in unseen:
            for run in result.online.values():
                run.score_com_across_gravity(seen_motion.gravity_dir)
    from torch_payload.datasets.io import write_atomically

    text = json.dumps(result.to_dict(), indent=1).encode()
    write_atomically(out / "live.json", lambda f: f.write(text))
    _figure(ds, res, truth_payload, out / "live.png")
    return result


def _effort_per_joint(pred: torch.Tensor, measured: torch.Tensor, ds: Dataset, *,
                      noise_gain: float = 1.0, raw: torch.Tensor | None = None
                      ) -> list[dict[str, float | None]]:
    r"""Per joint: the effort model's RMSE [N m] and R^2 against what it predicts,
    ``measured: (N, 6)`` (the measured effort, or its filtered values under parallel
    filtering), beside the recording's effort noise std :math:`\sigma` (its noise model,
    ``extra["noise"]``), the noise in ``measured`` :math:`g\sigma` (``noise_gain`` :math:`g`:
    :meth:`~torch_payload.models.features.InputPreprocessing.noise_gain`, 1 unfiltered) and
    the R^2 that noise allows, :math:`1 - (g\sigma)^2 / \mathrm{var}(\tau_{measured})` (a
    perfect model of the noise-free effort scores that, not 1); the ratios of the RMSE to
    both noises; and, with ``raw: (N, 6)`` (the unfiltered measured effort), the RMSE
    against it too. ``None`` where the noise is unknown."""
    noise = (ds.metadata.extra.get("noise") or {}).get("effort_std")
    err = (pred - measured).pow(2).mean(0).sqrt()
    var = measured.var(0, correction=0)
    r2 = 1 - (pred - measured).pow(2).mean(0) / var.clamp_min(1e-300)
    err_raw = None if raw is None else (pred - raw).pow(2).mean(0).sqrt()
    out: list[dict[str, float | None]] = []
    for j in range(measured.shape[1]):
        sd = None if noise is None else float(noise[j])
        sd_f = None if sd is None else sd * noise_gain
        out.append({"rmse_Nm": float(err[j]), "r2": float(r2[j]), "noise_std_Nm": sd,
                    "rmse_over_noise": None if not sd else float(err[j]) / sd,
                    "filtered_noise_std_Nm": sd_f,
                    "rmse_over_filtered_noise": None if not sd_f else float(err[j]) / sd_f,
                    "r2_ceiling": None if sd_f is None else float(1 - sd_f**2 / var[j]),
                    "rmse_against_raw_Nm": None if err_raw is None else float(err_raw[j])})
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
            frames: tuple[str, str], *, offsets_known: bool, motion_note: str,
            ds_gp: Dataset | None = None, skip_s: float = 0.0) -> dict[str, Any]:
    """The online estimator over the live stream: the F/T route with the calibrated gripper,
    and the GP-isolated payload wrench (the wrench column replaced by it, no gripper left to
    subtract; on ``ds_gp``, the recording as the GPs saw it, which parallel filtering
    low-passed, so that the rows stay in phase with it). F/T offsets: known (fixed at zero
    by :data:`KNOWN_OFFSET_STD`) after a tare, else unknowns (the GPs' own offset is a mean
    of their training data's)."""
    from torch_payload.rigid_body.recursive import PHI_PRIOR_STD
    from torch_payload.usecases.online import calibrate, run_online

    base_frame, sensor_frame = frames
    kw: dict[str, Any] = {"robot": robot, "base_frame": base_frame,
                          "sensor_frame": sensor_frame}
    if offsets_known:
        kw["prior_std"] = list(PHI_PRIOR_STD) + list(KNOWN_OFFSET_STD)
    cal = calibrate(cal_path, effort=False, **{k: kw[k] for k in ("robot", "base_frame",
                                                                  "sensor_frame")})
    gp_ds = ds if ds_gp is None else ds_gp
    frame = gp_ds.frame.copy()
    frame[list(WRENCH_COLUMNS)] = isolated.to(torch.float64).numpy()
    iso = Dataset(frame, gp_ds.metadata)
    nothing = InertialParameters(torch.zeros(10, dtype=torch.float64))
    runs = {
        "F/T, calibrated gripper subtracted": run_online(ds, calibration=cal, **kw),
        "the GP-isolated payload wrench (std without the GPs' error)": run_online(
            iso, calibration=cal, phi_gripper=nothing, skip_after_start_s=skip_s, **kw),
    }
    if skip_s > 0:
        runs["the GP-isolated payload wrench (std without the GPs' error)"].notes.append(
            f"the first {skip_s * 1e3:.0f} ms of each trajectory not used: the GPs' filters "
            "restart there at rest on one noisy sample, a start-up transient in the isolated "
            "wrench (through this run's row filter too) that is no change of the payload")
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
