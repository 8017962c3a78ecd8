"""What ``live`` does by default: the fast low-rank predictor per sample (its mean the exact
one, its std never below it), the F/T tare at each rest, the offsets then known (not
estimated again, online too), and the unknowns a motion cannot separate named."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from torch_payload.datasets import SENSOR_COLUMNS, read_dataset
from torch_payload.lightning import EffortGP, PayloadDataModule, WrenchGP
from torch_payload.models import NewtonEulerPredictor, SerialPredictor
from torch_payload.models.export import VARIANCE_RTOL
from torch_payload.sim import GenerationConfig, default_urdf_path, generate_dataset
from torch_payload.usecases.live import (
    KNOWN_OFFSET_STD,
    FastPrior,
    LivePredictor,
    _training_tare_notes,
    stream,
    unseparated_unknowns,
)

TRAIN = {"dataset": "cartesian", "trajectories": 4, "chain_length": 4, "seed": 0,
         "noise": "realistic"}
#: 48 inducing points and rank 8: the low-rank variance drops eigenpairs (its bound is at
#: work), as at the study's 2,100 points and rank 32
M, RANK = 48, 8


def _fit(root: Path, cls: Any, features: str, prior: str) -> Path:
    dm = PayloadDataModule(str(root / "train.parquet"), generate=TRAIN, subsample=600,
                           batch_size=300, val_fraction=0.2, test_fraction=0.0)
    trainer = pl.Trainer(max_epochs=1, accelerator="cpu", devices=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False)
    trainer.fit(cls(features=features, num_inducing=M, prior=prior, plot_trajectory=None),
                datamodule=dm)
    path = root / f"{features}_{prior}.ckpt"
    trainer.save_checkpoint(path)
    return path


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Effort and wrench GPs, with the calibrated physics prior (the README's recommended
    models) and without, trained on a small realistic-noise recording."""
    root = tmp_path_factory.mktemp("live_defaults")
    out: dict[str, Any] = {"root": root}
    for prior in ("rigid_body_calibrated", "none"):
        wf = "wrench_qd" if prior != "none" else "wrench"
        out[prior] = (_fit(root, EffortGP, "effort", prior), _fit(root, WrenchGP, wf, prior))
    return out


def _sensors(root: Path, n: int) -> torch.Tensor:
    ds = read_dataset(root / "train.parquet")
    return torch.from_numpy(ds.frame[SENSOR_COLUMNS].to_numpy(np.float64, copy=True)[:n])


@pytest.mark.parametrize("prior", ["rigid_body_calibrated", "none"])
def test_the_fast_path_mean_is_the_exact_one_and_its_std_never_below(
        models: dict[str, Any], prior: str) -> None:
    """LivePredictor (the deployed TorchScript GPs, rank 8 of 48, the physics prior by
    compiled code) against the exact serial predictor (FastSVGP, exact variance), one
    sample at a time through ``stream`` as ``live`` runs it. Mean: both float64, the same
    formula, so 1e-6 relative (+1e-9 absolute for outputs near zero) is rounding with
    room. Variance: the bound of models/export.py, never below the exact one but for the
    float32 factors' rounding (VARIANCE_RTOL)."""
    e_path, w_path = models[prior]
    effort = EffortGP.load_from_checkpoint(str(e_path))
    wrench = WrenchGP.load_from_checkpoint(str(w_path))
    fast = LivePredictor(effort.gp, wrench.gp, rank=RANK)
    assert fast.info["variance_rank"] == [RANK, RANK]
    exact = SerialPredictor(effort.gp, wrench.gp).precompute(variance=True)
    sensors = _sensors(models["root"], 120)
    ds = read_dataset(models["root"] / "train.parquet")
    baseline = NewtonEulerPredictor(torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64),
                                    default_urdf_path())
    res = stream(fast, baseline, sensors, variance=True)
    with torch.no_grad():
        want = exact(sensors, variance=True)
        batched = fast(sensors, variance=True)
    for got, ref in ((res["serial_wrench"], want.wrench), (res["serial_effort"], want.effort),
                     (res["serial_isolated"], want.isolated)):
        assert ref is not None
        torch.testing.assert_close(got, ref.to(got), rtol=1e-6, atol=1e-9)
    assert want.wrench_var is not None and batched.wrench_var is not None
    std_exact = want.wrench_var.sqrt()
    assert (res["serial_wrench_std"] >= std_exact * (1 - VARIANCE_RTOL)).all()
    assert batched.effort_var is not None and want.effort_var is not None
    assert (batched.effort_var >= want.effort_var * (1 - VARIANCE_RTOL)).all()
    # the rank is below M: the std is a bound, not the exact one (else the test shows nothing)
    assert float((res["serial_wrench_std"] / std_exact).max()) > 1 + 1e-3
    assert len(res["t_serial"]) == len(sensors)


