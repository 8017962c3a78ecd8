r"""A multi-output sparse variational GP (SVGP) in GPyTorch, in standardized units.

One latent GP per output ("independent multitask"), each with its own inducing points
:math:`Z_t`, an RBF kernel with one length-scale per input (ARD), a constant mean and a
Gaussian likelihood with one noise variance per output:

.. math::

    f_t \sim \mathcal{GP}\big(c_t,\ s_t \exp(-\tfrac12 \lVert (x - x') / \ell_t \rVert^2)\big),
    \qquad y_t = f_t(x) + \varepsilon_t, \quad \varepsilon_t \sim \mathcal N(0, \sigma_t^2)

with :math:`q(u_t) = \mathcal N(L_t m_t, L_t S_t L_t^T)` over :math:`u_t = f_t(Z_t)` in
whitened form (:math:`L_t L_t^T = K_{Z_t Z_t}`), trained on the ELBO (Hensman et al. 2015).
This is the study's sparse GP (its eq. (16)-(18)) with learned inducing points.

Three ways to train it: Adam on everything (:meth:`MultitaskSVGP.fit_minibatch` or
Lightning's loop), natural gradients on q(u) with Adam on the rest (``natural_gradient``),
or q(u) and the noise in closed form for the current kernel
(:meth:`MultitaskSVGP.conjugate_statistics` summed over the rows, then
:meth:`MultitaskSVGP.conjugate_update`), the kernel having been learnt by a small model
(:meth:`MultitaskSVGP.copy_hyperparameters_`). The last is what makes the study's largest
model (2,100 inducing points, 70,000 rows) train in minutes on a CPU: a gradient step at
M = 2,100 costs O(T M^3) for the Cholesky factor of K_ZZ and its backward pass (13-25 s
measured on one core), the closed form one pass of O(T M^2 N) matrix products and one
eigendecomposition per output.

Why independent outputs and not a linear model of coregionalisation (LMC): the six efforts
(or the six F/T values) are different physical quantities that depend on the inputs in
different ways (a wrist effort hardly depends on the shoulder's acceleration); separate
length-scales per output let ARD find that, where LMC's shared latents would average it
out. Independent outputs also keep the live predictor a plain per-output dot product
(:meth:`MultitaskSVGP.precompute`), and there is nothing to gain from LMC's cross-output
covariance here, because no consumer of the predictions uses it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import gpytorch
import numpy as np
import torch
from gpytorch.constraints import GreaterThan
from gpytorch.distributions import MultitaskMultivariateNormal, MultivariateNormal
from gpytorch.kernels import RBFKernel, ScaleKernel
from gpytorch.likelihoods import MultitaskGaussianLikelihood
from gpytorch.means import ConstantMean
from gpytorch.variational import (
    CholeskyVariationalDistribution,
    IndependentMultitaskVariationalStrategy,
    NaturalVariationalDistribution,
    VariationalStrategy,
)
from linear_operator.utils.cholesky import psd_safe_cholesky

from torch_payload._validation import check_shape
from torch_payload.models._settings import (
    CONJUGATE_NOISE_ITERATIONS,
    CONJUGATE_NOISE_RTOL,
    DEFAULT_NOISE_FLOOR,
    KMEANS_BATCH_SIZE,
    KMEANS_MAX_ROWS,
    PREDICT_CHUNK_ROWS,
)

if TYPE_CHECKING:
    from torch_payload.models.fast import FastSVGP

__all__ = ["FAST_CHOLESKY_MAX_COND", "ConjugateStatistics", "MultitaskSVGP", "adam",
           "kmeans_inducing_points"]

#: :meth:`MultitaskSVGP.elbo` factors a float32 model's K_ZZ in float32 only while the
#: factor's pivots span less than this condition number's square root (float32's 6e-8
#: rounding then stays below ~1e-3 in the solve); trained models measured 60-600.
FAST_CHOLESKY_MAX_COND: float = 1e4


def adam(params: Iterable[torch.nn.Parameter], *, lr: float) -> torch.optim.Adam:
    """The Adam that trains these models (:meth:`MultitaskSVGP.fit_minibatch`,
    :class:`~torch_payload.lightning.GPModule`, the benchmarks): PyTorch's fused
    implementation, one kernel over all parameters per step instead of a dozen elementwise
    passes each; the same update to rounding. Measured at 210 inducing points, 6 outputs,
    batches of 256, one thread: 24.5 ms a training step against 26-28 ms (three pairs)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


#: :func:`_tril_inverse` inverts blocks up to this size by one triangular solve.
_TRIL_INVERSE_BLOCK: int = 64


