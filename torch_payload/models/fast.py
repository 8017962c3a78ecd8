r"""A precomputed predictor of a trained :class:`~torch_payload.models.svgp.MultitaskSVGP`.

GPyTorch's eval path solves a triangular system against :math:`K_{ZZ}` for every call
(O(M^2) per sample and output, plus Python overhead): ~48 ms for one sample of a 6-output
SVGP with ~2,000 inducing points on one CPU thread (DESIGN.md). A controller needs < 2 ms.
Everything that does not depend on the test input is computed once here, per output t,
with :math:`L_t L_t^T = K_{Z_t Z_t} + \epsilon I` (GPyTorch's jitter :math:`\epsilon`) and
the whitened variational mean :math:`m_t` and covariance :math:`S_t`:

.. math::

    \alpha_t = L_t^{-T} m_t, \qquad A_t = L_t^{-T} (S_t - I) L_t^{-1}

and then, with :math:`k_t(x) = k(x, Z_t)` (M,):

.. math::

    \mu_t(x) = c_t + k_t(x)^T \alpha_t, \qquad
    \sigma^2_t(x) = s_t + \epsilon + k_t(x)^T A_t\, k_t(x) \;[+\ \sigma^2_{n,t}]

which is exactly GPyTorch's ``VariationalStrategy`` prediction (mean and marginal variance)
rearranged. The mean costs O(M D) per output. The exact variance costs O(M^2) per output:
at M = 2,100 a 2,100 x 2,100 matrix-vector product per output, memory bound (6 x 35 MB in
float64), so it is built only when asked for (``variance=True``). A low-rank
eigen-approximation of :math:`A_t` itself does not work: :math:`A_t` is the difference of
two matrices with eigenvalues up to 1/jitter, so its spectrum is flat and truncating it
gives O(1) errors (measured: rank 8 of 32 inducing points, variance off by 1.1 on a unit
scale).

**Low-rank variance** (``variance_rank=r``). What is truncated instead is the change of the
inducing outputs' covariance from prior to posterior, unwhitened,
:math:`\Delta_t = L_t (S_t - I) L_t^T = \Sigma_{u_t} - K_{Z_t Z_t}` (bounded by the prior
covariance, no 1/jitter in it), whose eigenvalues :math:`\gamma_j` (by magnitude) and
eigenvectors :math:`h_j` give, since :math:`A_t = K^{-1} \Delta_t K^{-1}`,

.. math::

    \sigma^2_t(x) \approx s_t + \epsilon + \sum_{j \le r} \gamma_j
    \big(w_j^T k_t(x)\big)^2, \qquad w_j = K_{Z_t Z_t}^{-1} h_j

in O(r M) per output. Its error is at most :math:`|\gamma_{r+1}|\,
\lVert K^{-1} k_t(x) \rVert^2` (at an inducing point about :math:`|\gamma_{r+1}|`);
``r = M`` is exact up to rounding. How large the error is depends on how fast
:math:`|\gamma_j|` falls, i.e. on how many directions the data informed:
``benchmarks/predictor_latency.py`` measures it (for a trained GP on 18 inputs the
spectrum falls slowly, and a rank far below M leaves errors of tens of percent in the std
where the data made it small).

**Recalibrated std** (:attr:`FastSVGP.variance_scale`, ``(T,)``, default ones): the
predictive variance in the output units is multiplied by it, observation noise or not,

.. math:: \sigma^2_{t,\mathrm{cal}}(x) = \kappa_t\, \sigma_y^2\, \sigma^2_t(x)

where :math:`\kappa_t = s_t^2` is the square of the std scale that
:meth:`~torch_payload.models.GPPredictor.calibrate_std` fitted on held-out runs (the
model's error between runs that its ELBO, fitted on the training runs, cannot see). The
mean is unchanged. An exported predictor multiplies its variance by the same buffer.

Standardization can be folded in (:meth:`FastSVGP.from_svgp` with ``x_mean`` ...), so the
same object predicts in physical units; so can a physics prior mean (``prior``, see
:mod:`torch_payload.models.prior`), which is added to the mean in physical units:
:math:`\mu(x) = m(x) + \sigma_y \mu_t(x) + \mu_y`. For one sample the prior costs more
than a 256-point GP mean: one recursive Newton–Euler pass, 0.5-0.8 ms on one thread of a
shared CPU (benchmarks/live.py measures it), against ~0.1 ms.

One sample runs on one thread: :meth:`FastSVGP.predict_mean` and :meth:`FastSVGP.predict`
set ``torch.set_num_threads(1)`` for a single row and restore the previous count after
(:func:`num_threads`). A row is too little work to share out between threads: measured
here (2 cores shared with other work, M = 2,100, both models in series, mean only) p50
0.6 ms per sample on one thread, 48 ms on torch's default of one thread per core.
The thread count is per process, so while a single-sample call runs, torch work on other
Python threads of the same process also runs on one thread.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import TYPE_CHECKING, Final

import torch
from torch import nn

from torch_payload._validation import check_shape
from torch_payload.models.features import FeatureSet

if TYPE_CHECKING:  # svgp imports this module (MultitaskSVGP.precompute); not the reverse
    from torch_payload.models.svgp import MultitaskSVGP

__all__ = [
    "SINGLE_THREAD_MAX_ROWS",
    "FastSVGP",
    "low_rank_variance",
    "num_threads",
    "threads_for_rows",
]

#: Predictions of at most this many rows run on one thread (module doc: one row is too
#: little work for several; batches of rows are left to torch's default).
SINGLE_THREAD_MAX_ROWS: Final = 1


@contextmanager
def num_threads(n: int) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)``, then restore the previous count
    (also on an exception). Nested uses with the same ``n`` change nothing."""
    if n < 1:
        raise ValueError(f"n: expected >= 1 threads, got {n}")
    old = torch.get_num_threads()
    if old == n:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def threads_for_rows(rows: int) -> AbstractContextManager[None]:
    """:func:`num_threads` (1) for a prediction of at most :data:`SINGLE_THREAD_MAX_ROWS`
    rows, else a context that changes nothing."""
    return num_threads(1) if rows <= SINGLE_THREAD_MAX_ROWS else nullcontext()