def test_one_row_in_numpy_is_the_torchscript_batch(models: dict[str, Any]) -> None:
    """LivePredictor's one-row path (RowGP: the GPs in numpy, what ``live`` runs per
    sample) against its batch path (the deployed TorchScript), row by row: the same float64
    mean formula (1e-12), the variance's float32 factor summed in another order (1e-6
    relative); a ``(30,)`` row gives ``(6,)`` outputs."""
    e_path, w_path = models["rigid_body_calibrated"]
    effort = EffortGP.load_from_checkpoint(str(e_path))
    wrench = WrenchGP.load_from_checkpoint(str(w_path))
    live = LivePredictor(effort.gp, wrench.gp, rank=RANK)
    sensors = _sensors(models["root"], 40)
    with torch.no_grad():
        batch = live(sensors, variance=True)
        rows = [live(sensors[i:i + 1], variance=True) for i in range(len(sensors))]
        flat = live(sensors[3], variance=False)
    for name in ("wrench", "isolated", "effort", "wrench_var", "effort_var"):
        want = getattr(batch, name)
        got = torch.cat([getattr(r, name) for r in rows])
        assert got.shape == want.shape == (40, 6), name
        tol = 1e-6 if name.endswith("_var") else 1e-12
        torch.testing.assert_close(got, want, rtol=tol, atol=1e-12, msg=name)
    assert flat.wrench.shape == (6,) and flat.wrench_var is None
    torch.testing.assert_close(flat.wrench, batch.wrench[3], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("rank", [RANK, None])
def test_row_gp_is_the_deployed_gp(models: dict[str, Any], rank: int | None) -> None:
    """RowGP over a deployed GP without a prior: the exact float64 variance (rank None,
    1e-12) and the float32 factor (1e-6 relative), the mean to 1e-12; a GP whose deployed
    module holds a physics prior is refused (the caller adds the prior)."""
    from torch_payload.models.export import RowGP, deploy_gp

    gp = EffortGP.load_from_checkpoint(str(models["none"][0])).gp
    dg = deploy_gp(gp, rank=rank)
    x = _sensors(models["root"], 30)[:, [SENSOR_COLUMNS.index(c)
                                         for c in gp.feature_set.inputs]]
    mean, var = dg(x)
    row = RowGP(dg.module)
    got = [row(r.numpy(), True) for r in x]
    np.testing.assert_allclose(np.stack([m for m, _ in got]), mean.numpy(), rtol=1e-12,
                               atol=1e-12)
    assert var is not None
    np.testing.assert_allclose(np.stack([v for _, v in got]), var.numpy(),
                               rtol=1e-12 if rank is None else 1e-6, atol=1e-12)
    assert row(x[0].numpy(), False)[1] is None
    with_prior = EffortGP.load_from_checkpoint(str(models["rigid_body_calibrated"][0])).gp
    with pytest.raises(ValueError, match="without a physics prior"):
        RowGP(deploy_gp(with_prior, rank=RANK).module)


def test_the_compiled_prior_equals_the_prior_module(models: dict[str, Any]) -> None:
    """FastPrior (FastChain's straight-line code of the calibrated chain) against
    RigidBodyPrior.forward, one row and a batch; both float64 physics, so 1e-9 (the
    ripple's angles reach ~8,000 rad: float64 sines are still good to ~1e-12 there)."""
    for path, cls in zip(models["rigid_body_calibrated"], (EffortGP, WrenchGP), strict=True):
        gp = cls.load_from_checkpoint(str(path)).gp
        assert gp.prior is not None
        if cls is EffortGP:  # the calibrated friction's shape is in both
            assert bool((gp.prior.friction_shape != 0).any())
        x = _sensors(models["root"], 50)[:, [SENSOR_COLUMNS.index(c)
                                             for c in gp.feature_set.inputs]]
        fast = FastPrior(gp.prior)
        with torch.no_grad():
            want = gp.prior(x).numpy()
        np.testing.assert_allclose(fast(x.numpy()), want, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fast(x[:1].numpy()), want[:1], rtol=1e-9, atol=1e-9)
    # one v_c per joint, one of them 0 (sign); a torque ripple (its term is evaluated
    # only when a coefficient is non-zero); and gains on the rigid-body torques
    gp = EffortGP.load_from_checkpoint(str(models["rigid_body_calibrated"][0])).gp
    assert gp.prior is not None
    with torch.no_grad():
        gp.prior.coulomb_velocity.copy_(torch.tensor([0.0, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2],
                                                     dtype=torch.float64))
        gp.prior.ripple.copy_(torch.randn(gp.prior.ripple.shape, dtype=torch.float64,
                                          generator=torch.Generator().manual_seed(3)))
        gp.prior.rigid_body_gain.copy_(torch.tensor([1.0, 0.9, 1.15, 1.0, 0.8, 1.0],
                                                    dtype=torch.float64))
        x = _sensors(models["root"], 50)[:, [SENSOR_COLUMNS.index(c)
                                             for c in gp.feature_set.inputs]]
        want = gp.prior(x).numpy()
    np.testing.assert_allclose(FastPrior(gp.prior)(x.numpy()), want, rtol=1e-9, atol=1e-9)


def _cli_live(models: dict[str, Any], out: Path, *extra: str) -> dict[str, Any]:
    from torch_payload.cli.main import main

    e_path, w_path = models["rigid_body_calibrated"]
    code = main(["live", "--effort", str(e_path), "--wrench", str(w_path), "--trajectories",
                 "2", "--seed", "5", "--noise", "realistic", "--out-dir", str(out), "--quiet",
                 *extra])
    assert code == 0
    return json.loads((out / "live.json").read_text())


def test_by_default_live_tares_and_uses_the_offsets_as_known(
        models: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`live` without --tare: re-zeroed at each rest; the payload from the isolated wrench
    is fitted with the offsets known and --identify's online estimators keep them at zero
    (their prior std KNOWN_OFFSET_STD; 10 of them is what a 10-sigma move could reach); a
    Cartesian path is named as not separating the centre of mass along gravity and the
    inertia; the latency it measured is printed."""
    saved = _cli_live(models, tmp_path, "--payload", "box:mass=1.0,size=0.1x0.1x0.1",
                      "--identify")
    printed = capsys.readouterr().out
    info = saved["info"]
    assert info["tare"] == "rest" and info["offsets_known"] is True
    assert info["variance_rank"] == [32, 32]  # the default rank, below the 48 points
    assert "m c along gravity" in info["unknowns_not_separated_by_motion"]
    assert not any(n.startswith("offset") for n in info["unknowns_not_separated_by_motion"])
    for name in ("serial", "Newton-Euler"):
        assert saved["payload_identified"][name]["offsets"] == "offsets known (tare)"
    for name, run in saved["online"].items():
        notes = run["notes"]
        assert any("known after the tare" in n for n in notes), (name, notes)
        assert any("does not separate m c along gravity" in n for n in notes), (name, notes)
    assert "latency serial: p50" in printed and "note: unknowns:" in printed


def test_a_tared_online_run_keeps_the_offsets_at_zero(models: dict[str, Any],
                                                     tmp_path: Path) -> None:
    """The online estimate of the six offsets after the default tare, sample by sample."""
    from torch_payload.rigid_body.recursive import OFFSET_NAMES
    from torch_payload.usecases.live import run_live

    e_path, w_path = models["rigid_body_calibrated"]
    result = run_live(e_path, w_path, trajectories=1, seed=5, noise="realistic",
                      payload="box:mass=1.0,size=0.1x0.1x0.1", out_dir=tmp_path,
                      progress=False, calibration_s=5.0, identify=True)
    assert result.info["tare"] == "rest"
    for name, run in result.online.items():
        cols = [run.names.index(n) for n in OFFSET_NAMES]
        assert (np.abs(run.estimate[:, cols]) <= 10 * np.asarray(KNOWN_OFFSET_STD)).all(), name


def test_the_unknowns_a_motion_does_not_separate_are_named(tmp_path: Path) -> None:
    """A Cartesian path (the tool's orientation held) does not separate the centre of mass
    along gravity and the inertia, nor, without a tare, the offsets; a 5 s excitation
    (the wrist turned through several orientations) separates every unknown."""
    paths = {}
    for kind, extra in (("cartesian", {"trajectories": 1}),
                        ("excitation", {"trajectories": 1, "excitation_duration": 5.0})):
        paths[kind] = tmp_path / f"{kind}.parquet"
        generate_dataset(GenerationConfig(dataset=kind, seed=3, noise="realistic", **extra),
                         paths[kind], progress=False)
    cart = read_dataset(paths["cartesian"])
    known, note, motion = unseparated_unknowns(cart, offsets_known=True)
    assert motion.static and "m c along gravity" in known and "Jzz" in known, known
    assert not any(n.startswith("offset") for n in known) and "does not separate" in note
    unknown, note, _ = unseparated_unknowns(cart, offsets_known=False)
    assert {"offset fx", "offset tz"} <= set(unknown) and "six F/T offsets" in note
    exc, note, motion = unseparated_unknowns(read_dataset(paths["excitation"]),
                                             offsets_known=False)
    assert exc == [] and "separates all of them" in note and motion.rotates, note


def test_a_wrench_model_trained_without_the_tare_is_named_with_what_to_do() -> None:
    """The wrench model's training summary says its realistic F/T data was not re-zeroed
    while `live` re-zeroes (the default): one note, naming `torch-payload tare`; trained on
    re-zeroed data: nothing to say."""
    raw = SimpleNamespace(data_summary={"ft_tared": [False], "noise_models": ["realistic"]})
    tared = SimpleNamespace(data_summary={"ft_tared": [True], "noise_models": ["realistic"]})
    notes = _training_tare_notes(raw, "rest", "realistic")
    assert len(notes) == 1 and "torch-payload tare" in notes[0]
    assert _training_tare_notes(tared, "rest", "realistic") == []
    assert "--tare none" in _training_tare_notes(tared, "none", "realistic")[0]
