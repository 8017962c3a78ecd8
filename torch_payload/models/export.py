r"""The serial predictor as one deployable file: TorchScript, mean and variance, no training stack.

    from torch_payload.models import SerialPredictor
    from torch_payload.models.export import load_predictor

    SerialPredictor.from_checkpoints("effort.ckpt", "wrench.ckpt").export("predictor.pt")
    # on the robot (torch only; no Lightning, GPyTorch or linear_operator needed):
    predictor = load_predictor("predictor.pt")
    out = predictor(sensors)            # sensors: (*batch, 30) or (30,), SENSOR_COLUMNS order
    out.isolated, out.wrench_var        # (*batch, 6) [N, N m] / [N^2, (N m)^2], MF

or ``torch-payload export --effort-ckpt E --wrench-ckpt W --out predictor.pt [--rank R]``.

What is in the file: both models' :class:`~torch_payload.models.fast.FastSVGP` buffers
(standardizers, inducing points, :math:`\alpha`) with their variance factors and, for a
model with a physics prior, that prior traced to a graph, with a forward that runs effort
GP -> wrench GP -> measured minus predicted wrench (:mod:`torch_payload.models.serial`),
and a JSON record (``torch_payload.json``: columns, feature sets, units, frame, ranks,
bounds, versions). The mean is the fast path's exactly (same formula, float64).

**The variance** (``rank``; ``None``: the exact O(M^2) form, T M^2 float64 numbers per
model). At M = 2,100 the exact quadratic form :math:`k^T A_t k` is 6 x 35 MB of memory
traffic per model and sample; what fits a 2 ms budget on one thread is a low rank of the
change of the inducing outputs' covariance :math:`\Delta_t = L_t (S_t - I) L_t^T`
(:mod:`torch_payload.models.fast`), kept here in a form that never reports a std below
the exact one (but for the float32 rounding of the factors, :data:`VARIANCE_RTOL`):

.. math::

    \sigma^2_{t,r}(x) = s_t + \epsilon + \sum_{j \le r} \mathrm{sign}(\gamma_j)
    \big(f_j^T \tilde k_t(x)\big)^2 + \mu_{+,t}\, s_t \;+\ \sigma^2_{n,t}

with :math:`f_j = s_t \sqrt{|\gamma_j|} K^{-1} h_j` for the r eigenpairs of largest
:math:`|\gamma_j|` (:func:`truncated_variance`). Of the dropped eigenvalues the negative
ones only lower the variance, so dropping them over-reports; the positive ones are
bounded by :math:`\mu_{+,t} s_t`, :math:`\mu_+` the largest eigenvalue of
:math:`L^{-1} \Delta_+ L^{-T}` (zero when :math:`S_t \preceq I`, which the closed-form
q(u) always is, so there the rank-r variance alone is the bound). The factors are float32
(half the traffic of float64; the mean stays float64) and all outputs go through one
batched product. Times ``y_std^2`` and :attr:`FastSVGP.variance_scale
<torch_payload.models.fast.FastSVGP>` (a std recalibration; ones where absent), bound
included. How far above the exact std this lies (the price of the rank) is measured by
``benchmarks/predictor_latency.py`` on a trained GP; :func:`export_serial` checks the
bound on probe rows against the exact variance.

**Why TorchScript** (``torch.jit.script``) and not ``torch.export``: one file that
``torch.jit.load`` (Python) or ``torch::jit::load`` (C++, a controller process) runs
without any Python source of this package; any batch size without declaring dynamic
shapes; extra files for the record; and a per-call overhead of a few microseconds per
operator, where an exported program's ``module()`` runs as Python. (TorchScript is in
maintenance in recent torch releases; the forward is plain tensor code, so moving it to
``torch.export`` later changes this module only.)

**Threads.** One sample is too little work for several threads (:mod:`~torch_payload.
models.fast`); TorchScript has no operator that sets torch's thread count, so the loader
does it: :class:`DeployedPredictor` runs a call of at most
:data:`~torch_payload.models.fast.SINGLE_THREAD_MAX_ROWS` rows on one thread and restores
the previous count. A file loaded with plain ``torch.jit.load`` is the same model, with
the caller's thread setting.

**In memory.** :func:`deploy_serial` builds the same scripted module and record without
touching the disk (what :func:`export_serial` then saves; the file's code, buffers and
record are what they were before this entry point existed, only its debug records, the
source line numbers TorchScript keeps, move with this file's lines), and :func:`deploy_gp`
one GP's part alone (an effort model without a wrench model: ``torch-payload replay``);
both run the export's own checks.

Importing this module imports neither Lightning nor GPyTorch (:func:`export_serial` does,
through the models it is given).
"""

# No ``from __future__ import annotations`` here: TorchScript reads the classes' attribute
# annotations at run time and refuses them as strings.
import json
import os
import secrets
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import torch
from torch import nn

from torch_payload.datasets import COLUMN_UNITS, WRENCH_COLUMNS
from torch_payload.models.fast import SINGLE_THREAD_MAX_ROWS, FastSVGP, threads_for_rows
from torch_payload.models.serial import WRENCH_FRAME, WrenchPrediction

if TYPE_CHECKING:
    from torch_payload.models.serial import SerialPredictor

__all__ = [
    "DEFAULT_RANK",
    "FORMAT",
    "METADATA_FILE",
    "VARIANCE_RTOL",
    "DeployedGP",
    "DeployedPredictor",
    "RowGP",
    "delta_eigh",
    "deploy_gp",
    "deploy_serial",
    "exact_variance",
    "export_serial",
    "load_predictor",
    "posterior_parts",
    "truncated_variance",
]

