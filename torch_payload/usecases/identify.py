"""Identify a payload from a recording: the physics baseline, end to end.

    from torch_payload.usecases.identify import identify_payload
    result = identify_payload("data/payload.parquet", calibration="data/gripper.parquet")
    result.parameters.mass, result.parameters.com, result.std

Two sources:

``wrench``
    The F/T sensor: ``wrench = Y(w, al, a, g) phi + offsets`` with the Newton–Euler
    regressor of the measurement frame (:mod:`torch_payload.rigid_body.newton_euler`),
    the frame's motion from the joints (:class:`~torch_payload.kinematics.SensorKinematics`).
    With a gripper-only calibration recording both are solved in one joint problem, each
    recording with its own F/T offsets; without one, the result is phi_effective.
``effort``
    The joint efforts alone, for robots without an F/T sensor: ``effort - tau_nominal =
    J^T Y phi_payload + friction + links``. ``tau_nominal`` is the URDF's rigid-body model
    (:class:`~torch_payload.kinematics.RobotDynamics`, links + gripper + rotor inertia +
    viscous damping); the per-joint viscous/Coulomb friction left over and corrections to
    the links' identifiable inertial parameters (a real unit is not its URDF) are
    identified as extra unknowns shared by the calibration and payload recordings. The
    calibration recording is required for this source.

Preprocessing, per trajectory, with the zero-phase low-pass of :mod:`torch_payload.signal`
(``filtering``):

``"regressor"`` (default): parallel filtering. The regressor is built from the recorded q,
    qd and qdd, then its columns and the measurements (wrench or efforts) pass through the
    same low-pass filter. A linear filter applied to both sides of a linear equation keeps it
    exact, so noise-free data is identified exactly whatever the cut-off, and the filter only
    removes noise and unmodelled high-frequency content (the practice of Gautier's parallel
    filtering for robot identification; Gautier, "Dynamic identification of robots with power
    model", ICRA 1997).
``"signals"``: the older way: low-pass q, qd, the efforts and the wrench, then take qdd as
    the derivative of the filtered qd. It is not exact on noise-free data: the filter does
    not commute with the regressor's nonlinearity, and qd differentiated at 125 Hz misses
    the acceleration jumps at friction reversals that the instantaneous wrench samples see.

Under sensor noise the two are close on the F/T route (``"signals"`` a little better for
the inertia in most rows); ``benchmarks/identification.py`` compares both, on the effort
route too.

The F/T route judges every fit (:class:`FitQuality`): the residual rms per axis beside the
rms the noise would leave (the sensor's, from the recording's noise model or the FT 300
datasheet, through the low-pass, plus the joint signals' noise through the regressor);
above :data:`MISFIT_RATIO` times it, rigid-body physics does not explain the recording, the
output says so and the std is scaled by the square root of the reduced chi-square. The
motion chooses the model (:class:`Motion`): a (nearly) static recording identifies only the
mass and the centre of mass across gravity; F/T offsets are estimated from a recording
only where its motion separates them from the weight, else shared with a calibration
recording that does (or the route asks for one).

``cutoff_hz=None`` uses the recorded columns unfiltered. Filtered residuals are correlated
over the filter's impulse response, so the covariance is the Newey–West one with
``ceil(2 rate / cut-off)`` lags (:mod:`torch_payload.rigid_body.identification`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_payload.constants import GRAVITY
from torch_payload.datasets import (
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    WRENCH_COLUMNS,
    Dataset,
)
from torch_payload.description.paths import default_urdf_path
from torch_payload.kinematics import (
    FastChain,
    OnePassDynamics,
    RobotDynamics,
    SensorKinematics,
    SensorState,
)
from torch_payload.rigid_body import PHI_NAMES, InertialParameters, regressor
from torch_payload.rigid_body.identification import (
    OFFSET_NAMES,
    Z_WARN,
    IdentificationError,
    IdentificationResult,
    identify,
    solve_joint,
)
from torch_payload.rigid_body.identification._linalg import row_factor
from torch_payload.signal import (
    DEFAULT_CUTOFF_HZ,
    differentiate,
    lowpass,
    lowpass_padlen,
    lowpass_segments,
)
from torch_payload.usecases._inputs import (
    as_dataset,
    check_calibration_covers,
    check_gripper_only,
    check_robot,
    json_safe,
    lacks_signal,
)

#: what the F/T route calls for the sensor frame's motion of a recording
_Kinematics = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], SensorState]

__all__ = ["Damping", "Identified", "correlation_lags", "gain_std_default", "identify_payload",
           "parameter_errors", "preprocess"]

SOURCES = ("wrench", "effort")
METHODS = ("ols", "tls", "consistent")
FILTERINGS = ("regressor", "signals")


@dataclass(frozen=True)
class Signals:
    """Preprocessed samples of one recording, float64 tensors (N, 6).

    With ``pending_cutoff_hz`` set (parallel filtering), the signals are as recorded and the
    regression rows built from them still need :meth:`filter_rows`.
    """

    q: torch.Tensor
    qd: torch.Tensor
    qdd: torch.Tensor
    effort: torch.Tensor
    wrench: torch.Tensor
    lengths: tuple[int, ...] = ()  # samples per trajectory, in order
    rate_hz: float = 0.0
    pending_cutoff_hz: float | None = None

    def filter_rows(self, x: torch.Tensor) -> torch.Tensor:
        """The pending low-pass, per trajectory along dim 0 of ``x`` (N, ...) (identity
        when nothing is pending); channels that are zero throughout stay zero unfiltered
        (:func:`~torch_payload.signal.lowpass_segments`)."""
        if self.pending_cutoff_hz is None:
            return x
        return lowpass_segments(x, self.rate_hz, self.pending_cutoff_hz,
                                lengths=self.lengths or None)


def preprocess(ds: Dataset, *, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
               filtering: str = "signals") -> Signals:
    """Per-trajectory zero-phase low-pass and differentiation (see the module docstring).

    Args:
        ds: the recording; its metadata gives the sample rate.
        cutoff_hz: low-pass cut-off [Hz]; ``None`` keeps the recorded q, qd, qdd, effort
            and wrench unchanged.
        filtering: ``"signals"`` (default here: filtered signals, e.g. to plot them) or
            ``"regressor"`` (the recorded signals, the filter left pending for the
            regression rows: :meth:`Signals.filter_rows`).

    Raises:
        ValueError: for a trajectory too short to filter (names its id and length), or an
            unknown ``filtering``.
    """
    if filtering not in FILTERINGS:
        raise ValueError(f"filtering: expected one of {', '.join(FILTERINGS)}, got "
                         f"{filtering!r}")
    rate = ds.metadata.sample_rate_hz
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("q", "qd", "qdd", "effort", "wrench")}
    lengths: list[int] = []
    need = lowpass_padlen() + 1
    for tid, traj in ds.trajectories():
        q = traj[Q_COLUMNS].to_numpy()
        qd = traj[QD_COLUMNS].to_numpy()
        qdd = traj[QDD_COLUMNS].to_numpy()
        effort = traj[EFFORT_COLUMNS].to_numpy()
        wrench = traj[WRENCH_COLUMNS].to_numpy()
        if cutoff_hz is not None:
            if len(traj) < need:
                raise ValueError(f"data: trajectory {tid} has {len(traj)} samples, fewer than "
                                 f"the {need} the low-pass filter needs; record longer "
                                 "motions or pass cutoff_hz=None (--no-filter)")
            if filtering == "signals":
                q, qd, effort, wrench = (lowpass(x, rate, cutoff_hz)
                                         for x in (q, qd, effort, wrench))
                qdd = differentiate(qd, rate)
        lengths.append(len(traj))
        for k, v in (("q", q), ("qd", qd), ("qdd", qdd), ("effort", effort), ("wrench", wrench)):
            parts[k].append(np.asarray(v, dtype=np.float64))
    cat = {k: torch.from_numpy(np.concatenate(v)) for k, v in parts.items()}
    pending = cutoff_hz if filtering == "regressor" else None
    return Signals(**cat, lengths=tuple(lengths), rate_hz=rate, pending_cutoff_hz=pending)


def correlation_lags(rate_hz: float, cutoff_hz: float | None) -> int:
    """Samples over which low-passed residuals stay correlated: ``ceil(2 rate / cut-off)``
    (about two periods of the cut-off; the 8th-order zero-phase Butterworth's impulse
    response has decayed to ~1 % by then); 0 without filtering."""
    return 0 if cutoff_hz is None else math.ceil(2.0 * rate_hz / cutoff_hz)


@dataclass
class Identified:
    """The answer: the identified body, its uncertainty and diagnostics.

    ``result`` is the solver's :class:`IdentificationResult` of the body asked for (the
    payload with a calibration recording, otherwise gripper + payload); ``truth`` the
    ground truth from the file's metadata, when the file has it.
    """

    result: IdentificationResult
    source: str
    method: str
    body: str  # "payload" or "effective"
    truth: InertialParameters | None
    solve_time_s: float
    gripper: IdentificationResult | None = None
    notes: list[str] = field(default_factory=list)
    filtering: str = "regressor"
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ
    #: effort route: what was calibrated besides the payload (drive gains: which joints,
    #: their scales and std, or the uncertainty assumed for the uncalibrated ones)
    calibrated: dict[str, Any] = field(default_factory=dict)
    #: wrench route: residual rms against the noise expected, and the verdict
    fit_quality: FitQuality | None = None
    #: wrench route: how the sensor frame moved (static? rotated against gravity?)
    motion: Motion | None = None
    #: a (nearly) static recording: only the mass and the centre of mass across gravity
    #: are identified (the other entries' std are NaN)
    static: bool = False
    #: wrench route: the viscously damped body that explained a misfit, identified with
    #: the body (:class:`Damping`); ``None`` where rigid-body physics sufficed or it did not
    damping: Damping | None = None

    @property
    def parameters(self) -> InertialParameters:
        return self.result.parameters

    def errors(self) -> dict[str, float] | None:
        """Errors against the ground truth (``None`` without one)."""
        return None if self.truth is None else parameter_errors(self.parameters, self.truth)

    def to_dict(self) -> dict[str, Any]:
        """The ``identify --json`` object (DESIGN.md phi order, MF frame). Strict JSON: a
        number that is not finite (the std of what a static recording does not identify)
        is ``null``."""
        p = self.parameters
        n = min(10, len(self.result.std))
        out: dict[str, Any] = {
            "phi": p.phi.tolist(),
            "mass_kg": float(p.mass),
            "com_m": p.com.tolist(),
            "inertia_com_kgm2": p.inertia_about_com.tolist(),
            "std": self.result.std[:n].tolist(),
            "covariance": self.result.covariance[:n, :n].tolist(),
            "condition_number": float(self.result.condition_number),
            "physically_consistent": bool(self.result.physically_consistent),
            "unconstrained_consistent": self.result.unconstrained_consistent,
            "source": self.source,
            "method": self.method,
            "body": self.body,
            "filtering": self.filtering,
            "cutoff_hz": self.cutoff_hz,
            "n_samples": int(self.result.n_samples),
            "warnings": list(self.result.warnings),
            "solve_time_s": self.solve_time_s,
            "notes": list(self.notes),
            "calibrated": self.calibrated,
        }
        if self.fit_quality is not None:
            out["fit_quality"] = self.fit_quality.to_dict()
        if self.motion is not None:
            out["motion"] = self.motion.to_dict()
        out["damping"] = None if self.damping is None else self.damping.to_dict()
        out["static"] = self.static
        if self.static:
            out["identified"] = self.static_summary()
        if (err := self.errors()) is not None:
            out["ground_truth_phi"] = self.truth.phi.tolist() if self.truth else None
            out["errors"] = err
        safe: dict[str, Any] = json_safe(out)
        return safe

    def static_summary(self) -> dict[str, Any]:
        """What a static recording identifies: the mass and the centre of mass across
        gravity (its projection on the plane normal to gravity, MF axes, m), with std."""
        assert self.motion is not None
        u = torch.tensor(self.motion.gravity_dir, dtype=torch.float64)
        phi, cov = self.parameters.phi, self.result.covariance
        m = float(phi[0])
        P = torch.eye(3, dtype=torch.float64) - torch.outer(u, u)
        h = P @ phi[1:4]
        # c = h / m, first-order: dc = (dh - c dm) / m
        Jc = torch.cat((-(h / m**2)[:, None], P / m), 1)
        cc = Jc @ cov[:4, :4] @ Jc.T
        c = h / m
        return {"mass_kg": m, "mass_std_kg": float(cov[0, 0].clamp_min(0).sqrt()),
                "com_across_gravity_m": c.tolist(),
                "com_across_gravity_std_m": cc.diagonal().clamp_min(0).sqrt().tolist(),
                "com_across_gravity_norm_std_m": float(cc.trace().clamp_min(0).sqrt()),
                "gravity_direction": list(self.motion.gravity_dir),
                "not_identified": ["com along gravity", "inertia"]}


def parameter_errors(est: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    """Mass error [%], centre-of-mass error [mm] and inertia error (relative Frobenius norm
    of the inertia about the centre of mass) [%]."""
    Jt = truth.inertia_about_com
    return {
        "mass_error_pct": float(100 * abs(est.mass - truth.mass) / truth.mass),
        "com_error_mm": float(1000 * torch.linalg.vector_norm(est.com - truth.com)),
        "inertia_error_pct": float(100 * torch.linalg.matrix_norm(est.inertia_about_com - Jt)
                                   / torch.linalg.matrix_norm(Jt)),
    }


def _truth(ds: Dataset, body: str) -> InertialParameters | None:
    md = ds.metadata
    if md.phi_payload is None:
        return None
    phi = torch.tensor(md.phi_payload, dtype=torch.float64)
    if body == "effective":
        if md.phi_gripper is None:
            return None
        phi = phi + torch.tensor(md.phi_gripper, dtype=torch.float64)
    return InertialParameters(phi)


def identify_payload(
    data: Dataset | str | Path,
    *,
    calibration: Dataset | str | Path | None = None,
    source: str = "wrench",
    method: str = "ols",
    robot: str | Path | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
    offsets: bool = True,
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
    calibrate_links: bool = True,
    filtering: str = "regressor",
    reference: Dataset | str | Path | None = None,
    reference_mass: float | None = None,
    reference_calibration: Dataset | str | Path | None = None,
    gain_std: float | None = None,
    allow_uncertain_gains: bool = False,
    effort_model: str = "auto",
) -> Identified:
    """Identify what the robot holds in ``data``.

    Args:
        data: the recording with the payload (a dataset path or :class:`Dataset`).
        calibration: a gripper-only recording; then the payload alone is identified.
        source: ``wrench`` (F/T sensor) or ``effort`` (joint efforts only; needs
            ``calibration``).
        method: ``ols``, ``tls`` or ``consistent`` (physically consistent).
        robot: the URDF the data was recorded with (default: the shipped UR5); its hash
            must match the recording's metadata.
        offsets: identify constant F/T offsets per recording (wrench source).
        cutoff_hz: preprocessing low-pass cut-off; ``None`` for no filtering.
        filtering: ``"regressor"`` (parallel filtering, default) or ``"signals"`` (see the
            module docstring).
        calibrate_links: effort source, ``effort_model="urdf"``: also identify corrections
            to the links' inertial parameters (their identifiable combinations) from both
            recordings; a real unit is not its URDF. ``False``: friction only. (The
            calibrated model fits no link corrections: on the real UR10e they changed its
            held-out error by at most 0.1 N m, :data:`~torch_payload.models.prior.
            DEFAULT_CALIBRATION_TERMS`.)
        reference: effort source: a recording holding a payload of known mass
            ``reference_mass`` [kg] (any day, any motion; its centre of mass and inertia
            need not be known) that calibrates the drive gains (torque constants) of the
            joints that its mass loads; ``reference_calibration``: the robot alone on the
            reference's day (default: the reference shares ``calibration``'s friction).
        gain_std: effort source: relative std of the drive gains that no reference
            calibrates (default :data:`DEFAULT_GAIN_STD` for efforts imported as currents
            times constants, else 0); it widens the std.
        allow_uncertain_gains: effort source without a reference: give the estimate even
            where the uncalibrated gains alone leave its mass more uncertain than
            :data:`GAIN_REFUSAL_SHARE` of itself (default: refused, saying what would
            calibrate them).
        effort_model: effort source: ``"urdf"`` (the friction, the links' corrections and
            the payload in one least-squares problem over both recordings, the gains as
            given or as the reference calibrates them), ``"calibrated"`` (the robot
            alone calibrated on ``calibration`` first, its drive gains from the arm's own
            weight, then the payload isolated through it with the model's held-out error
            in the std: :mod:`~torch_payload.usecases.effort_calibrated`; ``method`` ols
            only) or ``"auto"`` (the default: ``calibrated`` for efforts imported as
            currents times torque constants, ``urdf`` for efforts recorded as torques;
            :func:`~torch_payload.usecases.effort_calibrated.resolve_effort_model`).

    Returns:
        :class:`Identified`, with ``body`` "payload" (with calibration) or "effective".
    """
    if source not in SOURCES:
        raise ValueError(f"--source: expected one of {', '.join(SOURCES)}, got {source!r}")
    if method not in METHODS:
        raise ValueError(f"--method: expected one of {', '.join(METHODS)}, got {method!r}")
    ds = as_dataset(data, "data")
    cal = None if calibration is None else as_dataset(calibration, "calibration")
    urdf_path = Path(robot) if robot is not None else default_urdf_path()
    text = urdf_path.read_text()
    check_robot(ds, text, "data")
    if cal is not None:
        check_robot(cal, text, "calibration")
    for name, d in (("data", ds), ("calibration", cal)):
        if d is not None and lacks_signal(d, source):
            recorded = d.metadata.extra[f"{source}_source"]
            raise ValueError(f"--source: {name} has no {source} signal (imported with "
                             f"{source} source {recorded!r}: the columns are zeros); use the "
                             "other --source")
    from torch_payload.usecases.effort_calibrated import EFFORT_MODELS, resolve_effort_model

    if effort_model not in (*EFFORT_MODELS, "auto"):
        raise ValueError(f"--effort-model: expected one of auto, {', '.join(EFFORT_MODELS)}, "
                         f"got {effort_model!r}")
    if effort_model not in ("urdf", "auto") and source != "effort":
        raise ValueError(f"--effort-model: {effort_model!r} is a model of the joint efforts; "
                         "use it with --source effort")
    if source == "effort":
        effort_model = resolve_effort_model(effort_model, ds, method, filtering)
    if effort_model == "calibrated" and method != "ols":
        raise ValueError(f"--method: the calibrated effort model isolates the payload by "
                         f"least squares (ols), got {method!r}")
    if effort_model == "calibrated" and filtering != "regressor":
        raise ValueError(f"--filtering: the calibrated effort model filters its rows in "
                         f"parallel (regressor), got {filtering!r}; use --effort-model urdf "
                         "for filtered signals")
    if source == "effort" and cal is None:
        raise ValueError("--calibration: the effort source needs a gripper-only recording to "
                         "calibrate the robot's friction; pass --calibration FILE.parquet")
    ref_ds = ref_cal = None
    if reference is not None or reference_mass is not None:
        if source != "effort":
            raise ValueError("--reference: a reference recording calibrates the drive gains "
                             "of the effort route; use it with --source effort")
        if reference is None or reference_mass is None:
            raise ValueError("--reference/--reference-mass: give both, the recording and "
                             "the known mass [kg] it holds")
        if not (math.isfinite(reference_mass) and reference_mass > 0):
            raise ValueError(f"--reference-mass: expected a mass > 0 kg, got {reference_mass}")
        ref_ds = as_dataset(reference, "reference")
        check_robot(ref_ds, text, "reference")
        if reference_calibration is not None:
            ref_cal = as_dataset(reference_calibration, "reference_calibration")
            check_robot(ref_cal, text, "reference_calibration")
    elif reference_calibration is not None:
        raise ValueError("--reference-calibration: goes with --reference and "
                         "--reference-mass")
    check_gripper_only(calibration=cal, reference_calibration=ref_cal)
    if source == "effort" and cal is not None:
        check_calibration_covers(ds, cal)
    if gain_std is not None and not (math.isfinite(gain_std) and gain_std >= 0):
        raise ValueError(f"--gain-std: expected a relative std >= 0, got {gain_std}")
    calibrated: dict[str, Any] = {}
    fit_quality: FitQuality | None = None
    damping: Damping | None = None
    motion: Motion | None = None
    static = False
    body = "payload" if cal is not None else "effective"
    sig = preprocess(ds, cutoff_hz=cutoff_hz, filtering=filtering)
    sig_cal = None if cal is None else preprocess(cal, cutoff_hz=cutoff_hz, filtering=filtering)
    lags = correlation_lags(ds.metadata.sample_rate_hz, cutoff_hz)
    t0 = time.perf_counter()
    notes: list[str] = []
    gripper = None
    if source == "wrench":
        kin = _batch_kinematics(text, base_frame, sensor_frame)
        Y = _wrench_regressor(kin, sig)
        w = sig.filter_rows(sig.wrench)
        motion = _motion(kin, sig, cutoff_hz, Y)
        Yc = wc = None
        motion_cal = None
        if sig_cal is not None:
            Yc, wc = _wrench_regressor(kin, sig_cal), sig_cal.filter_rows(sig_cal.wrench)
            motion_cal = _motion(kin, sig_cal, cutoff_hz, Yc)
        res, gripper, static = _wrench_solve(Y, w, Yc, wc, motion, motion_cal, method,
                                             offsets, lags, notes)
        seen = res.parameters.phi + (0 if gripper is None else gripper.parameters.phi)
        fit_quality = _fit_quality(ds, kin, sig, seen, res.residual_rms, cutoff_hz)
        if fit_quality.fired and sig_cal is None and not static:
            # rigid-body physics does not explain it: is it a damped body (a simulator's
            # link damping)? Then that is identified with the payload, and the verdict reads
            # what is left
            tried = _try_damping(ds, kin, sig, Y, w, fit_quality, method, offsets, lags,
                                 cutoff_hz)
            if tried is not None:
                res, fit_quality, damping = tried
                notes.append(damping.note())
        res = _scaled(res, fit_quality.scale)
        if ds.metadata.kind == "imported":
            res = _with_gravity_uncertainty(res)
            notes.append(f"the std includes {100 * GRAVITY_REL_STD:.2g} % of the mass and "
                         f"first moment for the local gravity, which the model takes as "
                         f"{GRAVITY:g} m/s^2 (sea level: 9.780 at the equator to 9.832 at "
                         "the poles; Gazebo's default world 9.8)")
    else:
        assert sig_cal is not None
        # (the calibrated model has its own chain: the URDF route's is built only for it and
        # for a reference)
        dyn = (_robot_dynamics(text, base_frame, sensor_frame)
               if effort_model == "urdf" or ref_ds is not None else None)
        gstd = torch.full((6,), gain_std_default(ds) if gain_std is None else float(gain_std),
                          dtype=torch.float64)
        calibrated = {}
        scale = torch.ones(6, dtype=torch.float64)
        if ref_ds is not None:
            assert cal is not None and dyn is not None  # (the effort source needs a cal.)
            calibrated, scale = _reference_gains(
                dyn, ref_ds, cal if ref_cal is None else ref_cal, sig_cal, ref_cal,
                float(reference_mass or 0.0), gstd, cutoff_hz, filtering, method, lags, notes)
            sig = dataclasses.replace(sig, effort=sig.effort * scale)
            sig_cal = dataclasses.replace(sig_cal, effort=sig_cal.effort * scale)
        if effort_model == "calibrated":
            from torch_payload.usecases.effort_calibrated import identify_calibrated

            assert cal is not None  # the effort source needs a calibration
            found = identify_calibrated(
                ds, cal, text, base_frame, sensor_frame, cutoff_hz=cutoff_hz, gain_std=gstd,
                reference_scale=scale,
                reference_joints=list(calibrated.get("calibrated_joints", [])),
                reference_load_friction={
                    j: v for j, v in calibrated.get("load_friction", {}).items()
                    if int(j) in calibrated.get("calibrated_joints", [])})
            res = found.result
            fit_quality = dataclasses.replace(found.fit_quality, referenced=ref_ds is not None)
            calibrated = {**calibrated, **found.calibrated}
            notes.extend(found.notes)
        else:
            assert dyn is not None
            recs = [_EffortRecording(sig_cal, None, 0), _EffortRecording(sig, "target", 0)]
            solved = _effort_solve(dyn, recs, method, calibrate_links, lags, gain_std=gstd)
            res, vc = solved.result, solved.coulomb_velocity
            fit_quality = _effort_fit_quality(ds, dyn, [sig_cal, sig], res, vc, cutoff_hz)
            calibrated = {**calibrated, "effort_model": "urdf",
                          **{k: v for k, v in solved.gains.items()
                             if k != "calibrated_joints"}}
            coulomb = "sign(qd)" if vc == 0 else f"tanh(qd / {vc:g} rad/s)"
            # (the prior's module: imported only then)
            harmonics = _ripple_frequencies()[0] if RIPPLE else ()
            notes.append("robot model: the URDF's rigid-body dynamics (links, gripper, rotor "
                         f"inertia) with per-joint viscous + Coulomb friction ({coulomb}, the "
                         "smoothing with the smallest residual)"
                         + (" and corrections to the links' identifiable inertial parameters"
                            if calibrate_links else "")
                         + (", a torque ripple at harmonics "
                            f"{harmonics[0]}-{harmonics[-1]} of the "
                            "motor angle (RIPPLE)" if RIPPLE else "")
                         + " identified from the calibration and payload recordings together")
        _refuse_unidentified_mass(res, text, base_frame, sensor_frame, ds)
        if calibrated.get("calibrated_joints"):
            scales = ", ".join(f"J{j} {v:.4f}" for j, v in calibrated["scale"].items())
            notes.append(f"drive gains calibrated on the reference ({reference_mass:g} kg): "
                         f"true torque / recorded effort = {scales}")
        elif ref_ds is None and float(gstd.max()) > 0:
            _refuse_uncertain_gains(res, calibrated, float(gstd.max()), allow_uncertain_gains)
            if effort_model == "urdf":  # (the calibrated model's notes say its gains)
                notes.append(
                    f"drive gains not calibrated: the efforts are currents times torque "
                    f"constants, taken as {100 * float(gstd.max()):g} % uncertain per joint "
                    "(the std includes "
                    f"+-{calibrated['mass_std_from_gains']:.3g} kg of mass for it); pass "
                    "--reference with a recording of a known mass to calibrate them")
    solve = time.perf_counter() - t0
    return Identified(result=res, source=source, method=method, body=body,
                      truth=_truth(ds, body), solve_time_s=solve, gripper=gripper, notes=notes,
                      filtering=filtering, cutoff_hz=cutoff_hz, calibrated=calibrated,
                      fit_quality=fit_quality, motion=motion, static=static,
                      damping=damping)


def _reference_gains(dyn: RobotDynamics, ref_ds: Dataset, alone: Dataset, sig_cal: Signals,
                     ref_cal: Dataset | None, reference_mass: float, gstd: torch.Tensor,
                     cutoff_hz: float | None, filtering: str, method: str, lags: int,
                     notes: list[str]) -> tuple[dict[str, Any], torch.Tensor]:
    """Step 1 of the effort route with a reference: the drive gains of the joints that the
    reference's known mass loads, as true torque / recorded effort. Returns the record for
    the JSON (``scale``, ``scale_std``, ``calibrated_joints``, ...) and the ``(6,)`` scale
    (1 where not calibrated); ``gstd`` gets the calibrated joints' relative std, ``notes``
    how they were found."""
    from torch_payload.usecases.drive_gains import paired_gains

    # From the loaded / unloaded difference when the two are the same motion (the robot's
    # own torques cancel); else on the reference alone with the URDF's links: with the
    # links' corrections free as well, a gain trades off against them (a joint's torque
    # scaled is nearly a change of the links' parameters) and comes out biased even on
    # noise-free data.
    paired = paired_gains(dyn, ref_ds, alone, reference_mass, cutoff_hz=cutoff_hz,
                          min_mass_share=GAIN_MIN_MASS_SHARE,
                          ripple_frequencies=(_ripple_frequencies()[1].numpy()
                                              if RIPPLE else None))
    if paired is not None:
        calibrated = paired.to_dict()
        notes.append(
            f"drive gains from the difference of the reference and its robot-alone "
            f"recording, the same motion ({1000 * paired.q_rms_rad:.2f} mrad rms "
            f"apart after a {paired.shift_s:+.3f} s shift)")
    else:
        ref_recs = [_EffortRecording(
            sig_cal if ref_cal is None else preprocess(
                ref_cal, cutoff_hz=cutoff_hz, filtering=filtering), None, 0),
            _EffortRecording(preprocess(ref_ds, cutoff_hz=cutoff_hz, filtering=filtering),
                             "reference", 0)]
        step1 = _effort_solve(dyn, ref_recs, method, False, lags,
                              reference_mass=reference_mass)
        calibrated = {"method": "reference with the URDF's links", **step1.gains}
        notes.append("the reference and its robot-alone recording are not the same "
                     "motion: the drive gains were fitted with the URDF's links, "
                     "so the URDF's errors enter them; record the reference as a "
                     "loaded / unloaded pair of one motion")
    scale = torch.ones(6, dtype=torch.float64)
    weak = {j: v for j, v in calibrated.get("scale", {}).items()
            if calibrated["scale_std"][j] / v > GAIN_MAX_STD}
    for j, v in calibrated.get("scale", {}).items():
        if j not in weak:
            scale[int(j) - 1] = v
            gstd[int(j) - 1] = calibrated["scale_std"][j] / v
    if weak:
        calibrated["not_calibrated"] = {
            j: f"its reference estimate {v:.3f} +- {calibrated['scale_std'][j]:.3f} "
               f"is too uncertain (> {100 * GAIN_MAX_STD:g} %): its constant is kept"
            for j, v in weak.items()}
    calibrated["calibrated_joints"] = [int(j) for j in calibrated.get("scale", {})
                                       if j not in weak]
    calibrated["scale"] = {j: v for j, v in calibrated.get("scale", {}).items()
                           if j not in weak}
    return calibrated, scale


@lru_cache(maxsize=4)
def _sensor_kinematics(text: str, base: str, sensor: str) -> SensorKinematics:
    """Built once per description: parsing the URDF costs more than a 20 s solve.

    The analytic Jdot qd path is used (tested equal to the forward-mode AD one to 1e-12;
    3x faster on 2,500 samples)."""
    return SensorKinematics(text, base, sensor, jdot="analytic")


class _BatchKinematics:
    """The sensor frame's motion of a whole recording from the compiled chain
    (:class:`~torch_payload.kinematics.FastChain`'s numpy batch code: the same numbers as
    :class:`~torch_payload.kinematics.SensorKinematics`, checked against Pinocchio to 1e-10
    in tests/kinematics/test_pinocchio.py, ~20x faster on a recording), called like it."""

    def __init__(self, fast: FastChain) -> None:
        self._fast = fast

    def __call__(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> SensorState:
        st = self._fast.sensor_state(*(np.ascontiguousarray(x.detach().numpy(),
                                                            dtype=np.float64)
                                       for x in (q, qd, qdd)))
        return SensorState(*(torch.from_numpy(np.ascontiguousarray(x)) for x in st))


@lru_cache(maxsize=4)
def _fast_kinematics(text: str, base: str, sensor: str) -> FastChain:
    """The compiled kinematics alone (``FastChain.kinematics_only``: no dynamic model asked
    of the URDF, as ``SensorKinematics``), built once per description and shared by the
    batch F/T route and the online driver (its kernels are compiled on first use)."""
    return FastChain.kinematics_only(text, base, sensor)


def _batch_kinematics(text: str, base: str, sensor: str) -> _BatchKinematics:
    return _BatchKinematics(_fast_kinematics(text, base, sensor))


@lru_cache(maxsize=4)
def _robot_dynamics(text: str, base: str, sensor: str) -> RobotDynamics:
    # the chain's one pass for the recording-long terms (equal to the link-by-link
    # reference to ~1e-13, tests/kinematics/test_chain.py; several times faster)
    return OnePassDynamics(text, base, sensor)


def _wrench_regressor(kin: _Kinematics, sig: Signals) -> torch.Tensor:
    s = kin(sig.q, sig.qd, sig.qdd)
    return sig.filter_rows(regressor(s.w, s.al, s.a, s.g))


# --- the verdict of a wrench identification: does rigid-body physics explain the recording?

#: A residual rms this many times the expected noise on any axis says that the rigid-body
#: model does not explain the recording (an unmodelled effect: a drifting or thermally moving
#: F/T offset, a cable pulling, a loose payload, a wrong URDF); the std is then scaled up.
MISFIT_RATIO: float = 3.0
#: The F/T offsets are separated from the weight by turning the sensor against gravity
#: (the linear accelerations help a little). How well a recording separates them is
#: measured on its own regressor: the factor by which freeing the 6 offsets inflates the
#: std of m and m c (square root of the ratio of the diagonals of the column-scaled
#: normal equations' inverses, with and without the offset columns). The 10 s excitation
#: gives 1.1-1.9; a Cartesian recording (the tool's orientation held) 60-80. Above this
#: the offsets count as not separated.
OFFSET_MAX_INFLATION: float = 10.0
#: A recording counts as (nearly) static when the sensor frame's rms linear acceleration
#: [m/s^2], angular acceleration [rad/s^2] and angular velocity [rad/s] (from the low-passed
#: joint signals) are all below these: its wrench is the weights' then (the dynamic terms,
#: 0.1 m/s^2 against g, are 1 %), and the inertia is not seen at all. The realistic qd noise
#: (3e-3 rad/s) low-passed at 10 Hz is ~0.04 rad/s^2 of angular acceleration, well below.
STATIC_ACCEL: float = 0.1
STATIC_ANG_ACCEL: float = 0.3
STATIC_ANG_VEL: float = 0.05
#: Seed of the Monte-Carlo propagation of the joint-signal noise into the wrench residual
#: (fixed: the same recording gets the same verdict).
_NOISE_SEED: int = 15


@dataclass(frozen=True)
class Motion:
    """How the sensor frame moved in a recording (from the low-passed joint signals).

    ``tilt_deg``: largest angle of the gravity direction (in the sensor frame) from its mean;
    ``gravity_dir``: (3,) that mean direction, MF axes; ``accel_rms`` [m/s^2],
    ``ang_accel_rms`` [rad/s^2], ``ang_vel_rms`` [rad/s]: rms norms over the samples.
    """

    tilt_deg: float
    gravity_dir: tuple[float, float, float]
    accel_rms: float
    ang_accel_rms: float
    ang_vel_rms: float
    #: std inflation of m and m c by freeing the F/T offsets (inf for a static recording)
    offset_inflation: float = math.inf

    @property
    def static(self) -> bool:
        """(Nearly) static: the wrench is the weights'; the inertia is not seen."""
        return (self.accel_rms < STATIC_ACCEL and self.ang_accel_rms < STATIC_ANG_ACCEL
                and self.ang_vel_rms < STATIC_ANG_VEL)

    @property
    def rotates(self) -> bool:
        """The motion (turning the sensor against gravity) tells F/T offsets from the
        weight: :attr:`offset_inflation` at most :data:`OFFSET_MAX_INFLATION`."""
        return self.offset_inflation <= OFFSET_MAX_INFLATION

    def to_dict(self) -> dict[str, Any]:
        return {"tilt_deg": self.tilt_deg, "gravity_direction": list(self.gravity_dir),
                "accel_rms_m_s2": self.accel_rms, "ang_accel_rms_rad_s2": self.ang_accel_rms,
                "ang_vel_rms_rad_s": self.ang_vel_rms, "static": self.static,
                "offset_std_inflation": (self.offset_inflation
                                         if math.isfinite(self.offset_inflation) else None),
                "offsets_separated": self.rotates}


