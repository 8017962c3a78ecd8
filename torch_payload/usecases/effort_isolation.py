r"""The payload isolated through a learned effort model: the study's serial isolation, for
joint efforts, with a std that knows the model's own error.

A model of the robot alone (an :class:`~torch_payload.lightning.EffortGP`, its
:class:`~torch_payload.models.GPPredictor`, or any predictor of the six efforts with a mean
and a variance) predicts what the joints would carry without the payload; the measured
efforts less that prediction are the payload's joint torques, linear in its mass and first
moment through the payload joint-torque regressor :math:`Y_p` (the chain's
``payload_regressor``, columns ``m, m c``: the inertia is not identifiable from such runs):

.. math:: \tau_p(t) = \tau(t) - \hat\tau_{robot}(t) = Y_p(q, \dot q, \ddot q)\, x + e(t),
          \qquad x = [m,\ m c_x,\ m c_y,\ m c_z]

Both sides are low-passed (zero phase, ``cutoff_hz``) and one trajectory's first and last
``edge_s`` (the filter's edges) are left out; joints are weighted by their residual rms
(an unweighted pass, then two weighted ones). ``x`` is the weighted least-squares
solution ``x = H^{-1} A^T W y``.

The std. The error :math:`e` is not white: beside the sensors' noise (white, correlated
only over the filter's impulse response) it holds the model's error, a smooth function of
the state. Part of that error looks exactly like a payload (a wrist link's mass off, a
tool the model half-learnt) and is absorbed into ``x``: it leaves no trace in the run's
residuals, so no estimate from the residuals alone can see it (on the real UR10e's
payload-free runs of ``benchmarks/real_ur10e_gp.py`` the white std put false masses of
50-55 g at 7-8 sigma, and a Newey–West estimate over the residuals still at 2.6-5.5). The
covariance is therefore the sum of three parts, :math:`B_j` the solve's map from joint
:math:`j`'s filtered torques to ``x``:

(a) the noise, through the filter: a Newey–West (Bartlett) estimate over the weighted
    scores :math:`g_t = A_t^T W r_t` of the run's own residuals,

    .. math:: \Omega = \sum_{|k| \le L} \Big(1 - \frac{|k|}{L+1}\Big) \sum_t g_t g_{t+k}^T,
              \qquad \mathrm{cov}_a = H^{-1} \Omega H^{-1}

    with the bandwidth :math:`L` from the data: Andrews' (1991) plug-in for the Bartlett
    kernel on AR(1) fits of the scores, never below the filter's ``ceil(2 rate / cutoff)``
    lags (those :mod:`~torch_payload.usecases.identify` uses for white noise through the
    filter) nor above a quarter of the rows. It also holds whatever of the model's error
    the residuals do show.

(b) the drive gains' uncertainty (``gain_std``, relative, per joint, independent): a gain
    error :math:`d_j` scales joint :math:`j`'s recorded effort; the model learnt the
    robot alone in the same recorded units, so what remains in the isolated torques is
    :math:`d_j` times their own joint-j column, whose image in ``x`` is the solve's
    sensitivity to it (as :func:`~torch_payload.usecases.identify.identify_payload`).

(c) the model's error: its calibrated predictive variance, correlated over the run,

    .. math:: \mathrm{cov}_c = \sum_j B_j\, F\, D_j C_j D_j\, F^T B_j^T

    with :math:`F` the low-pass, :math:`D_j` the model's calibrated std of joint
    :math:`j` less its own observation noise (``predict``'s variance minus the
    likelihood's, so the recalibration's excess over the model's own std counts as
    correlated: what the ELBO called noise on the training runs was partly model error),
    and :math:`C_j` the correlation of the GP's posterior over the run's rows
    (:func:`gp_error_covariance`): samples close in (q, qd, qdd) share their error, as a
    smooth model error does, however far apart in time, so a run that comes back to a
    state comes back to its error. Why not the correlation in time alone: the error that
    looks like a payload is correlated over the whole run, beyond any bandwidth; the
    posterior's correlation is the model's own statement of how its error is shared.
    For a predictor without a GP posterior (any object with ``predict``) :math:`C_j` is
    the Bartlett triangle over the bandwidth :math:`L` of (a) and :math:`D_j` its whole
    predictive std: weaker, since it cannot see an error shared beyond :math:`L`.

    Measured: simulated perturbed unit, calibrated prior of 16 s, a payload-free held-out
    run, a false 0.12 kg at |z| 0.9 (white std: 10; ``tests/usecases/``); the real UR10e's
    payload-free runs, 50-55 g at |z| <= 0.3: conservative there (the recalibrated std is
    the 95 % quantile of heavy-tailed errors, 1.6 times their rms on J1).

The result also carries the old white covariance (the weighted residual variance times the
filter's variance inflation, :func:`~torch_payload.signal.filter_variance_inflation`) as
``covariance_white``, for comparison: it is *not* part of the std.

    >>> from torch_payload.usecases.effort_isolation import isolate_payload
    >>> iso = isolate_payload("loaded.parquet", model, model.gp.prior)   # doctest: +SKIP
    >>> iso.mass_kg, iso.mass_std                                          # doctest: +SKIP
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd
import torch

from torch_payload.datasets import Q_COLUMNS, QD_COLUMNS, QDD_COLUMNS, Dataset, read_dataset
from torch_payload.signal import filter_variance_inflation, lowpass

__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "EffortIsolation",
    "EffortPredictor",
    "PayloadRegressor",
    "andrews_bandwidth",
    "gp_error_covariance",
    "isolate_payload",
    "newey_west",
]

#: Low-pass cut-off of the isolation [Hz]: identify's effort route's (10 Hz; the payload's
#: torques of an excitation run lie below it, the drives' noise mostly above).
DEFAULT_CUTOFF_HZ: float = 10.0
#: The bandwidth's upper bound as a share of the rows: a Bartlett estimate over more lags
#: than a quarter of the run has too few products per lag to mean anything.
MAX_BANDWIDTH_SHARE: float = 0.25


class EffortPredictor(Protocol):
    """What :func:`isolate_payload` needs of the effort model: ``predict(x)`` of the
    inputs ``x: (N, D)`` (columns ``feature_set.inputs`` when the model has one, else
    ``q_1..q_6, qd_1..qd_6, qdd_1..qdd_6``) in physical units, returning ``mean, var``:
    ``(N, 6)`` [N m] and [N m]^2, the robot alone."""

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]: ...


class PayloadRegressor(Protocol):
    """The chain (``ChainDynamics``, ``RobotDynamics``, ``RigidBodyPrior``):
    ``payload_regressor(q, qd, qdd) -> (N, 6, 10)``, the joint torques of a body held at
    the chain's sensor frame, linear in its phi."""

    def payload_regressor(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor
                          ) -> torch.Tensor: ...