def _tril_inverse(chol: torch.Tensor) -> torch.Tensor:
    r""":math:`L^{-1}` of a batch of lower triangular ``chol: (..., M, M)``, by halves:
    :math:`\begin{pmatrix} A & 0 \\ C & D \end{pmatrix}^{-1} = \begin{pmatrix} A^{-1} & 0
    \\ -D^{-1} C A^{-1} & D^{-1} \end{pmatrix}`, recursively, blocks of at most
    :data:`_TRIL_INVERSE_BLOCK` by a triangular solve of an identity. A solve of the whole
    identity costs about M^3 / 2 multiply-adds (the solver does not know its right-hand
    side is triangular); the halves about M^3 / 3, in matrix products, which run faster
    than the solver. Measured (one thread,
    6 x 210 x 210, float32): 1.7 ms against 3.3 ms, the same rounding error (1.7e-7
    against 1.5e-7 of the largest entry, against float64)."""
    n = chol.shape[-1]
    if n <= _TRIL_INVERSE_BLOCK:
        eye = torch.eye(n, dtype=chol.dtype, device=chol.device).expand_as(chol)
        return torch.linalg.solve_triangular(chol, eye, upper=False)
    h = n // 2
    a_inv = _tril_inverse(chol[..., :h, :h])
    d_inv = _tril_inverse(chol[..., h:, h:])
    out = chol.new_zeros(chol.shape)
    out[..., :h, :h] = a_inv
    out[..., h:, h:] = d_inv
    out[..., h:, :h] = -(d_inv @ (chol[..., h:, :h] @ a_inv))
    return out


_LOG2E: float = 1.0 / math.log(2.0)


class _RBF(torch.autograd.Function):
    r""":math:`K_{ij} = s \exp(-\tfrac12 \lVert a_i - b_j \rVert^2)` of ``a: (T, P, D)``,
    ``b: (T, Q, D)`` (already divided by the length-scales) and ``scale: (T,)``, ``(T, P, Q)``,
    in place in one buffer, with the gradients written out: with :math:`H = \bar K \odot K`,
    :math:`\bar a_i = \sum_j H_{ij} (b_j - a_i)`, :math:`\bar b_j = \sum_i H_{ij} (a_i -
    b_j)`, :math:`\bar s = \sum H / s`. Autograd through the same expression keeps and
    revisits six ``(T, P, Q)`` intermediates (the direct ELBO's largest tensors, with the
    batch as Q). Checked against autograd (tests)."""

    @staticmethod
    def forward(ctx: Any, a: torch.Tensor, b: torch.Tensor, scale: torch.Tensor
                ) -> torch.Tensor:
        # K = 2^(log2 s - d2 log2(e) / 2), the constants folded into the product's terms
        # (exp2 of float32 runs at twice exp's speed here); d2 >= 0 as a clamp at log2 s
        log2_s = scale.log2()[:, None, None]
        half = 0.5 * _LOG2E
        k = ((a * a).sum(-1, keepdim=True).mul(-half).add_(log2_s)
             + (b * b).sum(-1).unsqueeze(-2).mul(-half))
        k.baddbmm_(a, b.transpose(-1, -2), alpha=_LOG2E)
        torch.minimum(k, log2_s, out=k).exp2_()
        ctx.save_for_backward(a, b, scale, k)
        return k

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor
                 ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        a, b, scale, k = ctx.saved_tensors
        h = grad * k
        grad_a = grad_b = grad_s = None
        if ctx.needs_input_grad[0]:
            grad_a = torch.baddbmm(-h.sum(-1, keepdim=True) * a, h, b)
        if ctx.needs_input_grad[1]:
            grad_b = torch.baddbmm(-h.sum(-2).unsqueeze(-1) * b, h.transpose(-1, -2), a)
        if ctx.needs_input_grad[2]:
            grad_s = h.sum((-1, -2)) / scale
        return grad_a, grad_b, grad_s


