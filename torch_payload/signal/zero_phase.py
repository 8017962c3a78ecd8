"""Preprocessing of recorded robot signals: zero-phase low-pass filtering and differentiation.

A real recording needs both before identification: F/T and effort signals carry sensor
noise and structural vibration well above the motion's content, and joint accelerations
(when not recorded) come from differentiating velocities, which amplifies noise in
proportion to frequency. Filter both sides of the regression (the regressor's motion
signals *and* the measured wrench) with the same filter, so that they stay aligned in time
and in gain.

Every function works on one trajectory at a time along ``axis`` (time, default 0): filtering
across the boundary of two trajectories would smear one into the other, so the caller
splits by ``trajectory_id`` first.

Arrays in, arrays out: numpy arrays (or anything ``numpy.asarray`` accepts) give float64
numpy arrays; a ``torch.Tensor`` gives a tensor of the same dtype and device back (the work
is done in numpy on the CPU; these are offline preprocessing steps, not in a gradient path).
"""

from __future__ import annotations

import functools
from typing import Any, Literal, overload

import numpy as np
import numpy.typing as npt
import torch
from scipy import signal as _sps

from torch_payload.constants import RECORD_RATE_HZ

__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_ORDER",
    "butter_sos",
    "differentiate",
    "lowpass",
    "lowpass_padlen",
    "lowpass_segments",
]

#: Default low-pass cut-off [Hz] for identification preprocessing.
#:
#: Why 10 Hz:
#:
#: * The signal of interest is the rigid-body response to the commanded motion. The
#:   excitation trajectories are smooth joint paths whose content lies below a few hertz
#:   (a UR5 joint moving at up to ~1-3 rad/s over a workspace-sized range has its energy
#:   below ~2-3 Hz); 10 Hz keeps a margin of 3-5x above that.
#: * Recording is at 125 Hz (:data:`torch_payload.constants.RECORD_RATE_HZ`, Nyquist
#:   62.5 Hz). Noise and wrist/gripper vibration live across the whole band up to Nyquist;
#:   differentiation multiplies noise at frequency f by 2 pi f, so the cut-off should sit as
#:   low as the motion allows.
#: * With the default 4th-order Butterworth applied forwards and backwards (an effective
#:   8th-order zero-phase filter, gain :math:`1/(1 + (f/f_c)^8)`), a 3 Hz component keeps
#:   99.99 % of its amplitude and a 40 Hz one is attenuated to 1.5e-5.
#: * Robot-identification practice filters at a small multiple of the excitation bandwidth
#:   before differentiating; cut-offs of 10-20 Hz are commonly reported for 100 Hz - 1 kHz
#:   data (a range taken from this project's brief, not checked here against one paper).
#:   The choice matters and has no universal value: Tout, Chevrie, Vermeiren & Dequidt,
#:   "Contribution to robot system identification: noise reduction using a state observer"
#:   (SciTePress, 2022) note that the cut-off "must be well chosen, which is not always easy
#:   to do". The number here is the reasoning above; change it per robot and trajectory
#:   through the ``cutoff_hz`` argument.
DEFAULT_CUTOFF_HZ: float = 10.0

#: Default Butterworth order (per pass; zero-phase filtering doubles it): 4 gives a flat
#: pass band and a steep enough roll-off while staying numerically benign in SOS form.
DEFAULT_ORDER: int = 4

_Array = npt.NDArray[np.float64]


def _to_numpy(name: str, x: Any) -> tuple[_Array, torch.Tensor | None]:
    if isinstance(x, torch.Tensor):
        ref: torch.Tensor | None = x
        arr = x.detach().to("cpu", torch.float64).numpy()
    else:
        ref = None
        arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0:
        raise ValueError(
            f"{name}: expected an array of shape (N, ...) with time first, got a scalar")
    # a finite sum means every entry is finite (one pass, no mask); else look entry by entry
    if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
        bad = int((~np.isfinite(arr)).sum())
        raise ValueError(
            f"{name}: expected finite values, found {bad} NaN/inf of {arr.size}; interpolate "
            "or drop the bad samples (and split the trajectory there) before filtering"
        )
    return arr, ref


