"""The serial route: effort GP -> wrench GP on held-out trajectories, beside Newton–Euler.

For every sample, the payload's wrench is isolated twice:

- learned: ``measured - GP_wrench(q, qdd, GP_effort(q, qd, qdd))``
  (:class:`~torch_payload.models.SerialPredictor`, the fast path);
- baseline: ``measured - Y(w, al, a - g) phi_gripper``
  (:class:`~torch_payload.models.NewtonEulerPredictor`).

:class:`SerialModule` runs it under ``validate`` (the data module's validation
trajectories), ``test`` (its test trajectories) and ``predict``; nothing is trained, so
``fit`` is refused: fit each model with its own config first. Both isolations are compared
with the true payload wrench: zero when the data has no payload, else the Newton–Euler
wrench of the metadata's ``phi_payload`` along the recorded joint states. Logged under
``val/`` or ``test/`` (``..._shuffled_rows/`` for the study's split), per unit group and per
output (:mod:`torch_payload.lightning.naming`), for each part:

- ``serial/isolated_...`` and ``newton_euler/isolated_...``: isolated wrench against the
  true payload wrench, e.g. ``test/serial/isolated_force_rmse_N``,
  ``test/serial/isolated_torque_rmse_Nm``, ``test/serial/isolated_fz_mae_N``. R^2 is NaN
  without a payload (the truth is constant);
- ``serial/gripper_...`` and ``newton_euler/gripper_...``: predicted gripper wrench against
  the gripper's true wrench (measured minus true payload wrench), where R^2 is defined.

``predict`` writes one Parquet row per sample (:class:`~torch_payload.lightning.
PredictionWriter`, added by the CLI): the measured wrench ``fx..tz``, the predicted
gripper-only wrench ``fx_pred..``, its standard deviation ``fx_std..`` and the isolated
payload wrench ``fx_isolated..`` [N, N m], measurement frame.

    torch-payload test --config configs/serial_cartesian.yaml
    torch-payload predict --config configs/serial_cartesian.yaml   # -> predictions.parquet

In Python, without a trainer: :meth:`SerialPredictor.from_checkpoints
<torch_payload.models.SerialPredictor.from_checkpoints>` (:func:`load_serial_predictor`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import lightning.pytorch as pl
import pandas as pd
import torch

from torch_payload.datasets import SENSOR_COLUMNS, DatasetMetadata, robot_hash
from torch_payload.lightning.checkpoint import CheckpointError
from torch_payload.lightning.datamodule import PayloadDataModule
from torch_payload.lightning.errors import RefusalError
from torch_payload.lightning.modules import EffortGP, WrenchGP, _check_prior_frames, _data_module
from torch_payload.lightning.naming import metrics_by_unit
from torch_payload.models import (
    FeatureSet,
    NewtonEulerPredictor,
    RegressionAccumulator,
    SerialPredictor,
    WrenchPrediction,
)

__all__ = [
    "FIT_REFUSAL",
    "SerialModule",
    "check_serial_validation",
    "load_models",
    "load_serial_predictor",
]

#: Why ``fit`` of the serial module is refused, and what to do instead.
FIT_REFUSAL: Final = (
    "fit: the model is a SerialModule, which trains nothing (it runs two trained models in"
    " series); fit each model first with its own config (torch-payload fit --config"
    " configs/effort_cartesian.yaml, then configs/wrench_cartesian.yaml), then validate, test"
    " or predict with the serial config"
)

_PARTS = ("serial/isolated", "newton_euler/isolated", "serial/gripper", "newton_euler/gripper")


def check_serial_validation(
    val_fraction: float | None, test_fraction: float | None, n_folds: int | None,
    *, rows: int | None = None,
) -> None:
    """Refuse ``validate`` of the serial module on data without validation trajectories
    (``rows``: the validation rows once the data is split; ``None``: judge by the
    fractions alone, before any file is read or simulated).

    Raises:
        RefusalError: naming the fractions and the fix.
    """
    empty = rows == 0 if rows is not None else (
        (test_fraction is not None and test_fraction >= 1)
        or (n_folds is None and val_fraction is not None and val_fraction <= 0))
    if empty:
        raise RefusalError(
            f"validate: the data holds no validation trajectories (data.val_fraction="
            f"{val_fraction}, data.test_fraction={test_fraction}); run test on it, or give"
            f" data.val_fraction > 0 and data.test_fraction < 1"
        )


def load_models(
    effort_checkpoint: str | os.PathLike[str], wrench_checkpoint: str | os.PathLike[str]
) -> tuple[EffortGP, WrenchGP]:
    """Load an :class:`EffortGP` and a :class:`WrenchGP` checkpoint of the same robot.

    Raises:
        CheckpointError: naming the argument: a missing, corrupt or foreign file, one of
            the other kind (a wrench model given as the effort model), models trained on
            different robot descriptions.
    """
    loaded: list[Any] = []
    for role, cls, path in (("effort_checkpoint", EffortGP, effort_checkpoint),
                            ("wrench_checkpoint", WrenchGP, wrench_checkpoint)):
        try:
            loaded.append(cls.load_from_checkpoint(str(path)))
        except CheckpointError as err:
            kind = role.split("_")[0]
            hint = "" if Path(path).is_file() else (
                f", or fit the {kind} model first with its own config (e.g. torch-payload fit"
                f" --config configs/{kind}_cartesian.yaml)")
            raise CheckpointError(f"{role}: {err}{hint}") from None
    effort, wrench = loaded
    if effort.robot_hash != wrench.robot_hash:
        raise CheckpointError(
            f"effort_checkpoint, wrench_checkpoint: trained on different robot descriptions"
            f" ({effort.robot_hash}, {wrench.robot_hash}); give two models of one robot"
        )
    return effort, wrench


def load_serial_predictor(
    effort_checkpoint: str | os.PathLike[str],
    wrench_checkpoint: str | os.PathLike[str],
    *,
    columns: Sequence[str] = SENSOR_COLUMNS,
) -> SerialPredictor:
    """The :class:`~torch_payload.models.SerialPredictor` of two checkpoints (CPU, eval
    mode); see :func:`load_models` for what is refused. Predict with its
    :meth:`~torch_payload.models.SerialPredictor.predict_frame` or call it on
    ``sensors: (*batch, 30)``."""
    from torch_payload.models.features import InputPreprocessing

    effort, wrench = load_models(effort_checkpoint, wrench_checkpoint)
    preps = [InputPreprocessing.from_dict((m.data_summary or {}).get("input_preprocessing"))
             for m in (effort, wrench)]
    if preps[0] != preps[1]:
        raise CheckpointError(
            f"effort_checkpoint, wrench_checkpoint: the models' inputs were built differently "
            f"({preps[0].to_dict()} and {preps[1].to_dict()}); in series they read the same "
            "sample: fit both with the same --data.input_preprocessing")
    serial = SerialPredictor(effort.gp, wrench.gp, columns=columns).eval()
    serial.input_preprocessing = preps[0].to_dict()
    return serial


class SerialModule(pl.LightningModule):
    """The serial GP predictor and the Newton–Euler baseline on the same trajectories.

    Args:
        effort_checkpoint: an :class:`EffortGP` checkpoint.
        wrench_checkpoint: a :class:`WrenchGP` checkpoint.
        phi_gripper: ``[m, m c (3), J (6)]`` of the gripper about the MF origin for the
            baseline; default the data's metadata ``phi_gripper``.
        urdf: the robot's URDF for the baseline's kinematics; default the data module's
            ``robot`` (``--robot``). Its hash must match the data's. The baseline runs from
            the data module's ``base_frame`` to its ``sensor_frame``, which must be those of
            the GPs' physics priors, if they have one.

    ``validate``, ``test`` and ``predict`` work; ``fit`` is refused (nothing to train).
    Called on ``sensors: (*batch, 30)`` it returns the
    :class:`~torch_payload.models.WrenchPrediction` of the serial GPs (fast path).
    """

    def __init__(
        self,
        effort_checkpoint: str,
        wrench_checkpoint: str,
        phi_gripper: list[float] | None = None,
        urdf: str | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        effort, wrench = load_models(effort_checkpoint, wrench_checkpoint)
        self.robot_hash: str | None = effort.robot_hash
        self.serial = SerialPredictor(effort.gp, wrench.gp).eval()
        # Not submodules here (they are the serial predictor's): checked against the data.
        self._priors = {"effort_checkpoint": effort.gp.prior, "wrench_checkpoint": wrench.gp.prior}
        #: The data module serves the wrench model's columns when its features are unset.
        self.feature_set: FeatureSet = wrench.feature_set
        self._fast: SerialPredictor | None = None
        self.baseline: NewtonEulerPredictor | None = None
        self._truth: dict[int, NewtonEulerPredictor | None] = {}
        self._acc: dict[str, RegressionAccumulator] = {}
        self._urdf_path: Path | None = None

    # ------------------------------------------------------------------ prediction

    def forward(self, sensors: torch.Tensor, *, variance: bool = True) -> WrenchPrediction:
        """The serial GPs on ``sensors: (*batch, 30)`` (columns
        :data:`~torch_payload.datasets.SENSOR_COLUMNS`, physical units): predicted
        gripper wrench, isolated payload wrench [N, N m] (MF), and with ``variance`` their
        variance."""
        with torch.no_grad():
            return self.serial.fast(variance=variance)(
                torch.as_tensor(sensors, dtype=torch.float64), variance=variance
            )

    def predict_frame(self, frame: pd.DataFrame, *, std: bool = True) -> pd.DataFrame:
        """:meth:`SerialPredictor.predict_frame
        <torch_payload.models.SerialPredictor.predict_frame>` of the two models."""
        return self.serial.predict_frame(frame, std=std)

    # ------------------------------------------------------------------ setup

    def setup(self, stage: str) -> None:
        if stage == "fit":
            raise RefusalError(FIT_REFUSAL)
        dm = _data_module(self)
        if dm is None:
            raise RuntimeError("SerialModule: needs a PayloadDataModule (the test trajectories)")
        if self.robot_hash is not None and dm.robot_hash != self.robot_hash:
            raise ValueError(
                f"data: recorded on robot description {dm.robot_hash[:12]}..., the GP models on"
                f" {self.robot_hash[:12]}...; test on data of the robot they were trained on"
            )
        for where, prior in self._priors.items():
            _check_prior_frames(prior, dm, where)
        if stage == "validate":
            check_serial_validation(dm.val_fraction, dm.test_fraction, dm.n_folds,
                                    rows=dm.summary.get("val_rows", 0))
        if self.baseline is not None:
            return
        if self.hparams["urdf"]:
            urdf = Path(self.hparams["urdf"])
            text = urdf.read_text()
        else:
            robot = dm.robot_description()
            urdf, text = Path(robot.source), robot.text
        if robot_hash(text) != dm.robot_hash:
            raise ValueError(
                f"urdf: {str(urdf)!r} is not the robot description the data was recorded with"
                f" (hash differs); give model.urdf the URDF of the data"
            )
        phi = self.hparams["phi_gripper"]
        if phi is None:
            phi = dm.metadata.phi_gripper
        if phi is None:
            raise ValueError(
                "phi_gripper: the data's metadata has no phi_gripper; give model.phi_gripper"
                " (identified without a payload)"
            )
        self._urdf_path = urdf
        frames = {"base_frame": dm.base_frame, "sensor_frame": dm.sensor_frame}
        self.baseline = NewtonEulerPredictor(list(phi), text, **frames)
        self._truth = {i: self._payload_model(m, text, frames)
                       for i, m in enumerate(dm.metadata_by_source)}

    @staticmethod
    def _payload_model(meta: DatasetMetadata, urdf: str,
                       frames: dict[str, str]) -> NewtonEulerPredictor | None:
        phi = meta.phi_payload
        if phi is None or all(v == 0.0 for v in phi):
            return None
        return NewtonEulerPredictor(list(phi), urdf, **frames)

    def _prefix(self, stage: str) -> str:
        dm = _data_module(self)
        return dm.stage_prefix(stage) if isinstance(dm, PayloadDataModule) else stage

    # ------------------------------------------------------------------ validate, test

    def _epoch_start(self) -> None:
        self._fast = self.serial.precompute(variance=False)
        self._acc = {part: RegressionAccumulator(6) for part in _PARTS}

    def _shared_step(self, batch: dict[str, Any]) -> None:
        assert self._fast is not None and self.baseline is not None
        sensors = batch["sensors"].to(torch.float64)
        learned = self._fast(sensors, variance=False)
        baseline = self.baseline(sensors)
        truth_model = self._truth.get(int(batch["source"]))
        measured = sensors[..., self.baseline.measured_index]
        if truth_model is None:
            truth = torch.zeros_like(measured)
        else:
            truth = truth_model(sensors).wrench
        gripper_truth = measured - truth
        self._acc["serial/isolated"].update(learned.isolated, truth)
        self._acc["newton_euler/isolated"].update(baseline.isolated, truth)
        self._acc["serial/gripper"].update(learned.wrench, gripper_truth)
        self._acc["newton_euler/gripper"].update(baseline.wrench, gripper_truth)

    def _epoch_end(self, stage: str) -> None:
        prefix = self._prefix(stage)
        names = self.serial.wrench_model.feature_set
        assert names is not None
        out: dict[str, float] = {}
        for part, acc in self._acc.items():
            state = self.trainer.strategy.reduce(acc.state.to(self.device), reduce_op="sum")
            merged = RegressionAccumulator(6)
            merged.state = torch.as_tensor(state, dtype=torch.float64).cpu()
            if float(merged.state[0, 0]) == 0:
                continue
            out.update(metrics_by_unit(merged.compute(), names.targets,
                                       prefix=f"{prefix}/{part}_"))
        self.log_dict(out, sync_dist=False)

    def on_validation_epoch_start(self) -> None:
        self._epoch_start()

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._shared_step(batch)

    def on_validation_epoch_end(self) -> None:
        self._epoch_end("val")

    def on_test_epoch_start(self) -> None:
        self._epoch_start()

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._shared_step(batch)

    def on_test_epoch_end(self) -> None:
        self._epoch_end("test")

    # ------------------------------------------------------------------ predict

    def on_predict_epoch_start(self) -> None:
        self._fast = self.serial.precompute(variance=True)

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, Any]:
        """One trajectory: measured wrench ``y``, predicted gripper wrench ``mean`` and its
        ``var``, isolated payload wrench ``isolated`` (``(n, 6)`` [N, N m] / [N^2, (N m)^2])
        with its ``trajectory_id``, ``source`` and ``t``."""
        assert self._fast is not None
        sensors = batch["sensors"].to(torch.float64)
        out = self._fast(sensors, variance=True)
        measured = sensors[..., self._fast.measured_index]
        return {"trajectory_id": batch["trajectory_id"], "source": batch["source"],
                "t": batch["t"], "y": measured, "mean": out.wrench, "var": out.wrench_var,
                "isolated": out.isolated}

    def training_step(self, batch: Any, batch_idx: int) -> None:
        # Lightning wants one before it calls setup, which refuses fit; never reached.
        raise RefusalError(FIT_REFUSAL)

    def configure_optimizers(self) -> Any:
        return None
