"""The live loop: streaming equals batch prediction, mismatched models are refused."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from torch_payload.datasets import SENSOR_COLUMNS, read_dataset
from torch_payload.lightning import EffortGP, PayloadDataModule, WrenchGP
from torch_payload.models import NewtonEulerPredictor, SerialPredictor
from torch_payload.models.fast import num_threads
from torch_payload.sim import default_urdf_path
from torch_payload.usecases.live import KNOWN_OFFSET_STD, check_models, run_live, stream

TRAIN = {"dataset": "cartesian", "trajectories": 6, "chain_length": 6, "seed": 0}


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("live")
    out = {}
    for name, cls in (("effort", EffortGP), ("wrench", WrenchGP)):
        dm = PayloadDataModule(str(root / "train.parquet"), generate=TRAIN, subsample=600,
                               batch_size=300, val_fraction=0.2, test_fraction=0.0)
        trainer = pl.Trainer(max_epochs=1, accelerator="cpu", devices=1, logger=False,
                             enable_checkpointing=False, enable_progress_bar=False,
                             enable_model_summary=False)
        trainer.fit(cls(num_inducing=16), datamodule=dm)
        out[name] = root / f"{name}.ckpt"
        trainer.save_checkpoint(out[name])
    out["root"] = root
    return out


def test_streaming_equals_batched_prediction(checkpoints: dict[str, Path]) -> None:
    effort = EffortGP.load_from_checkpoint(str(checkpoints["effort"]))
    wrench = WrenchGP.load_from_checkpoint(str(checkpoints["wrench"]))
    serial = SerialPredictor(effort.gp, wrench.gp).precompute(variance=False)
    ds = read_dataset(checkpoints["root"] / "train.parquet")
    phi = torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64)
    baseline = NewtonEulerPredictor(phi, default_urdf_path())
    sensors = torch.from_numpy(ds.frame[SENSOR_COLUMNS].to_numpy(copy=True)[:60])
    res = stream(serial, baseline, sensors)
    with torch.no_grad():
        batched = serial(sensors, variance=False)
        nb = baseline(sensors)
    # one row at a time vs all rows in one matmul: rounding only (float32 GP, float64 NE)
    torch.testing.assert_close(res["serial_wrench"], batched.wrench, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(res["ne_wrench"], nb.wrench, rtol=1e-10, atol=1e-10)
    assert len(res["t_serial"]) == 60 and min(res["t_serial"]) > 0


def test_mismatched_models_are_refused(checkpoints: dict[str, Path]) -> None:
    effort = EffortGP.load_from_checkpoint(str(checkpoints["effort"]))
    wrench = WrenchGP.load_from_checkpoint(str(checkpoints["wrench"]))
    ok = {"robot_hash": effort.robot_hash, "dataset": "cartesian", "seed": 5}
    check_models(effort, wrench, **ok)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="swapped --effort and --wrench"):
        check_models(wrench, effort, **ok)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="another robot description"):
        check_models(effort, wrench, robot_hash="0" * 64, dataset="cartesian", seed=5)
    with pytest.raises(ValueError, match="--seed: 0 is a seed of the effort model's training"):
        check_models(effort, wrench, robot_hash=str(effort.robot_hash), dataset="cartesian",
                     seed=0)


def test_run_live_writes_metrics_and_the_baseline_isolates_zero(
        checkpoints: dict[str, Path], tmp_path: Path) -> None:
    result = run_live(checkpoints["effort"], checkpoints["wrench"], trajectories=2, seed=3,
                      out_dir=tmp_path, progress=False, calibration_s=5.0, identify=True)

    def no_nan(token: str) -> None:
        raise AssertionError(f"live.json is not strict JSON: {token}")

    saved = json.loads((tmp_path / "live.json").read_text(), parse_constant=no_nan)
    # no payload: the online runs estimate (near) nothing, and have no errors to score
    ft = saved["online"]["F/T, calibrated gripper subtracted"]
    assert abs(ft["final_mass_kg"]) < 0.05 and ft["convergence"][0]["truth"] is None
    assert (tmp_path / "live.png").stat().st_size > 1000
    assert set(saved["metrics"]) == set(result.metrics)
    # noise-free gripper-only data and a gripper phi identified from noise-free data: the
    # baseline's isolated wrench is zero to the identification's accuracy
    assert result.info["isolation_rmse"]["Newton-Euler"]["force_rmse_N"] < 1e-3
    assert result.latency_ms["serial"]["p99"] > 0
    assert np.isfinite(result.metrics["isolation (serial)"]["rmse"])


def test_run_live_rezeroed_at_rest_on_a_drifting_unit(checkpoints: dict[str, Path],
                                                      tmp_path: Path) -> None:
    """A perturbed unit's F/T drift: with --tare rest the baseline's isolation with a payload
    stays small (the tare comes from a gripper-only run of the same trajectories); the
    recorded tare says so. Bound: the drift left within a trajectory (< 0.1 N) plus the
    unit's gripper calibration error."""
    with pytest.raises(ValueError, match="--tare: expected none or rest"):
        run_live(checkpoints["effort"], checkpoints["wrench"], tare="zero")
    kw: dict[str, Any] = {"trajectories": 3, "seed": 3, "progress": False,
                          "calibration_s": 5.0, "plant": "perturbed", "plant_seed": 2,
                          "payload": "box:mass=1.0,size=0.1x0.1x0.1"}
    tared = run_live(checkpoints["effort"], checkpoints["wrench"], out_dir=tmp_path / "t",
                     tare="rest", **kw)
    raw = run_live(checkpoints["effort"], checkpoints["wrench"], out_dir=tmp_path / "r",
                   tare="none", **kw)
    assert tared.info["tare"] == "rest" and raw.info["tare"] == "none"
    force = tared.info["isolation_rmse"]["Newton-Euler"]["force_rmse_N"]
    untared = raw.info["isolation_rmse"]["Newton-Euler"]["force_rmse_N"]
    assert force < 0.2 and force < 0.5 * untared, (force, untared)


