"""The zero-phase Butterworth of :func:`~torch_payload.signal.zero_phase.lowpass` as machine
code, for many channels at once (the batch identification filters a few hundred regressor
channels a recording).

``scipy.signal.sosfiltfilt`` runs one channel after another and the regressors are
(samples, channels) arrays, so each call first copies the channels into rows, pads them,
filters, reverses and copies back; with a few hundred channels that bookkeeping costs as
much as the filter. The C function here runs the same recursions on the array as it lies:
time outside, the channels inside (each section's state is a row of channels), writing the
filtered samples straight into the caller's output, and only the channels it is given
(the caller leaves the zero ones out).

The arithmetic is the same as SciPy's, operation for operation (``sosfiltfilt`` with odd
padding of ``padlen`` samples, its initial states ``sosfilt_zi(sos) * x[0]`` forwards and
``* y[-1]`` backwards, each section in direct form II transposed:
``y = b0 x + z0; z0 = b1 x - a1 y + z1; z1 = b2 x - a2 y``), in IEEE double without
fused multiply-adds (:mod:`torch_payload._native`): the results equal SciPy's to the bit
(``tests/signal/test_native_sos.py``). Two things are skipped because nothing reads them:
the forward pass's outputs over the left padding and the backward pass over it.

Optional: :func:`native_sosfiltfilt` returns False where the compiler is not available, and
the caller keeps SciPy.
"""

from __future__ import annotations

import ctypes
import threading
from typing import Any

import numpy as np

from torch_payload._native import compile_c

__all__ = ["native_sosfiltfilt"]

_SOURCE = r"""
/* the state rows z0, z1 (ns x nc) at rest for the value v of each channel */
static void start_state(double *restrict z0, double *restrict z1, const double *restrict v,
                        const double *restrict zi, long ns, long nc)
{
    long s, c;
    for (s = 0; s < ns; s++)
        for (c = 0; c < nc; c++) {
            z0[s * nc + c] = zi[2 * s] * v[c];
            z1[s * nc + c] = zi[2 * s + 1] * v[c];
        }
}

/* one sample v (nc channels) through the ns sections, in place (direct form II transposed) */
static void sections(double *restrict z0, double *restrict z1, double *restrict v,
                     const double *restrict sos, long ns, long nc)
{
    long s, c;
    for (s = 0; s < ns; s++) {
        const double b0 = sos[6 * s], b1 = sos[6 * s + 1], b2 = sos[6 * s + 2];
        const double a1 = sos[6 * s + 4], a2 = sos[6 * s + 5];
        double *restrict p = z0 + s * nc, *restrict q = z1 + s * nc;
        for (c = 0; c < nc; c++) {
            const double xi = v[c];
            const double yo = b0 * xi + p[c];
            p[c] = b1 * xi - a1 * yo + q[c];
            q[c] = b2 * xi - a2 * yo;
            v[c] = yo;
        }
    }
}

/* y[t * ld + cols[c]] = the zero-phase filter of x[t * ld + cols[c]], t < n, c < nc.
   sos: ns sections (b0 b1 b2 a0 a1 a2, a0 = 1); zi: ns x 2 steady states per unit step;
   work: 2 ns nc + nc + pad nc doubles. Returns 0, or 1 when an output is not finite. */
int sos_filtfilt(const double *restrict x, double *restrict y, long n, long ld,
                 const long *restrict cols, long nc, const double *restrict sos, long ns,
                 const double *restrict zi, long pad, double *restrict work)
{
    double *restrict z0 = work, *restrict z1 = work + ns * nc;
    double *restrict v = work + 2 * ns * nc, *restrict r = v + nc;
    long m = n + 2 * pad, t, c;
    double acc = 0.0;
    for (t = 0; t < m; t++) {
        if (t < pad) {            /* odd extension on the left: 2 x[0] - x[pad - t] */
            const double *a = x, *b = x + (pad - t) * ld;
            for (c = 0; c < nc; c++) v[c] = 2.0 * a[cols[c]] - b[cols[c]];
        } else if (t < pad + n) {
            const double *a = x + (t - pad) * ld;
            for (c = 0; c < nc; c++) v[c] = a[cols[c]];
        } else {                  /* on the right: 2 x[n - 1] - x[n - 2 - i] */
            const double *a = x + (n - 1) * ld, *b = x + (n - 2 - (t - pad - n)) * ld;
            for (c = 0; c < nc; c++) v[c] = 2.0 * a[cols[c]] - b[cols[c]];
        }
        if (t == 0) start_state(z0, z1, v, zi, ns, nc);
        sections(z0, z1, v, sos, ns, nc);
        if (t >= pad + n) {
            double *out = r + (t - pad - n) * nc;
            for (c = 0; c < nc; c++) out[c] = v[c];
        } else if (t >= pad) {
            double *out = y + (t - pad) * ld;
            for (c = 0; c < nc; c++) out[cols[c]] = v[c];
        }
    }
    /* backwards, from the forward pass's last output */
    for (t = m - 1; t >= pad; t--) {
        if (t >= pad + n) {
            const double *a = r + (t - pad - n) * nc;
            for (c = 0; c < nc; c++) v[c] = a[c];
        } else {
            const double *a = y + (t - pad) * ld;
            for (c = 0; c < nc; c++) v[c] = a[cols[c]];
        }
        if (t == m - 1) start_state(z0, z1, v, zi, ns, nc);
        sections(z0, z1, v, sos, ns, nc);
        if (t < pad + n) {
            double *out = y + (t - pad) * ld;
            for (c = 0; c < nc; c++) {
                out[cols[c]] = v[c];
                acc += v[c] - v[c];   /* 0, or NaN for an inf or a NaN */
            }
        }
    }
    return acc == 0.0 ? 0 : 1;
}
"""

