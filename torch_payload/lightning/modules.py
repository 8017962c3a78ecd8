"""LightningModules around :class:`~torch_payload.models.GPPredictor`: train, validate, save.

:class:`GPModule` trains one multi-output SVGP on the ELBO; :class:`EffortGP` and
:class:`WrenchGP` are its presets (the study's GP_effort and GP_wrench; any input list,
e.g. a wrench model that also reads qd, by ``features={"inputs": [...], "targets":
["wrench"]}``).

How a checkpoint holds everything needed to predict:

- ``hyper_parameters`` (``save_hyperparameters()``): the constructor arguments, with the
  resolved feature set (column lists), ``num_inducing``, ``input_dim`` and ``num_tasks``,
  so ``load_from_checkpoint`` re-creates every tensor's shape (DESIGN.md's GPyTorch pitfall);
- ``state_dict``: the SVGP (inducing points, variational parameters, kernel), its
  likelihood, both standardizers (buffers, fitted on training rows only) and ``num_data``;
- the ``"torch_payload"`` record (:mod:`torch_payload.lightning.checkpoint`): feature set,
  robot description hash of the training data, the split protocol and row counts, the
  prior's name, the hash of the URDF it was built from and its base and sensor frames.

With ``prior="rigid_body"`` the GP learns the residual about the nominal URDF's physics
(:mod:`torch_payload.models.prior`). The prior is built at fit, in :meth:`GPModule.setup`,
from ``urdf``, or when that is ``None`` from the data module's robot (``--robot``,
default the shipped ``urdf/ur5.urdf``), along the data module's ``base_frame`` to
``sensor_frame``; the URDF must be the robot description of the training data (same
``robot_hash``). Its numbers are buffers, so a checkpoint carries them and loading needs
no URDF file; the frames are in the checkpoint's record, so ``prior.build(urdf)`` on a
loaded model rebuilds the same prior (for ``"rigid_body"``; a ``"rigid_body_calibrated"``
prior's fitted numbers live only in the state_dict, and a rebuild replaces them by the
URDF's). Data served with other frames or another robot than
a trained prior's is refused at the start of fit, validate, test and predict.

Standardizers and inducing points are initialised in :meth:`GPModule.setup` (fit stage),
from ``trainer.datamodule.train_arrays()``, before Lightning builds the optimizers and
wraps the model for DDP, and only when they are not fitted yet (a resumed run overwrites
them from its checkpoint). ``num_data`` of the ELBO is the data module's full training size,
not a DDP shard's.

Validation and test metrics are logged per unit group and per output, their units in
their names (:mod:`torch_payload.lightning.naming`): ``val/effort_rmse_Nm``,
``val/force_rmse_N``, ``val/torque_r2``, ``test/fz_mae_N``...; ``hp_metric`` (TensorBoard's
HPARAMS tab, the shipped configs' ``ModelCheckpoint`` monitor) is the validation RMSE of
the first group, logged with the hyperparameters (internal keys left out).

**The std, recalibrated on held-out runs** (``calibrate_std``, default true; the method in
:mod:`torch_payload.models.predictor`). At the end of every validation during ``fit`` the
predictive std (with the observation noise) is scaled per output so that the 95 %
quantile of the validation rows' |residual| / std is 1.96 (a scale of at least 1): the
noise the ELBO learns on the training runs is smaller than the error on another run. Each
checkpoint written after that validation (``ModelCheckpoint`` saves after the module's
epoch end) carries the scale of its own parameters in ``gp.variance_scale`` (the squared
scale) and its record (``std_calibration``); every variance the module produces is scaled:
``predict``, ``predict_frame``, ``predict_step`` (``predictions.parquet``), the figure's
band, and the ``test``/``validate`` coverage. Logged: ``calibration/<output>_std_scale``
(a TensorBoard scalar per output), ``val/<output>_within_2sigma_uncalibrated`` (the
fraction of validation rows inside the model's own 2-sigma band, before the scale) and,
under ``validate`` and ``test``, ``<prefix>/<output>_within_2sigma`` with the recalibrated
std beside the ``_uncalibrated`` one. Under ``split: file`` the validation rows are whole
recordings never trained on, which is what the scale is for. Under ``split: trajectory``
they are other trajectories, of the same recordings where a file was cut at its rests.
Under ``shuffled_rows`` they are neighbours of training rows in time, nearly in-sample: the
scale stays near 1 and cannot see the error on a new run (said in a logged note). Without
validation rows (``val_fraction: 0``, ``limit_val_batches: 0``) the std is left as it is,
with a logged note. ``calibrate_std: false`` leaves the scale as it is (ones for a new
model) and skips the variance at validation. The variance costs O(M^2) a row and output,
so fit's validation computes it on every k-th row only, at most
:data:`STD_CALIBRATION_MAX_ROWS` of them (the metrics use every row; ``validate`` and
``test`` compute the coverage on every row).

    model = EffortGP.load_from_checkpoint("effort.ckpt")     # fresh process, CPU
    frame = model.predict_frame(df)                          # effort_1.., effort_1_std..
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import IO, Any, ClassVar

import lightning.pytorch as pl
import pandas as pd
import torch
from lightning.pytorch.loggers import TensorBoardLogger

from torch_payload import __version__
from torch_payload.datasets import EFFORT_COLUMNS, WRENCH_COLUMNS
from torch_payload.lightning.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_KEY,
    CheckpointError,
    checkpoint_feature_set,
    read_checkpoint,
)
from torch_payload.lightning.datamodule import PayloadDataModule
from torch_payload.lightning.naming import hp_metric_source, metrics_by_unit
from torch_payload.lightning.plots import trajectory_figure
from torch_payload.models import (
    FeatureSet,
    FeatureSpec,
    GPPredictor,
    RegressionAccumulator,
    RigidBodyPrior,
    resolve_features,
)
from torch_payload.models._settings import DEFAULT_NOISE_FLOOR
from torch_payload.models.predictor import (
    STD_CALIBRATION_QUANTILE,
    STD_CALIBRATION_TARGET,
    StdCalibrationAccumulator,
)
from torch_payload.models.svgp import ConjugateStatistics, MultitaskSVGP
from torch_payload.models.svgp import adam as svgp_adam

#: Most validation rows whose predictive variance fit computes each epoch for the std's
#: recalibration (a strided subset; the 95 % quantile of 8,192 rows is within about 0.5 %
#: of the quantile, finer than the accumulator's 0.23 % bins matter): at the study's 2,100
#: inducing points the variance of all of a 7,000-row validation would add tens of seconds
#: an epoch.
STD_CALIBRATION_MAX_ROWS = 8192

__all__ = ["VARIATIONAL_MODES", "EffortGP", "GPModule", "WrenchGP"]

#: The training means of :class:`GPModule` (its ``variational`` argument).
VARIATIONAL_MODES = ("adam", "natural", "conjugate")
#: ``GPModule(q_start=...)``: q(u) at the start of fit.
Q_STARTS = ("prior", "closed_form")
#: ``GPModule(lr_schedule=...)``: Adam's learning rate over the run.
LR_SCHEDULES = ("constant", "cosine")


def check_lr_schedule(schedule: str) -> None:
    """Refuse a ``lr_schedule`` that is not one of :data:`LR_SCHEDULES`."""
    if schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule: expected one of {list(LR_SCHEDULES)}, got {schedule!r}")


def lr_scheduler(
    optimizer: torch.optim.Optimizer, schedule: str, total_steps: int
) -> torch.optim.lr_scheduler.LambdaLR:
    """Adam's learning rate over ``total_steps`` steps (one ``step()`` after each):
    ``"constant"``, or ``"cosine"``: half a cosine from the set rate down to zero at the
    last step (Loshchilov & Hutter, SGDR, ICLR 2017, without restarts). A constant rate of
    0.1 leaves the SVGP's held-out RMSE swinging by 15 % between evaluations; the decay lets
    it settle at the end of a fixed budget."""
    check_lr_schedule(schedule)
    if schedule == "cosine" and (not isinstance(total_steps, int) or total_steps < 1):
        raise ValueError(
            f"lr_schedule='cosine' needs a finite number of steps (max_steps or max_epochs),"
            f" got {total_steps!r}"
        )
    n = max(int(total_steps), 1)

    def factor(step: int) -> float:
        if schedule == "constant":
            return 1.0
        return 0.5 * (1.0 + math.cos(math.pi * min(step, n) / n))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


_log = logging.getLogger(__name__)


def _data_module(module: pl.LightningModule) -> PayloadDataModule | None:
    trainer = module._trainer  # None when not attached; .trainer would raise
    dm = getattr(trainer, "datamodule", None) if trainer is not None else None
    return dm if isinstance(dm, PayloadDataModule) else None


def _check_prior_frames(prior: RigidBodyPrior | None, dm: PayloadDataModule, where: str) -> None:
    """Refuse data served along other frames than a built prior's.

    Its robot needs no check of its own: the prior is built from the training data's robot
    description (same hash, :meth:`GPModule._build_prior`), which the modules check.

    Args:
        prior: a model's physics prior (``None`` or unbuilt: nothing to check).
        dm: the data module.
        where: what holds the prior, for the message (``"model"``, ``"effort_checkpoint"``).

    Raises:
        ValueError: naming both pairs of frames, with the fix.
    """
    if prior is None or not prior.built:
        return
    ours, theirs = (prior.base_frame, prior.sensor_frame), (dm.base_frame, dm.sensor_frame)
    if ours != theirs:
        raise ValueError(
            f"{where}: its physics prior runs from base_frame {ours[0]!r} to sensor_frame"
            f" {ours[1]!r}, but the data module's frames are {theirs[0]!r} to {theirs[1]!r};"
            f" pass --base-frame {ours[0]} --sensor-frame {ours[1]} (data.base_frame,"
            f" data.sensor_frame)"
        )


class GPModule(pl.LightningModule):
    """Train and evaluate a multi-output SVGP over a feature set.

    Args:
        features: preset name or ``{"inputs": [...], "targets": [...]}``; default the
            class's preset (:class:`EffortGP`: ``"effort"``, :class:`WrenchGP`: ``"wrench"``).
        num_inducing: inducing points per output (the study: 3 % of the rows, 2,100 for
            70,000).
        input_dim, num_tasks: sizes; derived from ``features`` and checked against it when
            given (they are stored so that a checkpoint states its shapes).
        lr: Adam learning rate (all parameters; with ``natural_gradient`` the
            hyperparameters only; with ``variational="conjugate"`` the small model's).
        white_noise, noise_floor, learn_inducing, lengthscale_init: see
            :class:`~torch_payload.models.MultitaskSVGP`.
        natural_gradient: train q(u) with natural gradients (``gpytorch.optim.NGD``, step
            ``ngd_lr``) and the rest with Adam; manual optimization. The same as
            ``variational="natural"`` (kept for the checkpoints that name it).
        ngd_lr: NGD step size (0.1 is GPyTorch's example value; 1.0 is the exact
            conjugate step for a full batch).
        variational: how q(u) and the hyperparameters are trained:

            - ``"adam"`` (the default unless ``natural_gradient``): Adam on everything, on
              the mini-batch ELBO;
            - ``"natural"``: NGD on q(u), Adam on the rest (``natural_gradient=True``);
            - ``"conjugate"``: each epoch, first ``hyper_steps`` NGD + Adam steps on a small
              model (``hyper_inducing`` of the k-means inducing points, batches of
              ``hyper_batch_size`` rows) that learns the kernel, mean and noise cheaply; those are
              copied into the full model, whose training batches are then only summed
              (:meth:`~torch_payload.models.MultitaskSVGP.conjugate_statistics`) and at the
              epoch's last batch q(u) and the noise are solved in closed form
              (:meth:`~torch_payload.models.MultitaskSVGP.conjugate_update`). The full
              model's inducing points stay at their k-means places. Epochs go on until
              ``max_epochs`` or an ``EarlyStopping`` on ``hp_metric`` stops them.
        hyper_inducing: inducing points per output of the small model (``"conjugate"``;
            at most ``num_inducing``, of which they are a random subset).
        hyper_steps: its optimizer steps per epoch (``"conjugate"``).
        hyper_batch_size: its rows per step (``"conjugate"``; the full model's pass uses
            the data module's batches, which only bound its memory). Measured on the
            study's Model_10 (effort, 70,000 rows): 500 steps of 1,024 rows gave a
            validation RMSE of 1.06 N m after one epoch, 200 steps of 256 rows 1.81.
        kmeans_seed: seed of the k-means initialisation of the inducing points.
        plot_trajectory: index of the validation trajectory plotted to TensorBoard each
            validation epoch (``None``: no figure).
        prior: the GP's mean, ``"none"`` (the study's) or ``"rigid_body"`` (the nominal
            physics; needs ``q``, ``qd``, ``qdd`` among the inputs, e.g. ``EffortGP`` with
            its default features or ``WrenchGP(features="wrench_qd")``).
        urdf: for ``"rigid_body"``: path to the URDF (or its XML text) the prior is built
            from at fit; ``None``: the data module's ``robot``. The frames are always the
            data module's ``base_frame`` and ``sensor_frame``.
        calibrate_std: recalibrate the predictive std on the validation rows at every
            validation during fit (module doc); ``False``: leave it as it is.
        lr_schedule: Adam's learning rate over the run (:func:`lr_scheduler`):
            ``"constant"`` (the default) or ``"cosine"`` (down to zero at the run's last
            step; needs ``max_steps`` or ``max_epochs``). ``"adam"`` and ``"natural"``
            only (NGD's step stays ``ngd_lr``).
        calibration_terms: for ``prior="rigid_body_calibrated"``: the terms its calibration
            fits (e.g. ``[friction, rotor_inertia, offset, load_friction, friction_shape,
            gain, ripple]``); ``None``: the default
            (:data:`~torch_payload.models.prior.DEFAULT_CALIBRATION_TERMS`).
        q_start: q(u) at the start of fit, ``"prior"`` (GPyTorch's: the prior, whitened
            N(0, I)) or ``"closed_form"`` (its optimum over the training rows for the
            initial kernel and the k-means inducing points, and the noise with it:
            :meth:`~torch_payload.models.GPPredictor.solve_variational`; one pass over the
            rows, O(T M^2 N)). ``"adam"`` and ``"natural"`` only (``"conjugate"`` solves it
            every epoch). In ``benchmarks/gp.py`` it reached GPy's held-out RMSE in 32-48 %
            fewer Adam steps than the prior start, in each of four mini-batch orders.
    """

    #: Preset used when ``features`` is not given.
    default_features: ClassVar[str | None] = None
    #: Targets a subclass insists on (refuses other feature sets and checkpoints).
    required_targets: ClassVar[tuple[str, ...] | None] = None

    num_data: torch.Tensor

    def __init__(
        self,
        features: str | dict[str, Any] | None = None,
        num_inducing: int = 256,
        input_dim: int | None = None,
        num_tasks: int | None = None,
        lr: float = 0.01,
        white_noise: bool = True,
        noise_floor: float = DEFAULT_NOISE_FLOOR,
        natural_gradient: bool = False,
        ngd_lr: float = 0.1,
        learn_inducing: bool = True,
        lengthscale_init: float | None = None,
        kmeans_seed: int = 0,
        plot_trajectory: int | None = 0,
        prior: str = "none",
        urdf: str | None = None,
        variational: str | None = None,
        hyper_inducing: int = 256,
        hyper_steps: int = 500,
        hyper_batch_size: int = 1024,
        calibrate_std: bool = True,
        lr_schedule: str = "constant",
        calibration_terms: list[str] | None = None,
        q_start: str = "prior",
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        if variational is None:
            variational = "natural" if natural_gradient else "adam"
        if variational not in VARIATIONAL_MODES:
            raise ValueError(
                f"variational: expected one of {list(VARIATIONAL_MODES)}, got {variational!r}"
            )
        if natural_gradient and variational != "natural":
            raise ValueError(
                f"natural_gradient: true asks for NGD, but variational={variational!r};"
                f" give one of them (variational: natural)"
            )
        for name, value in (("hyper_inducing", hyper_inducing), ("hyper_steps", hyper_steps),
                            ("hyper_batch_size", hyper_batch_size)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an int >= 1, got {value!r}")
        check_lr_schedule(lr_schedule)
        if q_start not in Q_STARTS:
            raise ValueError(f"q_start: expected one of {list(Q_STARTS)}, got {q_start!r}")
        if q_start != "prior" and variational == "conjugate":
            raise ValueError(f"q_start={q_start!r}: variational='conjugate' solves q(u) in"
                             " closed form every epoch already; leave q_start: prior")
        if lr_schedule != "constant" and variational == "conjugate":
            raise ValueError(
                f"lr_schedule={lr_schedule!r} schedules the Adam steps of variational='adam'"
                " or 'natural'; 'conjugate' solves q(u) in closed form each epoch (use"
                " lr_schedule: constant)"
            )
        self.variational = variational
        self.hparams["variational"] = variational
        spec = features if features is not None else self.default_features
        if spec is None:
            raise ValueError(
                "features: expected a preset ('effort', 'wrench') or {'inputs': [...],"
                " 'targets': [...]}, got None; or use EffortGP / WrenchGP"
            )
        fs = resolve_features(spec)
        self._check_targets(fs, "features")
        for name, given, actual in (("input_dim", input_dim, fs.input_dim),
                                    ("num_tasks", num_tasks, fs.num_tasks)):
            if given is not None and given != actual:
                raise ValueError(
                    f"{name}: {given} given, but the feature set {fs.describe()} has {actual}"
                )
        self.feature_set: FeatureSet = fs
        # Store the resolved sizes and columns, so that a checkpoint states its shapes.
        self.hparams.update(features=fs.to_dict(), input_dim=fs.input_dim, num_tasks=fs.num_tasks)
        if prior == "none" and urdf is not None:
            raise ValueError(
                "urdf: given, but prior='none' does not use it; set prior='rigid_body'"
            )
        # The prior is built at fit (setup) or filled by a checkpoint's state_dict, so that
        # loading a checkpoint never needs the URDF file.
        self.gp = GPPredictor(
            fs, num_inducing, white_noise=white_noise, noise_floor=noise_floor,
            natural_gradient=variational == "natural", learn_inducing=learn_inducing,
            lengthscale_init=lengthscale_init, prior=prior,
            calibration_terms=calibration_terms,
        )
        #: the small model of ``variational="conjugate"`` (its state is saved, so that a
        #: resumed run goes on from it); ``None`` otherwise.
        self.hyper_svgp: MultitaskSVGP | None = None
        if variational == "conjugate":
            # a subset of the full model's points: at most all of them
            self.hyper_svgp = MultitaskSVGP(
                min(hyper_inducing, num_inducing), fs.input_dim, fs.num_tasks,
                white_noise=white_noise, noise_floor=noise_floor, natural_gradient=True,
                learn_inducing=learn_inducing, lengthscale_init=lengthscale_init,
            )
        self._stats: ConjugateStatistics | None = None
        self.register_buffer("num_data", torch.tensor(0, dtype=torch.long))
        self.robot_hash: str | None = None
        self.data_summary: dict[str, Any] = {}
        self.automatic_optimization = variational == "adam"
        self._acc: RegressionAccumulator | None = None
        self._cal: StdCalibrationAccumulator | None = None
        self._cal_stride = 1
        #: how the std scale was fitted (also in the checkpoint's record); empty until then
        self.std_calibration: dict[str, Any] = {}
        self._calibrated_this_fit = False
        self._plot: dict[str, Any] | None = None
        self._hparams_logged = False

    @classmethod
    def _check_targets(cls, fs: FeatureSet, where: str) -> None:
        if cls.required_targets is not None and fs.targets != cls.required_targets:
            raise ValueError(
                f"{where}: {cls.__name__} predicts {list(cls.required_targets)}, got the"
                f" feature set {fs.describe()}; use GPModule (or the matching preset class)"
            )

    # ------------------------------------------------------------------ setup

    def setup(self, stage: str) -> None:
        """Check the data's feature set; at fit, set ``num_data`` and initialise the GP."""
        self._hparams_logged = False  # once per run (fit, validate)
        dm = _data_module(self)
        if dm is None:
            if stage == "fit" and not self.gp.fitted:
                raise RuntimeError(
                    f"{type(self).__name__}: fit needs a PayloadDataModule (its training rows"
                    f" fit the standardizers and place the inducing points)"
                )
            return
        if dm.feature_set is not None and not dm.feature_set.same_columns(self.feature_set):
            raise ValueError(
                f"data.features: the data module serves {dm.feature_set.describe()}, but the"
                f" model is over {self.feature_set.describe()}; leave data.features unset to"
                f" take the model's"
            )
        if stage == "fit":
            self.num_data.fill_(dm.num_train)
            self.robot_hash = dm.robot_hash
            self.data_summary = dm.summary
            if self.gp.prior is not None and not self.gp.prior.built:
                self._build_prior(dm)
            if not self.gp.fitted:
                x, y = dm.train_arrays()
                self.gp.initialize(x, y, seed=int(self.hparams["kmeans_seed"]))
                if self.hparams.get("q_start", "prior") == "closed_form":
                    self.gp.solve_variational(x, y)
                if self.hyper_svgp is not None:
                    self._init_hyper_svgp()

    @torch.no_grad()
    def _init_hyper_svgp(self) -> None:
        """Start the small model at a random subset of the full model's k-means centres."""
        assert self.hyper_svgp is not None
        g = torch.Generator().manual_seed(int(self.hparams["kmeans_seed"]))
        z = self.gp.svgp.inducing_points.detach()
        pick = torch.randperm(z.shape[-2], generator=g)[: self.hyper_svgp.num_inducing]
        self.hyper_svgp.inducing_points.copy_(z[:, pick].to(self.hyper_svgp.inducing_points))

    def _build_prior(self, dm: PayloadDataModule) -> None:
        """Build the rigid-body prior from ``hparams.urdf`` (or the data module's robot) along
        the data module's frames, refusing a URDF that is not the robot description the
        training data was recorded with."""
        from torch_payload.sim import RobotDescription

        assert self.gp.prior is not None
        urdf = self.hparams.get("urdf")
        robot = dm.robot_description() if urdf is None else RobotDescription.load(urdf)
        if robot.sha256 != dm.robot_hash:
            raise ValueError(
                f"urdf: the prior's robot description {robot.source} (hash"
                f" {robot.sha256[:12]}...) is not the one the training data was recorded with"
                f" ({dm.robot_hash[:12]}...); pass model.urdf=<that URDF>, or leave it unset"
                f" to take the data's (--robot)"
            )
        self.gp.prior.build(robot.text, base_frame=dm.base_frame, sensor_frame=dm.sensor_frame)

    def _check_robot(self) -> None:
        dm = _data_module(self)
        if dm is None:
            return
        if self.robot_hash is not None and dm.robot_hash != self.robot_hash:
            raise ValueError(
                f"data: recorded on robot description {dm.robot_hash[:12]}..., but the model was"
                f" trained on {self.robot_hash[:12]}...; a GP does not transfer between robot"
                f" descriptions: train one on this robot's data"
            )
        _check_prior_frames(self.gp.prior, dm, "model")

    def on_fit_start(self) -> None:
        self._check_robot()
        self._calibrated_this_fit = False
        dm = _data_module(self)
        logger = self.logger
        if dm is not None and isinstance(logger, TensorBoardLogger) and self.trainer.is_global_zero:
            logger.experiment.add_text("data/protocol", dm.protocol, self.global_step)
        if self._calibrating_std() and dm is not None and dm.split == "shuffled_rows":
            self._note("the std is recalibrated on shuffled-row validation rows, neighbours of"
                       " training rows in time: the scale stays near 1 and does not see the"
                       " error on a new run (split: file leaves whole runs out)")

    def on_fit_end(self) -> None:
        if self._calibrating_std() and not self._calibrated_this_fit:
            self._note("no validation rows in this fit: the predictive std is not recalibrated"
                       " (its scale stays "
                       + ", ".join(f"{v:.3g}" for v in self.gp.std_scale.tolist())
                       + "); give data.val_fraction > 0 (whole runs: split: file)")

    def _calibrating_std(self) -> bool:
        return bool(self.hparams.get("calibrate_std", True))

    def _note(self, text: str) -> None:
        """A note in the log and, with a TensorBoard logger, in its text tab."""
        if not self.trainer.is_global_zero:
            return
        _log.info("%s: %s", type(self).__name__, text)
        logger = self.logger
        if isinstance(logger, TensorBoardLogger):
            logger.experiment.add_text("calibration/note", text, self.global_step)

    def on_validation_start(self) -> None:
        self._check_robot()

    def on_test_start(self) -> None:
        self._check_robot()

    def on_predict_start(self) -> None:
        self._check_robot()

    # ------------------------------------------------------------------ optimization

    def configure_optimizers(self) -> Any:
        lr = float(self.hparams["lr"])
        if self.variational == "conjugate":
            return None  # the small model's optimizers live in its own loop
        schedule = str(self.hparams.get("lr_schedule", "constant"))
        if self.automatic_optimization:
            adam = svgp_adam(self.gp.parameters(), lr=lr)
            if schedule == "constant":
                return adam
            return {"optimizer": adam, "lr_scheduler": {
                "scheduler": lr_scheduler(adam, schedule, self._total_steps()),
                "interval": "step"}}
        import gpytorch

        ngd = gpytorch.optim.NGD(
            self.gp.svgp.variational_parameters(), num_data=max(int(self.num_data), 1),
            lr=float(self.hparams["ngd_lr"]),
        )
        adam = svgp_adam(self.gp.svgp.hyperparameters(), lr=lr)
        if schedule == "constant":
            return [ngd, adam]
        # manual optimization: the training step steps the scheduler
        return [ngd, adam], [lr_scheduler(adam, schedule, self._total_steps())]

    def _total_steps(self) -> int:
        """The run's training batches, for a schedule that ends with it."""
        total = self.trainer.estimated_stepping_batches
        if not math.isfinite(total):
            raise ValueError(
                f"lr_schedule={self.hparams['lr_schedule']!r} needs a finite run: set"
                " trainer.max_steps or trainer.max_epochs"
            )
        max_steps = self.trainer.max_steps
        if not self.automatic_optimization and max_steps > 0:
            # Under manual optimization Lightning's step counts every optimizer.step():
            # NGD and Adam make two a batch, so max_steps ends the run after half as many.
            total = min(total, math.ceil(max_steps / 2))
        return int(total)

    # ------------------------------------------------------------------ steps

    def _stage_prefix(self, stage: str) -> str:
        dm = _data_module(self)
        return dm.stage_prefix(stage) if dm is not None else stage

    def _shared_step(self, batch: Any, stage: str, batch_idx: int = 0) -> torch.Tensor | None:
        """Training: the negative ELBO of a row batch. Validation/test: one trajectory's
        metrics (physical units) accumulated, the plotted trajectory's variance kept."""
        if stage == "train" and self.variational == "conjugate":
            self._conjugate_step(batch, batch_idx)
            return None
        if stage == "train":
            x, y = batch
            elbo = self.gp.elbo(x, y, int(self.num_data))
            loss = -elbo
            if not self.automatic_optimization:
                optimizers = self.optimizers()
                assert isinstance(optimizers, list)
                for opt in optimizers:
                    opt.zero_grad()
                self.manual_backward(loss)
                for opt in optimizers:
                    opt.step()
                schedulers = self.lr_schedulers()
                for sched in schedulers if isinstance(schedulers, list) else [schedulers]:
                    if isinstance(sched, torch.optim.lr_scheduler.LambdaLR):  # ours only
                        sched.step()
                # GPyTorch memoises q(u) during the forward; a natural distribution's memo
                # holds values computed before this step, which a fast predictor built now
                # (in train mode) would read. Drop it.
                self.gp.svgp.base_strategy._clear_cache()
            self.log("train/elbo", elbo.detach(), prog_bar=True, on_step=True, on_epoch=True,
                     batch_size=int(x.shape[0]))
            return loss
        assert self._acc is not None
        x, y = batch["x"], batch["y"]
        if self._cal is None:
            mean = self.gp.fast(variance=False).predict_mean(x)
        elif self._cal_stride == 1:
            mean, var = self.gp.fast(variance=True, calibrated=False).predict(x)
            self._cal.update(mean, var, y)
        else:
            mean = self.gp.fast(variance=False).predict_mean(x)
            k = self._cal_stride
            sub_mean, var = self.gp.fast(variance=True, calibrated=False).predict(x[::k])
            self._cal.update(sub_mean, var, y[::k])
        self._acc.update(mean, y)
        return None

    def on_train_epoch_start(self) -> None:
        """``"conjugate"``: train the small model's hyperparameters ``hyper_steps`` steps on
        the training rows and copy them into the full model; start new sums."""
        if self.variational != "conjugate":
            return
        assert self.hyper_svgp is not None
        dm = _data_module(self)
        if dm is None:
            raise RuntimeError(
                f"{type(self).__name__}: variational='conjugate' trains on a"
                f" PayloadDataModule's training rows"
            )
        x, y = dm.train_arrays()
        xs, ys = self.gp.standardize(x.to(self.device), y.to(self.device))
        assert ys is not None
        with torch.enable_grad():
            trace = self.hyper_svgp.fit_minibatch(
                xs, ys, steps=int(self.hparams["hyper_steps"]),
                batch_size=int(self.hparams.get("hyper_batch_size", 1024)),
                lr=float(self.hparams["lr"]), ngd_lr=float(self.hparams["ngd_lr"]),
                seed=int(self.hparams["kmeans_seed"]) + self.current_epoch,
            )
        self.gp.svgp.copy_hyperparameters_(self.hyper_svgp)
        self.log("train/hyper_elbo", trace[-1], on_step=False, on_epoch=True)
        self._stats = None

    def _conjugate_step(self, batch: Any, batch_idx: int) -> None:
        """Sum the batch's statistics; at the epoch's last batch solve q(u) and the noise
        (from the rows summed so far, scaled to ``num_data``: ``limit_train_batches`` works)."""
        x, y = batch
        xs, ys = self.gp.standardize(x, y)
        assert ys is not None
        stats = self.gp.svgp.conjugate_statistics(xs, ys)
        self._stats = stats if self._stats is None else self._stats.add_(stats)
        self._count_step()
        if batch_idx + 1 < self.trainer.num_training_batches:
            return
        elbo = self.gp.svgp.conjugate_update(self._stats, int(self.num_data))
        self._stats = None
        self.log("train/elbo", elbo, prog_bar=True, on_step=True, on_epoch=False,
                 batch_size=int(x.shape[0]))

    def _count_step(self) -> None:
        """Count a conjugate batch as a training step. Without an optimizer step Lightning's
        ``global_step`` (manual optimization: its optimizer-step counter) stays 0, and then
        ``ModelCheckpoint`` skips every top-k save, ``max_steps`` never ends and the logs of
        all epochs land on step 0. Lightning has no public way to count a step that is not
        an optimizer's; the counter is its fit loop's (stable since 2.0)."""
        progress = self.trainer.fit_loop.epoch_loop.manual_optimization.optim_step_progress
        progress.increment_ready()
        progress.increment_completed()

    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor | None:
        loss = self._shared_step(batch, "train", batch_idx)
        return loss if self.automatic_optimization else None

    def _fitting(self) -> bool:
        return bool(self.trainer.state.fn == "fit")

    def _eval_epoch_start(self) -> None:
        self._acc = RegressionAccumulator(self.feature_set.num_tasks)
        self._plot = None
        # The variance costs O(M^2) per row and output: only where coverage or the scale is
        # wanted (validate, test; validation in fit when recalibrating; not the sanity check).
        wanted = not self._fitting() or (self._calibrating_std()
                                         and not self.trainer.sanity_checking)
        self._cal = self.gp.calibration_accumulator() if wanted else None
        self._cal_stride = 1
        if self._cal is not None and self._fitting():
            dm = _data_module(self)
            rows = getattr(dm, "_rows", None) or {}  # the data module's validation rows
            n_val = len(rows.get("val", ()))
            self._cal_stride = max(1, math.ceil(n_val / STD_CALIBRATION_MAX_ROWS))

    def _eval_step(self, batch: dict[str, Any], batch_idx: int, stage: str) -> None:
        self._shared_step(batch, stage)
        wanted = self.hparams.get("plot_trajectory")
        if stage == "val" and wanted is not None and batch_idx == wanted and self._plot is None:
            mean, var = self.gp.predict(batch["x"])
            self._plot = {"t": batch["t"], "y": batch["y"], "mean": mean, "var": var,
                          "id": int(batch["trajectory_id"]), "source": int(batch["source"])}

    def _eval_epoch_end(self, stage: str) -> None:
        assert self._acc is not None
        state = self.trainer.strategy.reduce(self._acc.state.to(self.device), reduce_op="sum")
        acc = RegressionAccumulator(self.feature_set.num_tasks)
        acc.state = torch.as_tensor(state, dtype=torch.float64).cpu()
        if float(acc.state[0, 0]) == 0:
            return
        prefix = self._stage_prefix(stage)
        metrics = metrics_by_unit(acc.compute(), self.feature_set.targets, prefix=f"{prefix}/")
        metrics.update(self._coverage(stage, prefix))
        self.log_dict(metrics, sync_dist=False)
        if stage == "val":
            self._log_hp_metric(metrics[f"{prefix}/{hp_metric_source(self.feature_set.targets)}"])
        self._log_figure(prefix)

    def _coverage(self, stage: str, prefix: str) -> dict[str, float]:
        """The 2-sigma coverage of this epoch's rows; in fit's validation, the std scale
        fitted on them first (module doc)."""
        if self._cal is None:
            return {}
        state = self.trainer.strategy.reduce(self._cal.state.to(self.device), reduce_op="sum")
        cal = self.gp.calibration_accumulator()
        cal.state = torch.as_tensor(state, dtype=torch.float64).cpu()
        self._cal = None
        if cal.rows == 0:
            return {}
        targets = self.feature_set.targets
        out = {f"{prefix}/{c}_within_2sigma_uncalibrated": float(v)
               for c, v in zip(targets, cal.within_2sigma(), strict=True)}
        if stage == "val" and self._fitting():
            scale = cal.std_scale()
            self.gp.set_std_scale(scale)
            dm = _data_module(self)
            self.std_calibration = {
                "method": f"quantile {STD_CALIBRATION_QUANTILE} of |residual| / std at"
                          f" {STD_CALIBRATION_TARGET:.4f}, scale >= 1",
                "fitted_on": prefix, "rows": cal.rows, "epoch": int(self.current_epoch),
                "protocol": None if dm is None else dm.split,
                "quantile": cal.quantile().tolist(), "std_scale": scale.tolist(),
            }
            self._calibrated_this_fit = True
            out.update({f"calibration/{c}_std_scale": float(v)
                        for c, v in zip(targets, scale, strict=True)})
        else:
            out.update({f"{prefix}/{c}_within_2sigma": float(v)
                        for c, v in zip(targets, cal.within_2sigma(scaled=True), strict=True)})
        return out

    def _log_hp_metric(self, value: float) -> None:
        """Log ``hp_metric`` (this validation's RMSE of the first unit group, see
        :mod:`torch_payload.lightning.naming`); the first time in a run, also the
        hyperparameters with it, so that TensorBoard's HPARAMS tab shows a real number.

        The shipped configs set the logger's ``default_hp_metric: false``: then nothing
        else declares an ``hp_metric`` (Lightning's default writes -1 at step 0).
        """
        # In callback_metrics (ModelCheckpoint monitors it), written to the loggers below:
        # the first write to TensorBoard comes with the hyperparameters, and TensorBoard's
        # hparams call writes the value itself, so Lightning must not write it a second time.
        self.log("hp_metric", value, sync_dist=False, logger=False)
        if self.trainer.sanity_checking or not self.trainer.is_global_zero:
            return
        # the step Lightning logs this epoch's val/ metrics at (global_step, already past the
        # epoch's last batch, is one ahead of it here)
        step = int(getattr(self.trainer.fit_loop.epoch_loop, "_batches_that_stepped",
                           self.global_step))
        for logger in self.loggers:
            if isinstance(logger, TensorBoardLogger) and not self._hparams_logged:
                logger.log_hyperparams(self.logged_hparams(), metrics={"hp_metric": value},
                                       step=step)
                self._hparams_logged = True
            else:
                logger.log_metrics({"hp_metric": value}, step=step)

    def logged_hparams(self) -> dict[str, Any]:
        """What TensorBoard records as this run's hyperparameters: the data module's and
        this module's (resolved: the feature set's columns, sizes), without internal keys
        (a leading ``_``, as LightningCLI's ``_instantiator``)."""
        dm = _data_module(self)
        merged = {**(dict(dm.hparams_initial) if dm is not None else {}), **dict(self.hparams)}
        return {k: v for k, v in merged.items() if not k.startswith("_")}

    def _log_figure(self, prefix: str) -> None:
        logger = self.logger
        if (self._plot is None or self.trainer.sanity_checking or not self.trainer.is_global_zero
                or not isinstance(logger, TensorBoardLogger)):
            return
        p = self._plot
        fig = trajectory_figure(
            p["t"], p["y"], p["mean"], p["var"], self.feature_set.targets,
            title=f"{prefix}: trajectory {p['id']} (file {p['source']}), step {self.global_step}",
        )
        logger.experiment.add_figure(f"{prefix}/trajectory", fig, self.global_step, close=True)

    def on_validation_epoch_start(self) -> None:
        self._eval_epoch_start()

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "val")

    def on_validation_epoch_end(self) -> None:
        self._eval_epoch_end("val")

    def on_test_epoch_start(self) -> None:
        self._eval_epoch_start()

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "test")

    def on_test_epoch_end(self) -> None:
        self._eval_epoch_end("test")

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, Any]:
        """One trajectory's ``mean``, ``var`` (physical units, GPyTorch's path) with its
        ``trajectory_id``, ``source``, ``t`` and measured ``y``."""
        mean, var = self.gp.predict(batch["x"])
        return {"trajectory_id": batch["trajectory_id"], "source": batch["source"],
                "t": batch["t"], "y": batch["y"], "mean": mean, "var": var}

    # ------------------------------------------------------------------ prediction API

    def predict(
        self, x: torch.Tensor, *, observation_noise: bool = True, fast: bool = True,
        calibrated: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean and variance in physical units.

        Args:
            x: ``(*batch, D)`` inputs, columns ``feature_set.inputs``, physical units.
            observation_noise: include the likelihood noise (a measurement) or not.
            fast: the precomputed float64 path (built once per parameter state; then
                O(M D) per row for the mean, O(M^2) for the variance) or GPyTorch's own.
                They agree to ~1e-10 for a float64 model and to float32 rounding (~1e-5
                relative) for the default float32 one.
            calibrated: the variance times the held-out recalibration's
                ``gp.variance_scale`` (module doc); ``False``: the model's own.

        Returns:
            ``mean, var``: ``(*batch, T)`` float64, target units and units^2.
        """
        if not self.gp.fitted:
            raise RuntimeError(f"{type(self).__name__}: not trained (standardizers unfitted)")
        x = torch.as_tensor(x)
        if fast:
            return self.gp.fast(variance=True, calibrated=calibrated).predict(
                x, observation_noise=observation_noise)
        mean, var = self.gp.predict(x, observation_noise=observation_noise,
                                    calibrated=calibrated)
        return mean.to(torch.float64), var.to(torch.float64)

    def predict_frame(self, frame: pd.DataFrame, *, observation_noise: bool = True) -> pd.DataFrame:
        """Predict for every row of ``frame`` (it needs the input columns).

        Returns:
            a frame with ``frame``'s index: one column per target (mean) and one
            ``<target>_std`` per target (predictive standard deviation, recalibrated:
            module doc), physical units.
        """
        fs = self.feature_set
        if missing := [c for c in fs.inputs if c not in frame.columns]:
            raise ValueError(
                f"frame: missing input column(s) {missing} of the feature set {fs.describe()}"
            )
        x = torch.as_tensor(frame[list(fs.inputs)].to_numpy(dtype="float64", copy=True))
        mean, var = self.predict(x, observation_noise=observation_noise)
        out = {name: mean[:, j].numpy() for j, name in enumerate(fs.targets)}
        out.update({f"{name}_std": var[:, j].clamp_min(0).sqrt().numpy()
                    for j, name in enumerate(fs.targets)})
        return pd.DataFrame(out, index=frame.index)

    # ------------------------------------------------------------------ checkpoints

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        svgp = self.gp.svgp
        checkpoint[CHECKPOINT_KEY] = {
            "format": CHECKPOINT_FORMAT, "kind": "gp", "class": type(self).__name__,
            "feature_set": self.feature_set.to_dict(), "robot_hash": self.robot_hash,
            "num_inducing": svgp.num_inducing, "input_dim": svgp.input_dim,
            "num_tasks": svgp.num_tasks, "num_data": int(self.num_data),
            "data": _plain(self.data_summary), "library_version": __version__,
            "prior": self.gp.prior_name,
            "prior_robot_hash": None if self.gp.prior is None else self.gp.prior.robot_hash,
            "prior_base_frame": None if self.gp.prior is None else self.gp.prior.base_frame,
            "prior_sensor_frame": None if self.gp.prior is None else self.gp.prior.sensor_frame,
            "std_calibration": _plain(self.std_calibration),
        }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if CHECKPOINT_KEY not in checkpoint:
            raise CheckpointError(
                f"checkpoint: not written by a torch_payload module (no {CHECKPOINT_KEY!r} record)"
            )
        fs = checkpoint_feature_set(checkpoint, "being loaded")
        if not fs.same_columns(self.feature_set):
            raise CheckpointError(
                f"checkpoint: holds a GP over {fs.describe()}, but this {type(self).__name__} is"
                f" over {self.feature_set.describe()}; load it with the matching features"
            )
        record = checkpoint[CHECKPOINT_KEY]
        saved_prior = record.get("prior", "none")
        if saved_prior != self.gp.prior_name:
            raise CheckpointError(
                f"checkpoint: holds a GP with prior {saved_prior!r}, but this"
                f" {type(self).__name__} was made with prior {self.gp.prior_name!r}; load it"
                f" without overriding the prior"
            )
        self.robot_hash = record.get("robot_hash")
        self.data_summary = dict(record.get("data") or {})
        self.std_calibration = dict(record.get("std_calibration") or {})
        prior = self.gp.prior
        if prior is not None:
            prior.robot_hash = record.get("prior_robot_hash")
            # Checkpoints written before the frames were recorded used the defaults.
            prior.base_frame = record.get("prior_base_frame") or prior.base_frame
            prior.sensor_frame = record.get("prior_sensor_frame") or prior.sensor_frame

    @classmethod
    def load_from_checkpoint(
        cls,
        checkpoint_path: str | Path | IO[Any],
        map_location: Any = None,
        hparams_file: str | Path | None = None,
        strict: bool | None = None,
        weights_only: bool | None = None,
        *,
        expect_features: FeatureSpec | None = None,
        **kwargs: Any,
    ) -> GPModule:
        """Load a trained GP, refusing a corrupt file or one for another feature set.

        Args:
            checkpoint_path: the ``.ckpt`` file.
            map_location: default CPU.
            expect_features: if given, the checkpoint's feature set must have exactly
                these columns.
            hparams_file, strict, weights_only, kwargs: as Lightning's.

        Raises:
            CheckpointError: unreadable or foreign file, a feature set other than
                ``expect_features`` or than this class's targets.

        The model is returned in eval mode on the CPU, caches cleared (``train()`` then
        ``eval()``: DESIGN.md's GPyTorch pitfall).
        """
        if isinstance(checkpoint_path, str | os.PathLike):
            where = repr(str(checkpoint_path))
            ckpt = read_checkpoint(checkpoint_path)
            fs = checkpoint_feature_set(ckpt, where)
            try:
                cls._check_targets(fs, f"checkpoint {where}")
            except ValueError as exc:
                raise CheckpointError(str(exc)) from None
            if expect_features is not None:
                want = resolve_features(expect_features)
                if not want.same_columns(fs):
                    raise CheckpointError(
                        f"checkpoint {where}: holds a GP over {fs.describe()}, expected"
                        f" {want.describe()}"
                    )
        model = super().load_from_checkpoint(
            checkpoint_path, map_location=map_location or "cpu", hparams_file=hparams_file,
            strict=strict, weights_only=weights_only, **kwargs,
        )
        assert isinstance(model, GPModule)
        model.train()
        model.eval()
        return model


class EffortGP(GPModule):
    """GP_effort: ``(q, qd, qdd) -> effort`` by default; any inputs, targets the efforts."""

    default_features = "effort"
    required_targets = tuple(EFFORT_COLUMNS)


class WrenchGP(GPModule):
    """GP_wrench: ``(q, qdd, effort) -> (fx..tz)`` by default; any inputs, targets the wrench."""

    default_features = "wrench"
    required_targets = tuple(WRENCH_COLUMNS)


def _plain(value: Any) -> Any:
    """``value`` with tuples as lists and numpy scalars as Python numbers (weights_only safe)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    return value