def _offset_inflation(Y: torch.Tensor) -> float:
    """:attr:`Motion.offset_inflation` of the regressor ``Y (N, 6, 10)``."""
    N = Y.shape[0]
    A = torch.cat((Y, torch.eye(6, dtype=Y.dtype).expand(N, 6, 6)), -1).reshape(-1, 16)

    def diag(M: torch.Tensor) -> torch.Tensor:
        Mn = M / M.norm(dim=0).clamp_min(1e-300)
        return torch.linalg.pinv(Mn.T @ Mn, hermitian=True).diagonal()[:4]

    return float((diag(A) / diag(Y.reshape(-1, 10)).clamp_min(1e-300)).sqrt().max())


def _motion(kin: _Kinematics, sig: Signals, cutoff_hz: float | None,
            Y: torch.Tensor) -> Motion:
    """The motion's summary from q, qd low-passed at ``cutoff_hz`` (the default cut-off
    where the fit is unfiltered: the recorded qdd's noise would read as motion) and qdd
    their derivative; trajectories too short to filter are taken as recorded."""
    fc = DEFAULT_CUTOFF_HZ if cutoff_hz is None else cutoff_hz
    need = lowpass_padlen() + 1
    qs, qds, qdds = [], [], []
    for q, qd, qdd in zip(*(torch.split(x, list(sig.lengths))
                            for x in (sig.q, sig.qd, sig.qdd)), strict=True):
        if len(q) >= need:
            if sig.pending_cutoff_hz is not None or cutoff_hz is None:  # not yet filtered
                q, qd = lowpass(q, sig.rate_hz, fc), lowpass(qd, sig.rate_hz, fc)
            qdd = differentiate(qd, sig.rate_hz)
        qs.append(q)
        qds.append(qd)
        qdds.append(qdd)
    s = kin(torch.cat(qs), torch.cat(qds), torch.cat(qdds))
    u = s.g / s.g.norm(dim=1, keepdim=True).clamp_min(1e-12)
    mean = u.mean(0)
    mean = mean / mean.norm().clamp_min(1e-12)
    tilt = float(torch.rad2deg(torch.arccos((u @ mean).clamp(-1.0, 1.0))).max())

    def rms(x: torch.Tensor) -> float:
        return float(x.norm(dim=1).square().mean().sqrt())

    g3 = mean.tolist()
    m = Motion(tilt_deg=tilt, gravity_dir=(g3[0], g3[1], g3[2]), accel_rms=rms(s.a),
               ang_accel_rms=rms(s.al), ang_vel_rms=rms(s.w))
    return m if m.static else dataclasses.replace(m, offset_inflation=_offset_inflation(Y))