@torch.no_grad()
def low_rank_variance(
    chol: torch.Tensor, whitened_covar: torch.Tensor, rank: int
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The rank-r variance factor of the module doc, per output (float64).

    Args:
        chol: ``(T, M, M)`` lower Cholesky factor :math:`L` of :math:`K_{ZZ} + \epsilon I`.
        whitened_covar: ``(T, M, M)`` whitened variational covariance :math:`S`.
        rank: r, ``1 <= r <= M``: the eigenpairs of
            :math:`\Delta = L (S - I) L^T` kept, largest :math:`|\gamma|` first.

    Returns:
        ``factor: (T, M, r)`` the :math:`w_j = K^{-1} h_j` and ``weight: (T, r)`` the
        :math:`\gamma_j`, so that :math:`k^T A k \approx \sum_j \gamma_j (w_j^T k)^2` for
        the full kernel rows :math:`k = k(x, Z)`.
    """
    L = chol.to(torch.float64)
    T, M, _ = L.shape
    eye = torch.eye(M, dtype=torch.float64, device=L.device)
    delta = L @ (whitened_covar.to(torch.float64) - eye) @ L.mT
    gamma, h = torch.linalg.eigh(0.5 * (delta + delta.mT))
    keep = gamma.abs().argsort(-1, descending=True)[..., :rank]  # (T, r)
    weight = torch.gather(gamma, -1, keep)
    h_r = torch.gather(h, -1, keep.unsqueeze(-2).expand(T, M, rank))
    return torch.cholesky_solve(h_r, L, upper=False), weight


class FastSVGP(nn.Module):
    """Frozen mean/variance predictor of a multi-output SVGP; build with :meth:`from_svgp`.

    All tensors are buffers (``state_dict`` holds everything), in one dtype (float64 by
    default). Shapes: T outputs, M inducing points, D inputs.

    Attributes:
        feature_set: the columns, when built from a model that has them (physical units),
            else ``None`` (standardized units).
        has_variance: whether the variance was built (:meth:`predict` needs it): exact
            (:math:`A_t`) or, with :attr:`variance_rank`, its rank-r form (module doc).
        prior: a module mapping ``x: (N, D)`` (physical units) to the prior mean
            ``(N, T)`` in the targets' units, added to every prediction; or ``None``.
    """

    x_shift: torch.Tensor  # (D,) subtracted from x
    x_scale: torch.Tensor  # (T, D) 1 / (input std * length-scale)
    z_scaled: torch.Tensor  # (T, M, D) inducing points in the same scaled units
    z_sqnorm: torch.Tensor  # (T, M)
    alpha: torch.Tensor  # (T, M) outputscale * L^-T m
    constant: torch.Tensor  # (T,) prior mean c_t
    prior_var: torch.Tensor  # (T,) outputscale + jitter
    noise: torch.Tensor  # (T,) likelihood noise variance
    var_matrix: torch.Tensor  # (T, M, M) outputscale^2 * A, or (T, 0, 0) (none, low rank)
    var_factor: torch.Tensor  # (T, M, r) outputscale * w_j (low rank), or (T, M, 0)
    var_weight: torch.Tensor  # (T, r) gamma_j (low rank), or (T, 0)
    y_mean: torch.Tensor  # (T,)
    y_std: torch.Tensor  # (T,)
    variance_scale: torch.Tensor  # (T,) squared std scale (module doc), default ones

    def __init__(self) -> None:
        # Built by from_svgp only; the buffers are registered there.
        super().__init__()
        self.feature_set: FeatureSet | None = None
        self.has_variance = False
        #: rank r of the low-rank variance (module doc), or ``None`` (exact, or no variance)
        self.variance_rank: int | None = None
        self.prior: nn.Module | None = None

    @property
    def input_dim(self) -> int:
        """D."""
        return int(self.x_shift.shape[0])

    @property
    def num_tasks(self) -> int:
        """T."""
        return int(self.constant.shape[0])

    @classmethod
    @torch.no_grad()
    def from_svgp(
        cls,
        model: MultitaskSVGP,
        *,
        variance: bool = True,
        dtype: torch.dtype = torch.float64,
        x_mean: torch.Tensor | None = None,
        x_std: torch.Tensor | None = None,
        y_mean: torch.Tensor | None = None,
        y_std: torch.Tensor | None = None,
        feature_set: FeatureSet | None = None,
        prior: nn.Module | None = None,
        variance_rank: int | None = None,
        variance_scale: torch.Tensor | None = None,
    ) -> FastSVGP:
        """Precompute the predictor of ``model``'s current parameters.

        Args:
            model: the SVGP. If it has never been called, its variational distribution is
                initialised here exactly as GPyTorch's first call would.
            variance: build :math:`A_t` (T M^2 numbers) for :meth:`predict`; without it
                only :meth:`predict_mean` works.
            dtype: dtype of the buffers and of the computation.
            x_mean, x_std: ``(D,)`` input standardizer, folded in (default identity).
            y_mean, y_std: ``(T,)`` target standardizer, folded in (default identity).
            feature_set: recorded on the predictor (for the serial predictor).
            prior: physics prior mean, in physical units (so only with the standardizers
                folded in); a frozen copy is kept.
            variance_rank: build the rank-r variance of the module doc (``1 <= r <= M``)
                instead of the exact :math:`A_t`; ``None``: exact.
            variance_scale: ``(T,)`` factors (> 0) of the output variance, the squared
                std scale of a recalibration (module doc); default ones.
        """
        from linear_operator.utils.cholesky import psd_safe_cholesky

        strategy = model.base_strategy
        if not bool(strategy.variational_params_initialized.item()):
            strategy._variational_distribution.initialize_variational_distribution(
                strategy.prior_distribution
            )
            strategy.variational_params_initialized.fill_(1)
        T, M, D = model.num_tasks, model.num_inducing, model.input_dim
        z_model = strategy.inducing_points.detach()  # (T, M, D), model dtype
        jitter = float(strategy.jitter_val)
        # K_ZZ as GPyTorch builds it: in the model's dtype, jitter added, then float64.
        kzz = model.covar_module(z_model).to_dense().detach()
        kzz = kzz + jitter * torch.eye(M, dtype=kzz.dtype, device=kzz.device)
        chol = psd_safe_cholesky(kzz.to(torch.float64))  # (T, M, M) lower
        # a natural-gradient step leaves the strategy's cached q(u) stale in train mode:
        # read the distribution afresh
        clear = getattr(strategy, "_clear_cache", None)
        if callable(clear):
            clear()
        q = strategy.variational_distribution
        m = q.mean.detach().to(torch.float64)  # (T, M) whitened mean
        S = q.covariance_matrix.detach().to(torch.float64)  # (T, M, M) whitened covariance

        outputscale = model.covar_module.outputscale.detach().to(torch.float64).reshape(T)
        lengthscale = model.covar_module.base_kernel.lengthscale.detach().to(torch.float64)
        lengthscale = lengthscale.reshape(T, D)
        constant = model.mean_module.constant.detach().to(torch.float64).reshape(T)
        noise = model.likelihood.task_noises.detach().to(torch.float64).reshape(T)

        eye = torch.eye(M, dtype=torch.float64, device=chol.device)
        alpha = torch.linalg.solve_triangular(chol.mT, m.unsqueeze(-1), upper=True).squeeze(-1)
        self = cls()
        self.has_variance = variance
        self.feature_set = feature_set
        if prior is not None:
            self.prior = copy.deepcopy(prior).requires_grad_(False)

        dev = z_model.device  # the predictor lives where the model does

        def std_or_one(v: torch.Tensor | None, n: int) -> torch.Tensor:
            f64 = torch.float64
            return torch.ones(n, dtype=f64, device=dev) if v is None else v.detach().to(dev, f64)

        def mean_or_zero(v: torch.Tensor | None, n: int) -> torch.Tensor:
            f64 = torch.float64
            return torch.zeros(n, dtype=f64, device=dev) if v is None else v.detach().to(dev, f64)

        xs = std_or_one(x_std, D)
        ys = std_or_one(y_std, T)
        for name, v, n in (("x_mean", x_mean, D), ("x_std", x_std, D),
                           ("y_mean", y_mean, T), ("y_std", y_std, T),
                           ("variance_scale", variance_scale, T)):
            if v is not None and tuple(v.shape) != (n,):
                raise ValueError(f"{name}: expected shape ({n},), got {tuple(v.shape)}")
        kappa = std_or_one(variance_scale, T)
        if not bool((kappa > 0).all()) or not bool(torch.isfinite(kappa).all()):
            raise ValueError(f"variance_scale: expected finite values > 0, got {kappa.tolist()}")
        scale = 1.0 / (xs * lengthscale)  # (T, D)
        z_scaled = z_model.to(torch.float64) / lengthscale.unsqueeze(-2)

        def put(name: str, value: torch.Tensor) -> None:
            self.register_buffer(name, value.detach().to(device=dev, dtype=dtype).contiguous())

        put("x_shift", mean_or_zero(x_mean, D))
        put("x_scale", scale)
        put("z_scaled", z_scaled)
        put("z_sqnorm", z_scaled.pow(2).sum(-1))
        put("alpha", outputscale.unsqueeze(-1) * alpha)
        put("constant", constant)
        put("prior_var", outputscale + jitter)
        put("noise", noise)
        put("y_mean", mean_or_zero(y_mean, T))
        put("y_std", ys)
        put("variance_scale", kappa)
        if variance_rank is not None and not (
            isinstance(variance_rank, int) and 1 <= variance_rank <= M
        ):
            raise ValueError(f"variance_rank: expected an int in 1..{M} (M), got {variance_rank!r}")
        put("var_factor", torch.zeros(T, M, 0, dtype=torch.float64, device=dev))
        put("var_weight", torch.zeros(T, 0, dtype=torch.float64, device=dev))
        if not variance or variance_rank is not None:
            put("var_matrix", torch.zeros(T, 0, 0, dtype=torch.float64, device=dev))
        if not variance:
            return self
        if variance_rank is not None:
            factor, weight = low_rank_variance(chol, S, variance_rank)
            put("var_factor", factor * outputscale.reshape(T, 1, 1))
            put("var_weight", weight)
            self.variance_rank = variance_rank
            return self
        linv = torch.linalg.solve_triangular(chol, eye.expand(T, M, M), upper=False)  # L^-1
        A = linv.mT @ (S - eye) @ linv
        put("var_matrix", 0.5 * (A + A.mT) * outputscale.reshape(T, 1, 1) ** 2)
        return self

    # ------------------------------------------------------------------ prediction

    def inducing_kernel_rows(self, x: torch.Tensor) -> torch.Tensor:
        r"""The unit cross-covariance rows of inputs against the inducing points,

        .. math:: \tilde k_t(x)_m = k(x, z_{t,m}) / s_t
                  = \exp\big(-\tfrac12 \lVert (x - \bar x) / (\sigma_x \ell_t)
                  - \tilde z_{t,m} \rVert^2\big)

        (the RBF kernel with unit outputscale :math:`s_t`, in the predictor's scaled
        units; :math:`\tilde k_t(x)^T \alpha_t` is output t's GP mean in standardized
        units, with :attr:`alpha` holding :math:`s_t`).

        Args:
            x: ``(*batch, D)`` inputs in the units the predictor was built for (physical
                where the standardizers were folded in); cast to the buffers' dtype.

        Returns:
            ``(*batch, T, M)``, each value in (0, 1].
        """
        flat, batch = self._prepare(x)
        return self._kernel_rows(flat).reshape(*batch, self.num_tasks, -1)

    def _kernel_rows(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`inducing_kernel_rows` of ``x: (N, D)`` already in the buffers' dtype,
        unchecked (the per-sample path)."""
        u = (x.unsqueeze(-2) - self.x_shift) * self.x_scale  # (N, T, D)
        cross = torch.einsum("ntd,tmd->ntm", u, self.z_scaled)
        d2 = (u.pow(2).sum(-1, keepdim=True) - 2.0 * cross + self.z_sqnorm).clamp_min_(0.0)
        return d2.mul_(-0.5).exp_()

    def _prepare(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Size]:
        check_shape("x", x, (self.input_dim,))
        batch = x.shape[:-1]
        return x.reshape(-1, self.input_dim).to(self.alpha), batch

    def _add_prior(self, mean: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``mean: (N, T)`` in physical units plus the prior at the rows ``x: (N, D)``."""
        if self.prior is None:
            return mean
        return mean + self.prior(x).to(mean)

    def predict_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Predictive mean ``(*batch, T)`` at ``x: (*batch, D)``; O(T M D) per row (one
        row on one thread, see the module doc)."""
        flat, batch = self._prepare(x)
        with threads_for_rows(flat.shape[0]):
            k = self._kernel_rows(flat)
            mean = self.constant + torch.einsum("ntm,tm->nt", k, self.alpha)
            # the prior sees x as given (float64 physics), not cast to the buffers' dtype
            mean = self._add_prior(mean * self.y_std + self.y_mean, x.reshape(flat.shape))
        return mean.reshape(*batch, self.num_tasks)

    def predict(
        self, x: torch.Tensor, *, observation_noise: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean and marginal variance at ``x: (*batch, D)``.

        Returns:
            ``mean, var``: ``(*batch, T)``, in the units the predictor was built for
            (variance in units^2, times :attr:`variance_scale`). ``observation_noise``
            adds the likelihood noise, as ``likelihood(model(x))`` does.
        """
        if not self.has_variance:
            raise RuntimeError(
                "variance: this predictor was built with variance=False (mean only); use"
                " predict_mean, or precompute with variance=True"
            )
        flat, batch = self._prepare(x)
        with threads_for_rows(flat.shape[0]):
            k = self._kernel_rows(flat)  # (N, T, M)
            mean = self.constant + torch.einsum("ntm,tm->nt", k, self.alpha)
            # (T, N, M) @ (T, M, M): one batched matrix product, then a row-wise dot.
            if self.variance_rank is None:
                kt = k.transpose(0, 1)
                quad = ((kt @ self.var_matrix) * kt).sum(-1).transpose(0, 1)
            else:  # (N, T, M) x (T, M, r): the r features per output, weighted squares
                a = torch.einsum("ntm,tmr->ntr", k, self.var_factor)
                quad = (a.square() * self.var_weight).sum(-1)
            var = (self.prior_var + quad).clamp_min(0.0)
            if observation_noise:
                var = var + self.noise
            mean = self._add_prior(mean * self.y_std + self.y_mean, x.reshape(flat.shape))
        t = self.num_tasks
        var = var * (self.y_std**2 * self.variance_scale)
        return mean.reshape(*batch, t), var.reshape(*batch, t)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`predict_mean`."""
        return self.predict_mean(x)
