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
(standardizers, inducing points, :math:`\alpha`, the variance factor) and, for a model with
a physics prior, that prior traced to a graph, with a forward that runs effort GP ->
wrench GP -> measured minus predicted wrench (:mod:`torch_payload.models.serial`) on
float64, and a JSON record (``torch_payload.json``: columns, feature sets, units, frame,
ranks, versions). The mean is the fast path's exactly (same formula, float64). The
variance is the rank-r form of :mod:`torch_payload.models.fast` (``rank``; ``None``: the
exact O(M^2) one): at M = 2,100 only a rank of a few dozen per output fits a 2 ms budget
on one thread, and the std's error at that rank is measured by
``benchmarks/predictor_latency.py``, not assumed small.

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
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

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
    "DeployedPredictor",
    "export_serial",
    "load_predictor",
]

#: Default variance rank per output: a latency budget (rank x inducing points a product
#: per output), not an accuracy guarantee; ``benchmarks/predictor_latency.py`` measures the
#: one-sample latency and the std's error against the exact variance at each rank (the
#: error can be tens of percent where the data made the std small; ``rank=None`` is exact).
DEFAULT_RANK: Final = 64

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
    """:meth:`FastSVGP.predict <torch_payload.models.fast.FastSVGP.predict>` as scriptable
    code (the same formula, operation for operation): ``x: (N, D)`` physical units ->
    mean, variance ``(N, T)`` (an empty variance when not asked for)."""

    x_shift: torch.Tensor
    x_scale: torch.Tensor
    z_scaled: torch.Tensor
    z_sqnorm: torch.Tensor
    alpha: torch.Tensor
    constant: torch.Tensor
    prior_var: torch.Tensor
    noise: torch.Tensor
    var_matrix: torch.Tensor
    var_factor: torch.Tensor
    var_weight: torch.Tensor
    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(self, fast: FastSVGP, prior: nn.Module) -> None:
        super().__init__()
        for name in ("x_shift", "x_scale", "z_scaled", "z_sqnorm", "alpha", "constant",
                     "prior_var", "noise", "var_matrix", "var_factor", "var_weight", "y_mean",
                     "y_std"):
            value: torch.Tensor = getattr(fast, name)
            self.register_buffer(name, value.detach().to(torch.float64).cpu().contiguous())
        self.exact = fast.variance_rank is None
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
            a = torch.einsum("ntm,tmr->ntr", k, self.var_factor)
            quad = (a.square() * self.var_weight).sum(-1)
        var = (self.prior_var + quad).clamp_min(0.0) + self.noise
        return mean, var * self.y_std**2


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
            ranks, ``units``, ``frame``, versions).
        columns: the column order of ``sensors``.
    """

    def __init__(self, module: torch.jit.ScriptModule, metadata: dict[str, Any]) -> None:
        self.module = module
        self.metadata = metadata
        self.columns: tuple[str, ...] = tuple(metadata["columns"])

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


def _fast_model(name: str, model: Any, rank: int | None) -> FastSVGP:
    """The model's :class:`FastSVGP` with the variance asked for."""
    from torch_payload.models.predictor import GPPredictor

    if isinstance(model, GPPredictor):
        m = model.svgp.num_inducing
        if rank is not None and not 1 <= rank <= m:
            raise ValueError(f"rank: {name} has {m} inducing points per output; give a rank"
                             f" in 1..{m}, or None for the exact variance")
        model._check_fitted()
        return FastSVGP.from_svgp(
            model.svgp, variance=True, variance_rank=rank,
            x_mean=model.x_scaler.mean, x_std=model.x_scaler.std,
            y_mean=model.y_scaler.mean, y_std=model.y_scaler.std,
            feature_set=model.feature_set, prior=model.prior,
        )
    if isinstance(model, FastSVGP):
        if not model.has_variance or model.variance_rank != rank:
            raise ValueError(
                f"{name}: a FastSVGP with variance rank {model.variance_rank} (has_variance"
                f" {model.has_variance}), but rank {rank} was asked for; export the"
                " GPPredictor it came from"
            )
        return model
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