@dataclass(frozen=True)
class EffortIsolation:
    """The payload isolated through an effort model (module doc).

    Attributes:
        x: ``(4,)`` ``[m kg, m cx, m cy, m cz kg m]``, the sensor frame's origin and axes;
            ``(10,)`` the whole phi (:data:`~torch_payload.rigid_body.PHI_NAMES`, the
            inertia about that origin) where :func:`isolate_payload` was asked for it, and
            after it the chain's extra unknowns where asked for more.
        covariance: ``(p, p)`` of ``x``: the sum of the three parts below.
        covariance_hac: (a), Newey–West over the run's residuals.
        covariance_model: (c), the model's calibrated error, correlated.
        covariance_gain: (b), the drive gains.
        covariance_white: the white least-squares covariance with the filter's inflation
            (the std before; not in ``covariance``).
        bandwidth: the Newey–West lags used; ``rate_hz`` the recording's rate.
        residual_rms: ``(6,)`` [N m] of the filtered fit; ``model_std``: ``(6,)`` [N m] the
            rms of :math:`D_j` (part (c)) over the same rows.
        rows: filtered rows in the solve; ``trajectory_id``: the trajectory used (with
            ``"all"`` the longest), ``trajectories`` all those used.
        condition_number: of the weighted, column-scaled regressor.
    """

    x: torch.Tensor
    covariance: torch.Tensor
    covariance_hac: torch.Tensor
    covariance_model: torch.Tensor
    covariance_gain: torch.Tensor
    covariance_white: torch.Tensor
    bandwidth: int
    rate_hz: float
    residual_rms: torch.Tensor
    model_std: torch.Tensor
    rows: int
    trajectory_id: int
    condition_number: float = math.nan
    trajectories: tuple[int, ...] = ()

    @property
    def std(self) -> torch.Tensor:
        """``(p,)`` the std of :attr:`x`."""
        return self.covariance.diagonal().clamp_min(0).sqrt()

    @property
    def mass_kg(self) -> float:
        return float(self.x[0])

    @property
    def mass_std(self) -> float:
        return float(self.std[0])

    @property
    def mass_std_white(self) -> float:
        """The mass std of the white covariance alone (the std before)."""
        return float(self.covariance_white[0, 0].clamp_min(0).sqrt())

    @property
    def first_moment_kgm(self) -> torch.Tensor:
        """``(3,)`` [kg m] ``m c``."""
        return self.x[1:4]

    @property
    def com_m(self) -> torch.Tensor:
        """``(3,)`` [m] ``c = (m c) / m``; NaN where the mass is under 1 g (a payload-free
        run: the centre of mass of nothing)."""
        if abs(self.mass_kg) < 1e-3:
            return torch.full((3,), math.nan, dtype=torch.float64)
        return self.x[1:4] / self.x[0]

    @property
    def com_std(self) -> torch.Tensor:
        r"""``(3,)`` [m] first-order std of :attr:`com_m`: the Jacobian of
        :math:`c = (mc)/m`, :math:`\partial c/\partial m = -c/m`,
        :math:`\partial c/\partial (mc) = I/m`, through :attr:`covariance`."""
        if abs(self.mass_kg) < 1e-3:
            return torch.full((3,), math.nan, dtype=torch.float64)
        m = self.x[0]
        c = self.x[1:4] / m
        J = torch.cat((-(c / m)[:, None], torch.eye(3, dtype=torch.float64) / m), 1)
        return (J @ self.covariance[:4, :4] @ J.T).diagonal().clamp_min(0).sqrt()

    def z(self, mass_kg: float = 0.0) -> float:
        """The mass error against ``mass_kg`` in stds (0: a payload-free run)."""
        return (self.mass_kg - mass_kg) / max(self.mass_std, 1e-300)

    def to_dict(self) -> dict[str, Any]:
        """Plain floats and lists (NaN where not defined), for JSON."""
        return {
            "mass_kg": self.mass_kg, "mass_std": self.mass_std,
            "mass_std_white": self.mass_std_white,
            "mass_std_hac": float(self.covariance_hac[0, 0].clamp_min(0).sqrt()),
            "mass_std_gain": float(self.covariance_gain[0, 0].clamp_min(0).sqrt()),
            "com_m": self.com_m.tolist(), "com_std_m": self.com_std.tolist(),
            "first_moment_kgm": self.first_moment_kgm.tolist(),
            "first_moment_std": self.std[1:4].tolist(),
            "bandwidth_lags": self.bandwidth, "bandwidth_s": self.bandwidth / self.rate_hz,
            "mass_std_model": float(self.covariance_model[0, 0].clamp_min(0).sqrt()),
            "residual_rms_Nm": self.residual_rms.tolist(),
            "model_std_Nm": self.model_std.tolist(),
            "rows": self.rows, "trajectory_id": self.trajectory_id,
            "trajectories": list(self.trajectories),
        }


