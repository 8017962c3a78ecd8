r"""Recursive (online) identification: the estimate is updated with every new sample.

The measurement model is that of :mod:`torch_payload.rigid_body.identification`, one sample
at a time: ``k`` rows per sample, ``p`` unknowns :math:`x = [\phi; e]` (phi in the order of
:mod:`torch_payload.rigid_body.inertial`, then extra unknowns such as the F/T offsets),

.. math:: y_n = A_n x + \varepsilon_n, \qquad \varepsilon_n \sim N(0, R), \;
          R = \mathrm{diag}(\sigma_1^2 \dots \sigma_k^2)

with ``A_n = newton_euler.regressor(w, al, a, g)`` plus an identity block for the offsets
(F/T route, :func:`wrench_estimator`, :func:`wrench_rows`) or
``RobotDynamics.payload_regressor`` plus the friction regressor (effort route,
:func:`effort_estimator`). Cost is constant per sample: a few (p+1) x (p+1) products and two
Cholesky solves, no buffer that grows with time. Where a C compiler is found the update's
arithmetic runs as machine code over the estimator's own buffers (:class:`_NativeUpdate`:
the same LAPACK solves, a few microseconds a sample), else as numpy calls (tens of
microseconds); the two agree to rounding.

Coordinates. Internally each unknown is divided by its prior standard deviation
:math:`d_j` and each row by its noise standard deviation :math:`\sigma_i`
(:math:`\tilde A = R^{-1/2} A D`, :math:`\tilde y = R^{-1/2} y`, :math:`\tilde x = D^{-1} x`),
so that the prior information is the identity, the noise is white and Cholesky pivots are
meaningful even though the unknowns span kg, kg m, kg m^2, N and N m.

Recursive least squares with exponential and stabilised forgetting
(``method="rls"``). The state is the forgetting-weighted augmented information matrix of
``[A y]`` (Ljung & Söderström, "Theory and practice of recursive identification", MIT
Press 1983, ch. 2):

.. math::

    C_n = \begin{bmatrix} \Lambda_n & \eta_n \\ \eta_n^T & \rho_n \end{bmatrix}
        = \lambda C_{n-1} + (1 - \lambda) C_0 + [\tilde A_n\; \tilde y_n]^T
          [\tilde A_n\; \tilde y_n], \qquad \hat x_n = \Lambda_n^{-1} \eta_n

:math:`\lambda < 1` forgets old samples (memory :math:`1/(1-\lambda)` samples,
:func:`forgetting_factor`), so that the estimate follows slow changes (offset drift).
Plain exponential forgetting makes the covariance :math:`\Lambda^{-1}` grow without bound
in every direction that the motion stops exciting ("wind-up", the robot standing still);
the term :math:`(1 - \lambda) C_0` (stabilised forgetting, Kulhavý & Zarrop, "On a general
concept of forgetting", Int. J. Control 58(4), 1993) forgets *towards the prior*
:math:`C_0` (mean :math:`x_0`, information :math:`I` in scaled units) instead of towards
nothing. By induction :math:`\Lambda_n \succeq I` for all n: the covariance is bounded
above by the prior's, and below by the bounded regressor's information
:math:`(I + \sup \lVert \tilde A \rVert^2 / (1 - \lambda))^{-1}`, so it stays
well-conditioned with or without excitation. Each update solves
:math:`\bar\Lambda_n [G_n\; \bar x_n] = [\tilde A_n^T\; \bar\eta_n]` for the predicted
(forgotten) :math:`\bar C_n = \lambda C_{n-1} + (1-\lambda) C_0` and uses the Woodbury form

.. math::

    e_n = \tilde y_n - \tilde A_n \bar x_n, \quad S_n = I + \tilde A_n G_n, \quad
    \hat x_n = \bar x_n + G_n S_n^{-1} e_n, \quad \nu_n = e_n^T S_n^{-1} e_n

which equals :math:`\Lambda_n^{-1}\eta_n` exactly and yields the normalised innovation
squared :math:`\nu_n \sim \chi^2_k` of the predictive innovation for change detection.
With :math:`\lambda = 1` and a weak prior this is the batch weighted least-squares
solution of all samples so far (:func:`~torch_payload.rigid_body.identification.solve_ols`
with the same weights), which the tests check.

Recursive total least squares (``method="rtls"``). The regressor is computed from measured,
filtered and differentiated joint signals, so it carries noise too (OLS is then biased
towards zero). The batch mixed LS–TLS of :func:`~torch_payload.rigid_body.identification.
solve_tls` (columns scaled to unit norm, exactly known offset columns) is the generalised
eigenproblem

.. math:: C u = \sigma^2 E\, \mathrm{diag}(C)\, u, \qquad x = -u_{1:p} / u_{p+1}

for the smallest :math:`\sigma^2`, with :math:`E` = 1 on the noisy columns and on ``y``,
0 on the exact ones (the column scaling :math:`d_j = 1/\lVert \text{column}_j \rVert` enters
as :math:`\mathrm{diag}(C)_{jj} = \lVert \text{column}_j \rVert^2`). It is tracked by one
step of inverse iteration per sample on the same :math:`C_n` (Davila, "An efficient
recursive total least squares algorithm for FIR adaptive filtering", IEEE Trans. Signal
Process. 42(2), 1994):

.. math:: u_n \leftarrow C_n^{-1} E\, \mathrm{diag}(C_n)\, u_{n-1}, \qquad
          u_n \leftarrow -u_n / u_{n, p+1}

which converges at the ratio of the two smallest generalised eigenvalues per step (tiny for
an excited motion: noise power over excitation power). Where that ratio is near 1 (the first
samples, just after a covariance boost) the iterate can wander; one further than
:data:`RTLS_GATE` (squared, in the RLS covariance) from the RLS estimate is re-seeded from
it. The covariance reported for RTLS is the RLS one (a first-order approximation; the
batch TLS sandwich needs the whole history).

Change (grasp / release) detection (:class:`ChangeDetector`): a one-sided CUSUM on the
normalised innovations, self-normalised by their own slow running mean (model error of a
causal filter makes :math:`E[\nu] > k`). On an alarm the state goes back to before the
first sample the CUSUM held suspect (the few samples of the new body seen during the
detection would otherwise pull the offsets), and the covariance of phi is boosted by the
prior's (a Kalman-filter jump, :meth:`RecursiveEstimator.boost`); the offsets keep theirs.

Numerical knobs are module constants below, each with its reason.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import torch
from scipy.linalg import lapack

from torch_payload.rigid_body.identification import OFFSET_NAMES
from torch_payload.rigid_body.inertial import PHI_NAMES, InertialParameters

__all__ = [
    "DEFAULT_MEMORY_S",
    "EFFORT_PRIOR_STD",
    "WRENCH_PRIOR_STD",
    "ChangeDetector",
    "ChangeEvent",
    "OnlineMethod",
    "RecursiveEstimator",
    "effort_estimator",
    "forgetting_factor",
    "wrench_estimator",
    "wrench_rows",
]

OnlineMethod = Literal["rls", "rtls"]
_METHODS = ("rls", "rtls")
_Array = npt.NDArray[np.float64]

# ------------------------------------------------------------------ numerical knobs
#: Default memory of the forgetting [s]: 1/(1 - lambda) samples at the recording rate. Long
#: against the ~1-2 s in which an excitation motion visits enough orientations to separate
#: mass from offsets (so the steady-state noise averages over several such cycles), short
#: against the minutes over which an F/T sensor's offset drifts with temperature.
DEFAULT_MEMORY_S: float = 10.0
#: Default prior standard deviations of phi = [m, m c, J_O] about the MF [kg, kg m, kg m^2]:
#: twice the UR5's 5 kg rated payload, that mass 0.2 m from the MF, and 0.5 kg m^2 (5 kg at
#: 0.3 m: 0.45). Weak on purpose: the data overrule it after a fraction of a second.
PHI_PRIOR_STD: tuple[float, ...] = (10.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5)
#: ... and of the six F/T offsets [N, N m]: ten times the +-0.5 N / +-0.02 N m (rounded up)
#: of the ``realistic`` noise model's per-recording offsets.
OFFSET_PRIOR_STD: tuple[float, ...] = (5.0, 5.0, 5.0, 0.5, 0.5, 0.5)
WRENCH_PRIOR_STD: tuple[float, ...] = PHI_PRIOR_STD + OFFSET_PRIOR_STD
#: Prior std of phi for the effort route (friction priors come from a calibration).
EFFORT_PRIOR_STD: tuple[float, ...] = PHI_PRIOR_STD
#: Prior variance added to the y-y entry of the augmented information (scaled units), so
#: that C_0 is positive definite (the augmented prior is otherwise singular along
#: [x_0; -1]); 1e-9 of one noise variance, far below one sample's contribution.
_RHO_EPS: float = 1e-9
#: Fraction of the residual memory rho - eta^T x kept by a covariance boost: the boost
#: discards the information about phi, and the residuals that came with it; only the RTLS
#: scale uses it (a kept residual of 0 would make C singular).
_BOOST_RESIDUAL_KEEP: float = 0.01

#: Squared Mahalanobis distance (in the RLS covariance) beyond which the RTLS iterate is
#: re-seeded from the RLS estimate: 100 standard deviations. The TLS-LS difference of a
#: converged estimate is the LS attenuation bias, a few standard deviations here (measured
#: 0.1-1); after a reset the inverse iteration can follow the wrong one of two nearly equal
#: eigenvalues for seconds (6 s measured after a release), which this cuts to the RLS's.
RTLS_GATE: float = 1e4
#: CUSUM reference ratio: NIS / its running mean must exceed this to accumulate evidence. A
#: grasp of even 0.1 kg changes the force by ~1 N against ~0.1-0.3 N of residual, a ratio of
#: 10-100; model-error peaks of a causal filter during fast motion reach 2-3.
CUSUM_REFERENCE: float = 4.0
#: Per-sample NIS ratio is clipped here, so that one outlier (a spike in a differentiated
#: signal) adds at most CUSUM_CLIP - CUSUM_REFERENCE to the statistic.
CUSUM_CLIP: float = 25.0
#: Alarm threshold of the CUSUM statistic: 3 clipped samples in a row (24 ms at 125 Hz) are
#: needed, 2 are not: a real change persists, a spike does not.
CUSUM_THRESHOLD: float = 50.0
#: Time constant of the running mean of NIS [s] that the CUSUM divides by.
BASELINE_S: float = 5.0
#: No alarms for this long after the start or an alarm [s]: the estimate is still
#: converging (large innovations that are not a change) and the baseline still learning.
WARMUP_S: float = 1.0


def forgetting_factor(memory_s: float, rate_hz: float) -> float:
    """The per-sample forgetting factor with a memory of ``memory_s`` seconds.

    .. math:: \\lambda = 1 - \\frac{1}{T_{mem} f_s}

    (``memory_s = inf`` gives 1: no forgetting.)
    """
    if not (memory_s > 0 and rate_hz > 0):
        raise ValueError(f"memory_s, rate_hz: expected > 0, got {memory_s}, {rate_hz}")
    return 1.0 - 1.0 / (memory_s * rate_hz) if math.isfinite(memory_s) else 1.0


# ====================================================================== change detection
@dataclass(frozen=True)
class ChangeEvent:
    """A detected change: ``alarm`` the update index (0-based) that raised it, ``onset``
    the CUSUM's estimate of where the change began (the last index its statistic was 0,
    plus one), ``statistic`` its value at the alarm."""

    alarm: int
    onset: int
    statistic: float


class ChangeDetector:
    r"""One-sided CUSUM on normalised innovations, self-normalised.

    With the NIS :math:`\nu_n` (k degrees of freedom), its running mean :math:`b_n`
    (updated only while no evidence is accumulating: the plain mean of the samples since
    the middle of the last warm-up, an exponential one of time constant
    :data:`BASELINE_S` once it has that many) and :math:`s_n = \min(\nu_n / \max(b_n, k), s_{max})`:

    .. math:: g_n = \max(0,\; g_{n-1} + s_n - s_{ref}), \qquad \text{alarm when } g_n > h

    (Page, "Continuous inspection schemes", Biometrika 41, 1954). Under no change
    :math:`s_n \approx 1 < s_{ref}` and :math:`g` stays at 0; after a change of the held
    body the innovations grow by orders of magnitude and :math:`g` crosses :math:`h` after
    :math:`\lceil h / (s_{max} - s_{ref}) \rceil` samples. The onset estimate is the
    sample after the last :math:`g = 0`. State: a handful of scalars (constant cost).

    The baseline learns anew after the start and after every alarm: the innovations of a
    body estimated online carry model error that grows with the body (the acceleration's
    noise times its mass), so a baseline left at the last body's level, or at k, would
    see that as a change. The first half of each warm-up is not learnt from: the estimate
    is still converging there.

    Args:
        n_rows: k, the degrees of freedom of one sample's NIS.
        rate_hz: sample rate [Hz], to turn the times below into samples.
        reference, clip, threshold: :math:`s_{ref}`, :math:`s_{max}`, :math:`h`.
        baseline_s: time constant of :math:`b` [s].
        warmup_s: no alarms for this long after the start and after each alarm [s].
    """

    __slots__ = ("_a", "_b", "_clip", "_g", "_h", "_hold", "_j", "_k", "_last_zero",
                 "_learn_below", "_n", "_ref", "_warm", "last_event", "n_alarms")

    def __init__(
        self,
        n_rows: int,
        rate_hz: float,
        *,
        reference: float = CUSUM_REFERENCE,
        clip: float = CUSUM_CLIP,
        threshold: float = CUSUM_THRESHOLD,
        baseline_s: float = BASELINE_S,
        warmup_s: float = WARMUP_S,
    ) -> None:
        if not (rate_hz > 0 and n_rows >= 1):
            raise ValueError(f"n_rows, rate_hz: expected >= 1 and > 0, got {n_rows}, {rate_hz}")
        if not (1.0 < reference < clip and threshold > 0):
            raise ValueError("reference, clip, threshold: expected 1 < reference < clip and "
                             f"threshold > 0, got {reference}, {clip}, {threshold}")
        self._k = float(n_rows)
        self._ref, self._clip, self._h = float(reference), float(clip), float(threshold)
        self._a = 1.0 / max(baseline_s * rate_hz, 1.0)
        self._warm = max(round(warmup_s * rate_hz), 0)
        self._b = self._k
        self._g = 0.0
        self._n = 0
        self._hold = 0
        self._j = 0
        self._learn_below = 0
        self._last_zero = 0
        self._start_hold(self._warm)
        self.last_event: ChangeEvent | None = None
        self.n_alarms = 0

    @property
    def statistic(self) -> float:
        """The CUSUM statistic g after the last update."""
        return self._g

    @property
    def baseline(self) -> float:
        """The running mean b of the NIS."""
        return self._b

    def hold(self, samples: int) -> None:
        """No alarms for the next ``samples`` samples (a new trajectory, a known event). The
        baseline keeps what it learnt and learns nothing from the muted samples (it learns
        anew only at the start and after an alarm, when the held body may be another)."""
        self._hold = max(self._hold, int(samples))
        self._learn_below = 0
        self._g = 0.0

    def _start_hold(self, samples: int) -> None:
        self._hold = samples
        if samples >= 2:  # learn anew in the second half of the warm-up
            self._learn_below = samples // 2
            self._j = 0
        else:  # no warm-up to learn in: keep the baseline
            self._learn_below = 0

    def _learn(self, nis: float) -> None:
        self._j += 1
        w = 1.0 / self._j
        self._b += (w if w > self._a else self._a) * (nis - self._b)

    def update(self, nis: float) -> bool:
        """Feed one NIS value; True when it raises an alarm (then :attr:`last_event`)."""
        n = self._n
        self._n = n + 1
        if self._hold > 0:
            self._hold -= 1
            if self._hold < self._learn_below:
                self._learn(nis)
            self._g = 0.0
            self._last_zero = n
            return False
        s = nis / (self._b if self._b > self._k else self._k)
        g = self._g + (s if s < self._clip else self._clip) - self._ref
        if g <= 0.0:
            self._g = 0.0
            self._last_zero = n
            self._learn(nis)
            return False
        self._g = g
        if g <= self._h:
            return False
        self.last_event = ChangeEvent(alarm=n, onset=self._last_zero + 1, statistic=g)
        self.n_alarms += 1
        self._g = 0.0
        self._start_hold(self._warm)
        return True


# ====================================================================== the estimator
class RecursiveEstimator:
    r"""Recursive least squares / total least squares with forgetting (module docstring).

    Args:
        n_rows: k, measurement rows per sample (6 for the F/T sensor and for 6 joints).
        names: names of the p unknowns, in column order; phi first (:data:`PHI_NAMES`) for
            :attr:`parameters` to be available.
        method: ``"rls"`` or ``"rtls"``.
        forgetting: :math:`\lambda \in (0, 1]` per sample (:func:`forgetting_factor`).
        prior_mean: (p,) :math:`x_0`; default 0.
        prior_std: (p,) prior standard deviations :math:`d_j > 0`, in the unknowns' units.
        noise_std: (k,) noise standard deviation :math:`\sigma_i > 0` per row, in the rows'
            units (from a batch calibration's ``noise_std``, or the sensor's datasheet).
        exact_columns: columns known without error (the offsets' identity block), for RTLS.
        boost_columns: columns whose covariance :meth:`boost` raises on a detected change;
            default the phi block (0..9).
        detector: a :class:`ChangeDetector` (then a change triggers :meth:`boost`), or None.
        native: run the update's arithmetic as machine code where a C compiler is found
            (:class:`_NativeUpdate`: the same LAPACK solves, the products in C; equal to the
            numpy path to rounding); False: always numpy. :attr:`backend` says which ran.

    Inputs to :meth:`update` are numpy float64 arrays for the fast path (torch tensors are
    converted); outputs (:attr:`estimate`, :attr:`covariance`) are float64 torch tensors.
    """

    def __init__(
        self,
        n_rows: int,
        names: Sequence[str],
        *,
        method: OnlineMethod = "rls",
        forgetting: float = 1.0,
        prior_mean: Sequence[float] | npt.ArrayLike | torch.Tensor | None = None,
        prior_std: Sequence[float] | npt.ArrayLike | torch.Tensor,
        noise_std: Sequence[float] | npt.ArrayLike | torch.Tensor,
        exact_columns: Sequence[int] = (),
        boost_columns: Sequence[int] | None = None,
        detector: ChangeDetector | None = None,
        native: bool = True,
    ) -> None:
        if method not in _METHODS:
            raise ValueError(f"method: expected one of {_METHODS}, got {method!r}")
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting: expected 0 < lambda <= 1, got {forgetting}")
        self.names = tuple(str(n) for n in names)
        p, k = len(self.names), int(n_rows)
        if p < 1 or k < 1:
            raise ValueError(f"names, n_rows: expected at least one unknown and one row, got "
                             f"{p} and {k}")
        d = _vector("prior_std", prior_std, p, positive=True)
        s = _vector("noise_std", noise_std, k, positive=True)
        x0 = np.zeros(p) if prior_mean is None else _vector("prior_mean", prior_mean, p)
        for name, cols in (("exact_columns", exact_columns), ("boost_columns", boost_columns)):
            if cols is not None and any(not 0 <= int(c) < p for c in cols):
                raise ValueError(f"{name}: expected indices in [0, {p}), got {list(cols)}")
        self.method: OnlineMethod = method
        self.forgetting = float(forgetting)
        self.p, self.k = p, k
        self.detector = detector
        self._d = d
        self._sigma = s
        self._scale = d[None, :] / s[:, None]  # (k, p): A -> R^{-1/2} A D
        self._inv_sigma = 1.0 / s
        x0s = x0 / d
        C0 = np.eye(p + 1)
        C0[:p, p] = x0s
        C0[p, :p] = x0s
        C0[p, p] = float(x0s @ x0s) + _RHO_EPS
        self._C0 = C0
        self._C0s = (1.0 - self.forgetting) * C0
        self._C = C0.copy()
        # the fast path's buffers and their views, made once (no allocation per sample)
        self._scale_aug = np.concatenate((self._scale, self._inv_sigma[:, None]), 1)
        self._Cp = np.empty_like(C0)
        self._Cp_lam = self._Cp[:p, :p]
        self._Cp_eta = self._Cp[:p, p]
        self._Z = np.zeros((k, p + 1))  # the whitened, scaled sample [A y]
        self._ZA, self._Zy, self._ZT = self._Z[:, :p], self._Z[:, p], self._Z.T
        self._ZAT = self._ZT[:p]
        # [A^T eta] in Fortran order: LAPACK solves it in place
        self._rhs = np.empty((p, k + 1), order="F")
        self._rhs_A, self._rhs_eta = self._rhs[:, :k], self._rhs[:, k]
        self._W = np.empty((k, k + 1))  # Z_A [G x_pred]
        self._W_G, self._W_x = self._W[:, :k], self._W[:, k]
        self._S = np.empty((k, k))
        self._e = np.empty(k)
        self._ZtZ = np.empty_like(C0)
        self._eye_k = np.eye(k)
        self._x = x0s.copy()
        mask = np.ones(p + 1)
        mask[[int(c) for c in exact_columns]] = 0.0
        self._tls_mask = mask
        self._exact = tuple(int(c) for c in exact_columns)
        self._u = np.append(x0s, -1.0)
        self._v = np.empty(p + 1)
        self._C_snap = C0.copy()
        self._x_snap = x0s.copy()
        self._u_snap = self._u.copy()
        default_boost = range(min(10, p))
        self._boost = np.array(sorted({int(c) for c in (boost_columns if boost_columns is not
                                                           None else default_boost)}), int)
        self._n = 0
        self._n_eff = 0.0
        self.nis = math.nan
        self.change_detected = False
        self._x_buf = np.empty(p)
        self._nis_buf = np.zeros(1)
        self._work = np.zeros(p * p)  # the native update's factor and S^-1 e
        self._Se = np.zeros(k)
        self._native: _NativeUpdate | None = None
        self._native_tried = not native

    # ---------------------------------------------------------------- the fast path
    def update(self, A: _Array | torch.Tensor, y: _Array | torch.Tensor) -> bool:
        """Add one sample; returns True when the change detector raised an alarm on it.

        On an alarm the state goes back to where it was before the first sample that the
        CUSUM held suspect (:attr:`ChangeEvent.onset`), dropping those few samples, and
        the covariance of phi is boosted (:meth:`boost`).

        Args:
            A: (k, p) regressor rows of this sample, in the rows' and unknowns' units.
            y: (k,) the measurement.

        Raises:
            ValueError: wrong shapes, or non-finite values (the state is left unchanged).
        """
        if not isinstance(A, np.ndarray):
            A = np.asarray(A, dtype=np.float64)
        if not isinstance(y, np.ndarray):
            y = np.asarray(y, dtype=np.float64)
        p, k = self.p, self.k
        if A.shape != (k, p) or y.shape != (k,):
            raise ValueError(f"A, y: expected shapes ({k}, {p}) and ({k},), got "
                             f"{A.shape} and {y.shape}")
        np.multiply(A, self._scale, out=self._ZA)
        np.multiply(y, self._inv_sigma, out=self._Zy)
        return self._update_scaled()

    def update_augmented(self, Ay: _Array) -> bool:
        """:meth:`update` of one sample given as one array ``[A | y]`` (k, p + 1) float64
        (what :class:`~torch_payload.usecases.online.OnlineStep` keeps): the same update
        with one scaling instead of two."""
        if Ay.shape != self._Z.shape:
            raise ValueError(f"Ay: expected shape {self._Z.shape} ([A | y]), got {Ay.shape}")
        np.multiply(Ay, self._scale_aug, out=self._Z)
        return self._update_scaled()

    @property
    def backend(self) -> str:
        """``"c"`` when the updates run as machine code (:class:`_NativeUpdate`), else
        ``"numpy"`` (decided at the first update)."""
        return "numpy" if self._native is None else "c"

    def _update_native(self, nat: _NativeUpdate) -> bool:
        code = nat.predict(nat.ctx)
        if code == 1:
            raise RuntimeError(f"information matrix not positive definite at update {self._n} "
                               "(LAPACK dposv); please report this")
        if code != 0:
            raise ValueError(f"A, y: expected finite values, got a non-finite innovation at "
                             f"update {self._n}; drop or interpolate bad samples first")
        nis = float(self._nis_buf[0])
        if self._change_alarm(nis):
            return True
        nat.commit(nat.ctx)
        self._x = self._x_buf
        return self._committed(nis)

    def _committed(self, nis: float) -> bool:
        """The bookkeeping after a sample's information was committed (no alarm)."""
        self._n += 1
        self._n_eff = self.forgetting * self._n_eff + 1.0
        self.nis = nis
        if self.method == "rtls":
            self._tls_step()
        self.change_detected = False
        return False

    def _change_alarm(self, nis: float) -> bool:
        """Change detection on this sample's NIS, before its information is committed.
        True: an alarm; the state went back to before the change's onset, the estimator
        was boosted and the sample is not used."""
        det = self.detector
        if det is None:
            return False
        g0 = det._g
        alarm = det.update(nis)
        if g0 == 0.0 and (alarm or det._g > 0.0):
            # the CUSUM starts to suspect a change at this sample: remember the state
            # without it, to go back to if the suspicion becomes an alarm
            np.copyto(self._C_snap, self._C)
            np.copyto(self._x_snap, self._x)
            np.copyto(self._u_snap, self._u)
        if not alarm:
            return False
        # the samples since the onset belong to the new body: drop their information (a
        # few samples), then give up the old body's
        np.copyto(self._C, self._C_snap)
        np.copyto(self._x, self._x_snap)
        np.copyto(self._u, self._u_snap)
        self._n += 1
        self.nis = nis
        self.boost()
        self.change_detected = True
        return True

    def _update_scaled(self) -> bool:
        """The update of the module docstring from the scaled sample in ``_Z``."""
        nat = self._native
        if nat is None and not self._native_tried:
            self._native_tried = True
            nat = self._native = _NativeUpdate.build(self)
        if nat is not None:
            return self._update_native(nat)
        k = self.k
        Cp = self._Cp
        np.multiply(self._C, self.forgetting, out=Cp)
        Cp += self._C0s
        np.copyto(self._rhs_A, self._ZAT)
        np.copyto(self._rhs_eta, self._Cp_eta)
        # solved in place: sol is _rhs, [G x_pred]
        _, sol, info = lapack.dposv(self._Cp_lam, self._rhs, overwrite_b=1)
        if info != 0:
            raise RuntimeError(f"information matrix not positive definite at update {self._n} "
                               f"(LAPACK dposv info {info}); please report this")
        np.matmul(self._ZA, sol, out=self._W)
        e = np.subtract(self._Zy, self._W_x, out=self._e)
        S = np.add(self._W_G, self._eye_k, out=self._S)
        _, Se, info = lapack.dposv(S, e)
        nis = float(e.dot(Se))
        if not math.isfinite(nis) or info != 0:
            raise ValueError(f"A, y: expected finite values, got a non-finite innovation at "
                             f"update {self._n}; drop or interpolate bad samples first")
        if self._change_alarm(nis):
            return True
        x = sol[:, :k] @ Se
        x += sol[:, k]
        self._x = x
        np.matmul(self._ZT, self._Z, out=self._ZtZ)
        np.add(Cp, self._ZtZ, out=self._C)
        return self._committed(nis)

    def _tls_step(self) -> None:
        C, v, u = self._C, self._v, self._u
        np.multiply(C.diagonal(), self._tls_mask, out=v)
        v *= u
        _, un, info = lapack.dposv(C, v)
        last = un[-1]
        if info != 0 or not last != 0.0:
            return  # keep the previous iterate; C is positive definite by construction
        np.multiply(un, -1.0 / last, out=u)
        # an iterate far outside the RLS estimate's uncertainty has locked onto the wrong
        # eigenvector (the two smallest are nearly equal at the start and after a boost):
        # start it again from the RLS estimate
        p = self.p
        dx = u[:p] - self._x
        if float(dx @ (C[:p, :p] @ dx)) > RTLS_GATE:
            u[:p] = self._x
            u[p] = -1.0

    # ---------------------------------------------------------------- resets
    def boost(self, factor: float = 1.0, columns: Sequence[int] | None = None) -> None:
        r"""Raise the covariance of some unknowns (default: phi) by ``factor`` times their
        prior variance, keeping the estimate: :math:`P \leftarrow P + f\, D_b^2`.

        This is what a detected grasp or release calls: the old information about the
        held body is no longer true, that about the offsets still is. It costs one
        p x p inverse (rare, not per sample).
        """
        cols = self._boost if columns is None else np.array(sorted(set(columns)), int)
        p = self.p
        x = self._current_scaled()
        C = self._C
        Lam = C[:p, :p]
        rss = max(float(C[p, p] - C[:p, p] @ self._x), 0.0)
        P = np.linalg.inv(Lam)
        P[cols, cols] += float(factor)
        Lam_new = np.linalg.inv(0.5 * (P + P.T))
        Lam_new = 0.5 * (Lam_new + Lam_new.T)
        eta = Lam_new @ x
        C[:p, :p] = Lam_new
        C[:p, p] = eta
        C[p, :p] = eta
        C[p, p] = float(x @ eta) + rss * _BOOST_RESIDUAL_KEEP + _RHO_EPS
        self._x = x.copy()
        self._u = np.append(x, -1.0)

    def reset(self) -> None:
        """Back to the prior (estimate, covariance, change detector's statistic kept)."""
        np.copyto(self._C, self._C0)  # in place: the native update holds its address
        self._x = self._C0[:self.p, self.p].copy()
        self._u = np.append(self._x, -1.0)
        self._n_eff = 0.0

    # ---------------------------------------------------------------- results
    def _current_scaled(self) -> _Array:
        if self.method == "rtls":
            return self._u[:self.p].copy()
        return self._x.copy()

    @property
    def n_updates(self) -> int:
        """Samples processed so far."""
        return self._n

    @property
    def estimate_numpy(self) -> _Array:
        """(p,) the current estimate as a numpy array (no torch overhead)."""
        return self._current_scaled() * self._d

    @property
    def estimate(self) -> torch.Tensor:
        """(p,) float64, the current estimate ``[phi; extra]`` in the unknowns' units."""
        return torch.from_numpy(self.estimate_numpy)

    @property
    def parameters(self) -> InertialParameters:
        """The body phi (first 10 unknowns); needs ``names[:10] == PHI_NAMES``."""
        if self.names[:10] != PHI_NAMES:
            raise ValueError(f"names: the first 10 unknowns are not phi ({PHI_NAMES}), got "
                             f"{self.names[:10]}")
        return InertialParameters(self.estimate[:10])

    @property
    def extra(self) -> torch.Tensor:
        """(p - 10,) the unknowns after phi (offsets, friction)."""
        return self.estimate[10:]

    def covariance_numpy(self) -> _Array:
        """(p, p) covariance of the estimate as numpy (see :attr:`covariance`)."""
        p = self.p
        P = np.linalg.inv(self._C[:p, :p])
        return 0.5 * (P + P.T) * (self._d[:, None] * self._d[None, :])

    @property
    def covariance(self) -> torch.Tensor:
        r"""(p, p) float64 :math:`D \Lambda_n^{-1} D`: the posterior covariance under the
        model (noise_std as given, forgetting as a Bayesian discount); for RTLS the RLS one."""
        return torch.from_numpy(self.covariance_numpy())

    @property
    def std(self) -> torch.Tensor:
        """(p,) ``sqrt(diag(covariance))``."""
        return self.covariance.diagonal().clamp_min(0).sqrt()

    @property
    def noise_scale(self) -> float:
        r"""Reduced chi-square of the forgetting-weighted residuals,
        :math:`(\rho - \eta^T \hat x) / (k\, n_{eff} - p)`, NaN before there are more rows
        than unknowns: about 1 when ``noise_std`` is right."""
        p = self.p
        dof = self.k * self._n_eff - p
        if dof <= 0:
            return math.nan
        C = self._C
        return max(float(C[p, p] - C[:p, p] @ self._x), 0.0) / dof

    def __repr__(self) -> str:
        return (f"RecursiveEstimator(method={self.method!r}, p={self.p}, k={self.k}, "
                f"forgetting={self.forgetting}, updates={self._n})")


_NATIVE_UPDATE_C = r"""
typedef void (*dposv_t)(char *, int *, int *, double *, int *, double *, int *, int *);
typedef struct {
    long p, k;
    double lam;
    double *Z, *C, *C0s, *Cp, *work, *rhs, *W, *S, *e, *Se, *x, *nis;
    dposv_t dposv;
} ctx_t;

/* the prediction: Cp = lam C + C0s; [G x_pred] = Cp_lam^-1 [Z_A^T eta]; e, S, S^-1 e and
   the NIS. 0: done, 1: Cp_lam not positive definite, 2: S not, 3: NIS not finite. */
int rls_predict(ctx_t *c) {
    const long p = c->p, k = c->k, p1 = c->p + 1;
    const double lam = c->lam;
    double *Z = c->Z, *Cp = c->Cp, *rhs = c->rhs, *W = c->W, *S = c->S, *e = c->e;
    for (long i = 0; i < p1 * p1; i++) Cp[i] = c->C[i] * lam + c->C0s[i];
    for (long j = 0; j < p; j++)            /* Fortran order (symmetric) */
        for (long i = 0; i < p; i++) c->work[i + j * p] = Cp[i * p1 + j];
    for (long col = 0; col < k; col++)
        for (long i = 0; i < p; i++) rhs[i + col * p] = Z[col * p1 + i];
    for (long i = 0; i < p; i++) rhs[i + k * p] = Cp[i * p1 + p];
    char up = 'U';
    int n = (int)p, nrhs = (int)(k + 1), info = 0, kk = (int)k, one = 1;
    c->dposv(&up, &n, &nrhs, c->work, &n, rhs, &n, &info);
    if (info != 0) return 1;
    for (long i = 0; i < k; i++)
        for (long col = 0; col <= k; col++) {
            double acc = 0.0;
            for (long j = 0; j < p; j++) acc += Z[i * p1 + j] * rhs[j + col * p];
            W[i * (k + 1) + col] = acc;
        }
    for (long i = 0; i < k; i++) {
        e[i] = Z[i * p1 + p] - W[i * (k + 1) + k];
        c->Se[i] = e[i];
        for (long j = 0; j < k; j++)
            S[i + j * k] = W[i * (k + 1) + j] + (i == j ? 1.0 : 0.0);
    }
    c->dposv(&up, &kk, &one, S, &kk, c->Se, &kk, &info);
    if (info != 0) return 2;
    double nis = 0.0;
    for (long i = 0; i < k; i++) nis += e[i] * c->Se[i];
    c->nis[0] = nis;
    return isfinite(nis) ? 0 : 3;
}

/* the sample taken in: x = G S^-1 e + x_pred, C = Cp + Z^T Z */
void rls_commit(ctx_t *c) {
    const long p = c->p, k = c->k, p1 = c->p + 1;
    double *Z = c->Z, *rhs = c->rhs;
    for (long j = 0; j < p; j++) {
        double acc = 0.0;
        for (long i = 0; i < k; i++) acc += rhs[j + i * p] * c->Se[i];
        c->x[j] = acc + rhs[j + k * p];
    }
    for (long a = 0; a < p1; a++)
        for (long b = 0; b < p1; b++) {
            double acc = 0.0;
            for (long i = 0; i < k; i++) acc += Z[i * p1 + a] * Z[i * p1 + b];
            c->C[a * p1 + b] = c->Cp[a * p1 + b] + acc;
        }
}
"""


class _NativeCtx(ctypes.Structure):
    _fields_ = [("p", ctypes.c_long), ("k", ctypes.c_long), ("lam", ctypes.c_double),
                *((name, ctypes.c_void_p) for name in ("Z", "C", "C0s", "Cp", "work", "rhs",
                                                       "W", "S", "e", "Se", "x", "nis")),
                ("dposv", ctypes.c_void_p)]


class _NativeUpdate:
    """:meth:`RecursiveEstimator.update`'s arithmetic as two C functions over the
    estimator's own buffers (no numpy call, no allocation a sample): the prediction up to
    the NIS, then, when the change detector (Python) lets the sample in, the new estimate
    and information. The two solves are SciPy's LAPACK ``dposv`` (the routine
    ``scipy.linalg.lapack`` calls, with the same inputs: the same factors); the small
    products are plain loops, equal to numpy's BLAS to rounding. Built once per estimator
    (:meth:`build`: None where no C compiler or no LAPACK pointer is available)."""

    def __init__(self, lib: ctypes.CDLL, est: RecursiveEstimator, dposv: int) -> None:
        p, k = est.p, est.k
        self._keep = (est._work, est._Se)
        ctx = _NativeCtx(p, k, est.forgetting, *(int(a.ctypes.data) for a in (
            est._Z, est._C, est._C0s, est._Cp, est._work, est._rhs, est._W, est._S, est._e,
            est._Se, est._x_buf, est._nis_buf)), dposv)
        self.ctx_struct = ctx
        self.ctx = ctypes.addressof(ctx)
        self._lib = lib
        self.predict = lib.rls_predict
        self.predict.argtypes, self.predict.restype = (ctypes.c_void_p,), ctypes.c_int
        self.commit = lib.rls_commit
        self.commit.argtypes, self.commit.restype = (ctypes.c_void_p,), None

    @classmethod
    def build(cls, est: RecursiveEstimator) -> _NativeUpdate | None:
        from torch_payload._native import compile_c, lapack_pointer

        dposv = lapack_pointer("dposv")
        if dposv is None:
            return None
        lib = compile_c(_NATIVE_UPDATE_C)
        if lib is None:
            return None
        for name in ("_Z", "_C", "_C0s", "_Cp", "_W", "_e"):
            if not getattr(est, name).flags.c_contiguous:
                return None
        if not (est._rhs.flags.f_contiguous and est._S.flags.c_contiguous):
            return None
        return cls(lib, est, dposv)


def _vector(name: str, x: object, n: int, *, positive: bool = False) -> _Array:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    arr = np.array(x, dtype=np.float64).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape} (flattened)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {arr.tolist()}")
    if positive and not np.all(arr > 0):
        raise ValueError(f"{name}: expected values > 0, got {arr.tolist()}")
    return arr