#: Default variance rank per output: a latency budget (r x M float32 numbers per output
#: read per sample; 32 keeps both models' factors at 3.2 MB, less than the mean's own
#: inducing points), not an accuracy guarantee: the reported std is never below the exact
#: one, and ``benchmarks/predictor_latency.py`` measures how far above it lies per rank
#: (``rank=None`` is exact).
DEFAULT_RANK: Final = 32

#: Relative rounding of the bounded variance against the exact one that the export's own
#: check allows below 1 (float32 factors: a dot product of M terms rounds to ~sqrt(M) 2^-24
#: of its size; the benchmark measures the actual ratio).
VARIANCE_RTOL: Final = 1e-5

#: Name of the JSON record inside the file.
METADATA_FILE: Final = "torch_payload.json"

#: ``format`` field of the record; a loader refuses any other.
FORMAT: Final = "torch_payload.serial_predictor/1"


@contextmanager
def _quiet_deprecation() -> Iterator[None]:
    """Silence torch's DeprecationWarning of ``torch.jit`` inside the block (the choice of
    TorchScript is the module doc's; a user of the file should not see it on every load)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.", category=DeprecationWarning)
        yield


class _NoPrior(nn.Module):
    """The zero prior mean of a GP without physics (so both GPs have the same shape)."""

    def __init__(self, num_tasks: int) -> None:
        super().__init__()
        self.num_tasks = num_tasks

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[0], self.num_tasks, dtype=torch.float64, device=x.device)


class _ScriptGP(nn.Module):
    """One GP's prediction as scriptable code: ``x: (N, D)`` physical units -> mean,
    variance ``(N, T)`` (an empty variance when not asked for).

    The mean is :meth:`FastSVGP.predict_mean
    <torch_payload.models.fast.FastSVGP.predict_mean>` operation for operation (float64).
    The variance is the exact quadratic form (``var_matrix``, float64) or the bounded
    low-rank one of the module doc: ``var_factor`` (T, M, r) in float32, one batched
    product for all outputs, ``var_sign`` the signs of the kept eigenvalues and
    ``var_bound`` the bound on the truncated part, added; both forms are multiplied by
    ``var_scale`` (the target's variance times :attr:`FastSVGP.variance_scale`)."""

    x_shift: torch.Tensor
    x_scale: torch.Tensor
    z_scaled: torch.Tensor
    z_sqnorm: torch.Tensor
    alpha: torch.Tensor
    constant: torch.Tensor
    prior_var: torch.Tensor
    noise: torch.Tensor
    y_mean: torch.Tensor
    y_std: torch.Tensor
    var_matrix: torch.Tensor
    var_factor: torch.Tensor
    var_sign: torch.Tensor
    var_bound: torch.Tensor
    var_scale: torch.Tensor

    def __init__(self, fast: FastSVGP, variance: "_Variance", prior: nn.Module) -> None:
        super().__init__()
        for name in ("x_shift", "x_scale", "z_scaled", "z_sqnorm", "alpha", "constant",
                     "prior_var", "noise", "y_mean", "y_std"):
            value: torch.Tensor = getattr(fast, name)
            self.register_buffer(name, value.detach().to(torch.float64).cpu().contiguous())
        for name in ("var_matrix", "var_factor", "var_sign", "var_bound"):
            self.register_buffer(name, getattr(variance, name).detach().cpu().contiguous())
        scale = _variance_scale(fast).to(torch.float64) * self.y_std**2
        self.register_buffer("var_scale", scale.contiguous())
        self.exact = variance.rank is None
        self.prior = prior

    def forward(self, x: torch.Tensor, variance: bool) -> tuple[torch.Tensor, torch.Tensor]:
        u = (x.unsqueeze(-2) - self.x_shift) * self.x_scale  # (N, T, D)
        cross = torch.einsum("ntd,tmd->ntm", u, self.z_scaled)
        d2 = (u.pow(2).sum(-1, keepdim=True) - 2.0 * cross + self.z_sqnorm).clamp_min(0.0)
        k = torch.exp(-0.5 * d2)  # (N, T, M)
        mean = self.constant + torch.einsum("ntm,tm->nt", k, self.alpha)
        mean = mean * self.y_std + self.y_mean + self.prior(x)
        if not variance:
            return mean, torch.empty(0, dtype=torch.float64)
        if self.exact:
            kt = k.transpose(0, 1)
            quad = ((kt @ self.var_matrix) * kt).sum(-1).transpose(0, 1)
        else:
            # (T, N, M) @ (T, M, r): one batched float32 product for all outputs
            a = torch.bmm(k.transpose(0, 1).to(self.var_factor.dtype), self.var_factor)
            quad = (a.square() * self.var_sign.unsqueeze(1)).sum(-1).transpose(0, 1)
            quad = quad.to(torch.float64) + self.var_bound
        var = (self.prior_var + quad).clamp_min(0.0) + self.noise
        return mean, var * self.var_scale


class RowGP:
    """One :class:`_ScriptGP`'s prediction for a single row in numpy: the same operations
    (float64 mean, the float32 low-rank or the exact float64 variance), without the
    TorchScript interpreter's per-operation cost (~10 us an operation against numpy's
    ~1 us; a row of M = 256, D = 18, T = 6 is 0.19 ms in TorchScript, ~0.04 ms here). What
    ``live`` runs per sample (:class:`torch_payload.usecases.live.LivePredictor`).

    Built from a scripted GP *without* a physics prior (its prior is added by the caller);
    ``__call__(x: (D,), variance)`` returns ``mean, var``: ``(T,)`` float64 (``var``
    ``None`` without ``variance``).
    """

    def __init__(self, module: Any) -> None:
        if getattr(module.prior, "original_name", type(module.prior).__name__) != "_NoPrior":
            raise ValueError("module: expected a deployed GP without a physics prior (add "
                             "the prior outside), got one with a prior")

        def arr(name: str) -> np.ndarray:
            return getattr(module, name).detach().cpu().numpy().copy()

        self.x_shift, self.x_scale, self.z_scaled = arr("x_shift"), arr("x_scale"), arr(
            "z_scaled")
        self.z_sqnorm, self.alpha, self.constant = arr("z_sqnorm"), arr("alpha"), arr(
            "constant")
        self.y_mean, self.y_std = arr("y_mean"), arr("y_std")
        self.prior_var, self.noise, self.var_scale = arr("prior_var"), arr("noise"), arr(
            "var_scale")
        self.exact = bool(module.exact)
        self.var_matrix = arr("var_matrix")
        self.var_factor, self.var_sign, self.var_bound = (arr("var_factor"), arr("var_sign"),
                                                          arr("var_bound"))

    def __call__(self, x: np.ndarray, variance: bool) -> tuple[np.ndarray, np.ndarray | None]:
        u = (x - self.x_shift) * self.x_scale  # (T, D)
        cross = np.matmul(self.z_scaled, u[:, :, None])[:, :, 0]  # (T, M)
        d2 = np.maximum((u * u).sum(-1, keepdims=True) - 2.0 * cross + self.z_sqnorm, 0.0)
        k = np.exp(-0.5 * d2)
        mean = (self.constant + (k * self.alpha).sum(-1)) * self.y_std + self.y_mean
        if not variance:
            return mean, None
        if self.exact:
            quad = np.einsum("tm,tmn,tn->t", k, self.var_matrix, k)
        else:
            a = np.matmul(k.astype(self.var_factor.dtype)[:, None, :], self.var_factor)[:, 0]
            quad = (a * a * self.var_sign).sum(-1).astype(np.float64) + self.var_bound
        var = (np.maximum(self.prior_var + quad, 0.0) + self.noise) * self.var_scale
        return mean, var


class _ScriptSerial(nn.Module):
    """:meth:`SerialPredictor.forward <torch_payload.models.SerialPredictor.forward>` as
    scriptable code; returns a dict of ``(*batch, 6)`` tensors (``wrench``, ``isolated``,
    ``effort`` and, with ``variance``, ``wrench_var``, ``effort_var``)."""

    effort_index: torch.Tensor
    wrench_from_sensors: torch.Tensor
    wrench_from_effort: torch.Tensor
    measured_index: torch.Tensor

    def __init__(self, serial: "SerialPredictor", effort: _ScriptGP, wrench: _ScriptGP) -> None:
        super().__init__()
        for name in ("effort_index", "wrench_from_sensors", "wrench_from_effort",
                     "measured_index"):
            self.register_buffer(name, getattr(serial, name).detach().cpu().clone())
        self.num_columns = len(serial.columns)
        self.effort = effort
        self.wrench = wrench

    def forward(self, sensors: torch.Tensor, variance: bool = True) -> dict[str, torch.Tensor]:
        c = self.num_columns
        if sensors.dim() < 1 or sensors.shape[-1] != c:
            raise ValueError(
                f"sensors: expected (..., {c}) (the record's columns), got {sensors.shape}"
            )
        batch = list(sensors.shape[:-1])
        s = sensors.reshape(-1, c).to(torch.float64)
        effort, effort_var = self.effort(s[:, self.effort_index], variance)
        from_s = s[:, self.wrench_from_sensors.clamp_min(0)]
        from_e = effort[:, self.wrench_from_effort.clamp_min(0)]
        x_w = torch.where(self.wrench_from_effort >= 0, from_e, from_s)
        wrench, wrench_var = self.wrench(x_w, variance)
        measured = s[:, self.measured_index]
        # list concatenation, not [*batch, 6]: TorchScript has no starred lists
        shape = batch + [6]  # noqa: RUF005
        out = {"wrench": wrench.reshape(shape), "isolated": (measured - wrench).reshape(shape),
               "effort": effort.reshape(batch + [effort.shape[-1]])}  # noqa: RUF005
        if variance:
            out["wrench_var"] = wrench_var.reshape(shape)
            out["effort_var"] = effort_var.reshape(batch + [effort_var.shape[-1]])  # noqa: RUF005
        return out


class DeployedPredictor:
    """A loaded predictor file (:func:`load_predictor`): call it like the
    :class:`~torch_payload.models.SerialPredictor` it was exported from.

    Attributes:
        module: the TorchScript module (``torch.jit.load`` of the file).
        metadata: the file's record (``columns``, ``effort`` / ``wrench`` feature sets and
            ranks, ``units``, ``frame``, ``input_preprocessing``, versions).
        columns: the column order of ``sensors``.
    """

    def __init__(self, module: torch.jit.ScriptModule, metadata: dict[str, Any]) -> None:
        self.module = module
        self.metadata = metadata
        self.columns: tuple[str, ...] = tuple(metadata["columns"])
        #: how the models' inputs are built from a recording (the record's
        #: ``input_preprocessing``: ``kind``, ``cutoff_hz``, ``order``), None where the file
        #: does not say (written before it was recorded, or not from checkpoints)
        self.input_preprocessing: dict[str, Any] | None = metadata.get("input_preprocessing")

    @torch.no_grad()
    def __call__(self, sensors: torch.Tensor, *, variance: bool = True) -> WrenchPrediction:
        """Predict for ``sensors: (*batch, C)`` (physical units, :attr:`columns`; cast to
        float64). A call of one row runs on one thread, the previous count restored.

        Returns:
            a :class:`~torch_payload.models.WrenchPrediction` (float64): the predicted
            gripper-only wrench, the isolated payload wrench [N, N m] (MF), the predicted
            efforts [N m] and, with ``variance``, their predictive variances.

        Raises:
            ValueError: ``sensors`` whose last axis is not ``len(columns)``.
        """
        sensors = torch.as_tensor(sensors)
        c = len(self.columns)
        if sensors.dim() < 1 or sensors.shape[-1] != c:
            raise ValueError(f"sensors: expected (..., {c}) (columns {self.columns[0]}.."
                             f"{self.columns[-1]}), got {tuple(sensors.shape)}")
        with threads_for_rows(sensors.numel() // c):
            out = self.module(sensors, variance)
        return WrenchPrediction(
            wrench=out["wrench"], isolated=out["isolated"], wrench_var=out.get("wrench_var"),
            effort=out["effort"], effort_var=out.get("effort_var"),
        )


def load_predictor(path: str | os.PathLike[str]) -> DeployedPredictor:
    """Load a file written by :func:`export_serial` (on the CPU).

    Raises:
        ValueError: naming ``path``: not a TorchScript file, or not a torch_payload
            predictor (no record, another format).
        FileNotFoundError: no such file.
    """
    text = os.fspath(path)
    if not Path(text).is_file():
        raise FileNotFoundError(2, "no such predictor file; export one with torch-payload"
                                   " export", text)
    extra = {METADATA_FILE: ""}
    try:
        with _quiet_deprecation():
            module = torch.jit.load(text, map_location="cpu", _extra_files=extra)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{text}: not a TorchScript file ({first}); give a file written by"
                         " torch-payload export") from None
    try:
        metadata = json.loads(extra[METADATA_FILE] or "null")
    except json.JSONDecodeError:
        metadata = None
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        found = metadata.get("format") if isinstance(metadata, dict) else "no record"
        raise ValueError(f"{text}: expected a torch_payload predictor ({FORMAT}), found"
                         f" {found}; export it with torch-payload export")
    return DeployedPredictor(module.eval(), metadata)


# ---------------------------------------------------------------------------- export


@dataclass(frozen=True)
class _Variance:
    r"""One model's exported variance (module doc): ``rank`` ``None`` with ``var_matrix``
    ``(T, M, M)`` float64 (exact), or ``rank`` r with ``var_factor`` ``(T, M, r)`` float32,
    ``var_sign`` ``(T, r)`` float32 and ``var_bound`` ``(T,)`` float64, all in standardized
    units with a unit-outputscale kernel row (:math:`\tilde k = k / s`)."""

    rank: int | None
    var_matrix: torch.Tensor
    var_factor: torch.Tensor
    var_sign: torch.Tensor
    var_bound: torch.Tensor
    #: the number of positive eigenvalues dropped, the largest dropped |gamma|
    info: dict[str, Any]
    #: ``(L, S, s)`` of :func:`posterior_parts` for the export's check (not written)
    posterior: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None


def _empty_variance(t: int, m: int) -> dict[str, torch.Tensor]:
    f32, f64 = torch.float32, torch.float64
    return {"var_matrix": torch.zeros(t, 0, 0, dtype=f64),
            "var_factor": torch.zeros(t, m, 0, dtype=f32),
            "var_sign": torch.zeros(t, 0, dtype=f32), "var_bound": torch.zeros(t, dtype=f64)}


def _variance(rank: int | None, parts: dict[str, torch.Tensor], info: dict[str, Any],
              posterior: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None) -> _Variance:
    return _Variance(rank, parts["var_matrix"], parts["var_factor"], parts["var_sign"],
                     parts["var_bound"], info, posterior)


@torch.no_grad()
def posterior_parts(svgp: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r"""``L`` ``(T, M, M)`` (lower Cholesky factor of :math:`K_{ZZ} + \epsilon I`, as
    :meth:`FastSVGP.from_svgp <torch_payload.models.fast.FastSVGP.from_svgp>` builds it),
    the whitened covariance ``S`` ``(T, M, M)`` and the outputscale ``s`` ``(T,)``, float64."""
    from linear_operator.utils.cholesky import psd_safe_cholesky

    strategy = svgp.base_strategy
    m = svgp.num_inducing
    kzz = svgp.covar_module(strategy.inducing_points.detach()).to_dense().detach()
    kzz = kzz + float(strategy.jitter_val) * torch.eye(m, dtype=kzz.dtype, device=kzz.device)
    chol = psd_safe_cholesky(kzz.to(torch.float64)).cpu()
    clear = getattr(strategy, "_clear_cache", None)  # stale q(u) after a natural step
    if callable(clear):
        clear()
    covar = strategy.variational_distribution.covariance_matrix.detach()
    outputscale = svgp.covar_module.outputscale.detach().reshape(-1)
    return chol, covar.to(torch.float64).cpu(), outputscale.to(torch.float64).cpu()


@torch.no_grad()
def delta_eigh(chol: torch.Tensor, whitened_covar: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Eigenvalues ``(T, M)`` (ascending) and eigenvectors ``(T, M, M)`` of
    :math:`\Delta = L (S - I) L^T` (float64), for :func:`truncated_variance`."""
    L = chol.to(torch.float64)
    eye = torch.eye(L.shape[-1], dtype=torch.float64)
    delta = L @ (whitened_covar.to(torch.float64) - eye) @ L.mT
    gamma, h = torch.linalg.eigh(0.5 * (delta + delta.mT))
    return gamma, h


@torch.no_grad()
def truncated_variance(
    chol: torch.Tensor, whitened_covar: torch.Tensor, outputscale: torch.Tensor, rank: int,
    *, eig: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
    r"""The bounded rank-r variance factors of the module doc, per output.

    With :math:`\Delta = L (S - I) L^T = \sum_j \gamma_j h_j h_j^T`, the r eigenpairs of
    largest :math:`|\gamma_j|` are kept as :math:`f_j = s \sqrt{|\gamma_j|}\, K^{-1} h_j`
    (``factor``, for unit-outputscale kernel rows) and :math:`\mathrm{sign}\,\gamma_j`
    (``sign``); of the dropped ones only the positive ones can make the rank-r variance
    too small, by at most

    .. math::

        k^T K^{-1} \Delta_+ K^{-1} k = b^T (L^{-1} \Delta_+ L^{-T}) b
        \le \mu_+ \lVert b \rVert^2 \le \mu_+ s,
        \qquad b = L^{-1} k,\ \mu_+ = \lambda_{\max}(L^{-1} \Delta_+ L^{-T})

    since :math:`\lVert b \rVert^2 = k^T (K_{ZZ} + \epsilon I)^{-1} k \le k(x, x) = s`
    (a Schur complement of the prior covariance of :math:`[f(x), u]`); ``bound`` is
    :math:`\mu_+ s` (0 when no positive eigenvalue is dropped, e.g. whenever
    :math:`S \preceq I`, as the closed-form q(u) always is).

    Args:
        chol: ``(T, M, M)`` lower Cholesky factor :math:`L` of :math:`K_{ZZ} + \epsilon I`.
        whitened_covar: ``(T, M, M)`` whitened variational covariance :math:`S`.
        outputscale: ``(T,)`` :math:`s`.
        rank: r, ``1 <= r <= M``.
        eig: :func:`delta_eigh` of the same ``chol, whitened_covar``, when already
            computed (it is the cost: O(T M^3)).

    Returns:
        ``factor (T, M, r)``, ``sign (T, r)``, ``bound (T,)`` (float64) and a record
        (dropped positive eigenvalues per output, the largest dropped :math:`|\gamma|`).
    """
    L = chol.to(torch.float64)
    T, M, _ = L.shape
    gamma, h = delta_eigh(L, whitened_covar) if eig is None else eig
    order = gamma.abs().argsort(-1, descending=True)  # (T, M)
    keep, drop = order[:, :rank], order[:, rank:]
    g_keep = torch.gather(gamma, -1, keep)
    h_keep = torch.gather(h, -1, keep.unsqueeze(-2).expand(T, M, rank))
    s = outputscale.to(torch.float64).reshape(T, 1, 1)
    factor = torch.cholesky_solve(h_keep, L, upper=False) * g_keep.abs().sqrt().unsqueeze(-2) * s
    bound = torch.zeros(T, dtype=torch.float64)
    dropped_positive = []
    for t in range(T):
        g_drop = gamma[t, drop[t]]
        pos = drop[t][g_drop > 0]
        dropped_positive.append(int(pos.numel()))
        if pos.numel():
            half = torch.linalg.solve_triangular(L[t], h[t][:, pos] * gamma[t, pos].sqrt(),
                                                 upper=False)  # L^-1 H_+ diag(sqrt gamma)
            mu = float(torch.linalg.matrix_norm(half, ord=2)) ** 2
            bound[t] = mu * float(outputscale[t])
    largest_dropped = (torch.gather(gamma, -1, drop).abs().amax(-1) if rank < M
                       else torch.zeros(T, dtype=torch.float64))
    info = {"dropped_positive_eigenvalues": dropped_positive,
            "largest_dropped_abs_eigenvalue": largest_dropped.tolist()}
    return factor, torch.sign(g_keep), bound, info


def _variance_scale(fast: FastSVGP) -> torch.Tensor:
    """:attr:`FastSVGP.variance_scale` ``(T,)`` (a std recalibration), ones where absent."""
    scale = getattr(fast, "variance_scale", None)
    t = fast.num_tasks
    if scale is None:
        return torch.ones(t, dtype=torch.float64)
    scale = torch.as_tensor(scale).detach().to(torch.float64).cpu().reshape(-1)
    if scale.shape != (t,) or not bool((scale > 0).all() and torch.isfinite(scale).all()):
        raise ValueError(f"variance_scale: expected ({t},) positive finite factors, got"
                         f" {scale.tolist()}")
    return scale


def _model_parts(name: str, model: Any, rank: int | None, factor_dtype: torch.dtype
                 ) -> tuple[FastSVGP, _Variance]:
    """The model's mean as a :class:`FastSVGP` and its variance in the exported form."""
    from torch_payload.models.predictor import GPPredictor

    if isinstance(model, GPPredictor):
        m = model.svgp.num_inducing
        if rank is not None and not (isinstance(rank, int) and 1 <= rank <= m):
            raise ValueError(f"rank: {name} has {m} inducing points per output; give a rank"
                             f" in 1..{m}, or None for the exact variance")
        fast = model.precompute(variance=False)  # checks that it is fitted
        chol, covar, outputscale = posterior_parts(model.svgp)
        parts = _empty_variance(fast.num_tasks, m)
        if rank is None:
            eye = torch.eye(m, dtype=torch.float64)
            linv = torch.linalg.solve_triangular(chol, eye.expand_as(chol), upper=False)
            a = linv.mT @ (covar - eye) @ linv
            parts["var_matrix"] = 0.5 * (a + a.mT) * outputscale.reshape(-1, 1, 1) ** 2
            return fast, _variance(rank, parts, {}, (chol, covar, outputscale))
        factor, sign, bound, info = truncated_variance(chol, covar, outputscale, rank)
        parts.update(var_factor=factor.to(factor_dtype), var_sign=sign.to(factor_dtype),
                     var_bound=bound)
        return fast, _variance(rank, parts, info, (chol, covar, outputscale))
    if isinstance(model, FastSVGP):
        if rank is not None or not model.has_variance or model.variance_rank is not None:
            raise ValueError(
                f"{name}: a FastSVGP (variance rank {model.variance_rank}, has_variance"
                f" {model.has_variance}) exports only with its exact variance (rank None):"
                f" a bounded rank-{rank} variance needs the model's q(u); export the"
                " GPPredictor it came from"
            )
        parts = _empty_variance(model.num_tasks, int(model.z_scaled.shape[1]))
        parts["var_matrix"] = model.var_matrix.detach().to(torch.float64).cpu()
        return model, _variance(None, parts, {}, None)
    raise TypeError(f"{name}: expected a GPPredictor or FastSVGP, got {type(model).__name__}")


def _script_prior(name: str, fast: FastSVGP) -> nn.Module:
    """The prior traced to a graph (``_NoPrior`` without one), checked at other batch sizes."""
    if fast.prior is None:
        return _NoPrior(fast.num_tasks)
    g = torch.Generator().manual_seed(0)
    scale = 1.0 / fast.x_scale[0]  # the physical std times the length-scale: a fair spread

    def rows(n: int) -> torch.Tensor:
        z = torch.randn(n, fast.input_dim, generator=g, dtype=torch.float64)
        return fast.x_shift.to(torch.float64) + z * scale.to(torch.float64)

    prior = fast.prior.to(torch.float64).cpu().eval()
    with _quiet_deprecation():
        # Python numbers taken from the prior's buffers become constants: that is intended
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        traced = torch.jit.trace(prior, (rows(2),), check_trace=False)
    for n in (1, 5):
        x = rows(n)
        expected, got = prior(x), traced(x)
        if got.shape != expected.shape or not torch.allclose(got, expected, rtol=1e-12,
                                                             atol=1e-12):
            raise RuntimeError(f"{name}: the traced physics prior differs from the module at"
                               f" {n} row(s); it cannot be exported")
    return traced


def _model_record(fast: FastSVGP, var: _Variance) -> dict[str, Any]:
    """One model's part of the record: features, size, variance form and bound, prior."""
    fs = fast.feature_set
    assert fs is not None
    return {
        "features": fs.to_dict(),
        "num_inducing": int(fast.z_scaled.shape[1]),
        "variance_rank": var.rank,
        "variance": {
            "form": "exact" if var.rank is None else "low_rank_bounded",
            "factor_dtype": None if var.rank is None else "float32",
            # in the targets' units^2 (the bound times the target variance and scale)
            "truncation_bound": (var.var_bound * fast.y_std.to(torch.float64).cpu()**2
                                 * _variance_scale(fast)).tolist(),
            "variance_scale": _variance_scale(fast).tolist(),
            **var.info,
        },
        "prior": type(fast.prior).__name__ if fast.prior is not None else None,
        "targets_units": {c: COLUMN_UNITS[c] for c in fs.targets},
    }


def _record(serial: "SerialPredictor", fasts: list[FastSVGP], variances: list[_Variance]
            ) -> dict[str, Any]:
    import torch_payload

    models = {role: _model_record(fast, var)
              for role, fast, var in zip(("effort", "wrench"), fasts, variances, strict=True)}
    return {
        "format": FORMAT,
        "columns": list(serial.columns),
        "outputs": {"wrench": list(WRENCH_COLUMNS), "isolated": list(WRENCH_COLUMNS)},
        "units": {c: COLUMN_UNITS[c] for c in WRENCH_COLUMNS},
        "frame": WRENCH_FRAME,
        "single_row_threads": 1,
        "single_thread_max_rows": SINGLE_THREAD_MAX_ROWS,
        "effort": models["effort"],
        "wrench": models["wrench"],
        # the sensors the models expect: their inputs built from the recording so (a caller
        # that streams raw samples must build them: InputPreprocessing.stream); None where
        # the predictor was not read from checkpoints that say
        "input_preprocessing": getattr(serial, "input_preprocessing", None),
        "torch": torch.__version__,
        "torch_payload": torch_payload.__version__,
    }


def _probe_sensors(serial: "SerialPredictor", fasts: list[FastSVGP], n: int) -> torch.Tensor:
    """``n`` rows of sensors around the training inputs (each model's standardizer), for
    the check of the scripted module against the fast path."""
    g = torch.Generator().manual_seed(1)
    s = torch.zeros(n, len(serial.columns), dtype=torch.float64)
    for fast, index in ((fasts[1], serial.wrench_from_sensors), (fasts[0], serial.effort_index)):
        scale = 1.0 / fast.x_scale[0].to(torch.float64)
        x = fast.x_shift.to(torch.float64) + scale * torch.randn(
            n, fast.input_dim, generator=g, dtype=torch.float64)
        for j, col in enumerate(index.tolist()):
            if col >= 0:
                s[:, col] = x[:, j]
    return s


def _check_factor_dtype(factor_dtype: torch.dtype) -> None:
    if factor_dtype not in (torch.float32, torch.float64):
        raise ValueError(f"factor_dtype: expected torch.float32 or torch.float64, got"
                         f" {factor_dtype}")


def _script_serial(serial: "SerialPredictor", rank: int | None, factor_dtype: torch.dtype
                   ) -> tuple[torch.jit.ScriptModule, str]:
    """The checked scripted module of ``serial`` and its JSON record (what the file holds)."""
    names = ("effort_model", "wrench_model")
    _check_factor_dtype(factor_dtype)
    parts = [_model_parts(n, m, rank, factor_dtype)
             for n, m in zip(names, (serial.effort_model, serial.wrench_model), strict=True)]
    fasts = [f for f, _ in parts]
    variances = [v for _, v in parts]
    gps = [_ScriptGP(f, v, _script_prior(n, f))
           for n, (f, v) in zip(names, parts, strict=True)]
    with _quiet_deprecation():
        module = torch.jit.script(_ScriptSerial(serial, gps[0], gps[1]).eval())
    _check(serial, parts, module)
    return module, json.dumps(_record(serial, fasts, variances), indent=1, sort_keys=True)


@torch.no_grad()
def deploy_serial(
    serial: "SerialPredictor",
    *,
    rank: int | None = DEFAULT_RANK,
    factor_dtype: torch.dtype = torch.float32,
) -> DeployedPredictor:
    """The predictor that :func:`export_serial` writes, in memory: the same scripted module
    (built, checked against the fast path and the exact variance on probe rows) and the
    same record, nothing written to disk.

    Args:
        serial, rank, factor_dtype: as :func:`export_serial`.

    Returns:
        a :class:`DeployedPredictor` that predicts as the loaded file would (same module,
        same buffers; ``tests/usecases/test_deploy_in_memory.py`` checks them equal).

    Raises:
        ValueError, RuntimeError: as :func:`export_serial` (but for the path checks).
    """
    module, record = _script_serial(serial, rank, factor_dtype)
    return DeployedPredictor(module, json.loads(record))


class DeployedGP:
    """One GP's deployed part (:func:`deploy_gp`), in memory: the scripted module of the
    export's effort or wrench model alone.

    Attributes:
        module: TorchScript, ``module(x, variance) -> (mean, var)``: ``x: (N, D)`` float64
            in physical units (columns ``feature_set.inputs``), ``mean: (N, T)`` in the
            targets' units, ``var: (N, T)`` (units^2, observation noise and the std's
            recalibration included; an empty tensor when ``variance`` is false).
        metadata: the model's record (``features``, ``num_inducing``, ``variance_rank``,
            ``variance``, ``prior``, ``targets_units``), as in an exported file's record.
        feature_set: the model's columns.
    """

    def __init__(self, module: torch.jit.ScriptModule, metadata: dict[str, Any],
                 feature_set: Any) -> None:
        self.module = module
        self.metadata = metadata
        self.feature_set = feature_set

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, *, variance: bool = True
                 ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Mean and variance ``(*batch, T)`` at ``x: (*batch, D)`` (cast to float64); a
        call of one row runs on one thread, the previous count restored. The variance is
        ``None`` without ``variance``."""
        d, t = self.feature_set.input_dim, self.feature_set.num_tasks
        x = torch.as_tensor(x)
        if x.dim() < 1 or x.shape[-1] != d:
            raise ValueError(f"x: expected (..., {d}) (the columns {self.feature_set.inputs[0]}"
                             f"..{self.feature_set.inputs[-1]}), got {tuple(x.shape)}")
        batch = x.shape[:-1]
        flat = x.reshape(-1, d).to(torch.float64)
        with threads_for_rows(flat.shape[0]):
            mean, var = self.module(flat, variance)
        return mean.reshape(*batch, t), (var.reshape(*batch, t) if variance else None)


@torch.no_grad()
def deploy_gp(
    model: Any,
    *,
    rank: int | None = DEFAULT_RANK,
    factor_dtype: torch.dtype = torch.float32,
    name: str = "model",
) -> DeployedGP:
    """One GP as :func:`export_serial` deploys each of its two, in memory: the mean the
    fast path's (float64), the variance exact (``rank=None``) or the bounded rank-r float32
    form of the module doc (never below the exact one), a physics prior traced into the
    graph; checked on probe rows as the export checks its file.

    Args:
        model: a fitted :class:`~torch_payload.models.GPPredictor` (e.g. ``EffortGP.gp``),
            or, for the exact variance only, a :class:`~torch_payload.models.fast.FastSVGP`
            built with the exact variance and a feature set.
        rank: variance rank per output, ``1..M``, or ``None`` (exact).
        factor_dtype: dtype of the low-rank factors (float32 or float64).
        name: the model's name in messages.

    Returns:
        a :class:`DeployedGP`.

    Raises:
        ValueError: a rank out of range, a FastSVGP asked for a low rank, a bad
            ``factor_dtype``, a model without a feature set.
        RuntimeError: the scripted module does not reproduce the fast path (a bug).
    """
    _check_factor_dtype(factor_dtype)
    fast, var = _model_parts(name, model, rank, factor_dtype)
    if fast.feature_set is None:
        raise ValueError(f"{name}: the model has no feature set (its columns); build it from"
                         " a GPPredictor")
    gp = _ScriptGP(fast, var, _script_prior(name, fast))
    with _quiet_deprecation():
        module = torch.jit.script(gp.eval())
    _check_gp(name, fast, var, module)
    return DeployedGP(module, _model_record(fast, var), fast.feature_set)


def _check_gp(name: str, fast: FastSVGP, var: _Variance, module: torch.jit.ScriptModule
              ) -> None:
    """:func:`deploy_gp`'s module against the fast path's mean and the exact variance on
    probe rows around the training inputs (as :func:`_check` does for the serial file)."""
    g = torch.Generator().manual_seed(1)
    scale = 1.0 / fast.x_scale[0].to(torch.float64)
    x = fast.x_shift.to(torch.float64) + scale * torch.randn(
        4, fast.input_dim, generator=g, dtype=torch.float64)
    mean, got = module(x, True)
    want = fast.predict_mean(x)
    if not torch.allclose(mean, want.to(mean), rtol=1e-9, atol=1e-12):
        raise RuntimeError(f"{name}: the scripted mean differs from the fast path by"
                           f" {float((mean - want).abs().max()):.3g}; this is a bug")
    _check_variance(name, got, exact_variance(fast, var, x, var.posterior), var.rank)


def _check_variance(name: str, got: torch.Tensor, exact: torch.Tensor, rank: int | None
                    ) -> None:
    """The scripted variance ``got`` against the ``exact`` one: equal for an exact export,
    never below it for a bounded one."""
    ratio = got / exact
    # exact: float64 rounding only; bounded: the factors' rounding (VARIANCE_RTOL)
    low = 1 - (1e-9 if rank is None else VARIANCE_RTOL)
    if not bool((ratio >= low).all()) or (rank is None and not bool((ratio <= 2 - low).all())):
        raise RuntimeError(f"export: the scripted {name} is off the exact variance by a"
                           f" factor {float(ratio.min()):.6g}..{float(ratio.max()):.6g};"
                           " this is a bug")


@torch.no_grad()
def export_serial(
    serial: "SerialPredictor",
    path: str | os.PathLike[str],
    *,
    rank: int | None = DEFAULT_RANK,
    factor_dtype: torch.dtype = torch.float32,
) -> Path:
    """Write ``serial`` as one TorchScript file (module doc), atomically.

    Args:
        serial: a serial predictor of two :class:`~torch_payload.models.GPPredictor`
            (e.g. :meth:`SerialPredictor.from_checkpoints
            <torch_payload.models.SerialPredictor.from_checkpoints>`), or, for the exact
            variance only, of two :class:`~torch_payload.models.fast.FastSVGP` built with
            the exact variance.
        path: the file to write (its folder must exist); written to a temporary name in
            the same folder and renamed, so a reader sees the old file or the whole new one.
        rank: variance rank per output (``1..M`` of each model; the bounded low-rank form
            of the module doc), or ``None`` for the exact variance (T M^2 numbers per
            model in the file, O(M^2) per sample).
        factor_dtype: dtype of the low-rank factors (float32: half the memory traffic of
            float64, the latency budget's choice; float64 is there to measure the
            difference).

    Returns:
        ``path``.

    Raises:
        ValueError: a rank out of range, a folder that does not exist, a ``path`` that is
            a folder, a low rank asked of a FastSVGP, a ``variance_scale`` that is not
            ``(T,)`` positive.
        RuntimeError: the scripted module does not reproduce the fast path's mean, or its
            variance is below the exact one (a bug).
    """
    target = Path(path)
    if target.is_dir():
        raise ValueError(f"{target}: is a folder; give a file path such as"
                         f" {str(target / 'predictor.pt')!r}")
    if not target.parent.is_dir():
        raise ValueError(f"{target}: folder {str(target.parent)!r} does not exist; create it"
                         " first")
    module, record = _script_serial(serial, rank, factor_dtype)
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        with _quiet_deprecation():
            torch.jit.save(module, str(tmp), _extra_files={METADATA_FILE: record})
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def _unit_kernel_rows(fast: FastSVGP, x: torch.Tensor) -> torch.Tensor:
    """``k(x, Z_t) / s_t`` ``(N, T, M)`` float64 for ``x: (N, D)`` physical units."""
    f64 = torch.float64
    u = (x.unsqueeze(-2) - fast.x_shift.to(f64)) * fast.x_scale.to(f64)  # (N, T, D)
    z = fast.z_scaled.to(f64)
    d2 = (u.unsqueeze(-2) - z).pow(2).sum(-1)  # (N, T, M), the direct form
    return torch.exp(-0.5 * d2)


def exact_variance(fast: FastSVGP, variance: _Variance | None, x: torch.Tensor,
                   parts: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
                   ) -> torch.Tensor:
    r"""The exact predictive variance ``(N, T)`` of y (observation noise and
    ``variance_scale`` included) at ``x: (N, D)``, O(M^2) per row and output:
    :math:`s + \epsilon + b^T (S - I) b + \sigma^2_n` with :math:`b = L^{-1} k(x, Z)`
    from ``parts = (L, S, s)`` (:func:`posterior_parts`), or from ``variance.var_matrix``
    of an exact export."""
    k = _unit_kernel_rows(fast, x).transpose(0, 1)  # (T, N, M)
    if parts is not None:
        chol, covar, outputscale = parts
        b = torch.linalg.solve_triangular(chol, (k * outputscale.reshape(-1, 1, 1)).mT,
                                          upper=False)  # (T, M, N)
        eye = torch.eye(chol.shape[-1], dtype=torch.float64)
        quad = (b * ((covar - eye) @ b)).sum(-2)  # (T, N)
    else:
        assert variance is not None and variance.rank is None
        quad = ((k @ variance.var_matrix) * k).sum(-1)
    f64 = torch.float64
    var = (fast.prior_var.to(f64).unsqueeze(-1) + quad).clamp_min(0.0) + fast.noise.to(
        f64).unsqueeze(-1)
    return (var * (fast.y_std.to(f64) ** 2 * _variance_scale(fast)).unsqueeze(-1)).T


def _check(serial: "SerialPredictor", parts: list[tuple[FastSVGP, _Variance]],
           module: torch.jit.ScriptModule) -> None:
    """The scripted module's mean against the same models' fast path, and its variance
    against the exact one (equal for an exact export; never below it for a bounded one),
    on probe rows."""
    from torch_payload.models.serial import SerialPredictor

    fasts = [f for f, _ in parts]
    reference = SerialPredictor(fasts[0], fasts[1], columns=serial.columns)
    s = _probe_sensors(serial, fasts, 4)
    want = reference(s, variance=False)
    got = module(s, True)
    for name, a, b in (("wrench", got["wrench"], want.wrench),
                       ("effort", got["effort"], want.effort)):
        # same formula, same float64 operations: any difference is rounding (~1e-15)
        if not torch.allclose(a, b.to(a), rtol=1e-9, atol=1e-12):
            raise RuntimeError(f"export: the scripted {name} differs from the fast path by"
                               f" {float((a - b).abs().max()):.3g}; this is a bug")
    x_e = s[:, serial.effort_index]
    x_w = serial.wrench_inputs(s, got["effort"])
    for name, x, (fast, var), key in (("effort_var", x_e, parts[0], "effort_var"),
                                      ("wrench_var", x_w, parts[1], "wrench_var")):
        _check_variance(name, got[key], exact_variance(fast, var, x, var.posterior), var.rank)
