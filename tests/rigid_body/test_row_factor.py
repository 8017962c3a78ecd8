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