def test_live_identify_runs_the_online_estimator_on_the_stream(
        checkpoints: dict[str, Path], tmp_path: Path) -> None:
    """--identify: the online estimator over the live stream. Noise-free, on the F/T route
    with the calibrated gripper it finds the payload; on the GP-isolated wrench it finds
    what the batch fit of the same isolated stream finds (these tiny GPs isolate badly, so
    that is the check, not the truth)."""
    result = run_live(checkpoints["effort"], checkpoints["wrench"], trajectories=2, seed=3,
                      out_dir=tmp_path, progress=False, calibration_s=5.0,
                      payload="box:mass=1.0,size=0.1x0.1x0.1", identify=True)
    ft = result.online["F/T, calibrated gripper subtracted"]
    iso = result.online["the GP-isolated payload wrench (std without the GPs' error)"]
    assert ft.convergence[0]["final_mass_error_pct"] < 1.0, ft.convergence
    batch = result.payload_identified["serial"]["mass_kg"]
    assert abs(float(iso.final.mass) - batch) < 0.02 * abs(batch) + 0.01, (iso.final, batch)
    saved = json.loads((tmp_path / "live.json").read_text())
    assert set(saved["online"]) == set(result.online)
    assert "online identification, F/T" in result.table()


REALISTIC_BOX: dict[str, Any] = {"trajectories": 3, "seed": 11, "progress": False,
                                 "calibration_s": 5.0, "noise": "realistic",
                                 "payload": "box:mass=1.0,size=0.1x0.1x0.1"}


@pytest.fixture(scope="module")
def realistic_tared(checkpoints: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
                    ) -> Any:
    """A tared (the default) live run with realistic noise and a 1 kg box, --identify."""
    out = tmp_path_factory.mktemp("live_realistic")
    return run_live(checkpoints["effort"], checkpoints["wrench"], out_dir=out, identify=True,
                    **REALISTIC_BOX)


def test_a_tared_run_does_not_estimate_the_offsets_again(realistic_tared: Any) -> None:
    """After the tare the online estimators' offsets stay at zero: their prior std
    (KNOWN_OFFSET_STD, 1e-7 N) is what bounds them, a million times below the noise, and
    the notes say they are known."""
    from torch_payload.rigid_body.recursive import OFFSET_NAMES

    result = realistic_tared
    assert result.info["tare"] == "rest" and result.info["offsets_known"]
    for name, run in result.online.items():
        cols = [run.names.index(n) for n in OFFSET_NAMES]
        offsets = np.abs(run.estimate[:, cols])
        # 10 prior std: what a prior of 1e-7 N lets through at most (a 10-sigma move)
        limit = 10 * np.asarray(KNOWN_OFFSET_STD)
        assert (offsets <= limit).all(), (name, offsets.max(0))
        assert any("known after the tare" in n for n in run.notes), run.notes
    assert any("not estimated again" in n for n in result.info["notes"])


