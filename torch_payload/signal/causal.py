"""Causal (forward-only) low-pass filtering, batch and one sample at a time: what a robot's
controller can run while it moves, beside the zero-phase filters of
:mod:`torch_payload.signal.zero_phase`, which need the future of the signal.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import signal as _sps

from torch_payload.signal.zero_phase import DEFAULT_CUTOFF_HZ, DEFAULT_ORDER, butter_sos

__all__ = ["StreamingLowpass", "causal_lowpass", "filter_variance_inflation"]

_Array = npt.NDArray[np.float64]


def _check_start(start: str) -> None:
    if start not in ("rest", "zero"):
        raise ValueError(f"start: expected 'rest' or 'zero', got {start!r}")


def causal_lowpass(x: npt.ArrayLike, rate_hz: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                   *, order: int = DEFAULT_ORDER, start: str = "rest") -> _Array:
    """Forward-only Butterworth low-pass of one trajectory, started at rest on ``x[0]``
    (``start="rest"``) or from zero (``"zero"``).

    The same filter as one pass of :func:`torch_payload.signal.lowpass` (second-order
    sections), without the backward pass: output n depends on inputs 0..n only, at the price
    of a phase lag (group delay at low frequency about :math:`2.61 / (2 \\pi f_c)` for order
    4: 42 ms at 10 Hz). Its state starts at the steady state of a constant ``x[0]``
    (``scipy.signal.sosfilt_zi``), so a recording that starts at rest has no start-up
    transient. ``start="zero"`` takes the input as zero before ``x[0]``: what parallel
    filtering needs, since then filtered rows and filtered measurements obey the same
    linear equation from the first sample, and a first sample that is off (a velocity
    differentiated across the start) counts once, not as if it had lasted forever.

    Args:
        x: (N, ...) samples, time first.
        rate_hz, cutoff_hz, order: as :func:`torch_payload.signal.lowpass`.

    Returns:
        (N, ...) float64.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0 or len(arr) == 0:
        raise ValueError(f"x: expected (N, ...) with N >= 1, got shape {arr.shape}")
    _check_start(start)
    sos = butter_sos(rate_hz, cutoff_hz, order)
    zi = _sps.sosfilt_zi(sos)  # (sections, 2) for a unit step
    zi = zi.reshape(zi.shape + (1,) * (arr.ndim - 1)) * (arr[0] if start == "rest"
                                                         else np.zeros_like(arr[0]))
    out: _Array = _sps.sosfilt(sos, arr, axis=0, zi=zi)[0]
    return out


def filter_variance_inflation(rate_hz: float, cutoff_hz: float | None,
                              order: int = DEFAULT_ORDER, *, zero_phase: bool = False) -> float:
    """How much a least-squares covariance understates the variance of an estimate when its
    weights come from the std of *filtered* white noise: ``1 / sum_k h_k^2`` (``h`` the
    filter's impulse response, DC gain 1).

    Filtered white noise of variance s^2 has variance ``s^2 sum h_k^2`` per sample but
    carries no more information than the unfiltered noise (the long-run variance stays s^2);
    a recursion that weighs every sample as independent with the filtered variance is
    over-confident by that ratio. ``zero_phase=False``: the causal filter of
    :func:`causal_lowpass` (about 6.1 at 10 Hz, 125 Hz), whose residuals give
    :func:`calibrate`'s noise std by default; ``True``: the zero-phase one of
    :func:`torch_payload.signal.lowpass` (about 6.9), which gives them with
    ``filtering="signals"``. 1 without filtering.
    """
    if cutoff_hz is None:
        return 1.0
    n = max(64, int(40 * rate_hz / cutoff_hz))
    impulse = np.zeros(2 * n + 1)
    impulse[n if zero_phase else 0] = 1.0
    sos = butter_sos(rate_hz, cutoff_hz, order)
    h = _sps.sosfiltfilt(sos, impulse) if zero_phase else _sps.sosfilt(sos, impulse)
    return float(1.0 / np.sum(h * h))


def start_up_time(rate_hz: float, cutoff_hz: float | None, order: int = DEFAULT_ORDER, *,
                  tol: float = 0.01, stages: int = 1) -> float:
    """Seconds until a start-up error of :func:`causal_lowpass` (``start="rest"``) has
    decayed below ``tol`` of its largest value: the filter started at rest on a first
    sample that was off by 1 (one noisy sample taken as the level before the start) and fed
    the true level after it. ``stages`` > 1: that error then also passes through
    ``stages - 1`` more copies of the filter started from zero (a parallel-filtered
    model's output filtered again by an online estimator's row filter). The last sample
    above ``tol``, plus one. At 125 Hz, 10 Hz, order 4, ``tol`` 1 %: 0.176 s, 0.28 s for two
    stages; 0 without filtering."""
    if cutoff_hz is None:
        return 0.0
    if int(stages) < 1:
        raise ValueError(f"stages: expected >= 1, got {stages!r}")
    n = max(64, int(60 * int(stages) * rate_hz / cutoff_hz))
    sos = butter_sos(rate_hz, cutoff_hz, order)
    # started at rest on the first sample, off by 1; the error-free input 0 after it
    y = _sps.sosfilt(sos, np.r_[1.0, np.zeros(n - 1)], zi=_sps.sosfilt_zi(sos))[0]
    for _ in range(int(stages) - 1):
        y = _sps.sosfilt(sos, y)
    above = np.flatnonzero(np.abs(y) > tol * np.abs(y).max())
    return float((above[-1] + 1) / rate_hz) if above.size else 0.0


class StreamingLowpass:
    """:func:`causal_lowpass` one sample at a time (a robot's controller loop).

    Transposed direct form II per second-order section; constant cost and state
    (2 values per section and channel).

    Args:
        n_channels: the width of one sample.
        rate_hz, cutoff_hz, order: as :func:`causal_lowpass`.
    """

    def __init__(self, n_channels: int, rate_hz: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                 *, order: int = DEFAULT_ORDER, start: str = "rest") -> None:
        _check_start(start)
        self._sos = butter_sos(rate_hz, cutoff_hz, order)
        self._zi_unit = _sps.sosfilt_zi(self._sos) * (1.0 if start == "rest" else 0.0)
        self._z = np.zeros((len(self._sos), 2, int(n_channels)))
        self._started = False

    def __call__(self, x: npt.ArrayLike) -> _Array:
        """Filter one sample ``x`` (n_channels,); returns the filtered sample."""
        v = np.asarray(x, dtype=np.float64)
        if not self._started:
            self._z = self._zi_unit[:, :, None] * v[None, None, :]
            self._started = True
        z = self._z
        for i, (b0, b1, b2, _, a1, a2) in enumerate(self._sos):
            y = b0 * v + z[i, 0]
            z[i, 0] = b1 * v - a1 * y + z[i, 1]
            z[i, 1] = b2 * v - a2 * y
            v = y
        return np.array(v, dtype=np.float64)