def _record(serial: "SerialPredictor", fasts: list[FastSVGP]) -> dict[str, Any]:
    import torch_payload

    models = {}
    for role, fast in zip(("effort", "wrench"), fasts, strict=True):
        fs = fast.feature_set
        assert fs is not None
        models[role] = {
            "features": fs.to_dict(),
            "num_inducing": int(fast.z_scaled.shape[1]),
            "variance_rank": fast.variance_rank,
            "prior": type(fast.prior).__name__ if fast.prior is not None else None,
        }
        models[role]["targets_units"] = {c: COLUMN_UNITS[c] for c in fs.targets}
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


@torch.no_grad()
def export_serial(
    serial: "SerialPredictor",
    path: str | os.PathLike[str],
    *,
    rank: int | None = DEFAULT_RANK,
) -> Path:
    """Write ``serial`` as one TorchScript file (module doc), atomically.

    Args:
        serial: a serial predictor of two :class:`~torch_payload.models.GPPredictor`
            (e.g. :meth:`SerialPredictor.from_checkpoints
            <torch_payload.models.SerialPredictor.from_checkpoints>`), or of two
            :class:`~torch_payload.models.fast.FastSVGP` built with ``variance_rank=rank``.
        path: the file to write (its folder must exist); written to a temporary name in
            the same folder and renamed, so a reader sees the old file or the whole new one.
        rank: variance rank per output (``1..M`` of each model), or ``None`` for the exact
            variance (T M^2 numbers per model in the file, O(M^2) per sample).

    Returns:
        ``path``.

    Raises:
        ValueError: a rank out of range, a folder that does not exist, a ``path`` that is
            a folder.
        RuntimeError: the scripted module does not reproduce the fast path (a bug).
    """
    target = Path(path)
    if target.is_dir():
        raise ValueError(f"{target}: is a folder; give a file path such as"
                         f" {str(target / 'predictor.pt')!r}")
    if not target.parent.is_dir():
        raise ValueError(f"{target}: folder {str(target.parent)!r} does not exist; create it"
                         " first")
    fasts = [_fast_model("effort_model", serial.effort_model, rank),
             _fast_model("wrench_model", serial.wrench_model, rank)]
    gps = [_ScriptGP(f, _script_prior(n, f))
           for n, f in zip(("effort_model", "wrench_model"), fasts, strict=True)]
    with _quiet_deprecation():
        module = torch.jit.script(_ScriptSerial(serial, gps[0], gps[1]).eval())
    _check(serial, fasts, module)
    record = json.dumps(_record(serial, fasts), indent=1, sort_keys=True)
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        with _quiet_deprecation():
            torch.jit.save(module, str(tmp), _extra_files={METADATA_FILE: record})
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def _check(serial: "SerialPredictor", fasts: list[FastSVGP], module: torch.jit.ScriptModule
           ) -> None:
    """The scripted module against the same models' fast path on probe rows."""
    from torch_payload.models.serial import SerialPredictor

    reference = SerialPredictor(fasts[0], fasts[1], columns=serial.columns)
    s = _probe_sensors(serial, fasts, 4)
    want = reference(s)
    got = module(s, True)
    assert want.wrench_var is not None and want.effort is not None
    for name, a, b in (("wrench", got["wrench"], want.wrench),
                       ("effort", got["effort"], want.effort),
                       ("wrench_var", got["wrench_var"], want.wrench_var)):
        # same formula, same float64 operations: any difference is rounding (~1e-15)
        if not torch.allclose(a, b.to(a), rtol=1e-9, atol=1e-12):
            raise RuntimeError(f"export: the scripted {name} differs from the fast path by"
                               f" {float((a - b).abs().max()):.3g}; this is a bug")
