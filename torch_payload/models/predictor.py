r"""A :class:`MultitaskSVGP` with its standardizers and columns: predictions in physical units.

:class:`GPPredictor` is the unit a trained GP is kept as: the feature set (which columns in,
which out), the input and target :class:`~torch_payload.models.features.Standardizer`
(fitted on training rows only), an optional physics prior mean and the SVGP with its
likelihood. Its ``state_dict`` holds every tensor; the feature set, the prior's name and
the SVGP's sizes are constructor arguments, so a saved model is re-created from those plus
the ``state_dict``.

With ``prior="rigid_body"`` (:mod:`torch_payload.models.prior`) the GP models the
residual about the nominal physics :math:`m(x)`, and the target standardizer is fitted on
the residuals of the training rows:

.. math:: y = m(x) + \sigma_y\, f(\tilde x) + \mu_y, \qquad
          \mu_y, \sigma_y = \mathrm{mean}, \mathrm{std}\,(y_{train} - m(x_{train}))

so an untrained GP (:math:`f = 0`) predicts the physics plus the mean residual. Variances
are the GP's alone (the prior is taken as exact).

**Recalibrated std on held-out runs** (:meth:`GPPredictor.calibrate_std`,
:class:`StdCalibrationAccumulator`). The likelihood noise that the ELBO learns on the
training runs is the scatter *within* those runs; on another run of the same robot the
error is larger (run-to-run differences the inputs do not show: temperature, friction,
the controller's state), and the 2-sigma band covers too little (0.72-0.81 of the samples
of unseen runs of the real UR10e, ``benchmarks/real_ur10e_gp.py``). One factor per output
is fitted on rows never trained on (whole runs: the validation split of ``split: file``)
by quantile recalibration: with :math:`z_n = |y_n - \mu(x_n)| / \sigma(x_n)` (the
predictive std with the observation noise),

.. math:: s_t = \max\Big(1,\ \frac{Q_{0.95}(z_{\cdot t})}{1.96}\Big), \qquad
          \sigma_{t,\mathrm{cal}}(x) = s_t\, \sigma_t(x)

so that 95 % of the held-out residuals fall inside the recalibrated 1.96-sigma band. A
quantile, not the rms of :math:`z`, because the residuals of a run are heavy-tailed (a few
fast reversals carry most of the squared error) and a scale fitted to their rms would
widen the band everywhere for the sake of a few samples. Never below 1: the held-out rows
are one or a few runs, their residuals strongly correlated in time, so a quantile below
1.96 is as likely sampling noise of those few runs as evidence that the training-run noise
is too wide; the band is only widened. The buffer ``variance_scale`` holds
:math:`s_t^2` (a ``state_dict`` / checkpoint carries it; a model saved before it existed
loads with ones) and every variance this class produces is multiplied by it:
:meth:`GPPredictor.predict`, :meth:`GPPredictor.precompute` / :meth:`GPPredictor.fast`
(:attr:`FastSVGP.variance_scale <torch_payload.models.fast.FastSVGP>`), so the serial
predictor and an export too; ``calibrated=False`` gives the model's own.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from statistics import NormalDist
from typing import Any, Final

import torch
from torch import nn

from torch_payload._validation import check_shape
from torch_payload.models._settings import DEFAULT_NOISE_FLOOR, PREDICT_CHUNK_ROWS
from torch_payload.models.fast import FastSVGP
from torch_payload.models.features import (
    FeatureSet,
    FeatureSpec,
    Standardizer,
    input_std_floor,
    resolve_features,
)
from torch_payload.models.prior import (
    CALIBRATION_TERMS,
    DEFAULT_CALIBRATION_TERMS,
    RigidBodyPrior,
    check_prior_features,
)
from torch_payload.models.svgp import MultitaskSVGP

__all__ = [
    "STD_CALIBRATION_QUANTILE",
    "STD_CALIBRATION_TARGET",
    "GPPredictor",
    "StdCalibrationAccumulator",
]

#: The quantile of the held-out |residual| / std that the recalibration puts at
#: :data:`STD_CALIBRATION_TARGET` (module doc).
STD_CALIBRATION_QUANTILE: Final = 0.95
#: Where that quantile of a standard normal lies: Phi^-1((1 + 0.95) / 2) = 1.95996...
STD_CALIBRATION_TARGET: Final = NormalDist().inv_cdf(0.975)
#: The histogram of log10 |residual| / std: from 1e-4 to 1e4 in steps of 1e-3 decades
#: (0.23 % of the value: the quantile's resolution), plus one bin below and one above.
_LOG10_RANGE: Final = (-4.0, 4.0)
_BINS: Final = 8000


class StdCalibrationAccumulator:
    r"""Held-out |residual| / std, per output, over batches; the std scale from them.

    A histogram of :math:`\log_{10} z` (fixed bins, :data:`_BINS` over 1e-4..1e4) rather
    than the values themselves, so that its state has a fixed size and ranks' states add
    (a DDP reduction with ``sum``, as :class:`~torch_payload.models.RegressionAccumulator`'s).
    The quantile is interpolated within its bin (resolution 0.23 % of the scale). Exact
    counts of the rows inside the 2-sigma band, with the model's std and with ``scale``
    times it, ride along.

    Args:
        num_outputs: T.
        scale: ``(T,)`` std scale of the "calibrated" count (default ones).

    Attributes:
        state: ``(T, _BINS + 5)`` float64: the histogram (below, bins, above), then the
            rows, the rows inside the model's 2-sigma band, those inside the scaled one.
    """

    def __init__(self, num_outputs: int, *, scale: torch.Tensor | None = None,
                 device: torch.device | str | None = None) -> None:
        if num_outputs < 1:
            raise ValueError(f"num_outputs: expected >= 1, got {num_outputs}")
        self.state = torch.zeros(num_outputs, _BINS + 5, dtype=torch.float64, device=device)
        self.scale = (torch.ones(num_outputs, dtype=torch.float64) if scale is None
                      else scale.detach().to(torch.float64).cpu().reshape(num_outputs))

    @property
    def num_outputs(self) -> int:
        """T."""
        return int(self.state.shape[0])

    @property
    def rows(self) -> int:
        """Rows added (of the first output; every output gets each finite row)."""
        return int(self.state[0, _BINS + 2])

    @torch.no_grad()
    def update(self, mean: torch.Tensor, var: torch.Tensor, target: torch.Tensor) -> None:
        """Add rows: ``mean, var, target: (*batch, T)``, the model's own (uncalibrated)
        predictive mean and variance (with the observation noise) and the measurement.
        Rows with a non-finite value are left out."""
        t = self.num_outputs
        for name, v in (("mean", mean), ("var", var), ("target", target)):
            check_shape(name, v, (t,))
        r = (target.detach().reshape(-1, t).to(self.state)
             - mean.detach().reshape(-1, t).to(self.state))
        z = r.abs() / var.detach().reshape(-1, t).to(self.state).clamp_min(0).sqrt()
        lo, hi = _LOG10_RANGE
        width = (hi - lo) / _BINS
        scale = self.scale.to(self.state)
        for j in range(t):
            zj = z[:, j]
            zj = zj[~zj.isnan()]
            if zj.numel() == 0:
                continue
            pos = ((zj.log10() - lo) / width).floor()  # z = 0: -inf, below; inf: above
            idx = (pos.nan_to_num(neginf=-1.0, posinf=float(_BINS)).clamp(-1, _BINS) + 1).long()
            self.state[j, : _BINS + 2] += torch.bincount(idx, minlength=_BINS + 2).to(self.state)
            self.state[j, _BINS + 2] += zj.numel()
            self.state[j, _BINS + 3] += (zj <= 2.0).sum()
            self.state[j, _BINS + 4] += (zj <= 2.0 * scale[j]).sum()

    def quantile(self, q: float = STD_CALIBRATION_QUANTILE) -> torch.Tensor:
        """``(T,)`` the ``q`` quantile of |residual| / std of the rows added (clipped to
        1e-4..1e4, the histogram's range); raises ``ValueError`` without rows."""
        if not 0 < q < 1:
            raise ValueError(f"q: expected a quantile in (0, 1), got {q}")
        counts = self.state[:, : _BINS + 2].cpu()
        n = counts.sum(-1)
        if bool((n == 0).any()):
            raise ValueError("calibration: no held-out rows were added")
        lo, hi = _LOG10_RANGE
        width = (hi - lo) / _BINS
        cum = counts.cumsum(-1)
        goal = q * n
        out = torch.empty(self.num_outputs, dtype=torch.float64)
        for j in range(self.num_outputs):
            k = int(torch.searchsorted(cum[j], goal[j]).clamp(max=_BINS + 1))
            if k == 0:
                out[j] = 10.0**lo
            elif k == _BINS + 1:
                out[j] = 10.0**hi
            else:
                before = float(cum[j, k - 1])
                frac = (float(goal[j]) - before) / max(float(counts[j, k]), 1.0)
                out[j] = 10.0 ** (lo + (k - 1 + frac) * width)
        return out

    def std_scale(self) -> torch.Tensor:
        r"""``(T,)`` the std scale of the module doc, :math:`\max(1, Q_{0.95} / 1.96)`."""
        return (self.quantile() / STD_CALIBRATION_TARGET).clamp_min(1.0)

    def within_2sigma(self, *, scaled: bool = False) -> torch.Tensor:
        """``(T,)`` fraction of the rows inside the model's 2-sigma band (``scaled``: inside
        ``scale`` times it); raises ``ValueError`` without rows."""
        rows = self.state[:, _BINS + 2].cpu()
        if bool((rows == 0).any()):
            raise ValueError("calibration: no held-out rows were added")
        return self.state[:, _BINS + 4 if scaled else _BINS + 3].cpu() / rows


def check_calibration_terms(terms: Sequence[str] | None, prior: str) -> tuple[str, ...]:
    """``terms`` as a tuple (``None``: :data:`~torch_payload.models.prior.
    DEFAULT_CALIBRATION_TERMS`), or a ValueError that names the bad one.

    Only ``prior="rigid_body_calibrated"`` fits terms; any other prior refuses them."""
    if terms is None:
        return tuple(DEFAULT_CALIBRATION_TERMS)
    if isinstance(terms, str):
        raise ValueError(f"calibration_terms: expected a list of terms, got the string {terms!r}")
    if prior != "rigid_body_calibrated":
        raise ValueError(f"calibration_terms: given, but prior={prior!r} fits nothing; set"
                         " prior='rigid_body_calibrated' or leave calibration_terms out")
    out = tuple(str(t) for t in terms)
    if unknown := [t for t in out if t not in CALIBRATION_TERMS]:
        raise ValueError(f"calibration_terms: unknown {unknown}; expected some of"
                         f" {list(CALIBRATION_TERMS)}")
    if not out:
        raise ValueError("calibration_terms: expected at least one term, got none")
    return out


class GPPredictor(nn.Module):
    """Standardize inputs, run the SVGP, map the outputs back to physical units.

    Args:
        features: a :class:`FeatureSet`, a preset name (``"effort"``, ``"wrench"``) or a
            mapping of column lists (see :func:`resolve_features`).
        num_inducing: inducing points per output.
        white_noise, noise_floor, natural_gradient, learn_inducing, lengthscale_init:
            passed to :class:`MultitaskSVGP`.
        prior: the GP's mean: ``"none"`` (the study's: a learned constant),
            ``"rigid_body_calibrated"`` (the same physics with friction, rotor inertia and
            gripper fitted to the training rows in :meth:`initialize`) or
            ``"rigid_body"`` (the nominal URDF's physics,
            :class:`~torch_payload.models.prior.RigidBodyPrior`); the latter needs ``q``,
            ``qd`` and ``qdd`` among the inputs and refuses a feature set without them.
        urdf: for ``"rigid_body"``: the robot's URDF (path or XML text). ``None`` leaves
            the prior unbuilt until ``prior.build(urdf)`` or a ``load_state_dict`` (the
            prior's numbers are buffers: a saved model carries them).
        calibration_terms: for ``"rigid_body_calibrated"``: the terms
            :meth:`~torch_payload.models.prior.RigidBodyPrior.calibrate` fits (some of
            :data:`~torch_payload.models.prior.CALIBRATION_TERMS`); ``None``: its default,
            :data:`~torch_payload.models.prior.DEFAULT_CALIBRATION_TERMS`.

    Attributes:
        feature_set: the columns; ``x[..., i]`` is ``feature_set.inputs[i]``.
        x_scaler, y_scaler: the standardizers (buffers in ``state_dict``); ``y_scaler`` is
            over the residuals ``y - prior(x)`` when there is a prior.
        prior: the :class:`~torch_payload.models.prior.RigidBodyPrior`, or ``None``.
        svgp: the GP in standardized units.
    """

    def __init__(
        self,
        features: FeatureSpec | FeatureSet,
        num_inducing: int,
        *,
        white_noise: bool = True,
        noise_floor: float = DEFAULT_NOISE_FLOOR,
        natural_gradient: bool = False,
        learn_inducing: bool = True,
        lengthscale_init: float | None = None,
        prior: str = "none",
        urdf: str | Path | bytes | None = None,
        calibration_terms: Sequence[str] | None = None,
    ) -> None:
        super().__init__()
        self.feature_set = resolve_features(features)
        fs = self.feature_set
        check_prior_features(fs, prior)
        self.calibration_terms = check_calibration_terms(calibration_terms, prior)
        if prior == "none" and urdf is not None:
            raise ValueError(
                "urdf: given, but prior='none' does not use it; set prior='rigid_body'"
            )
        self.prior_name = prior
        self.prior: RigidBodyPrior | None = (
            None if prior == "none" else RigidBodyPrior(fs, urdf)
        )
        self.x_scaler = Standardizer(fs.input_dim, min_std=input_std_floor(fs.inputs))
        self.y_scaler = Standardizer(fs.num_tasks)
        self.svgp = MultitaskSVGP(
            num_inducing, fs.input_dim, fs.num_tasks,
            white_noise=white_noise, noise_floor=noise_floor,
            natural_gradient=natural_gradient, learn_inducing=learn_inducing,
            lengthscale_init=lengthscale_init,
        )
        #: (T,) the squared std scale of the held-out recalibration (module doc), ones
        #: until :meth:`calibrate_std`
        self.variance_scale: torch.Tensor
        self.register_buffer("variance_scale", torch.ones(fs.num_tasks, dtype=torch.float64))
        self._fast_cache: tuple[tuple[Any, ...], FastSVGP] | None = None

    @property
    def std_scale(self) -> torch.Tensor:
        """``(T,)`` the factor of the predictive std, ``sqrt(variance_scale)``."""
        return self.variance_scale.sqrt()

    @property
    def calibrated(self) -> bool:
        """Whether a recalibration widened any output's std (a scale above 1)."""
        return bool((self.variance_scale > 1).any())

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str,
                              *args: Any, **kwargs: Any) -> None:
        # A model saved before the recalibration existed has no scale: its own std (ones).
        key = f"{prefix}variance_scale"
        if key not in state_dict:
            state_dict[key] = torch.ones_like(self.variance_scale)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @property
    def fitted(self) -> bool:
        """Whether both standardizers have been fitted (or loaded), and the prior built."""
        prior_ok = self.prior is None or self.prior.built
        return self.x_scaler.fitted and self.y_scaler.fitted and prior_ok

    def prior_mean(self, x: torch.Tensor) -> torch.Tensor | None:
        """The prior mean ``(*batch, T)`` (float64, targets' units) at ``x: (*batch, D)``
        in physical units, or ``None`` without a prior."""
        return None if self.prior is None else self.prior(x)

    def residual(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """What the GP models: ``y - prior(x)`` (float64), or ``y`` without a prior."""
        m = self.prior_mean(x)
        return y if m is None else y.to(torch.float64) - m

    @torch.no_grad()
    def initialize(self, x: torch.Tensor, y: torch.Tensor, *, seed: int = 0) -> None:
        """Fit the standardizers on training rows and place the inducing points by k-means.

        Args:
            x: ``(N, D)`` training inputs, physical units (columns ``feature_set.inputs``).
            y: ``(N, T)`` training targets, physical units (the target standardizer is
                fitted on ``y - prior(x)`` when there is a prior; a
                ``"rigid_body_calibrated"`` prior is calibrated on them first).
            seed: k-means seed.
        """
        fs = self.feature_set
        check_shape("x", x, (fs.input_dim,))
        check_shape("y", y, (fs.num_tasks,))
        if x.shape[0] != y.shape[0]:
            raise ValueError(
                f"x, y: expected the same number of rows, got {x.shape[0]}, {y.shape[0]}"
            )
        if self.prior is not None:
            self.prior._check_built()
        if self.prior is not None and self.prior_name == "rigid_body_calibrated":
            self.prior.calibrate(x, y, terms=self.calibration_terms)
        self.x_scaler.fit(x)
        self.y_scaler.fit(self.residual(x, y))
        self.svgp.init_inducing_points(self.x_scaler.transform(x.to(self.x_scaler.mean)), seed=seed)

    @torch.no_grad()
    def solve_variational(self, x: torch.Tensor, y: torch.Tensor, *,
                          chunk_rows: int = PREDICT_CHUNK_ROWS) -> float:
        """Set q(u) (and the noise, when learnt) to their closed-form optimum over the rows
        ``x, y`` (physical units, the training rows) for the current kernel and inducing
        points: :meth:`~torch_payload.models.MultitaskSVGP.conjugate_update` of the
        statistics summed in chunks of ``chunk_rows`` (bounded memory). After
        :meth:`initialize` this is a start for gradient training that GPyTorch's (q(u) the
        prior) is not: measured in ``benchmarks/gp.py`` (7,000 rows, 210 inducing points,
        Adam), GPy's held-out RMSE was first reached after 675-900 steps over four
        mini-batch orders, against 1,175-1,325 from the prior. Returns the ELBO per row.
        """
        self._check_fitted()
        xs, ys = self.standardize(x, y)
        assert ys is not None
        svgp = self.svgp
        stats = None
        for i in range(0, len(xs), chunk_rows):
            part = svgp.conjugate_statistics(xs[i:i + chunk_rows], ys[i:i + chunk_rows])
            stats = part if stats is None else stats.add_(part)
        if stats is None:
            raise ValueError("x, y: expected at least one row, got none")
        return svgp.conjugate_update(stats, len(xs))

    def standardize(
        self, x: torch.Tensor, y: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Standardized ``x`` (and ``y``, less the prior) in the SVGP's dtype."""
        dtype = self.svgp.inducing_points.dtype
        xs = self.x_scaler.transform(x.to(self.x_scaler.mean)).to(dtype)
        if y is None:
            return xs, None
        r = self.residual(x, y)
        return xs, self.y_scaler.transform(r.to(self.y_scaler.mean)).to(dtype)

    def elbo(self, x: torch.Tensor, y: torch.Tensor, num_data: int) -> torch.Tensor:
        """ELBO per data point of a mini-batch in physical units (standardized inside).

        ``num_data`` is the size of the whole training set (see :meth:`MultitaskSVGP.elbo`).
        """
        xs, ys = self.standardize(x, y)
        assert ys is not None
        return self.svgp.elbo(xs, ys, num_data)

    def predict(
        self, x: torch.Tensor, *, observation_noise: bool = True, calibrated: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean and variance through GPyTorch (the reference path).

        Args:
            x: ``(*batch, D)`` inputs in physical units, columns ``feature_set.inputs``.
            observation_noise: include the likelihood noise.
            calibrated: multiply the variance by :attr:`variance_scale` (module doc);
                ``False``: the model's own.

        Returns:
            ``mean: (*batch, T)`` in the targets' units, ``var: (*batch, T)`` in units^2.
        """
        self._check_fitted()
        xs, _ = self.standardize(x)
        mean, var = self.svgp.predict(xs, observation_noise=observation_noise)
        mean = self.y_scaler.inverse(mean.to(self.y_scaler.mean))
        m = self.prior_mean(x)
        if m is not None:
            mean = mean + m.to(mean)
        var = self.y_scaler.inverse_variance(var.to(self.y_scaler.mean))
        if calibrated:
            var = var * self.variance_scale.to(var)
        return mean, var

    def predict_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Predictive mean ``(*batch, T)`` through GPyTorch (see :meth:`predict`)."""
        return self.predict(x, observation_noise=False)[0]

    def precompute(
        self,
        *,
        variance: bool = True,
        dtype: torch.dtype = torch.float64,
        calibrated: bool = True,
        variance_rank: int | None = None,
    ) -> FastSVGP:
        """A frozen fast predictor in physical units (standardizers and prior folded in).

        See :class:`~torch_payload.models.fast.FastSVGP`. It carries ``feature_set``, a
        copy of the prior and, with ``calibrated``, :attr:`variance_scale` (its
        ``variance_scale``; otherwise ones). ``variance_rank``: its low-rank variance.
        """
        self._check_fitted()
        return FastSVGP.from_svgp(
            self.svgp, variance=variance, dtype=dtype,
            x_mean=self.x_scaler.mean, x_std=self.x_scaler.std,
            y_mean=self.y_scaler.mean, y_std=self.y_scaler.std,
            feature_set=self.feature_set, prior=self.prior, variance_rank=variance_rank,
            variance_scale=self.variance_scale if calibrated else None,
        )

    def fast(self, *, variance: bool = True, calibrated: bool = True) -> FastSVGP:
        """:meth:`precompute` (float64), cached until a parameter or buffer changes.

        The cache key holds every tensor's in-place version counter, dtype and device, so
        an optimizer step, a ``load_state_dict``, a recalibration or a move invalidates it.
        """
        key = self._state_key(variance, calibrated)
        if self._fast_cache is None or self._fast_cache[0] != key:
            fast = self.precompute(variance=variance, calibrated=calibrated)
            # Keyed after building: a first precompute initialises q(u), a change in itself.
            self._fast_cache = (self._state_key(variance, calibrated), fast)
        return self._fast_cache[1]

    def _state_key(self, variance: bool, calibrated: bool = True) -> tuple[Any, ...]:
        tensors = (*self.parameters(), *self.buffers())
        return (variance, calibrated,
                *((id(t), t._version, t.dtype, t.device) for t in tensors))

    @torch.no_grad()
    def set_std_scale(self, scale: torch.Tensor) -> None:
        """Set the std scale ``(T,)`` (> 0; :attr:`variance_scale` is its square)."""
        s = torch.as_tensor(scale, dtype=torch.float64).reshape(-1)
        if s.shape[0] != self.feature_set.num_tasks or not bool((s > 0).all()) or not bool(
                torch.isfinite(s).all()):
            raise ValueError(
                f"scale: expected {self.feature_set.num_tasks} finite values > 0, got"
                f" {s.tolist()}"
            )
        self.variance_scale.copy_(s.to(self.variance_scale).square())

    def calibration_accumulator(self) -> StdCalibrationAccumulator:
        """An empty :class:`StdCalibrationAccumulator` whose scaled count uses this
        model's current std scale."""
        return StdCalibrationAccumulator(self.feature_set.num_tasks, scale=self.std_scale)

    @torch.no_grad()
    def calibrate_std(
        self, x: torch.Tensor, y: torch.Tensor, *, chunk_rows: int = PREDICT_CHUNK_ROWS
    ) -> torch.Tensor:
        """Fit :attr:`variance_scale` on held-out rows (module doc) and return the std
        scale ``(T,)``.

        Args:
            x: ``(N, D)`` inputs, y: ``(N, T)`` measured targets, physical units: rows the
                model was never trained on, best whole runs (the validation split).
            chunk_rows: rows per fast-path call (memory ~ rows x T x M).

        The residuals are against the model's own std (``calibrated=False``), so a second
        call on the same rows gives the same scale.
        """
        fs = self.feature_set
        check_shape("x", x, (fs.input_dim,))
        check_shape("y", y, (fs.num_tasks,))
        acc = self.calibration_accumulator()
        fast = self.fast(variance=True, calibrated=False)
        for start in range(0, x.shape[0], chunk_rows):
            mean, var = fast.predict(x[start : start + chunk_rows])
            acc.update(mean, var, y[start : start + chunk_rows])
        scale = acc.std_scale()
        self.set_std_scale(scale)
        return scale

    def _check_fitted(self) -> None:
        if self.prior is not None and not self.prior.built:
            raise RuntimeError(
                "GPPredictor: the rigid_body prior is not built; pass urdf=..., call"
                " prior.build(urdf), or load a trained state_dict / checkpoint"
            )
        if not self.fitted:
            raise RuntimeError(
                "GPPredictor: the standardizers are not fitted; call initialize(x, y) on the"
                " training rows, or load a trained state_dict / checkpoint"
            )