@dataclass(frozen=True)
class FitQuality:
    """Residual rms per axis beside the noise that the model expects, and the verdict.

    ``expected`` (6,) [N, N m] is the rms that the residual (low-passed as the fit's rows)
    would have if rigid-body physics explained the recording: the F/T sensor's white noise
    (``sensor_std``, from the recording's noise model or the FT 300 datasheet) through the
    low-pass, with the joint signals' noise (encoder steps, velocity noise and its
    differentiation) propagated through the regressor. ``ratio = residual / expected``;
    the verdict fires where any axis exceeds :data:`MISFIT_RATIO`; the std is then scaled by
    ``scale = sqrt(chi2_reduced)``, ``chi2_reduced = mean((residual / expected)^2)``.
    """

    residual_rms: tuple[float, ...]
    expected: tuple[float, ...]
    sensor_std: tuple[float, ...]
    noise_source: str
    chi2_reduced: float
    fired: bool
    scale: float
    #: the route: "wrench" (axes fx..tz), "effort" or "effort_calibrated" (joints J1..J6)
    route: str = "wrench"
    #: a reference of known mass was given (the verdict does not then ask for one)
    referenced: bool = False

    @property
    def axes(self) -> tuple[str, ...]:
        return WRENCH_AXES if self.route == "wrench" else EFFORT_AXES

    @property
    def ratio(self) -> tuple[float, ...]:
        return tuple(r / e for r, e in zip(self.residual_rms, self.expected, strict=True))

    def verdict(self) -> str:
        axes = ", ".join(f"{a} {r:.1f}x" for a, r in zip(self.axes, self.ratio, strict=True)
                         if r > MISFIT_RATIO)
        if self.fired and self.route == "effort_calibrated":
            return (f"verdict: the robot model (the URDF's rigid bodies, friction, the "
                    f"corrections calibrated on the robot alone) does not explain these "
                    f"efforts: the residual is {axes} the noise expected "
                    f"({self.noise_source}); something the model lacks moves the joints. The "
                    "std holds the residuals' Newey–West and the model's error held out on "
                    "the calibration recording; an error that the payload brings and the "
                    "robot alone did not show is not in it"
                    + ("" if self.referenced else ": check the estimate against a "
                       "reference of known mass (--reference)"))
        if self.fired and self.route == "effort":
            return (f"verdict: the robot model (the URDF's rigid bodies, friction, the "
                    f"calibrated corrections) does not explain these efforts: the residual is "
                    f"{axes} the noise expected ({self.noise_source}); something the model "
                    "lacks moves the joints (friction it does not know, drive gains, a current "
                    "lag, a wrong URDF). The std is that of the residuals themselves "
                    "(Newey–West), so it already grows with them; a bias the model error "
                    "leaves is not in it: check the estimate against a reference of known "
                    "mass (--reference)")
        if self.fired:
            return (f"verdict: rigid-body physics does not explain this recording: the residual "
                    f"is {axes} the noise expected ({self.noise_source}); something the model "
                    f"lacks moves the wrench (a drifting offset, a cable, a loose payload, a "
                    f"wrong URDF), so the std is scaled by {self.scale:.3g} (sqrt of the "
                    "reduced chi-square against that noise)")
        worst = max(self.ratio)
        what = "rigid-body physics" if self.route == "wrench" else "the robot model"
        return (f"verdict: {what} explains this recording (residual at most "
                f"{worst:.2g}x the noise expected, {self.noise_source})")

    def to_dict(self) -> dict[str, Any]:
        return {"route": self.route, "axes": list(self.axes),
                "residual_rms": list(self.residual_rms),
                "expected_noise": list(self.expected), "sensor_noise_std": list(self.sensor_std),
                "expected_noise_source": self.noise_source, "ratio": list(self.ratio),
                "threshold": MISFIT_RATIO, "chi2_reduced": self.chi2_reduced,
                "verdict_fired": self.fired, "std_scale": self.scale,
                "verdict": self.verdict()}