# ====================================================================== the two routes
def wrench_estimator(
    *,
    noise_std: Sequence[float] | npt.ArrayLike | torch.Tensor,
    method: OnlineMethod = "rls",
    forgetting: float = 1.0,
    offsets: bool = True,
    prior_mean: Sequence[float] | npt.ArrayLike | torch.Tensor | None = None,
    prior_std: Sequence[float] | npt.ArrayLike | torch.Tensor | None = None,
    detector: ChangeDetector | None = None,
    native: bool = True,
) -> RecursiveEstimator:
    """An estimator for the F/T route: unknowns phi (10) then, with ``offsets``, the six
    constant F/T offsets (:data:`OFFSET_NAMES`, exact columns for RTLS); rows
    ``[force (N); torque (N m)]`` from :func:`wrench_rows`.

    Args:
        noise_std: (6,) [N, N m] noise per wrench row.
        prior_mean, prior_std: (10,) or (16,) with offsets; default 0 and
            :data:`WRENCH_PRIOR_STD`.
        method, forgetting, detector, native: as :class:`RecursiveEstimator`.
    """
    p = 16 if offsets else 10
    std = WRENCH_PRIOR_STD[:p] if prior_std is None else prior_std
    return RecursiveEstimator(
        6, PHI_NAMES + (OFFSET_NAMES if offsets else ()), method=method, forgetting=forgetting,
        prior_mean=prior_mean, prior_std=std, noise_std=noise_std,
        exact_columns=tuple(range(10, 16)) if offsets else (), detector=detector,
        native=native)


