"""PayloadDataModule: splits by trajectory, the labelled shuffled-row split, training-only
standardisation, whole trajectories in time order, generation of a missing file."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from torch_payload.datasets import read_dataset
from torch_payload.lightning import PROTOCOL_LABELS, EffortGP, PayloadDataModule


def _dm(paths: object, **kwargs: object) -> PayloadDataModule:
    dm = PayloadDataModule(paths, features="effort", **kwargs)  # type: ignore[arg-type]
    dm.setup("fit")
    return dm


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("fold", [None, 0, 1, 2])
def test_no_trajectory_in_two_splits(
    tiny_path: Path, live_path: Path, seed: int, fold: int | None
) -> None:
    folds = {} if fold is None else {"fold": fold, "n_folds": 3}
    # Two files: ids repeat across files and are told apart by file.
    dm = _dm(
        [str(tiny_path), str(live_path)], seed=seed, val_fraction=0.2, test_fraction=0.2, **folds
    )
    sets = {name: dm.split_trajectories(name) for name in ("train", "val", "test")}
    assert all(sets.values())
    assert not (
        sets["train"] & sets["val"] or sets["train"] & sets["test"] or sets["val"] & sets["test"]
    )
    assert len(set().union(*sets.values())) == 9  # 6 + 3 trajectories, all used
    rows = np.concatenate([dm.split_rows(name) for name in sets])
    assert (
        len(rows)
        == len(np.unique(rows))
        == dm.summary["train_rows"] + dm.summary["val_rows"] + dm.summary["test_rows"]
    )  # no row twice
    assert dm.protocol == PROTOCOL_LABELS["trajectory"] and dm.stage_prefix("val") == "val"


def test_k_folds_partition_the_non_test_trajectories(tiny_path: Path) -> None:
    vals, tests = [], []
    for fold in range(3):
        dm = _dm(str(tiny_path), fold=fold, n_folds=3, test_fraction=0.2)
        vals.append(dm.split_trajectories("val"))
        tests.append(dm.split_trajectories("test"))
    assert tests[0] == tests[1] == tests[2]  # the test set does not depend on the fold
    assert all(not (a & b) for i, a in enumerate(vals) for b in vals[i + 1 :])
    assert set().union(*vals) | tests[0] == {(0, i) for i in range(6)}


def test_shuffled_rows_is_the_labelled_study_protocol(tiny_path: Path) -> None:
    dm = _dm(str(tiny_path), split="shuffled_rows", val_fraction=0.1, test_fraction=0.2)
    assert "study's protocol" in dm.protocol and dm.summary["protocol"] == "shuffled_rows"
    assert dm.stage_prefix("val") == "val_shuffled_rows"
    assert dm.stage_prefix("test") == "test_shuffled_rows"
    # That is what the label warns about: the same trajectories in train and test.
    assert dm.split_trajectories("train") & dm.split_trajectories("test")
    n = len(dm._arrays["key"])
    assert len(dm.split_rows("test")) == round(0.2 * n)
    assert not set(dm.split_rows("train")) & set(dm.split_rows("test"))


def test_standardizers_are_fitted_on_training_rows_only(
    tiny_path: Path, make_trainer: Callable[..., pl.Trainer]
) -> None:
    dm = PayloadDataModule(
        str(tiny_path), subsample=500, batch_size=250, val_fraction=0.2, test_fraction=0.2
    )
    model = EffortGP(num_inducing=8)
    make_trainer(max_steps=1, limit_val_batches=0).fit(model, datamodule=dm)
    x_train, y_train = dm.train_arrays()
    assert len(x_train) == 500 and int(model.num_data) == 500 == dm.num_train
    torch.testing.assert_close(model.gp.x_scaler.mean, x_train.mean(0), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(model.gp.y_scaler.mean, y_train.mean(0), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(
        model.gp.y_scaler.std, y_train.std(0, correction=0), rtol=1e-12, atol=0
    )
    # ... and not on all rows, which differ (held-out trajectories move the mean).
    frame = read_dataset(tiny_path).frame
    all_mean = torch.as_tensor(frame[list(model.feature_set.targets)].to_numpy().mean(0))
    assert not torch.allclose(model.gp.y_scaler.mean, all_mean, rtol=1e-3, atol=0)


def test_eval_batches_are_whole_trajectories_in_time_order(tiny_path: Path) -> None:
    dm = _dm(str(tiny_path), val_fraction=0.2, test_fraction=0.2)
    frame = read_dataset(tiny_path).frame
    counts = frame.groupby("trajectory_id").size()
    seen = []
    for loader in (dm.val_dataloader(), dm.test_dataloader()):
        for batch in loader:
            tid = int(batch["trajectory_id"])
            seen.append(tid)
            t = batch["t"]
            assert bool((t[1:] >= t[:-1]).all())
            assert len(t) == counts[tid] == batch["x"].shape[0] == batch["sensors"].shape[0]
            assert batch["x"].shape[1] == 18 and batch["y"].shape[1] == 6
    assert sorted(seen) == sorted(
        int(k[1]) for k in dm.split_trajectories("val") | dm.split_trajectories("test")
    )
    x, y = next(iter(dm.train_dataloader()))
    assert x.shape == (min(1024, dm.num_train), 18) and y.shape == (x.shape[0], 6)


def test_prepare_data_simulates_a_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "fresh.parquet"
    dm = PayloadDataModule(
        str(path),
        features="wrench",
        generate={"trajectories": 2, "chain_length": 2},
        val_fraction=0.0,
        test_fraction=0.5,
    )
    dm.prepare_data()
    assert path.exists() and read_dataset(path).metadata.kind == "cartesian"
    dm.setup("fit")
    assert dm.summary["train_trajectories"] == 1 and dm.summary["test_trajectories"] == 1
    off = PayloadDataModule(str(tmp_path / "none.parquet"), generate_missing=False)
    with pytest.raises(FileNotFoundError, match="does not exist and generate_missing is false"):
        off.prepare_data()
    with pytest.raises(ValueError, match=r"unknown GenerationConfig field\(s\) \['speed'\]"):
        PayloadDataModule(str(tmp_path / "x.parquet"), generate={"speed": 2}).prepare_data()


def test_refusals(tiny_path: Path, make_trainer: Callable[..., pl.Trainer]) -> None:
    with pytest.raises(ValueError, match="val_fraction \\+ test_fraction: expected < 1"):
        PayloadDataModule(str(tiny_path), val_fraction=0.5, test_fraction=0.5)
    with pytest.raises(ValueError, match="fold, n_folds: give both or neither"):
        PayloadDataModule(str(tiny_path), fold=1)
    with pytest.raises(ValueError, match="unknown preset 'torque'"):
        PayloadDataModule(str(tiny_path), features="torque")
    with pytest.raises(ValueError, match="subsample: 10000000 rows asked for"):
        PayloadDataModule(str(tiny_path), features="effort", subsample=10**7).setup("fit")
    with pytest.raises(ValueError, match="features: not given, and there is no model"):
        PayloadDataModule(str(tiny_path)).setup("fit")
    # Data served for another feature set than the model's.
    dm = PayloadDataModule(str(tiny_path), features="wrench")
    with pytest.raises(ValueError, match=r"data\.features: the data module serves 'wrench'"):
        make_trainer(max_steps=1).fit(EffortGP(num_inducing=4), datamodule=dm)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_file_split_keeps_each_file_whole(tiny_path: Path, live_path: Path, tmp_path: Path,
                                          seed: int) -> None:
    """split="file": every file's rows are in exactly one split (a run of a real robot is
    one file, cut into several trajectories by its rests)."""
    import shutil

    paths = [str(tiny_path), str(live_path)]
    for i in range(2):  # four files, two of them copies under other names
        paths.append(str(shutil.copy(tiny_path, tmp_path / f"copy{i}.parquet")))
    dm = _dm(paths, split="file", seed=seed, val_fraction=0.25, test_fraction=0.25)
    owner: dict[int, str] = {}
    for name in ("train", "val", "test"):
        for source, _ in dm.split_trajectories(name):
            assert owner.setdefault(source, name) == name, (source, owner[source], name)
    assert sorted(owner) == [0, 1, 2, 3]
    assert sorted(owner.values()) == ["test", "train", "train", "val"]
    assert dm.protocol == PROTOCOL_LABELS["file"] and dm.stage_prefix("test") == "test"


def test_effort_only_files_serve_an_effort_model_and_refuse_a_wrench_one(
        tiny_path: Path, tmp_path: Path, effort_only: Callable[[Path, Path], Path]) -> None:
    from torch_payload.datasets import DatasetError

    path = effort_only(tiny_path, tmp_path / "effort_only.parquet")
    dm = _dm(str(path))
    x, y = dm.train_arrays()
    assert y.shape[1] == 6 and bool(torch.isfinite(x).all()) and float(y.abs().max()) > 0
    for features in ("wrench", {"inputs": ["q", "qd", "qdd", "fz"], "targets": ["effort"]}):
        wrench = PayloadDataModule(str(path), features=features)
        with pytest.raises(DatasetError, match=r"imported without a wrench .* uses \["):
            wrench.setup("fit")


def test_a_wrench_model_on_untared_noisy_data_is_told_to_tare(
        tiny_path: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """F/T data with noise and no tare: one warning naming the file and `torch-payload
    tare` (live re-zeroes by default); none for noise-free or tared data, none for an
    effort model."""
    import dataclasses
    import logging

    from torch_payload.datasets import write_dataset

    ds = read_dataset(tiny_path)
    noisy, tared = tmp_path / "noisy.parquet", tmp_path / "tared.parquet"
    write_dataset(ds.frame, dataclasses.replace(ds.metadata, noise_model="realistic"), noisy)
    write_dataset(ds.frame, dataclasses.replace(
        ds.metadata, noise_model="realistic",
        extra={**ds.metadata.extra, "ft_tare": {"method": "rest", "offsets": []}}), tared)
    cases = ((noisy, "wrench", 1), (tared, "wrench", 0), (tiny_path, "wrench", 0),
             (noisy, "effort", 0))
    for path, features, expected in cases:
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="torch_payload.lightning.datamodule"):
            PayloadDataModule(str(path), features=features).setup("fit")
        lines = [r.getMessage() for r in caplog.records if "re-zeroed" in r.getMessage()]
        assert len(lines) == expected, (path.name, features, lines)
        if expected:
            assert str(path) in lines[0] and "torch-payload tare" in lines[0]


def test_parallel_filtering_filters_inputs_and_targets(tiny_path: Path) -> None:
    """input_preprocessing="parallel": the served x and y are the recording's columns through
    the same causal filter (tests/test_parallel_filtering.py checks them against the live
    stream); it needs a cut-off, refused at construction otherwise."""
    from torch_payload.models.features import InputPreprocessing

    with pytest.raises(ValueError, match="input_cutoff_hz"):
        PayloadDataModule(str(tiny_path), features="effort", input_preprocessing="parallel",
                          input_cutoff_hz=None)
    dm = _dm(str(tiny_path), input_preprocessing="parallel", test_fraction=0.0)
    ds = read_dataset(tiny_path)
    want = InputPreprocessing("parallel").apply(ds.frame, ds.metadata.sample_rate_hz)
    assert dm.feature_set is not None
    item = dm.trajectories("all").items[0]
    rows = np.flatnonzero(ds.frame["trajectory_id"].to_numpy() == int(item["trajectory_id"]))
    for key, cols in (("x", dm.feature_set.inputs), ("y", dm.feature_set.targets)):
        np.testing.assert_array_equal(item[key].numpy(), want[list(cols)].to_numpy()[rows])
        assert not np.array_equal(item[key].numpy(), ds.frame[list(cols)].to_numpy()[rows])