WRENCH_AXES: tuple[str, ...] = ("fx", "fy", "fz", "tx", "ty", "tz")
EFFORT_AXES: tuple[str, ...] = ("J1", "J2", "J3", "J4", "J5", "J6")


def _noise_model(ds: Dataset) -> tuple[torch.Tensor, float, float, str]:
    """The recording's noise (F/T std (6,), velocity std [rad/s], encoder step [rad]) and
    where it came from; the FT 300 datasheet and the simulator's joint assumptions where the
    recording says none (imported) or is noise-free."""
    from torch_payload.sim.noise import NoiseModel

    default = NoiseModel.from_name("realistic")
    md = ds.metadata.extra.get("noise")
    md = md if isinstance(md, dict) else {}

    def pick(key: str) -> tuple[float, bool]:
        v = md.get(key)
        if isinstance(v, (int, float)) and float(v) > 0:
            return float(v), True
        return float(getattr(default, key)), False

    (fs, f_ok), (ts, t_ok) = pick("force_std"), pick("torque_std")
    vs, _ = pick("velocity_std")
    es, _ = pick("encoder_step")
    if f_ok and t_ok:
        src = (f"the recording's noise model {md.get('name', '')!r}: {fs:g} N, {ts:g} N m"
               .replace(" ''", ""))
    elif md:
        src = (f"the recording is noise-free ({md.get('name', 'none')!r}): the Robotiq FT 300 "
               f"datasheet's {fs:g} N, {ts:g} N m as a floor")
    else:
        src = (f"the recording names no noise model: the Robotiq FT 300 datasheet's {fs:g} N, "
               f"{ts:g} N m assumed")
    std = torch.tensor([fs] * 3 + [ts] * 3, dtype=torch.float64)
    return std, vs, es, src


def _lowpass_parts(x: torch.Tensor, sig: Signals, cutoff_hz: float | None) -> torch.Tensor:
    """``x`` low-passed per trajectory of ``sig`` (identity without a cut-off)."""
    if cutoff_hz is None:
        return x
    return lowpass_segments(x, sig.rate_hz, cutoff_hz, lengths=sig.lengths or None)


def _expected_residual(ds: Dataset, kin: _Kinematics, sig: Signals, phi: torch.Tensor,
                       cutoff_hz: float | None) -> tuple[torch.Tensor, torch.Tensor, str]:
    """(expected rms (6,), sensor std (6,), source): see :class:`FitQuality`."""
    std, vstd, step, src = _noise_model(ds)
    gen = torch.Generator().manual_seed(_NOISE_SEED)
    n = sig.q.shape[0]
    white = torch.randn(n, 6, generator=gen, dtype=torch.float64)
    sensor = _lowpass_parts(white, sig, cutoff_hz).square().mean(0).sqrt() * std
    vn = torch.randn(n, 6, generator=gen, dtype=torch.float64) * vstd
    an = torch.cat([torch.from_numpy(np.gradient(part.numpy(), 1.0 / sig.rate_hz, axis=0))
                    if len(part) > 1 else torch.zeros_like(part)
                    for part in torch.split(vn, list(sig.lengths))])
    qn = (torch.rand(n, 6, generator=gen, dtype=torch.float64) - 0.5) * step
    s0 = kin(sig.q, sig.qd, sig.qdd)
    s1 = kin(sig.q + qn, sig.qd + vn, sig.qdd + an)
    dY = regressor(s1.w, s1.al, s1.a, s1.g) - regressor(s0.w, s0.al, s0.a, s0.g)
    motion = _lowpass_parts(dY @ phi, sig, cutoff_hz).square().mean(0).sqrt()
    return (sensor.square() + motion.square()).sqrt(), std, src


def _fit_quality(ds: Dataset, kin: _Kinematics, sig: Signals, phi_seen: torch.Tensor,
                 residual_rms: torch.Tensor, cutoff_hz: float | None) -> FitQuality:
    expected, std, src = _expected_residual(ds, kin, sig, phi_seen, cutoff_hz)
    ratio = residual_rms / expected
    chi2 = float(ratio.square().mean())
    fired = bool((ratio > MISFIT_RATIO).any())
    scale = math.sqrt(chi2) if fired and chi2 > 1.0 else 1.0
    return FitQuality(residual_rms=tuple(residual_rms.tolist()), expected=tuple(expected.tolist()),
                      sensor_std=tuple(std.tolist()), noise_source=src, chi2_reduced=chi2,
                      fired=fired, scale=scale)


# --- a misfit that a viscously damped body explains (simulators' link damping, drag)

#: The unknowns of a viscously damped body behind the sensor, in phi's layout: every
#: particle of it feels a force proportional to its velocity, ``-beta v(r)``. Summed over
#: the body (``B = int beta dm``, ``B r_B = int beta r dm``, ``D = int beta [r]^T [r] dm``
#: about the MF origin), the sensor carries in addition to the inertial wrench
#:
#: .. math:: f_d = B v + \omega \times (B r_B), \qquad
#:           \tau_d = D \omega + (B r_B) \times v
#:
#: (``v``, ``omega``: the MF origin's linear and the MF's angular velocity, MF axes): the
#: Newton–Euler regressor with (w, al, a, g) = (0, omega, v, 0), linear in these 10
#: unknowns. Gazebo's link velocity damping is this (on the study's Gazebo recordings it
#: is the 13-15 N rms during motion; ``benchmarks/study_recordings.py``), and so is a slow
#: body's drag in a fluid.
DAMPING_NAMES: tuple[str, ...] = ("damping_B", "damping_Brx", "damping_Bry", "damping_Brz",
                                  "damping_Dxx", "damping_Dxy", "damping_Dxz", "damping_Dyy",
                                  "damping_Dyz", "damping_Dzz")
#: The damped body is adopted where the rigid-body fit's verdict fired and the damped fit
#: leaves at most this share of its reduced chi-square: it then explains most of the misfit
#: (3/4 or more), not the few per cent that any ten extra columns take from a residual
#: they do not describe.
DAMPING_MAX_CHI2_SHARE: float = 0.25


#: Relative std of the gravity magnitude that an imported recording was made under, which
#: the model takes as :data:`~torch_payload.constants.GRAVITY` (9.81 m/s^2): sea-level
#: normal gravity runs from 9.780 m/s^2 at the equator to 9.832 m/s^2 at the poles (the
#: WGS 84 gravity formula), and a simulator uses its own (Gazebo's default world 9.8,
#: MuJoCo's 9.81); that span as a uniform spread, (9.832 - 9.780) / sqrt(12) = 0.015 m/s^2,
#: is 0.15 %. The mass and the first moment seen through the weight scale with 1 / g, so
#: they carry it; a simulated recording of this library uses GRAVITY itself and carries
#: none.
GRAVITY_REL_STD: float = (9.832 - 9.780) / math.sqrt(12.0) / 9.81


def _with_gravity_uncertainty(res: IdentificationResult) -> IdentificationResult:
    """``res`` with the local gravity's uncertainty (:data:`GRAVITY_REL_STD`) in the
    covariance of the mass and the first moment: ``cov[:4, :4] += s^2 phi[:4] phi[:4]^T``
    (an error ``dg`` in g scales the weight's wrench, and what it identifies, by
    ``1 + dg / g``)."""
    x = res.parameters.phi[:4]
    cov = res.covariance.clone()
    cov[:4, :4] += GRAVITY_REL_STD**2 * torch.outer(x, x)
    std = cov.diagonal().clamp_min(0).sqrt()
    nan = torch.isnan(res.std)
    std[nan] = math.nan  # what a static recording does not identify stays unidentified
    return dataclasses.replace(res, covariance=cov, std=std)


def _damping_regressor(kin: _Kinematics, sig: Signals) -> torch.Tensor:
    """``(N, 6, 10)``: the damped body's wrench per unknown (:data:`DAMPING_NAMES`), filtered
    as the fit's rows."""
    s = kin(sig.q, sig.qd, sig.qdd)
    zero = torch.zeros_like(s.v)
    return sig.filter_rows(regressor(zero, s.w, s.v, zero))


@dataclass(frozen=True)
class Damping:
    """The viscously damped body that explained a misfit (:data:`DAMPING_NAMES`): its
    unknowns, their std, and the residual rms per axis [N, N m] without and with it."""

    values: tuple[float, ...]
    std: tuple[float, ...]
    residual_rms_rigid: tuple[float, ...]
    residual_rms_damped: tuple[float, ...]
    chi2_rigid: float
    chi2_damped: float

    def note(self) -> str:
        b = self.values[0]
        r = [v / b for v in self.values[1:4]] if b != 0 else [math.nan] * 3
        before = ", ".join(f"{a} {v:.3g}" for a, v in zip(WRENCH_AXES, self.residual_rms_rigid,
                                                          strict=True))
        after = ", ".join(f"{a} {v:.3g}" for a, v in zip(WRENCH_AXES, self.residual_rms_damped,
                                                         strict=True))
        return (f"misfit named: a force proportional to the sensor's velocity moves the wrench "
                f"(viscous damping of the body behind the sensor, B = {b:.4g} N s/m centred "
                f"at [{1e3 * r[0]:.1f}, {1e3 * r[1]:.1f}, {1e3 * r[2]:.1f}] mm, as a "
                f"simulator's link damping gives, e.g. Gazebo's): it was the rigid-body "
                f"residual of [{before}] [N, N m], and is identified with the payload, which "
                f"leaves [{after}] (reduced chi-square {self.chi2_rigid:.3g} -> "
                f"{self.chi2_damped:.3g})")

    def to_dict(self) -> dict[str, Any]:
        return {"model": "viscously damped body behind the sensor",
                "names": list(DAMPING_NAMES), "values": list(self.values),
                "std": list(self.std), "residual_rms_rigid": list(self.residual_rms_rigid),
                "residual_rms_damped": list(self.residual_rms_damped),
                "chi2_reduced_rigid": self.chi2_rigid,
                "chi2_reduced_damped": self.chi2_damped}


def _try_damping(ds: Dataset, kin: _Kinematics, sig: Signals, Y: torch.Tensor,
                 w: torch.Tensor, rigid: FitQuality, method: str, offsets: bool, lags: int,
                 cutoff_hz: float | None
                 ) -> tuple[IdentificationResult, FitQuality, Damping] | None:
    """The recording's fit with the damped body's unknowns beside phi (and the offsets),
    where it explains the misfit (:data:`DAMPING_MAX_CHI2_SHARE`); else ``None``."""
    Yd = torch.cat((Y, _damping_regressor(kin, sig)), -1)
    try:
        res = identify(Yd, w, method=method, offsets=offsets,  # type: ignore[arg-type]
                       extra_names=DAMPING_NAMES, correlation_lags=lags)
    except IdentificationError:
        return None
    fq = _fit_quality(ds, kin, sig, res.parameters.phi, res.residual_rms, cutoff_hz)
    if not fq.chi2_reduced <= DAMPING_MAX_CHI2_SHARE * rigid.chi2_reduced:
        return None
    assert res.extra is not None
    n = len(DAMPING_NAMES)
    damping = Damping(values=tuple(res.extra[:n].tolist()),
                      std=tuple(res.std[10:10 + n].tolist()),
                      residual_rms_rigid=rigid.residual_rms, residual_rms_damped=fq.residual_rms,
                      chi2_rigid=rigid.chi2_reduced, chi2_damped=fq.chi2_reduced)
    # the offsets stay the result's extras as a rigid fit reports them
    keep = [k for k in range(len(res.extra_names)) if k >= n]
    extra = res.extra[n:] if keep else None
    idx = list(range(10)) + [10 + k for k in keep]
    cov = res.covariance[idx][:, idx]
    res = dataclasses.replace(res, extra=extra,
                              extra_names=tuple(res.extra_names[k] for k in keep),
                              covariance=cov, std=res.std[idx])
    return res, fq, damping


#: The coefficients of the fourth difference: it removes a polynomial of degree 3, so a
#: smooth motion's efforts leave (2 pi f / rate)^4 of themselves (1e-3 at 2 Hz, 100 Hz),
#: while white noise of std s leaves std s sqrt(70).
_FOURTH_DIFFERENCE = (1.0, -4.0, 6.0, -4.0, 1.0)


def effort_noise_from_data(effort: torch.Tensor, lengths: Sequence[int]) -> torch.Tensor:
    """Each joint's white noise std ``(6,)`` of a signal (efforts, or velocities) estimated
    from the recording itself: the
    robust spread (1.4826 MAD) of the fourth difference within each trajectory, over
    sqrt(70). Quantisation counts as noise; a signal smooth over five samples does not."""
    k = torch.tensor(_FOURTH_DIFFERENCE, dtype=torch.float64)
    parts = [part for part in torch.split(effort, list(lengths)) if len(part) > len(k)]
    if not parts:
        return torch.zeros(effort.shape[-1], dtype=torch.float64)
    d = torch.cat([sum(c * part[i:len(part) - len(k) + 1 + i] for i, c in enumerate(k))
                   for part in parts])
    med = d.median(0).values
    mad = (d - med).abs().median(0).values
    return 1.4826 * mad / math.sqrt(float((k**2).sum()))


def effort_noise_model(ds: Dataset, parts: Sequence[tuple[torch.Tensor, torch.Tensor,
                                                          Sequence[int]]]
                       ) -> tuple[torch.Tensor, float, float, str]:
    """The effort noise behind a fit's verdict: ``(6,)`` effort std [N m], velocity std
    [rad/s], encoder step [rad] and where they came from. The recording's noise model
    where it has one; a noise-free simulation gets the ``realistic`` model's as a floor; an
    imported recording (no model) has them estimated from ``parts``, its ``(efforts, qd,
    trajectory lengths)`` (:func:`effort_noise_from_data`, the largest over the parts; the
    encoder step is then in the velocity's estimate already)."""
    from torch_payload.sim.noise import NoiseModel

    default = NoiseModel.from_name("realistic")
    md = ds.metadata.extra.get("noise")
    md = md if isinstance(md, dict) else {}
    given = md.get("effort_std")
    vstd, step = (float(md.get(k) or getattr(default, k))
                  for k in ("velocity_std", "encoder_step"))
    if isinstance(given, list) and len(given) == 6 and max(given) > 0:
        std = torch.tensor(given, dtype=torch.float64)
        src = f"the recording's noise model {md.get('name', '')!r}".replace(" ''", "")
    elif md:
        std = torch.tensor(default.effort_std, dtype=torch.float64)
        src = (f"the recording is noise-free ({md.get('name', 'none')!r}): the realistic "
               "model's effort noise as a floor")
    else:
        std = torch.stack([effort_noise_from_data(e, n) for e, _, n in parts]).amax(0)
        vstd = float(torch.stack([effort_noise_from_data(v, n) for _, v, n in parts]).amax())
        step = 0.0
        src = ("estimated from the recording itself (robust spread of the fourth difference "
               "of its efforts and velocities: white noise and quantisation)")
    return std, vstd, step, src


