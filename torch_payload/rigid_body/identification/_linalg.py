"""The linear algebra under every solver: a column-scaled QR + SVD factor of a weighted
regressor, and two small helpers.

Numerics. Columns are scaled to unit norm before any factorisation (the unknowns span kg to
kg m^2 and offsets in N and N m); each weighted pass factorises the scaled regressor by a
QR decomposition and the small p x p triangle by an SVD, which gives the solution, the rank,
the condition number, the covariance and the unexcited directions (its null space). Cost:
O(M p^2) per pass (2-4 passes), no per-sample Python loop.

:func:`_factor` gives :class:`_Factor` ``Aw = (Q U) S Vh D`` (``D`` the column norms):
solve, rank (relative tolerance ``RANK_RTOL``), condition number, leverages (the hat
matrix diagonal) and :math:`(A_w^T A_w)^{-1}`. :func:`_factor_cond_raw` is the condition
number of a regressor as given; :func:`_group_sum` sums per row type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from torch_payload.rigid_body.identification._knobs import RANK_RTOL

__all__ = [
    "_Factor",
    "_GroupedRows",
    "_factor",
    "_factor_cond_raw",
    "_group_sum",
    "row_factor",
]


@dataclass(frozen=True, eq=False)
class _Factor:
    """Column-scaled QR + SVD of a weighted regressor ``Aw = (Q U) S Vh D``."""

    d: torch.Tensor  # (p,) column norms (1 for zero columns): As = Aw / d
    Q: torch.Tensor  # (M, p)
    U: torch.Tensor  # (p, p)
    S: torch.Tensor  # (p,) descending
    Vh: torch.Tensor  # (p, p)

    @property
    def rank(self) -> int:
        if float(self.S[0]) == 0.0:
            return 0
        return int((self.S > RANK_RTOL * self.S[0]).sum())

    @property
    def cond(self) -> float:
        smin = float(self.S[-1])
        return math.inf if smin == 0.0 else float(self.S[0]) / smin

    def solve(self, bw: torch.Tensor) -> torch.Tensor:
        z = self.Vh.T @ ((self.U.T @ (self.Q.T @ bw)) / self.S)
        return z / self.d

    def leverage(self) -> torch.Tensor:
        return (self.Q * self.Q).sum(1)

    def inv_normal(self) -> torch.Tensor:
        """``(Aw^T Aw)^{-1}`` in the unscaled unknowns."""
        Vs = self.Vh.T / self.S
        return (Vs @ Vs.T) / (self.d[:, None] * self.d[None, :])


def _factor(Aw: torch.Tensor) -> _Factor:
    d = torch.linalg.vector_norm(Aw, dim=0)
    d = torch.where(d > 0, d, torch.ones_like(d))
    Q, R = torch.linalg.qr(Aw / d)
    U, S, Vh = torch.linalg.svd(R)
    return _Factor(d=d, Q=Q, U=U, S=S, Vh=Vh)


@dataclass(frozen=True, eq=False, kw_only=True)
class _GroupedFactor(_Factor):
    """:class:`_Factor` of a regressor whose weights are one per row group, built from the
    groups' compressed rows (:class:`_GroupedRows`): ``Q`` is the small stack's, so
    :meth:`solve_own` (the weighted right-hand side the rows were compressed with) replaces
    :meth:`solve`, and :meth:`leverage` gives each row its group's mean hat-matrix diagonal:
    the group sums (all that the noise estimate reads, :func:`~torch_payload.rigid_body.
    identification._solution._noise_var`) are exact."""

    c: torch.Tensor  # (K,) the compressed, weighted right-hand side
    group: torch.Tensor  # (M,) row -> group
    blocks: tuple[int, ...]  # rows of the stack per group

    def solve(self, bw: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError("a grouped factor solves its own right-hand side: solve_own()")

    def solve_own(self) -> torch.Tensor:
        return super().solve(self.c)

    def leverage(self) -> torch.Tensor:
        per_block = torch.stack([(q * q).sum() for q in torch.split(self.Q, list(self.blocks))])
        counts = torch.bincount(self.group, minlength=len(self.blocks)).to(self.Q.dtype)
        return (per_block / counts.clamp_min(1.0))[self.group]


def row_factor(X: torch.Tensor) -> torch.Tensor:
    """The triangular factor ``R`` of the rows ``X`` (m, c) (``X = Q R``, ``Q`` with
    orthonormal columns), (min(m, c), c): not the triangle of ``torch.linalg.qr(X)`` (its
    rows are those of the live columns' QR, so it is upper-triangular only in them) but
    the same Gram matrix ``R^T R = X^T X``, which is all that a least squares, a rank
    decision or a pivoted QR on the rows reads. Columns that are zero in every row are
    left out of the factorisation (they stay zero in ``R``): a joint's rows of an effort
    regressor are zero in the columns of the links before it and of the other joints'
    friction, often half of them, and Householder QR costs ``O(m c^2)``."""
    m, c = X.shape
    if X.device.type == "cpu" and not X.requires_grad:
        # numpy's test and gather: torch's reduction across rows of a row-major array is
        # several times slower, and its large allocations fault in page by page
        a = X.numpy()
        live = torch.from_numpy(np.any(a != 0, axis=0))  # NaN is not zero: it reaches the QR
        k = int(live.sum())
        Xl = X if k == c else torch.from_numpy(a[:, live.numpy()])
    else:
        live = (X != 0).any(0)
        k = int(live.sum())
        Xl = X if k == c else X[:, live]
    if k == c:
        return torch.linalg.qr(X, mode="r").R
    R = X.new_zeros(min(m, c), c)
    if k:
        Rl = torch.linalg.qr(Xl, mode="r").R  # (min(m, k), k)
        R[:len(Rl), live] = Rl
    return R


@dataclass(frozen=True, eq=False)
class _GroupedRows:
    """Each row group's ``[A_g | b_g]`` compressed once to its triangular factor
    (``[A_g | b_g] = Q_g R_g``): a weighted least-squares pass with one weight per group is
    then the QR of the small stack ``[w_g R_g]`` (at most ``G (p + 1)`` rows) instead of
    the ``M`` rows, with the same solution, singular values, covariance and group sums of
    the hat matrix (``blockdiag(Q_g)`` has orthonormal columns). Cost: one ``O(M p^2)``
    compression, then ``O(G p^3)`` a pass."""

    R: tuple[torch.Tensor, ...]  # per group (k_g, p + 1)
    group: torch.Tensor

    @classmethod
    def of(cls, A: torch.Tensor, b: torch.Tensor, group: torch.Tensor, n_groups: int
           ) -> _GroupedRows:
        Ab = torch.cat((A, b[:, None]), 1)
        Rs = tuple(row_factor(Ab[group == g]) for g in range(n_groups))
        return cls(R=Rs, group=group)

    def factor(self, w: torch.Tensor) -> _GroupedFactor:
        """The factor of the rows weighted by ``w`` (n_groups,) sqrt weights."""
        stack = torch.cat([wg * Rg for wg, Rg in zip(w, self.R, strict=True)])
        A, c = stack[:, :-1], stack[:, -1]
        d = torch.linalg.vector_norm(A, dim=0)
        d = torch.where(d > 0, d, torch.ones_like(d))
        Q, R = torch.linalg.qr(A / d)
        U, S, Vh = torch.linalg.svd(R)
        return _GroupedFactor(d=d, Q=Q, U=U, S=S, Vh=Vh, c=c,
                              group=self.group, blocks=tuple(len(Rg) for Rg in self.R))


def _group_sum(x: torch.Tensor, group: torch.Tensor, n: int) -> torch.Tensor:
    return torch.zeros(n, dtype=x.dtype).index_add_(0, group, x)


def _factor_cond_raw(A: torch.Tensor) -> float:
    R = torch.linalg.qr(A, mode="r")[1]
    s = torch.linalg.svdvals(R)
    return math.inf if float(s[-1]) == 0.0 else float(s[0] / s[-1])
