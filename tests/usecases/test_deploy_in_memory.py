"""The deployed predictor built in memory (``models.export.deploy_serial`` / ``deploy_gp``):
the same predictions as the exported file loaded back, and ``live`` builds it without
touching the disk."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torch_payload.models import GPPredictor, SerialPredictor
from torch_payload.models.export import (
    deploy_gp,
    deploy_serial,
    exact_variance,
    export_serial,
    load_predictor,
    posterior_parts,
)
from torch_payload.sim import default_urdf_path


def _model(features: str, m: int, g: torch.Generator, prior: str = "none") -> GPPredictor:
    """A float64 GP with fitted standardizers and a generic q(u) (random mean, shrunk
    covariance), as training leaves it."""
    urdf = None if prior == "none" else default_urdf_path()
    model = GPPredictor(features, m, prior=prior, urdf=urdf).double()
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


@pytest.fixture(scope="module")
def serial() -> SerialPredictor:
    g = torch.Generator().manual_seed(3)
    return SerialPredictor(_model("effort", 10, g, "rigid_body"),
                           _model("wrench_qd", 10, g, "rigid_body"))


def _sensors(serial: SerialPredictor, n: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(5)
    s = torch.randn(n, len(serial.columns), generator=g, dtype=torch.float64)
    for model, index in ((serial.wrench_model, serial.wrench_from_sensors),
                         (serial.effort_model, serial.effort_index)):
        x = model.x_scaler.inverse(torch.randn(n, model.feature_set.input_dim, generator=g,
                                               dtype=torch.float64))
        for j, col in enumerate(index.tolist()):
            if col >= 0:
                s[:, col] = x[:, j]
    return s


@pytest.mark.parametrize("rank", [None, 4])
def test_in_memory_predicts_as_the_file_does(serial: SerialPredictor, tmp_path: Path,
                                             rank: int | None) -> None:
    """Bit for bit: the same scripted module and buffers, so the same float operations."""
    memory = deploy_serial(serial, rank=rank)
    loaded = load_predictor(export_serial(serial, tmp_path / "p.pt", rank=rank))
    assert memory.metadata == loaded.metadata
    assert memory.columns == loaded.columns
    s = _sensors(serial, 9)
    for rows in (s, s[:1]):
        a, b = memory(rows), loaded(rows)
        for name in ("wrench", "isolated", "effort", "wrench_var", "effort_var"):
            x, y = getattr(a, name), getattr(b, name)
            assert x is not None and y is not None
            assert torch.equal(x, y), name


def test_live_builds_the_deployed_predictor_without_the_disk(
        serial: SerialPredictor, monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_payload.usecases.live import LivePredictor, deployed_predictor

    def no_disk(*args: object, **kwargs: object) -> None:
        raise AssertionError("the deployed predictor was written to disk")

    monkeypatch.setattr(torch.jit, "save", no_disk)
    monkeypatch.setattr(torch.jit, "load", no_disk)
    p = deployed_predictor(serial.effort_model, serial.wrench_model, rank=4)
    assert p.metadata["effort"]["variance_rank"] == 4
    live = LivePredictor(serial.effort_model, serial.wrench_model, rank=4)
    assert live.info["variance_rank"] == [4, 4]


def test_one_gp_in_memory(serial: SerialPredictor) -> None:
    """deploy_gp of the effort model: its mean the fast path's (prior traced in; same
    float64 formula, 1e-10), its variance the exact one at rank None (1e-9 relative) and
    never below it at rank 4."""
    gp = serial.effort_model
    assert isinstance(gp, GPPredictor)
    x = _sensors(serial, 7)[:, serial.effort_index]
    fast = gp.precompute(variance=True)
    mean, var = fast.predict(x)
    exact = deploy_gp(gp, rank=None)
    m, v = exact(x)
    torch.testing.assert_close(m, mean, rtol=1e-10, atol=1e-10)
    assert v is not None
    torch.testing.assert_close(v, var, rtol=1e-9, atol=1e-12)
    low = deploy_gp(gp, rank=4)
    m4, v4 = low(x)
    assert v4 is not None
    torch.testing.assert_close(m4, mean, rtol=1e-10, atol=1e-10)
    want = exact_variance(gp.precompute(variance=False), None, x,
                          posterior_parts(gp.svgp))
    assert bool((v4 >= want * (1 - 1e-5)).all())
    assert low.metadata["variance_rank"] == 4
    assert low(x[0])[0].shape == (6,)
    with pytest.raises(ValueError, match="rank"):
        deploy_gp(gp, rank=11)
    with pytest.raises(ValueError, match="expected"):
        low(x[:, :5])


def test_the_file_records_how_the_inputs_are_built(serial: SerialPredictor,
                                                   tmp_path: Path) -> None:
    """A model trained on preprocessed inputs (``--data.input_preprocessing``) needs them
    built the same way when deployed: the record says how, the loaded predictor tells."""
    from torch_payload.models.features import InputPreprocessing

    prep = InputPreprocessing("parallel", 10.0, 4).to_dict()
    before = serial.input_preprocessing
    try:
        serial.input_preprocessing = prep
        loaded = load_predictor(export_serial(serial, tmp_path / "p.pt", rank=4))
        assert loaded.input_preprocessing == prep == loaded.metadata["input_preprocessing"]
        assert InputPreprocessing.from_dict(loaded.input_preprocessing).kind == "parallel"
        assert deploy_serial(serial, rank=4).input_preprocessing == prep
    finally:
        serial.input_preprocessing = before
    assert load_predictor(export_serial(serial, tmp_path / "q.pt", rank=4)
                          ).input_preprocessing is None  # not from checkpoints: not known
