"""The exported serial predictor: equal to the checkpoint's, low-rank variance within its
bound, loadable without the training stack, one thread for one sample, refusals."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torch_payload.models import FastSVGP, GPPredictor, SerialPredictor
from torch_payload.models.export import FORMAT, export_serial, load_predictor
from torch_payload.sim import GenerationConfig, default_urdf_path, generate_dataset

BATCH_SHAPES = [(), (1,), (7,), (2, 3)]


def _model(features: object, m: int, g: torch.Generator, prior: str = "none") -> GPPredictor:
    """A float64 GP with fitted standardizers and a q(u) far from the prior (random mean,
    covariance shrunk), as training leaves it; the numbers only need to be generic."""
    urdf = None if prior == "none" else default_urdf_path()
    model = GPPredictor(features, m, prior=prior, urdf=urdf).double()  # type: ignore[arg-type]
    fs = model.feature_set
    model.x_scaler.fit(torch.randn(300, fs.input_dim, generator=g, dtype=torch.float64))
    model.y_scaler.fit(3 * torch.randn(300, fs.num_tasks, generator=g, dtype=torch.float64))
    with torch.no_grad():
        strategy = model.svgp.base_strategy
        strategy.inducing_points.copy_(torch.randn(fs.num_tasks, m, fs.input_dim, generator=g))
        q = strategy._variational_distribution
        q.variational_mean.copy_(torch.randn(fs.num_tasks, m, generator=g, dtype=torch.float64))
        q.chol_variational_covar.mul_(0.3)
        strategy.variational_params_initialized.fill_(1)
    return model.eval()


def _fast(model: GPPredictor, rank: int | None) -> FastSVGP:
    return FastSVGP.from_svgp(
        model.svgp, variance=True, variance_rank=rank, x_mean=model.x_scaler.mean,
        x_std=model.x_scaler.std, y_mean=model.y_scaler.mean, y_std=model.y_scaler.std)


def _inputs(model: GPPredictor, n: int, g: torch.Generator) -> torch.Tensor:
    x = torch.randn(n, model.feature_set.input_dim, generator=g, dtype=torch.float64)
    return model.x_scaler.inverse(x)


def test_full_rank_is_the_exact_variance() -> None:
    g = torch.Generator().manual_seed(0)
    model = _model("effort", 24, g)
    x = _inputs(model, 50, g)
    mean, var = _fast(model, None).predict(x)
    mean_r, var_r = _fast(model, 24).predict(x)
    torch.testing.assert_close(mean_r, mean, rtol=0, atol=0)  # the mean is not touched
    # The same quadratic form through K^-1 h_j (entries up to 1/jitter = 1e6 in float64):
    # rounding ~1e-16 * 1e6 relative at worst; 1e-6 is the task's tolerance, far above it.
    assert float((var_r.sqrt() / var.sqrt() - 1).abs().max()) < 1e-6


@pytest.mark.parametrize("rank", [2, 6, 12, 20])
def test_low_rank_error_is_within_its_bound(rank: int) -> None:
    """|var_r - var| <= |gamma_{r+1}| ||K^-1 k(x)||^2 (fast.py's module doc), per output,
    computed here independently of the factor (float64 eigendecomposition of Delta)."""
    g = torch.Generator().manual_seed(1)
    model = _model("effort", 24, g)
    exact = _fast(model, None)
    x = _inputs(model, 60, g)
    _, var = exact.predict(x, observation_noise=False)
    _, var_r = _fast(model, rank).predict(x, observation_noise=False)
    strategy = model.svgp.base_strategy
    z = strategy.inducing_points.detach()
    kzz = model.svgp.covar_module(z).to_dense().detach()
    kzz = kzz + float(strategy.jitter_val) * torch.eye(24, dtype=kzz.dtype)
    L = torch.linalg.cholesky(kzz)
    S = strategy.variational_distribution.covariance_matrix.detach()
    delta = L @ (S - torch.eye(24, dtype=S.dtype)) @ L.mT
    gamma = torch.linalg.eigvalsh(delta).abs().sort(-1, descending=True).values  # (T, M)
    s = model.svgp.covar_module.outputscale.detach().reshape(-1)
    k = exact._kernel_rows(x) * s[:, None]  # (N, T, M) full kernel rows
    kinv_k = torch.cholesky_solve(k.permute(1, 2, 0), L)  # (T, M, N)
    bound = gamma[:, rank, None] * kinv_k.square().sum(1)  # (T, N), standardized units
    err = (var_r - var).abs() / model.y_scaler.std**2  # (N, T) back to standardized
    # 1e-9: rounding of the two float64 paths (O(1) variances)
    assert bool((err.T <= bound + 1e-9).all())
    assert float(err.max()) > 0  # a truncation that did something (rank < M)


def test_error_falls_with_rank() -> None:
    g = torch.Generator().manual_seed(2)
    model = _model("effort", 24, g)
    x = _inputs(model, 60, g)
    _, var = _fast(model, None).predict(x)
    errs = [float((_fast(model, r).predict(x)[1] - var).abs().max()) for r in (4, 12, 24)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-9 * float(var.max())


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A serial predictor with physics priors (traced into the file), exported exactly and
    at rank 4."""
    g = torch.Generator().manual_seed(3)
    serial = SerialPredictor(_model("effort", 10, g, "rigid_body"),
                             _model("wrench_qd", 10, g, "rigid_body"))
    root = tmp_path_factory.mktemp("export")
    return {"serial": serial, "g": g,
            "full": export_serial(serial, root / "full.pt", rank=None),
            "rank4": serial.export(root / "rank4.pt", rank=4)}


@pytest.mark.parametrize("batch", BATCH_SHAPES)
def test_exported_equals_the_predictor(exported: dict[str, object],
                                       batch: tuple[int, ...]) -> None:
    serial = exported["serial"]
    assert isinstance(serial, SerialPredictor)
    g = exported["g"]
    assert isinstance(g, torch.Generator)
    sensors = torch.randn(*batch, 30, generator=g, dtype=torch.float64)
    sensors[..., :18] *= 0.5  # joint states of a moving arm's scale (the prior's physics)
    ref = serial(sensors)  # GPyTorch's path on the float64 models
    assert ref.wrench_var is not None and ref.effort_var is not None
    for name in ("full", "rank4"):
        out = load_predictor(exported[name])(sensors)  # type: ignore[arg-type]
        assert out.wrench.shape == (*batch, 6) and out.isolated.shape == (*batch, 6)
        # mean: the same formulas in float64; GPyTorch's path agrees to ~1e-10 (fast.py)
        torch.testing.assert_close(out.wrench, ref.wrench, rtol=0, atol=1e-6)
        torch.testing.assert_close(out.effort, ref.effort, rtol=0, atol=1e-6)
        torch.testing.assert_close(out.isolated, ref.isolated, rtol=0, atol=1e-6)
    full = load_predictor(exported["full"])(sensors)  # type: ignore[arg-type]
    assert full.wrench_var is not None and full.effort_var is not None
    assert float((full.wrench_var.sqrt() / ref.wrench_var.sqrt() - 1).abs().max()) < 1e-6
    assert float((full.effort_var.sqrt() / ref.effort_var.sqrt() - 1).abs().max()) < 1e-6
    means = load_predictor(exported["rank4"])(sensors, variance=False)  # type: ignore[arg-type]
    assert means.wrench_var is None
    torch.testing.assert_close(means.wrench, ref.wrench, rtol=0, atol=1e-6)


def test_record_and_one_thread_for_one_sample(exported: dict[str, object]) -> None:
    predictor = load_predictor(exported["rank4"])  # type: ignore[arg-type]
    meta = predictor.metadata
    assert meta["format"] == FORMAT and meta["effort"]["variance_rank"] == 4
    assert meta["wrench"]["features"]["name"] == "wrench_qd" and meta["units"]["fx"] == "N"
    assert len(predictor.columns) == 30
    seen: list[int] = []
    module = predictor.module

    def recording(sensors: torch.Tensor, variance: bool) -> dict[str, torch.Tensor]:
        seen.append(torch.get_num_threads())
        return module(sensors, variance)

    predictor.module = recording  # type: ignore[assignment]
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        s = torch.zeros(5, 30, dtype=torch.float64)
        predictor(s[0])
        predictor(s[:1])
        predictor(s)
        assert seen == [1, 1, 2]  # one row on one thread; a batch on the process's count
        assert torch.get_num_threads() == 2  # restored
    finally:
        torch.set_num_threads(before)


_BLOCKED = """
import json, sys
for name in ("gpytorch", "linear_operator", "lightning", "lightning.pytorch",
             "pytorch_lightning"):
    sys.modules[name] = None   # any import of them now raises ImportError
import torch
path, sensors_path = sys.argv[1], sys.argv[2]
plain = torch.jit.load(path)
from torch_payload.models.export import load_predictor
sensors = torch.load(sensors_path)
out = load_predictor(path)(sensors)
print(json.dumps({"wrench": out.wrench.tolist(), "std": out.wrench_var.sqrt().tolist(),
                  "plain": plain(sensors, True)["wrench"].tolist(),
                  "loaded": sorted(m for m in sys.modules
                                   if m.split(".")[0] in ("gpytorch", "lightning",
                                                          "linear_operator")
                                   and sys.modules[m] is not None)}))
"""


def test_loads_and_runs_without_the_training_stack(exported: dict[str, object],
                                                    tmp_path: Path) -> None:
    sensors = 0.5 * torch.randn(3, 30, generator=torch.Generator().manual_seed(5),
                                dtype=torch.float64)
    torch.save(sensors, tmp_path / "sensors.pt")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-c", _BLOCKED, str(exported["rank4"]),
                          str(tmp_path / "sensors.pt")],
                         capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["loaded"] == []
    want = load_predictor(exported["rank4"])(sensors)  # type: ignore[arg-type]
    assert want.wrench_var is not None
    torch.testing.assert_close(torch.tensor(got["wrench"], dtype=torch.float64), want.wrench,
                               rtol=0, atol=1e-12)
    torch.testing.assert_close(torch.tensor(got["plain"], dtype=torch.float64), want.wrench,
                               rtol=0, atol=1e-12)
    torch.testing.assert_close(torch.tensor(got["std"], dtype=torch.float64),
                               want.wrench_var.sqrt(), rtol=0, atol=1e-12)


