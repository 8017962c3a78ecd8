r"""The effort route through the calibrated robot model (``identify --source effort
--effort-model calibrated``): the payload of a joint-effort recording, with the robot alone
learnt from its calibration recording first.

The other effort route (``--effort-model urdf``, :mod:`~torch_payload.usecases.identify`)
solves the payload, the friction and the links' corrections in one least-squares problem
over both recordings, with the drive gains as given. Here the work is split as the
study's serial isolation splits it:

1. The robot alone: a :class:`~torch_payload.models.RigidBodyPrior` calibrated on the
   calibration recording, its qd and qdd low-passed at the isolation's cut-off first
   (:data:`CALIBRATION_CUTOFF_HZ`; :meth:`~torch_payload.models.RigidBodyPrior.calibrate`,
   its default terms: per-joint friction with its shape through zero speed, rotor inertia,
   offset, load-dependent friction, and the drive gain ``g_j`` of the joints that carry the
   arm's weight, from that weight: the URDF's links say what torque the weight needs, the
   recording what effort was recorded for it).
2. Its error, held out: the same calibration fitted on each half of the calibration
   recording (every trajectory cut at its middle) and judged on the other half; the
   per-joint mean square is the model's error variance (the
   :func:`~torch_payload.usecases.effort_isolation.isolate_payload` std's part (c)).
3. The payload: :func:`~torch_payload.usecases.effort_isolation.isolate_payload` of the
   payload recording through the model (every trajectory long enough for the filter's
   edges, each filtered on its own; whole phi, Newey–West over its residuals, the
   model's error and the gains' uncertainty), the payload's joint torques
   :math:`\tau_p = Y_p \phi` scaled as the model scales the arm's: through the joint's
   drive gain and its load-dependent friction,

   .. math:: y_j - \hat y_j = \big(g_j + \mu_j t_j\, s_j\big)\, \tau_{p,j} + e_j,
             \qquad s_j = \frac{|\tau_{rb,j} + \tau_{p,j}| - |\tau_{rb,j}|}{\tau_{p,j}}

   (the secant of the friction's :math:`|\tau|`, from the estimate before: :data:`PASSES`
   passes starting at :math:`\mathrm{sign}(\tau_{rb,j})`). A reference of known mass
   (``--reference``) replaces ``g_j`` by what it calibrated, for the joints it calibrated;
   a reference *pair* (loaded / unloaded, one motion) also measures :math:`\mu_j` in its
   difference, and the robot model is then fitted with :math:`\mu` held at it (the
   robot alone tells it apart from the Coulomb friction badly, and the split between the
   two did not carry over to the payload's motion: on the five simulated units the
   reference cases went from -3.7 ... +1.1 % to -1.7 ... +2.3 %, on the real halves from
   +0.6 / -0.5 % to +0.1 / -0.3 %, ``benchmarks/``).
   Without a measured :math:`\mu`, on the joints that carry the arm (those with a
   weight gain) the change
   :math:`\delta\mu_j` of the load-dependent friction is fitted beside the payload
   (:data:`FRICTION_CHANGE`; the result's extra unknowns ``load_friction_change_j``): from
   the robot alone :math:`\mu_j` is weakly told apart from the Coulomb friction where the
   arm's torque varies little (the simulated perturbed units' J3: 0.010-0.049 for
   0.035-0.079; one-off 2026-12-18). With it the five units' reference cases (before
   the pair's mu was held) went from -4.6 ... +0.9 % to -3.7 ... +1.1 %, the real
   halves' from -0.9 / +0.9 % to -0.5 / +0.6 % (``benchmarks/``, one after the other).

The payload's drive gains: a reference's where it calibrated them (std its own); else the
arm's weight's where it was fitted and the constants are less sure than that gain (std
:data:`CALIBRATED_GAIN_STD`, the weight's gain being as right as the URDF's link masses,
and the spread of the gains fitted on the two halves, :attr:`RobotModel.gain_spread`, in
quadrature); else the constants (std the constants' default,
:func:`~torch_payload.usecases.identify.gain_std_default`, or ``--gain-std``: 0 for
efforts recorded as torques, whose arm-weight gain then only serves the arm's model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torch_payload.datasets import Dataset
from torch_payload.models.prior import DEFAULT_CALIBRATION_TERMS
from torch_payload.rigid_body import InertialParameters
from torch_payload.rigid_body.identification import IdentificationResult

__all__ = ["CALIBRATED_GAIN_STD", "EFFORT_MODELS", "CalibratedEffort", "RobotModel",
           "fit_robot_model", "identify_calibrated", "payload_gains", "resolve_effort_model"]

#: ``identify --effort-model``: ``urdf`` (one joint solve with the URDF's links and the
#: gains as given) or ``calibrated`` (this module).
EFFORT_MODELS: tuple[str, ...] = ("urdf", "calibrated")
#: Relative std of a drive gain fitted on the arm's own weight (the ``gain`` calibration
#: term): it is as right as the URDF's link masses and centres of mass. Measured on the
#: real UR10e's pair (``benchmarks/real_ur10e.py``, the authors' constants): the gains of
#: J2 / J3 from the unloaded run's own weight came out 4 / 6 % below those that the known
#: 2.805 kg payload calibrates (``--reference``, either half), J4's 4 % below and 4 %
#: above.
CALIBRATED_GAIN_STD: float = 0.05
#: The load-dependent friction mu_j (Coulomb friction per N m carried) that scales the
#: payload's torques: only a physical one, 0 <= mu_j <= this. A gear's is a few percent
#: (the real UR10e's J2 / J3 0.06 / 0.07); the calibration also fits mu_j on joints whose
#: arm torque is near zero, where it trades off against the friction and comes out
#: anything (that UR10e's J6 +102, J5 -0.19), and there it would multiply the payload's
#: small torque into nonsense.
LOAD_FRICTION_MAX: float = 0.3
#: Scale the payload's torques by the calibrated load-dependent friction (module doc).
LOAD_FRICTION: bool = True
#: Fit the change of the load-dependent friction's mu_j on the joints that carry the arm
#: (those with a weight gain) beside the payload: mu from the robot alone is weakly told
#: apart from the Coulomb friction where the arm's torque varies little.
FRICTION_CHANGE: bool = True
#: The robot model's calibration terms (:data:`~torch_payload.models.prior.CALIBRATION_TERMS`).
TERMS: tuple[str, ...] = DEFAULT_CALIBRATION_TERMS
#: The low-pass [Hz] of the robot model's inputs qd and qdd before its calibration (zero
#: phase, each trajectory on its own): :func:`fit_robot_model`'s default; the route passes
#: the isolation's cut-off (the same 10 Hz by default,
#: :data:`~torch_payload.usecases.effort_isolation.DEFAULT_CUTOFF_HZ`). A qd with noise
#: (and the qdd differentiated from it) biases the fitted drive gains: on the simulated
#: perturbed unit 4 with its gains alone and realistic noise, J2's came out 1.3 % high with
#: the recorded inputs and 0.06 % with these, and the box's mass -2.3 % against -0.8 %
#: (noise-free: -0.9 %); over units 1-5 with every effect the worst miss without a
#: reference went from 5.0 % to 3.5 %, while the real UR10e's pair moved by < 0.05 points
#: (its qd is the controller's, smoother; one-off, 2026-12-18).
CALIBRATION_CUTOFF_HZ: float = 10.0
#: Isolation passes with the load-dependent friction: the first at sign(tau_rb), then at the
#: secant of the estimate before (and the friction change's columns at it). On the real
#: UR10e's pair a third pass moved the mass by less than 0.03 g (one-off, 2026-12-18).
PASSES: int = 2


@dataclass(frozen=True)
class RobotModel:
    """The robot alone, calibrated (module doc, steps 1-2).

    Attributes:
        prior: the calibrated :class:`~torch_payload.models.RigidBodyPrior`.
        held_out_rms: ``(6,)`` [N m] each joint's rms on the held-out halves.
        rows: calibration rows; ``folds``: rows of each half.
        gain_halves: the gains fitted on each half.
    """

    prior: Any
    held_out_rms: torch.Tensor
    rows: int
    folds: tuple[int, int]
    gain_halves: tuple[torch.Tensor, torch.Tensor]

    @property
    def gain_spread(self) -> torch.Tensor:
        """``(6,)`` the fitted gains' statistical std from the halves: each half's gain has
        some std s, their difference sqrt(2) s, the whole recording's about s / sqrt(2),
        so ``|g_a - g_b| / 2`` (a two-sample estimate: rough, but from the data; where the
        motion hardly varies a joint's weight torque its gain trades off against the
        joint's offset and rotor inertia, and this is what shows it)."""
        return (self.gain_halves[0] - self.gain_halves[1]).abs() / 2

    @property
    def gain(self) -> torch.Tensor:
        """``(6,)`` the fitted drive gains (1 where not fitted)."""
        return self.prior.rigid_body_gain.detach().clone()

    @property
    def gain_joints(self) -> list[int]:
        """The joints (1-based) whose gain was fitted."""
        return list(self.prior.calibration.get("gain_joints", []))

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:class:`~torch_payload.usecases.effort_isolation.EffortPredictor`: the prior's
        efforts and the held-out mean square as a constant variance."""
        with torch.no_grad():
            mean = self.prior(x)
        return mean, self.held_out_rms.square().expand_as(mean).clone()


def resolve_effort_model(effort_model: str, ds: Dataset, method: str = "ols",
                         filtering: str = "regressor") -> str:
    """``identify --effort-model auto``'s choice: ``calibrated`` for efforts imported as
    currents times torque constants (a real robot's: the drive gains are not known, and
    the arm's own weight calibrates them; on the real UR10e's pair this route is within
    0.3 % with a reference and 4.9 % without, against 2.2 % and 15 % for ``urdf``,
    ``benchmarks/real_ur10e.py``), ``urdf`` for efforts recorded as torques (a
    simulation's, RTDE's torque: the gains are 1, and the joint solve over both recordings
    is the more accurate there: the nominal UR5's 1.2 kg box on 10 s excitations within
    0.4 % against 2.9 %, one-off 2026-12-18), and ``urdf`` for a ``method`` other than
    ols or a ``filtering`` other than parallel (``regressor``), which only that route has.
    An explicit choice is kept."""
    if effort_model != "auto":
        return effort_model
    from torch_payload.usecases.identify import gain_std_default

    return ("calibrated" if gain_std_default(ds) > 0 and method == "ols"
            and filtering == "regressor" else "urdf")


def _xy(frame: Any, fs: Any) -> tuple[torch.Tensor, torch.Tensor]:
    x = torch.from_numpy(frame[list(fs.inputs)].to_numpy("float64", copy=True))
    y = torch.from_numpy(frame[list(fs.targets)].to_numpy("float64", copy=True))
    return x, y


def _halves(frame: Any) -> np.ndarray:
    """``True`` for the rows in the first half (by sample) of their trajectory."""
    tid = frame["trajectory_id"].to_numpy()
    first = np.zeros(len(tid), dtype=bool)
    for k in np.unique(tid):
        rows = np.flatnonzero(tid == k)
        first[rows[: len(rows) // 2]] = True
    return first


def fit_robot_model(cal: Dataset, urdf: str, base_frame: str, sensor_frame: str, *,
                    load_friction: torch.Tensor | None = None,
                    cutoff_hz: float | None = CALIBRATION_CUTOFF_HZ) -> RobotModel:
    """Steps 1-2 of the module doc on the calibration recording ``cal``; with
    ``load_friction`` ``(6,)`` (a reference pair's mu) that term is held at it and the
    rest fitted around it. The model's inputs qd and qdd are low-passed first
    (:func:`_smoothed_inputs`, ``cutoff_hz``; None: as recorded).

    Raises:
        ValueError: a calibration recording too short to be halved (names it)."""
    from torch_payload.models import RigidBodyPrior, resolve_features

    fs = resolve_features("effort")
    frame = cal.frame
    first = _halves(frame)
    n_a, n_b = int(first.sum()), int((~first).sum())
    if min(n_a, n_b) < 200:
        raise ValueError(f"--calibration: expected a robot-alone recording of at least 400 "
                         f"samples (halved to judge the model on rows it was not fitted to), "
                         f"found {len(frame)}; record longer, or use --effort-model urdf")
    x, y = _xy(frame, fs)
    if cutoff_hz is not None:
        x = _smoothed_inputs(x, frame, fs, cal.metadata.sample_rate_hz, cutoff_hz)
    prior = RigidBodyPrior(fs, urdf, base_frame=base_frame, sensor_frame=sensor_frame)
    terms = TERMS
    if load_friction is not None:
        prior.load_friction.copy_(load_friction)
        terms = tuple(t for t in TERMS if t != "load_friction")
    # each fit starts from the URDF's numbers (a calibration's weak prior is the values
    # before): its buffers kept and put back, not a second build or a deep copy (0.4 s and
    # 0.2 s of a real identify's first call)
    urdf_state = {k: v.clone() for k, v in prior.state_dict().items()}
    sq = torch.zeros(6, dtype=torch.float64)
    gains = []
    for fit_rows in (first, ~first):
        sel = torch.from_numpy(fit_rows)
        prior.calibrate(x[sel], y[sel], terms=terms)
        gains.append(prior.rigid_body_gain.clone())
        with torch.no_grad():
            sq = sq + (prior(x[~sel]) - y[~sel]).square().mean(0)
        prior.load_state_dict(urdf_state)
    prior.calibrate(x, y, terms=terms)
    return RobotModel(prior=prior, held_out_rms=(sq / 2).sqrt(), rows=len(frame),
                      folds=(n_a, n_b), gain_halves=(gains[0], gains[1]))


def _smoothed_inputs(x: torch.Tensor, frame: Any, fs: Any, rate_hz: float,
                     cutoff_hz: float) -> torch.Tensor:
    """``x`` with its qd and qdd columns zero-phase low-passed at ``cutoff_hz``, each
    trajectory on its own (one too short for the filter's edges kept as recorded). The
    efforts are not filtered: their noise is the least-squares' own; noise in the
    regressors is not, it biases what it multiplies (errors in variables)."""
    from torch_payload.datasets import QD_COLUMNS, QDD_COLUMNS
    from torch_payload.signal import lowpass, lowpass_padlen

    cols = torch.tensor([list(fs.inputs).index(c) for c in (*QD_COLUMNS, *QDD_COLUMNS)])
    out = x.clone()
    tid = frame["trajectory_id"].to_numpy()
    for k in np.unique(tid):
        rows = torch.from_numpy(np.flatnonzero(tid == k))
        if len(rows) > lowpass_padlen():
            out[rows[:, None], cols] = lowpass(x[rows][:, cols], rate_hz, cutoff_hz, axis=0)
    return out


def payload_gains(model: RobotModel, gain_std: torch.Tensor, by_reference: set[int] | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """The drive gains that scale the payload's torques and their relative std, ``(6,)``
    each (module doc): the arm's weight's where it was fitted and the constants'
    ``gain_std`` is larger than that gain's own (:data:`CALIBRATED_GAIN_STD` with the
    halves' spread in quadrature); else 1 (the efforts as recorded) with the constants'
    std, and so on the joints a reference calibrated (``by_reference``, 1-based: their
    efforts are true torques already)."""
    gain = model.gain
    gstd = gain_std.to(torch.float64).clone()
    by_ref = by_reference or set()
    for j in range(1, 7):
        own = math.hypot(CALIBRATED_GAIN_STD,
                         float(model.gain_spread[j - 1] / model.gain[j - 1]))
        if j in model.gain_joints and j not in by_ref and gstd[j - 1] > own:
            gstd[j - 1] = own
        else:
            gain[j - 1] = 1.0
    return gain, gstd


def physical_load_friction(mu: torch.Tensor) -> torch.Tensor:
    """The load-dependent friction's ``mu`` ``(6,)`` that scales a payload's torques: only a
    physical one, ``0 <= mu <= LOAD_FRICTION_MAX`` (else 0)."""
    mu = mu.detach().to(torch.float64)
    return torch.where((mu >= 0) & (mu <= LOAD_FRICTION_MAX), mu, torch.zeros_like(mu))


class _PayloadTorque:
    """The payload's joint torques as the model records them (module doc, step 3): the
    chain's payload regressor times ``gain + load friction`` per row and joint."""

    def __init__(self, prior: Any, gain: torch.Tensor, load_friction: bool,
                 friction_joints: tuple[int, ...] = (),
                 mu: torch.Tensor | None = None) -> None:
        self.prior = prior
        self.gain = gain
        self.load_friction = load_friction
        self.friction_joints = friction_joints  # 0-based joints with a column d mu_j
        # the payload's mu_j: the prior's, or a reference pair's where given
        self.mu = physical_load_friction(prior.load_friction if mu is None else mu)
        self.phi: torch.Tensor | None = None  # the estimate of the pass before

    def payload_regressor(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor
                          ) -> torch.Tensor:
        from torch_payload.kinematics.dynamics import coulomb_term

        Y = self.prior.payload_regressor(q, qd, qdd).to(torch.float64)  # (N, 6, 10)
        scale = self.gain.expand(q.shape[0], 6)
        mu = self.mu
        with_mu = self.load_friction and bool(mu.any())
        extras = bool(self.friction_joints) and self.phi is not None
        if with_mu or extras:
            tau_rb = self.prior.chain_torques(self.prior.chain_state(q, qd, qdd))
        if with_mu:
            if self.phi is None:
                s = torch.sign(tau_rb)
            else:
                tau_p = Y @ self.phi[:10]
                small = tau_p.abs() < 1e-9
                s = torch.where(small, torch.sign(tau_rb),
                                ((tau_rb + tau_p).abs() - tau_rb.abs())
                                / torch.where(small, torch.ones_like(tau_p), tau_p))
            scale = scale + mu * coulomb_term(qd, self.prior.coulomb_velocity) * s
        out = Y * scale[..., None]
        if extras:
            assert self.phi is not None
            tau_p = Y @ self.phi[:10]
            t = coulomb_term(qd, self.prior.coulomb_velocity)
            extra = torch.zeros(*out.shape[:-1], len(self.friction_joints), dtype=out.dtype)
            for k, j in enumerate(self.friction_joints):
                # the payload's share of mu_j |tau_j| t_j: d mu_j times it
                extra[:, j, k] = t[:, j] * ((tau_rb[:, j] + tau_p[:, j]).abs()
                                            - tau_rb[:, j].abs())
            out = torch.cat((out, extra), -1)
        return out


@dataclass(frozen=True)
class CalibratedEffort:
    """What :func:`identify_calibrated` found: the ``result`` (phi of the payload, its
    covariance), the ``calibrated`` record for the JSON, the ``notes`` and the
    ``fit_quality`` (:class:`~torch_payload.usecases.identify.FitQuality`)."""

    result: IdentificationResult
    calibrated: dict[str, Any]
    notes: list[str]
    fit_quality: Any


def identify_calibrated(ds: Dataset, cal: Dataset, urdf: str, base_frame: str,
                        sensor_frame: str, *, cutoff_hz: float | None, gain_std: torch.Tensor,
                        reference_scale: torch.Tensor | None = None,
                        reference_joints: list[int] | tuple[int, ...] = (),
                        reference_load_friction: dict[str, float] | None = None,
                        load_friction: bool | None = None) -> CalibratedEffort:
    """The payload of ``ds`` through the robot model calibrated on ``cal`` (module doc).

    Args:
        ds, cal: the payload and the robot-alone recordings (efforts as recorded).
        urdf: the URDF's text; ``base_frame``, ``sensor_frame`` the chain.
        cutoff_hz: the isolation's low-pass [Hz] (``None``: the isolation's default).
        gain_std: ``(6,)`` relative std of each joint's drive gain: the constants' default
            (currents times constants), the reference's own for the joints it calibrated.
        reference_scale: ``(6,)`` true torque / recorded effort from a reference of known
            mass (1 where it calibrated nothing), for the ``reference_joints`` (1-based):
            both recordings' efforts are multiplied by it first, and the arm's weight
            calibrates the gains of the other joints only.
        reference_load_friction: per joint (``"2"``: ...) the load-dependent friction's
            mu that a reference pair's difference measured (:class:`~torch_payload.
            usecases.drive_gains.PairedGains`): it replaces the robot alone's for the
            payload's torques, and no change of it is fitted there.
        load_friction: scale the payload's torques by the load-dependent friction too
            (default :data:`LOAD_FRICTION`).

    Raises:
        ValueError: a calibration recording too short; a recording the isolation cannot
            use (each names the input).
    """
    from torch_payload.usecases.effort_isolation import DEFAULT_CUTOFF_HZ, isolate_payload

    load_friction = LOAD_FRICTION if load_friction is None else load_friction
    by_ref = {int(j) for j in reference_joints}
    if by_ref:
        assert reference_scale is not None
        ds, cal = _scaled_efforts(ds, reference_scale), _scaled_efforts(cal, reference_scale)
    held = None
    if reference_load_friction:
        held = torch.zeros(6, dtype=torch.float64)
        for key, v in reference_load_friction.items():
            held[int(key) - 1] = float(v)
    cutoff = DEFAULT_CUTOFF_HZ if cutoff_hz is None else cutoff_hz
    model = fit_robot_model(cal, urdf, base_frame, sensor_frame, load_friction=held,
                            cutoff_hz=cutoff)
    payload_gain, gstd = payload_gains(model, gain_std, by_ref)
    measured = {int(j) - 1 for j in (reference_load_friction or {})}
    fj = (tuple(j - 1 for j in model.gain_joints if j - 1 not in measured)
          if FRICTION_CHANGE and load_friction else ())
    chain = _PayloadTorque(model.prior, payload_gain, load_friction, fj)
    iso = None
    passes = PASSES if load_friction and bool(chain.mu.any()) else 1
    for k in range(max(passes, 2 if fj else 1)):
        iso = isolate_payload(ds, model, chain, cutoff_hz=cutoff, gain_std=gstd,
                              columns=10 + (len(fj) if k else 0), trajectory_id="all")
        chain.phi = iso.x
    assert iso is not None
    phi = InertialParameters(iso.x[:10])
    cov = iso.covariance
    std = cov.diagonal().clamp_min(0).sqrt()
    names = tuple(f"load_friction_change_{j + 1}" for j in fj)
    res = IdentificationResult(
        parameters=phi, extra=iso.x[10:] if fj else None, extra_names=names,
        covariance=cov, std=std,
        condition_number=iso.condition_number, condition_number_raw=iso.condition_number,
        rank=10 + len(fj),
        residual_rms=iso.residual_rms, noise_std=iso.residual_rms, n_samples=iso.rows,
        method="ols", physically_consistent=bool(phi.is_physically_consistent()),
        unconstrained_consistent=None)
    res = _with_warnings(res, std)
    from_gains = float(iso.covariance_gain[0, 0].clamp_min(0).sqrt())
    calibrated: dict[str, Any] = {
        "effort_model": "calibrated",
        "gain": {str(j): float(model.gain[j - 1]) for j in model.gain_joints},
        "gain_joints": model.gain_joints,
        "gain_halves": [g.tolist() for g in model.gain_halves],
        "payload_gain": {str(j + 1): float(payload_gain[j]) for j in range(6)},
        "gain_std": {str(j + 1): float(gstd[j]) for j in range(6)},
        "mass_std_from_gains": from_gains,
        "mass_std_model": float(iso.covariance_model[0, 0].clamp_min(0).sqrt()),
        "mass_std_noise": float(iso.covariance_hac[0, 0].clamp_min(0).sqrt()),
        "held_out_rms_Nm": model.held_out_rms.tolist(),
        "calibration_rows": model.rows, "folds": list(model.folds),
        "payload_load_friction": chain.mu.tolist() if load_friction else None,
        "terms": list(model.prior.calibration.get("terms", [])),
        "bandwidth_s": iso.bandwidth / iso.rate_hz,
        "trajectories": list(iso.trajectories),
    }
    fit = _fit_quality(ds, model, iso, cutoff)
    gains = ", ".join(f"J{j} {float(model.gain[j - 1]):.4f}" for j in model.gain_joints)
    notes = [
        "robot model: the URDF's rigid bodies with friction (its shape through zero speed), "
        "rotor inertia, offsets, load-dependent friction"
        + (" (held at the reference pair's: "
           + ", ".join(f"J{int(j)} {float(v):.3f}" for j, v in reference_load_friction.items())
           + ")" if reference_load_friction else "")
        + (f" and drive gains from the arm's own weight ({gains}: "
           + ("effort" if not by_ref else "effort scaled by the reference's gains")
           + " / URDF torque)" if gains else "")
        + f" calibrated on the calibration recording ({model.rows} samples); its error "
        f"judged on held-out halves: {', '.join(f'{v:.2f}' for v in model.held_out_rms)} "
        "N m rms (J1-J6), in the std",
        f"the payload isolated from {_trajectories(iso.trajectories)} ({iso.rows} "
        f"filtered samples, {cutoff:g} Hz); the std sums the residuals' Newey–West "
        f"({iso.bandwidth / iso.rate_hz:.2f} s), the model's held-out error and the gains' "
        f"(+-{from_gains:.3g} kg of mass)",
    ]
    return CalibratedEffort(result=res, calibrated=calibrated, notes=notes, fit_quality=fit)


def _trajectories(ids: tuple[int, ...]) -> str:
    if len(ids) == 1:
        return f"trajectory {ids[0]}"
    return f"trajectories {', '.join(map(str, ids))}"


def _with_warnings(res: IdentificationResult, std: torch.Tensor) -> IdentificationResult:
    """``res`` with the warnings of the solver's kind: m, Jxx, Jyy, Jzz within
    :data:`~torch_payload.rigid_body.identification.Z_WARN` std of zero, an estimate that
    is not physically consistent."""
    import dataclasses

    from torch_payload.usecases.identify import _significance_warnings

    out = list(_significance_warnings(res, std, "for this model's error"))
    if not res.physically_consistent:
        out.append("estimate is not physically consistent (its pseudo-inertia is not "
                   "positive definite): the inertia is weakly identified from joint efforts")
    return dataclasses.replace(res, warnings=tuple(out))


def _scaled_efforts(ds: Dataset, scale: torch.Tensor) -> Dataset:
    from torch_payload.datasets import EFFORT_COLUMNS

    frame = ds.frame.copy()
    frame[list(EFFORT_COLUMNS)] = frame[list(EFFORT_COLUMNS)].to_numpy() * scale.numpy()
    return Dataset(frame, ds.metadata)


def _fit_quality(ds: Dataset, model: RobotModel, iso: Any, cutoff_hz: float) -> Any:
    """The residual of the isolation (filtered, per joint) beside what the efforts' noise
    and the joint signals' noise leave through the same filter: the recording's noise model
    where it has one, else estimated from the recording itself."""
    from torch_payload.datasets import EFFORT_COLUMNS, QD_COLUMNS
    from torch_payload.models import resolve_features
    from torch_payload.signal import lowpass
    from torch_payload.usecases.identify import (
        _NOISE_SEED,
        MISFIT_RATIO,
        FitQuality,
        effort_noise_model,
    )

    frame = ds.frame[ds.frame["trajectory_id"] == iso.trajectory_id]
    fs = resolve_features("effort")
    x, _ = _xy(frame, fs)
    n = len(frame)
    eff = torch.from_numpy(frame[list(EFFORT_COLUMNS)].to_numpy("float64", copy=True))
    qd = torch.from_numpy(frame[list(QD_COLUMNS)].to_numpy("float64", copy=True))
    std, vstd, _, src = effort_noise_model(ds, [(eff, qd, [n])])
    gen = torch.Generator().manual_seed(_NOISE_SEED)
    white = torch.randn(n, 6, generator=gen, dtype=torch.float64) * std
    dx = torch.zeros_like(x)
    vn = torch.randn(n, 6, generator=gen, dtype=torch.float64) * vstd
    rate = iso.rate_hz
    dx[:, 6:12] = vn
    dx[:, 12:18] = torch.from_numpy(np.gradient(vn.numpy(), 1.0 / rate, axis=0))
    with torch.no_grad():
        dtau = model.prior(x + dx) - model.prior(x)
    edge = min(round(rate), max(0, n // 2 - 10))  # the isolation's edge_s of 1 s
    expected = lowpass(white + dtau, rate, cutoff_hz, axis=0)[edge:n - edge]
    expected = expected.square().mean(0).sqrt().clamp_min(1e-12)
    ratio = iso.residual_rms / expected
    return FitQuality(residual_rms=tuple(iso.residual_rms.tolist()),
                      expected=tuple(expected.tolist()), sensor_std=tuple(std.tolist()),
                      noise_source=src, chi2_reduced=float(ratio.square().mean()),
                      fired=bool((ratio > MISFIT_RATIO).any()), scale=1.0,
                      route="effort_calibrated")