def _effort_fit_quality(ds: Dataset, dyn: RobotDynamics, sigs: Sequence[Signals],
                        res: IdentificationResult, coulomb_velocity: float,
                        cutoff_hz: float | None) -> FitQuality:
    """The effort route's :class:`FitQuality`: the residual per joint (both recordings)
    beside what the effort noise leaves through the low-pass, plus the joint signals' noise
    (encoder steps, velocity noise and its differentiation) through the robot's dynamics
    and the fitted friction (a noisy velocity near a reversal flips the Coulomb term).

    The effort noise is the recording's noise model where it has one; for an imported
    recording (no model) it is estimated from the efforts themselves
    (:func:`effort_noise_from_data`); a noise-free simulation gets the ``realistic`` model's
    as a floor. The std is not rescaled: the effort route's covariance comes from its own
    residuals already."""
    std, vstd, step, src = effort_noise_model(
        ds, [(sg.effort, sg.qd, sg.lengths) for sg in sigs])
    # the fitted viscous / Coulomb coefficients (the calibration's friction group) in the
    # friction regressor's column order
    names = list(res.extra_names)
    extra = res.extra if res.extra is not None else torch.zeros(len(names), dtype=torch.float64)
    friction = torch.tensor(
        [float(extra[names.index(n)]) if n in names else 0.0
         for j in range(6) for n in (f"viscous_{j + 1}", f"coulomb_{j + 1}")],
        dtype=torch.float64)
    residual_rms = res.residual_rms
    gen = torch.Generator().manual_seed(_NOISE_SEED)
    sq = torch.zeros(6, dtype=torch.float64)
    n_all = 0
    for sg in sigs:
        n = sg.q.shape[0]
        white = torch.randn(n, 6, generator=gen, dtype=torch.float64) * std
        vn = torch.randn(n, 6, generator=gen, dtype=torch.float64) * vstd
        an = torch.cat([torch.from_numpy(np.gradient(part.numpy(), 1.0 / sg.rate_hz, axis=0))
                        if len(part) > 1 else torch.zeros_like(part)
                        for part in torch.split(vn, list(sg.lengths))])
        qn = (torch.rand(n, 6, generator=gen, dtype=torch.float64) - 0.5) * step
        dtau = (dyn.joint_torques(sg.q + qn, sg.qd + vn, sg.qdd + an, friction=False)
                - dyn.joint_torques(sg.q, sg.qd, sg.qdd, friction=False))
        dtau = dtau + (dyn.friction_regressor(sg.qd + vn, coulomb_velocity=coulomb_velocity)
                       - dyn.friction_regressor(sg.qd, coulomb_velocity=coulomb_velocity)
                       ) @ friction
        sq = sq + _lowpass_parts(white + dtau, sg, cutoff_hz).square().sum(0)
        n_all += n
    expected = (sq / max(n_all, 1)).sqrt().clamp_min(1e-12)
    ratio = residual_rms / expected
    chi2 = float(ratio.square().mean())
    fired = bool((ratio > MISFIT_RATIO).any())
    return FitQuality(residual_rms=tuple(residual_rms.tolist()), expected=tuple(expected.tolist()),
                      sensor_std=tuple(std.tolist()), noise_source=src, chi2_reduced=chi2,
                      fired=fired, scale=1.0, route="effort")


def _scaled(res: IdentificationResult, scale: float) -> IdentificationResult:
    """``res`` with its covariance scaled by ``scale^2`` (the misfit), and the solver's
    "not significantly identified" warnings read again against the scaled std (else they
    would judge the mass by the std before the misfit, which the table does not show)."""
    if scale == 1.0:
        return res
    cov = res.covariance * scale**2
    std = cov.diagonal().clamp_min(0).sqrt()
    return dataclasses.replace(res, covariance=cov, std=std,
                               warnings=_significance_warnings(res, std))


#: the solver's wording (:func:`~torch_payload.rigid_body.identification.diagnostics.
#: _diagnose`) of a parameter that a real body never has at zero but the std cannot tell
_NOT_SIGNIFICANT = " is not significantly identified ("


def _significance_warnings(res: IdentificationResult, std: torch.Tensor,
                           why: str = "for this noise level (the std scaled by the misfit)"
                           ) -> tuple[str, ...]:
    """``res.warnings`` with the significance lines of m, Jxx, Jyy, Jzz (the solver's test,
    |estimate| < Z_WARN std) made again with ``std``; ``why`` ends each line."""
    kept = tuple(w for w in res.warnings if _NOT_SIGNIFICANT not in w)
    phi = res.parameters.phi
    again = []
    for j in (0, 4, 7, 9):
        est, s = float(phi[j]), float(std[j])
        if s > 0 and abs(est) < Z_WARN * s:
            again.append(f"{PHI_NAMES[j]}{_NOT_SIGNIFICANT}{est:.3g} +- {s:.3g}): the motion "
                         f"hardly excited it {why}")
    return kept + tuple(again)


# --- static recordings and offsets the motion cannot separate: a reduced weighted LS


def _reduced_wls(A: torch.Tensor, y: torch.Tensor, lags: int, what: str
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, float,
                            torch.Tensor]:
    """Weighted LS of ``A (N, 6, p) x = y (N, 6)``, noise variance per row type from a first
    unweighted pass, Newey–West (Bartlett, ``lags``) covariance. Returns ``x, cov,
    residual (N, 6), noise variance (6,), condition number`` (of the column-scaled
    ``A``) and ``(A^T W A)^{-1}`` with the weights ``W = diag(1 / noise variance)``.

    Raises:
        IdentificationError: for a rank-deficient ``A`` (names ``what``)."""
    N, k, p = A.shape
    An = A / A.reshape(-1, p).norm(dim=0).clamp_min(1e-300)
    sv = torch.linalg.svdvals(An.reshape(-1, p))
    cond = float(sv[0] / sv[-1].clamp_min(1e-300))
    if float(sv[-1]) < 1e-9 * float(sv[0]):
        raise IdentificationError(f"data: the motion does not excite {what} (the problem is "
                                  "rank-deficient); record a motion that rotates the wrist "
                                  "about all three axes and against gravity")
    x = torch.linalg.lstsq(A.reshape(-1, p), y.reshape(-1)).solution
    var = torch.ones(k, dtype=A.dtype)
    for _ in range(2):
        r = (A @ x - y)
        var = r.square().mean(0).clamp_min(1e-30) * N / max(N - p / k, 1.0)
        sw = var.rsqrt()
        Aw = (A * sw[None, :, None]).reshape(-1, p)
        x = torch.linalg.lstsq(Aw, (y * sw).reshape(-1)).solution
    r = A @ x - y
    Aw3 = A * sw[None, :, None]
    H = Aw3.reshape(-1, p).T @ Aw3.reshape(-1, p)
    Hi = torch.linalg.inv(H)
    g = torch.einsum("nkp,nk->np", Aw3, r * sw)  # per-sample scores
    meat = g.T @ g
    for lag in range(1, lags + 1):
        c = g[lag:].T @ g[:-lag]
        meat = meat + (1 - lag / (lags + 1)) * (c + c.T)
    cov = Hi @ meat @ Hi
    return x, cov, r, var, cond, Hi


def _reduced_result(x: torch.Tensor, cov: torch.Tensor, T: torch.Tensor, r: torch.Tensor,
                    var: torch.Tensor, method: str, offsets: torch.Tensor | None,
                    offsets_cov: torch.Tensor | None, cond: float,
                    warnings: tuple[str, ...] = ()) -> IdentificationResult:
    """One body's :class:`IdentificationResult` from reduced unknowns ``x`` (r,) mapped to
    phi by ``T (10, r)``, with residuals ``r`` (N, 6) of its recording. Where ``T`` does not
    span phi (a static recording: no inertia, no first moment along gravity) the std of
    the unseen entries is NaN, not zero (which would read "exact")."""
    phi = T @ x
    cov_phi = T @ cov @ T.T
    p = 10 + (0 if offsets is None else 6)
    full = torch.zeros(p, p, dtype=torch.float64)
    full[:10, :10] = cov_phi
    if offsets_cov is not None:
        full[10:, 10:] = offsets_cov
    std = full.diagonal().clamp_min(0).sqrt()
    if T.shape[1] < 10:
        std[4:10] = math.nan
        if T.shape[1] < 4:
            std[1:4] = math.nan
    body = InertialParameters(phi)
    return IdentificationResult(
        parameters=body, extra=offsets,
        extra_names=() if offsets is None else OFFSET_NAMES,
        covariance=full, std=std, condition_number=cond,
        condition_number_raw=cond, rank=int(T.shape[1]),
        residual_rms=r.square().mean(0).sqrt(), noise_std=var.sqrt(), n_samples=int(r.shape[0]),
        method=method, physically_consistent=bool(body.is_physically_consistent()),
        unconstrained_consistent=None, warnings=warnings)


#: The std of a Student-t variable with 3 degrees of freedom, sqrt(3 / (3 - 2)): the
#: predictive std of an unseen component of an offset change whose variance 3 seen
#: components estimate (its predictive distribution is that t, scaled).
_T3_STD = math.sqrt(3.0)


def _offset_change_cov(A: torch.Tensor, var: torch.Tensor, Hi: torch.Tensor, r: torch.Tensor,
                       n_cal: int, gravity_dir: tuple[float, float, float],
                       changed: dict[str, float]) -> torch.Tensor:
    """Covariance added to the shared-offset solve for the sensor's offset having changed
    between the calibration and the payload recording, which the payload recording alone
    cannot see in the directions the payload's weight takes up (force along gravity,
    torque across it) (``benchmarks/static_motion.py``: a re-zeroed sensor put the mass
    25 std off without it).

    A change ``d`` of the payload recording's offsets shows in the other directions as a
    difference of the two recordings' mean residuals: the force across gravity (2
    components) and the torque along it (1). Assumed: the change is isotropic within each
    block and its torque / force ratio is that of the sensor's noise (``rho``, from the
    residuals' noise per axis; the FT 300's 0.005 N m / 0.1 N = 0.05 m, its product sheet).
    The three visible components then estimate one variance ``s^2`` (force; ``rho^2 s^2``
    torque); an unseen component's predictive distribution is then Student's t with 3
    degrees of freedom scaled by ``s``, whose variance is ``3 s^2`` (:data:`_T3_STD`), and
    ``G Sigma G^T`` (``G``: the solve's sensitivity to the payload recording's constant
    wrench) is added. ``var``, ``Hi``: the solve's noise variances and ``(A^T W A)^{-1}``
    (:func:`_reduced_wls`); ``changed`` receives the visible change [N, N m]."""
    u = torch.tensor(gravity_dir, dtype=torch.float64)
    P = torch.eye(3, dtype=torch.float64) - torch.outer(u, u)
    mean_cal, mean_pay = r[:n_cal].mean(0), r[n_cal:].mean(0)
    d = mean_pay - mean_cal
    df = P @ d[:3]
    dt = torch.dot(u, d[3:])
    # the sensor's noise per axis, about each recording's own mean (the change removed)
    noise = torch.cat((r[:n_cal] - mean_cal, r[n_cal:] - mean_pay)).square().mean(0)
    rho = float((noise[3:].mean() / noise[:3].mean().clamp_min(1e-300)).sqrt())
    s2 = (float(df.square().sum()) + float(dt.square()) / rho**2) / 3 * _T3_STD**2
    changed.update(force_n=float(df.norm()), torque_nm=float(dt.abs()))
    G = Hi @ torch.einsum("nkp,k->pk", A[n_cal:], var.reciprocal())  # d x / d (constant wrench)
    S = torch.diag(torch.tensor([s2] * 3 + [rho**2 * s2] * 3, dtype=torch.float64))
    return G @ S @ G.T


def _wrench_reduced(Y: torch.Tensor, w: torch.Tensor, Yc: torch.Tensor | None,
                    wc: torch.Tensor | None, T: torch.Tensor, offsets: bool, lags: int,
                    what: str, gravity_dir: tuple[float, float, float] | None = None,
                    changed: dict[str, float] | None = None
                    ) -> tuple[IdentificationResult, IdentificationResult | None]:
    """The payload's reduced unknowns (``phi = T x``) with, given a calibration recording,
    the gripper and one set of F/T offsets shared by both recordings (the sensor was not
    re-zeroed between them), by :func:`_reduced_wls`. Returns (payload, gripper).

    With ``gravity_dir`` (the payload recording's, MF axes) the covariance includes that
    the offsets may have changed between the recordings (:func:`_offset_change_cov`;
    ``changed`` receives the visible change)."""
    changed = {} if changed is None else changed
    N, k, _ = Y.shape
    rdim = int(T.shape[1])
    YT = Y @ T
    eye = torch.eye(k, dtype=torch.float64)
    if Yc is None or wc is None:
        blocks = [YT] + ([eye.expand(N, k, k)] if offsets else [])
        A, y = torch.cat(blocks, -1), w
        x, cov, r, var, cond, _ = _reduced_wls(A, y, lags, what)
        o = x[rdim:] if offsets else None
        oc = cov[rdim:, rdim:] if offsets else None
        return _reduced_result(x[:rdim], cov[:rdim, :rdim], T, r, var, "ols", o, oc,
                               cond), None
    Nc = Yc.shape[0]
    cal = [Yc, Yc.new_zeros(Nc, k, rdim)] + ([eye.expand(Nc, k, k)] if offsets else [])
    pay = [Y, YT] + ([eye.expand(N, k, k)] if offsets else [])
    A = torch.cat((torch.cat(cal, -1), torch.cat(pay, -1)))
    y = torch.cat((wc, w))
    x, cov, r, var, cond, Hi = _reduced_wls(A, y, lags, what)
    if offsets and gravity_dir is not None:
        cov = cov + _offset_change_cov(A, var, Hi, r, Nc, gravity_dir, changed)
    sl = slice(10, 10 + rdim)
    o = x[10 + rdim:] if offsets else None
    oc = cov[10 + rdim:, 10 + rdim:] if offsets else None
    rp = r[Nc:]
    if offsets and gravity_dir is not None:
        # what the offset change explains is not misfit: the verdict reads the residual
        # about its mean (the constant part is in the std through the change's covariance)
        rp = rp - rp.mean(0)
    payload = _reduced_result(x[sl], cov[sl, sl], T, rp, var, "ols", o, oc, cond)
    gripper = _reduced_result(x[:10], cov[:10, :10], torch.eye(10, dtype=torch.float64),
                              r[:Nc], var, "ols", o, oc, cond)
    return payload, gripper


