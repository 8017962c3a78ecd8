"""SerialModule: serial GP isolation beside the Newton–Euler baseline under validate, test and
predict; SerialPredictor.from_checkpoints; what is refused."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import lightning.pytorch as pl
import pandas as pd
import pytest
import torch

from torch_payload.datasets import SENSOR_COLUMNS, WRENCH_COLUMNS, read_dataset, robot_hash
from torch_payload.lightning import (
    CheckpointError,
    PayloadDataModule,
    PredictionWriter,
    RefusalError,
    SerialModule,
)
from torch_payload.models import SerialPredictor

UR5E = Path(__file__).resolve().parents[2] / "urdf" / "ur5e.urdf"


def _test(
    make_trainer: Callable[..., pl.Trainer],
    checkpoints: dict[str, Path],
    path: Path,
    **data: object,
) -> dict[str, float]:
    module = SerialModule(str(checkpoints["effort"]), str(checkpoints["wrench"]))
    dm = PayloadDataModule(str(path), val_fraction=0.0, test_fraction=1.0, **data)  # type: ignore[arg-type]
    (result,) = make_trainer().test(module, datamodule=dm, verbose=False)
    return result


def test_serial_and_baseline_without_payload(
    make_trainer: Callable[..., pl.Trainer], checkpoints: dict[str, Path], live_path: Path
) -> None:
    r = _test(make_trainer, checkpoints, live_path)
    parts = ("serial/isolated", "newton_euler/isolated", "serial/gripper", "newton_euler/gripper")
    units = {"fx": "N", "fy": "N", "fz": "N", "tx": "Nm", "ty": "Nm", "tz": "Nm"}
    for part in parts:
        for group, unit in (("force", "N"), ("torque", "Nm")):
            for name in ("mae", "rmse"):
                assert f"test/{part}_{group}_{name}_{unit}" in r
            assert f"test/{part}_{group}_mse_{unit.replace('N', 'N2').replace('m', 'm2')}" in r
            assert f"test/{part}_{group}_r2" in r
        for c in WRENCH_COLUMNS:
            assert f"test/{part}_{c}_mae_{units[c]}" in r and f"test/{part}_{c}_r2" in r
    # Noise-free gripper-only data: the baseline isolates nothing (MuJoCo and the regressor
    # agree to ~1e-13 N; Lightning logs float32, so 1e-6 N is the resolution here).
    for group, unit in (("force", "N"), ("torque", "Nm")):
        assert r[f"test/newton_euler/isolated_{group}_mae_{unit}"] < 1e-6
        assert r[f"test/newton_euler/gripper_{group}_r2"] > 0.999999
        # The truth is zero: R^2 of the isolated wrench is undefined (NaN), MAE is what counts.
        assert math.isnan(r[f"test/serial/isolated_{group}_r2"])
        assert (r[f"test/serial/isolated_{group}_mae_{unit}"]
                > r[f"test/newton_euler/isolated_{group}_mae_{unit}"])
    # Units: N and N m. The tiny GPs (8 steps) are poor but not absurd: their force error is
    # below the gripper's weight (9 N), their torque error below 1 N m.
    assert 0 < r["test/serial/isolated_fz_mae_N"] < 9.0
    assert 0 < r["test/serial/isolated_tx_mae_Nm"] < 1.0


def test_payload_truth_is_its_newton_euler_wrench(
    make_trainer: Callable[..., pl.Trainer], checkpoints: dict[str, Path], payload_path: Path
) -> None:
    r = _test(make_trainer, checkpoints, payload_path)
    # measured - Y phi_gripper = Y phi_payload: the baseline recovers the 0.8 kg payload's wrench.
    for group, unit in (("force", "N"), ("torque", "Nm")):
        assert r[f"test/newton_euler/isolated_{group}_mae_{unit}"] < 1e-6
        # defined now: the truth varies
        assert r[f"test/newton_euler/isolated_{group}_r2"] > 0.999999
    assert r["test/serial/isolated_force_mae_N"] > 1e-3


def test_shuffled_rows_metrics_are_labelled(
    make_trainer: Callable[..., pl.Trainer], checkpoints: dict[str, Path], live_path: Path
) -> None:
    module = SerialModule(str(checkpoints["effort"]), str(checkpoints["wrench"]))
    dm = PayloadDataModule(
        str(live_path), split="shuffled_rows", val_fraction=0.0, test_fraction=0.5
    )
    (r,) = make_trainer().test(module, datamodule=dm, verbose=False)
    assert "test_shuffled_rows/serial/isolated_force_mae_N" in r
    assert "test/serial/isolated_force_mae_N" not in r


def test_refuses_another_robot_description(
    make_trainer: Callable[..., pl.Trainer],
    checkpoints: dict[str, Path],
    live_path: Path,
    relabelled_path: Path,
    tmp_path: Path,
) -> None:
    effort, wrench = str(checkpoints["effort"]), str(checkpoints["wrench"])
    urdf = tmp_path / "other.urdf"
    urdf.write_text("<robot name='other'/>")
    dm = PayloadDataModule(str(live_path), val_fraction=0.0, test_fraction=1.0)
    with pytest.raises(ValueError, match=r"urdf: .* is not the robot description the data"):
        make_trainer().test(SerialModule(effort, wrench, urdf=str(urdf)), datamodule=dm)
    # Data recorded on another robot than the models were trained on.
    dm = PayloadDataModule(
        str(relabelled_path), val_fraction=0.0, test_fraction=1.0, robot=str(UR5E)
    )
    ur5e_hash = robot_hash(UR5E.read_text())
    with pytest.raises(ValueError, match=f"data: recorded on robot description {ur5e_hash[:12]}"):
        make_trainer().test(SerialModule(effort, wrench), datamodule=dm)
    with pytest.raises(RuntimeError, match="SerialModule: needs a PayloadDataModule"):
        SerialModule(effort, wrench).setup("test")


def test_validate_and_predict(
    make_trainer: Callable[..., pl.Trainer],
    checkpoints: dict[str, Path],
    live_path: Path,
    tmp_path: Path,
) -> None:
    module = SerialModule(str(checkpoints["effort"]), str(checkpoints["wrench"]))
    # 3 trajectories: one for validation, one for test, one left for "training" (unused).
    dm = PayloadDataModule(str(live_path), val_fraction=0.34, test_fraction=0.34)
    (val,) = make_trainer().validate(module, datamodule=dm, verbose=False)
    assert val["val/newton_euler/isolated_force_mae_N"] < 1e-6  # as in test: noise-free
    assert 0 < val["val/serial/isolated_force_mae_N"] < 9.0
    assert not any(k.startswith("test/") for k in val)
    out = tmp_path / "serial.parquet"
    trainer = make_trainer(callbacks=[PredictionWriter(str(out))])
    trainer.predict(module, datamodule=dm, return_predictions=False)
    frame = pd.read_parquet(out)
    assert len(frame) == dm.summary["test_rows"] and not list(tmp_path.glob("*.tmp"))
    for c in WRENCH_COLUMNS:
        assert {c, f"{c}_pred", f"{c}_std", f"{c}_isolated"} <= set(frame.columns)
        # isolated = measured - predicted (float64 in the model, float64 in the file)
        assert float((frame[c] - frame[f"{c}_pred"] - frame[f"{c}_isolated"]).abs().max()) < 1e-12
        assert bool((frame[f"{c}_std"] > 0).all())
    assert frame.attrs["units"]["fx_isolated"] == "N" and frame.attrs["units"]["tz_std"] == "N m"
    # predict uses the same fast path as test: the same isolated wrench, row by row.
    sensors = torch.as_tensor(read_dataset(live_path).frame[SENSOR_COLUMNS].to_numpy(copy=True))
    direct = module(sensors[:3])
    assert direct.isolated.shape == (3, 6) and direct.wrench_var is not None


def test_serial_predictor_from_checkpoints(
    checkpoints: dict[str, Path], live_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    effort, wrench = checkpoints["effort"], checkpoints["wrench"]
    serial = SerialPredictor.from_checkpoints(effort, wrench)
    frame = read_dataset(live_path).frame
    out = serial.predict_frame(frame)
    assert len(out) == len(frame) and out.attrs["units"]["fz_isolated"] == "N"
    # The same numbers as the module's predict (both the fast float64 path).
    module = SerialModule(str(effort), str(wrench))
    torch.testing.assert_close(
        torch.as_tensor(module.predict_frame(frame).to_numpy(copy=True)),
        torch.as_tensor(out.to_numpy(copy=True)), rtol=0, atol=0,
    )
    with pytest.raises(CheckpointError, match=r"wrench_checkpoint: .*WrenchGP predicts"):
        SerialPredictor.from_checkpoints(effort, effort)
    with pytest.raises(CheckpointError, match=r"effort_checkpoint: .*EffortGP predicts"):
        SerialModule(str(wrench), str(wrench))
    with pytest.raises(CheckpointError, match=r"effort_checkpoint: .* no such file.* fit the"
                                              r" effort model first"):
        SerialPredictor.from_checkpoints(effort.with_name("missing.ckpt"), wrench)


def test_serial_predictor_knows_and_checks_how_its_inputs_were_built(
        checkpoints: dict[str, Path], tmp_path: Path) -> None:
    """The checkpoints' input preprocessing travels with the serial predictor (and into an
    exported file); two models whose inputs were built differently are refused."""
    from torch_payload.lightning.modules import CHECKPOINT_KEY
    from torch_payload.models.features import InputPreprocessing

    effort, wrench = checkpoints["effort"], checkpoints["wrench"]
    serial = SerialPredictor.from_checkpoints(effort, wrench)
    assert serial.input_preprocessing == InputPreprocessing().to_dict()  # as recorded
    ckpt = torch.load(wrench, map_location="cpu", weights_only=False)
    ckpt[CHECKPOINT_KEY]["data"] = {**(ckpt[CHECKPOINT_KEY].get("data") or {}),
                                    "input_preprocessing": InputPreprocessing(
                                        "parallel", 10.0, 4).to_dict()}
    other = tmp_path / "wrench_parallel.ckpt"
    torch.save(ckpt, other)
    with pytest.raises(CheckpointError, match=r"inputs were built differently.*"
                                              r"--data.input_preprocessing"):
        SerialPredictor.from_checkpoints(effort, other)


def test_fit_and_validate_without_validation_data_are_refused(
    make_trainer: Callable[..., pl.Trainer], checkpoints: dict[str, Path], live_path: Path
) -> None:
    module = SerialModule(str(checkpoints["effort"]), str(checkpoints["wrench"]))
    dm = PayloadDataModule(str(live_path), val_fraction=0.0, test_fraction=1.0)
    with pytest.raises(RefusalError, match="fit each model first with its own config"):
        make_trainer(max_steps=1).fit(module, datamodule=dm)
    with pytest.raises(RefusalError, match="validate: the data holds no validation trajectories"):
        make_trainer().validate(module, datamodule=dm, verbose=False)
