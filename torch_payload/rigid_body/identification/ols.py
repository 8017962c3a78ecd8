"""Weighted least squares (:func:`_wls`), the first pass of every solver.

Noise model and weights. Each output row type j (force x ... torque z, or joint 1..6) has
its own noise variance :math:`\\sigma_j^2` (forces and torques differ in unit and noise).
Unless ``weights`` are given, a first ordinary least-squares pass estimates them from its
residuals with a leverage correction, and a second pass solves the weighted problem (the
estimate and the re-weighted solve are repeated until the variances change by less than
1 %, usually once or twice more: the unweighted pass overstates the quiet rows' variance):

.. math::

    \\hat\\sigma_j^2 = \\frac{\\sum_{i \\in j} r_i^2}{\\sum_{i \\in j} (1 - h_{ii})}, \\qquad
    \\hat x = \\arg\\min_x \\sum_i \\frac{(Y_i x - y_i)^2}{\\hat\\sigma_{j(i)}^2}

(:math:`h_{ii}` the diagonal of the hat matrix, so that :math:`\\sum_j` of the denominators
is the M - p residual degrees of freedom). The covariance is
:math:`\\hat s^2 (Y^T W Y)^{-1}` with the weighted reduced chi-square :math:`\\hat s^2`
(close to 1 when the weights were estimated; it rescales user weights that are only
relative).
"""

from __future__ import annotations

import math

import torch

from torch_payload.rigid_body.identification._knobs import (
    REWEIGHT_MAX_PASSES,
    REWEIGHT_RTOL,
    WEIGHT_RATIO_MAX,
)
from torch_payload.rigid_body.identification._linalg import (
    _Factor,
    _factor,
    _factor_cond_raw,
    _GroupedRows,
)
from torch_payload.rigid_body.identification._problem import IdentificationError, _Problem
from torch_payload.rigid_body.identification._solution import _noise_var, _Solution
from torch_payload.rigid_body.identification.diagnostics import _rank_error

__all__ = [
    "_weights_from",
    "_wls",
]


#: Rows per row type and unknown above which the weighted passes run on each type's rows
#: compressed to its triangular factor (:class:`~torch_payload.rigid_body.identification.
#: _linalg._GroupedRows`): the same solution, to rounding; below it the plain QR is as cheap.
GROUPED_MIN_RATIO = 4


def _weights_from(var: torch.Tensor) -> torch.Tensor:
    top = float(var.max())
    if not top > 0:
        return torch.ones_like(var)
    return 1.0 / var.clamp_min(top / WEIGHT_RATIO_MAX)


def _wls(problem: _Problem, name: str) -> tuple[_Solution, _Factor, torch.Tensor]:
    """Weighted least squares with per-row-type variances re-estimated from the residuals
    (unless the user gave weights); returns the solution, its factor and the sqrt weights."""
    A, b = problem.A, problem.b
    M, p = problem.m, problem.p
    if M < p:
        raise IdentificationError(
            f"{name}: expected at least as many rows as unknowns ({p}), got {M} rows "
            f"({problem.recordings[0].n_samples} samples); record a longer motion")
    sw0 = problem.user_sqrtw if problem.user_sqrtw is not None else torch.ones(M, dtype=A.dtype)
    # with one weight per row type, each type's rows are compressed once (many rows, few
    # types: the passes then factorise a few hundred rows, not M)
    if problem.row_factors is not None:  # compressed by the caller already
        grouped: _GroupedRows | None = _GroupedRows(R=problem.row_factors, group=problem.group)
    else:
        grouped = (_GroupedRows.of(A, b, problem.group, problem.n_groups)
                   if problem.user_sqrtw is None and M > GROUPED_MIN_RATIO * problem.n_groups * p
                   else None)

    def weighted(sw_group: torch.Tensor | None, sw_rows: torch.Tensor
                 ) -> tuple[_Factor, torch.Tensor]:
        if grouped is not None and sw_group is not None:
            fg = grouped.factor(sw_group)
            if fg.rank < p:
                raise _rank_error(problem, fg, name)
            return fg, fg.solve_own()
        fr = _factor(A * sw_rows[:, None])
        if fr.rank < p:
            raise _rank_error(problem, fr, name)
        return fr, fr.solve(b * sw_rows)

    ones = torch.ones(problem.n_groups, dtype=A.dtype)
    f0, x0 = weighted(ones if problem.user_sqrtw is None else None, sw0)
    r0 = A @ x0 - b
    sw, f, x, r = sw0, f0, x0, r0
    if problem.user_sqrtw is None:
        # The unweighted pass lets the noisy rows (forces) spoil the parameters shared with
        # the quiet ones (torques), which inflates the quiet rows' residuals; re-estimating
        # the variances from the weighted residuals fixes that in one or two more passes.
        var = _noise_var(r0, f0.leverage(), problem)
        for _ in range(REWEIGHT_MAX_PASSES):
            sw_g = _weights_from(var).sqrt()
            sw = sw_g[problem.group]
            f, x = weighted(sw_g, sw)
            r = A @ x - b
            new = _noise_var(r, f.leverage(), problem)
            done = bool(((new - var).abs() <= REWEIGHT_RTOL * var.clamp_min(1e-300)).all())
            var = new
            if done:
                break
    dof = M - p
    s2 = float(((r * sw) ** 2).sum()) / dof if dof > 0 else math.nan
    cov = f.inv_normal() * s2
    if problem.user_sqrtw is None:
        # pass 1 factorised the unweighted A = Q (U S Vh) D: its singular values are those of
        # the small S Vh D, no second QR needed
        sv = torch.linalg.svdvals((f0.S[:, None] * f0.Vh) * f0.d[None, :])
        cond_raw = math.inf if float(sv[-1]) == 0.0 else float(sv[0] / sv[-1])
    else:
        cond_raw = _factor_cond_raw(A)
    sol = _Solution(x=x, cov=cov, r=r, noise_var=_noise_var(r, f.leverage(), problem),
                    cond=f.cond, cond_raw=cond_raw, rank=f.rank, method="ols", warnings=[])
    if dof < p:
        sol.warnings.append(
            f"only {dof} rows beyond the {p} unknowns: the noise estimate, the weights and "
            "the reported std are unreliable; record more samples")
    return sol, f, sw