def test_known_offsets_identify_the_box_from_the_isolated_wrench(realistic_tared: Any
                                                                 ) -> None:
    """Cartesian paths barely turn the sensor, so offsets estimated again trade off against
    m and m c; known after the tare, the mass from the Newton–Euler isolated wrench is
    within 2 %. Why 2 % is a fair bound for this noise: the tare's own offset error is the
    F/T noise (0.1 N) over the ~30 rest samples of a trajectory, 0.02 N or 0.2 % of the
    box's weight, and the gripper's calibration from a 5 s excitation adds about as much;
    2 % is the issue's target and several times both."""
    for name in ("Newton-Euler", "serial"):
        got = realistic_tared.payload_identified[name]
        assert got["offsets"] == "offsets known (tare)" and got["identified"], got
        again = got["ols_offsets_estimated"]
        assert got["mass_error_pct"] < 2.0, (name, got)
        assert got["mass_error_pct"] < again["mass_error_pct"], (name, got, again)
        # a Cartesian path holds the tool's orientation: named static, the centre of mass
        # along gravity is not seen; across gravity it is, from the torque's m c x g
        assert got["static"] and got["com_across_gravity_error_mm"] < 5.0, (name, got)
    assert realistic_tared.info["offsets_separated_by_motion"] is False


def test_isolation_is_judged_against_the_noise_free_twin(realistic_tared: Any) -> None:
    """Realistic noise: the truth is the twin's exact payload wrench; force and torque
    RMSE are reported apart. The Newton–Euler isolation cannot beat the sensor's white
    noise (0.1 N, 0.005 N m per axis, FT 300 datasheet) against the exact truth, and with
    the tare it stays within 3 times it."""
    info = realistic_tared.info
    assert "twin" in info["isolation_truth"]
    ne = info["isolation_rmse"]["Newton-Euler"]
    assert 0.9 * 0.1 < ne["force_rmse_N"] < 3 * 0.1, ne
    assert 0.9 * 0.005 < ne["torque_rmse_Nm"] < 3 * 0.005, ne
    assert "force RMSE" in realistic_tared.table()
    # the effort model per joint beside the recording's effort noise and the R^2 it allows
    joints = info["effort_per_joint"]
    assert [j["noise_std_Nm"] for j in joints] == [0.3, 0.3, 0.3, 0.06, 0.06, 0.06]
    for j in joints:
        assert j["r2_ceiling"] < 1 and j["rmse_over_noise"] == j["rmse_Nm"] / j["noise_std_Nm"]
    assert "ceiling" in realistic_tared.table()


def test_without_a_rest_the_default_tare_refuses_with_what_to_do(
        checkpoints: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A recording that does not start at rest (here: a rest threshold that no noisy qd
    meets) cannot be re-zeroed: `live` refuses with one line naming --tare none, exit 2."""
    from torch_payload.cli.main import main
    from torch_payload.usecases import tare

    original = tare.tare_at_rest

    def no_rest(*args: Any, **kw: Any) -> Any:
        return original(*args, **{**kw, "rest_velocity": 1e-12})

    monkeypatch.setattr(tare, "tare_at_rest", no_rest)
    code = main(["live", "--effort", str(checkpoints["effort"]), "--wrench",
                 str(checkpoints["wrench"]), "--trajectories", "1", "--seed", "3",
                 "--noise", "realistic", "--out-dir", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "does not start at rest" in err[0] and "--tare none" in err[0], err
    assert not (tmp_path / "live.json").exists()


def test_the_stream_runs_on_one_thread_and_restores_the_count(
        checkpoints: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    effort = EffortGP.load_from_checkpoint(str(checkpoints["effort"]))
    wrench = WrenchGP.load_from_checkpoint(str(checkpoints["wrench"]))
    serial = SerialPredictor(effort.gp, wrench.gp).precompute(variance=False)
    ds = read_dataset(checkpoints["root"] / "train.parquet")
    baseline = NewtonEulerPredictor(torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64),
                                    default_urdf_path())
    seen: list[int] = []
    forward = baseline.forward

    def spy(x: torch.Tensor) -> Any:
        seen.append(torch.get_num_threads())
        return forward(x)

    monkeypatch.setattr(baseline, "forward", spy)
    before = torch.get_num_threads()
    with num_threads(2):
        stream(serial, baseline,
               torch.from_numpy(ds.frame[SENSOR_COLUMNS].to_numpy(copy=True)[:5]))
        assert torch.get_num_threads() == 2
    assert seen == [1] * 5 and torch.get_num_threads() == before