def newey_west(g: torch.Tensor, lags: int) -> torch.Tensor:
    r"""The Newey–West (Bartlett) long-run covariance of the scores ``g: (N, p)``:
    :math:`\sum_{|k| \le L} (1 - |k|/(L+1)) \sum_t g_t g_{t+k}^T`, ``(p, p)``, positive
    semi-definite for every ``lags`` >= 0 (Newey and West, Econometrica 1987)."""
    if lags < 0:
        raise ValueError(f"lags: expected >= 0, got {lags}")
    meat = g.T @ g
    for lag in range(1, min(lags, g.shape[0] - 1) + 1):
        c = g[lag:].T @ g[:-lag]
        meat = meat + (1 - lag / (lags + 1)) * (c + c.T)
    return meat


def andrews_bandwidth(g: torch.Tensor) -> float:
    r"""Andrews' (1991, Econometrica 59, eq. 6.4) plug-in bandwidth of the Bartlett kernel
    from AR(1) fits of each column of ``g: (N, p)``:

    .. math:: \alpha = \frac{\sum_a 4 \rho_a^2 \sigma_a^4 / ((1-\rho_a)^6 (1+\rho_a)^2)}
                          {\sum_a \sigma_a^4 / (1-\rho_a)^4}, \qquad
              L = 1.1447\, (\alpha N)^{1/3}

    (in lags, not rounded). A column of smooth, persistent scores (:math:`\rho \to 1`)
    asks for a long bandwidth, white ones for almost none. :math:`\rho` is clipped to
    0.999 so that a nearly constant column gives a finite answer."""
    n = g.shape[0]
    num = den = 0.0
    for a in range(g.shape[1]):
        u = g[:, a] - g[:, a].mean()
        d = float(u[:-1] @ u[:-1])
        if d <= 0:
            continue
        rho = min(max(float(u[1:] @ u[:-1]) / d, -0.999), 0.999)
        s2 = float((u[1:] - rho * u[:-1]).square().mean())
        num += 4 * rho**2 * s2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        den += s2**2 / (1 - rho) ** 4
    if den <= 0:
        return 0.0
    return 1.1447 * (num / den * n) ** (1.0 / 3.0)


