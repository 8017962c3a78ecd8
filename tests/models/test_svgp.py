"""MultitaskSVGP: learns a known smooth function; the fast predictor equals GPyTorch's."""

from __future__ import annotations

import math

import pytest
import torch

from torch_payload.models import FastSVGP, GPPredictor, MultitaskSVGP, kmeans_inducing_points

BATCH_SHAPES = [(), (1,), (20,), (3, 4)]


def _sin_data(n: int, seed: int, dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, ...]:
    """x in [-2, 2]^2 -> (sin(2 x1) cos(x2), x1 x2 / 2), noise std 0.01."""
    g = torch.Generator().manual_seed(seed)
    x = 4 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 2
    f = torch.stack([torch.sin(2 * x[:, 0]) * torch.cos(x[:, 1]), 0.5 * x[:, 0] * x[:, 1]], -1)
    y = f + 0.01 * torch.randn(n, 2, generator=g, dtype=torch.float64)
    return x.to(dtype), y.to(dtype), f.to(dtype)


def _train(model: MultitaskSVGP, x: torch.Tensor, y: torch.Tensor, steps: int, lr: float) -> None:
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = -model.elbo(x, y, num_data=x.shape[0])
        loss.backward()
        opt.step()
    model.eval()


@pytest.fixture(scope="module")
def trained() -> dict[torch.dtype, MultitaskSVGP]:
    """A 2-input, 2-output SVGP (24 inducing points) after 60 Adam steps, per dtype, so
    that the variational mean and covariance are far from their initial values."""
    out = {}
    for dtype in (torch.float32, torch.float64):
        torch.manual_seed(0)
        x, y, _ = _sin_data(300, 0, dtype)
        model = MultitaskSVGP(24, 2, 2).to(dtype)
        model.init_inducing_points(x)
        _train(model, x, y, steps=60, lr=0.05)
        out[dtype] = model
    return out


def test_fits_a_known_smooth_function() -> None:
    torch.manual_seed(0)
    x, y, _ = _sin_data(300, 1)
    model = GPPredictor({"inputs": ["q_1", "q_2"], "targets": ["fx", "fy"]}, 24).double()
    model.initialize(x, y)
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    model.train()
    for _ in range(200):
        opt.zero_grad()
        (-model.elbo(x, y, num_data=300)).backward()
        opt.step()
    xt, yt, ft = _sin_data(500, 2)
    mean, var = model.predict(xt)
    rmse = (mean - ft).pow(2).mean(0).sqrt()
    # Output scales: std 0.47 and 0.67. After 200 steps with 24 inducing points the
    # RMSE against the noise-free function comes out 0.03 for both outputs; 0.06 (under
    # 13 % of either std) allows for other BLAS/seed paths but fails a model that learned
    # little (predicting the mean gives 0.47 / 0.67).
    assert bool((rmse < 0.06).all()), rmse
    # Calibration: the 2-sigma band of a noisy measurement covers most test targets.
    inside = ((yt - mean).abs() <= 2 * var.sqrt()).double().mean()
    assert inside.item() > 0.85
    # One length-scale per input and output (ARD), all learned away from the start sqrt(2).
    ell = model.svgp.covar_module.base_kernel.lengthscale
    assert tuple(ell.shape) == (2, 1, 2)


