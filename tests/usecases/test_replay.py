"""Replay of a recording through an effort model (:mod:`torch_payload.usecases.replay`).

Simulated data only, as a joint-currents import writes it (``--no-wrench``: wrench zeros,
the metadata saying so): the perturbed UR5 unit (links, friction, rotor inertia off its
URDF; drive gains and F/T drift nominal), 8 s excitation runs under realistic noise. An
EffortGP with the calibrated prior is fitted through the Trainer on two runs, its std
recalibrated on a third (``split="file"``); the replay runs on a fourth run it never saw and
on that run's loaded twin (the same motion holding a 1.5 kg box).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pandas as pd
import pytest
import torch

from torch_payload.datasets import (
    Dataset,
    read_dataset,
    robot_hash,
)
from torch_payload.lightning import EffortGP, PayloadDataModule
from torch_payload.models.export import VARIANCE_RTOL
from torch_payload.sim import GenerationConfig
from torch_payload.usecases.replay import (
    REPLAY_JSON,
    STREAM_PARQUET,
    EffortStreamPredictor,
    check_effort_model,
    replay_recording,
)

REPO = Path(__file__).resolve().parents[2]
PLANT = {"plant": "perturbed", "plant_seed": 2, "plant_without": ("motor_gain", "ft_drift")}
BOX = "box:mass=1.5,size=0.1x0.1x0.1"


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory,
          effort_only: Callable[[GenerationConfig, Path], Path]) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("replay")
    runs: dict[str, Path] = {}
    for name, seed, payload in (("a1", 1, None), ("a2", 2, None), ("a3", 3, None),
                                ("a4", 4, None), ("l4", 4, BOX)):
        kw = {} if payload is None else {"payload": payload}
        runs[name] = effort_only(GenerationConfig(
            dataset="excitation", trajectories=1, seed=seed, noise="realistic",
            excitation_duration=8.0, **PLANT, **kw), d / f"{name}.parquet")  # type: ignore[arg-type]
    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule([str(runs[k]) for k in ("a1", "a2", "a3")], split="file",
                           val_fraction=0.34, test_fraction=0.0, batch_size=256, seed=0)
    model = EffortGP(num_inducing=32, lr=0.02, prior="rigid_body_calibrated",
                     plot_trajectory=None)
    trainer = pl.Trainer(max_steps=30, accelerator="cpu", devices=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, num_sanity_val_steps=0,
                         default_root_dir=str(d))
    trainer.fit(model, datamodule=dm)
    ckpt = d / "effort.ckpt"
    trainer.save_checkpoint(ckpt)
    return {"root": d, "runs": runs, "ckpt": ckpt}


def _inputs(model: EffortGP, path: Path) -> torch.Tensor:
    frame = read_dataset(path).frame
    return torch.from_numpy(frame[list(model.feature_set.inputs)].to_numpy("float64", copy=True))


@pytest.mark.parametrize("rank", [None, 8])
def test_the_stream_equals_the_batch_prediction(setup: dict[str, Any], tmp_path: Path,
                                                rank: int | None) -> None:
    """One sample at a time through the deployed GP + compiled prior against the batch
    prediction of the same checkpoint (``EffortGP.predict``: the exact float64 fast path).
    Mean: the same formula in float64 (the prior by another code path), 1e-9 N m on
    torques of tens of N m is rounding with room. Variance: exact at rank None (1e-9
    relative), never below the exact one at rank 8 of 32 (the bound, float32 factors:
    VARIANCE_RTOL)."""
    path = setup["runs"]["a4"]
    res = replay_recording(setup["ckpt"], path, out_dir=tmp_path, stream_parquet=True,
                           rank=rank)
    model = EffortGP.load_from_checkpoint(str(setup["ckpt"]))
    with torch.no_grad():
        mean, var = model.predict(_inputs(model, path))
    s = res.stream
    cols = list(model.feature_set.targets)
    pred = torch.from_numpy(s[[f"{c}_pred" for c in cols]].to_numpy("float64", copy=True))
    std = torch.from_numpy(s[[f"{c}_std" for c in cols]].to_numpy("float64", copy=True))
    torch.testing.assert_close(pred, mean, rtol=1e-10, atol=1e-9)
    if rank is None:
        torch.testing.assert_close(std.square(), var, rtol=1e-9, atol=1e-12)
    else:
        assert bool((std.square() >= var * (1 - VARIANCE_RTOL)).all())
        assert float((std.square() / var).max()) > 1 + 1e-6  # the bound is at work
    # the isolated torques are the measured efforts less the streamed prediction, exactly
    measured = torch.from_numpy(s[cols].to_numpy("float64", copy=True))
    iso = torch.from_numpy(s[[f"{c}_isolated" for c in cols]].to_numpy("float64", copy=True))
    frame = read_dataset(path).frame
    recorded = torch.from_numpy(frame[cols].to_numpy("float64", copy=True))
    torch.testing.assert_close(measured, recorded, rtol=0, atol=0)
    torch.testing.assert_close(iso, measured - pred, rtol=0, atol=0)
    # latency per sample, wall and CPU, and the files: strict JSON, the stream's Parquet
    assert res.latency_ms["wall"]["n"] == len(frame)
    assert 0 < res.latency_ms["wall"]["p50"] <= res.latency_ms["wall"]["p99"]
    assert 0 < res.latency_ms["thread CPU"]["p50"]
    record = json.loads((tmp_path / REPLAY_JSON).read_text(),
                        parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    assert record["info"]["variance_rank"] == rank
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / STREAM_PARQUET), s)
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_the_payload_is_found_within_its_std(setup: dict[str, Any], tmp_path: Path) -> None:
    """The loaded twin of a run the model never saw: the 1.5 kg box within 3 std of the
    replay's mass (the std's promise); the payload-free run: zero within 3 std. And the
    payload is not vacuous: the box many std away from nothing, its std under a quarter of
    the mass."""
    loaded = replay_recording(setup["ckpt"], setup["runs"]["l4"], out_dir=None).payload
    free = replay_recording(setup["ckpt"], setup["runs"]["a4"], out_dir=None).payload
    assert loaded["identified"] and free["identified"], (loaded, free)
    assert abs(loaded["mass_kg"] - 1.5) <= 3 * loaded["mass_std"], loaded
    assert abs(free["mass_kg"]) <= 3 * free["mass_std"], free
    assert loaded["mass_kg"] > 5 * loaded["mass_std"], loaded
    assert loaded["mass_std"] < 0.25 * 1.5, loaded
    # the effort-only simulation records torques: no drive-gain uncertainty by default
    assert loaded["gain_std"] == 0.0


def test_the_payload_is_isolate_payload_of_the_stream(setup: dict[str, Any]) -> None:
    """The replay's payload is isolate_payload over its own streamed torques with the
    model's exact variance: the batch isolation of the same checkpoint gives the same mass
    and std to rounding (the stream equals the batch to ~1e-12 N m), at the deployed
    default rank too (its bound is not what sizes the payload's std)."""
    from torch_payload.usecases.effort_isolation import isolate_payload

    path = setup["runs"]["l4"]
    rep = replay_recording(setup["ckpt"], path, out_dir=None, rank=8).payload
    model = EffortGP.load_from_checkpoint(str(setup["ckpt"]))
    assert model.gp.prior is not None
    batch = isolate_payload(read_dataset(path), model, model.gp.prior)
    assert rep["mass_kg"] == pytest.approx(batch.mass_kg, rel=1e-8)
    assert rep["mass_std"] == pytest.approx(batch.mass_std, rel=1e-6)


def test_refusals_name_the_input(setup: dict[str, Any], tmp_path: Path) -> None:
    runs = setup["runs"]
    model = EffortGP.load_from_checkpoint(str(setup["ckpt"]))
    ds = read_dataset(runs["a4"])
    other = dataclasses.replace(ds.metadata, robot_hash=robot_hash(
        (REPO / "urdf" / "ur5e.urdf").read_text()))
    with pytest.raises(ValueError, match="robot description"):
        check_effort_model(model, Dataset(ds.frame, other))
    with pytest.raises(ValueError, match="qd_3"):
        check_effort_model(model, Dataset(ds.frame.drop(columns="qd_3"), ds.metadata))
    no_effort = dataclasses.replace(ds.metadata, extra={**ds.metadata.extra,
                                                        "effort_source": "none (zeros)"})
    with pytest.raises(ValueError, match="effort_1"):
        check_effort_model(model, Dataset(ds.frame, no_effort))
    with pytest.raises(ValueError, match="--trajectory 7"):
        replay_recording(setup["ckpt"], runs["a4"], out_dir=tmp_path, trajectory_id=7)
    with pytest.raises(ValueError, match="--gain-std"):
        replay_recording(setup["ckpt"], runs["a4"], out_dir=tmp_path, gain_std=-1.0)
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_the_predictor_runs_one_sample_on_one_thread(setup: dict[str, Any]) -> None:
    from torch_payload.models.fast import num_threads

    model = EffortGP.load_from_checkpoint(str(setup["ckpt"]))
    predictor = EffortStreamPredictor(model.gp)
    seen: list[int] = []
    module = predictor._module

    def spy(x: torch.Tensor, variance: bool) -> Any:
        seen.append(torch.get_num_threads())
        return module(x, variance)

    predictor._module = spy  # type: ignore[assignment]
    x = _inputs(model, setup["runs"]["a4"])
    with num_threads(2):
        predictor(x[:1])
        predictor(x[:5])
        assert torch.get_num_threads() == 2
    assert seen == [1, 2]
    assert predictor.info["variance_rank"] == 32  # the default rank, at M = 32