@overload
def _back(arr: _Array, ref: None) -> _Array: ...
@overload
def _back(arr: _Array, ref: torch.Tensor) -> torch.Tensor: ...
def _back(arr: _Array, ref: torch.Tensor | None) -> _Array | torch.Tensor:
    if ref is None:
        return arr
    dtype = ref.dtype if ref.is_floating_point() else torch.float64
    return torch.from_numpy(np.ascontiguousarray(arr)).to(device=ref.device, dtype=dtype)


def _check_rate(rate_hz: float) -> None:
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz: expected a positive sample rate [Hz], got {rate_hz}")


def _axis(arr: _Array, axis: int, name: str) -> int:
    if not -arr.ndim <= axis < arr.ndim:
        raise ValueError(f"axis: expected an axis of {name} with shape {arr.shape}, got {axis}")
    return axis % arr.ndim


def butter_sos(rate_hz: float, cutoff_hz: float, order: int) -> _Array:
    """The Butterworth low-pass in second-order sections, with the rate, cut-off and order
    checked (one message for every filter of the package)."""
    _check_rate(rate_hz)
    nyquist = 0.5 * rate_hz
    if not (np.isfinite(cutoff_hz) and 0 < cutoff_hz < nyquist):
        raise ValueError(
            f"cutoff_hz: expected 0 < cutoff < Nyquist = {nyquist:g} Hz (rate {rate_hz:g} Hz), "
            f"got {cutoff_hz}"
        )
    if int(order) != order or order < 1:
        raise ValueError(f"order: expected a positive integer, got {order}")
    return _butter_sos(float(rate_hz), float(cutoff_hz), int(order)).copy()


@functools.lru_cache(maxsize=64)
def _butter_sos(rate_hz: float, cutoff_hz: float, order: int) -> _Array:
    # designed once per (rate, cut-off, order): a recording's rows are filtered column by
    # column with the same filter, and the design costs about 1 ms
    sos: _Array = _sps.butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    return sos


def lowpass_padlen(order: int = DEFAULT_ORDER) -> int:
    """The edge padding that :func:`lowpass` uses, in samples: the signal must be longer.

    It is scipy's default for ``sosfiltfilt``, ``3 (2 n_sections + 1)`` less the number of
    sections with a trailing zero coefficient (for an even order: ``3 (order + 1)``).
    """
    sos = butter_sos(RECORD_RATE_HZ, 0.1 * RECORD_RATE_HZ, order)
    n = sos.shape[0]
    trim = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * (2 * n + 1 - trim)


@overload
def lowpass(
    x: torch.Tensor, rate_hz: float, cutoff_hz: float = ..., *, order: int = ..., axis: int = ...
) -> torch.Tensor: ...
@overload
def lowpass(
    x: npt.ArrayLike, rate_hz: float, cutoff_hz: float = ..., *, order: int = ..., axis: int = ...
) -> _Array: ...
def lowpass(
    x: Any,
    rate_hz: float,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    *,
    order: int = DEFAULT_ORDER,
    axis: int = 0,
) -> _Array | torch.Tensor:
    """Zero-phase Butterworth low-pass filter of one trajectory.

    The filter runs forwards then backwards (``scipy.signal.sosfiltfilt``, second-order
    sections for numerical robustness), so the result has no phase lag and the magnitude
    response is squared:

    .. math:: |H(f)|^2 = \\frac{1}{1 + (f / f_c)^{2n}}

    for order :math:`n` (bilinear-transform warping aside): -6 dB at the cut-off, a flat pass
    band, and an effective order of :math:`2n`. Edges are padded by odd extension
    (scipy's default), so the first and last few tens of samples are less accurate; drop
    them (or a margin of about ``rate_hz / cutoff_hz`` samples) where that matters.

    Args:
        x: (N, ...) samples along ``axis`` (default the first), any unit.
        rate_hz: sample rate [Hz], e.g. :data:`torch_payload.constants.RECORD_RATE_HZ`.
        cutoff_hz: -3 dB frequency of each pass [Hz], below the Nyquist frequency;
            default :data:`DEFAULT_CUTOFF_HZ` (see its reasoning).
        order: Butterworth order of each pass.
        axis: the time axis.

    Returns:
        The filtered signal, same shape (and, for a tensor, dtype and device) as ``x``.

    Raises:
        ValueError: non-finite input, a cut-off outside (0, Nyquist), or a signal not longer
            than the filter's padding (:func:`lowpass_padlen`) along ``axis``.
    """
    arr, ref = _to_numpy("x", x)
    ax = _axis(arr, axis, "x")
    sos = butter_sos(rate_hz, cutoff_hz, order)
    padlen = lowpass_padlen(order)
    n = arr.shape[ax]
    if n <= padlen:
        raise ValueError(
            f"x: expected more than {padlen} samples along axis {ax} for an order-{order} "
            f"zero-phase filter (its edge padding), got {n}; filter a longer trajectory, "
            "lower the order, or skip filtering for this one"
        )
    if ax == 0:  # time first: the segment filter's in-place path, the same numbers
        zi = _sos_zi(float(rate_hz), float(cutoff_hz), int(order))
        return _back(_filter_segments(arr, sos, zi, padlen, [n]), ref)
    out: _Array = _sps.sosfiltfilt(sos, arr, axis=ax, padlen=padlen)
    return _back(out, ref)


