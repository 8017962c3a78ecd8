r"""The study's serial predictor: GP_effort, then GP_wrench, at the same timestamp.

For one sample (all columns of one row), with the gripper-only models
:math:`g_{effort}` and :math:`g_{wrench}`:

.. math::

    \hat\tau &= g_{effort}(q, \dot q, \ddot q) \\
    \hat w_{gripper} &= g_{wrench}(q, \ddot q, \hat\tau) \\
    w_{payload} &= w_{measured} - \hat w_{gripper}

The wrench model's input is built from the sample's own columns by its feature list, with
every column that the effort model predicts replaced by that prediction (the measured
effort of a robot holding a payload contains the payload; the predicted one is the
gripper-only effort the wrench model was trained on). Any feature lists work: a wrench
model that does not read efforts simply ignores the effort model's output.

The wrench variance is the wrench model's own at the predicted effort: the effort model's
uncertainty is not propagated (plug-in), which understates the wrench variance. Each
model's variance is its recalibrated one (its ``variance_scale``, fitted on held-out runs:
:mod:`torch_payload.models.predictor`), whether it is a ``GPPredictor`` or its
``FastSVGP``.
Wrenches are ``[force (N), torque (N m)]`` in the measurement frame (MF), the wrench that
the sensor exerts on the body behind it (the data files' convention).

From two trained checkpoints, in physical units (:meth:`SerialPredictor.from_checkpoints`,
:meth:`SerialPredictor.predict_frame`):

    serial = SerialPredictor.from_checkpoints("effort.ckpt", "wrench.ckpt")
    out = serial.predict_frame(read_dataset("data/payload.parquet").frame)
    out[["fx_isolated", "fy_isolated", "fz_isolated"]]      # the payload's force [N], MF

A single sample (``sensors: (30,)`` or ``(1, 30)``) runs on one thread
(:func:`~torch_payload.models.fast.threads_for_rows`).

For a robot: :meth:`SerialPredictor.export` writes one TorchScript file with mean and
(low-rank) variance that runs with torch alone (:mod:`torch_payload.models.export`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Protocol

import torch
from torch import nn

from torch_payload._validation import check_shape
from torch_payload.datasets import COLUMN_UNITS, SENSOR_COLUMNS, WRENCH_COLUMNS
from torch_payload.models.fast import threads_for_rows
from torch_payload.models.features import FeatureSet

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["WRENCH_FRAME", "PhysicalPredictor", "SerialPredictor", "WrenchPrediction"]

#: What the wrench columns of :meth:`SerialPredictor.predict_frame` are (also in the
#: returned frame's ``attrs["frame"]``).
WRENCH_FRAME: Final = (
    "measurement frame (MF) of the F/T sensor, torque about its origin; the wrench that the"
    " sensor exerts on the body behind it; [force N, torque N m]"
)


class PhysicalPredictor(Protocol):
    """What the serial predictor needs of a model: its columns and predictions in
    physical units (:class:`~torch_payload.models.predictor.GPPredictor`, or a
    :class:`~torch_payload.models.fast.FastSVGP` built from one)."""

    @property
    def feature_set(self) -> FeatureSet | None: ...

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]: ...

    def predict_mean(self, x: torch.Tensor) -> torch.Tensor: ...


@dataclass(frozen=True)
class WrenchPrediction:
    """What a wrench predictor returns for ``sensors: (*batch, C)``.

    Attributes:
        wrench: ``(*batch, 6)`` [N, N m] predicted gripper-only wrench, MF.
        isolated: ``(*batch, 6)`` [N, N m] measured minus predicted: the payload's wrench.
        wrench_var: ``(*batch, 6)`` [N^2, (N m)^2] predictive variance, or ``None``.
        effort: ``(*batch, 6)`` [N m] predicted gripper-only efforts (serial), or ``None``.
        effort_var: ``(*batch, 6)`` [(N m)^2], or ``None``.
    """

    wrench: torch.Tensor
    isolated: torch.Tensor
    wrench_var: torch.Tensor | None = None
    effort: torch.Tensor | None = None
    effort_var: torch.Tensor | None = None


def column_index(columns: Sequence[str], wanted: Sequence[str], role: str) -> torch.Tensor:
    """Positions of ``wanted`` in ``columns``; ``ValueError`` naming the missing ones."""
    if missing := [c for c in wanted if c not in columns]:
        raise ValueError(f"{role}: needs column(s) {missing}, not among the sensor columns given")
    pos = {c: i for i, c in enumerate(columns)}
    return torch.tensor([pos[c] for c in wanted], dtype=torch.long)


class SerialPredictor(nn.Module):
    """Effort model, then wrench model, on the same sample.

    Args:
        effort_model: predicts efforts (its targets) from sensor columns.
        wrench_model: predicts ``fx..tz`` (targets must be exactly
            :data:`~torch_payload.datasets.WRENCH_COLUMNS`) from sensor columns and/or the
            effort model's targets.
        columns: the column order of the ``sensors`` tensors given to :meth:`forward`
            (default :data:`~torch_payload.datasets.SENSOR_COLUMNS`, the 30 sensor values).
            Must include the wrench columns (the measurement) and every input column.

    Raises:
        ValueError: a model without a feature set, a wrench model whose targets are not the
            wrench, or an input column that is neither given nor predicted.
    """

    effort_index: torch.Tensor
    wrench_from_sensors: torch.Tensor
    wrench_from_effort: torch.Tensor
    measured_index: torch.Tensor

    def __init__(
        self,
        effort_model: PhysicalPredictor,
        wrench_model: PhysicalPredictor,
        *,
        columns: Sequence[str] = SENSOR_COLUMNS,
    ) -> None:
        super().__init__()
        fe, fw = effort_model.feature_set, wrench_model.feature_set
        if fe is None or fw is None:
            raise ValueError(
                "effort_model, wrench_model: expected models in physical units with a feature"
                " set (GPPredictor, or its precompute()), got one without"
            )
        if tuple(fw.targets) != tuple(WRENCH_COLUMNS):
            raise ValueError(
                f"wrench_model: expected targets {WRENCH_COLUMNS}, got {list(fw.targets)}"
            )
        self.columns = tuple(columns)
        #: how the models' input values were built from a recording
        #: (:meth:`InputPreprocessing.to_dict <torch_payload.models.InputPreprocessing.
        #: to_dict>`), where known (:meth:`from_checkpoints` reads it; the export records it)
        self.input_preprocessing: dict[str, Any] | None = None
        # fast(): the predictor over the models' fast paths, keyed by their identities
        self._fast_serial: tuple[tuple[int, ...], SerialPredictor] | None = None
        self.effort_model = effort_model
        self.wrench_model = wrench_model
        self.register_buffer("effort_index", column_index(self.columns, fe.inputs, "effort_model"))
        predicted = {c: i for i, c in enumerate(fe.targets)}
        # For each wrench input j: sensors[..., src] or effort_pred[..., src].
        from_sensors = [c for c in fw.inputs if c not in predicted]
        column_index(self.columns, from_sensors, "wrench_model")  # refuses missing columns
        pos = {c: i for i, c in enumerate(self.columns)}
        self.register_buffer(
            "wrench_from_sensors",
            torch.tensor([pos[c] if c not in predicted else -1 for c in fw.inputs]),
        )
        self.register_buffer(
            "wrench_from_effort",
            torch.tensor([predicted.get(c, -1) for c in fw.inputs]),
        )
        self.register_buffer(
            "measured_index", column_index(self.columns, WRENCH_COLUMNS, "measurement")
        )

    @classmethod
    def from_checkpoints(
        cls,
        effort_checkpoint: str | os.PathLike[str],
        wrench_checkpoint: str | os.PathLike[str],
        *,
        columns: Sequence[str] = SENSOR_COLUMNS,
    ) -> SerialPredictor:
        """The serial predictor of two trained checkpoints (``torch-payload fit``), on the CPU.

        The checkpoints are read and checked by the Lightning layer
        (:func:`torch_payload.lightning.serial.load_serial_predictor`, imported here, not at
        module import: ``torch_payload.models`` itself never imports Lightning), which owns
        their format: an effort and a wrench GP of the same robot description; anything
        else is refused with a :class:`~torch_payload.lightning.CheckpointError` naming the
        file.
        """
        from torch_payload.lightning.serial import load_serial_predictor

        return load_serial_predictor(effort_checkpoint, wrench_checkpoint, columns=columns)

    def export(
        self, path: str | os.PathLike[str], *, rank: int | str | None = "default"
    ) -> Path:
        """Write this predictor as one TorchScript file, mean and variance, loadable
        without the training stack (:func:`torch_payload.models.export.export_serial`;
        load it with :func:`torch_payload.models.export.load_predictor`).

        Args:
            path: the file (written atomically).
            rank: variance rank per output; ``"default"``:
                :data:`~torch_payload.models.export.DEFAULT_RANK`; ``None``: exact.
        """
        from torch_payload.models.export import DEFAULT_RANK, export_serial

        if rank == "default":
            rank = DEFAULT_RANK
        if isinstance(rank, str):
            raise ValueError(f"rank: expected an int, None or 'default', got {rank!r}")
        return export_serial(self, path, rank=rank)

    def precompute(self, *, variance: bool = True) -> SerialPredictor:
        """The same predictor over both models' fast paths (``model.precompute()``)."""
        fast = []
        pair = (("effort_model", self.effort_model), ("wrench_model", self.wrench_model))
        for name, model in pair:
            make = getattr(model, "precompute", None)
            if make is None:
                raise TypeError(f"{name}: {type(model).__name__} has no precompute()")
            fast.append(make(variance=variance))
        return SerialPredictor(fast[0], fast[1], columns=self.columns)

    def fast(self, *, variance: bool = True) -> SerialPredictor:
        """The same predictor over both models' cached fast paths (``model.fast()``, e.g.
        :meth:`GPPredictor.fast <torch_payload.models.GPPredictor.fast>`); a model without
        one (already a :class:`~torch_payload.models.FastSVGP`) is used as it is."""
        models = []
        for name, model in (("effort_model", self.effort_model),
                            ("wrench_model", self.wrench_model)):
            make = getattr(model, "fast", None)
            if make is not None:
                model = make(variance=variance)
            elif variance and not getattr(model, "has_variance", True):
                raise RuntimeError(
                    f"{name}: built without variance; precompute it with variance=True, or"
                    f" ask for the mean only (variance=False / std=False)"
                )
            models.append(model)
        cached = self._fast_serial
        if cached is not None and cached[0] == tuple(id(m) for m in models):
            return cached[1]
        if all(m is o for m, o in zip(models, (self.effort_model, self.wrench_model),
                                      strict=True)):
            return self
        serial = SerialPredictor(models[0], models[1], columns=self.columns)
        self._fast_serial = (tuple(id(m) for m in models), serial)
        return serial

    @torch.no_grad()
    def predict_frame(self, frame: pd.DataFrame, *, std: bool = True) -> pd.DataFrame:
        """Isolate the payload's wrench for every row of ``frame`` (fast path, float64).

        Args:
            frame: a dataset frame (:attr:`Dataset.frame <torch_payload.datasets.Dataset>`)
                or any frame with the columns ``self.columns`` (by default the 30 sensor
                columns), physical units.
            std: also the predictive standard deviation (precomputes the variance once:
                T M^2 numbers per model); ``False``: means only.

        Returns:
            a frame with ``frame``'s index and, for each wrench column ``c`` of
            :data:`~torch_payload.datasets.WRENCH_COLUMNS` (``fx, fy, fz`` [N], ``tx, ty,
            tz`` [N m], in :data:`WRENCH_FRAME`): ``c_isolated`` (measured minus predicted:
            the payload's wrench), then ``c_pred`` (the predicted gripper-only wrench),
            then with ``std`` ``c_std`` (its predictive standard deviation: the wrench
            model's own, plug-in; also that of ``c_isolated``, the measurement taken as
            exact). ``attrs["units"]`` gives each column's unit, ``attrs["frame"]`` the
            frame.

        Raises:
            ValueError: a column of ``self.columns`` missing from ``frame``.
        """
        import pandas as pd

        if missing := [c for c in self.columns if c not in frame.columns]:
            raise ValueError(f"frame: missing column(s) {missing} of the serial predictor")
        sensors = torch.as_tensor(frame[list(self.columns)].to_numpy(dtype="float64", copy=True))
        out = self.fast(variance=std)(sensors, variance=std)
        cols: dict[str, Any] = {}
        units: dict[str, str] = {}
        parts = [("isolated", out.isolated), ("pred", out.wrench)]
        if std:
            assert out.wrench_var is not None
            parts.append(("std", out.wrench_var.clamp_min(0).sqrt()))
        for suffix, values in parts:
            for j, c in enumerate(WRENCH_COLUMNS):
                cols[f"{c}_{suffix}"] = values[:, j].to(torch.float64).cpu().numpy()
                units[f"{c}_{suffix}"] = COLUMN_UNITS[c]
        result = pd.DataFrame(cols, index=frame.index)
        result.attrs = {"units": units, "frame": WRENCH_FRAME}
        return result

    def wrench_inputs(self, sensors: torch.Tensor, effort: torch.Tensor) -> torch.Tensor:
        """The wrench model's ``(*batch, D_w)`` input: sensor columns, predicted efforts."""
        from_s = sensors[..., self.wrench_from_sensors.clamp_min(0)]
        from_e = effort.to(sensors)[..., self.wrench_from_effort.clamp_min(0)]
        return torch.where(self.wrench_from_effort >= 0, from_e, from_s)

    def forward(self, sensors: torch.Tensor, *, variance: bool = True) -> WrenchPrediction:
        """Predict for ``sensors: (*batch, C)`` (physical units, columns ``self.columns``).

        ``variance=False`` uses only the models' means (the fast live path). One sample
        runs on one thread (module doc).
        """
        check_shape("sensors", sensors, (len(self.columns),))
        with threads_for_rows(sensors.numel() // len(self.columns)):
            x_e = sensors[..., self.effort_index]
            if variance:
                effort, effort_var = self.effort_model.predict(x_e)
            else:
                effort, effort_var = self.effort_model.predict_mean(x_e), None
            x_w = self.wrench_inputs(sensors, effort)
            if variance:
                wrench, wrench_var = self.wrench_model.predict(x_w)
            else:
                wrench, wrench_var = self.wrench_model.predict_mean(x_w), None
        measured = sensors[..., self.measured_index]
        wrench = wrench.to(measured)
        return WrenchPrediction(
            wrench=wrench, isolated=measured - wrench, wrench_var=wrench_var,
            effort=effort, effort_var=effort_var,
        )
