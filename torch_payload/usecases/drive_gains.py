r"""Drive gains (current-to-torque constants) calibrated on a reference of known mass.

A real arm's efforts are currents times torque constants that nobody publishes exactly; on
the real UR10e of ``benchmarks/real_ur10e.py`` the published identified constants of joints
2 and 3 were 12 % and 16 % off the controller's own, and the payload's mass came out 13 %
low. A recording holding a known mass fixes the constants of the joints that mass loads.

When the reference and its robot-alone recording are the same motion (a loaded / unloaded
pair, the usual way to record them), :func:`paired_gains` uses their *difference*: after
aligning the two in time, everything the URDF does not know about the robot (link
parameters, rotor inertia, most of the friction) cancels, and per joint j

.. math:: (1 + d_j)\, \Delta e_j = m_{ref}\, Y_{m,j} + Y'_j \phi'_{ref}
          + f_{c,j} \Delta\tanh(\dot q_j / v_c) + f_{v,j} \Delta \dot q_j

(the robot's own torques at the two runs' slightly different states subtracted first, with
the URDF) with :math:`\Delta e` the loaded minus the unloaded effort, :math:`Y` the payload's
joint-torque regressor (mass column :math:`Y_m`, the others :math:`Y'`), the reference's
mass known and its centre of mass and inertia unknown, and a change of friction between the
runs. The recorded efforts are then scaled by ``1 + d_j``. Without such a pair the
alternative (:func:`torch_payload.usecases.identify`'s fallback) has to fit the robot's own
torques too, and a gain then trades off against the links' parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from torch_payload.datasets import EFFORT_COLUMNS, Q_COLUMNS, QD_COLUMNS, Dataset

__all__ = ["PAIR_MAX_RMS_RAD", "PairedGains", "align_pair", "paired_gains", "ripple_columns"]

#: Two recordings are the same motion when, aligned, their joint angles differ by less
#: than this rms [rad]: a planned motion executed twice differs by its tracking error
#: (0.05-0.1 mrad on the real UR10e pair; up to ~10 mrad with a heavy payload on a small
#: arm); a different motion differs by tenths of a radian.
PAIR_MAX_RMS_RAD: float = 0.01
#: Largest time shift between the two recordings' clocks searched around the motion
#: onsets [s], and the step of the fine search [s].
SHIFT_SEARCH_S: float = 0.5
SHIFT_STEP_S: float = 0.001
#: Joint speed that marks the motion's onset [rad/s].
ONSET_SPEED: float = 0.01
#: Coulomb smoothing of the friction-change columns [rad/s] (the real UR10e's friction
#: reached its Coulomb level at 0.02-0.05 rad/s).
COULOMB_VELOCITY: float = 0.02
#: Lag window of the gains' Newey–West covariance [s]: model leftovers on a real arm
#: change over the motion's own time scale (the excitations' harmonics are 0.05-1 Hz).
HAC_WINDOW_S: float = 1.0
#: Model the Coulomb friction that grows with the carried torque (the ablation of
#: ``benchmarks/real_ur10e.py`` switches it off).
LOAD_FRICTION: bool = True


@dataclass(frozen=True)
class PairedGains:
    """Per-joint gain scales (true torque / recorded effort), their std, and the pairing."""

    scale: dict[int, float]
    scale_std: dict[int, float]
    shift_s: float
    q_rms_rad: float
    n_samples: int
    #: mu_j of the Coulomb friction that grows with the carried torque (dimensionless:
    #: friction per N m carried), of the calibrated joints, from the pair's difference
    #: (empty without :data:`LOAD_FRICTION`)
    load_friction: dict[int, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"method": "paired difference", "shift_s": self.shift_s,
                "q_rms_rad": self.q_rms_rad, "n_samples": self.n_samples,
                "calibrated_joints": sorted(self.scale),
                "scale": {str(j): v for j, v in self.scale.items()},
                "scale_std": {str(j): v for j, v in self.scale_std.items()},
                "load_friction": {str(j): v for j, v in self.load_friction.items()}}


def _onset(t: np.ndarray, qd: np.ndarray) -> float:
    moving = np.flatnonzero(np.abs(qd).max(1) > ONSET_SPEED)
    return float(t[moving[0]]) if len(moving) else float(t[0])


def _interp(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t_new, t, x[:, k]) for k in range(x.shape[1])], 1)


@dataclass(frozen=True)
class _Match:
    reference_id: int
    alone_id: int
    shift_s: float
    q_rms_rad: float


def _best_shift(ta: np.ndarray, qa: np.ndarray, qda: np.ndarray, tb: np.ndarray,
                qb: np.ndarray, qdb: np.ndarray) -> tuple[float, float]:
    guess = _onset(tb, qdb) - _onset(ta, qda)
    best = (np.inf, guess)
    for step, lo, hi in ((0.01, guess - SHIFT_SEARCH_S, guess + SHIFT_SEARCH_S), (None, 0, 0)):
        if step is None:  # the fine search around the coarse optimum
            step, lo, hi = SHIFT_STEP_S, best[1] - 0.01, best[1] + 0.01
        for s in np.arange(lo, hi + step / 2, step):
            inside = (ta + s >= tb[0]) & (ta + s <= tb[-1])
            if inside.sum() < 0.5 * len(ta):
                continue
            d = qa[inside] - _interp(ta[inside] + s, tb, qb)
            rms = float(np.sqrt(np.mean(d * d)))
            if rms < best[0]:
                best = (rms, float(s))
    return best[1], best[0]


def align_pair(a: Dataset, b: Dataset) -> list[_Match]:
    """For each trajectory of ``a``, the trajectory of ``b`` and the shift ``s`` [s] that map
    it onto ``a`` best (``q_b(t + s) ~ q_a(t)``, over at least half of ``a``'s trajectory)
    and the rms joint-angle difference there [rad]; a search of :data:`SHIFT_SEARCH_S`
    around the difference of the motion onsets, at :data:`SHIFT_STEP_S`. Imports split
    recordings at gaps and restart each trajectory's clock, so pieces are matched one by
    one."""
    pieces_b = [(tid, g["t"].to_numpy(), g[Q_COLUMNS].to_numpy(), g[QD_COLUMNS].to_numpy())
                for tid, g in b.trajectories()]
    out = []
    for tid, g in a.trajectories():
        ta, qa, qda = g["t"].to_numpy(), g[Q_COLUMNS].to_numpy(), g[QD_COLUMNS].to_numpy()
        best = _Match(tid, -1, 0.0, np.inf)
        for tid_b, tb, qb, qdb in pieces_b:
            shift, rms = _best_shift(ta, qa, qda, tb, qb, qdb)
            if rms < best.q_rms_rad:
                best = _Match(tid, tid_b, shift, rms)
        out.append(best)
    return out


def ripple_columns(q: np.ndarray, frequencies: np.ndarray) -> np.ndarray:
    """The regressor of a torque ripple locked to the joint angles, ``(n, 6, 12 H)`` for
    ``q: (n, 6)`` and the H spatial frequencies w [1/rad]: joint j's rows hold sin(w q_j)
    and cos(w q_j), per frequency in turn, in its own 2 H columns (the others zero)."""
    w = np.asarray(frequencies, dtype=np.float64)
    ang = q[:, :, None] * w  # (n, 6, H)
    per_joint = np.stack((np.sin(ang), np.cos(ang)), -1).reshape(len(q), 6, -1)
    out = np.zeros((len(q), 6, 6 * per_joint.shape[-1]))
    for j in range(6):
        out[:, j, per_joint.shape[-1] * j:per_joint.shape[-1] * (j + 1)] = per_joint[:, j]
    return out


def paired_gains(dyn: Any, reference: Dataset, robot_alone: Dataset, reference_mass: float,
                 *, cutoff_hz: float | None, min_mass_share: float,
                 ripple_frequencies: np.ndarray | None = None) -> PairedGains | None:
    """Gain scales from a loaded / unloaded pair of the same motion, or None when the two
    recordings are not the same motion (:data:`PAIR_MAX_RMS_RAD`).

    ``ripple_frequencies`` (w [1/rad], ``usecases.identify.RIPPLE``): the difference of a
    torque ripple a sin(w q_j) + b cos(w q_j) at the two runs' angles is fitted beside the
    gains (per joint, shared by the runs).

    Joints where the known mass's weight explains less than ``min_mass_share`` of the
    difference's rms keep their constants (gravity does not load them through the mass).
    The std is Newey–West's over :data:`HAC_WINDOW_S` of lags, so that what the model
    leaves unexplained and changes slowly along the motion counts.
    """
    from torch_payload.signal import lowpass

    matches = [m for m in align_pair(reference, robot_alone)
               if m.q_rms_rad <= PAIR_MAX_RMS_RAD]
    if not matches:
        return None
    rate = reference.metadata.sample_rate_hz
    alone = dict(robot_alone.trajectories())
    ref = dict(reference.trajectories())
    rows_y: list[np.ndarray] = []
    rows_Y: list[np.ndarray] = []
    rows_e: list[np.ndarray] = []
    rows_g: list[np.ndarray] = []  # the unit mass's gravity torque alone
    for m in matches:
        fb, traj, shift = alone[m.alone_id], ref[m.reference_id], m.shift_s
        tb = fb["t"].to_numpy()
        qd_all_b = fb[QD_COLUMNS].to_numpy()
        qdd_all_b = np.gradient(qd_all_b, tb, axis=0)
        t = traj["t"].to_numpy()
        inside = (t + shift >= tb[0]) & (t + shift <= tb[-1])
        traj = traj[inside]
        if len(traj) < 60:
            continue
        t = traj["t"].to_numpy()
        q = traj[Q_COLUMNS].to_numpy()
        qd = traj[QD_COLUMNS].to_numpy()
        qdd = np.gradient(qd, t, axis=0)
        e_a = traj[EFFORT_COLUMNS].to_numpy()
        e_b = _interp(t + shift, tb, fb[EFFORT_COLUMNS].to_numpy())
        e_diff = e_a - e_b  # the recorded difference, which the gains scale
        q_b = _interp(t + shift, tb, fb[Q_COLUMNS].to_numpy())
        qd_b = _interp(t + shift, tb, qd_all_b)
        qdd_b = _interp(t + shift, tb, qdd_all_b)
        # the two runs track the plan a little differently: the robot's own torques at the
        # two states differ by that much (the URDF's error in it is second order)
        tau_a, tau_b = (dyn.joint_torques(torch.tensor(x), torch.tensor(xd),
                                          torch.tensor(xdd), friction=False).numpy()
                        for x, xd, xdd in ((q, qd, qdd), (q_b, qd_b, qdd_b)))
        de = e_diff - (tau_a - tau_b)
        qt = torch.tensor(q)
        Yp = dyn.payload_regressor(qt, torch.tensor(qd), torch.tensor(qdd)).numpy()
        zero = torch.zeros(len(t), 6, dtype=torch.float64)
        weight = dyn.payload_regressor(qt, zero, zero).numpy()[..., 0]
        rows_g.append(weight if cutoff_hz is None else lowpass(weight, rate, cutoff_hz))
        n = len(t)
        fr = np.zeros((n, 6, 18))
        for j in range(6):
            sa = np.tanh(qd[:, j] / COULOMB_VELOCITY)
            sb = np.tanh(qd_b[:, j] / COULOMB_VELOCITY)
            fr[:, j, 3 * j] = sa - sb
            fr[:, j, 3 * j + 1] = qd[:, j] - qd_b[:, j]
            # Coulomb friction that grows with the torque the joint carries (mu |tau|): on
            # the real UR10e mu = 0.064 (J2) and 0.071 (J3); without it the difference sees
            # a gain that changes with the sign of the joint's power
            if LOAD_FRICTION:
                fr[:, j, 3 * j + 2] = sa * np.abs(e_a[:, j]) - sb * np.abs(e_b[:, j])
        cols = np.concatenate((Yp, fr), -1)
        if ripple_frequencies is not None and len(ripple_frequencies):
            cols = np.concatenate((cols, ripple_columns(q, ripple_frequencies)
                                   - ripple_columns(q_b, ripple_frequencies)), -1)
        y = de
        if cutoff_hz is not None:
            cols = lowpass(cols, rate, cutoff_hz)
            y = lowpass(y, rate, cutoff_hz)
            e_diff = lowpass(e_diff, rate, cutoff_hz)
        rows_e.append(e_diff)
        rows_Y.append(cols)
        rows_y.append(y)
    if not rows_Y:
        return None
    Yall = np.concatenate(rows_Y)
    yall = np.concatenate(rows_y)
    eall = np.concatenate(rows_e)  # the recorded difference, which the gains scale
    # a gain is fixed by the known mass's *weight*: its inertial torques trade off against
    # the unknown inertia of the reference (a joint that gravity does not load, such as a
    # vertical base joint, keeps its constant)
    known = reference_mass * np.concatenate(rows_g)
    share = np.sqrt((known ** 2).mean(0)) / np.maximum(np.sqrt((yall ** 2).mean(0)), 1e-12)
    joints = [j for j in range(6) if share[j] >= min_mass_share]
    if not joints:
        return None

    def fit(sel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Y, yy, ee = Yall[sel], yall[sel], eall[sel]
        G = np.zeros((*Y.shape[:2], len(joints)))
        for k, j in enumerate(joints):
            G[:, j, k] = -ee[:, j]
        A = np.concatenate((Y[..., 1:], G), -1)
        b = yy - reference_mass * Y[..., 0]
        w = np.ones(6)
        for _ in range(2):
            x = np.linalg.lstsq((A * w[None, :, None]).reshape(-1, A.shape[-1]),
                                (b * w).reshape(-1), rcond=None)[0]
            w = 1.0 / np.maximum(np.sqrt(((b - A @ x) ** 2).mean(0)), 1e-12)
        # Newey–West (Bartlett) covariance over HAC_WINDOW_S of lags: the residuals are
        # low-passed noise and model leftovers that change slowly along the motion
        # (friction it misses, the current's lag, a ripple two runs do not share), so
        # neighbouring samples are not independent
        Aw = A * w[None, :, None]  # (n, 6, p)
        r = (b - A @ x) * w  # (n, 6)
        g = np.einsum("njp,nj->np", Aw, r)  # per-sample scores
        lags = max(1, int(HAC_WINDOW_S * rate))
        meat = g.T @ g
        for lag in range(1, min(lags, len(g) - 1) + 1):
            c = g[lag:].T @ g[:-lag]
            meat += (1.0 - lag / (lags + 1)) * (c + c.T)
        bread = np.linalg.pinv(Aw.reshape(-1, A.shape[-1]).T @ Aw.reshape(-1, A.shape[-1]))
        cov = bread @ meat @ bread
        k0 = A.shape[-1] - len(joints)
        return x[k0:], np.sqrt(np.diag(cov)[k0:]), x[:k0]

    n_all = len(yall)
    d, d_std, rest = fit(np.ones(n_all, dtype=bool))
    # rest: the payload's phi without m (9), then per joint Coulomb, viscous, mu (18)
    mu = ({j + 1: float(rest[9 + 3 * j + 2]) for j in joints} if LOAD_FRICTION else {})
    return PairedGains(
        scale={j + 1: 1.0 + float(d[k]) for k, j in enumerate(joints)},
        scale_std={j + 1: float(d_std[k]) for k, j in enumerate(joints)},
        shift_s=float(np.median([m.shift_s for m in matches])),
        q_rms_rad=float(max(m.q_rms_rad for m in matches)), n_samples=n_all,
        load_friction=mu)
