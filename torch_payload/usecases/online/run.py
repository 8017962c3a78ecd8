"""The run sample by sample (:func:`run_online`) and its result (:class:`OnlineRun`):
running estimate, convergence times, detections."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_payload.datasets import (
    Dataset,
)
from torch_payload.description.paths import urdf_text
from torch_payload.rigid_body import InertialParameters
from torch_payload.rigid_body.recursive import (
    DEFAULT_MEMORY_S,
    ChangeDetector,
    OnlineMethod,
    RecursiveEstimator,
    effort_estimator,
    forgetting_factor,
    wrench_estimator,
)
from torch_payload.signal import (
    DEFAULT_CUTOFF_HZ,
    DEFAULT_ORDER,
    filter_variance_inflation,
)
from torch_payload.usecases._inputs import (
    as_dataset,
    check_calibration_covers,
    check_robot,
    json_safe,
    robot_alone,
)
from torch_payload.usecases.online._constants import (
    COM_TOLERANCE_MM,
    DEFAULT_WRENCH_NOISE_STD,
    DETECTION_WINDOW_S,
    EFFORT_MIN_SPEED,
    MASS_TOLERANCES_PCT,
    SESSION_REOPEN_S,
    SOURCES,
    SWAP_KEY,
    _Array,
)
from torch_payload.usecases.online.calibrated import calibrated_effort_rows
from torch_payload.usecases.online.calibration import (
    Calibration,
    _effort_stream_rows,
    _fast_chain,
    _fast_kinematics,
    _friction_rows,
    _wrench_stream_rows,
    calibrate,
)
from torch_payload.usecases.online.signals import OnlineSignals, causal_preprocess
from torch_payload.usecases.online.step import OnlineStep, as_lists


@dataclass
class OnlineRun:
    """The running estimate over a recording and how fast it got there.

    Attributes:
        t: (N,) [s] stream time of each update (recordings and trajectories back to back).
        estimate: (N, p) the estimate after each update (phi first, then extra unknowns).
        std: (N, p) its standard deviation: the estimator's covariance times the
            filter's variance inflation (:func:`filter_variance_inflation`: filtered noise is
            correlated from sample to sample, which the recursion assumes it is not; only
            when the noise std came from the calibration, whose residuals were filtered),
            times the residuals' reduced chi-square so far where it exceeds 1
            (:attr:`~torch_payload.rigid_body.recursive.RecursiveEstimator.noise_scale`: model
            error that grows with the held body, or weights that were too small) and, for a
            payload estimated as effective minus a calibrated gripper, plus the gripper's
            covariance (F/T route).
        nis: (N,) normalised innovation squared of each update.
        names: the p unknowns.
        body: ``"payload"`` (gripper subtracted) or ``"effective"`` (gripper + payload).
        source, method: ``"wrench"``/``"effort"``, ``"rls"``/``"rtls"``.
        truth: per segment ``(t_start, t_end, body or None)``: the ground truth of the
            estimated body between swaps.
        swaps: stream times of the true payload changes (segment starts but the first).
        alarms: stream times of the detector's alarms; ``onsets`` its onset estimates.
        convergence: per segment ``{"t_start", "mass_2pct_s", "mass_1pct_s",
            "com_5mm_s", "final_mass_error_pct", "final_com_error_mm"}`` (seconds from the
            segment start; None: not within the tolerance at the segment's end).
        detections: per swap ``{"t_swap", "t_alarm", "delay_s", "onset_delay_s"}``
            (None: missed); ``false_alarms``: alarms not attributed to a swap.
        update_us: (N,) wall time of each estimator update [us]; with ``timed ==
            "step"`` (``run_online(per_sample=True)``) of each whole
            :class:`~torch_payload.usecases.online.step.OnlineStep`: physics, rows, row
            filter, update and change detection.
        calibration: the :class:`Calibration` used (or None).
        notes: what was assumed.
    """

    t: _Array
    estimate: _Array
    std: _Array
    nis: _Array
    names: tuple[str, ...]
    body: str
    source: str
    method: str
    truth: list[tuple[float, float, InertialParameters | None]]
    swaps: list[float]
    alarms: list[float]
    onsets: list[float]
    convergence: list[dict[str, Any]]
    detections: list[dict[str, Any]]
    false_alarms: int
    update_us: _Array
    calibration: Calibration | None
    forgetting: float
    rate_hz: float
    notes: list[str] = field(default_factory=list)
    #: what :attr:`update_us` timed: ``"update"`` or ``"step"`` (the whole online step)
    timed: str = "update"

    @property
    def final(self) -> InertialParameters:
        """The body phi at the end of the stream."""
        return InertialParameters(torch.from_numpy(self.estimate[-1, :10].copy()))

    @property
    def update_us_median(self) -> float:
        """Median wall time of one estimator update [us]."""
        return float(np.nanmedian(self.update_us))

    def mass(self) -> _Array:
        """(N,) [kg] running mass estimate."""
        return self.estimate[:, 0]

    def com(self) -> _Array:
        """(N, 3) [m] running centre of mass (MF), NaN where the mass is <= 0."""
        m = self.estimate[:, :1]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(m > 0, self.estimate[:, 1:4] / m, np.nan)

    def score_com_across_gravity(self, gravity_dir: Sequence[float]) -> None:
        """Score the centre of mass across gravity too, for a motion that does not turn the
        sensor against gravity (``gravity_dir`` (3,): gravity's direction in the sensor
        frame, MF axes, e.g. :attr:`Motion.gravity_dir
        <torch_payload.usecases.identify.Motion.gravity_dir>`): the centre of mass along
        it is then not in the data (the estimate there is its prior), as the batch route
        scores it. Adds ``com_across_gravity_5mm_s`` and
        ``final_com_across_gravity_error_mm`` to each :attr:`convergence` segment with a
        true centre of mass; :meth:`summary` prints them."""
        u = np.asarray(gravity_dir, dtype=np.float64)
        u = u / np.linalg.norm(u)
        com = self.com()
        for (t0, t1, body), seg in zip(self.truth, self.convergence, strict=True):
            if body is None or float(body.mass) <= 0:
                continue
            sel = (self.t >= t0) & (self.t < t1)
            d = com[sel] - body.com.numpy()
            err = 1000 * np.linalg.norm(d - (d @ u)[:, None] * u, axis=1)
            seg[f"com_across_gravity_{COM_TOLERANCE_MM:g}mm_s"] = time_to_stay_within(
                self.t[sel], err, COM_TOLERANCE_MM, t0)
            seg["final_com_across_gravity_error_mm"] = float(err[-1])

    def truth_at(self) -> tuple[_Array, _Array]:
        """Per update: the true mass (N,) [kg] and centre of mass (N, 3) [m] (NaN unknown)."""
        n = len(self.t)
        mt, ct = np.full(n, np.nan), np.full((n, 3), np.nan)
        for t0, t1, body in self.truth:
            if body is None:
                continue
            sel = (self.t >= t0) & (self.t < t1)
            mt[sel] = float(body.mass)
            ct[sel] = body.com.numpy()
        return mt, ct

    def to_dict(self, *, history: bool = False) -> dict[str, Any]:
        """Plain Python values for JSON; ``history`` adds the running estimate."""
        fin = self.final
        out: dict[str, Any] = {
            "body": self.body, "source": self.source, "method": self.method,
            "names": list(self.names), "forgetting": self.forgetting,
            "rate_hz": self.rate_hz, "n_updates": len(self.t),
            "duration_s": float(self.t[-1] - self.t[0]) if len(self.t) else 0.0,
            "final_phi": fin.phi.tolist(), "final_mass_kg": float(fin.mass),
            "final_com_m": fin.com.tolist(), "final_std": self.std[-1].tolist(),
            "final_extra": self.estimate[-1, 10:].tolist(),
            "convergence": self.convergence, "detections": self.detections,
            "false_alarms": self.false_alarms, "alarms_s": self.alarms,
            "update_us_median": self.update_us_median,
            "update_us_p99": float(np.nanpercentile(self.update_us, 99)),
            "timed": self.timed,
            "notes": list(self.notes),
        }
        rm = None if self.calibration is None else self.calibration.robot_model
        if self.source == "effort":
            out["calibrated"] = ({"effort_model": "urdf"} if rm is None else rm.to_dict())
        if history:
            out["t"] = self.t.tolist()
            out["estimate"] = self.estimate.tolist()
        return json_safe(out)

    def running(self, every_s: float = 1.0) -> str:
        """The running estimate, one line per ``every_s`` seconds of stream time (the first
        update at or after each multiple), alarms marked: what a controller printing its
        estimate as it moves would show.

        Raises:
            ValueError: for ``every_s <= 0``.
        """
        if not every_s > 0:
            raise ValueError(f"every_s: expected > 0 s, got {every_s}")
        # the first update at or after each multiple of every_s, found from the update
        # times (an O(updates) pass: a tiny every_s cannot make millions of marks)
        times = np.asarray(self.t, dtype=np.float64)
        k = np.floor((times + 1e-9) / every_s)
        idx = (np.flatnonzero(np.concatenate(([times[0] >= -1e-9], k[1:] > k[:-1])))
               if len(times) else np.zeros(0, dtype=np.int64))
        mass, com = self.mass(), self.com()
        lines = [f"{'t [s]':>8} {'mass [kg]':>10} {'std':>8} {'com x, y, z [mm] (MF)':>26}"]
        alarms = np.asarray(self.alarms)
        prev_t = -math.inf
        for i in idx:
            t = float(self.t[i])
            c = com[i] * 1e3
            flag = ("  <- payload change detected"
                    if alarms.size and ((alarms > prev_t) & (alarms <= t)).any() else "")
            com_s = ("" if not np.isfinite(c).all() else
                     f"{c[0]:8.1f} {c[1]:8.1f} {c[2]:8.1f}")
            lines.append(f"{t:8.2f} {mass[i]:10.4f} {self.std[i, 0]:8.4f} {com_s:>26}{flag}")
            prev_t = t
        return "\n".join(lines)

    def summary(self) -> str:
        """A few readable lines: the final body, convergence and detections."""
        fin = self.final
        c = fin.com.tolist()
        lines = [f"online {self.method} ({self.source}), {len(self.t)} updates, {self.body}: "
                 f"mass {float(fin.mass):.4f} kg, centre of mass [{c[0] * 1e3:.2f}, "
                 f"{c[1] * 1e3:.2f}, {c[2] * 1e3:.2f}] mm (MF); update "
                 f"{self.update_us_median:.1f} us median"]
        for i, seg in enumerate(self.convergence):
            def fmt(v: float | None, scored: bool = True) -> str:
                return "n/a" if not scored else ("not reached" if v is None else f"{v:.2f} s")
            tr = seg.get("truth")
            has_com = isinstance(tr, dict) and tr.get("com_m") is not None
            across = f"com_across_gravity_{COM_TOLERANCE_MM:g}mm_s"
            lines.append(
                f"segment {i} from {seg['t_start']:.2f} s: mass within 2 % after "
                f"{fmt(seg['mass_2pct_s'])}, 1 % after {fmt(seg['mass_1pct_s'])}, centre "
                f"of mass within 5 mm after {fmt(seg['com_5mm_s'], has_com)}"
                + (f" (across gravity: after {fmt(seg[across])})" if across in seg else "")
                + f"; final errors {seg['final_mass_error_pct']:.3f} %, "
                f"{seg['final_com_error_mm']:.2f} mm"
                + (f" ({seg['final_com_across_gravity_error_mm']:.2f} mm across gravity)"
                   if across in seg else ""))
        for d in self.detections:
            lines.append(f"payload change at {d['t_swap']:.2f} s: " + (
                "missed" if d["delay_s"] is None else
                f"detected after {d['delay_s'] * 1e3:.0f} ms"))
        if self.false_alarms:
            lines.append(f"false alarms: {self.false_alarms}")
        lines.extend(self.notes)
        return "\n".join(lines)


def time_to_stay_within(t: _Array, err: _Array, tol: float, t_start: float) -> float | None:
    """Seconds from ``t_start`` until ``err`` stays <= ``tol`` to the end of ``t``.

    ``err`` (N,) NaN counts as outside. None when the last sample is outside. The answer is
    the time of the first sample of the final run of samples within the tolerance.
    """
    ok = np.isfinite(err) & (err <= tol)
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    first = 0 if len(bad) == 0 else int(bad[-1]) + 1
    return float(t[first] - t_start)


def run_online(
    data: Dataset | str | Path | Sequence[Dataset | str | Path],
    *,
    calibration: Dataset | str | Path | Calibration | None = None,
    phi_gripper: InertialParameters | None = None,
    source: str = "wrench",
    method: OnlineMethod = "rls",
    memory_s: float = DEFAULT_MEMORY_S,
    detect: bool = True,
    robot: str | Path | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
    noise_std: Sequence[float] | None = None,
    prior_std: Sequence[float] | None = None,
    detector: ChangeDetector | None = None,
    filtering: str = "regressor",
    per_sample: bool = False,
    gain_std: float | None = None,
    skip_after_start_s: float = 0.0,
    effort_model: str = "auto",
) -> OnlineRun:
    """Run the online estimator over one or more recordings, sample by sample.

    Args:
        data: a recording (path or :class:`Dataset`), or several played back to back (a
            payload change between them is a swap); a recording made by
            :func:`swap_payload` carries its own swap.
        calibration: a gripper-only recording (batch-calibrated here with
            :func:`calibrate`) or a :class:`Calibration`. Gives ``phi_gripper`` (F/T route),
            the noise std and the friction prior (effort route).
        phi_gripper: the gripper's body, when known otherwise (overrides the
            calibration's). Without either the F/T route estimates gripper + payload
            (``body="effective"``).
        source: ``"wrench"`` or ``"effort"`` (needs a calibration with friction).
        method: ``"rls"`` or ``"rtls"``.
        memory_s: forgetting memory [s] (``inf``: no forgetting).
        detect: run the change detector (alarms boost phi's covariance).
        robot, base_frame, sensor_frame: the URDF and frames (hash-checked).
        cutoff_hz: causal low-pass cut-off [Hz]; None: the recorded signals as they are.
        noise_std: (6,) per-row noise std, overriding the calibration's.
        prior_std: prior std of the unknowns (default :data:`~torch_payload.rigid_body.
            online.WRENCH_PRIOR_STD` / the calibration's friction std).
        detector: a configured :class:`ChangeDetector` (default one at the data's rate).
        filtering: ``"regressor"`` (default): causal parallel filtering, the rows built
            from the recorded signals and then low-passed with the measurements (exact on
            noise-free data, whatever the cut-off); ``"signals"``: the signals low-passed
            first (the older way; the filter does not commute with the model's
            nonlinearity, sign(qd) above all). See :func:`causal_preprocess`.
        per_sample: drive each sample through an :class:`~torch_payload.usecases.online.
            step.OnlineStep` (physics, rows, row filter, update: what a controller runs
            every cycle) and time the whole step (:attr:`OnlineRun.update_us`), instead of
            building the rows vectorised over the recording first and timing the updates;
            the same numbers to rounding.
        gain_std: effort route: the relative uncertainty of each joint's drive gain
            (torque constant), as ``identify``'s ``--gain-std``; default from how the efforts
            were recorded (10 % for currents times given constants, 5 % for the
            controller's own, 0 for torques); with the calibrated robot model, the joints
            whose payload torque its weight's gain scales keep that gain's std. Its effect
            on the estimate (the same recursion run on each joint's effort alone, or on
            its payload torque with the calibrated model: its sensitivity) is added to the
            std, as the batch route adds it.
        skip_after_start_s: the samples within this long after each trajectory's start
            are not used: the estimate, its std and the change detector pass over them
            (their :attr:`OnlineRun.update_us` is NaN; in ``per_sample`` the step still runs
            its row filter). For measurements that an upstream filter restarted there, e.g.
            the wrench isolated by parallel-filtered GPs, whose filters start at rest on one
            noisy sample: a start-up transient that this run's row filter stretches further
            (:func:`~torch_payload.signal.start_up_time` with ``stages=2``), and that the
            estimator would otherwise learn and the detector take for a change of the body.
            Default 0: this run's own row filter starts from zero, which keeps the equation
            exact from the first sample.
        effort_model: effort route, with a calibration recording to calibrate here:
            ``"auto"``, ``"urdf"`` or ``"calibrated"`` (:func:`calibrate`); a given
            :class:`Calibration` carries its own (its ``robot_model``).

    Returns:
        :class:`OnlineRun`.
    """
    from torch_payload.usecases.identify import FILTERINGS, _robot_dynamics

    if source not in SOURCES:
        raise ValueError(f"--source: expected one of {', '.join(SOURCES)}, got {source!r}")
    if not (math.isfinite(skip_after_start_s) and skip_after_start_s >= 0):
        raise ValueError(f"skip_after_start_s: expected seconds >= 0, got {skip_after_start_s!r}")
    if filtering not in FILTERINGS:
        raise ValueError(f"--filtering: expected one of {', '.join(FILTERINGS)}, got "
                         f"{filtering!r}")
    items = [data] if isinstance(data, Dataset | str | Path) else list(data)
    if not items:
        raise ValueError("data: expected at least one recording, got none")
    datasets = [as_dataset(d, "data") for d in items]
    text = urdf_text(robot)
    for ds in datasets:
        check_robot(ds, text, "data")
    rates = {ds.metadata.sample_rate_hz for ds in datasets}
    if len(rates) != 1:
        raise ValueError(f"data: expected recordings of one sample rate, got {sorted(rates)}")
    rate = rates.pop()
    notes: list[str] = []
    cal: Calibration | None
    if isinstance(calibration, Calibration):
        cal = calibration
        uses_cal_noise = source == "effort" or (noise_std is None
                                                and bool(cal.wrench_noise_std))
        if uses_cal_noise and (cal.filtering, cal.cutoff_hz) != (filtering, cutoff_hz):
            raise ValueError(
                f"calibration: made for filtering={cal.filtering!r} at {cal.cutoff_hz} Hz, "
                f"but this run uses filtering={filtering!r} at {cutoff_hz} Hz; its noise "
                "std and friction belong to its own preprocessing: calibrate() with the "
                "run's settings, or pass noise_std")
        if source == "effort" and cal.joint_travel is not None:
            for ds in datasets:
                check_calibration_covers(ds, cal.joint_travel)
    elif calibration is not None:
        if source == "effort":  # (before calibrate(), whose friction fit fails first)
            calibration = robot_alone(calibration, text)
            for ds in datasets:
                check_calibration_covers(ds, calibration)
        cal = calibrate(calibration, robot=robot, base_frame=base_frame,
                        sensor_frame=sensor_frame, cutoff_hz=cutoff_hz,
                        effort=source == "effort", filtering=filtering,
                        effort_model=effort_model)
    else:
        cal = None
    gripper = phi_gripper if phi_gripper is not None else (None if cal is None
                                                           else cal.phi_gripper)
    if source == "effort" and (cal is None or cal.friction is None):
        raise ValueError("--calibration: the effort source needs a gripper-only recording to "
                         "calibrate the joints' friction; pass --calibration FILE.parquet")
    body = "payload" if (gripper is not None or source == "effort") else "effective"
    lam = forgetting_factor(memory_s, rate)
    det = detector if detector is not None else (ChangeDetector(6, rate) if detect else None)

    # the variance inflation of the filter whose residuals gave the calibrated noise std
    inflation = (1.0 if cal is None else filter_variance_inflation(
        rate, cal.cutoff_hz, zero_phase=cal.filtering == "signals"))
    if source == "wrench":
        noise_from_calibration = (noise_std is None and cal is not None
                                  and bool(cal.wrench_noise_std))
        ns_w: Sequence[float] = (
            noise_std if noise_std is not None else
            (cal.wrench_noise_std if cal is not None and cal.wrench_noise_std else
             DEFAULT_WRENCH_NOISE_STD))
        est = wrench_estimator(noise_std=ns_w, method=method, forgetting=lam,
                               prior_std=prior_std, detector=det)
        # the compiled kinematics (kinematics.compiled, tested equal to SensorKinematics): what a
        # controller loop calls, per sample or (here) over the recording
        fast = _fast_kinematics(text, base_frame, sensor_frame)
        phi_g = None if gripper is None else gripper.phi.to(torch.float64)
    else:
        assert cal is not None and cal.friction is not None and cal.friction_std is not None
        dyn = _robot_dynamics(text, base_frame, sensor_frame)
        fast = _fast_chain(text, base_frame, sensor_frame)
        phi_g = None
        noise_from_calibration = noise_std is None
        ns = noise_std if noise_std is not None else cal.effort_noise_std
        assert ns is not None
        # Calibration.friction_std is the coefficients' std (filtered residuals' correlation
        # included); the recursion weighs samples as independent, so it works in a scale
        # 1 / inflation of the truth (undone on the reported std below): so must its prior
        fr_scale = 1.0 / math.sqrt(inflation) if noise_from_calibration else 1.0
        est = effort_estimator(noise_std=ns, friction_mean=cal.friction,
                               friction_std=[v * fr_scale for v in cal.friction_std],
                               friction_names=dyn.friction_names,
                               method=method, forgetting=lam, detector=det)
        rm = cal.robot_model
        if rm is None:
            notes.append("effort route: the URDF's rigid-body model (gripper included) with "
                         "the joints' friction as unknowns, their prior from the calibration; "
                         f"joints slower than {EFFORT_MIN_SPEED:g} rad/s give no row")
        else:
            gains = ", ".join(f"J{j} {float(rm.model.gain[j - 1]):.4f}"
                              for j in rm.model.gain_joints)
            notes.append(
                "effort route through the robot model calibrated on the calibration "
                "recording (friction with its shape, rotor inertia, offsets, load friction"
                + (f", drive gains from the arm's own weight: {gains}" if gains else "")
                + "): the efforts minus its prediction against the payload's torques through "
                "those gains, with the change of the joints' friction as unknowns; joints "
                f"slower than {EFFORT_MIN_SPEED:g} rad/s give no row")
    if cutoff_hz is not None:
        what = ("of the regression rows and the measurements alike (parallel filtering)"
                if filtering == "regressor" else "of the signals")
        notes.append(f"causal {DEFAULT_ORDER}th-order Butterworth low-pass at {cutoff_hz:g} Hz "
                     f"{what}, not the zero-phase filter of the batch identification: "
                     "estimates lag the motion by the filter delay plus one sample")

    # ---- build the stream: rows, measurements, truth segments
    A_parts: list[np.ndarray] = []
    y_parts: list[np.ndarray] = []
    t_parts: list[np.ndarray] = []
    sigs: list[OnlineSignals] = []
    truth: list[tuple[float, float, InertialParameters | None]] = []
    swaps: list[float] = []
    offset = 0.0
    for k_ds, ds in enumerate(datasets):
        sig = causal_preprocess(ds, cutoff_hz=cutoff_hz, filtering=filtering)
        sigs.append(sig)
        if per_sample:
            pass  # the step builds the rows
        elif source == "wrench":
            A, y = _wrench_stream_rows(fast, sig, phi_g)
        else:
            assert cal is not None  # checked above: the effort source needs one
            Yp, y, moving = _effort_rows(fast, sig, cal)
            A = np.concatenate((Yp, _friction_rows(dyn, sig, moving, cal.coulomb_velocity)),
                               -1)
        # stream time: trajectories and recordings back to back, one sample apart
        t = np.empty_like(sig.t)
        tids = sig.trajectory_id
        for tid in np.unique(tids):
            sel = tids == tid
            ts = sig.t[sel]
            t[sel] = offset + (ts - ts[0])
            offset = float(t[sel][-1]) + 1.0 / rate
        if not per_sample:
            A_parts.append(A)
            y_parts.append(y)
        t_parts.append(t)
        t_first, t_last = float(t[0]), offset
        segs = _segments(ds, body, gripper, sig, t)
        if k_ds > 0:
            swaps.append(t_first)
        for j, (t0, b) in enumerate(segs):
            t1 = segs[j + 1][0] if j + 1 < len(segs) else t_last
            if j > 0:
                swaps.append(t0)
            truth.append((t0, t1, b))
    t_all = np.concatenate(t_parts)
    n_parts = [len(s.t) for s in sigs]
    if (note := _static_note(fast, sigs)) is not None:
        notes.append(note)
    if per_sample:
        step = OnlineStep(
            est, fast, source=source, rate_hz=rate,
            cutoff_hz=sigs[0].pending_cutoff_hz, order=sigs[0].order,
            phi_gripper=None if phi_g is None or source != "wrench" else phi_g.tolist(),
            coulomb_velocity=0.0 if cal is None else cal.coulomb_velocity,
            robot_model=None if cal is None or source != "effort" else cal.robot_model)
        sig_all = {k: as_lists(np.concatenate([getattr(s, k) for s in sigs]))
                   for k in ("q", "qd", "qdd", source)}
    tid_all = np.concatenate([s.trajectory_id for s in sigs])
    # a trajectory starts where the id changes, and at each recording
    new_traj = np.r_[True, tid_all[1:] != tid_all[:-1]]
    new_traj[np.cumsum(n_parts)[:-1]] = True
    first = new_traj.tolist()
    # samples not used: the first round(skip_after_start_s * rate) of each trajectory
    skip_n = round(skip_after_start_s * rate)
    skip = np.zeros(len(new_traj), dtype=bool)
    if skip_n > 0:
        for i0 in np.flatnonzero(new_traj):
            skip[i0 : i0 + skip_n] = True
    skipped = skip.tolist()
    if not per_sample:
        A_all = np.ascontiguousarray(np.concatenate(A_parts))
        y_all = np.ascontiguousarray(np.concatenate(y_parts))

    # ---- the sample-by-sample loop (what a robot's controller would run)
    n, p = len(t_all), est.p
    estimate = np.empty((n, p))
    std = np.empty((n, p))
    nis = np.empty(n)
    chi2 = np.empty(n)
    upd = np.empty(n)
    alarms: list[float] = []
    onsets: list[float] = []
    clock = time.perf_counter_ns
    update = est.update
    # A new recording may be a new session of the sensor too (the simulator draws the F/T
    # offsets per recording; a real sensor may have been re-zeroed in between): an alarm
    # within SESSION_REOPEN_S of a recording's start reopens the offsets as well as the body.
    starts = {int(i) for i in np.cumsum(n_parts)[:-1]}
    offset_cols = list(range(10, 16)) if source == "wrench" else []
    window = round(SESSION_REOPEN_S * rate)
    session_open_until = -1
    for i in range(n):
        if offset_cols and i in starts:
            session_open_until = i + window
        if per_sample:
            t0 = clock()
            if first[i]:
                step.start()
            changed = step(sig_all["q"][i], sig_all["qd"][i], sig_all["qdd"][i],
                           sig_all[source][i], use=not skipped[i])
        elif skipped[i]:
            changed = False
        else:
            t0 = clock()
            changed = update(A_all[i], y_all[i])
        if changed and i <= session_open_until:
            est.boost(columns=offset_cols)
            session_open_until = -1
        upd[i] = math.nan if skipped[i] else (clock() - t0) * 1e-3
        estimate[i] = est.estimate_numpy
        std[i] = np.sqrt(np.clip(np.diagonal(est.covariance_numpy()), 0, None))
        nis[i] = math.nan if skipped[i] else est.nis
        chi2[i] = est.noise_scale
        if changed and det is not None and det.last_event is not None:
            alarms.append(float(t_all[i]))
            onsets.append(float(t_all[min(det.last_event.onset, n - 1)]))

    if noise_from_calibration:
        # the weights are the std of filtered residuals (calibrate()): see
        # filter_variance_inflation; a user's noise_std is taken as raw sensor noise
        std *= math.sqrt(inflation)
    # residuals larger than the weights say (model error that grows with the held body:
    # the differentiated acceleration's noise times its mass): the covariance scaled by
    # the reduced chi-square of the residuals so far, as a batch fit scales by its
    # residual variance; never below the weights' own scale
    std *= np.sqrt(np.fmax(np.nan_to_num(chi2, nan=1.0), 1.0))[:, None]
    if source == "effort":
        from torch_payload.usecases.identify import gain_std_default

        gs = gain_std_default(datasets[0]) if gain_std is None else float(gain_std)
        assert cal is not None
        rm = cal.robot_model
        # per joint: the constants' std, or the weight's gain's where it scales the payload
        gs_j = np.full(6, gs) if rm is None else np.where(
            np.asarray(rm.payload_gain) != 1.0, np.asarray(rm.gain_std), gs)
        if gs_j.any():
            assert cal.friction_std is not None and ns is not None
            fr_std = [v * fr_scale for v in cal.friction_std]
            ns_e = ns
            sens = _gain_sensitivity(
                fast, dyn, sigs, cal, gs_j,
                lambda: effort_estimator(
                    noise_std=ns_e, friction_mean=[0.0] * len(fr_std), friction_std=fr_std,
                    friction_names=dyn.friction_names, method=method, forgetting=lam))
            std = np.sqrt(std**2 + sens**2)
            if rm is None:
                notes.append(
                    f"drive gains taken as {100 * gs:g} % uncertain per joint (the efforts "
                    "are currents times torque constants): the std includes their effect on "
                    "the estimate; calibrate them with a batch identify --reference")
            else:
                notes.append(
                    "the payload's drive gains taken as uncertain as "
                    + ", ".join(f"J{j + 1} {100 * float(v):.3g} %" for j, v in enumerate(gs_j))
                    + ": the std includes their effect on the estimate")
    if (source == "wrench" and gripper is not None and cal is not None and phi_gripper is None
            and cal.phi_gripper_covariance is not None):
        var_g = np.diagonal(np.asarray(cal.phi_gripper_covariance, dtype=np.float64))
        std[:, :10] = np.sqrt(std[:, :10] ** 2 + var_g)
    if source == "effort" and len(std):
        from torch_payload.usecases.identify import unidentified_mass

        found = unidentified_mass(float(estimate[-1, 0]), float(std[-1, 0]), text, base_frame,
                                  sensor_frame, datasets)
        if found is not None:  # (a stream is not refused at its end: said instead)
            notes.append(f"the motion does not identify the payload's mass: {found}; record "
                         "a motion that moves the joints carrying its weight through several "
                         "postures (an excitation)")
    run = OnlineRun(t=t_all, estimate=estimate, std=std, nis=nis, names=est.names, body=body,
                    source=source, method=method, truth=truth, swaps=swaps, alarms=alarms,
                    onsets=onsets, convergence=[], detections=[], false_alarms=0,
                    update_us=upd, calibration=cal, forgetting=lam, rate_hz=rate, notes=notes,
                    timed="step" if per_sample else "update")
    _score(run)
    return run


def _static_note(fast: Any, sigs: Sequence[OnlineSignals]) -> str | None:
    """A warning when the sensor frame hardly moves over the whole stream (the batch
    route's thresholds, :data:`~torch_payload.usecases.identify.STATIC_ACCEL` ...): only
    the mass and the centre of mass across gravity are then in the data; the rest of the
    running estimate is its prior."""
    from torch_payload.usecases.identify import STATIC_ACCEL, STATIC_ANG_ACCEL, STATIC_ANG_VEL

    sq = np.zeros(3)
    n = 0
    for sig in sigs:
        st = fast.sensor_state(sig.q, sig.qd, sig.qdd)
        sq += [float((np.asarray(x) ** 2).sum()) for x in (st.a, st.al, st.w)]
        n += len(sig.q)
    a, al, w = np.sqrt(sq / max(n, 1))
    if a < STATIC_ACCEL and al < STATIC_ANG_ACCEL and w < STATIC_ANG_VEL:
        return (f"static or nearly static recording (the sensor frame's rms acceleration "
                f"{a:.2g} m/s^2, {al:.2g} rad/s^2, {w:.2g} rad/s): only the mass and the "
                "centre of mass across gravity are in the data; the centre of mass along "
                "gravity and the inertia printed are the prior's (move the wrist through "
                "several orientations to see them)")
    return None


def _effort_rows(fast: Any, sig: OnlineSignals, cal: Calibration
                 ) -> tuple[_Array, _Array, _Array]:
    """The effort route's payload rows, measurements and moving mask: against the URDF's
    torques, or through the calibration's robot model where it has one."""
    if cal.robot_model is None:
        return _effort_stream_rows(fast, sig)
    return calibrated_effort_rows(cal.robot_model, sig)


def _gain_sensitivity(fast: Any, dyn: Any, sigs: Sequence[OnlineSignals],
                      cal: Calibration, gain_std: _Array,
                      make: Callable[[], RecursiveEstimator]) -> _Array:
    """``(N, p)``: the root-sum-square over joints of the estimate's response to each
    joint's drive gain's error of relative std ``gain_std`` ``(n,)``. A gain error ``d_j``
    adds ``d_j e_j`` to the joint's measurement, ``e_j`` (through the same mask and row
    filter) the joint's effort, or with the calibrated robot model (whose own gains are in
    its error) what is left of it after the model: the payload's torque; the recursion is
    linear in the measurements, so the response is the same recursion (prior mean zero, no
    change detection) run on that column alone."""
    parts = []
    for sig in sigs:
        Yp, y, moving = _effort_rows(fast, sig, cal)
        e = y if cal.robot_model is not None else sig.filter_rows(sig.effort * moving)
        parts.append((np.concatenate(
            (Yp, _friction_rows(dyn, sig, moving, cal.coulomb_velocity)), -1), e))
    A = np.ascontiguousarray(np.concatenate([a for a, _ in parts]))
    E = np.concatenate([e for _, e in parts])
    n, k, p = A.shape
    out = np.zeros((n, p))
    for j in range(k):
        if gain_std[j] == 0:
            continue
        est = make()
        y = np.zeros((n, k))
        y[:, j] = E[:, j] * gain_std[j]
        for i in range(n):
            est.update(A[i], y[i])
            out[i] += est.estimate_numpy**2
    return np.sqrt(out)


def _segments(ds: Dataset, body: str, gripper: InertialParameters | None,
              sig: OnlineSignals, t: _Array) -> list[tuple[float, InertialParameters | None]]:
    """(stream start time, truth of the estimated body) per payload segment of ``ds``."""
    md = ds.metadata

    def truth_of(phi_payload: Sequence[float] | None, spec: object) -> InertialParameters | None:
        if phi_payload is None:
            if spec != "none":
                return None  # unknown
            phi_payload = [0.0] * 10  # the simulator writes None for "no payload"
        phi = torch.tensor(phi_payload, dtype=torch.float64)
        if body == "effective":
            if md.phi_gripper is None:
                return None
            phi = phi + torch.tensor(md.phi_gripper, dtype=torch.float64)
        return InertialParameters(phi)

    segs: list[tuple[float, InertialParameters | None]] = [
        (float(t[0]), truth_of(md.phi_payload, md.extra.get("payload")))]
    swap = md.extra.get(SWAP_KEY)
    if isinstance(swap, dict):
        sel = np.flatnonzero((sig.trajectory_id == int(swap["trajectory_id"]))
                             & (sig.t >= float(swap["t"])))
        if len(sel):
            segs.append((float(t[sel[0]]), truth_of(swap.get("phi_payload"),
                                                    swap.get("payload"))))
    return segs


def _score(run: OnlineRun) -> None:
    """Fill convergence, detections and false alarms from the history and the truth.

    The mass error is relative to the true mass; for a segment without payload (mass 0,
    after a release) relative to the largest true mass of the run (the body released),
    and the centre of mass is not scored there.
    """
    mass, com = run.mass(), run.com()
    m_ref_all = max((float(b.mass) for _, _, b in run.truth if b is not None), default=0.0)
    for t0, t1, body in run.truth:
        sel = (run.t >= t0) & (run.t < t1)
        seg: dict[str, Any] = {"t_start": t0, "t_end": t1}
        m_true = math.nan if body is None else float(body.mass)
        m_ref = m_true if m_true > 0 else m_ref_all
        if body is None or not sel.any() or not m_ref > 0:
            seg.update({"mass_2pct_s": None, "mass_1pct_s": None, "com_5mm_s": None,
                        "final_mass_error_pct": math.nan, "final_com_error_mm": math.nan,
                        "truth": None})
            run.convergence.append(seg)
            continue
        ts = run.t[sel]
        err_m = 100 * np.abs(mass[sel] - m_true) / m_ref
        for tol in MASS_TOLERANCES_PCT:
            seg[f"mass_{tol:g}pct_s"] = time_to_stay_within(ts, err_m, tol, t0)
        seg["final_mass_error_pct"] = float(err_m[-1])
        if m_true > 0:
            err_c = 1000 * np.linalg.norm(com[sel] - body.com.numpy(), axis=1)
            seg[f"com_{COM_TOLERANCE_MM:g}mm_s"] = time_to_stay_within(
                ts, err_c, COM_TOLERANCE_MM, t0)
            seg["final_com_error_mm"] = float(err_c[-1])
            seg["truth"] = {"mass_kg": m_true, "com_m": body.com.tolist()}
        else:
            seg[f"com_{COM_TOLERANCE_MM:g}mm_s"] = None
            seg["final_com_error_mm"] = math.nan
            seg["truth"] = {"mass_kg": 0.0, "com_m": None}
        run.convergence.append(seg)
    used: set[int] = set()
    for t_sw in run.swaps:
        hit = next((j for j, ta in enumerate(run.alarms)
                    if j not in used and t_sw <= ta <= t_sw + DETECTION_WINDOW_S), None)
        if hit is None:
            run.detections.append({"t_swap": t_sw, "t_alarm": None, "delay_s": None,
                                   "onset_delay_s": None})
            continue
        used.add(hit)
        run.detections.append({"t_swap": t_sw, "t_alarm": run.alarms[hit],
                               "delay_s": run.alarms[hit] - t_sw,
                               "onset_delay_s": run.onsets[hit] - t_sw})
    run.false_alarms = len(run.alarms) - len(used)
