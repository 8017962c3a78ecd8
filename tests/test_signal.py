"""Preprocessing: zero-phase low-pass filtering and differentiation of one trajectory."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import signal as sps

from torch_payload.constants import RECORD_RATE_HZ
from torch_payload.signal import (
    DEFAULT_CUTOFF_HZ,
    differentiate,
    lowpass,
    lowpass_padlen,
)

RATE = RECORD_RATE_HZ  # 125 Hz


def _t(seconds: float = 20.0, rate: float = RATE) -> np.ndarray:
    return np.arange(0.0, seconds, 1.0 / rate)


def _middle(t: np.ndarray, margin_s: float = 2.0) -> np.ndarray:
    """Away from the ends, where the edge padding's transient has decayed (the filter's
    impulse response lasts ~ a few / cutoff seconds: 2 s is > 10 time constants at 10 Hz)."""
    return (t > t[0] + margin_s) & (t < t[-1] - margin_s)


def test_default_cutoff_between_motion_and_nyquist() -> None:
    assert 3.0 < DEFAULT_CUTOFF_HZ < 0.5 * RATE


def test_lowpass_passes_1hz_without_lag_or_gain_change() -> None:
    """|filtered - x| < 1e-3 for a unit 1 Hz sine bounds both the amplitude change (< 1e-3)
    and the lag (< 1e-3 / (2 pi) s = 0.16 ms, 1/50 of a sample): zero phase. Theory: the
    squared response at 1 Hz is 1 - 1e-8."""
    t = _t()
    x = np.sin(2 * np.pi * 1.0 * t)
    y = lowpass(x, RATE)
    mid = _middle(t)
    assert np.abs(y - x)[mid].max() < 1e-3
    # amplitude by projection on the sine: the gain itself
    gain = 2 * np.mean((y * x)[mid]) / 1.0
    assert abs(gain - 1.0) < 1e-3
    # the check would see a lag: a causal filter of the same design is far off
    causal = sps.sosfilt(sps.butter(4, DEFAULT_CUTOFF_HZ, fs=RATE, output="sos"), x)
    assert np.abs(causal - x)[mid].max() > 1e-2


def test_lowpass_removes_40hz() -> None:
    """40 Hz is 4x the cut-off: 8th-order zero-phase attenuation 1 / (1 + 4^8) = 1.5e-5;
    < 1e-3 of the amplitude is asserted."""
    t = _t()
    x = np.sin(2 * np.pi * 1.0 * t) + 0.5 * np.sin(2 * np.pi * 40.0 * t)
    y = lowpass(x, RATE)
    mid = _middle(t)
    assert np.abs(y - np.sin(2 * np.pi * 1.0 * t))[mid].max() < 1e-3
    assert np.abs(lowpass(np.sin(2 * np.pi * 40.0 * t), RATE))[mid].max() < 1e-3


def test_lowpass_axis_channels_and_torch() -> None:
    t = _t(5.0)
    gen = np.random.default_rng(0)
    x = np.cumsum(gen.standard_normal((t.size, 3)), axis=0)
    y0 = lowpass(x, RATE)
    y1 = lowpass(x.T, RATE, axis=1)
    assert y0.shape == x.shape
    np.testing.assert_allclose(y1.T, y0, rtol=0, atol=1e-12)
    # each channel is filtered on its own
    np.testing.assert_allclose(y0[:, 2], lowpass(x[:, 2], RATE), rtol=0, atol=1e-12)
    xt = torch.tensor(x, dtype=torch.float32)
    yt = lowpass(xt, RATE)
    assert isinstance(yt, torch.Tensor) and yt.dtype == torch.float32
    np.testing.assert_allclose(yt.numpy(), y0, rtol=0, atol=1e-3 * np.abs(y0).max())


def test_lowpass_too_short_or_bad_arguments() -> None:
    n = lowpass_padlen()  # 15 for the default order 4
    assert n == 15
    with pytest.raises(ValueError, match=rf"x: expected more than {n} samples along axis 0"):
        lowpass(np.zeros(n), RATE)
    lowpass(np.zeros(n + 1), RATE)  # one more is enough
    with pytest.raises(ValueError, match="x: expected more than 15 samples along axis 1"):
        lowpass(np.zeros((100, 10)), RATE, axis=1)
    with pytest.raises(ValueError, match="cutoff_hz: expected 0 < cutoff < Nyquist"):
        lowpass(np.zeros(100), RATE, 70.0)
    with pytest.raises(ValueError, match="x: expected finite values, found 1 NaN/inf"):
        lowpass(np.r_[np.zeros(50), np.nan, np.zeros(50)], RATE)
    with pytest.raises(ValueError, match="rate_hz"):
        lowpass(np.zeros(100), 0.0)
    with pytest.raises(ValueError, match="order"):
        lowpass(np.zeros(100), RATE, order=0)


@pytest.mark.parametrize("rate", [RATE, 2 * RATE])
def test_central_differences_match_the_cosine(rate: float) -> None:
    """The truncation error of x = sin(w t) is at most w^3 h^2 / 6 inside and w^3 h^2 / 3 at
    the one-sided ends (h = 1 / rate); 1 % over that for rounding."""
    t = _t(5.0, rate)
    w = 2 * np.pi * 2.0
    h = 1.0 / rate
    err = np.abs(differentiate(np.sin(w * t), rate) - w * np.cos(w * t))
    assert err[1:-1].max() <= 1.01 * w**3 * h**2 / 6
    assert err[[0, -1]].max() <= 1.01 * w**3 * h**2 / 3


def test_central_differences_are_second_order_and_exact_for_quadratics() -> None:
    w = 2 * np.pi * 2.0
    errs = []
    for rate in (RATE, 2 * RATE):
        t = _t(5.0, rate)
        errs.append(np.abs(differentiate(np.sin(w * t), rate) - w * np.cos(w * t))[1:-1].max())
    assert 3.9 < errs[0] / errs[1] < 4.1  # halving h quarters the error
    t = _t(2.0)
    q = 3.0 + 2.0 * t - 0.7 * t**2
    np.testing.assert_allclose(differentiate(q, RATE), 2.0 - 1.4 * t, rtol=0, atol=1e-9)


def test_savgol_matches_the_cosine() -> None:
    """Cubic fit over 9 samples (72 ms) of a 2 Hz sine: error ~1e-4 of the amplitude inside
    (measured 7e-5), ~2e-3 at the ends where the window is one-sided; 2x margins."""
    t = _t(5.0)
    w = 2 * np.pi * 2.0
    err = np.abs(differentiate(np.sin(w * t), RATE, method="savgol") - w * np.cos(w * t)) / w
    assert err[10:-10].max() < 2e-4
    assert err.max() < 5e-3


def test_differentiate_shapes_torch_and_errors() -> None:
    t = _t(2.0)
    x = np.stack((np.sin(t), np.cos(t)), axis=1)
    d = differentiate(x, RATE)
    assert d.shape == x.shape
    np.testing.assert_allclose(differentiate(x.T, RATE, axis=1).T, d, rtol=0, atol=1e-12)
    dt = differentiate(torch.tensor(x), RATE)
    assert isinstance(dt, torch.Tensor) and dt.dtype == torch.float64
    with pytest.raises(ValueError, match="x: expected at least 3 samples"):
        differentiate(np.zeros(2), RATE)
    with pytest.raises(ValueError, match="x: expected at least window=9 samples"):
        differentiate(np.zeros(8), RATE, method="savgol")
    with pytest.raises(ValueError, match="window, polyorder"):
        differentiate(np.zeros(100), RATE, method="savgol", window=8)
    with pytest.raises(ValueError, match="method"):
        differentiate(np.zeros(100), RATE, method="spline")  # type: ignore[call-overload]


# ------------------------------------------------ many channels: the in-place filter
def _native_filter_state(monkeypatch: pytest.MonkeyPatch, on: bool) -> None:
    """The native filter as built (``on``) or absent (SciPy's path)."""
    from torch_payload.signal import _native_sos

    if not on:
        monkeypatch.setattr(_native_sos, "_state", {"fn": None})


def test_native_filter_is_built_where_a_compiler_is() -> None:
    import os
    import shutil

    from torch_payload._native import NATIVE_ENV
    from torch_payload.signal import _native_sos

    if os.environ.get(NATIVE_ENV) == "0" or shutil.which(os.environ.get("CC") or "cc") is None:
        pytest.skip("no C compiler here (or the native code is off): SciPy's path runs")
    assert _native_sos._function() is not None


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_lowpass_is_scipys_sosfiltfilt_to_the_bit(order: int) -> None:
    """The in-place filter runs SciPy's operations in SciPy's order: equal to the bit, for
    odd and even orders, at the shortest length the padding allows and a long one."""
    gen = np.random.default_rng(order)
    sos = sps.butter(order, 7.0, btype="low", fs=RATE, output="sos")
    pad = lowpass_padlen(order)
    for n in (pad + 1, pad + 2, 333):
        x = gen.standard_normal((n, 11)) * 10.0 ** gen.uniform(-4, 4, 11)
        got = lowpass(x, RATE, 7.0, order=order)
        ref = sps.sosfiltfilt(sos, x, axis=0, padlen=pad)
        assert np.array_equal(got, ref), float(np.abs(got - ref).max())


@pytest.mark.parametrize("native", [True, False])
def test_lowpass_segments_filters_each_segment_and_keeps_zero_channels(
        native: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_payload.signal import lowpass_segments

    _native_filter_state(monkeypatch, native)
    gen = np.random.default_rng(3)
    lengths = [40, 17, 120]
    x = gen.standard_normal((sum(lengths), 4, 5)).cumsum(0)
    x[:, 1, 2] = 0.0  # a zero channel
    x[:40, 3, 0] = 0.0  # zero in one segment only
    got = lowpass_segments(torch.from_numpy(x), RATE, lengths=lengths)
    assert isinstance(got, torch.Tensor) and got.shape == x.shape
    start = 0
    for k in lengths:
        seg = x[start:start + k]
        ref = sps.sosfiltfilt(sps.butter(4, DEFAULT_CUTOFF_HZ, fs=RATE, output="sos"),
                              seg, axis=0, padlen=lowpass_padlen())
        assert np.array_equal(got.numpy()[start:start + k], ref)
        start += k
    assert not got[:, 1, 2].any()
    assert not got[:40, 3, 0].any() and got[40:, 3, 0].any()


def test_lowpass_segments_refusals() -> None:
    from torch_payload.signal import lowpass_segments

    x = np.zeros((60, 3))
    with pytest.raises(ValueError, match="lengths: expected segment lengths adding up to "
                                         "the 60 samples"):
        lowpass_segments(x, RATE, lengths=[30, 20])
    with pytest.raises(ValueError, match="expected more than 15 samples in each segment"):
        lowpass_segments(x, RATE, lengths=[50, 10])
    x[33, 1] = np.inf
    with pytest.raises(ValueError, match="x: expected finite values, found 1 NaN/inf"):
        lowpass_segments(x, RATE, lengths=[30, 30])
