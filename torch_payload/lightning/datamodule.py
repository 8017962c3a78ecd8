"""The LightningDataModule over torch_payload datasets: splits, subsampling, generation.

Three split protocols:

- ``"trajectory"`` (default): whole trajectories go to train, validation or test; no
  trajectory is in two splits. This is what "test" and "live" mean in this project.
- ``"file"``: whole files (recordings) go to train, validation or test. An imported
  recording is one run of the robot, which the import splits into trajectories at rests
  and gaps; the pieces of one run share its motion and its day, so a test on new runs
  leaves whole files out (the real UR10e's ``configs/effort_ur10e_real.yaml``).
- ``"shuffled_rows"``: rows are shuffled and split regardless of trajectory -- the
  study's protocol (its Sec. 4.1: shuffle, 80/20). Rows of one trajectory land in train
  and test, so its test scores measure interpolation between neighbouring samples, not
  prediction on a new trajectory. Metrics computed on it are logged under
  ``val_shuffled_rows/...`` and ``test_shuffled_rows/...`` instead of ``val/...`` and
  ``test/...``, and :attr:`PayloadDataModule.protocol` says so.

Training batches are random rows (inputs and targets of the model's feature set, physical
units, float64; with ``input_preprocessing="parallel"`` both the causally filtered values,
see :class:`~torch_payload.models.features.InputPreprocessing`). Validation, test and
predict batches are whole trajectories in time order
(one batch each, with their ids; under ``"shuffled_rows"`` the rows of a trajectory that
fell into that split). Standardizers are not fitted here: the model fits them on
:meth:`PayloadDataModule.train_arrays` (training rows only) and keeps them in its state.

Files are read in :meth:`~PayloadDataModule.setup` and generated (when missing) in
:meth:`~PayloadDataModule.prepare_data`, never in ``__init__``.

Imported files may lack a signal: a recording of joint currents only (``import
--no-wrench``) has zeros in ``fx .. tz`` and says so in its metadata (``wrench_source``
``"none ..."``), likewise ``--effort none``. Such files serve any feature set that does not
read or predict the missing columns (an effort model on a robot without an F/T sensor);
:meth:`~PayloadDataModule.setup` refuses one that does, naming the file and the columns.

The robot: ``robot`` is the URDF the data was recorded with (default the shipped
``urdf/ur5.urdf``), ``base_frame`` / ``sensor_frame`` the chain from the inertial base to
the F/T measurement frame (default ``base`` / ``ft_frame``, as ``identify`` and ``live``).
:meth:`~PayloadDataModule.setup` refuses a file whose metadata ``robot_hash`` is not that
URDF's, frames that are not links of it, and an imported file whose recorded frames are
others; a missing file is simulated with this robot. The GP modules build their physics
prior from the same robot and frames (:mod:`torch_payload.lightning.modules`).

Under DDP, Lightning's ``DistributedSampler`` shares the training rows and the evaluation
trajectories out between ranks; to give every rank the same number of items it repeats up
to ``world_size - 1`` trajectories, which then count twice in that epoch's metrics. The
ELBO's ``num_data`` stays the full training size (:attr:`PayloadDataModule.num_train`).
"""

from __future__ import annotations

import dataclasses
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, TensorDataset

from torch_payload.constants import DEFAULT_BASE_FRAME, DEFAULT_SENSOR_FRAME
from torch_payload.datasets import (
    EFFORT_COLUMNS,
    N_JOINTS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
    DatasetError,
    DatasetMetadata,
    read_dataset,
)
from torch_payload.models import FeatureSet, resolve_features
from torch_payload.models.features import InputPreprocessing
from torch_payload.signal import DEFAULT_CUTOFF_HZ

if TYPE_CHECKING:
    from torch_payload.sim import RobotDescription