@functools.lru_cache(maxsize=64)
def _sos_zi(rate_hz: float, cutoff_hz: float, order: int) -> _Array:
    zi: _Array = _sps.sosfilt_zi(_butter_sos(rate_hz, cutoff_hz, order))
    return zi


@overload
def lowpass_segments(x: torch.Tensor, rate_hz: float, cutoff_hz: float = ..., *,
                     lengths: tuple[int, ...] | list[int] | None = ..., order: int = ...
                     ) -> torch.Tensor: ...
@overload
def lowpass_segments(x: npt.ArrayLike, rate_hz: float, cutoff_hz: float = ..., *,
                     lengths: tuple[int, ...] | list[int] | None = ..., order: int = ...
                     ) -> _Array: ...
def lowpass_segments(
    x: Any,
    rate_hz: float,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    *,
    lengths: tuple[int, ...] | list[int] | None = None,
    order: int = DEFAULT_ORDER,
) -> _Array | torch.Tensor:
    """:func:`lowpass` along axis 0 of ``x`` (N, ...), each segment of ``lengths``
    consecutive samples (one trajectory each; default: one segment) filtered on its own, for
    arrays of many channels (a regression's rows: (N, outputs, unknowns)).

    The same numbers as :func:`lowpass` of each segment, to the bit, with two savings: a
    channel that is zero in every sample is zero after the filter and is not filtered (a
    link regressor is zero above its diagonal, ~40 % of it), and where a C compiler is
    available the channels are filtered together in place
    (:mod:`torch_payload.signal._native_sos`) rather than copied channel by channel
    through ``scipy.signal.sosfiltfilt``, which it falls back to.

    Raises:
        ValueError: as :func:`lowpass` (non-finite input, a bad cut-off, a segment not
            longer than the padding), or ``lengths`` that do not add up to N.
    """
    arr, ref = _to_numpy("x", x)
    n = arr.shape[0]
    parts = [n] if lengths is None else [int(k) for k in lengths]
    if sum(parts) != n or min(parts, default=0) < 0:
        raise ValueError(f"lengths: expected segment lengths adding up to the {n} samples of "
                         f"x, got {parts[:8]}{'...' if len(parts) > 8 else ''} "
                         f"(sum {sum(parts)})")
    sos = butter_sos(rate_hz, cutoff_hz, order)
    padlen = lowpass_padlen(order)
    if short := [k for k in parts if k <= padlen]:
        raise ValueError(
            f"x: expected more than {padlen} samples in each segment for an order-{order} "
            f"zero-phase filter (its edge padding), got {short[0]}; filter longer "
            "trajectories, lower the order, or skip filtering for them")
    zi = _sos_zi(float(rate_hz), float(cutoff_hz), int(order))
    return _back(_filter_segments(arr, sos, zi, padlen, parts), ref)


def _filter_segments(arr: _Array, sos: _Array, zi: _Array, padlen: int, parts: list[int]
                     ) -> _Array:
    """``sosfiltfilt`` along axis 0 of each segment of ``arr`` (checked finite, each
    segment longer than ``padlen``), the zero channels left zero unfiltered."""
    from torch_payload.signal._native_sos import native_sosfiltfilt

    n = arr.shape[0]
    flat = np.ascontiguousarray(arr.reshape(n, -1))
    live = np.flatnonzero(np.any(flat != 0, axis=0))
    out = np.zeros_like(flat)  # numpy's allocation: huge pages for a large array
    start = 0
    for k in parts:
        seg, dst = flat[start:start + k], out[start:start + k]
        start += k
        if not native_sosfiltfilt(sos, zi, padlen, seg, dst, live):
            dst[:, live] = _sps.sosfiltfilt(sos, seg[:, live], axis=0, padlen=padlen)
    return out.reshape(arr.shape)