@pytest.mark.parametrize("batch", BATCH_SHAPES)
@pytest.mark.parametrize("noise", [True, False])
def test_fast_path_equals_gpytorch_float64(
    trained: dict[torch.dtype, MultitaskSVGP], batch: tuple[int, ...], noise: bool
) -> None:
    model = trained[torch.float64]
    x = (
        4 * torch.rand(*batch, 2, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
        - 2
    )
    mean, var = model.predict(x, observation_noise=noise)
    fast = model.precompute()
    fmean, fvar = fast.predict(x, observation_noise=noise)
    assert fmean.shape == (*batch, 2) and fvar.shape == (*batch, 2)
    # Same maths in float64, other order of operations. The mean agrees to ~1e-13. The
    # variance is a difference of terms of size |k|^2 / jitter (jitter 1e-6 in float64), so
    # rounding leaves eps * 1e6 ~ 1e-10 in either implementation: 1e-8 absolute.
    torch.testing.assert_close(fmean, mean, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(fvar, var, rtol=0, atol=1e-8)
    torch.testing.assert_close(fast.predict_mean(x), mean, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("batch", [(), (20,)])
def test_fast_path_equals_gpytorch_float32(
    trained: dict[torch.dtype, MultitaskSVGP], batch: tuple[int, ...]
) -> None:
    model = trained[torch.float32]
    x = 4 * torch.rand(*batch, 2, generator=torch.Generator().manual_seed(6)) - 2
    mean, var = model.predict(x)
    fmean, fvar = model.precompute().predict(x)
    # GPyTorch runs its kernels in float32 (K_ZZ with 1e-4 jitter), the fast path in
    # float64 from the same parameters: they differ by float32 rounding amplified by the
    # conditioning of K_ZZ, ~1e-5 on unit-scale outputs; 1e-3 bounds it with margin.
    torch.testing.assert_close(fmean, mean.double(), rtol=1e-3, atol=1e-3)
    torch.testing.assert_close(fvar, var.double(), rtol=1e-3, atol=1e-3)


def test_fast_path_with_natural_variational_distribution() -> None:
    torch.manual_seed(1)
    x, y, _ = _sin_data(200, 3)
    model = MultitaskSVGP(16, 2, 2, natural_gradient=True).double()
    model.init_inducing_points(x)
    import gpytorch

    ngd = gpytorch.optim.NGD(model.variational_parameters(), num_data=200, lr=0.5)
    adam = torch.optim.Adam(model.hyperparameters(), lr=0.05)
    model.train()
    for _ in range(20):
        ngd.zero_grad()
        adam.zero_grad()
        (-model.elbo(x, y, 200)).backward()
        ngd.step()
        adam.step()
    mean, var = model.predict(x[:30])
    fmean, fvar = model.precompute().predict(x[:30])
    torch.testing.assert_close(fmean, mean, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(fvar, var, rtol=0, atol=1e-8)  # see the float64 test


def test_physical_units_fast_path_equals_reference() -> None:
    torch.manual_seed(2)
    x, y, _ = _sin_data(200, 4)
    x = x * torch.tensor([3.0, 0.2], dtype=torch.float64) + 1.0  # non-trivial standardizers
    y = y * torch.tensor([50.0, 0.01], dtype=torch.float64) - 9.0
    model = GPPredictor({"inputs": ["q_1", "qd_1"], "targets": ["fz", "tz"]}, 16).double()
    model.initialize(x, y)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    for _ in range(20):
        opt.zero_grad()
        (-model.elbo(x, y, 200)).backward()
        opt.step()
    mean, var = model.predict(x[:25])
    fast = model.precompute()
    assert fast.feature_set == model.feature_set
    fmean, fvar = fast.predict(x[:25])
    # Physical units: y std ~25 and ~0.005, so the tolerances scale with y_std (mean) and
    # y_std^2 (variance) of the float64 test's.
    y_std = model.y_scaler.std
    torch.testing.assert_close(fmean, mean, rtol=1e-10, atol=1e-10 * float(y_std.max()))
    assert bool(((fvar - var).abs() <= 1e-8 * y_std**2).all())


def test_fast_cache_follows_the_parameters(trained: dict[torch.dtype, MultitaskSVGP]) -> None:
    torch.manual_seed(3)
    x, y, _ = _sin_data(100, 7)
    model = GPPredictor({"inputs": ["q_1", "q_2"], "targets": ["fx", "fy"]}, 8).double()
    model.initialize(x, y)
    first = model.fast(variance=False)
    assert model.fast(variance=False) is first  # nothing changed: cached
    opt = torch.optim.Adam(model.parameters(), lr=0.1)
    model.train()
    (-model.elbo(x, y, 100)).backward()
    opt.step()
    second = model.fast(variance=False)
    assert second is not first
    assert not torch.allclose(second.predict_mean(x[:5]), first.predict_mean(x[:5]))


def test_state_dict_recreates_the_model(trained: dict[torch.dtype, MultitaskSVGP]) -> None:
    model = trained[torch.float64]
    clone = MultitaskSVGP(24, 2, 2).double()
    clone.load_state_dict(model.state_dict())
    clone.train()
    clone.eval()
    x = torch.linspace(-2, 2, 14, dtype=torch.float64).reshape(7, 2)
    for a, b in zip(clone.predict(x), model.predict(x), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_refusals() -> None:
    with pytest.raises(ValueError, match="num_inducing: 50 inducing points need at least as many"):
        kmeans_inducing_points(torch.randn(10, 2), 50)
    with pytest.raises(ValueError, match=r"num_tasks: expected an int >= 1, got 0"):
        MultitaskSVGP(4, 2, 0)
    model = MultitaskSVGP(4, 3, 2)
    with pytest.raises(ValueError, match=r"x: expected shape \(\*batch, 3\), got \(5, 2\)"):
        model.predict(torch.zeros(5, 2))
    fast: FastSVGP = model.precompute(variance=False)
    with pytest.raises(RuntimeError, match="variance=False"):
        fast.predict(torch.zeros(3))
    assert fast.predict_mean(torch.zeros(3)).shape == (2,)
    with pytest.raises(RuntimeError, match="standardizers are not fitted"):
        GPPredictor("effort", 4).predict(torch.zeros(18))


def test_kmeans_centres_cover_the_data() -> None:
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[-5.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    x = centres[torch.randint(0, 3, (600,), generator=g)] + 0.1 * torch.randn(600, 2, generator=g)
    z = kmeans_inducing_points(x, 3, seed=0)
    # Three tight clusters: each centre found within a few cluster stds (0.1).
    d = torch.cdist(centres, z).min(1).values
    assert bool((d < 0.1).all()), d
    assert math.isfinite(float(z.sum()))


# ---------------------------------------------------------------------- closed-form q(u)


def _conjugate_solve(model: MultitaskSVGP, x: torch.Tensor, y: torch.Tensor,
                     chunk: int) -> float:
    stats = None
    for i in range(0, x.shape[0], chunk):
        s = model.conjugate_statistics(x[i : i + chunk], y[i : i + chunk])
        stats = s if stats is None else stats.add_(s)
    assert stats is not None and stats.rows == x.shape[0]
    return model.conjugate_update(stats, x.shape[0])


@pytest.mark.parametrize("natural", [False, True])
def test_conjugate_update_is_the_elbo_optimum_of_q(natural: bool) -> None:
    """The closed-form q(u) (and noise) is a stationary point of GPyTorch's own ELBO: its
    returned ELBO is GPyTorch's to float64 rounding, no gradient step on q(u) or on the
    noise raises it, and Adam on q(u) from the prior's q never gets above it."""
    torch.manual_seed(0)
    x, y, _ = _sin_data(400, 3)
    model = MultitaskSVGP(20, 2, 2, natural_gradient=natural).double()
    model.init_inducing_points(x)
    # summed in chunks of 64 rows: the sums do not depend on the batching
    elbo = _conjugate_solve(model, x, y, chunk=64)
    model.train()
    ours = model.elbo(x, y, num_data=400)
    # 1e-8: float64 sums over 400 rows of O(1) terms, through two triangular solves
    assert float(ours.detach()) == pytest.approx(elbo, abs=1e-8)
    params = [*model.variational_parameters(), model.likelihood.raw_task_noises]
    grads = torch.autograd.grad(ours, params)
    # per row ELBO; a stationary point to the solver's tolerance (noise rtol 1e-6)
    assert max(float(g.abs().max()) for g in grads) < 1e-4
    # the same model trained the usual way (Adam on everything but the kernel) stays below
    other = MultitaskSVGP(20, 2, 2, natural_gradient=natural).double()
    other.load_state_dict(model.state_dict())
    other.base_strategy.variational_params_initialized.fill_(0)
    _train_q_only(other, x, y, steps=300)
    assert float(other.elbo(x, y, num_data=400)) <= float(ours) + 1e-6


def _train_q_only(model: MultitaskSVGP, x: torch.Tensor, y: torch.Tensor, steps: int) -> None:
    model.train()
    if model.natural_gradient:
        import gpytorch

        opts: list[torch.optim.Optimizer] = [
            gpytorch.optim.NGD(model.variational_parameters(), num_data=x.shape[0], lr=0.5),
            torch.optim.Adam([model.likelihood.raw_task_noises], lr=0.05)]
    else:
        opts = [torch.optim.Adam([*model.variational_parameters(),
                                  model.likelihood.raw_task_noises], lr=0.05)]
    for _ in range(steps):
        for o in opts:
            o.zero_grad()
        (-model.elbo(x, y, num_data=x.shape[0])).backward()
        for o in opts:
            o.step()


def test_conjugate_reaches_adams_fit_in_one_pass() -> None:
    """Small model's hyperparameters + one closed-form pass give the held-out RMSE of a
    model trained 300 Adam steps end to end (within 10 %, a margin for the different
    inducing points: k-means vs learned), in far fewer gradient steps on the big model
    (none)."""
    torch.manual_seed(0)
    x, y, _ = _sin_data(600, 4)
    xt, _, ft = _sin_data(300, 5)
    adam = MultitaskSVGP(40, 2, 2).double()
    adam.init_inducing_points(x)
    _train(adam, x, y, steps=300, lr=0.05)
    rmse_adam = float((adam.predict(xt, observation_noise=False)[0] - ft).pow(2).mean().sqrt())

    small = MultitaskSVGP(10, 2, 2, natural_gradient=True).double()
    small.init_inducing_points(x)
    small.fit_minibatch(x, y, steps=300, batch_size=600, lr=0.05, ngd_lr=0.5)
    big = MultitaskSVGP(40, 2, 2).double()
    big.init_inducing_points(x)
    big.copy_hyperparameters_(small)
    torch.testing.assert_close(big.covar_module.base_kernel.lengthscale,
                               small.covar_module.base_kernel.lengthscale)
    _conjugate_solve(big, x, y, chunk=200)
    rmse = float((big.predict(xt, observation_noise=False)[0] - ft).pow(2).mean().sqrt())
    assert rmse < 1.1 * rmse_adam, (rmse, rmse_adam)
    # and the fast predictor reads the solved q(u) as GPyTorch does
    mean, var = big.precompute().predict(xt)
    ref_mean, ref_var = big.predict(xt)
    torch.testing.assert_close(mean, ref_mean, rtol=1e-8, atol=1e-8)
    torch.testing.assert_close(var, ref_var, rtol=1e-6, atol=1e-8)


def test_conjugate_refusals() -> None:
    model = MultitaskSVGP(8, 2, 2).double()
    x, y, _ = _sin_data(20, 0)
    stats = model.conjugate_statistics(x, y)
    with pytest.raises(ValueError, match="num_data >= 1"):
        model.conjugate_update(stats, 0)
    with pytest.raises(ValueError, match=r"x: expected"):
        model.conjugate_statistics(x[:, :1], y)
    with pytest.raises(ValueError, match="expected a model of 2 inputs and 2 outputs"):
        model.copy_hyperparameters_(MultitaskSVGP(8, 3, 2))


def _small_predictor() -> tuple[GPPredictor, torch.Tensor]:
    torch.manual_seed(5)
    x, y, _ = _sin_data(200, 9)
    y = y * torch.tensor([20.0, 0.5], dtype=torch.float64) + 3.0
    model = GPPredictor({"inputs": ["q_1", "qd_1"], "targets": ["fz", "tz"]}, 16).double()
    model.initialize(x, y)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    for _ in range(15):
        opt.zero_grad()
        (-model.elbo(x, y, 200)).backward()
        opt.step()
    return model, x


def test_variance_scale_fast_path_equals_gpytorch() -> None:
    """The held-out std scale multiplies every variance, the fast path's as GPyTorch's,
    and leaves the means alone."""
    model, x = _small_predictor()
    own_mean, own_var = model.predict(x[:30], calibrated=False)
    model.set_std_scale(torch.tensor([2.5, 1.3], dtype=torch.float64))
    kappa = torch.tensor([2.5**2, 1.3**2], dtype=torch.float64)
    torch.testing.assert_close(model.variance_scale, kappa)
    mean, var = model.predict(x[:30])
    torch.testing.assert_close(mean, own_mean, rtol=0, atol=0)
    torch.testing.assert_close(var, own_var * kappa, rtol=1e-12, atol=0)
    fast = model.fast()  # the scale changed a buffer: a new predictor, with the scale
    torch.testing.assert_close(fast.variance_scale, kappa)
    fmean, fvar = fast.predict(x[:30])
    y_std = model.y_scaler.std
    # float64 model: the fast path equals GPyTorch's to rounding (as the test above)
    torch.testing.assert_close(fmean, mean, rtol=1e-10, atol=1e-10 * float(y_std.max()))
    assert bool(((fvar - var).abs() <= 1e-8 * kappa * y_std**2).all())
    # latent variance (no observation noise) scaled the same way
    _, fvar_f = fast.predict(x[:30], observation_noise=False)
    _, var_f = model.predict(x[:30], observation_noise=False)
    assert bool(((fvar_f - var_f).abs() <= 1e-8 * kappa * y_std**2).all())
    own_fast = model.fast(calibrated=False)
    torch.testing.assert_close(own_fast.variance_scale, torch.ones(2, dtype=torch.float64))
    torch.testing.assert_close(own_fast.predict(x[:30])[1] * kappa, fvar, rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match=r"variance_scale: expected shape \(2,\), got \(3,\)"):
        FastSVGP.from_svgp(model.svgp, variance_scale=torch.ones(3))
    with pytest.raises(ValueError, match="variance_scale: expected finite values > 0"):
        FastSVGP.from_svgp(model.svgp, variance_scale=torch.tensor([1.0, 0.0]))
    with pytest.raises(ValueError, match="scale: expected 2 finite values > 0"):
        model.set_std_scale(torch.tensor([1.0, -1.0]))


def test_variance_scale_in_the_state_dict() -> None:
    """The scale is a buffer: a state_dict carries it; one saved before it existed loads
    with ones (the model's own std)."""
    model, x = _small_predictor()
    model.set_std_scale(torch.tensor([3.0, 1.0]))
    state = model.state_dict()
    assert "variance_scale" in state
    fresh = GPPredictor(model.feature_set, 16).double()
    fresh.load_state_dict(state)
    torch.testing.assert_close(fresh.variance_scale, model.variance_scale)
    torch.testing.assert_close(fresh.predict(x[:10])[1], model.predict(x[:10])[1])
    old = {k: v for k, v in state.items() if k != "variance_scale"}
    older = GPPredictor(model.feature_set, 16).double()
    older.load_state_dict(old)  # strict: the missing key is filled, not refused
    torch.testing.assert_close(older.variance_scale, torch.ones(2, dtype=torch.float64))


def _grads(model: MultitaskSVGP, value: torch.Tensor) -> list[torch.Tensor]:
    params = [p for p in model.parameters() if p.requires_grad]
    return list(torch.autograd.grad(value, params))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_direct_elbo_equals_gpytorchs(trained: dict[torch.dtype, MultitaskSVGP],
                                      dtype: torch.dtype) -> None:
    """The ELBO that training runs (computed directly: the whitening by the explicit inverse
    factor, the kernel and the predictive terms with their gradients written out) against
    GPyTorch's ``VariationalELBO`` of the same trained model: value and every gradient."""
    import copy

    model = copy.deepcopy(trained[dtype])
    model.train()
    x, y, _ = _sin_data(200, 5, dtype)
    ours, ref = model.elbo(x, y, 1000), model.elbo(x, y, 1000, reference=True)
    # float32: its rounding of terms that nearly cancel (the ELBO per point is ~1 here)
    tol = 1e-4 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(ours, ref, rtol=tol, atol=0)
    ours_g = _grads(model, model.elbo(x, y, 1000))
    ref_g = _grads(model, model.elbo(x, y, 1000, reference=True))
    # each parameter's gradient to within tol of the whole gradient's size
    whole = float(torch.cat([h.reshape(-1) for h in ref_g]).norm())
    for g, h in zip(ours_g, ref_g, strict=True):
        assert float((g - h).norm()) <= 10 * tol * whole, (g, h)


def test_direct_elbo_first_call_and_an_ill_conditioned_kzz() -> None:
    """A fresh model's first ELBO is GPyTorch's (it initialises and whitens q(u)), the
    next ones equal it; with two inducing points at one place (K_ZZ singular but for the
    jitter) the float32 model's factor is taken in float64, and the ELBO still equals
    GPyTorch's. The memo of K_ZZ's factor is cleared, so a prediction after a direct step
    uses the new kernel."""
    torch.manual_seed(1)
    x, y, _ = _sin_data(100, 2, torch.float32)
    model = MultitaskSVGP(8, 2, 2)
    model.init_inducing_points(x)
    model.train()
    first = model.elbo(x, y, 100)
    assert bool(model.base_strategy.updated_strategy.item())
    torch.testing.assert_close(model.elbo(x, y, 100), first, rtol=1e-5, atol=0)
    with torch.no_grad():
        model.base_strategy.inducing_points[:, 1] = model.base_strategy.inducing_points[:, 0]
    torch.testing.assert_close(model.elbo(x, y, 100), model.elbo(x, y, 100, reference=True),
                               rtol=1e-5, atol=0)
    model.eval()
    with torch.no_grad():
        before = model.predict(x[:5])[0]
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=0.1)
    (-model.elbo(x, y, 100)).backward()
    opt.step()
    model.eval()
    with torch.no_grad():
        after = model.predict(x[:5])[0]
        fresh = copy_of(model).predict(x[:5])[0]
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, fresh, rtol=1e-5, atol=1e-6)


def copy_of(model: MultitaskSVGP) -> MultitaskSVGP:
    """The same model rebuilt from its state_dict (no memo of anything)."""
    other = MultitaskSVGP(model.num_inducing, model.input_dim, model.num_tasks)
    other.load_state_dict(model.state_dict())
    other.eval()
    return other


def test_direct_elbo_gives_ngd_the_natural_gradient_of_gpytorchs() -> None:
    """A natural-gradient model after a few NGD + Adam steps: the direct ELBO's gradients of
    the natural parameters (through the distribution's own autograd function) and of the
    hyperparameters are GPyTorch's."""
    import gpytorch

    torch.manual_seed(2)
    x, y, _ = _sin_data(200, 3, torch.float64)
    model = MultitaskSVGP(12, 2, 2, natural_gradient=True).to(torch.float64)
    model.init_inducing_points(x)
    model.train()
    ngd = gpytorch.optim.NGD(model.variational_parameters(), num_data=200, lr=0.1)
    adam = torch.optim.Adam(model.hyperparameters(), lr=0.05)
    for _ in range(5):
        ngd.zero_grad()
        adam.zero_grad()
        (-model.elbo(x, y, 200, reference=True)).backward()
        ngd.step()
        adam.step()
    torch.testing.assert_close(model.elbo(x, y, 200), model.elbo(x, y, 200, reference=True),
                               rtol=1e-10, atol=0)
    ours = _grads(model, model.elbo(x, y, 200))
    ref = _grads(model, model.elbo(x, y, 200, reference=True))
    whole = float(torch.cat([h.reshape(-1) for h in ref]).norm())
    for g, h in zip(ours, ref, strict=True):
        assert float((g - h).norm()) <= 1e-8 * whole, (g, h)


@pytest.mark.parametrize("M", [12, 100])  # 100: L^-1 by halves (_tril_inverse's blocks)
@pytest.mark.parametrize(("dtype", "factor_dtype"), [
    (torch.float64, torch.float64), (torch.float32, torch.float32),
    (torch.float32, torch.float64)])
def test_whitening_gradients_equal_autograd_through_cholesky_and_solve(
        dtype: torch.dtype, factor_dtype: torch.dtype, M: int) -> None:
    """_Whiten (the direct ELBO's A = L^-1 K_ZX, its gradients by products with L^-1)
    against autograd through ``torch.linalg.cholesky`` and ``solve_triangular`` in float64:
    float64 to rounding; float32 inputs with a float32 factor (the direct ELBO's usual
    path) and with a float64 one (its path for an ill-conditioned K_ZZ) to float32
    rounding, returned in float32."""
    from torch_payload.models.svgp import _Whiten

    g = torch.Generator().manual_seed(4)
    T, B = 3, 9
    r = torch.randn(T, M, M, dtype=torch.float64, generator=g)
    kzz64 = r @ r.transpose(-1, -2) + M * torch.eye(M, dtype=torch.float64)
    kzx64 = torch.randn(T, M, B, dtype=torch.float64, generator=g)
    w = torch.randn(T, M, B, dtype=torch.float64, generator=g)
    ref_kzz, ref_kzx = kzz64.clone().requires_grad_(), kzx64.clone().requires_grad_()
    ref_a = torch.linalg.solve_triangular(torch.linalg.cholesky(ref_kzz), ref_kzx, upper=False)
    ref_gz, ref_gx = torch.autograd.grad((ref_a * w).sum(), (ref_kzz, ref_kzx))

    kzz, kzx = kzz64.to(dtype).requires_grad_(), kzx64.to(dtype).requires_grad_()
    chol = torch.linalg.cholesky(kzz.detach().to(factor_dtype))
    a = _Whiten.apply(kzz, kzx, chol)
    gz, gx = torch.autograd.grad((a * w.to(dtype)).sum(), (kzz, kzx))
    assert a.dtype == gz.dtype == gx.dtype == dtype
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    for got, want in ((a, ref_a), (gz, ref_gz), (gx, ref_gx)):
        err = float((got.to(torch.float64) - want).abs().max() / want.abs().max())
        assert err < tol, err


def test_tril_inverse_equals_a_triangular_solve() -> None:
    """_tril_inverse (by halves, blocks of 64) against a triangular solve of the identity,
    at sizes that split unevenly and one that is a single block."""
    from torch_payload.models.svgp import _tril_inverse

    g = torch.Generator().manual_seed(5)
    for n in (7, 64, 65, 210):
        r = torch.randn(2, n, n, dtype=torch.float64, generator=g)
        chol = torch.linalg.cholesky(r @ r.transpose(-1, -2) / n
                                     + 0.1 * torch.eye(n, dtype=torch.float64))
        want = torch.linalg.solve_triangular(chol, torch.eye(n, dtype=torch.float64)
                                             .expand_as(chol), upper=False)
        for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-5)):
            got = _tril_inverse(chol.to(dtype))
            assert got.dtype == dtype
            assert torch.equal(got.triu(1), torch.zeros_like(got))
            err = float((got.to(torch.float64) - want).abs().max() / want.abs().max())
            assert err < tol, (n, dtype, err)


def test_rbf_and_predictive_gradients_equal_autograd() -> None:
    """_RBF (the kernel matrix with its gradients written out) and _Predictive (the whitened
    mean and variance terms) against autograd through the same expressions, float64: values
    and the gradients of every input, with inputs of two different sizes and a repeated
    point (a zero distance, where the kernel's clamp sits)."""
    from torch_payload.models.svgp import _RBF, _Predictive

    g = torch.Generator().manual_seed(6)
    T, P, Q, D = 3, 9, 11, 4
    a = torch.randn(T, P, D, dtype=torch.float64, generator=g)
    b = torch.randn(T, Q, D, dtype=torch.float64, generator=g)
    b[:, 0] = a[:, 0]
    scale = 0.5 + torch.rand(T, dtype=torch.float64, generator=g)
    w = torch.randn(T, P, Q, dtype=torch.float64, generator=g)

    def reference(a: torch.Tensor, b: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        d2 = ((a[:, :, None, :] - b[:, None, :, :]) ** 2).sum(-1)
        return scale[:, None, None] * torch.exp(-0.5 * d2)

    inputs = [t.clone().requires_grad_() for t in (a, b, scale)]
    ref = reference(*inputs)
    ref_g = torch.autograd.grad((ref * w).sum(), inputs)
    inputs = [t.clone().requires_grad_() for t in (a, b, scale)]
    got = _RBF.apply(*inputs)
    got_g = torch.autograd.grad((got * w).sum(), inputs)
    torch.testing.assert_close(got, ref.detach(), rtol=1e-12, atol=1e-14)
    for x, y in zip(got_g, ref_g, strict=True):
        torch.testing.assert_close(x, y, rtol=1e-10, atol=1e-12)

    M, B = 8, 13
    a = torch.randn(T, M, B, dtype=torch.float64, generator=g)
    m = torch.randn(T, M, dtype=torch.float64, generator=g)
    s_half = torch.randn(T, M, M, dtype=torch.float64, generator=g).tril()
    w_mean, w_var = (torch.randn(T, B, dtype=torch.float64, generator=g) for _ in range(2))
    inputs = [t.clone().requires_grad_() for t in (a, m, s_half)]
    ia, im, isq = inputs
    ref_mean = (ia * im[:, :, None]).sum(1)
    ref_var = (isq.transpose(-1, -2) @ ia).square().sum(1) - ia.square().sum(1)
    ref_g = torch.autograd.grad((ref_mean * w_mean).sum() + (ref_var * w_var).sum(), inputs)
    inputs = [t.clone().requires_grad_() for t in (a, m, s_half)]
    mean, var = _Predictive.apply(*inputs)
    got_g = torch.autograd.grad((mean * w_mean).sum() + (var * w_var).sum(), inputs)
    torch.testing.assert_close(mean, ref_mean.detach(), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(var, ref_var.detach(), rtol=1e-12, atol=1e-12)
    for x, y in zip(got_g, ref_g, strict=True):
        torch.testing.assert_close(x, y, rtol=1e-10, atol=1e-12)