__all__ = [
    "DEFAULT_BASE_FRAME",
    "DEFAULT_GENERATION",
    "DEFAULT_SENSOR_FRAME",
    "PROTOCOL_LABELS",
    "PayloadDataModule",
    "TrajectoryBatches",
]

log = logging.getLogger(__name__)

#: What ``prepare_data`` simulates for a missing file when ``generate`` does not say
#: otherwise: GenerationConfig's own defaults (10 Cartesian trajectories, seed 0, no payload,
#: no noise; about 6,500 rows, 1-3 s), so that ``fit`` works on a fresh checkout.
DEFAULT_GENERATION: Final[dict[str, Any]] = {"dataset": "cartesian", "trajectories": 10, "seed": 0}

#: How each split protocol is labelled wherever it is reported.
PROTOCOL_LABELS: Final[dict[str, str]] = {
    "trajectory": "trajectory split: validation/test trajectories are never seen in training",
    "file": "file split: validation/test recordings (whole files) are never seen in training",
    "shuffled_rows": (
        "shuffled-row split (the study's protocol): rows of the same trajectories are in"
        " train and test, so scores measure interpolation, not new trajectories"
    ),
}


Split = Literal["trajectory", "file", "shuffled_rows"]
PredictSplit = Literal["train", "val", "test", "all"]


class TrajectoryBatches(Dataset[dict[str, Any]]):
    """One item per trajectory: a dict of tensors, rows in time order.

    Item keys: ``"trajectory_id"`` (its id in its file), ``"source"`` (index of the file in
    ``paths``), ``"t"`` ``(n,)`` [s], ``"x"`` ``(n, D)``, ``"y"`` ``(n, T)`` (the feature
    set's columns, physical units), ``"sensors"`` ``(n, 30)`` (all of
    :data:`~torch_payload.datasets.SENSOR_COLUMNS`), all float64 except the two ids (int64
    scalars).
    """

    def __init__(self, items: list[dict[str, Any]]) -> None:
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.items[i]


def _share(n: int, fraction: float) -> int:
    """``round(fraction * n)``, but at least 1 when the fraction is positive."""
    if fraction <= 0:
        return 0
    return max(1, round(fraction * n))