def effort_estimator(
    *,
    noise_std: Sequence[float] | npt.ArrayLike | torch.Tensor,
    friction_mean: Sequence[float] | npt.ArrayLike | torch.Tensor,
    friction_std: Sequence[float] | npt.ArrayLike | torch.Tensor,
    friction_names: Sequence[str] | None = None,
    method: OnlineMethod = "rls",
    forgetting: float = 1.0,
    detector: ChangeDetector | None = None,
    native: bool = True,
) -> RecursiveEstimator:
    """An estimator for the effort route: unknowns phi (10) then the joints' friction
    coefficients (``RobotDynamics.friction_regressor`` columns), whose prior (mean, std)
    comes from a gripper-only calibration; rows are the n joints' residual efforts
    ``effort - RobotDynamics.joint_torques(q, qd, qdd, friction=False)`` [N m] with the
    regressor ``[payload_regressor | friction_regressor]`` (n, 10 + 2 n).

    Args:
        noise_std: (n,) [N m] effort residual noise per joint.
        friction_mean, friction_std: (2 n,) [N m s/rad, N m].
        method, forgetting, detector, native: as :class:`RecursiveEstimator`.
    """
    fm = _vector("friction_mean", friction_mean, int(np.size(np.asarray(friction_mean))))
    n2 = fm.size
    names = (tuple(friction_names) if friction_names is not None
             else tuple(f"friction_{j}" for j in range(n2)))
    return RecursiveEstimator(
        n2 // 2, PHI_NAMES + names, method=method, forgetting=forgetting,
        prior_mean=np.concatenate((np.zeros(10), fm)),
        prior_std=np.concatenate((np.asarray(EFFORT_PRIOR_STD),
                                  _vector("friction_std", friction_std, n2, positive=True))),
        noise_std=noise_std, detector=detector, native=native)


