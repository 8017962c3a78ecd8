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


def _module(path: Path, kind: str = "causal", **kw: Any) -> PayloadDataModule:
    return PayloadDataModule(str(path), generate=TRAIN, batch_size=300, val_fraction=0.25,
                             test_fraction=0.0, input_preprocessing=kind, **kw)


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
    from_q = SimpleNamespace(data_summary={"input_preprocessing": {
        "kind": "causal", "cutoff_hz": 10.0, "velocity": "from_q"}})
    assert _input_preprocessing(from_q, from_q).velocity == "from_q"
    with pytest.raises(ValueError, match="inputs were built differently"):
        _input_preprocessing(causal, from_q)


def _tiny_models(tmp_path: Path, kind: str, **kw: Any) -> dict[str, Path]:
    ckpts = {}
    for name, cls in (("effort", EffortGP), ("wrench", WrenchGP)):
        dm = _module(tmp_path / "train.parquet", kind, subsample=400, **kw)
        trainer = pl.Trainer(max_epochs=1, accelerator="cpu", devices=1, logger=False,
                             enable_checkpointing=False, enable_progress_bar=False,
                             enable_model_summary=False)
        trainer.fit(cls(num_inducing=16), datamodule=dm)
        ckpts[name] = tmp_path / f"{name}.ckpt"
        trainer.save_checkpoint(ckpts[name])
    return ckpts


def test_live_with_causal_models_rebuilds_their_inputs(tmp_path: Path) -> None:
    """Models trained on causal inputs: live says so and streams with them (a small run;
    the accuracy of these tiny GPs is not the point)."""
    ckpts = _tiny_models(tmp_path, "causal")
    result = run_live(ckpts["effort"], ckpts["wrench"], trajectories=1, seed=3,
                      out_dir=tmp_path / "live", progress=False, calibration_s=5.0)
    assert result.info["input_preprocessing"]["kind"] == "causal"
    assert any("GP inputs built causally" in n for n in result.info["notes"])
    assert np.isfinite(result.metrics["effort (serial, 1st model)"]["rmse"])


def test_live_with_parallel_filtering_scores_the_filtered_effort(tmp_path: Path) -> None:
    """Models trained with parallel filtering (realistic noise, tiny GPs): live streams
    with it, scores the effort against the filtered measurement beside both noises (the
    filtered one is the raw times the filter's noise gain, ~0.40), the R^2 ceiling from the
    filtered noise, and puts the baseline's isolation through the same filter beside the
    serial one."""
    ckpts = _tiny_models(tmp_path, "parallel")
    result = run_live(ckpts["effort"], ckpts["wrench"], trajectories=1, seed=3,
                      noise="realistic", out_dir=tmp_path / "live", progress=False,
                      calibration_s=5.0)
    info = result.info
    assert info["input_preprocessing"]["kind"] == "parallel"
    assert any("parallel filtering" in n for n in info["notes"])
    gain = InputPreprocessing("parallel").noise_gain(125.0)
    for e in info["effort_per_joint"]:
        assert e["filtered_noise_std_Nm"] == pytest.approx(e["noise_std_Nm"] * gain, rel=1e-12)
        assert e["rmse_over_filtered_noise"] == pytest.approx(e["rmse_Nm"]
                                                              / e["filtered_noise_std_Nm"])
        assert e["r2_ceiling"] < 1 and e["rmse_against_raw_Nm"] > 0
    iso = info["isolation_rmse"]
    assert set(iso) == {"serial", "Newton-Euler", "Newton-Euler, same filter"}
    # the filter takes most of the F/T white noise out of the baseline's isolation too
    assert iso["Newton-Euler, same filter"]["force_rmse_N"] < iso["Newton-Euler"]["force_rmse_N"]
    assert "filtered noise" in result.table()


def test_live_with_qd_from_q_models_rebuilds_qd_from_the_encoder(tmp_path: Path) -> None:
    """Parallel models whose qd came from q (``input_velocity="from_q"``): live reads that
    from the checkpoints, says so and streams with it."""
    ckpts = _tiny_models(tmp_path, "parallel", input_velocity="from_q")
    result = run_live(ckpts["effort"], ckpts["wrench"], trajectories=1, seed=3,
                      noise="realistic", out_dir=tmp_path / "live", progress=False,
                      calibration_s=5.0)
    assert result.info["input_preprocessing"] == {"kind": "parallel", "cutoff_hz": 10.0,
                                                  "order": 4, "velocity": "from_q"}
    assert any("qd from the backward difference of q" in n for n in result.info["notes"])
    assert np.isfinite(result.metrics["effort (serial, 1st model)"]["rmse"])


def test_replay_with_parallel_filtering_isolates_from_the_filtered_measurement(
        tmp_path: Path) -> None:
    """Replay of a recording through a parallel-filtered effort model: the measured effort
    in the stream is the recording's through the same causal filter (1e-12: the stream's
    per-sample recursion against the whole-trajectory one), and the isolated torque is that
    minus the prediction."""
    from torch_payload.usecases.replay import replay_recording

    ckpts = _tiny_models(tmp_path, "parallel")
    data = tmp_path / "train.parquet"
    result = replay_recording(ckpts["effort"], data, out_dir=None)
    ds = read_dataset(data)
    prep = InputPreprocessing("parallel")
    want = prep.lowpass(ds.frame[["effort_1", "effort_2"]].to_numpy(), ds.metadata.sample_rate_hz,
                        ds.frame["trajectory_id"].to_numpy())
    st = result.stream
    np.testing.assert_allclose(st[["effort_1", "effort_2"]].to_numpy(), want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(st["effort_1_isolated"], st["effort_1"] - st["effort_1_pred"],
                               rtol=0, atol=1e-12)
    assert result.info["input_preprocessing"]["kind"] == "parallel"
    assert any("filtered effort" in n for n in result.info["notes"])


def test_live_identify_with_parallel_models_skips_each_start_on_the_gp_route(
    tmp_path: Path,
) -> None:
    """--identify with parallel-filtered GPs: the online estimator on their isolated wrench
    passes over the first start_up_time(stages=2) of each trajectory (the GPs' filters
    restart there), the F/T route uses every sample; both score the centre of mass across
    gravity on a Cartesian path, which does not turn the sensor against it."""
    from torch_payload.signal import start_up_time

    ckpts = _tiny_models(tmp_path, "parallel")
    result = run_live(ckpts["effort"], ckpts["wrench"], trajectories=2, seed=3,
                      noise="realistic", payload="box:mass=1.0,size=0.1x0.1x0.1",
                      out_dir=tmp_path / "live", progress=False, calibration_s=5.0,
                      identify=True)
    (ft_name, ft), (gp_name, gp) = result.online.items()
    assert ft_name.startswith("F/T") and "GP" in gp_name
    n = round(start_up_time(125.0, 10.0, stages=2) * 125.0)
    assert np.isfinite(ft.update_us).all()
    skipped = np.isnan(gp.update_us)
    assert skipped[:n].all() and not skipped[n]
    assert skipped.sum() == 2 * n  # two trajectories, each skipped at its start
    assert any("not used" in note for note in gp.notes)
    for run in (ft, gp):
        (seg,) = run.convergence
        assert "final_com_across_gravity_error_mm" in seg, seg
        assert seg["final_com_across_gravity_error_mm"] <= seg["final_com_error_mm"]
    for entry in result.payload_identified.values():
        assert "com_across_gravity_error_mm" in entry, entry
    assert "across gravity" in result.table()