def _frame_of(data: Dataset | pd.DataFrame | str | Path) -> pd.DataFrame:
    if isinstance(data, Dataset):
        return data.frame
    if isinstance(data, pd.DataFrame):
        return data
    return read_dataset(Path(data)).frame


def _inputs(model: Any) -> list[str]:
    fs = getattr(model, "feature_set", None)
    if fs is None and hasattr(model, "gp"):
        fs = getattr(model.gp, "feature_set", None)
    if fs is None:
        return [*Q_COLUMNS, *QD_COLUMNS, *QDD_COLUMNS]
    return list(fs.inputs)


def _fast_of(model: Any) -> Any:
    """The model's :class:`~torch_payload.models.fast.FastSVGP` (calibrated, exact variance)
    where it is a GP (an EffortGP, a GPPredictor, a FastSVGP), else ``None``."""
    from torch_payload.models.fast import FastSVGP

    if isinstance(model, FastSVGP):
        return model if model.has_variance and model.variance_rank is None else None
    gp = getattr(model, "gp", model)
    fast = getattr(gp, "fast", None)
    if fast is None or not hasattr(gp, "svgp"):
        return None
    return fast(variance=True, calibrated=True)


def gp_error_covariance(fast: Any, x1: torch.Tensor, x2: torch.Tensor, task: int
                        ) -> torch.Tensor:
    r"""The posterior covariance of a GP's latent error between rows ``x1: (N1, D)`` and
    ``x2: (N2, D)`` (physical units) for output ``task``, ``(N1, N2)`` [N m]^2, calibrated:

    .. math:: \Sigma_{ij} = \kappa_t \sigma_{y,t}^2 \big(s_t\, k(x_i, x_j)
              + k(x_i, Z)^T A_t\, k(Z, x_j)\big)

    (:class:`~torch_payload.models.fast.FastSVGP`'s terms, read from its buffers: with
    ``x1 = x2`` its diagonal is ``predict``'s variance without the observation noise)."""
    def scaled(x: torch.Tensor) -> torch.Tensor:
        return (x.to(fast.x_shift) - fast.x_shift) * fast.x_scale[task]

    u1, u2 = scaled(x1), scaled(x2)
    d2 = u1.square().sum(-1)[:, None] + u2.square().sum(-1)[None, :] - 2.0 * u1 @ u2.T
    k12 = (-0.5 * d2.clamp_min(0.0)).exp()
    k1z = fast.inducing_kernel_rows(x1)[:, task, :]  # (N1, M)
    k2z = fast.inducing_kernel_rows(x2)[:, task, :]
    cov = fast.prior_var[task] * k12 + (k1z @ fast.var_matrix[task]) @ k2z.T
    scale = fast.y_std[task] ** 2 * fast.variance_scale[task]
    return (cov * scale).to(torch.float64)


def _quadratic_form(c: torch.Tensor, cov_rows: Any, n: int, chunk: int) -> torch.Tensor:
    """``c^T K c`` ``(p, p)`` for ``c: (N, p)`` and a covariance ``K (N, N)`` given by
    ``cov_rows(rows) -> K[rows, :]``, ``chunk`` rows at a time (memory chunk x N)."""
    out = torch.zeros(c.shape[1], c.shape[1], dtype=torch.float64)
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        out = out + c[rows].T @ (cov_rows(rows) @ c)
    return 0.5 * (out + out.T)