def test_refusals(exported: dict[str, object], tmp_path: Path) -> None:
    serial = exported["serial"]
    assert isinstance(serial, SerialPredictor)
    with pytest.raises(ValueError, match=r"rank: effort_model has 10 inducing points.*1\.\.10"):
        export_serial(serial, tmp_path / "p.pt", rank=11)
    with pytest.raises(ValueError, match=r"folder .*missing.* does not exist"):
        export_serial(serial, tmp_path / "missing" / "p.pt", rank=2)
    with pytest.raises(ValueError, match=r"is a folder"):
        export_serial(serial, tmp_path, rank=2)
    # a failed export leaves an existing file as it was, and no temporary file
    keep = tmp_path / "keep.pt"
    keep.write_bytes(b"old")
    with pytest.raises(ValueError):
        export_serial(serial, keep, rank=0)
    assert keep.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "keep.pt"]
    with pytest.raises(ValueError, match=r"keep\.pt: not a TorchScript file"):
        load_predictor(keep)
    other = tmp_path / "other.pt"
    torch.jit.save(torch.jit.script(torch.nn.Identity()), str(other))
    with pytest.raises(ValueError, match=r"other\.pt: expected a torch_payload predictor"):
        load_predictor(other)
    with pytest.raises(FileNotFoundError):
        load_predictor(tmp_path / "nothing.pt")
    predictor = load_predictor(exported["rank4"])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"sensors: expected \(\.\.\., 30\)"):
        predictor(torch.zeros(29, dtype=torch.float64))