class _Predictive(torch.autograd.Function):
    r"""The whitened predictive terms of ``a: (T, M, B)`` (:math:`A = L^{-1} K_{ZX}`),
    ``m: (T, M)`` and ``s_half: (T, M, M)``: the mean's :math:`A^T m` and the variance's
    :math:`\lVert S^{1/2 T} A \rVert^2 - \lVert A \rVert^2` per column, both ``(T, B)``,
    with the gradients written out (:math:`V = S^{1/2 T} A`, :math:`\bar V = 2 V \bar v`,
    :math:`\bar A = m \bar\mu^T - 2 A \bar v + S^{1/2} \bar V`, :math:`\bar S^{1/2} = A
    \bar V^T`, :math:`\bar m = A \bar\mu`): two ``(T, M, B)`` passes of the backward
    where autograd's elementwise expression takes eight. Checked against autograd (tests)."""

    @staticmethod
    def forward(ctx: Any, a: torch.Tensor, m: torch.Tensor, s_half: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        v = s_half.transpose(-1, -2) @ a
        mean = (m.unsqueeze(-2) @ a).squeeze(-2)
        # (not linalg.vector_norm: eight times slower here, one thread)
        var = (v * v).sum(-2) - (a * a).sum(-2)
        ctx.save_for_backward(a, m, s_half, v)
        return mean, var

    @staticmethod
    def backward(ctx: Any, grad_mean: torch.Tensor, grad_var: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        # (an output that the loss does not use gets zeros: autograd materialises them)
        a, m, s_half, v = ctx.saved_tensors
        gv = grad_var.unsqueeze(-2)
        grad_v = (v * gv).mul_(2.0)
        outer = m.unsqueeze(-1) * grad_mean.unsqueeze(-2)
        grad_a = torch.baddbmm(outer.addcmul_(a, gv, value=-2.0), s_half, grad_v)
        grad_m = (a @ grad_mean.unsqueeze(-1)).squeeze(-1)
        grad_s = a @ grad_v.transpose(-1, -2)
        return grad_a, grad_m, grad_s


class _Whiten(torch.autograd.Function):
    r""":math:`A = L^{-1} K_{ZX}`, ``(T, M, B)``, of ``kzz: (T, M, M)``, ``kzx: (T, M, B)`` and the
    factor ``chol`` (:math:`L L^T = K_{ZZ}`, computed by the caller, its dtype the one the
    product is formed in), with both gradients (to ``kzz`` and ``kzx``) by matrix products
    with the explicit :math:`L^{-1}` (:func:`_tril_inverse`) and no triangular solve, where
    autograd through ``cholesky`` and ``solve_triangular`` takes three batched triangular
    solves, which run at about a third of a matrix product's speed on a CPU. The gradients:
    :math:`\bar K_{ZX} = L^{-T} \bar A`; and since :math:`dL = L\,\Phi(L^{-1} dK_{ZZ}
    L^{-T})` (Murray 2016; :math:`\Phi` takes the lower triangle and halves the diagonal, a
    self-adjoint map) and :math:`dA = -L^{-1} dL\, A`, :math:`\bar K_{ZZ} = -L^{-T}
    \Phi(\bar A A^T) L^{-1}`, symmetrised: two M^3 products and one M^2 B (two M^2 B in all,
    with :math:`\bar K_{ZX}`'s), none of them with L itself. Checked against autograd
    through ``cholesky`` and ``solve_triangular`` (tests). Faster than that autograd at
    every size measured (one thread, T = 6 outputs, forward and backward of A with the
    factor, 2026-12-18): M = 210 / B = 256 13 ms against 21, 256 / 256 24 against 40, 500 /
    256 109 against 118, 500 / 1024 189 against 265, 1000 / 256 559 against 653, 1000 / 1024
    900 against 1,001, 2100 / 1024 7.1 s against 7.4 s; so the direct ELBO always whitens by
    it."""

    @staticmethod
    def forward(ctx: Any, kzz: torch.Tensor, kzx: torch.Tensor, chol: torch.Tensor
                ) -> torch.Tensor:
        chol = chol.detach()
        inv = _tril_inverse(chol)
        a = inv @ kzx.to(chol.dtype)
        ctx.save_for_backward(inv, a)
        ctx.dtypes = (kzz.dtype, kzx.dtype)
        return a.to(kzx.dtype)

    @staticmethod
    def backward(ctx: Any, grad_a: torch.Tensor
                 ) -> tuple[torch.Tensor | None, torch.Tensor, None]:
        inv, a = ctx.saved_tensors
        inv_t = inv.transpose(-1, -2)
        grad_a = grad_a.to(inv.dtype)
        grad_kzx = inv_t @ grad_a
        grad_kzz = None
        if ctx.needs_input_grad[0]:
            phi = (grad_a @ a.transpose(-1, -2)).tril_()
            phi.diagonal(dim1=-2, dim2=-1).mul_(0.5)
            g = inv_t @ (phi + phi.transpose(-1, -2)) @ inv
            grad_kzz = (-0.5 * g).to(ctx.dtypes[0])
        return grad_kzz, grad_kzx.to(ctx.dtypes[1]), None


def kmeans_inducing_points(
    x: torch.Tensor,
    num_inducing: int,
    *,
    seed: int = 0,
    max_rows: int = KMEANS_MAX_ROWS,
) -> torch.Tensor:
    """Inducing-point locations from k-means (scikit-learn ``MiniBatchKMeans``) on ``x``.

    Args:
        x: ``(N, D)`` training inputs (standardized), N >= ``num_inducing``.
        num_inducing: number of centres M.
        seed: seeds the row subset and k-means, so the result is reproducible.
        max_rows: k-means runs on a random subset of at most this many rows.

    Returns:
        ``(M, D)`` centres, in ``x``'s dtype.
    """
    from sklearn.cluster import MiniBatchKMeans

    if x.dim() != 2:
        raise ValueError(f"x: expected (N, D), got {tuple(x.shape)}")
    n = x.shape[0]
    if num_inducing < 1:
        raise ValueError(f"num_inducing: expected >= 1, got {num_inducing}")
    if n < num_inducing:
        raise ValueError(
            f"num_inducing: {num_inducing} inducing points need at least as many training"
            f" rows, got {n}; lower num_inducing or give more data (subsample)"
        )
    rng = np.random.default_rng(seed)
    data = x.detach().to(torch.float64).cpu().numpy()
    if n > max_rows:
        data = data[rng.choice(n, size=max_rows, replace=False)]
    km = MiniBatchKMeans(
        n_clusters=num_inducing,
        batch_size=max(KMEANS_BATCH_SIZE, 3 * num_inducing),
        random_state=seed,
        n_init=1,
    )
    km.fit(data)
    return torch.as_tensor(km.cluster_centers_, dtype=x.dtype)


class ConjugateStatistics:
    r"""Sums over training rows that fix the optimal :math:`q(u)` of a Gaussian likelihood.

    Per output t (float64, standardized units, :math:`r = y - c_t` the target less the
    constant mean):

    .. math::

        C_t = \sum_n k_{Z_t}(x_n) k_{Z_t}(x_n)^T, \quad
        g_t = \sum_n k_{Z_t}(x_n)\, r_{nt}, \quad
        h_t = \sum_n r_{nt}^2

    Attributes:
        kk: ``(T, M, M)`` :math:`C`; ky: ``(T, M)`` :math:`g`; yy: ``(T,)`` :math:`h`;
        rows: rows summed.
    """

    def __init__(self, kk: torch.Tensor, ky: torch.Tensor, yy: torch.Tensor, rows: int) -> None:
        self.kk, self.ky, self.yy, self.rows = kk, ky, yy, int(rows)

    def add_(self, other: ConjugateStatistics) -> ConjugateStatistics:
        """Add ``other``'s sums in place (another batch of rows); returns ``self``."""
        self.kk += other.kk
        self.ky += other.ky
        self.yy += other.yy
        self.rows += other.rows
        return self


class MultitaskSVGP(gpytorch.models.ApproximateGP):
    r"""Independent multi-output SVGP with ARD-RBF kernels and its likelihood.

    Args:
        num_inducing: inducing points per output, M.
        input_dim: input size D.
        num_tasks: number of outputs T.
        inducing_points: ``(M, D)`` (shared start for every output) or ``(T, M, D)``;
            default a standard normal draw, to be replaced by :meth:`init_inducing_points`
            (k-means) or by a ``state_dict``. Shapes come from the three sizes alone, so a
            checkpoint re-creates the model from them.
        learn_inducing: learn the inducing locations (default) or keep them fixed.
        white_noise: learn the per-output noise variance :math:`\sigma_t^2` (the study's
            white-noise kernel, eq. (18): with a Gaussian likelihood a white kernel and the
            likelihood noise are one and the same term of :math:`p(y)`), or hold it at
            ``noise_floor`` (noise-free simulation).
        noise_floor: lower bound of :math:`\sigma_t^2`, standardized units.
        natural_gradient: use a ``NaturalVariationalDistribution`` (train its parameters
            with ``gpytorch.optim.NGD``) instead of the Cholesky one (Adam).
        lengthscale_init: starting length-scale for every input; default
            :math:`\sqrt{D}`, so that two standardized inputs at the typical distance
            :math:`\sqrt{2D}` start correlated (:math:`e^{-1}`) rather than independent.

    Attributes:
        likelihood: the ``MultitaskGaussianLikelihood`` (a submodule, so that it is saved
            with the model; DESIGN.md).

    Calling the model on ``x: (N, D)`` gives the ``MultitaskMultivariateNormal`` of
    :math:`f` with event shape ``(N, T)``.
    """

    def __init__(
        self,
        num_inducing: int,
        input_dim: int,
        num_tasks: int,
        *,
        inducing_points: torch.Tensor | None = None,
        learn_inducing: bool = True,
        white_noise: bool = True,
        noise_floor: float = DEFAULT_NOISE_FLOOR,
        natural_gradient: bool = False,
        lengthscale_init: float | None = None,
    ) -> None:
        for name, value in (("num_inducing", num_inducing), ("input_dim", input_dim),
                            ("num_tasks", num_tasks)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an int >= 1, got {value!r}")
        if not noise_floor > 0:
            raise ValueError(f"noise_floor: expected > 0, got {noise_floor}")
        batch = torch.Size([num_tasks])
        if inducing_points is None:
            z = torch.randn(num_tasks, num_inducing, input_dim)
        else:
            z = torch.as_tensor(inducing_points)
            if z.dim() == 2:
                z = z.expand(num_tasks, *z.shape)
            if tuple(z.shape) != (num_tasks, num_inducing, input_dim):
                raise ValueError(
                    f"inducing_points: expected ({num_inducing}, {input_dim}) or ({num_tasks},"
                    f" {num_inducing}, {input_dim}), got {tuple(z.shape)}"
                )
            z = z.clone()
        variational_distribution = (
            NaturalVariationalDistribution if natural_gradient else CholeskyVariationalDistribution
        )(num_inducing, batch_shape=batch)
        strategy = IndependentMultitaskVariationalStrategy(
            VariationalStrategy(self, z, variational_distribution,
                                learn_inducing_locations=learn_inducing),
            num_tasks=num_tasks,
        )
        super().__init__(strategy)
        self.num_inducing = num_inducing
        self.input_dim = input_dim
        self.num_tasks = num_tasks
        self.white_noise = white_noise
        self.natural_gradient = natural_gradient
        self.mean_module = ConstantMean(batch_shape=batch)
        self.covar_module = ScaleKernel(
            RBFKernel(ard_num_dims=input_dim, batch_shape=batch), batch_shape=batch
        )
        ell = math.sqrt(input_dim) if lengthscale_init is None else float(lengthscale_init)
        self.covar_module.base_kernel.lengthscale = torch.full((num_tasks, 1, input_dim), ell)
        self.covar_module.outputscale = torch.ones(num_tasks)
        # A frozen noise needs a value strictly inside the constraint: bound at half the floor.
        lower = noise_floor if white_noise else 0.5 * noise_floor
        self.likelihood = MultitaskGaussianLikelihood(
            num_tasks=num_tasks, has_global_noise=False, has_task_noise=True,
            noise_constraint=GreaterThan(lower),
        )
        # Start the noise at 1 % of each (unit) target variance, or at the floor when frozen.
        self.likelihood.task_noises = torch.full(
            (num_tasks,), max(1e-2, 2 * noise_floor) if white_noise else noise_floor
        )
        if not white_noise:
            self.likelihood.raw_task_noises.requires_grad_(False)

    # ------------------------------------------------------------------ GPyTorch model

    def forward(self, x: torch.Tensor) -> MultivariateNormal:
        """Prior of the T latent GPs at ``x: (T, N, D)``: batch shape ``(T,)``."""
        return MultivariateNormal(self.mean_module(x), self.covar_module(x))

    @property
    def base_strategy(self) -> VariationalStrategy:
        """The batched (one batch entry per output) ``VariationalStrategy``."""
        strategy: VariationalStrategy = self.variational_strategy.base_variational_strategy
        return strategy

    @property
    def inducing_points(self) -> torch.Tensor:
        """``(T, M, D)`` inducing locations, standardized input units."""
        z: torch.Tensor = self.base_strategy.inducing_points
        return z

    @torch.no_grad()
    def init_inducing_points(self, x: torch.Tensor, *, seed: int = 0) -> None:
        """Place every output's inducing points at the k-means centres of ``x: (N, D)``."""
        check_shape("x", x, (self.input_dim,))
        z = kmeans_inducing_points(x, self.num_inducing, seed=seed)
        self.inducing_points.copy_(z.to(self.inducing_points).expand_as(self.inducing_points))
        # GPyTorch caches the Cholesky factor of K_ZZ in eval mode; train() drops it.
        was_training = self.training
        self.train()
        self.train(was_training)

    def variational_parameters(self) -> list[torch.nn.Parameter]:
        """Parameters of q(u) (for NGD); everything else is in :meth:`hyperparameters`."""
        return list(self.base_strategy._variational_distribution.parameters())

    def hyperparameters(self) -> list[torch.nn.Parameter]:
        """Kernel, mean, likelihood and inducing-location parameters (those Adam trains
        when the variational ones are trained by NGD)."""
        var = {id(p) for p in self.variational_parameters()}
        return [p for p in self.parameters() if id(p) not in var]

    @torch.no_grad()
    def copy_hyperparameters_(self, other: MultitaskSVGP) -> None:
        """Take ``other``'s kernel (length-scales, outputscale), constant mean and noise.

        ``other`` may have another number of inducing points (a smaller model that learnt
        the hyperparameters cheaply); inputs and outputs must match. The inducing points
        and q(u) are left as they are (solve q(u) afterwards: :meth:`conjugate_update`).
        """
        if (other.input_dim, other.num_tasks) != (self.input_dim, self.num_tasks):
            raise ValueError(
                f"other: expected a model of {self.input_dim} inputs and {self.num_tasks}"
                f" outputs, got {other.input_dim} and {other.num_tasks}"
            )
        ours, theirs = self.covar_module, other.covar_module
        ours.raw_outputscale.copy_(theirs.raw_outputscale)
        ours.base_kernel.raw_lengthscale.copy_(theirs.base_kernel.raw_lengthscale)
        self.mean_module.constant.copy_(other.mean_module.constant)
        if self.white_noise:
            self.likelihood.task_noises = other.likelihood.task_noises.clamp_min(
                float(self.likelihood.raw_task_noises_constraint.lower_bound) * (1 + 1e-6))

    @torch.no_grad()
    def conjugate_statistics(self, x: torch.Tensor, y: torch.Tensor) -> ConjugateStatistics:
        """The sums of :class:`ConjugateStatistics` over the rows of a batch.

        Args:
            x: ``(B, D)`` standardized inputs; y: ``(B, T)`` standardized targets.

        Cost O(T M^2 B) (float64 matrix products; the kernel in the model's dtype, as
        GPyTorch computes it), memory T M B kernel values.
        """
        check_shape("x", x, (self.input_dim,))
        check_shape("y", y, (self.num_tasks,))
        z = self.inducing_points.detach()
        xb = x.to(z).unsqueeze(0).expand(self.num_tasks, *x.shape)
        kzx = self.covar_module(z, xb).to_dense().detach().to(torch.float64)  # (T, M, B)
        constant = self.mean_module.constant.detach().to(torch.float64).reshape(-1, 1)
        r = y.detach().to(kzx).mT - constant  # (T, B)
        return ConjugateStatistics(kzx @ kzx.mT, (kzx @ r.unsqueeze(-1)).squeeze(-1),
                                   r.pow(2).sum(-1), x.shape[0])

    @torch.no_grad()
    def conjugate_update(
        self,
        stats: ConjugateStatistics,
        num_data: int,
        *,
        iterations: int = CONJUGATE_NOISE_ITERATIONS,
        rtol: float = CONJUGATE_NOISE_RTOL,
    ) -> float:
        r"""Set q(u) (and the noise, when learnt) to their optimum for the current kernel.

        With a Gaussian likelihood the ELBO's optimal whitened :math:`q(v) = \mathcal N(m, S)`
        for fixed kernel, inducing points and noise :math:`\sigma^2` is closed-form (the
        natural-gradient step of size 1 on the full data; Hensman et al. 2013, Titsias
        2009). With :math:`A = L^{-1} K_{ZX}` (:math:`L L^T = K_{ZZ}`),
        :math:`\Phi = A A^T = L^{-1} C L^{-T}` and :math:`b = A r = L^{-1} g`:

        .. math::

            S = (I + \Phi / \sigma^2)^{-1}, \qquad m = S b / \sigma^2 .

        In the eigenbasis :math:`\Phi = Q \Lambda Q^T` everything is diagonal, so the noise
        is then iterated to its optimum given q (EM: :math:`\sigma^2 \leftarrow \frac1N
        \sum_n E_q[(y_n - f_n)^2]`, each iteration O(M)), q following it, until the
        noise changes by less than ``rtol``.

        Args:
            stats: the sums over the training rows (or a random part of them: scaled by
                ``num_data / stats.rows``).
            num_data: training rows N.
            iterations: most noise iterations; rtol: their relative tolerance.

        Returns:
            the ELBO per data point at the solution (summed over outputs, as
            :meth:`elbo`).
        """
        if stats.rows < 1 or num_data < 1:
            raise ValueError(
                f"stats: expected sums over >= 1 rows and num_data >= 1, got {stats.rows}"
                f" and {num_data}"
            )
        f64 = torch.float64
        n = float(num_data)
        w = n / stats.rows
        kk, ky, yy = stats.kk * w, stats.ky * w, stats.yy * w
        strategy = self.base_strategy
        z = self.inducing_points.detach()
        jitter = float(strategy.jitter_val)
        kzz = self.covar_module(z).to_dense().detach()
        kzz = kzz + jitter * torch.eye(self.num_inducing, dtype=kzz.dtype, device=kzz.device)
        chol = psd_safe_cholesky(kzz.to(f64))  # as GPyTorch factors it (model dtype, jitter)
        half = torch.linalg.solve_triangular(chol, kk, upper=False)
        phi = torch.linalg.solve_triangular(chol, half.mT, upper=False)
        phi = 0.5 * (phi + phi.mT)
        b = torch.linalg.solve_triangular(chol, ky.unsqueeze(-1), upper=False).squeeze(-1)
        lam, q = torch.linalg.eigh(phi)
        lam = lam.clamp_min(0.0)
        bt2 = (q.mT @ b.unsqueeze(-1)).squeeze(-1).pow(2)
        prior_var = self.covar_module.outputscale.detach().to(f64).reshape(-1) + jitter
        tr_phi = lam.sum(-1)
        sigma2 = self.likelihood.task_noises.detach().to(f64).reshape(-1).clone()
        floor = float(self.likelihood.raw_task_noises_constraint.lower_bound) * (1 + 1e-6)

        def expected_sq(s2: torch.Tensor) -> torch.Tensor:
            d = s2.unsqueeze(-1) + lam
            fit = yy - 2 * (bt2 / d).sum(-1) + (lam * bt2 / d.pow(2)).sum(-1)
            return fit + n * prior_var - tr_phi + (lam * s2.unsqueeze(-1) / d).sum(-1)

        if self.white_noise:
            for _ in range(iterations):
                new = (expected_sq(sigma2) / n).clamp_min(floor)
                done = bool(((new - sigma2).abs() <= rtol * sigma2).all())
                sigma2 = new
                if done:
                    break
        d = sigma2.unsqueeze(-1) + lam  # (T, M)
        m = (q @ ((q.mT @ b.unsqueeze(-1)).squeeze(-1) / d).unsqueeze(-1)).squeeze(-1)
        shrink = sigma2.unsqueeze(-1) / d  # eigenvalues of S
        cov = (q * shrink.unsqueeze(-2)) @ q.mT
        cov = 0.5 * (cov + cov.mT)
        self._set_variational(m, cov, sigma2, phi, b)
        if self.white_noise:
            self.likelihood.task_noises = sigma2.to(self.likelihood.raw_task_noises)
        kl = 0.5 * (shrink.sum(-1) + (bt2 / d.pow(2)).sum(-1) - self.num_inducing
                    - shrink.log().sum(-1))
        loglik = -0.5 * n * torch.log(2 * math.pi * sigma2) - expected_sq(sigma2) / (2 * sigma2)
        return float((loglik - kl).sum() / n)

    def _set_variational(self, m: torch.Tensor, cov: torch.Tensor, sigma2: torch.Tensor,
                         phi: torch.Tensor, b: torch.Tensor) -> None:
        """Write the whitened q(v) = N(m, cov) into the variational distribution."""
        dist = self.base_strategy._variational_distribution
        if isinstance(dist, CholeskyVariationalDistribution):
            dist.variational_mean.copy_(m.to(dist.variational_mean))
            dist.chol_variational_covar.copy_(psd_safe_cholesky(cov).to(dist.variational_mean))
        elif isinstance(dist, NaturalVariationalDistribution):
            # natural parameters: S^-1 m = b / sigma^2, -S^-1 / 2 = -(I + Phi / sigma^2) / 2
            eye = torch.eye(self.num_inducing, dtype=phi.dtype, device=phi.device)
            s2 = sigma2.reshape(-1, 1)
            dist.natural_vec.copy_((b / s2).to(dist.natural_vec))
            dist.natural_mat.copy_((-0.5 * (eye + phi / s2.unsqueeze(-1))).to(dist.natural_mat))
        else:  # pragma: no cover - the constructor makes one of the two
            raise TypeError(f"conjugate_update: unsupported {type(dist).__name__}")
        self.base_strategy.variational_params_initialized.fill_(1)
        was_training = self.training  # drop GPyTorch's cached factors
        self.train()
        self.train(was_training)

    def fit_minibatch(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        *,
        steps: int,
        batch_size: int = 1024,
        lr: float = 0.05,
        ngd_lr: float = 0.1,
        seed: int = 0,
    ) -> list[float]:
        """Train on the mini-batch ELBO: NGD on q(u) (a natural-gradient model) and Adam on
        the rest, or Adam on everything. A plain loop, for a quick fit outside Lightning
        (e.g. the hyperparameters of a small model, :meth:`copy_hyperparameters_`).

        Args:
            x: ``(N, D)``, y: ``(N, T)`` standardized rows; steps: optimizer steps;
            batch_size: rows per step (reshuffled each pass); lr: Adam's step;
            ngd_lr: NGD's step; seed: the row order.

        Returns:
            the ELBO per data point of each step's batch.
        """
        check_shape("x", x, (self.input_dim,))
        check_shape("y", y, (self.num_tasks,))
        n = x.shape[0]
        batch_size = min(batch_size, n)
        if self.natural_gradient:
            opts: list[torch.optim.Optimizer] = [
                gpytorch.optim.NGD(self.variational_parameters(), num_data=n, lr=ngd_lr),
                adam(self.hyperparameters(), lr=lr)]
        else:
            opts = [adam(self.parameters(), lr=lr)]
        g = torch.Generator().manual_seed(seed)
        order, pos = torch.randperm(n, generator=g), 0
        trace: list[float] = []
        self.train()
        for _ in range(steps):
            if pos + batch_size > n:
                order, pos = torch.randperm(n, generator=g), 0
            idx = order[pos : pos + batch_size]
            pos += batch_size
            for opt in opts:
                opt.zero_grad(set_to_none=True)
            elbo = self.elbo(x[idx], y[idx], n)
            (-elbo).backward()
            for opt in opts:
                opt.step()
            trace.append(float(elbo.detach()))
        # the forward memoised q(u) before the last step (stale for a natural distribution)
        self.base_strategy._clear_cache()
        return trace

    def elbo(self, x: torch.Tensor, y: torch.Tensor, num_data: int, *,
             reference: bool = False) -> torch.Tensor:
        r"""The ELBO per data point on a mini-batch (maximise it): GPyTorch's
        ``VariationalELBO`` of this model, value and gradients.

        It is computed directly (both variational distributions: Cholesky, for Adam, and
        natural, for NGD), the same terms as GPyTorch's whitened ``VariationalStrategy`` evaluates
        (:math:`A = L^{-1} K_{ZX}` with :math:`L L^T = K_{ZZ} + jI`; mean
        :math:`c + A^T m`, variance :math:`s + j - \lVert A \rVert^2 + \lVert S^{1/2 T}
        A \rVert^2`; the Gaussian expected log likelihood; :math:`KL(q(u) \Vert N(0, I))`)
        without its lazy tensors and caches, the largest steps with their gradients written
        out (:class:`_RBF`, :class:`_Whiten`, :class:`_Predictive`): the training step at
        210 inducing points and 256 rows measured 44 ms against GPyTorch's 85 ms (one loaded
        core), and with the written-out gradients and :func:`adam` 26-29 ms against 35-38
        (three interleaved pairs, 2026-12-18). The factor
        :math:`L` is taken in float32 for a float32 model when that is accurate, i.e. the
        factorisation succeeds and its pivots span less than :data:`FAST_CHOLESKY_MAX_COND`
        squared (trained models measured 60-600), else in float64 as GPyTorch always does.
        Equal to GPyTorch's to 1e-4 relative in float32 and 1e-10 in float64 (tested,
        gradients included, natural ones too: with a natural-gradient distribution its own
        autograd function maps them). The first call (when GPyTorch initialises and whitens
        q(u)) and ``reference=True`` run GPyTorch's own.

        Args:
            x: ``(B, D)`` standardized inputs; y: ``(B, T)`` standardized targets.
            num_data: size of the whole training set (not the batch, not a DDP shard):
                the KL term is divided by it.
            reference: GPyTorch's ``VariationalELBO`` itself.
        """
        base = self.base_strategy
        if (not reference and bool(base.variational_params_initialized.item())
                and bool(base.updated_strategy.item())):
            q = base._variational_distribution()
            root = getattr(q.lazy_covariance_matrix, "root", None)
            if root is not None:  # both distributions: S = R R^T, R lower triangular
                return self._direct_elbo(x, y, num_data, q.mean, root.to_dense())
        mll = gpytorch.mlls.VariationalELBO(self.likelihood, self, num_data=num_data)
        value: torch.Tensor = mll(self(x), y)
        return value

    def _direct_elbo(self, x: torch.Tensor, y: torch.Tensor, num_data: int, m: torch.Tensor,
                     s_half: torch.Tensor) -> torch.Tensor:
        """:meth:`elbo` without GPyTorch's machinery, for q(u) = N(m, s_half s_half^T)
        (whitened; ``m: (T, M)``, ``s_half: (T, M, M)`` lower triangular, as the variational
        distribution gives them: a natural one through its own autograd function, so that
        NGD gets its natural gradient as from GPyTorch's ELBO)."""
        base = self.base_strategy
        base._clear_cache()  # GPyTorch's memo of K_ZZ's factor is stale after this step
        z = base.inducing_points  # (T, M, D)
        kernel = self.covar_module
        ell = kernel.base_kernel.lengthscale  # (T, 1, D)
        scale = kernel.outputscale  # (T,)
        jitter = gpytorch.settings.variational_cholesky_jitter.value(z.dtype)
        zs, xs = z / ell, x.to(z.dtype).unsqueeze(0) / ell
        m_ind = z.shape[-2]

        kzz = _RBF.apply(zs, zs, scale) + jitter * torch.eye(m_ind, dtype=z.dtype,
                                                              device=z.device)
        kzx = _RBF.apply(zs, xs, scale)
        chol = None
        with torch.no_grad():  # the factor's gradient is _Whiten's
            if z.dtype == torch.float32:
                chol, info = torch.linalg.cholesky_ex(kzz)
                d = chol.diagonal(dim1=-2, dim2=-1)
                if bool((info != 0).any()) or not bool(
                        (d.max(-1).values < FAST_CHOLESKY_MAX_COND ** 0.5 * d.min(-1).values)
                        .all()):
                    chol = None
            if chol is None:  # GPyTorch's own: float64, jitter raised until it factors
                chol = psd_safe_cholesky(kzz.to(torch.float64))
        a = _Whiten.apply(kzz, kzx, chol)
        am, var_delta = _Predictive.apply(a, m, s_half)  # (T, B) each
        mean = self.mean_module.constant[:, None] + am
        var = scale[:, None] + jitter + var_delta
        noise = self.likelihood.task_noises  # (T,)
        r = y.to(z.dtype).T - mean
        loglik = (-0.5 * torch.log(2 * math.pi * noise)[:, None]
                  - 0.5 * (r.square() + var) / noise[:, None]).sum() / x.shape[0]
        kl = 0.5 * (s_half.square().sum((-1, -2)) + m.square().sum(-1) - m_ind
                    - 2 * s_half.diagonal(dim1=-2, dim2=-1).abs().log().sum(-1)).sum()
        return loglik - kl / num_data

    # ------------------------------------------------------------------ prediction

    def predict(
        self,
        x: torch.Tensor,
        *,
        observation_noise: bool = True,
        chunk_rows: int = PREDICT_CHUNK_ROWS,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean and variance through GPyTorch's own eval path.

        Args:
            x: ``(*batch, D)`` standardized inputs.
            observation_noise: add the likelihood's noise (the distribution of a
                measurement) or not (the latent function).
            chunk_rows: rows per GPyTorch call (memory ~ rows x M x T).

        Returns:
            ``mean, var``: ``(*batch, T)`` each, standardized target units.

        The model is put in eval mode (and left there; GPyTorch caches the Cholesky
        factor of ``K_ZZ`` in eval mode). Cost O(N M^2 T): for many rows or one live
        sample use :meth:`precompute`.
        """
        check_shape("x", x, (self.input_dim,))
        batch = x.shape[:-1]
        flat = x.reshape(-1, self.input_dim).to(self.inducing_points.dtype)
        if self.training:
            self.eval()
        means, variances = [], []
        with torch.no_grad():
            for start in range(0, flat.shape[0], chunk_rows):
                dist: MultitaskMultivariateNormal = self(flat[start : start + chunk_rows])
                if observation_noise:
                    dist = self.likelihood(dist)
                means.append(dist.mean)
                variances.append(dist.variance)
        t = self.num_tasks
        if not means:
            empty = flat.new_zeros(*batch, t)
            return empty, empty.clone()
        return torch.cat(means).reshape(*batch, t), torch.cat(variances).reshape(*batch, t)

    def precompute(self, *, variance: bool = True, dtype: torch.dtype = torch.float64) -> FastSVGP:
        """A frozen fast predictor of this model's current state (standardized units).

        See :class:`~torch_payload.models.fast.FastSVGP`; ``variance`` and ``dtype`` are
        passed on. Changing the model afterwards does not change the predictor.
        """
        from torch_payload.models.fast import FastSVGP

        return FastSVGP.from_svgp(self, variance=variance, dtype=dtype)
