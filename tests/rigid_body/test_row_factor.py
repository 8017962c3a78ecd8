"""The small pieces under the batch solves' speed: the triangular factor that skips zero
columns (rigid_body.identification._linalg.row_factor) against a plain QR, and the finite
check's shortcut (_validation.check_finite) on the cases where a sum could mislead."""

from __future__ import annotations

import pytest
import torch

from torch_payload._validation import check_finite
from torch_payload.rigid_body.identification._linalg import row_factor


def test_row_factor_has_the_rows_gram_matrix_and_keeps_zero_columns_zero() -> None:
    g = torch.Generator().manual_seed(3)
    X = torch.randn(500, 12, generator=g, dtype=torch.float64)
    X[:, [1, 4, 5, 11]] = 0.0  # structurally zero columns, as a joint's rows of a regressor
    R = row_factor(X)
    assert R.shape == (12, 12)
    assert bool((R[:, [1, 4, 5, 11]] == 0).all())
    torch.testing.assert_close(R.T @ R, X.T @ X, rtol=1e-12, atol=1e-9)
    live = [0, 2, 3, 6, 7, 8, 9, 10]
    # least squares on the factor is least squares on the rows
    b = torch.randn(500, generator=g, dtype=torch.float64)
    Rb = row_factor(torch.cat((X[:, live], b[:, None]), 1))
    x_f = torch.linalg.lstsq(Rb[:, :-1], Rb[:, -1:]).solution[:, 0]
    x_r = torch.linalg.lstsq(X[:, live], b[:, None]).solution[:, 0]
    torch.testing.assert_close(x_f, x_r, rtol=1e-10, atol=1e-12)


def test_row_factor_of_fewer_rows_than_columns_and_of_zeros() -> None:
    X = torch.zeros(3, 5, dtype=torch.float64)
    assert bool((row_factor(X) == 0).all()) and row_factor(X).shape == (3, 5)
    X[:, 2] = torch.tensor([1.0, 2.0, 2.0])
    R = row_factor(X)
    torch.testing.assert_close(R.T @ R, X.T @ X)


def test_check_finite_shortcut_misses_nothing_and_refuses_nothing_finite() -> None:
    big = torch.full((4,), 1e308, dtype=torch.float64)  # finite, but its sum overflows
    check_finite("big", big)
    check_finite("ints", torch.arange(5))
    check_finite("empty", torch.zeros(0))
    check_finite("bool", torch.tensor([True, False]))
    for bad, n in ((torch.tensor([1.0, float("nan"), 2.0]), 1),
                   (torch.tensor([float("inf"), -float("inf"), 0.0]), 2),  # sum NaN
                   (torch.tensor([1e308, 1e308, float("nan")], dtype=torch.float64), 1)):
        with pytest.raises(ValueError, match=f"found {n} NaN/inf of 3"):
            check_finite("x", bad)


def test_identify_from_row_factors_equals_identify_from_the_rows() -> None:
    """``identify(..., row_factors=...)``: the weighted passes start from the caller's
    compressed rows; the estimate, its covariance and the residual diagnostics are those
    of the plain call, for every method."""
    from torch_payload.rigid_body.identification import IdentificationError, identify

    g = torch.Generator().manual_seed(11)
    N, k, p = 400, 3, 12
    Y = torch.randn(N, k, p, generator=g, dtype=torch.float64)
    Y[:, 2, 5:8] = 0.0  # a row type that does not see some unknowns
    x = torch.randn(p, generator=g, dtype=torch.float64)
    y = (Y @ x) + torch.randn(N, k, generator=g, dtype=torch.float64) * torch.tensor(
        [0.1, 0.5, 0.02], dtype=torch.float64)
    factors = [row_factor(torch.cat((Y[:, j], y[:, j, None]), 1)) for j in range(k)]
    for method in ("ols", "tls", "consistent"):
        ref = identify(Y, y, method=method, correlation_lags=3)  # type: ignore[arg-type]
        got = identify(Y, y, method=method, correlation_lags=3,  # type: ignore[arg-type]
                       row_factors=factors)
        torch.testing.assert_close(got.parameters.phi, ref.parameters.phi, rtol=1e-9,
                                   atol=1e-12)
        torch.testing.assert_close(got.covariance, ref.covariance, rtol=1e-8, atol=1e-14)
        torch.testing.assert_close(got.noise_std, ref.noise_std, rtol=1e-9, atol=1e-14)
    with pytest.raises(IdentificationError, match="expected 3 tensors"):
        identify(Y, y, row_factors=factors[:2])
    with pytest.raises(IdentificationError, match="shape \\(m, 13\\)"):
        identify(Y, y, row_factors=[f[:, :-1] for f in factors])
    with pytest.raises(IdentificationError, match="not both"):
        identify(Y, y, row_factors=factors, weights=torch.ones(k, dtype=torch.float64))
    with pytest.raises(IdentificationError, match="offsets"):
        identify(Y, y, row_factors=factors, offsets=True)
