"""The GPs' inputs are built by one function in training and live: the data module's rows
(a whole recording) equal what ``live`` builds causally, one sample at a time."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from torch_payload.datasets import QDD_COLUMNS, SENSOR_COLUMNS, read_dataset
from torch_payload.lightning import EffortGP, PayloadDataModule, WrenchGP
from torch_payload.models.features import InputPreprocessing
from torch_payload.usecases.live import _input_preprocessing, run_live

TRAIN = {"dataset": "cartesian", "trajectories": 4, "chain_length": 4, "seed": 0,
         "noise": "realistic"}


def _module(path: Path, **kw: Any) -> PayloadDataModule:
    return PayloadDataModule(str(path), generate=TRAIN, batch_size=300, val_fraction=0.25,
                             test_fraction=0.0, input_preprocessing="causal", **kw)


def test_training_rows_equal_the_live_inputs_built_sample_by_sample(tmp_path: Path) -> None:
    """Every training row's qdd (the data module, realistic noise) is what CausalInputs
    gives at that sample in live order; float64 throughout, so to 1e-12."""
    dm = _module(tmp_path / "train.parquet", features="effort")
    dm.prepare_data()
    dm.setup()
    ds = read_dataset(tmp_path / "train.parquet")
    live = InputPreprocessing("causal").stream(ds.metadata.sample_rate_hz)
    assert live is not None
    sensors = torch.from_numpy(ds.frame[list(SENSOR_COLUMNS)].to_numpy(copy=True))
    tid = ds.frame["trajectory_id"].to_numpy()
    built = []
    for i in range(len(sensors)):
        if i == 0 or tid[i] != tid[i - 1]:
            live.start()
        built.append(live(sensors[i][None])[0])
    qdd_live = torch.stack(built)[:, [SENSOR_COLUMNS.index(c) for c in QDD_COLUMNS]]
    assert dm.feature_set is not None
    cols = [dm.feature_set.inputs.index(c) for c in QDD_COLUMNS]
    items = dm.trajectories("all")
    for item in items.items:
        rows = np.flatnonzero(tid == int(item["trajectory_id"]))
        np.testing.assert_allclose(item["x"][:, cols].numpy(), qdd_live[rows].numpy(),
                                   rtol=0, atol=1e-12)
    # and not the recorded (central-difference) column
    recorded = torch.from_numpy(ds.frame[list(QDD_COLUMNS)].to_numpy(copy=True))
    assert (qdd_live - recorded).abs().max() > 0.1
    assert dm.summary["input_preprocessing"]["kind"] == "causal"


def test_live_refuses_models_whose_inputs_were_built_differently() -> None:
    causal = SimpleNamespace(data_summary={"input_preprocessing": {"kind": "causal",
                                                                   "cutoff_hz": 10.0}})
    old = SimpleNamespace(data_summary={})
    assert _input_preprocessing(causal, causal).kind == "causal"
    assert _input_preprocessing(old, old).kind == "recorded"
    with pytest.raises(ValueError, match="inputs were built differently"):
        _input_preprocessing(causal, old)


def test_live_with_causal_models_rebuilds_their_inputs(tmp_path: Path) -> None:
    """Models trained on causal inputs: live says so and streams with them (a small run;
    the accuracy of these tiny GPs is not the point)."""
    ckpts = {}
    for name, cls in (("effort", EffortGP), ("wrench", WrenchGP)):
        dm = _module(tmp_path / "train.parquet", subsample=400)
        trainer = pl.Trainer(max_epochs=1, accelerator="cpu", devices=1, logger=False,
                             enable_checkpointing=False, enable_progress_bar=False,
                             enable_model_summary=False)
        trainer.fit(cls(num_inducing=16), datamodule=dm)
        ckpts[name] = tmp_path / f"{name}.ckpt"
        trainer.save_checkpoint(ckpts[name])
    result = run_live(ckpts["effort"], ckpts["wrench"], trajectories=1, seed=3,
                      out_dir=tmp_path / "live", progress=False, calibration_s=5.0)
    assert result.info["input_preprocessing"]["kind"] == "causal"
    assert any("GP inputs built causally" in n for n in result.info["notes"])
    assert np.isfinite(result.metrics["effort (serial, 1st model)"]["rmse"])