_lock = threading.Lock()
_state: dict[str, Any] = {}


def _function() -> Any:
    """The compiled ``sos_filtfilt``, built on first use (None where it cannot be)."""
    with _lock:
        if "fn" not in _state:
            lib = compile_c(_SOURCE)
            fn = None
            if lib is not None:
                fn = lib.sos_filtfilt
                fn.restype = ctypes.c_int
                fn.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_long,
                               ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p, ctypes.c_long,
                               ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p)
                _state["lib"] = lib  # keeps it loaded
            _state["fn"] = fn
        return _state["fn"]


def native_sosfiltfilt(sos: np.ndarray, zi: np.ndarray, padlen: int, x: np.ndarray,
                       out: np.ndarray, cols: np.ndarray) -> bool:
    """Filter the channels ``cols`` of ``x`` (n, ld) along its rows into the same channels
    of ``out`` (n, ld), as ``sosfiltfilt(sos, x[:, cols], axis=0, padlen=padlen)`` would;
    the other channels of ``out`` are not touched. ``zi``: ``sosfilt_zi(sos)``.

    Returns False, with ``out`` unspecified in ``cols``, where the native code is not
    available, an array is not C-contiguous float64, or an output is not finite (the caller
    then runs SciPy, which raises on non-finite input); True when done.
    """
    fn = _function()
    n = x.shape[0] if x.ndim == 2 else 0
    if (fn is None or x.ndim != 2 or out.shape != x.shape or x.dtype != np.float64
            or out.dtype != np.float64 or not x.flags.c_contiguous
            or not out.flags.c_contiguous or not 0 < padlen < n):
        return False
    s = np.ascontiguousarray(sos, dtype=np.float64)
    z = np.ascontiguousarray(zi, dtype=np.float64)
    c = np.ascontiguousarray(cols, dtype=np.int64)
    if s.shape != (len(z), 6) or z.shape[1:] != (2,) or (len(c) and not (
            0 <= int(c.min()) and int(c.max()) < x.shape[1])):
        return False
    if not len(c):
        return True
    ns, nc = len(s), len(c)
    work = np.empty(2 * ns * nc + nc + padlen * nc)
    status = fn(x.ctypes.data, out.ctypes.data, n, x.shape[1], c.ctypes.data, nc,
                s.ctypes.data, ns, z.ctypes.data, padlen, work.ctypes.data)
    return status == 0