# ---------------------------------------------------------------- from checkpoints, CLI


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """EffortGP and WrenchGP checkpoints trained a few steps on tiny simulated data."""
    import lightning.pytorch as pl

    from torch_payload.lightning import EffortGP, PayloadDataModule, WrenchGP

    root = tmp_path_factory.mktemp("ckpt")
    data = root / "tiny.parquet"
    generate_dataset(GenerationConfig(trajectories=4, chain_length=4, seed=0), data,
                     progress=False)
    out = {}
    for name, cls in (("effort", EffortGP), ("wrench", WrenchGP)):
        pl.seed_everything(0, verbose=False)
        dm = PayloadDataModule(str(data), subsample=600, batch_size=200, seed=0,
                               val_fraction=0.2, test_fraction=0.2)
        trainer = pl.Trainer(accelerator="cpu", devices=1, default_root_dir=str(root),
                             enable_progress_bar=False, enable_model_summary=False,
                             logger=False, enable_checkpointing=False, num_sanity_val_steps=0,
                             max_steps=6, limit_val_batches=0)
        trainer.fit(cls(num_inducing=12, lr=0.05), datamodule=dm)
        out[name] = root / f"{name}.ckpt"
        trainer.save_checkpoint(out[name])
    out["data"] = data
    return out