def wrench_rows(
    w: _Array, al: _Array, a: _Array, g: _Array, *, offsets: bool = True,
    out: _Array | None = None,
) -> _Array:
    r"""One sample's F/T regressor in numpy: the fast path of
    :func:`~torch_payload.rigid_body.newton_euler.regressor` (tested equal to it).

    .. math::

        Y = \begin{bmatrix} a - g & [\alpha]_\times + [\omega]_\times^2 & 0 & I \\
                             0 & -[a - g]_\times & L(\alpha) + [\omega]_\times L(\omega) & I
            \end{bmatrix}

    Args:
        w, al, a, g: (3,) MF angular velocity [rad/s], angular acceleration [rad/s^2],
            linear acceleration [m/s^2] and gravity [m/s^2], MF axes.
        offsets: append the (6, 6) identity of the F/T offsets.
        out: a (6, 16) (or (6, 10)) array to fill; its offset block is written too.

    Returns:
        (6, 16) or (6, 10), rows ``[force; torque]``.
    """
    wx, wy, wz = float(w[0]), float(w[1]), float(w[2])
    ax, ay, az = float(al[0]), float(al[1]), float(al[2])
    gx, gy, gz = float(a[0] - g[0]), float(a[1] - g[1]), float(a[2] - g[2])
    xx, yy, zz = wx * wx, wy * wy, wz * wz
    xy, xz, yz = wx * wy, wx * wz, wy * wz
    rows = (
        (gx, -(yy + zz), xy - az, xz + ay, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (gy, xy + az, -(xx + zz), yz - ax, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (gz, xz - ay, yz + ax, -(xx + yy), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, gz, -gy, ax, ay - xz, az + xy, -yz, yy - zz, yz),
        (0.0, -gz, 0.0, gx, xz, ax + yz, zz - xx, ay, az - xy, -xz),
        (0.0, gy, -gx, 0.0, -xy, xx - yy, ax - yz, xy, ay + xz, az),
    )
    p = 16 if offsets else 10
    if out is None:
        out = np.zeros((6, p))
        if offsets:
            out[:, 10:] = np.eye(6)
    elif out.shape != (6, p):
        raise ValueError(f"out: expected shape (6, {p}), got {out.shape}")
    elif offsets:
        out[:, 10:] = np.eye(6)
    out[:, :10] = rows
    return out
