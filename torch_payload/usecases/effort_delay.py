r"""The lag of the recorded joint efforts (currents) behind the motion: estimate and undo.

A drive's current loop and the controller's logging put the current read at sample time
:math:`t` behind the joint state of the same row: the effort recorded at :math:`t` is the
torque of the motion at :math:`t - d`. With the delay :math:`d` known, the efforts are put
back on the motion's clock by :func:`shift_effort`,

.. math:: e'(t) = e(t + d)

(linear interpolation on the recorded ``t`` of each trajectory).

:func:`estimate_effort_delay` finds :math:`d` as the shift that minimises the residual of
the effort route's linear model, fitted to each recording separately: effort minus the
URDF's torques (no friction) against the payload regressor (a body behind the sensor frame
that the recording may hold), viscous + smoothed Coulomb friction, a Coulomb friction
growing with the torque carried (:math:`\mu_j |\tau_j| \tanh(\dot q_j / 0.02)`), a drive
gain per joint (:math:`(g_j - 1) \tau_j`; both with the URDF's torque :math:`\tau`, so that
no column moves with the shift), a constant offset per joint and corrections to the links'
inertial parameters (the identifiable combinations: the regressor's singular directions
below ``1e-10`` of its largest are dropped),

.. math:: \hat d = \arg\min_d \sum_r \big\| W P_r^\perp \big(e_r(t + d) - \tau_{URDF,r}\big)
          \big\|^2

with :math:`P_r^\perp` the projection off recording :math:`r`'s regressor columns and the
rows low-passed as the effort route does. A joint's rows near its velocity reversals are
left out (below ``reversal_velocity``, and as far around as the low-pass spreads them):
there friction switches with the direction of travel rather than with the sign of
:math:`\dot q` (stiction, pre-sliding; MuJoCo's soft ``frictionloss`` alike), which a
shift would mimic. :math:`W` weights each joint by the inverse of its residual rms at
:math:`d = 0` (so that the big shoulder torques do not decide alone). The scan is on a
grid of ``step_s`` over ``[-max_delay_s, max_delay_s]``, refined by a parabola through the
best point and its neighbours. The same rows enter every candidate (``max_delay_s`` is
trimmed from each end of every trajectory), so the residuals compare.

Its std is that of one Gauss–Newton step from :math:`\hat d`: with :math:`x = W P^\perp
\dot e(t + \hat d)` and :math:`r` the residual there,

.. math:: \operatorname{var}\hat d = \frac{\sum_{|k| \le L} w_k \sum_t g_t g_{t+k}}
          {\big(\sum_{t,j} x_{tj}^2\big)^2}, \qquad g_t = \sum_j x_{tj} r_{tj}

(Newey–West with Bartlett weights :math:`w_k = 1 - |k| / (L + 1)` over the low-pass's
correlation length :math:`L = \lceil 2\,\mathrm{rate} / \mathrm{cutoff} \rceil`): the
residuals are correlated in time and across joints. It covers the noise, not what the
model lacks.

Measured on the simulator: the lag of the URDF's own robot to 0.1 ms without noise
(``tests/usecases/test_effort_delay.py``); on perturbed units that have no lag, with
realistic noise, -0.4 to +1.7 ms (units 1-3, ``benchmarks/real_ur10e.py``) and -4.8 +-
0.6 ms (unit 6, 12 s, the test's recording): the unit's friction, Stribeck, gains and
ripple, which the model lacks or has only in shape, pass for a shift of a few ms, more
than the std says; the difference of two recordings of the same unit with and without a
lag is that lag within its std (the test). With every row kept (``reversal_velocity=0``),
MuJoCo's soft Coulomb friction alone passed for a lead of -8.5 ms on the URDF's own robot.

Measured on a real UR10e: ``benchmarks/real_ur10e.py``, ablation part (its table in
``benchmarks/README.md``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from torch_payload.datasets import (
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    Dataset,
)
from torch_payload.description.paths import default_urdf_path
from torch_payload.kinematics import OnePassDynamics
from torch_payload.signal import DEFAULT_CUTOFF_HZ, lowpass, lowpass_padlen
from torch_payload.usecases._inputs import as_dataset, check_robot

__all__ = ["DEFAULT_MAX_DELAY_S", "REVERSAL_VELOCITY", "EffortDelay", "estimate_effort_delay",
           "shift_effort"]

#: The largest lag scanned [s]: a current loop runs at kHz and a controller logs within a
#: few of its 2 ms cycles; 50 ms (5 samples at 100 Hz) is well beyond that and still short
#: against the excitation's periods (>= 0.5 s).
DEFAULT_MAX_DELAY_S: float = 0.05
#: Smoothing velocity of the Coulomb term [rad/s] in the delay's model (one of the effort
#: route's candidates; a real joint's friction goes through zero smoothly).
COULOMB_VELOCITY: float = 3e-3
#: A joint's rows are left out where its low-passed velocity is below this [rad/s] (and as
#: far around as the low-pass spreads): the friction of a real joint reaches its Coulomb
#: level at 0.02-0.05 rad/s (the real UR10e, ``benchmarks/real_ur10e.py``), MuJoCo's soft
#: frictionloss within 0.05 rad/s.
REVERSAL_VELOCITY: float = 0.05
#: Smoothing velocity of the load-dependent friction [rad/s] (the effort route's).
LOAD_FRICTION_VELOCITY: float = 0.02
#: Singular values below this fraction of the largest are rank deficiency (the link
#: parameters that no motion separates).
_RANK_RTOL: float = 1e-10


@dataclass(frozen=True)
class EffortDelay:
    """What :func:`estimate_effort_delay` found.

    Attributes:
        delay_s: the effort's lag behind the motion [s] (positive: the current comes
            later); :func:`shift_effort` with it undoes it.
        std_s: its standard deviation [s] (Newey–West, see the module docstring).
        per_joint_s: (6,) the shift that minimises each joint's own residual [s] (the
            common fit; a joint's std in ``per_joint_std_s``).
        per_joint_std_s: (6,) their std [s].
        candidates_s: the grid scanned [s]; ``rss``: the weighted residual sum of squares
            at each (dimensionless).
        rss_ratio: residual sum of squares at ``delay_s`` over that at 0 (1 when the lag
            explains nothing).
        at_bound: the best grid point is an end of the grid (widen ``max_delay_s``).
        n_samples: the (sample, joint) rows that entered the fit (a joint's rows near its
            velocity reversals are left out: :data:`REVERSAL_VELOCITY`).
    """

    delay_s: float
    std_s: float
    per_joint_s: tuple[float, ...]
    per_joint_std_s: tuple[float, ...]
    candidates_s: tuple[float, ...]
    rss: tuple[float, ...]
    rss_ratio: float
    at_bound: bool
    n_samples: int

    @property
    def z(self) -> float:
        """``delay_s / std_s``: how many std the lag is from none."""
        return self.delay_s / self.std_s if self.std_s > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["z"] = self.z
        return out


def shift_effort(data: Dataset | str | Path, delay_s: float) -> Dataset:
    """The recording with its efforts put ``delay_s`` earlier: ``effort'(t) = effort(t +
    delay_s)`` by linear interpolation on the recorded ``t`` of each trajectory (a lag of
    ``delay_s`` undone). Samples whose ``t + delay_s`` falls outside their trajectory are
    dropped; the other columns and the metadata are kept.

    Raises:
        ValueError: a non-finite delay, or one that leaves a trajectory with fewer than 2
            samples.
    """
    ds = as_dataset(data, "data")
    if not math.isfinite(delay_s):
        raise ValueError(f"delay_s: expected a finite delay [s], got {delay_s!r}")
    if delay_s == 0.0:
        return ds
    parts = []
    for tid, traj in ds.trajectories():
        t = traj["t"].to_numpy()
        keep = (t + delay_s >= t[0]) & (t + delay_s <= t[-1])
        if keep.sum() < 2:
            raise ValueError(f"delay_s: {delay_s:g} s leaves trajectory {tid} "
                             f"({t[-1] - t[0]:.3g} s long) without samples")
        out = traj.loc[keep].copy()
        e = traj[EFFORT_COLUMNS].to_numpy()
        ts = t[keep] + delay_s
        out[EFFORT_COLUMNS] = np.stack([np.interp(ts, t, e[:, j]) for j in range(e.shape[1])],
                                       1)
        parts.append(out)
    frame = pd.concat(parts, ignore_index=True)
    return Dataset(frame, ds.metadata)


@dataclass
class _Curve:
    """One recording's contribution, on the candidates' grid."""

    rss: np.ndarray  # (n_candidates, 6) per-joint weighted RSS
    n: int


def estimate_effort_delay(
    recordings: Dataset | str | Path | Sequence[Dataset | str | Path],
    *,
    robot: str | Path | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    max_delay_s: float = DEFAULT_MAX_DELAY_S,
    step_s: float | None = None,
    coulomb_velocity: float = COULOMB_VELOCITY,
    reversal_velocity: float = REVERSAL_VELOCITY,
) -> EffortDelay:
    """The lag of the recorded efforts behind the motion, common to ``recordings`` (the
    same unit: e.g. the payload recording and its calibration), see the module docstring.

    Args:
        recordings: one or several recordings (paths or datasets), each fitted with its own
            unknowns (payload, friction, offsets, link corrections); the lag is shared.
        robot, base_frame, sensor_frame: the URDF the recordings were made with (default
            the shipped UR5) and the chain's frames.
        cutoff_hz: the rows' low-pass [Hz] (the effort route's default).
        max_delay_s: the scan's half-width [s] (> 0).
        step_s: the grid step [s]; default a quarter of the sample period.
        coulomb_velocity: the Coulomb term's smoothing [rad/s].
        reversal_velocity: a joint's rows where its low-passed velocity is below this
            [rad/s], and as far around as the low-pass spreads them, are left out; 0 keeps
            every row (as the effort route's own fit does).

    Raises:
        ValueError: a bad argument, a recording of another robot, or no trajectory long
            enough for the scan (names the need).
    """
    items = [recordings] if isinstance(recordings, Dataset | str | Path) else list(recordings)
    if not items:
        raise ValueError("recordings: expected at least one recording, got none")
    if not (math.isfinite(max_delay_s) and max_delay_s > 0):
        raise ValueError(f"max_delay_s: expected a delay > 0 s, got {max_delay_s!r}")
    if not (math.isfinite(reversal_velocity) and reversal_velocity >= 0):
        raise ValueError(f"reversal_velocity: expected >= 0 rad/s, got {reversal_velocity!r}")
    if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ValueError(f"cutoff_hz: expected > 0 Hz, got {cutoff_hz!r}")
    urdf = Path(robot) if robot is not None else default_urdf_path()
    text = urdf.read_text()
    dss = [as_dataset(x, f"recordings[{i}]") for i, x in enumerate(items)]
    for i, ds in enumerate(dss):
        check_robot(ds, text, f"recordings[{i}]")
    rate = dss[0].metadata.sample_rate_hz
    if any(abs(ds.metadata.sample_rate_hz - rate) > 1e-9 * rate for ds in dss):
        raise ValueError("recordings: expected one sample rate, got "
                         f"{sorted({ds.metadata.sample_rate_hz for ds in dss})} Hz")
    step = 0.25 / rate if step_s is None else float(step_s)
    if not (math.isfinite(step) and 0 < step <= max_delay_s):
        raise ValueError(f"step_s: expected 0 < step <= max_delay_s, got {step_s!r}")
    k = math.floor(max_delay_s / step + 1e-9)
    grid = step * np.arange(-k, k + 1)
    dyn = OnePassDynamics(text, base_frame, sensor_frame)
    lags = math.ceil(2.0 * rate / cutoff_hz)  # identify.correlation_lags, not imported
    # (identify is a heavy module, and this one is meant to be called from it)

    pieces = [p for ds in dss for p in _pieces(ds, dyn, rate, cutoff_hz, max_delay_s,
                                               coulomb_velocity, reversal_velocity)]
    if not pieces:
        need = 2 * max_delay_s + (lowpass_padlen() + 1) / rate
        raise ValueError(f"recordings: no trajectory long enough for the delay scan (each "
                         f"needs more than {need:.3g} s); record longer motions")
    # weights: each joint's residual rms at no delay, over all pieces
    sq0 = sum((p.residual(0.0) ** 2).sum(0) for p in pieces)
    n_all = sum(p.n for p in pieces)
    n_joint = sum(p.keep.sum(0) for p in pieces)
    weight = 1.0 / np.sqrt(np.maximum(sq0 / np.maximum(n_joint, 1), 1e-24))
    rss = np.zeros((len(grid), 6))
    for p in pieces:
        for i, d in enumerate(grid):
            rss[i] += (p.residual(float(d)) ** 2).sum(0) * weight**2
    total = rss.sum(1)
    best, at_bound = _refine(grid, total)
    per_joint = tuple(_refine(grid, rss[:, j])[0] for j in range(6))
    std, _ = _gauss_newton_std(pieces, best, weight, lags)
    _, std_pj = zip(*(_gauss_newton_std(pieces, per_joint[j], weight, lags)
                      for j in range(6)), strict=True)
    at0 = float(np.interp(0.0, grid, total))
    at_best = float(sum((p.residual(best) ** 2).sum(0) @ weight**2 for p in pieces))
    return EffortDelay(
        delay_s=best, std_s=std, per_joint_s=per_joint,
        per_joint_std_s=tuple(float(s[j]) for j, s in enumerate(std_pj)),
        candidates_s=tuple(grid.tolist()), rss=tuple(total.tolist()),
        rss_ratio=at_best / at0 if at0 > 0 else 1.0, at_bound=at_bound, n_samples=n_all)


class _Piece:
    """One trajectory: its projector off the regressor and its low-passed efforts."""

    def __init__(self, t: np.ndarray, e_lp: np.ndarray, tau: np.ndarray, A: np.ndarray,
                 trim: int, keep: np.ndarray) -> None:
        self.t = t
        self.e_lp = e_lp  # (n_full, 6) low-passed efforts, the whole trajectory
        self.de_lp = np.gradient(e_lp, t, axis=0)
        self.trim = trim
        self.ts = t[trim:len(t) - trim]
        self.tau = tau  # (n, 6) low-passed URDF torques on the scanned rows
        self.keep = keep  # (n, 6) the (sample, joint) rows that enter the fit
        self.n = int(keep.sum())
        u, s, _ = np.linalg.svd(A.reshape(-1, A.shape[-1])[keep.reshape(-1)],
                                full_matrices=False)
        self.U = u[:, s > _RANK_RTOL * s[0]]

    def _shifted(self, x: np.ndarray, d: float) -> np.ndarray:
        return np.stack([np.interp(self.ts + d, self.t, x[:, j]) for j in range(6)], 1)

    def project_off(self, y: np.ndarray) -> np.ndarray:
        """(n, 6) ``y`` off the regressor, on the kept rows; zeros on the others."""
        f = y.reshape(-1)[self.keep.reshape(-1)]
        out = np.zeros(y.size)
        out[self.keep.reshape(-1)] = f - self.U @ (self.U.T @ f)
        return out.reshape(y.shape)

    def residual(self, d: float) -> np.ndarray:
        """(n, 6) residual of the shifted efforts off the regressor."""
        return self.project_off(self._shifted(self.e_lp, d) - self.tau)

    def slope(self, d: float) -> np.ndarray:
        """(n, 6) the residual's derivative in d."""
        return self.project_off(self._shifted(self.de_lp, d))


def _pieces(ds: Dataset, dyn: OnePassDynamics, rate: float, cutoff_hz: float,
            max_delay_s: float, vc: float, reversal: float) -> list[_Piece]:
    trim = math.ceil(max_delay_s * rate) + 1
    need = lowpass_padlen() + 1
    out = []
    for _tid, traj in ds.trajectories():
        if len(traj) < max(need, 2 * trim + 20):
            continue
        t = traj["t"].to_numpy()
        sl = slice(trim, len(t) - trim)
        q, qd, qdd = (torch.from_numpy(np.ascontiguousarray(traj[c].to_numpy()[sl]))
                      for c in (Q_COLUMNS, QD_COLUMNS, QDD_COLUMNS))
        with torch.no_grad():
            tau = dyn.joint_torques(q, qd, qdd, friction=False)
            n = len(q)
            offset = torch.eye(6, dtype=torch.float64).expand(n, 6, 6)
            # Coulomb friction growing with the torque carried, mu_j |tau_j| tanh(qd_j /
            # 0.02), with the URDF's torque for tau (from the efforts themselves, the
            # columns would move with the shift and pull the lag towards 0)
            load = torch.diag_embed(torch.tanh(qd / LOAD_FRICTION_VELOCITY) * tau.abs())
            # a drive gain per joint, (g_j - 1) tau_j, the URDF's torque again standing in
            # for the true one: left out, a gain error passed for a lead of several ms
            gain = torch.diag_embed(tau)
            A = torch.cat((dyn.payload_regressor(q, qd, qdd),
                           dyn.friction_regressor(qd, coulomb_velocity=vc), load, gain,
                           offset, dyn.link_regressor(q, qd, qdd)), -1)
        A_lp = lowpass(A.numpy(), rate, cutoff_hz, axis=0)
        tau_lp = lowpass(tau.numpy(), rate, cutoff_hz, axis=0)
        e_lp = lowpass(traj[EFFORT_COLUMNS].to_numpy(), rate, cutoff_hz, axis=0)
        # a joint's rows near its velocity reversals are left out (and as far around them
        # as the low-pass spreads them): there the friction switches with the motion's
        # direction of travel rather than with the sign of qd (stiction, pre-sliding;
        # MuJoCo's soft frictionloss alike), which a shift of the efforts would mimic
        slow = np.abs(np.asarray(lowpass(traj[QD_COLUMNS].to_numpy(), rate, cutoff_hz,
                                         axis=0))) < reversal
        spread = math.ceil(2.0 * rate / cutoff_hz)
        near = np.zeros_like(slow)
        for j in range(slow.shape[1]):
            hits = np.flatnonzero(slow[:, j])
            if len(hits):
                mark = np.zeros(len(slow) + 1, dtype=np.int64)
                np.add.at(mark, np.clip(hits - spread, 0, len(slow)), 1)
                np.add.at(mark, np.clip(hits + spread + 1, 0, len(slow)), -1)
                near[:, j] = np.cumsum(mark)[:-1] > 0
        keep = ~near[sl]
        if keep.sum() < 20:
            continue
        out.append(_Piece(t, np.asarray(e_lp), np.asarray(tau_lp), np.asarray(A_lp), trim,
                          keep))
    return out


def _refine(grid: np.ndarray, f: np.ndarray) -> tuple[float, bool]:
    """The minimum of ``f`` on ``grid``, refined by the parabola through its neighbours;
    and whether it lies at an end of the grid."""
    i = int(np.argmin(f))
    if i == 0 or i == len(grid) - 1:
        return float(grid[i]), True
    a, b, c = f[i - 1], f[i], f[i + 1]
    den = a - 2 * b + c
    h = float(grid[1] - grid[0])
    shift = 0.5 * (a - c) / den if den > 0 else 0.0
    return float(grid[i] + h * max(-0.5, min(0.5, shift))), False


def _gauss_newton_std(pieces: Sequence[_Piece], d: float, weight: np.ndarray, lags: int
                      ) -> tuple[float, np.ndarray]:
    """The std of the common delay and (6,) of each joint's own delay at ``d``."""
    num = 0.0
    den = 0.0
    num_j = np.zeros(6)
    den_j = np.zeros(6)
    for p in pieces:
        x = p.slope(d) * weight
        r = p.residual(d) * weight
        g = x * r  # (n, 6)
        num += _newey_west(g.sum(1), lags)
        num_j += np.array([_newey_west(g[:, j], lags) for j in range(6)])
        den += float((x**2).sum())
        den_j += (x**2).sum(0)
    std = math.sqrt(num) / den if den > 0 else math.inf
    std_j = np.where(den_j > 0, np.sqrt(num_j) / np.maximum(den_j, 1e-300), np.inf)
    return std, std_j


def _newey_west(g: np.ndarray, lags: int) -> float:
    """``sum_{|k| <= L} (1 - |k| / (L + 1)) sum_t g_t g_{t+k}`` of a series (n,)."""
    s = float(g @ g)
    for k in range(1, min(lags, len(g) - 1) + 1):
        s += 2.0 * (1.0 - k / (lags + 1)) * float(g[:-k] @ g[k:])
    return max(s, 0.0)