def test_from_checkpoints_export_equals_predict_frame(checkpoints: dict[str, Path],
                                                      tmp_path: Path) -> None:
    from torch_payload.datasets import SENSOR_COLUMNS, WRENCH_COLUMNS, read_dataset

    serial = SerialPredictor.from_checkpoints(checkpoints["effort"], checkpoints["wrench"])
    frame = read_dataset(checkpoints["data"]).frame.iloc[::40]
    ref = serial.predict_frame(frame)  # the checkpoint's prediction (fast path, float64)
    sensors = torch.as_tensor(frame[list(SENSOR_COLUMNS)].to_numpy(copy=True))
    for rank in (None, 12, 3):
        out = load_predictor(serial.export(tmp_path / f"p{rank}.pt", rank=rank))(sensors)
        assert out.wrench_var is not None
        pred = torch.as_tensor(ref[[f"{c}_pred" for c in WRENCH_COLUMNS]].to_numpy(copy=True))
        iso = torch.as_tensor(ref[[f"{c}_isolated" for c in WRENCH_COLUMNS]].to_numpy(copy=True))
        std = torch.as_tensor(ref[[f"{c}_std" for c in WRENCH_COLUMNS]].to_numpy(copy=True))
        torch.testing.assert_close(out.wrench, pred, rtol=0, atol=1e-6)
        torch.testing.assert_close(out.isolated, iso, rtol=0, atol=1e-6)
        err = float((out.wrench_var.sqrt() / std - 1).abs().max())
        if rank is None:  # the exact variance
            assert err < 1e-6
        elif rank == 12:  # full rank (M = 12), float32 factors: std to float32's rounding
            assert err < 1e-5  # (1.1e-6 measured; float32's unit rounding is 6e-8)
        else:
            assert err > 1e-2  # truncated (1.7 measured)


def _cli(argv: list[str]) -> int:
    from torch_payload.cli import export as export_cli

    parser = argparse.ArgumentParser(prog="torch-payload")
    export_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


