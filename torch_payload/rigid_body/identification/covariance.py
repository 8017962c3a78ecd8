"""The covariance for residuals correlated from sample to sample (Newey–West).

Correlated residuals. The covariance of weighted least squares,
:math:`\\hat s^2 (Y^T W Y)^{-1}` (:mod:`~torch_payload.rigid_body.identification.ols`),
assumes residuals independent from sample to sample. After a low-pass filter (the
identification's preprocessing filters regressor and measurements alike) they are not:
white sensor noise filtered to a cut-off :math:`f_c` at rate :math:`f_s` keeps only about
:math:`2 f_c / f_s` of its variance but none of its information is added, so the plain
formula understates the std by about :math:`\\sqrt{f_s / (2 f_c)}` (2.5x at 10 Hz and
125 Hz). With ``correlation_lags=L`` the covariance is the heteroskedasticity- and
autocorrelation-consistent sandwich of Newey & West (Econometrica 55(3), 1987): per-sample
scores :math:`g_n = \\sum_{i \\in n} w_i Y_i r_i`, Bartlett-weighted cross products up to
lag L within each recording, :math:`\\mathrm{cov} = B\\,[\\sum_{|l| \\le L} (1 - |l|/(L+1))
\\sum_n g_n g_{n+l}^T]\\,B` with :math:`B = (Y^T W Y)^{-1}`. L should cover the filter's
impulse response (:func:`torch_payload.usecases.identify.identify_payload` uses
``ceil(2 rate / cut-off)``).
"""

from __future__ import annotations

import numpy as np
import torch

from torch_payload.rigid_body.identification._linalg import _Factor
from torch_payload.rigid_body.identification._problem import _Problem

__all__ = [
    "_correlated_cov",
    "_lagged_meat",
]


def _lagged_meat(g: torch.Tensor, problem: _Problem) -> torch.Tensor:
    """``sum_l (1 - |l|/(L+1)) sum_n g_n g_{n+l}^T`` over lags ``|l| <= L`` (Bartlett,
    Newey–West), within each recording; ``g``: (n_clusters, p) per-sample scores."""
    # sum_l w_l (G_{:-l}^T G_{l:} + its transpose) = G^T H, H = K G with K the banded
    # Toeplitz matrix of the weights: one product in place of one n x p x p product per lag
    L = problem.lags
    H = g.clone()
    start = 0
    for rec in problem.recordings:
        n = rec.n_samples
        if L > 0 and n > 1:
            H[start:start + n] = _bartlett_smooth(g[start:start + n], L)
        start += n
    meat = g.T @ H
    return 0.5 * (meat + meat.T)


def _bartlett_smooth(g: torch.Tensor, L: int) -> torch.Tensor:
    """``h_n = sum_{|l| <= L} (1 - |l|/(L+1)) g_{n+l}`` along dim 0, ``g`` zero outside its
    rows. The Bartlett weights ``(L + 1 - |l|)`` are a box of ``L + 1`` samples convolved
    with itself, and a box sum is a difference of running sums: two running sums, whatever
    ``L``, in place of ``2 L`` shifted additions. (The scores sum to about zero, the normal
    equations' condition, so the running sums stay small and the differences lose ~1e-14.)"""
    n, p = g.shape
    w = L + 1
    zero = g.new_zeros(1, p)
    padded = torch.cat((g.new_zeros(L, p), g, g.new_zeros(L, p)))
    c = torch.cat((zero, padded.cumsum(0)))  # c[k] = sum of the first k padded rows
    box = c[w:] - c[:-w]  # box[m] = sum of padded rows m .. m + L  (n + L rows)
    c2 = torch.cat((zero, box.cumsum(0)))
    return (c2[w:w + n] - c2[:n]) / w


def _cluster_sums(A: torch.Tensor, v: torch.Tensor, problem: _Problem) -> torch.Tensor:
    """The per-sample scores ``g_n = sum_{i in n} v_i A_i`` (n_clusters, p). Where every
    sample has the same k consecutive rows (the layout the problems are built with), one
    batched product without an (M, p) temporary; else a scatter-add."""
    M, p = A.shape
    nc = problem.n_clusters
    k = M // nc if nc else 0
    if nc and M == nc * k and torch.equal(problem.cluster,
                                          torch.arange(M, device=A.device) // k):
        if A.device.type == "cpu" and not (A.requires_grad or v.requires_grad):
            # numpy's einsum is one loop here; torch's goes through a batched product of
            # tiny matrices, 5x slower
            return torch.from_numpy(np.einsum("ckp,ck->cp", A.numpy().reshape(nc, k, p),
                                              v.numpy().reshape(nc, k)))
        return torch.einsum("ckp,ck->cp", A.reshape(nc, k, p), v.reshape(nc, k))
    return torch.zeros(nc, p, dtype=A.dtype).index_add_(0, problem.cluster, A * v[:, None])


def _correlated_cov(problem: _Problem, x: torch.Tensor, f: _Factor,
                    sw: torch.Tensor) -> torch.Tensor:
    """Newey–West sandwich ``B meat B`` of the weighted least-squares estimating equations
    at ``x`` (``B = (A^T W A)^{-1}``), for residuals correlated over ``problem.lags``."""
    A, b = problem.A, problem.b
    v = (A @ x - b) * sw * sw  # each row's weighted residual times its sqrt weight
    g = _cluster_sums(A, v, problem)
    nc, p = problem.n_clusters, problem.p
    B = f.inv_normal()
    meat = _lagged_meat(g, problem)
    # degrees of freedom: correlated samples count as fewer independent ones, by the ratio of
    # the lagged to the lag-0 score variance (n / n_eff); the usual n / (n - p) correction
    # then uses n_eff
    # in column-scaled units, so that the ratio does not depend on the unknowns' units
    dd = f.d[:, None] * f.d[None, :]
    ratio = float(torch.trace(meat / dd) / torch.trace((g.T @ g) / dd).clamp_min(1e-300))
    n_eff = nc / max(ratio, 1.0)
    cov = B @ meat @ B * (n_eff / max(n_eff - p, 1.0))
    return 0.5 * (cov + cov.T)