@overload
def differentiate(
    x: torch.Tensor,
    rate_hz: float,
    *,
    axis: int = ...,
    method: Literal["central", "savgol"] = ...,
    window: int = ...,
    polyorder: int = ...,
) -> torch.Tensor: ...
@overload
def differentiate(
    x: npt.ArrayLike,
    rate_hz: float,
    *,
    axis: int = ...,
    method: Literal["central", "savgol"] = ...,
    window: int = ...,
    polyorder: int = ...,
) -> _Array: ...
def differentiate(
    x: Any,
    rate_hz: float,
    *,
    axis: int = 0,
    method: Literal["central", "savgol"] = "central",
    window: int = 9,
    polyorder: int = 3,
) -> _Array | torch.Tensor:
    """Time derivative of one uniformly sampled trajectory.

    ``method="central"`` (default): second-order central differences inside, second-order
    one-sided differences at the two ends (``numpy.gradient(..., edge_order=2)``), with
    step :math:`h = 1 / \\text{rate}`:

    .. math::

        \\dot x_i \\approx \\frac{x_{i+1} - x_{i-1}}{2h}, \\qquad
        \\dot x_0 \\approx \\frac{-3 x_0 + 4 x_1 - x_2}{2h}

    Its error is :math:`\\tfrac{h^2}{6} \\dddot x` inside (and :math:`\\tfrac{h^2}{3}
    \\dddot x` at the ends); it does not smooth, so low-pass the signal first (or after)
    with :func:`lowpass`. For a sinusoid of frequency f the relative error is about
    :math:`(2 \\pi f h)^2 / 6`: 1.7e-3 at 2 Hz and 125 Hz (4e-4 at 1 Hz).

    ``method="savgol"``: the derivative of a local least-squares polynomial of degree
    ``polyorder`` over ``window`` samples (Savitzky & Golay, Anal. Chem. 36(8), 1964;
    ``scipy.signal.savgol_filter(deriv=1)``, ends fitted by a polynomial on the edge window).
    It smooths and differentiates in one pass; its response falls off above roughly
    ``rate * (polyorder + 1) / (2 window)``.

    Args:
        x: (N, ...) samples along ``axis``, unit U.
        rate_hz: sample rate [Hz].
        axis: the time axis.
        method: ``"central"`` or ``"savgol"``.
        window: Savitzky–Golay window length (odd, > ``polyorder``); ignored otherwise.
        polyorder: Savitzky–Golay polynomial degree; ignored otherwise.

    Returns:
        dx/dt, same shape as ``x``, unit U/s.

    Raises:
        ValueError: non-finite input, or fewer samples than the method needs (3 for central
            differences, ``window`` for Savitzky–Golay).
    """
    arr, ref = _to_numpy("x", x)
    ax = _axis(arr, axis, "x")
    _check_rate(rate_hz)
    n = arr.shape[ax]
    h = 1.0 / rate_hz
    if method == "central":
        if n < 3:
            raise ValueError(
                f"x: expected at least 3 samples along axis {ax} for second-order differences, "
                f"got {n}"
            )
        out: _Array = np.gradient(arr, h, axis=ax, edge_order=2)
    elif method == "savgol":
        if window % 2 != 1 or window <= polyorder or polyorder < 1:
            raise ValueError(
                "window, polyorder: expected an odd window longer than the polynomial degree "
                f"(>= 1), got window={window}, polyorder={polyorder}"
            )
        if n < window:
            raise ValueError(
                f"x: expected at least window={window} samples along axis {ax} for "
                f"Savitzky–Golay differentiation, got {n}; use a shorter window"
            )
        out = _sps.savgol_filter(arr, window, polyorder, deriv=1, delta=h, axis=ax,
                                 mode="interp")
    else:
        raise ValueError(f"method: expected 'central' or 'savgol', got {method!r}")
    return _back(out, ref)