def test_cli_export_and_its_refusals(checkpoints: dict[str, Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli._args import CommandError

    e, w = str(checkpoints["effort"]), str(checkpoints["wrench"])
    out = tmp_path / "predictor.pt"
    assert _cli(["export", "--effort-ckpt", e, "--wrench-ckpt", w, "--out", str(out),
                 "--rank", "4"]) == 0
    assert "rank 4 per output" in capsys.readouterr().out
    assert load_predictor(out).metadata["wrench"]["variance_rank"] == 4
    assert _cli(["export", "--effort-ckpt", e, "--wrench-ckpt", w, "--out",
                 str(tmp_path / "full.pt"), "--rank", "full"]) == 0
    assert load_predictor(tmp_path / "full.pt").metadata["effort"]["variance_rank"] is None
    cases = [
        (["--effort-ckpt", w, "--wrench-ckpt", w, "--out", str(out)], r"effort_checkpoint"),
        (["--effort-ckpt", e, "--wrench-ckpt", e, "--out", str(out)], r"wrench_checkpoint"),
        (["--effort-ckpt", e, "--wrench-ckpt", w, "--out", str(out), "--rank", "13"],
         r"--rank 13: the effort model has 12 inducing points"),
        (["--effort-ckpt", e, "--wrench-ckpt", w, "--out", e], r"same file as the input"),
        (["--effort-ckpt", str(tmp_path / "no.ckpt"), "--wrench-ckpt", w, "--out", str(out)],
         r"--effort-ckpt .*no such file"),
        (["--effort-ckpt", e, "--wrench-ckpt", w, "--out", str(tmp_path / "x" / "p.pt")],
         r"does not exist"),
    ]
    before = out.read_bytes()
    for argv, message in cases:
        with pytest.raises(CommandError, match=message):
            _cli(["export", *argv])
    assert out.read_bytes() == before  # refused before any work: nothing overwritten
    with pytest.raises(SystemExit):
        _cli(["export", "--effort-ckpt", e, "--wrench-ckpt", w, "--out", str(out),
              "--rank", "0"])


# ------------------------------------------------- bounded low-rank variance, recalibration


def _model_with_inflated_covariance(m: int, g: torch.Generator) -> GPPredictor:
    """A model whose whitened covariance S exceeds I in some directions (as an Adam-trained
    q(u) can), so that truncating Delta drops positive eigenvalues."""
    model = _model("effort", m, g)
    with torch.no_grad():
        q = model.svgp.base_strategy._variational_distribution
        chol = torch.randn(q.chol_variational_covar.shape, generator=g, dtype=torch.float64)
        q.chol_variational_covar.copy_(0.4 * chol.tril())
    return model


@pytest.mark.parametrize("rank", [2, 6, 12])
def test_bounded_variance_never_under_reports(rank: int, tmp_path: Path) -> None:
    """The exported rank-r variance plus its bound is >= the exact one everywhere (the
    bound of export.truncated_variance), while the rank-r form alone is below it somewhere
    (so the bound is what holds it up)."""
    from torch_payload.models.export import exact_variance, posterior_parts

    g = torch.Generator().manual_seed(11)
    serial = SerialPredictor(_model_with_inflated_covariance(24, g), _model("wrench", 12, g))
    path = export_serial(serial, tmp_path / "p.pt", rank=rank)
    meta = load_predictor(path).metadata["effort"]["variance"]
    assert meta["form"] == "low_rank_bounded" and meta["factor_dtype"] == "float32"
    assert sum(meta["dropped_positive_eigenvalues"]) > 0
    gp = load_predictor(path).module.effort
    model = serial.effort_model
    assert isinstance(model, GPPredictor)
    z = model.x_scaler.inverse(model.svgp.inducing_points.detach()[0].to(torch.float64))
    x = torch.cat([_inputs(model, 300, g), z, z + 0.05 * torch.randn(z.shape, generator=g,
                                                                       dtype=torch.float64)])
    exact = exact_variance(model.precompute(variance=False), None, x,
                           posterior_parts(model.svgp))
    _, var = gp(x, True)
    # float32 factors: the form rounds to ~1e-7 of its size (VARIANCE_RTOL = 1e-5 allowed)
    assert float((var / exact).min()) >= 1 - 1e-5
    unbounded = var - gp.var_bound * gp.var_scale
    assert float((unbounded / exact).min()) < 1 - 1e-3


def test_truncated_variance_without_positive_eigenvalues_has_no_bound() -> None:
    """S <= I (the closed-form q(u)): every eigenvalue of Delta is <= 0, nothing to bound,
    and dropping them can only raise the variance."""
    from torch_payload.models.export import posterior_parts, truncated_variance

    g = torch.Generator().manual_seed(12)
    model = _model("effort", 20, g)  # S = 0.09 I
    chol, covar, s = posterior_parts(model.svgp)
    factor, sign, bound, info = truncated_variance(chol, covar, s, 5)
    assert factor.shape == (6, 20, 5) and sign.shape == (6, 5)
    assert bool((sign == -1).all()) and bool((bound == 0).all())
    assert info["dropped_positive_eigenvalues"] == [0] * 6


def test_float32_factors_match_float64(tmp_path: Path) -> None:
    """The float32 factors give the float64 factors' variance to float32 rounding."""
    g = torch.Generator().manual_seed(13)
    serial = SerialPredictor(_model("effort", 30, g), _model("wrench", 30, g))
    s = torch.randn(40, 30, generator=g, dtype=torch.float64)
    out = {d: load_predictor(export_serial(serial, tmp_path / f"{d}.pt", rank=10,
                                           factor_dtype=d))(s)
           for d in (torch.float32, torch.float64)}
    a, b = out[torch.float32], out[torch.float64]
    assert a.wrench_var is not None and b.wrench_var is not None
    torch.testing.assert_close(a.wrench, b.wrench, rtol=0, atol=0)  # the mean is float64
    # ~sqrt(M) 2^-24 relative of the quadratic form, O(1) here: 1e-5 leaves room
    torch.testing.assert_close(a.wrench_var, b.wrench_var, rtol=1e-5, atol=0)
    with pytest.raises(ValueError, match=r"factor_dtype: expected torch.float32"):
        export_serial(serial, tmp_path / "x.pt", rank=10, factor_dtype=torch.float16)


def test_variance_scale_of_a_fast_svgp_scales_the_exported_variance(tmp_path: Path) -> None:
    """FastSVGP.variance_scale (a std recalibration, (T,), default ones) multiplies the
    exported variance of y; the mean is untouched."""
    g = torch.Generator().manual_seed(14)
    serial = SerialPredictor(_model("effort", 12, g), _model("wrench", 12, g))
    s = torch.randn(9, 30, generator=g, dtype=torch.float64)
    plain = load_predictor(export_serial(serial.precompute(), tmp_path / "a.pt", rank=None))(s)
    scaled_serial = serial.precompute()
    effort_scale = torch.tensor([1.0, 2.0, 0.5, 3.0, 1.5, 0.25], dtype=torch.float64)
    wrench_scale = torch.tensor([4.0, 0.5, 1.0, 2.0, 1.0, 9.0], dtype=torch.float64)
    for fast, scale in ((scaled_serial.effort_model, effort_scale),
                        (scaled_serial.wrench_model, wrench_scale)):
        assert isinstance(fast, FastSVGP)
        fast.variance_scale = scale
    path = export_serial(scaled_serial, tmp_path / "b.pt", rank=None)
    scaled = load_predictor(path)(s)
    assert plain.wrench_var is not None and scaled.wrench_var is not None
    assert plain.effort_var is not None and scaled.effort_var is not None
    torch.testing.assert_close(scaled.wrench, plain.wrench, rtol=0, atol=0)
    torch.testing.assert_close(scaled.wrench_var, plain.wrench_var * wrench_scale,
                               rtol=1e-12, atol=0)
    torch.testing.assert_close(scaled.effort_var, plain.effort_var * effort_scale,
                               rtol=1e-12, atol=0)
    assert load_predictor(path).metadata["wrench"]["variance"]["variance_scale"] == \
        wrench_scale.tolist()


def test_variance_scale_reaches_the_low_rank_export(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A GPPredictor whose FastSVGP carries a variance_scale: the bounded low-rank export
    multiplies its variance (bound included) by it."""
    g = torch.Generator().manual_seed(15)
    serial = SerialPredictor(_model("effort", 12, g), _model("wrench", 12, g))
    s = torch.randn(9, 30, generator=g, dtype=torch.float64)
    plain = load_predictor(export_serial(serial, tmp_path / "a.pt", rank=5))(s)
    wrench = serial.wrench_model
    assert isinstance(wrench, GPPredictor)
    scale = torch.tensor([4.0, 0.5, 1.0, 2.0, 1.0, 9.0], dtype=torch.float64)
    original = wrench.precompute

    def with_scale(**kwargs: object) -> FastSVGP:
        fast = original(**kwargs)  # type: ignore[arg-type]
        fast.variance_scale = scale  # as GPPredictor.calibrate_std leaves it
        return fast

    monkeypatch.setattr(wrench, "precompute", with_scale)
    scaled = load_predictor(export_serial(serial, tmp_path / "b.pt", rank=5))(s)
    assert plain.wrench_var is not None and scaled.wrench_var is not None
    torch.testing.assert_close(scaled.wrench, plain.wrench, rtol=0, atol=0)
    torch.testing.assert_close(scaled.wrench_var, plain.wrench_var * scale, rtol=1e-6, atol=0)
    torch.testing.assert_close(scaled.effort_var, plain.effort_var, rtol=0, atol=0)
    scale = -scale  # with_scale now sets a negative one: refused
    with pytest.raises(ValueError, match=r"variance_scale: expected \(6,\) positive"):
        export_serial(serial, tmp_path / "c.pt", rank=5)
