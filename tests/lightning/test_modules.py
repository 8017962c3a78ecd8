"""GPModule and its presets: argument checks, natural-gradient training, robot refusal."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import gpytorch
import lightning.pytorch as pl
import pytest
import torch

from torch_payload.lightning import EffortGP, GPModule, PayloadDataModule, WrenchGP

UR5E = Path(__file__).resolve().parents[2] / "urdf" / "ur5e.urdf"



def test_presets_and_sizes() -> None:
    assert EffortGP().feature_set.name == "effort" and WrenchGP().feature_set.name == "wrench"
    custom = WrenchGP(features={"inputs": ["q", "qd", "qdd", "effort"], "targets": ["wrench"]})
    assert custom.hparams["input_dim"] == 24 and custom.gp.svgp.input_dim == 24
    with pytest.raises(ValueError, match=r"EffortGP predicts \['effort_1'"):
        EffortGP(features="wrench")
    with pytest.raises(ValueError, match="input_dim: 12 given, but the feature set 'effort'"):
        EffortGP(input_dim=12)
    with pytest.raises(ValueError, match="features: expected a preset"):
        GPModule()


def test_natural_gradient_training(
    tiny_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule(
        str(tiny_path), subsample=600, batch_size=600, val_fraction=0.2, test_fraction=0.2
    )
    model = EffortGP(num_inducing=16, natural_gradient=True, ngd_lr=0.1, lr=0.05)
    trainer = make_trainer(max_steps=1, limit_val_batches=0)
    trainer.fit(model, datamodule=dm)
    ngd, adam = trainer.optimizers
    assert isinstance(ngd, gpytorch.optim.NGD) and isinstance(adam, torch.optim.Adam)
    x, y = dm.train_arrays()
    before = float(model.gp.elbo(x, y, 600))
    trainer = make_trainer(max_steps=10, limit_val_batches=0)
    trainer.fit(model, datamodule=dm)
    after = float(model.gp.elbo(x, y, 600))
    # Full-batch natural gradient steps on q(u): the ELBO per row rises by O(1) in 9 steps.
    assert after > before + 0.5, (before, after)


def test_gp_refuses_data_of_another_robot(
    checkpoints: dict[str, Path],
    live_path: Path,
    relabelled_path: Path,
    make_trainer: Callable[..., pl.Trainer],
) -> None:
    model = EffortGP.load_from_checkpoint(checkpoints["effort"])
    dm = PayloadDataModule(
        str(relabelled_path), val_fraction=0.0, test_fraction=1.0, robot=str(UR5E)
    )
    with pytest.raises(ValueError, match=r"trained on .*a GP does not transfer between robot"):
        make_trainer().test(model, datamodule=dm, verbose=False)
    # The data it was made for is accepted.
    dm = PayloadDataModule(str(live_path), val_fraction=0.0, test_fraction=1.0)
    (result,) = make_trainer().test(model, datamodule=dm, verbose=False)
    assert result["test/effort_mae_Nm"] > 0


def test_variational_option_and_old_flag() -> None:
    assert EffortGP().variational == "adam" and EffortGP().automatic_optimization
    old = EffortGP(num_inducing=16, natural_gradient=True)  # what older checkpoints name
    assert old.variational == "natural" and old.hparams["variational"] == "natural"
    conj = EffortGP(num_inducing=16, variational="conjugate", hyper_inducing=64)
    assert conj.hyper_svgp is not None and conj.hyper_svgp.num_inducing == 16
    assert not conj.automatic_optimization
    with pytest.raises(ValueError, match=r"variational: expected one of \['adam', 'natural'"):
        EffortGP(variational="lbfgs")
    with pytest.raises(ValueError, match="natural_gradient: true asks for NGD"):
        EffortGP(natural_gradient=True, variational="conjugate")
    with pytest.raises(ValueError, match="hyper_steps: expected an int >= 1, got 0"):
        EffortGP(variational="conjugate", hyper_steps=0)


def test_conjugate_training_checkpoint_and_early_stopping(
    tiny_path: Path, tmp_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    """variational='conjugate' under Lightning: each epoch solves q(u) in closed form (the
    ELBO of the solution is GPyTorch's ELBO on all rows), validation logs hp_metric, an
    EarlyStopping on it ends the run, and the checkpoint reloads and predicts the same."""
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint

    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule(
        str(tiny_path), subsample=600, batch_size=200, val_fraction=0.2, test_fraction=0.2
    )
    model = EffortGP(num_inducing=32, variational="conjugate", hyper_inducing=8,
                     hyper_steps=30, lr=0.05, plot_trajectory=None)
    stop = EarlyStopping(monitor="hp_metric", mode="min", patience=1)
    ckpt = ModelCheckpoint(dirpath=tmp_path / "ckpt", save_last=True)
    trainer = make_trainer(max_epochs=20, callbacks=[stop, ckpt], enable_checkpointing=True)
    trainer.fit(model, datamodule=dm)
    # no optimizer on the full model (Lightning's placeholder): its q(u) is solved
    assert not any(isinstance(o, torch.optim.Adam | gpytorch.optim.NGD)
                   for o in trainer.optimizers)
    # the early stop came before max_epochs, on a real validation metric
    assert stop.stopped_epoch > 0 and trainer.current_epoch < 20
    assert torch.isfinite(trainer.callback_metrics["hp_metric"])
    x, y = dm.train_arrays()
    with torch.no_grad():
        ours = float(model.gp.elbo(x, y, 600))
    # the logged ELBO is that of the closed form, GPyTorch's ELBO on the same rows (float32
    # model: 1e-3 relative)
    assert ours == pytest.approx(float(trainer.callback_metrics["train/elbo"]), rel=1e-3, abs=1e-3)
    loaded = EffortGP.load_from_checkpoint(tmp_path / "ckpt" / "last.ckpt")
    assert loaded.variational == "conjugate"
    mean, var = loaded.predict(x[:50])
    ref_mean, ref_var = model.predict(x[:50])
    torch.testing.assert_close(mean, ref_mean)
    torch.testing.assert_close(var, ref_var)


def test_natural_checkpoint_reloads_and_predicts(
    tiny_path: Path, tmp_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    """A model with the natural variational distribution saves, reloads and predicts."""
    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule(str(tiny_path), subsample=400, batch_size=200, val_fraction=0.2,
                           test_fraction=0.2)
    model = EffortGP(num_inducing=16, variational="natural", plot_trajectory=None)
    trainer = make_trainer(max_steps=3, limit_val_batches=0)
    trainer.fit(model, datamodule=dm)
    trainer.save_checkpoint(tmp_path / "natural.ckpt")
    loaded = EffortGP.load_from_checkpoint(tmp_path / "natural.ckpt")
    assert loaded.variational == "natural" and loaded.gp.svgp.natural_gradient
    x, _ = dm.train_arrays()
    torch.testing.assert_close(loaded.predict(x[:20])[0], model.predict(x[:20])[0])


@pytest.mark.parametrize("variational", ["adam", "natural"])
def test_cosine_schedule_decays_adam_to_zero_at_the_last_step(
    variational: str, tiny_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    """lr_schedule='cosine': Adam's rate follows half a cosine over max_steps, under
    Lightning's automatic ('adam') and manual ('natural') optimization alike; NGD's step
    is left alone."""
    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule(str(tiny_path), subsample=400, batch_size=100, val_fraction=0.2,
                           test_fraction=0.2)
    model = EffortGP(num_inducing=8, variational=variational, lr=0.08, ngd_lr=0.1,
                     lr_schedule="cosine", plot_trajectory=None)
    seen: list[float] = []

    class Rates(pl.Callback):
        def on_train_batch_start(self, trainer: pl.Trainer, *args: object) -> None:
            seen.append(trainer.optimizers[-1].param_groups[0]["lr"])

    steps = 6
    trainer = make_trainer(max_steps=steps, limit_val_batches=0, callbacks=[Rates()])
    trainer.fit(model, datamodule=dm)
    # Manual optimization counts NGD's and Adam's steps: max_steps=6 is 3 batches.
    batches = steps if variational == "adam" else steps // 2
    expected = [0.04 * (1 + math.cos(math.pi * k / batches)) for k in range(batches)]
    assert seen == pytest.approx(expected, rel=1e-12)
    assert trainer.optimizers[-1].param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)
    if variational == "natural":
        assert trainer.optimizers[0].param_groups[0]["lr"] == 0.1


def test_lr_schedule_refusals(tiny_path: Path, make_trainer: Callable[..., pl.Trainer]) -> None:
    with pytest.raises(ValueError, match=r"lr_schedule: expected one of \['constant', 'cosine'\]"):
        EffortGP(lr_schedule="linear")
    with pytest.raises(ValueError, match="'conjugate' solves q\\(u\\) in closed form"):
        EffortGP(variational="conjugate", lr_schedule="cosine")
    dm = PayloadDataModule(str(tiny_path), subsample=200, batch_size=100, val_fraction=0.2,
                           test_fraction=0.2)
    model = EffortGP(num_inducing=8, lr_schedule="cosine", plot_trajectory=None)
    trainer = make_trainer(max_steps=-1, max_epochs=-1, limit_val_batches=0)
    with pytest.raises(ValueError, match=r"needs a finite run: set trainer\.max_steps"):
        trainer.fit(model, datamodule=dm)


def test_calibration_terms_reach_the_prior_and_bad_ones_are_refused(
    tiny_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    """``calibration_terms`` is what the calibrated prior fits at the start of fit (its
    record says so), a term it does not fit keeps the URDF's zero; an unknown term, a
    string instead of a list and terms for a prior that fits nothing are refused."""
    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule(str(tiny_path), subsample=300, batch_size=100, val_fraction=0.2,
                           test_fraction=0.2)
    model = EffortGP(num_inducing=8, prior="rigid_body_calibrated", plot_trajectory=None,
                     calibration_terms=["friction", "ripple"])
    make_trainer(max_steps=1, limit_val_batches=0).fit(model, datamodule=dm)
    prior = model.gp.prior
    assert prior is not None and prior.calibration is not None
    assert prior.calibration["terms"] == ["friction", "ripple"]
    assert bool((prior.ripple != 0).any())
    assert bool((prior.load_friction == 0).all()) and bool((prior.friction_shape == 0).all())
    with pytest.raises(ValueError, match=r"calibration_terms: unknown \['rippel'\]"):
        EffortGP(prior="rigid_body_calibrated", calibration_terms=["rippel"])
    with pytest.raises(ValueError, match="expected a list of terms, got the string 'ripple'"):
        EffortGP(prior="rigid_body_calibrated", calibration_terms="ripple")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="prior='rigid_body' fits nothing"):
        EffortGP(prior="rigid_body", calibration_terms=["ripple"])


@pytest.mark.parametrize("q_start", ["prior", "closed_form"])
def test_q_start_closed_form_starts_fit_at_the_optimal_q(
    q_start: str, tiny_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    """``q_start="closed_form"``: when training starts, q(u) is already the ELBO's optimum
    over the training rows for the initial kernel (the gradient of the ELBO by the
    variational mean is ~0 there, and solving it again changes nothing); with ``"prior"``
    it is GPyTorch's start (mean about zero, far from the optimum)."""
    pl.seed_everything(0, verbose=False)
    dm = PayloadDataModule(str(tiny_path), subsample=300, batch_size=100, val_fraction=0.2,
                           test_fraction=0.2)
    model = EffortGP(num_inducing=8, q_start=q_start, plot_trajectory=None)
    seen: dict[str, float] = {}

    class AtStart(pl.Callback):
        def on_train_start(self, trainer: pl.Trainer, module: pl.LightningModule) -> None:
            gp = module.gp  # type: ignore[attr-defined]
            x, y = trainer.datamodule.train_arrays()  # type: ignore[attr-defined]
            xs, ys = gp.standardize(x, y)
            svgp = gp.svgp
            svgp.train()
            svgp.elbo(xs, ys, len(xs))  # GPyTorch's first call (whitening, caches)
            mean = svgp.base_strategy._variational_distribution.variational_mean
            before = mean.detach().clone()
            (grad,) = torch.autograd.grad(svgp.elbo(xs, ys, len(xs)), mean)
            seen["mean"] = float(before.norm())
            seen["grad"] = float(grad.norm())
            gp.solve_variational(x, y)
            seen["moved"] = float((mean.detach() - before).norm())

    make_trainer(max_steps=1, limit_val_batches=0, callbacks=[AtStart()]).fit(model,
                                                                             datamodule=dm)
    if q_start == "closed_form":
        assert seen["mean"] > 1.0
        assert seen["grad"] < 1e-3 * seen["mean"], seen
        assert seen["moved"] < 1e-3 * seen["mean"], seen
    else:
        assert seen["mean"] < 0.05  # GPyTorch's N(0, I) plus its 1e-3 jitter of the mean
        assert seen["grad"] > 1e-2, seen


def test_q_start_refusals() -> None:
    with pytest.raises(ValueError, match=r"q_start: expected one of \['prior', 'closed_form'\]"):
        EffortGP(q_start="zero")
    with pytest.raises(ValueError, match="'conjugate' solves q\\(u\\) in closed form every"):
        EffortGP(variational="conjugate", q_start="closed_form")