class PayloadDataModule(pl.LightningDataModule):
    """Datasets from Parquet files, split and batched for the GP modules.

    Args:
        paths: one or more dataset files (``data/...parquet``). Several files are joined;
            their trajectories are told apart by (file, trajectory id). Each must have been
            recorded with ``robot`` (metadata ``robot_hash``).
        features: the feature set: a preset (``"effort"``, ``"wrench"``) or
            ``{"inputs": [...], "targets": [...]}``; ``None`` (default) takes the model's
            (``trainer.lightning_module.feature_set``).
        split: ``"trajectory"``, ``"file"`` (whole recordings) or ``"shuffled_rows"`` (the
            study's; see the module doc).
        val_fraction: share of trajectories (or rows) for validation; ignored with
            ``n_folds``.
        test_fraction: share for test, taken first. ``1.0`` makes the whole file a test set
            (e.g. a file of new trajectories for the serial test).
        subsample: keep this many random rows of the training split (the study: 7,000 ...
            70,000); ``None`` keeps all.
        batch_size: training rows per batch.
        seed: seeds every split and the subsample (and the training shuffle).
        fold, n_folds: k-fold cross-validation over the non-test trajectories (rows for
            ``"shuffled_rows"``): fold ``fold`` of ``n_folds`` is the validation set.
        generate: fields of :class:`torch_payload.sim.GenerationConfig` used by
            ``prepare_data`` to simulate a missing file, over :data:`DEFAULT_GENERATION`;
            one dict for all paths or a list with one per path.
        generate_missing: simulate missing files (default) or refuse them.
        num_workers: DataLoader workers for the training rows.
        predict_split: which split ``predict`` runs on.
        robot: the URDF the data was recorded with (and a missing file is simulated with);
            ``None``: the one ``generate`` names, else the shipped ``urdf/ur5.urdf``.
        base_frame: the chain's inertial base link; ``None``: :data:`DEFAULT_BASE_FRAME`.
        sensor_frame: the F/T measurement frame's link; ``None``:
            :data:`DEFAULT_SENSOR_FRAME`.
        input_preprocessing: how the input values are built
            (:class:`~torch_payload.models.features.InputPreprocessing`): ``"recorded"``
            (default: the columns as they are), ``"causal"`` (qdd from the backward
            difference of qd, causally low-passed at ``input_cutoff_hz``) or ``"parallel"``
            (qdd from the backward difference, then every signal column, the targets
            included, through the same causal low-pass, restarted at each trajectory: the
            model learns the filtered effort or wrench from filtered inputs, and ``x``,
            ``y`` and ``sensors`` of every split are the filtered values), what ``live``
            and ``replay`` then rebuild sample by sample; recorded in the checkpoint's data
            summary.
        input_cutoff_hz: that low-pass's cut-off [Hz] (``None``: unfiltered; not with
            ``"parallel"``).
        input_velocity: where qd comes from: ``"recorded"`` (default) or ``"from_q"`` (the
            backward difference of q, and qdd that of the rebuilt qd; with ``"causal"`` or
            ``"parallel"``).
    """

    def __init__(
        self,
        paths: str | Sequence[str] = "data/cartesian.parquet",
        features: str | dict[str, Any] | None = None,
        split: Split = "trajectory",
        val_fraction: float = 0.1,
        test_fraction: float = 0.1,
        subsample: int | None = None,
        batch_size: int = 1024,
        seed: int = 0,
        fold: int | None = None,
        n_folds: int | None = None,
        generate: dict[str, Any] | list[dict[str, Any]] | None = None,
        generate_missing: bool = True,
        num_workers: int = 0,
        predict_split: PredictSplit = "test",
        robot: str | None = None,
        base_frame: str | None = None,
        sensor_frame: str | None = None,
        input_preprocessing: str = "recorded",
        input_cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
        input_velocity: str = "recorded",
    ) -> None:
        super().__init__()
        self.input_preprocessing = InputPreprocessing(input_preprocessing, input_cutoff_hz,
                                                      velocity=input_velocity)
        # "features" is the model's hyperparameter too; Lightning refuses the same key with
        # two values in the logged hparams, so the data module does not log its copy.
        self.save_hyperparameters(ignore=["features"])
        self.paths = [Path(paths)] if isinstance(paths, str | Path) else [Path(p) for p in paths]
        if not self.paths:
            raise ValueError("paths: expected at least one dataset file, got none")
        self.features = features
        if features is not None:
            resolve_features(features)  # refuse a bad spec now, not after reading files
        if split not in PROTOCOL_LABELS:
            raise ValueError(f"split: expected one of {list(PROTOCOL_LABELS)}, got {split!r}")
        self.split = split
        if not 0 <= test_fraction <= 1:
            raise ValueError(f"test_fraction: expected 0 <= f <= 1, got {test_fraction}")
        if not 0 <= val_fraction < 1:
            raise ValueError(f"val_fraction: expected 0 <= f < 1, got {val_fraction}")
        if test_fraction < 1 and n_folds is None and val_fraction + test_fraction >= 1:
            raise ValueError(
                f"val_fraction + test_fraction: expected < 1 (something left to train on), got"
                f" {val_fraction} + {test_fraction}"
            )
        self.val_fraction = val_fraction
        self.test_fraction = test_fraction
        if (fold is None) != (n_folds is None):
            raise ValueError(
                f"fold, n_folds: give both or neither, got fold={fold}, n_folds={n_folds}"
            )
        if n_folds is not None and fold is not None and not (n_folds >= 2 and 0 <= fold < n_folds):
            raise ValueError(f"fold, n_folds: expected n_folds >= 2 and 0 <= fold < n_folds, got"
                             f" fold={fold}, n_folds={n_folds}")
        self.fold, self.n_folds = fold, n_folds
        if subsample is not None and subsample < 1:
            raise ValueError(f"subsample: expected None or >= 1 rows, got {subsample}")
        self.subsample = subsample
        if batch_size < 1:
            raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.seed = seed
        if isinstance(generate, list) and len(generate) != len(self.paths):
            raise ValueError(
                f"generate: a list needs one dict per path ({len(self.paths)}), got {len(generate)}"
            )
        self.generate = generate
        self.generate_missing = generate_missing
        self.num_workers = num_workers
        if predict_split not in ("train", "val", "test", "all"):
            raise ValueError(
                f"predict_split: expected train, val, test or all, got {predict_split!r}"
            )
        self.predict_split = predict_split
        self.robot = robot
        self.base_frame: str = DEFAULT_BASE_FRAME if base_frame is None else base_frame
        self.sensor_frame: str = DEFAULT_SENSOR_FRAME if sensor_frame is None else sensor_frame
        self._robot: RobotDescription | None = None  # robot_description() reads it once
        self._check_generate_specs()
        # Set by setup():
        self.feature_set: FeatureSet | None = None
        self.metadata_by_source: list[DatasetMetadata] = []
        self._arrays: dict[str, torch.Tensor] = {}
        self._rows: dict[str, np.ndarray] = {}
        self._summary: dict[str, Any] = {}

    # ------------------------------------------------------------------ properties

    @property
    def protocol(self) -> str:
        """The label of the split protocol (see :data:`PROTOCOL_LABELS`)."""
        return PROTOCOL_LABELS[self.split]

    def stage_prefix(self, stage: str) -> str:
        """Metric prefix: ``"val"``/``"test"``; ``"val_shuffled_rows"``... for the study's split."""
        return f"{stage}_shuffled_rows" if self.split == "shuffled_rows" else stage

    @property
    def metadata(self) -> DatasetMetadata:
        """The first file's metadata (all files share the robot)."""
        self._check_setup()
        return self.metadata_by_source[0]

    @property
    def robot_hash(self) -> str:
        """Robot description hash of the data."""
        return self.metadata.robot_hash

    def robot_description(self) -> RobotDescription:
        """The robot (``robot``, else ``generate``'s, else the shipped UR5), read and checked
        once: ``generate`` names no other URDF, and ``base_frame`` to ``sensor_frame`` is a
        chain of :data:`~torch_payload.datasets.N_JOINTS` revolute joints in it.

        Raises:
            ValueError: an unreadable URDF, another robot in ``generate``, unknown frames
                (the message lists the URDF's links), a chain of another length.
        """
        if self._robot is None:
            from torch_payload.kinematics import SensorKinematics
            from torch_payload.sim import RobotDescription

            robot = RobotDescription.load(self._robot_arg())
            for spec in self._generate_specs():
                other = spec.get("robot")
                if other is not None and RobotDescription.load(other).sha256 != robot.sha256:
                    raise ValueError(
                        f"generate.robot: {other!r} is another robot description than robot"
                        f" {robot.source!r} (--robot / data.robot); give one of them, or the"
                        f" same URDF to both"
                    )
            try:
                kin = SensorKinematics(robot.text, self.base_frame, self.sensor_frame)
            except ValueError as err:
                raise ValueError(
                    f"{err} (robot {robot.source}); set the frames with --base-frame /"
                    f" --sensor-frame or data.base_frame / data.sensor_frame"
                ) from err
            if kin.n_joints != N_JOINTS:
                raise ValueError(
                    f"base_frame, sensor_frame: the data has {N_JOINTS} joints, but robot"
                    f" {robot.source} has {kin.n_joints} revolute joints from"
                    f" {self.base_frame!r} to {self.sensor_frame!r}; pick the arm's base and"
                    f" sensor links"
                )
            self._robot = robot
        return self._robot

    def _check_generate_specs(self) -> None:
        """Refuse a bad ``generate`` at once, whether or not a file is missing: a config
        that names ``trajectories: -1`` is wrong even while its file exists."""
        specs = [s for s in self._generate_specs() if s]
        if not specs:
            return
        for spec in specs:
            try:
                self._generation_config(spec).validate()
            except (TypeError, ValueError) as exc:
                raise ValueError(f"generate: {exc}".replace(" --", " ")) from None

    def _generation_config(self, spec: dict[str, Any]) -> Any:
        """The :class:`~torch_payload.sim.GenerationConfig` of one ``generate`` dict (the
        defaults of :data:`DEFAULT_GENERATION`, the data module's robot)."""
        from torch_payload.sim import GenerationConfig

        if not isinstance(spec, dict):
            raise ValueError(f"expected a dict of GenerationConfig fields, got {spec!r}")
        fields = {f.name for f in dataclasses.fields(GenerationConfig)}
        if unknown := sorted(set(spec) - fields):
            raise ValueError(f"unknown GenerationConfig field(s) {unknown}; expected some of"
                             f" {sorted(fields)}")
        # robot None keeps GenerationConfig's own default (the shipped URDF)
        args = {**DEFAULT_GENERATION, **spec, "robot": spec.get("robot") or self._robot_arg()}
        if "shard" in args:
            args["shard"] = tuple(args["shard"])
        return GenerationConfig(**args)

    def _generate_specs(self) -> list[dict[str, Any]]:
        """The ``generate`` dicts, one per path."""
        if isinstance(self.generate, list):
            return self.generate
        return [self.generate or {}] * len(self.paths)

    def _robot_arg(self) -> str | None:
        """``robot``, else the one URDF that ``generate`` names, else ``None`` (shipped)."""
        if self.robot is not None:
            return self.robot
        named = sorted({str(s["robot"]) for s in self._generate_specs() if s.get("robot")})
        if len(named) > 1:
            raise ValueError(
                f"generate.robot: names {named}, but one data module serves one robot; set"
                f" data.robot (--robot) and leave generate.robot out"
            )
        return named[0] if named else None

    @property
    def num_train(self) -> int:
        """Rows in the training split after subsampling: the ELBO's ``num_data``."""
        self._check_setup()
        return len(self._rows["train"])

    @property
    def summary(self) -> dict[str, Any]:
        """Rows and trajectories per split, the protocol and the files (for logs/checkpoints)."""
        self._check_setup()
        return dict(self._summary)

    def split_trajectories(self, name: str) -> set[tuple[int, int]]:
        """The (source, trajectory_id) pairs with rows in split ``name``."""
        self._check_setup()
        rows = self._rows[name]
        src = self._arrays["source"][rows].tolist()
        tid = self._arrays["trajectory_id"][rows].tolist()
        return set(zip(src, tid, strict=True))

    def split_rows(self, name: str) -> np.ndarray:
        """Row indices (into the joined frame) of split ``name``: train, val or test."""
        self._check_setup()
        return self._rows[name].copy()

    # ------------------------------------------------------------------ Lightning hooks

    def prepare_data(self) -> None:
        """Simulate each missing file with the robot (rank 0 only, as Lightning calls it)."""
        specs = self._generate_specs()
        for i, path in enumerate(self.paths):
            if path.exists():
                continue
            if not self.generate_missing:
                raise FileNotFoundError(
                    f"paths[{i}]: {str(path)!r} does not exist and generate_missing is false;"
                    f" simulate it (`torch-payload simulate`) or set data.generate_missing=true"
                )
            from torch_payload.sim import generate_dataset
            from torch_payload.sim.model import SENSOR_FRAME

            if self.sensor_frame != SENSOR_FRAME:
                raise ValueError(
                    f"paths[{i}]: {str(path)!r} does not exist, and the simulator records the"
                    f" wrench at {SENSOR_FRAME!r}, not at sensor_frame {self.sensor_frame!r};"
                    f" simulate it with the default sensor frame, or give a recorded file"
                )
            self.robot_description()  # refuse bad frames or robots before simulating
            cfg = self._generation_config(specs[i])
            log.info("%s is missing: simulating %s", path, cfg)
            # a person at a terminal sees the simulation's progress (the study's 1,000
            # trajectories take minutes); logs and tests get the summary line only
            print(f"{path} is missing: simulating {cfg.trajectories} {cfg.dataset} "
                  f"trajectories (seed {cfg.seed})", file=sys.stderr, flush=True)
            summary = generate_dataset(cfg, path, progress=sys.stderr.isatty())
            log.info(summary.line())

    def setup(self, stage: str | None = None) -> None:
        """Read the files, resolve the feature set and make the splits (once)."""
        if self._arrays:
            return
        self.feature_set = self._resolve_feature_set()
        fs = self.feature_set
        frames, sources, metas = [], [], []
        for i, path in enumerate(self.paths):
            ds = read_dataset(path)
            frames.append(self.input_preprocessing.apply(ds.frame, ds.metadata.sample_rate_hz))
            sources.append(np.full(len(ds.frame), i, dtype=np.int64))
            metas.append(ds.metadata)
        robot = self.robot_description()
        for i, (path, meta) in enumerate(zip(self.paths, metas, strict=True)):
            self._check_recorded_robot(f"paths[{i}]: {str(path)!r}", meta, robot)
            self._check_signals(f"paths[{i}]: {str(path)!r}", meta, fs)
        self.metadata_by_source = metas
        self._note_untared(fs, metas)
        import pandas as pd

        frame = pd.concat(frames, ignore_index=True)
        source = np.concatenate(sources)
        tid = frame["trajectory_id"].to_numpy(dtype=np.int64, copy=True)
        # A global trajectory key: (source, trajectory_id) -> 0..K-1.
        pairs = np.stack([source, tid], 1)
        uniq, key = np.unique(pairs, axis=0, return_inverse=True)
        key = key.reshape(-1)

        def cols(names: Sequence[str]) -> torch.Tensor:
            return torch.from_numpy(frame[list(names)].to_numpy(dtype=np.float64, copy=True))

        self._arrays = {
            "x": cols(fs.inputs), "y": cols(fs.targets), "sensors": cols(SENSOR_COLUMNS),
            "t": torch.from_numpy(frame["t"].to_numpy(dtype=np.float64, copy=True)),
            "source": torch.as_tensor(source), "trajectory_id": torch.as_tensor(tid),
            "key": torch.as_tensor(key),
        }
        self._rows = self._make_splits(key, len(uniq))
        self._summary = {
            "protocol": self.split, "protocol_label": self.protocol,
            "paths": [str(p) for p in self.paths],
            "kinds": [m.kind for m in metas], "robot_hash": metas[0].robot_hash,
            "robot": robot.source, "base_frame": self.base_frame,
            "sensor_frame": self.sensor_frame,
            # the simulation seeds of the training data: live runs must use others
            "dataset_seeds": [m.seed for m in metas],
            # how the F/T data was recorded and re-zeroed (live compares its own tare)
            "noise_models": [m.noise_model for m in metas],
            "ft_tared": ["ft_tare" in m.extra for m in metas],
            "input_preprocessing": self.input_preprocessing.to_dict(),
            "seed": self.seed, "subsample": self.subsample,
            "fold": self.fold, "n_folds": self.n_folds,
            **{f"{name}_rows": len(rows) for name, rows in self._rows.items()},
            **{f"{name}_trajectories": len(np.unique(key[rows]))
               for name, rows in self._rows.items()},
        }
        log.info("data: %s; %s", self.protocol, self._summary)

    def _note_untared(self, fs: Any, metas: Sequence[DatasetMetadata]) -> None:
        """One warning line per file where a model of the wrench would learn a sensor
        offset: F/T data with noise (a real sensor's, or a simulated one that drifts) not
        re-zeroed at rest (no ``ft_tare`` in its metadata). ``live`` re-zeroes by default,
        so such a model would keep the offset in what it isolates."""
        if not any(c in WRENCH_COLUMNS for c in fs.targets):
            return
        for path, meta in zip(self.paths, metas, strict=True):
            if meta.noise_model != "none" and "ft_tare" not in meta.extra:
                log.warning(
                    "data: %s: F/T not re-zeroed at rest (noise %s, no ft_tare in its "
                    "metadata); live re-zeroes by default: run torch-payload tare --data %s "
                    "--calibration GRIPPER.parquet --out TARED.parquet and train on that",
                    path, meta.noise_model, path)

    def _check_recorded_robot(self, where: str, meta: DatasetMetadata,
                              robot: RobotDescription) -> None:
        """Refuse a file recorded with another robot description, or (imported files
        record them) with other frames."""
        if meta.robot_hash != robot.sha256:
            recorded = meta.extra.get("robot_source")
            source = f" ({recorded})" if recorded else ""
            raise DatasetError(
                f"{where} was recorded with robot description {meta.robot_hash[:12]}..."
                f"{source}, but the robot is {robot.source} ({robot.sha256[:12]}...); pass the"
                f" URDF it was recorded with (--robot PATH.urdf or data.robot), or data"
                f" recorded with this robot"
            )
        for key in ("base_frame", "sensor_frame"):
            recorded = meta.extra.get(key)
            if recorded is not None and recorded != getattr(self, key):
                flag = key.replace("_", "-")
                raise DatasetError(
                    f"{where} was recorded with {key} {recorded!r}, but the data module's is"
                    f" {getattr(self, key)!r}; pass --{flag} {recorded} (or data.{key})"
                )

    @staticmethod
    def _check_signals(where: str, meta: DatasetMetadata, fs: FeatureSet) -> None:
        """Refuse a feature set that reads or predicts a signal the file was imported
        without (its columns are zeros, ``extra["<signal>_source"]`` starts with ``none``)."""
        for signal, columns in (("wrench", WRENCH_COLUMNS), ("effort", EFFORT_COLUMNS)):
            if not str(meta.extra.get(f"{signal}_source", "")).startswith("none"):
                continue
            if used := [c for c in (*fs.inputs, *fs.targets) if c in columns]:
                raise DatasetError(
                    f"{where} was imported without a {signal} (its {columns[0]}..{columns[-1]}"
                    f" are zeros), but the feature set {fs.describe()} uses {used}; give"
                    f" recordings with a {signal}, or a model that does not use it"
                    + (" (EffortGP, features 'effort')" if signal == "wrench" else "")
                )

    # ------------------------------------------------------------------ splits

    def _resolve_feature_set(self) -> FeatureSet:
        if self.features is not None:
            return resolve_features(self.features)
        module = self.trainer.lightning_module if self.trainer is not None else None
        fs = getattr(module, "feature_set", None)
        if not isinstance(fs, FeatureSet):
            raise ValueError(
                "features: not given, and there is no model with a feature_set to take it"
                " from; set data.features (e.g. 'effort') or attach the data module to a"
                " trainer with a GP module"
            )
        return fs

    def _make_splits(self, key: np.ndarray, n_traj: int) -> dict[str, np.ndarray]:
        rng = np.random.default_rng(self.seed)
        n_rows = len(key)
        # Units that are split: trajectories (keys), files (sources) or rows.
        source = self._arrays["source"].numpy() if self._arrays else None
        n_units = {"trajectory": n_traj, "file": len(self.paths)}.get(self.split, n_rows)
        what = {"trajectory": "trajectories", "file": "files"}.get(self.split, "rows")
        perm = rng.permutation(n_units)
        n_test = n_units if self.test_fraction >= 1 else _share(n_units, self.test_fraction)
        test_u, rest = perm[:n_test], perm[n_test:]
        if self.n_folds is not None and self.fold is not None:
            if len(rest) < self.n_folds:
                raise ValueError(
                    f"n_folds: {self.n_folds} folds need at least as many non-test {what},"
                    f" got {len(rest)}"
                )
            folds = np.array_split(rest, self.n_folds)
            val_u = folds[self.fold]
            train_u = np.concatenate([f for i, f in enumerate(folds) if i != self.fold])
        else:
            n_val = min(_share(n_units, self.val_fraction), len(rest))
            val_u, train_u = rest[:n_val], rest[n_val:]
        if self.test_fraction < 1 and len(train_u) == 0:
            raise ValueError(
                f"split: {n_units} {what} in {', '.join(repr(str(p)) for p in self.paths)}"
                f" leave none for training with val_fraction="
                f"{self.val_fraction}, test_fraction={self.test_fraction}; give more data or"
                f" lower the fractions"
            )
        if self.split == "trajectory":
            unit_of_row = key
        elif self.split == "file":
            assert source is not None
            unit_of_row = source
        else:
            unit_of_row = np.arange(n_rows)
        out: dict[str, np.ndarray] = {}
        for name, units in (("train", train_u), ("val", val_u), ("test", test_u)):
            out[name] = np.flatnonzero(np.isin(unit_of_row, units))
        if self.subsample is not None and len(out["train"]):
            if self.subsample > len(out["train"]):
                raise ValueError(
                    f"subsample: {self.subsample} rows asked for, but the training split has"
                    f" {len(out['train'])}; lower subsample or give more data"
                )
            pick = rng.choice(len(out["train"]), size=self.subsample, replace=False)
            out["train"] = np.sort(out["train"][pick])
        return out

    # ------------------------------------------------------------------ data access

    def train_arrays(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``x: (N, D)``, ``y: (N, T)`` of the training rows (after subsampling), float64,
        physical units: what the model fits its standardizers and k-means on."""
        self._check_setup()
        rows = torch.as_tensor(self._rows["train"])
        if len(rows) == 0:
            raise ValueError("train: the training split is empty (test_fraction=1?)")
        return self._arrays["x"][rows], self._arrays["y"][rows]

    def trajectories(self, name: str) -> TrajectoryBatches:
        """The trajectories of split ``name`` (train, val, test, all) as batches."""
        self._check_setup()
        rows = np.arange(len(self._arrays["key"])) if name == "all" else self._rows[name]
        a = self._arrays
        key = a["key"][rows].numpy()
        items = []
        for k in np.unique(key):
            r = torch.as_tensor(rows[key == k])
            r = r[torch.argsort(a["t"][r], stable=True)]
            items.append({
                "trajectory_id": a["trajectory_id"][r[0]], "source": a["source"][r[0]],
                "t": a["t"][r], "x": a["x"][r], "y": a["y"][r], "sensors": a["sensors"][r],
            })
        return TrajectoryBatches(items)

    def train_dataloader(self) -> DataLoader[tuple[torch.Tensor, ...]]:
        x, y = self.train_arrays()
        generator = torch.Generator().manual_seed(self.seed)
        return DataLoader(
            TensorDataset(x, y), batch_size=self.batch_size, shuffle=True, generator=generator,
            num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
        )

    def _eval_loader(self, name: str) -> DataLoader[dict[str, Any]]:
        # batch_size=None: each item is one whole trajectory, not collated with others.
        return DataLoader(self.trajectories(name), batch_size=None, shuffle=False)

    def val_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self._eval_loader("val")

    def test_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self._eval_loader("test")

    def predict_dataloader(self) -> DataLoader[dict[str, Any]]:
        return self._eval_loader(self.predict_split)

    def _check_setup(self) -> None:
        if not self._arrays:
            raise RuntimeError("PayloadDataModule: call setup() first (Lightning does, before use)")