def isolate_payload(
    data: Dataset | pd.DataFrame | str | Path,
    model: EffortPredictor,
    chain: PayloadRegressor,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    gain_std: float | torch.Tensor = 0.0,
    trajectory_id: int | str | None = None,
    edge_s: float = 1.0,
    bandwidth: int | None = None,
    predicted: tuple[torch.Tensor, torch.Tensor] | None = None,
    columns: int = 4,
) -> EffortIsolation:
    """Mass and first moment of the payload of one trajectory (or all) of an effort
    recording, from the measured efforts less the model's prediction of the robot alone
    (module doc).

    Args:
        data: the recording (a :class:`~torch_payload.datasets.Dataset`, its frame or a
            Parquet path): columns ``trajectory_id, t``, q, qd, qdd [rad, rad/s, rad/s^2]
            and ``effort_1..6`` [N m], and whatever other inputs the model reads.
        model: the effort model of the robot alone (:class:`EffortPredictor`): its
            ``predict`` variance is taken as calibrated (an EffortGP's is); an EffortGP,
            a GPPredictor or an exact-variance FastSVGP also gives its posterior's
            correlation (part (c)).
        chain: the payload regressor of the same robot and frames
            (:class:`PayloadRegressor`, e.g. ``model.gp.prior``).
        cutoff_hz: the low-pass [Hz] of both sides.
        gain_std: relative std of each drive gain (scalar or ``(6,)``); 0 for efforts
            recorded as torques (a simulation), the controller's constants'
            :data:`~torch_payload.datasets.importers.gains.CONTROLLER_GAIN_STD` for a UR
            import with ``--torque-constants controller``.
        trajectory_id: which trajectory; default the longest; ``"all"``: every trajectory
            long enough for the filter's edges, each filtered on its own (the Newey–West
            part and a non-GP model's correlation within each).
        edge_s: seconds left out at each end after filtering.
        bandwidth: Newey–West lags; default from the data (:func:`andrews_bandwidth`).
        predicted: the model's ``mean, var``, each ``(N, 6)`` [N m], [N m]^2, at every row
            of ``data`` (in its order), where already computed (a replay's stream:
            :mod:`torch_payload.usecases.replay`); the isolated torques are then the
            measured efforts less this mean. Default: ``model.predict`` of the rows. Part
            (c)'s correlation still comes from ``model``'s posterior.
        columns: 4 (``m, m c``: the default) or 10 (the whole phi, the inertia about the
            sensor frame's origin too, where the motion accelerates the wrist enough to
            tell it; else its std says so); more: phi and the chain's extra unknowns (a
            ``payload_regressor`` with that many columns, e.g. the payload's friction).

    Returns:
        :class:`EffortIsolation`.

    Raises:
        ValueError: a column missing, a trajectory not there, too short, a ``gain_std``
            that is not a finite relative std >= 0, or ``predicted`` of another shape than
            the rows' (each names the input).
    """
    if not (columns in (4, 10) or (isinstance(columns, int) and columns > 10)):
        raise ValueError(f"columns: expected 4 (m, m c), 10 (the whole phi) or more (phi and "
                         f"the chain's extra unknowns), got {columns}")
    p = columns
    frame = _frame_of(data)
    if predicted is not None:
        shapes = [tuple(torch.as_tensor(p).shape) for p in predicted]
        if len(shapes) != 2 or any(sh != (len(frame), 6) for sh in shapes):
            raise ValueError(f"predicted: expected (mean, var) of shape ({len(frame)}, 6) "
                             f"each (the rows of data), got {shapes}")
    cols = _inputs(model)
    need = ["trajectory_id", "t", *Q_COLUMNS, *QD_COLUMNS, *QDD_COLUMNS,
            *(f"effort_{j}" for j in range(1, 7)), *cols]
    missing = [c for c in dict.fromkeys(need) if c not in frame.columns]
    if missing:
        raise ValueError(f"data: expected the columns {missing} of an effort recording, "
                         f"found {list(frame.columns)[:12]}...")
    gstd = torch.as_tensor(gain_std, dtype=torch.float64).expand(6)
    if not bool(torch.isfinite(gstd).all()) or bool((gstd < 0).any()):
        raise ValueError(f"gain_std: expected a relative std >= 0, got {gstd.tolist()}")
    tid = frame["trajectory_id"].to_numpy()
    ids = np.unique(tid)
    longest = int(max(ids, key=lambda k: int((tid == k).sum())))
    if trajectory_id is None:
        trajectory_id = longest
    elif trajectory_id != "all" and trajectory_id not in ids:
        raise ValueError(f"trajectory_id: expected one of {ids.tolist()[:10]} or 'all', got "
                         f"{trajectory_id!r}")
    first = longest if trajectory_id == "all" else int(trajectory_id)
    t0 = frame["t"].to_numpy("float64")[tid == first]
    step = float(np.median(np.diff(t0))) if len(t0) > 1 else 0.0
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"data: trajectory {first}'s times t are not increasing "
                         f"(median step {step} s); expected one sample rate")
    rate = 1.0 / step
    edge = round(edge_s * rate)
    if len(t0) < 2 * edge + 20:
        raise ValueError(f"data: trajectory {first} has {len(t0)} samples, expected "
                         f"more than 2 x {edge_s} s of filter edges ({2 * edge}) + 20")
    # the trajectories used, each filtered on its own (its edges left out): one, or with
    # "all" every one long enough for the filter's edges, the longest first
    used = [first] + ([int(k) for k in ids if int(k) != first
                       and int((tid == k).sum()) >= 2 * edge + 20]
                      if trajectory_id == "all" else [])
    rows_of = [np.flatnonzero(tid == k) for k in used]
    rows_all = np.concatenate(rows_of)
    sel = frame.iloc[rows_all]
    bounds = np.cumsum([0] + [len(r) for r in rows_of])
    segs = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
    keeps = [slice(sg.start + edge, sg.stop - edge) if edge > 0 else sg for sg in segs]

    def col(names: Any) -> torch.Tensor:
        return torch.from_numpy(sel[list(names)].to_numpy("float64", copy=True))

    q, qd, qdd = col(Q_COLUMNS), col(QD_COLUMNS), col(QDD_COLUMNS)
    effort = col([f"effort_{j}" for j in range(1, 7)])
    xin = col(cols)
    with torch.no_grad():
        if predicted is None:
            mean, var_all = model.predict(xin)
        else:
            mean, var_all = (torch.as_tensor(p)[rows_all] for p in predicted)
        Y = chain.payload_regressor(q, qd, qdd)[..., :p].to(torch.float64)  # (N, 6, p)
    mean, var_all = mean.to(torch.float64), var_all.to(torch.float64)

    def filtered(z: torch.Tensor) -> torch.Tensor:
        """``z`` low-passed trajectory by trajectory, the kept rows of each, in order."""
        return torch.cat([lowpass(z[sg], rate, cutoff_hz, axis=0)[kp.start - sg.start:
                                                                  kp.stop - sg.start]
                          for sg, kp in zip(segs, keeps, strict=True)])

    Yf, yf = filtered(Y), filtered(effort - mean)
    kept = torch.cat([torch.arange(kp.start, kp.stop) for kp in keeps])  # into the rows
    n = yf.shape[0]
    kept_bounds = np.cumsum([0] + [kp.stop - kp.start for kp in keeps])

    w = torch.ones(6, dtype=torch.float64)
    x = torch.zeros(p, dtype=torch.float64)
    for _ in range(3):  # unweighted, then weighted by each joint's residual rms, twice
        A = (Yf * w[None, :, None]).reshape(-1, p)
        x = torch.linalg.lstsq(A, (yf * w).reshape(-1, 1)).solution[:, 0]
        r = yf - Yf @ x
        w = 1.0 / r.square().mean(0).sqrt().clamp_min(1e-12)
    Aw3 = Yf * w[None, :, None]
    A = Aw3.reshape(-1, p)
    sv = torch.linalg.svdvals(A / A.norm(dim=0).clamp_min(1e-300))
    cond = float(sv[0] / sv[-1].clamp_min(1e-300))
    Hi = torch.linalg.inv(A.T @ A)
    r = yf - Yf @ x
    res_rms = r.square().mean(0).sqrt()

    # the white covariance of before, for comparison only
    s2 = float((r * w).square().sum()) / max(A.shape[0] - p, 1)
    cov_white = Hi * s2 * filter_variance_inflation(rate, cutoff_hz, zero_phase=True)

    # (a): Newey–West over the run's own residuals, trajectory by trajectory (the
    # trajectories' errors are not correlated across their ends)
    g = torch.einsum("nkp,nk->np", Aw3, r * w)
    g_of = [g[int(a):int(b)] for a, b in itertools.pairwise(kept_bounds)]
    floor = math.ceil(2 * rate / cutoff_hz)
    if bandwidth is None:
        lags = math.ceil(andrews_bandwidth(g_of[0]))
        lags = min(max(lags, floor), int(MAX_BANDWIDTH_SHARE * len(g_of[0])))
    else:
        if bandwidth < 0:
            raise ValueError(f"bandwidth: expected lags >= 0, got {bandwidth}")
        lags = min(int(bandwidth), len(g_of[0]) - 1)
    cov_hac = Hi @ sum((newey_west(gk, lags) for gk in g_of),
                       torch.zeros(p, p, dtype=torch.float64)) @ Hi

    # (c): the model's calibrated error, correlated as its posterior says (a GP) or over
    # the bandwidth (any other predictor), filtered as the torques are. With F the filter
    # and B_j the solve's map, cov_c = B_j F K F^T B_j^T = C^T K C, C = F^T B_j^T: the
    # zero-phase filter's impulse response is symmetric, so away from the ends (the rows
    # kept are edge_s from them, many impulse responses) F^T is the same filter, and K is
    # never formed whole (rows x rows: 2 GB at 500 Hz for a minute): chunks of its rows.
    # A GP's posterior correlates the trajectories too; the bandwidth does not.
    fast = _fast_of(model)
    N = len(rows_all)
    if fast is not None:
        own_noise = (fast.noise * fast.y_std.square()).to(torch.float64)
        with torch.no_grad():
            latent = fast.predict(xin, observation_noise=False)[1].to(torch.float64)
    cov_model = torch.zeros(p, p, dtype=torch.float64)
    model_std = torch.zeros(6, dtype=torch.float64)
    chunk = max(1, 2**22 // N)
    tri = 1.0 - np.abs(np.arange(-lags, lags + 1)) / (lags + 1)
    for j in range(6):
        Bt = torch.zeros(N, p, dtype=torch.float64)
        Bt[kept] = (Hi @ (Aw3[:, j, :] * w[j]).T).T
        c = torch.cat([lowpass(Bt[sg], rate, cutoff_hz, axis=0) for sg in segs])
        if fast is not None:
            # the recalibration's excess over the model's own std is put on the correlated
            # part: what the ELBO called noise on the training runs was partly model error
            target = (var_all[:, j] - own_noise[j]).clamp_min(0.0)
            # K_c = D corr D with corr = K / (d d^T): K scaled by sd / d on both sides
            cs = c * (target.sqrt() / latent[:, j].clamp_min(1e-300).sqrt())[:, None]

            def rows_of_k(rows: slice, j: int = j) -> torch.Tensor:
                return gp_error_covariance(fast, xin[rows], xin, j)

            cov_model = cov_model + _quadratic_form(cs, rows_of_k, N, chunk)
        else:
            target = var_all[:, j].clamp_min(0.0)
            cs = c * target.sqrt()[:, None]
            # the Bartlett triangle over the bandwidth, as a convolution along time, within
            # each trajectory
            for sg in segs:
                part = cs[sg]
                conv = torch.stack([torch.from_numpy(np.convolve(
                    part[:, a].numpy(), tri, mode="same")) for a in range(p)], 1)
                cov_model = cov_model + part.T @ conv
        model_std[j] = target[kept].mean().sqrt()
    cov_model = 0.5 * (cov_model + cov_model.T)

    # (b): a gain error d_j leaves d_j times joint j's own isolated torque in y
    S = torch.stack([Hi @ (Aw3[:, j, :].T @ (yf[:, j] * w[j])) for j in range(6)], 1)
    cov_gain = (S * gstd.square()[None, :]) @ S.T

    return EffortIsolation(
        x=x, covariance=cov_hac + cov_model + cov_gain, covariance_hac=cov_hac,
        covariance_model=cov_model, covariance_gain=cov_gain,
        covariance_white=cov_white, bandwidth=lags, rate_hz=rate,
        residual_rms=res_rms, model_std=model_std, rows=n, trajectory_id=first,
        condition_number=cond, trajectories=tuple(used))