def _static_basis(motion: Motion) -> torch.Tensor:
    """``T (10, 3)``: phi of a body seen at rest in one orientation, from [m, the first
    moment along two directions across gravity] (what a static recording identifies)."""
    u = torch.tensor(motion.gravity_dir, dtype=torch.float64)
    a = torch.eye(3, dtype=torch.float64)[int(torch.argmin(u.abs()))]
    e1 = torch.linalg.cross(u, a)
    e1 = e1 / e1.norm()
    e2 = torch.linalg.cross(u, e1)
    T = torch.zeros(10, 3, dtype=torch.float64)
    T[0, 0] = 1.0
    T[1:4, 1] = e1
    T[1:4, 2] = e2
    return T


#: A visible offset change (:func:`_offset_change_cov`) above these [N, N m], a few times
#: the FT 300's white noise of 0.1 N / 0.005 N m (its product sheet) averaged over a
#: recording, is named in the notes.
OFFSET_CHANGE_NOTE = (0.02, 0.001)


def _note_offset_change(changed: dict[str, float], notes: list[str]) -> None:
    f, t = changed.get("force_n", 0.0), changed.get("torque_nm", 0.0)
    if f > OFFSET_CHANGE_NOTE[0] or t > OFFSET_CHANGE_NOTE[1]:
        notes.append(
            f"the F/T offsets seem to have changed since the calibration recording (the two "
            f"recordings' residuals differ by {f:.3g} N across gravity and {t:.3g} N m along "
            "it); the same change where the payload's weight hides it is in the std, which "
            "grows with it: record the calibration right before the payload without "
            "re-zeroing the sensor, or move the wrist through several orientations so that "
            "the offsets are estimated from this recording")


def _wrench_solve(Y: torch.Tensor, w: torch.Tensor, Yc: torch.Tensor | None,
                  wc: torch.Tensor | None, motion: Motion, motion_cal: Motion | None,
                  method: str, offsets: bool, lags: int, notes: list[str]
                  ) -> tuple[IdentificationResult, IdentificationResult | None, bool]:
    """The wrench route's solve, chosen by the motion: (body, gripper or None, static).

    - the sensor rotated against gravity (:attr:`Motion.rotates`): the full problem, each
      recording with its own F/T offsets (``offsets``), by ``method``;
    - it moved but did not rotate against gravity: the offsets cannot be told from the
      weight; with a calibration recording that rotated, both recordings share one set of
      offsets (the sensor not re-zeroed between them, as the gripper-only rest of
      :mod:`torch_payload.usecases.tare` assumes); without one the route refuses;
    - (nearly) static (:attr:`Motion.static`): only the mass and the first moment across
      gravity (:func:`_static_basis`), the offsets as in the case above.
    """
    cal_rotates = motion_cal is not None and motion_cal.rotates
    how = (f"the motion does not separate the F/T offsets from the weight (the sensor "
           f"turned {motion.tilt_deg:.1f} deg against gravity; "
           + ("it hardly moved" if motion.static else
              f"freeing the offsets would inflate the std of m and m c "
              f"{motion.offset_inflation:.0f}x")
           + f", at most {OFFSET_MAX_INFLATION:g}x counts as separated)")
    need_cal = ("pass --calibration with a gripper-only recording that turns the wrist "
                "against gravity (the sensor not re-zeroed between the two), or zero the "
                "sensor right before recording and identify without offsets (--no-offsets)")
    if offsets and motion.static and not cal_rotates:
        if Yc is None:
            raise IdentificationError(f"data: (nearly) static recording: {how}, so the "
                                      f"problem with offsets is rank-deficient; {need_cal}")
        raise IdentificationError(
            f"calibration: the payload recording is static and the calibration recording "
            f"does not separate the F/T offsets either (std inflation "
            f"{0.0 if motion_cal is None else motion_cal.offset_inflation:.0f}x; the problem "
            f"is rank-deficient); {need_cal}")
    shared = offsets and not motion.rotates and cal_rotates
    if shared:
        notes.append(f"F/T offsets not estimated from this recording: {how}; the payload "
                     "recording shares the calibration recording's offsets (the sensor not "
                     "re-zeroed between them; record a new calibration if it was)")
    elif offsets and not motion.rotates:
        notes.append(f"F/T offsets only weakly separated from the payload: {how}; estimated "
                     "anyway, the std says how much they cost; " + need_cal.replace(
                         ", or zero", "; or zero"))
    if motion.static:
        T = _static_basis(motion)
        g = motion.gravity_dir
        notes.append(
            f"static or nearly static recording: the sensor frame hardly moved (rms "
            f"{motion.accel_rms:.2g} m/s^2, {motion.ang_accel_rms:.2g} rad/s^2, "
            f"{motion.ang_vel_rms:.2g} rad/s; "
            f"gravity within {motion.tilt_deg:.1f} deg of [{g[0]:.3f}, {g[1]:.3f}, {g[2]:.3f}] "
            "in the sensor frame): only the mass and the centre of mass across gravity are "
            "identified; the inertia and the centre of mass along gravity are not (std NaN); "
            "move the wrist through several orientations to see them"
            + ("" if method == "ols" else f"; solved by OLS ({method} needs the full problem)"))
        changed: dict[str, float] = {}
        res, grip = _wrench_reduced(Y, w, Yc, wc, T, shared, lags,
                                    "the mass and the centre of mass across gravity",
                                    motion.gravity_dir if shared else None, changed)
        _note_offset_change(changed, notes)
        return res, grip, True
    if shared:
        if method != "ols":
            notes.append(f"solved by OLS ({method} is not applied to shared offsets)")
        changed = {}
        res, grip = _wrench_reduced(Y, w, Yc, wc, torch.eye(10, dtype=torch.float64), True,
                                    lags, "the inertial parameters", motion.gravity_dir,
                                    changed)
        _note_offset_change(changed, notes)
        return res, grip, False
    if not offsets:
        notes.append("F/T offsets not estimated (offsets=False, --no-offsets): the sensor is "
                     "taken as zeroed with nothing attached")
    elif motion.rotates:
        notes.append(f"F/T offsets estimated from this recording: the motion separates them "
                     f"from the weight (the sensor turned {motion.tilt_deg:.1f} deg against "
                     f"gravity; freeing them inflates the std of m and m c "
                     f"{motion.offset_inflation:.2g}x, at most {OFFSET_MAX_INFLATION:g}x "
                     "counts as separated)")
    if Yc is None or wc is None:
        res = identify(Y, w, method=method, offsets=offsets,  # type: ignore[arg-type]
                       correlation_lags=lags)
        return res, None, False
    joint = solve_joint(Yc, wc, Y, w, method=method, offsets=offsets,  # type: ignore[arg-type]
                        correlation_lags=lags)
    return joint.payload, joint.gripper, False


#: Smoothing velocities v_c [rad/s] of the effort route's Coulomb term f_c tanh(qd / v_c)
#: that :func:`_effort_solve` tries, 0 meaning sign(qd); it keeps the one with the smallest
#: residual. A real joint's (and MuJoCo's soft ``frictionloss``) friction goes through zero
#: smoothly; the velocity scale is not known beforehand (``benchmarks/identification.py``
#: measures the effort route with this choice).
COULOMB_VELOCITY_CANDIDATES: tuple[float, ...] = (0.0, 1e-3, 3e-3, 1e-2)


#: Relative std of drive gains (torque constants) that no reference recording calibrated,
#: for efforts recorded as currents times user-given constants. Universal Robots publish
#: none; on the real UR10e of ``benchmarks/real_ur10e.py`` the published identified
#: constants were 7-20 % off the controller's own per joint (J2 12 %, J3 16 %), which moved
#: the payload's mass by 13 %. 10 % per joint, independent, is the prior used to widen the
#: std; pass ``gain_std`` when the constants were measured.
DEFAULT_GAIN_STD: float = 0.10
#: Model Coulomb friction that grows with the torque a joint carries (``mu_j |e_j|
#: tanh(qd_j / v)``, shared by the recordings) in the payload's solve. Off: on the real
#: UR10e (mu = 0.064 on J2, 0.071 on J3) these columns made the no-reference mass worse
#: (-1.2 % -> -4.6 %) and the payload-free runs' false masses larger (worst |z| 1.4 ->
#: 3.6), although on the simulated perturbed unit, whose friction is exactly this model,
#: they take the reference route from -1.9 % to -0.5 % (``benchmarks/real_ur10e.py``,
#: measured 2026-12-17). The loaded / unloaded *difference* of a reference pair models it
#: (:mod:`torch_payload.usecases.drive_gains`), where it matters most.
LOAD_FRICTION: bool = False
LOAD_FRICTION_VELOCITY: float = 0.02
#: Model a torque ripple locked to the motor angle in the payload's solve: a_jh sin(h G q_j)
#: + b_jh cos(h G q_j) per joint, shared by the recordings, at the harmonics and gear ratio
#: of the calibrated prior's ``ripple`` term (:data:`torch_payload.models.prior.
#: RIPPLE_HARMONICS`, :data:`~torch_payload.models.prior.RIPPLE_GEAR_RATIO`). Off: on the
#: real UR10e the ripple is 0.04-0.88 N m (J2-J6) and these columns moved the mass by at
#: most 0.42 points, and the reference route's halves one up and one down (``benchmarks/
#: real_ur10e.py``'s ablation); on the simulated perturbed units (their ripple drawn from
#: the real spectrum, ``sim.plant``) they take the reference route from -1.18 ... -2.37 %
#: to -1.62 ... +0.10 % (``benchmarks/perturbed_reference.py``; with the earlier 6th
#: harmonic 2-5 times larger, from -1.80 ... -3.15 % to -0.07 ... -2.30 %). Also in the
#: reference pair's gain calibration (:func:`~torch_payload.usecases.drive_gains.
#: paired_gains`): two runs of one motion track it mrad apart, which at 606 rad^-1 (the 6th
#: harmonic) is a radian of the ripple's phase, so their difference does not cancel it. A joint that
#: moves much less than 2 pi / 101 rad in every recording makes its columns nearly constant
#: and collinear (an ill-conditioned solve).
RIPPLE: bool = False
#: A gain whose reference estimate is more uncertain than this (relative std) is not
#: applied: the joint keeps its constant and the uncalibrated gains' std.
GAIN_MAX_STD: float = 0.05
#: A joint's drive gain is calibrated on a reference recording where the reference's known
#: mass explains at least this fraction of the joint's recorded effort (rms): elsewhere the
#: gain trades off against the joint's friction and link terms and the data cannot tell.
GAIN_MIN_MASS_SHARE: float = 0.2


def _ripple_frequencies() -> tuple[tuple[int, ...], torch.Tensor]:
    """The harmonics h and h G [1/rad] of :data:`RIPPLE`'s columns (imported here: the GP
    models' module is not loaded by an identify that does not ask for them)."""
    from torch_payload.models.prior import RIPPLE_GEAR_RATIO, RIPPLE_HARMONICS

    return RIPPLE_HARMONICS, RIPPLE_GEAR_RATIO * torch.tensor(RIPPLE_HARMONICS,
                                                              dtype=torch.float64)


@dataclass
class _EffortRecording:
    sig: Signals
    payload: str | None  # "target", "reference" or None (robot alone)
    friction_group: int


@dataclass
class EffortSolve:
    """What the effort route identified besides the payload."""

    result: IdentificationResult
    coulomb_velocity: float
    gains: dict[str, Any] = field(default_factory=dict)


@dataclass
class _PlainFit:
    """A weighted least-squares fit without a body (the reference step), with the fields of
    :class:`IdentificationResult` that the effort route reads."""

    extra: torch.Tensor
    extra_names: tuple[str, ...]
    std: torch.Tensor
    residual_rms: torch.Tensor


def _plain_fit(Y: torch.Tensor, y: torch.Tensor, names: list[str], sig: Signals
               ) -> Any:
    """Least squares of ``y`` (N, 6) on ``Y`` (N, 6, p), each joint weighted by its residual
    std (two passes). The std is that of white residuals times the square root of the
    zero-phase filter's variance inflation (filtered rows carry fewer independent samples
    than rows: :func:`torch_payload.signal.filter_variance_inflation`)."""
    from torch_payload.signal import filter_variance_inflation

    # The weights are per joint, so each joint's rows are compressed once to their
    # triangular factor (Y_j = Q_j R_j, c_j = Q_j^T y_j): the weighted problem of every pass
    # is then the small stack of w_j [R_j | c_j], with the same solution and residual sum
    # of squares as the full one (orthogonal transforms), at a fraction of the cost.
    p = Y.shape[-1]
    R = torch.linalg.qr(torch.cat((Y, y[..., None]), -1).transpose(0, 1), mode="r").R
    R = R[:, : p + 1]  # (6, p + 1, p + 1): [R_j c_j; 0 rho_j], rho_j^2 what R_j leaves
    n_rows = Y.shape[0]
    x, w, rss = _weighted_passes(R, n_rows)
    A = (R[..., :p] * w[:, None, None]).reshape(-1, p)
    dof = max(n_rows * 6 - p, 1)
    s2 = float((rss * w.square()).sum()) / dof
    infl = filter_variance_inflation(sig.rate_hz, sig.pending_cutoff_hz, zero_phase=True)
    scale = A.norm(dim=0).clamp_min(1e-300)
    An = A / scale
    cov = torch.linalg.pinv(An.T @ An, rtol=1e-10, hermitian=True) / torch.outer(scale, scale)
    cov = cov * s2 * infl
    return _PlainFit(x, tuple(names), cov.diagonal().sqrt(), (rss / n_rows).sqrt())


def _weighted_passes(R: torch.Tensor, n_rows: int
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The two per-joint-weighted passes of :func:`_plain_fit` on each joint's rows
    compressed by an orthogonal transform, ``R`` (6, m, p + 1) (``[Y_j | y_j]``'s factor,
    or any rows with its Gram matrix): the solution x (p,), the final weights w (6,) and
    each joint's residual sum of squares (6,) at x."""
    p = R.shape[-1] - 1
    w = torch.ones(6, dtype=R.dtype)
    for _ in range(2):
        Rw = (R * w[:, None, None]).reshape(-1, p + 1)
        A, b = Rw[:, :p], Rw[:, p]
        # columns scaled to unit norm and an SVD solve with a relative cut-off: the link
        # columns are near-dependent, and an unscaled rank-revealing QR decides their rank
        # differently from run to run (the rounding of the BLAS), which flipped the choice
        # of the Coulomb smoothing
        scale = A.norm(dim=0).clamp_min(1e-300)
        x = torch.linalg.lstsq(A / scale, b[:, None], rcond=1e-10,
                               driver="gelsd").solution[:, 0] / scale
        # each joint's residual sum of squares from its factor: ||[R_j c_j] [-x; 1]||^2
        xe = torch.cat((-x, x.new_ones(1)))
        rss = (R @ xe).square().sum(-1)
        sd = (rss / n_rows).sqrt().clamp_min(1e-12)
        w = 1.0 / sd
    xe = torch.cat((-x, x.new_ones(1)))
    rss = (R @ xe).square().sum(-1)
    return x, w, rss


#: Without a reference, an effort recording whose uncalibrated drive gains alone leave the
#: mass more uncertain than this share of itself is refused (``allow_uncertain_gains``,
#: ``--allow-uncertain-gains`` give it anyway): the estimate cannot then be trusted to 5 %,
#: and what would make it so is known (a reference of known mass, or the controller's own
#: torque constants). On the real UR10e the dataset authors' constants (10 % each) left
#: 7-8 % of the mass for the gains, and the mass was 11-15 % low; the controller's own
#: (5 % each) 4 %, the mass within 2.6 % (``benchmarks/real_ur10e.py``).
GAIN_REFUSAL_SHARE: float = 0.05


#: An effort recording whose payload mass is not identified (within
#: :data:`~torch_payload.rigid_body.identification.Z_WARN` std of zero) with a std above
#: this share of the moving arm's own mass (the URDF's links from the base to the sensor
#: frame) is refused: such a std says the motion cannot tell a payload from none, and the
#: estimate is noise (the real UR10e's runs that move J1 or J5 alone: -295 +- 182 kg and
#: +2073 +- 954 kg, the arm 29 kg; the excitations' std 0.05-0.32 kg, their halves
#: included; one-off, 2026-12-18). A payload-free excitation is answered (its std is small).
UNIDENTIFIED_MASS_SHARE: float = 0.1


def unidentified_mass(mass: float, std: float, text: str, base: str, sensor: str,
                      recordings: Sequence[Dataset]) -> str | None:
    """What the effort route found where its mass is not identified and its std is above
    :data:`UNIDENTIFIED_MASS_SHARE` of the arm's mass (``"-295 +- 182 kg (...) with J2, J3
    held still"``: the joints that every one of ``recordings`` holds still, the usual
    cause); None where the mass is an answer."""
    from torch_payload.usecases._inputs import MOVES_RAD, arm_mass, joint_travel

    arm = arm_mass(text, base, sensor)
    if abs(mass) > Z_WARN * std or not (arm > 0 and std > UNIDENTIFIED_MASS_SHARE * arm):
        return None  # (a URDF without the links' masses gives no scale: answered)
    travel = np.max([joint_travel(ds) for ds in recordings], axis=0)
    still = [j + 1 for j, t in enumerate(travel) if not t >= MOVES_RAD]
    return (f"{mass:.4g} +- {std:.3g} kg (within {Z_WARN:g} std of zero, the std above "
            f"{100 * UNIDENTIFIED_MASS_SHARE:g} % of the arm's own {arm:.3g} kg)"
            + (f" with {', '.join(f'J{j}' for j in still)} held still" if still else ""))


def _refuse_unidentified_mass(res: IdentificationResult, text: str, base: str, sensor: str,
                              ds: Dataset) -> None:
    """Raise where :func:`unidentified_mass` finds the effort route's mass no answer."""
    found = unidentified_mass(float(res.parameters.mass), float(res.std[0]), text, base,
                              sensor, [ds])
    if found is None:
        return
    where = f" {ds.path}" if ds.path is not None else ""
    raise ValueError(
        f"--data{where}: expected a motion that identifies the payload's mass, found {found}"
        ": record a motion that moves the joints carrying the payload's weight through "
        "several postures (an excitation)")


def _refuse_uncertain_gains(res: IdentificationResult, calibrated: dict[str, Any],
                            gain_std: float, allow: bool) -> None:
    """Raise where the gains' part of the mass std is above :data:`GAIN_REFUSAL_SHARE` of a
    mass that the recording identifies (a payload-free run's mass of about zero is
    answered: its std says how near zero it is)."""
    mass, std = float(res.parameters.mass), float(res.std[0])
    from_gains = float(calibrated.get("mass_std_from_gains", 0.0))
    if allow or not abs(mass) > Z_WARN * std or not from_gains > GAIN_REFUSAL_SHARE * abs(mass):
        return
    raise ValueError(
        f"--reference: the drive gains are not calibrated (torque constants taken as "
        f"{100 * gain_std:g} % uncertain per joint), which alone leaves the payload's mass "
        f"+-{from_gains:.3g} kg ({100 * from_gains / abs(mass):.1f} %) uncertain around "
        f"{mass:.4g} kg, more than {100 * GAIN_REFUSAL_SHARE:g} %; give a loaded recording of "
        "known mass (--reference FILE --reference-mass KG), import the currents with the "
        "controller's own constants (--torque-constants controller), "
        + ("" if calibrated.get("effort_model") == "calibrated" else
           "calibrate the gains on the arm's own weight (--effort-model calibrated), ")
        + "pass --gain-std if the constants were measured, or --allow-uncertain-gains for "
        "this estimate anyway")


def gain_std_default(ds: Dataset) -> float:
    """:data:`DEFAULT_GAIN_STD` when the efforts were imported as currents times given
    constants, the smaller :data:`~torch_payload.datasets.importers.gains.
    CONTROLLER_GAIN_STD` with the controller's own fitted constants, 0 for efforts
    recorded as torques (a simulation's, or RTDE's current as torque)."""
    from torch_payload.datasets.importers.gains import CONTROLLER_GAIN_STD

    src = str(ds.metadata.extra.get("effort_source", ""))
    if "controller torque constants" in src:
        return CONTROLLER_GAIN_STD
    as_current = ("torque constants" in src or " x [" in src) and "x [1.0" not in src
    return DEFAULT_GAIN_STD if as_current else 0.0


def _effort_solve(dyn: RobotDynamics, recordings: list[_EffortRecording], method: str,
                  calibrate_links: bool = True, lags: int = 0, *,
                  reference_mass: float | None = None, gain_std: float | torch.Tensor = 0.0
                  ) -> EffortSolve:
    r"""Payload phi + shared robot corrections from the effort residuals of several recordings.

    Unknowns: phi_payload (rows of the recording holding the target payload), per-joint
    viscous + Coulomb friction per friction group (one per day / session), the reference
    payload's phi without its mass (rows of the reference recording; its mass is known and
    moved to the measurement side), per-joint drive-gain corrections ``d_j`` (true torque =
    (1 + d_j) x recorded effort, only with a reference, for joints where the reference's
    mass is seen: :data:`GAIN_MIN_MASS_SHARE`) and, with ``calibrate_links``, corrections
    to the links' identifiable inertial parameters (shared by all recordings):

    .. math:: e - \tau_{URDF} - m_{ref} Y_{ref,m} = Y_p \phi_p + F f + Y_{ref}' \phi_{ref}'
              - \mathrm{diag}(e) d + L \delta

    Only the identifiable combinations of the 10 x 6 link parameters are kept (a
    rank-revealing QR with column pivoting after projecting out the other columns). The
    Coulomb term's smoothing velocity is the candidate of
    :data:`COULOMB_VELOCITY_CANDIDATES` with the smallest residual sum of squares.

    Gains that are not calibrated carry ``gain_std`` (relative, per joint): their effect on
    phi_payload (the regression of each joint's effort column on the unknowns) is added to
    the covariance, so that the std covers what the constants do not know.
    """
    n_groups = 1 + max(r.friction_group for r in recordings)
    ref = next((r for r in recordings if r.payload == "reference"), None)
    # joints whose gain the reference's known mass can calibrate
    gain_joints: list[int] = []
    common = []
    for r in recordings:
        s = r.sig
        L: torch.Tensor | None
        if calibrate_links and isinstance(dyn, OnePassDynamics):
            tau, Yp_raw, L = dyn.identification_terms(s.q, s.qd, s.qdd)
        else:
            tau = dyn.joint_torques(s.q, s.qd, s.qdd, friction=False)
            Yp_raw = dyn.payload_regressor(s.q, s.qd, s.qdd)
            L = dyn.link_regressor(s.q, s.qd, s.qdd) if calibrate_links else None
        Yp = s.filter_rows(Yp_raw)
        links = s.filter_rows(L) if L is not None else None
        e = s.filter_rows(s.effort)
        y = e - s.filter_rows(tau)
        if r.payload == "reference":
            assert reference_mass is not None
            y = y - reference_mass * Yp[..., 0]
            # the known mass's weight fixes a gain; its inertial torques trade off against
            # the reference's unknown inertia (drive_gains.paired_gains)
            zero = torch.zeros_like(s.qd)
            weight = reference_mass * s.filter_rows(
                dyn.payload_regressor(s.q, zero, zero)[..., 0])
            share = weight.square().mean(0).sqrt() / e.square().mean(0).sqrt().clamp_min(1e-12)
            gain_joints = [j for j in range(6) if float(share[j]) >= GAIN_MIN_MASS_SHARE]
        common.append((r, Yp, links, e, y))
    # The candidates' rows differ only in their Coulomb columns: the first candidate's are
    # assembled once into one preallocated array (every link column), the others' Coulomb
    # columns are swapped in. Each joint's rows, with the measurements and the other
    # candidates' Coulomb columns, are factored once (Y_j = Q_j R_j): the identifiable link
    # columns and the Coulomb choice are both read off the small factors (an orthogonal
    # transform of the rows: the same Gram matrix, hence the same rank, solutions and
    # residuals as the rows themselves).
    n_rows = [len(y) for *_, y in common]
    starts = [sum(n_rows[:i]) for i in range(len(common))]
    n_tot = sum(n_rows)
    dt = common[0][3].dtype
    links0 = common[0][2]
    n_links = links0.shape[-1] if links0 is not None else 0
    names = [f"{kind}_{j + 1}" + (f"_g{g}" if n_groups > 1 else "")
             for g in range(n_groups) for j in range(6) for kind in ("viscous", "coulomb")]
    if LOAD_FRICTION:
        names += [f"load_coulomb_{j + 1}" for j in range(6)]
    harmonics, ripple_w = _ripple_frequencies() if RIPPLE else ((), torch.zeros(0))
    n_h = len(harmonics)
    names += [f"ripple_{kind}{h}_{j + 1}" for j in range(6) for h in harmonics
              for kind in ("sin", "cos")]
    if ref is not None:
        names += [f"reference_{n}" for n in PHI_NAMES[1:]]
    names += [f"gain_correction_{j + 1}" for j in gain_joints]
    first = 10 + len(names)
    fric0 = 10  # friction group g's 12 columns start at fric0 + 12 g
    load0 = fric0 + 12 * n_groups
    rip0 = load0 + (6 if LOAD_FRICTION else 0)
    ref0 = rip0 + 12 * n_h  # 2 n_h columns per joint
    gain0 = ref0 + (9 if ref is not None else 0)
    assert gain0 + len(gain_joints) == first  # the column blocks follow the names' order
    # numpy's allocations (huge pages for large arrays: torch's fault in a large array
    # page by page, which on a virtual machine costs as much as filling it)
    Y = torch.from_numpy(np.zeros((n_tot, 6, first + n_links), dtype=_np_dtype(dt)))
    yy = torch.from_numpy(np.empty((n_tot, 6), dtype=_np_dtype(dt)))

    def coulomb_cols(vc: float) -> list[tuple[slice, int, torch.Tensor]]:
        """Per recording: its rows, its friction group's first column, its columns."""
        return [(slice(st, st + nr), fric0 + 12 * r.friction_group, fr)
                for (r, *_), st, nr, fr in zip(common, starts, n_rows, frs[vc], strict=True)]

    viscous = [r.sig.filter_rows(r.sig.qd) for r, *_ in common]
    frs = {vc: [_filtered_friction(dyn, r.sig, vc, v) for (r, *_), v in zip(common, viscous,
                                                                         strict=True)]
           for vc in COULOMB_VELOCITY_CANDIDATES}
    vc0 = COULOMB_VELOCITY_CANDIDATES[0]
    for (rows_i, c0, fr), (r, Yp, links, e, y) in zip(coulomb_cols(vc0), common, strict=True):
        blk = Y[rows_i]
        if r.payload == "target":
            blk[..., :10] = Yp
        blk[..., c0:c0 + 12] = fr
        if LOAD_FRICTION:
            # Coulomb friction that grows with the carried torque, mu_j |e_j|, shared by
            # all recordings: a payload raises the friction it has to be moved against
            s_ = r.sig
            lf = s_.filter_rows(torch.tanh(s_.qd / LOAD_FRICTION_VELOCITY) * s_.effort.abs())
            blk[..., load0:load0 + 6] = torch.diag_embed(lf)
        if n_h:
            from torch_payload.usecases.drive_gains import ripple_columns

            rip = ripple_columns(r.sig.q.numpy(), ripple_w.numpy())
            blk[..., rip0:rip0 + 12 * n_h] = r.sig.filter_rows(torch.from_numpy(rip))
        if r.payload == "reference":
            blk[..., ref0:ref0 + 9] = Yp[..., 1:]
        for k, j in enumerate(gain_joints):
            blk[:, j, gain0 + k] = -e[:, j]
        if links is not None:
            blk[..., first:] = links
        yy[rows_i] = y
    # column k of the other candidates' Coulomb terms: joint j's rows, group g
    cands = list(COULOMB_VELOCITY_CANDIDATES)
    extra = torch.from_numpy(np.zeros((n_tot, 6, (len(cands) - 1) * n_groups),
                                      dtype=_np_dtype(dt)))
    for k, vc in enumerate(cands[1:]):
        for rows_i, c0, fr in coulomb_cols(vc):
            g = (c0 - fric0) // 12
            extra[rows_i, :, k * n_groups + g] = torch.diagonal(fr[..., 1::2], dim1=-2,
                                                                dim2=-1)
    P = Y.shape[-1]
    Yn, yn, en = Y.numpy(), yy.numpy(), extra.numpy()
    R = torch.stack([row_factor(torch.from_numpy(np.concatenate(
        (Yn[:, j], yn[:, j, None], en[:, j]), 1))) for j in range(6)])  # (6, C, C)
    if calibrate_links:
        # the identifiable link columns hardly depend on the Coulomb smoothing: chosen
        # once, with the first candidate's friction columns
        keep = _identifiable_columns(R[..., :P].reshape(-1, P), first=first)
        link_names = dyn.link_regressor_names
        names += [f"delta_{link_names[i]}" for i in keep]
    else:
        keep = []
    kept = list(range(first)) + [first + i for i in keep]
    has_target = any(r.payload == "target" for r in recordings)
    off = 0 if has_target else 10  # without a target its phi columns are left out
    sel = kept[off:] + list(range(P, R.shape[-1]))  # kept columns, y, the extra Coulomb
    Y = torch.from_numpy(Yn[..., kept])
    # the choice, and the chosen rows' factors: the solve's weighted passes start from them
    vc, Rk = _coulomb_best(R[..., sel], cands, n_tot, len(kept) - off, n_groups, off)
    if vc != vc0:
        for rows_i, c0, fr in coulomb_cols(vc):
            Y[rows_i, :, c0:c0 + 12] = fr
    if not any(r.payload == "target" for r in recordings):
        res = _plain_fit(Y[..., 10:], yy, names, recordings[0].sig)
    else:
        res = identify(Y, yy, method=method,  # type: ignore[arg-type]
                       extra_names=names, correlation_lags=lags, row_factors=list(Rk))
    gains: dict[str, Any] = {"calibrated_joints": [j + 1 for j in gain_joints]}
    if gain_joints:
        ex = res.extra
        assert ex is not None
        idx = [res.extra_names.index(f"gain_correction_{j + 1}") for j in gain_joints]
        off = len(res.std) - len(ex)
        gains["scale"] = {str(j + 1): 1.0 + float(ex[i]) for j, i in zip(gain_joints, idx,
                                                                          strict=True)}
        gains["scale_std"] = {str(j + 1): float(res.std[off + i]) for j, i in
                              zip(gain_joints, idx, strict=True)}
    stds = torch.as_tensor(gain_std, dtype=torch.float64).expand(6)
    free = [j for j in range(6) if j not in gain_joints and float(stds[j]) > 0]
    if free:
        # d phi / d d_j: the least-squares image of joint j's effort column (the bias a gain
        # error d_j leaves in the estimate is -d_j times it)
        A = Y.reshape(-1, Y.shape[-1])
        cols = []
        for j in free:
            col = torch.zeros(Y.shape[0], 6, dtype=Y.dtype)
            start = 0
            for _r, _Yp, _links, e, _y in common:
                col[start:start + len(e), j] = e[:, j]
                start += len(e)
            cols.append(col.reshape(-1))
        sens = torch.linalg.lstsq(A, torch.stack(cols, 1), rcond=1e-12,
                                  driver="gelsd").solution  # (p, len(free))
        extra_cov = (sens * stds[free].square()) @ sens.T
        cov = res.covariance + extra_cov
        res = dataclasses.replace(res, covariance=cov, std=cov.diagonal().clamp_min(0).sqrt())
        gains["gain_std"] = {str(j + 1): float(stds[j]) for j in free}
        gains["mass_std_from_gains"] = float(extra_cov[0, 0].sqrt())
    return EffortSolve(res, vc, gains)


def _np_dtype(dtype: torch.dtype) -> Any:
    """numpy's dtype for a torch float dtype."""
    return torch.empty(0, dtype=dtype).numpy().dtype


def _filtered_friction(dyn: RobotDynamics, sig: Signals, vc: float,
                       viscous: torch.Tensor | None = None) -> torch.Tensor:
    """``sig.filter_rows(dyn.friction_regressor(sig.qd, coulomb_velocity=vc))`` (N, n, 2 n),
    filtering only the 2 n channels that are not zero (joint j's columns 2 j, 2 j + 1 in
    its own row): the filter runs channel by channel, so those are the same numbers, and
    a zero channel stays zero. ``viscous``: ``sig.filter_rows(sig.qd)`` when the caller
    has it (the viscous columns do not depend on ``vc``)."""
    from torch_payload.kinematics.dynamics import coulomb_term

    n = dyn.n_joints
    if viscous is None:
        viscous = sig.filter_rows(sig.qd)
    coulomb = sig.filter_rows(coulomb_term(sig.qd, vc))
    out = torch.from_numpy(np.zeros((len(sig.qd), n, 2 * n), dtype=_np_dtype(sig.qd.dtype)))
    j = torch.arange(n)
    out[:, j, 2 * j] = viscous
    out[:, j, 2 * j + 1] = coulomb
    return out


def _coulomb_choice(first: tuple[torch.Tensor, torch.Tensor, list[str]],
                    frs: dict[float, list[torch.Tensor]], groups: list[int], n_groups: int,
                    *, has_target: bool) -> float:
    """The candidate of :data:`COULOMB_VELOCITY_CANDIDATES` whose plain per-joint-weighted
    fit (:func:`_plain_fit`'s passes) leaves the smallest residual sum of squares.

    Only the Coulomb columns change between the candidates: in joint j's rows, column
    ``10 + 12 g + 2 j + 1`` of friction group g (:meth:`RobotDynamics.friction_regressor
    <torch_payload.kinematics.RobotDynamics.friction_regressor>`). So each joint's rows
    ``[Y_j | y_j]`` of the first candidate are factored once together with the other
    candidates' Coulomb columns, ``Q_j [R_j] = [Y_j | y_j | C_j^2 ... C_j^K]``, and each
    candidate's fit runs on the columns of ``R_j`` that make up its own ``[Y_j | y_j]``
    (an orthogonal transform of its rows: the same solution and residuals), one QR in
    place of K. ``first``: the first candidate's rows, measurements and names
    (:func:`_effort_solve`); ``frs``: each candidate's filtered friction regressors per
    recording, ``groups`` their friction groups. :func:`_effort_solve` has those factors
    already and calls :func:`_coulomb_best` on them.
    """
    Y, yy, _ = first
    off = 0 if has_target else 10  # without a target its phi columns are left out
    Yb = Y[..., off:]
    N, _, P = Yb.shape
    cands = list(frs)
    extra = []
    for vc in cands[1:]:
        E = Y.new_zeros(N, 6, n_groups)
        start = 0
        for fr, g in zip(frs[vc], groups, strict=True):
            E[start:start + len(fr), :, g] = torch.diagonal(fr[..., 1::2], dim1=-2, dim2=-1)
            start += len(fr)
        extra.append(E)
    R = torch.linalg.qr(torch.cat((Yb, yy[..., None], *extra), -1).transpose(0, 1),
                        mode="r").R
    return _coulomb_best(R, cands, N, P, n_groups, off)[0]


def _coulomb_best(R: torch.Tensor, cands: list[float], N: int, P: int, n_groups: int,
                  off: int) -> tuple[float, torch.Tensor]:
    """:func:`_coulomb_choice` on the joints' factors ``R`` (6, m, P + 1 + (K - 1) G): the
    chosen smoothing and its rows' factors ``[Y_j | y_j]`` (6, m, P + 1)."""
    best_rss, best_vc, best_R = math.inf, cands[0], R[..., :P + 1]
    for k, vc in enumerate(cands):
        idx = torch.arange(P + 1).expand(6, P + 1).clone()
        if k > 0:
            for j in range(6):
                for g in range(n_groups):
                    idx[j, 10 + 12 * g + 2 * j + 1 - off] = P + 1 + (k - 1) * n_groups + g
        Rk = torch.stack([R[j][:, idx[j]] for j in range(6)])
        _, _, rss = _weighted_passes(Rk, N)
        total = float(((rss / N).sqrt() ** 2).sum())
        if total < best_rss:
            best_rss, best_vc, best_R = total, vc, Rk
    return best_vc, best_R


#: Relative size of a pivot below which a column adds no rank (rounding and the
#: regressor's float64 accuracy are ~1e-12; 1e-7 also drops combinations that the motion
#: excites too weakly to be worth an unknown).
BASE_PARAMETER_TOL = 1e-7

#: A link column whose norm is below this fraction of the largest link column's is taken as
#: zero (float64 rounding of the regressor is ~1e-15 relative; genuine columns of the shipped
#: robots on excitation motions are within 1e-4 of each other).
ZERO_COLUMN_RTOL = 1e-10


def _identifiable_columns(A: torch.Tensor, *, first: int) -> list[int]:
    """Indices (relative to ``first``) of columns of ``A[:, first:]`` that are independent
    of ``A[:, :first]`` and of each other, by pivoted QR of the projected columns."""
    import scipy.linalg

    norms = A.norm(dim=0)
    # a column that is zero but for rounding (a link's mass whose frame sits on the axes
    # before it: 1e-15 of the others) is no parameter; scaled to unit norm it would look
    # like one, and whether it did would depend on how the regressor was computed
    alive = torch.nonzero(norms[first:] > ZERO_COLUMN_RTOL * float(norms[first:].max())
                          )[:, 0] if norms.numel() > first else torch.zeros(0, dtype=torch.long)
    A = A / norms.clamp_min(1e-300)
    # A = Q R with R = [[R11, R12], [0, R22]]: the link columns with the first ones
    # projected out are Q2 R22, and a pivoted QR of the small R22 decides their rank and
    # order exactly as one of the M projected rows would (Q2 has orthonormal columns)
    R_all = torch.linalg.qr(torch.cat((A[:, :first], A[:, first:][:, alive]), 1), mode="r").R
    rest = R_all[first:, first:]
    _, R, piv = scipy.linalg.qr(rest.numpy(), mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rank = int((d > BASE_PARAMETER_TOL * max(d[0], 1e-300)).sum()) if d.size else 0
    return sorted(int(alive[i]) for i in piv[:rank])


def format_table(ident: Identified) -> str:
    """A readable table of the estimate, its std and, with ground truth, the errors."""
    p = ident.parameters
    std = ident.result.std
    truth = ident.truth
    names = ("m [kg]", "m cx", "m cy", "m cz", "Jxx", "Jxy", "Jxz", "Jyy", "Jyz", "Jzz")
    lines = [f"identified {ident.body} ({ident.source}, {ident.method}), "
             f"{ident.result.n_samples} samples, condition number "
             f"{ident.result.condition_number:.3g}, physically consistent: "
             f"{bool(ident.result.physically_consistent)}"]
    if ident.static:
        st = ident.static_summary()
        c, sc = st["com_across_gravity_m"], st["com_across_gravity_std_m"]
        g = st["gravity_direction"]
        lines.append(f"(nearly) static recording: identified only the mass and the centre "
                     f"of mass across gravity (gravity along [{g[0]:.3f}, {g[1]:.3f}, "
                     f"{g[2]:.3f}] in the measurement frame)")
        row = f"mass {st['mass_kg']:.4f} +- {st['mass_std_kg']:.2g} kg"
        if truth is not None:
            row += f" (truth {float(truth.mass):.4f})"
        lines.append(row)
        row = ("centre of mass across gravity [" + ", ".join(f"{1e3 * v:.2f}" for v in c)
               + "] +- [" + ", ".join(f"{1e3 * v:.2g}" for v in sc) + "] mm")
        if truth is not None:
            u = torch.tensor(g, dtype=torch.float64)
            tc = truth.com - (truth.com @ u) * u
            row += " (truth [" + ", ".join(f"{1e3 * v:.2f}" for v in tc.tolist()) + "])"
        lines.append(row)
        lines.extend(ident.result.warnings)
        lines.extend(ident.notes)
        if ident.fit_quality is not None:
            lines.append(ident.fit_quality.verdict())
        return "\n".join(lines)
    head = f"{'':>8} {'estimate':>13} {'std':>11}" + (f" {'truth':>13}" if truth else "")
    lines.append(head)
    for i, name in enumerate(names):
        row = f"{name:>8} {float(p.phi[i]):13.6g} {float(std[i]):11.3g}"
        if truth is not None:
            row += f" {float(truth.phi[i]):13.6g}"
        lines.append(row)
    c = p.com.tolist()
    lines.append(f"mass {float(p.mass):.4f} kg, centre of mass [{c[0] * 1e3:.2f}, "
                 f"{c[1] * 1e3:.2f}, {c[2] * 1e3:.2f}] mm (measurement frame)")
    if (err := ident.errors()) is not None:
        lines.append(f"errors vs ground truth: mass {err['mass_error_pct']:.3f} %, centre of "
                     f"mass {err['com_error_mm']:.2f} mm, inertia {err['inertia_error_pct']:.2f} %")
    lines.extend(ident.result.warnings)
    lines.extend(ident.notes)
    if ident.fit_quality is not None:
        fq = ident.fit_quality
        lines.append(f"{'':>8} " + " ".join(f"{a:>9}" for a in fq.axes))
        lines.append(f"{'residual':>8} " + " ".join(f"{v:9.3g}" for v in fq.residual_rms))
        lines.append(f"{'expected':>8} " + " ".join(f"{v:9.3g}" for v in fq.expected))
        lines.append(f"{'ratio':>8} " + " ".join(f"{v:9.2f}" for v in fq.ratio))
        lines.append(fq.verdict())
    return "\n".join(lines)

