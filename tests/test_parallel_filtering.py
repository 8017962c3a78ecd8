"""Parallel filtering of a learned model's data (``InputPreprocessing("parallel")``): every
signal column, inputs and targets, through one causal low-pass, built the same in training
(a whole frame, the data module) and live (one sample at a time); causal; the noise it
leaves; and a tiny effort GP trained on it predicts the filtered effort better than one
trained on the recorded columns."""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import lightning.pytorch as pl
import numpy as np
import pandas as pd
import pytest
import torch

from torch_payload.datasets import (
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
    read_dataset,
)
from torch_payload.lightning import EffortGP, PayloadDataModule
from torch_payload.models.features import InputPreprocessing
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.live import _effort_per_joint

RATE = 125.0


def _frame(n: int = 90, n_traj: int = 3, seed: int = 0) -> pd.DataFrame:
    """Random signals in every sensor column, a smooth qd with noise, trajectories of
    different lengths."""
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n_traj):
        m = n + 11 * k
        t = np.arange(m) / RATE
        cols = {c: rng.normal(size=m) + 2.0 for c in SENSOR_COLUMNS}
        for j, c in enumerate(QD_COLUMNS):
            cols[c] = np.sin(2.0 * t + j) + 3e-3 * rng.normal(size=m)
        parts.append(pd.DataFrame({"trajectory_id": k, "t": t, **cols}))
    return pd.concat(parts, ignore_index=True)


def _streamed(prep: InputPreprocessing, frame: pd.DataFrame) -> np.ndarray:
    """The frame's sensor rows as live builds them, one sample a call."""
    live = prep.stream(RATE)
    assert live is not None
    tid = frame["trajectory_id"].to_numpy()
    sensors = torch.from_numpy(frame[list(SENSOR_COLUMNS)].to_numpy(copy=True))
    rows = []
    for i in range(len(frame)):
        if i == 0 or tid[i] != tid[i - 1]:
            live.start()
        rows.append(live(sensors[i][None])[0])
    return torch.stack(rows).numpy()


def _assert_differences(frame: pd.DataFrame, of: Sequence[str], cols: Sequence[str]) -> None:
    """In each trajectory ``cols`` is the backward difference of ``of`` (1e-9), 0 at its first
    sample."""
    tid = frame["trajectory_id"].to_numpy()
    for k in np.unique(tid):
        rows = tid == k
        x, d = frame.loc[rows, list(of)].to_numpy(), frame.loc[rows, list(cols)].to_numpy()
        np.testing.assert_allclose(d[1:], np.diff(x, axis=0) * RATE, rtol=0, atol=1e-9)
        assert (d[0] == 0).all()


def test_training_frame_and_live_stream_build_the_same_values() -> None:
    """Every column (inputs and targets) of the whole-frame build equals the per-sample
    build, restarted per trajectory. Both run the same float64 second-order sections in the
    same order (scipy's sosfilt and StreamingLowpass's transposed direct form II): equal to
    rounding, so 1e-12 on values of order 1-10."""
    frame = _frame()
    prep = InputPreprocessing("parallel", 10.0)
    train = prep.apply(frame, RATE)
    got = _streamed(prep, frame)
    np.testing.assert_allclose(got, train[list(SENSOR_COLUMNS)].to_numpy(), rtol=0, atol=1e-12)
    # every signal is filtered (not only qdd), t and the ids are not
    for c in (*EFFORT_COLUMNS, *WRENCH_COLUMNS, "q_1", "qd_1"):
        assert not np.allclose(train[c], frame[c]), c
    assert train["t"].equals(frame["t"]) and train["trajectory_id"].equals(frame["trajectory_id"])
    # qdd is the low-passed backward difference of qd, which is the backward difference of
    # the low-passed qd (the filter is linear and time-invariant: exact to rounding)
    tid = frame["trajectory_id"].to_numpy()
    _assert_differences(train, QD_COLUMNS, QDD_COLUMNS)
    # the filter starts at rest on each trajectory's first sample: no start transient
    firsts = np.r_[True, tid[1:] != tid[:-1]]
    others = [c for c in SENSOR_COLUMNS if c not in QDD_COLUMNS]
    np.testing.assert_allclose(train.loc[firsts, others].to_numpy(),
                               frame.loc[firsts, others].to_numpy(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("k", [1, 37, 95])
def test_a_change_at_sample_k_changes_nothing_before_k(k: int) -> None:
    """Causal: a step added to every column from sample k on leaves samples 0..k-1 of the
    whole-frame build and of the stream bit-identical, and is seen from k on."""
    frame = _frame(n_traj=1, n=120)
    later = frame.copy()
    later.loc[k:, list(SENSOR_COLUMNS)] += 0.5
    prep = InputPreprocessing("parallel", 10.0)
    a, b = (prep.apply(f, RATE)[list(SENSOR_COLUMNS)].to_numpy() for f in (frame, later))
    np.testing.assert_array_equal(a[:k], b[:k])
    assert (np.abs(a[k:] - b[k:]).max(axis=0) > 1e-3).all()
    sa, sb = _streamed(prep, frame), _streamed(prep, later)
    np.testing.assert_array_equal(sa[:k], sb[:k])
    assert (np.abs(sa[k] - sb[k]) > 0).all()


def test_refusals_and_the_round_trip() -> None:
    with pytest.raises(ValueError, match=r"input_cutoff_hz: .* with input_preprocessing "
                                         r"'parallel'"):
        InputPreprocessing("parallel", None)
    prep = InputPreprocessing("parallel", 8.0, 2)
    assert InputPreprocessing.from_dict(prep.to_dict()) == prep and prep.filters_targets
    assert not InputPreprocessing("causal").filters_targets
    assert InputPreprocessing("causal").noise_gain(RATE) == 1.0
    with pytest.raises(ValueError, match="need qd and qdd"):
        prep.stream(RATE, ["q_1", "effort_1"])


@pytest.mark.parametrize("kind", ["parallel", "causal"])
def test_qd_from_q_streams_as_it_trains_and_ignores_the_recorded_qd(kind: str) -> None:
    """``velocity="from_q"``: the whole-frame build equals the per-sample one (1e-12); qd is
    the backward difference of q (unfiltered under "causal"; under "parallel" that of the
    filtered q, the filter being linear: 1e-9), qdd the difference of that qd, and the
    recorded qd columns are not read at all."""
    frame = _frame()
    for j, c in enumerate(Q_COLUMNS):  # a smooth q (its difference is of order 1 rad/s)
        frame[c] = np.cos(2.0 * frame["t"] + j) + 1e-5 * np.round(frame[c] * 10)
    prep = InputPreprocessing(kind, 10.0, velocity="from_q")
    train = prep.apply(frame, RATE)
    np.testing.assert_allclose(_streamed(prep, frame), train[list(SENSOR_COLUMNS)].to_numpy(),
                               rtol=0, atol=1e-12)
    other = frame.copy()
    other[list(QD_COLUMNS)] = 7.0
    assert prep.apply(other, RATE).equals(train)
    _assert_differences(train, Q_COLUMNS, QD_COLUMNS)
    if kind == "parallel":
        _assert_differences(train, QD_COLUMNS, QDD_COLUMNS)
    assert "qd from the backward difference of q" in prep.describe()


def test_velocity_refusals_and_round_trip() -> None:
    with pytest.raises(ValueError, match="input_velocity: 'from_q' rebuilds qd"):
        InputPreprocessing("recorded", velocity="from_q")
    with pytest.raises(ValueError, match="input_velocity: expected one of recorded, from_q"):
        InputPreprocessing("parallel", velocity="encoder")
    prep = InputPreprocessing("parallel", 8.0, 2, velocity="from_q")
    assert InputPreprocessing.from_dict(prep.to_dict()) == prep
    # a checkpoint from before the field: the recorded qd
    assert InputPreprocessing.from_dict({"kind": "parallel", "cutoff_hz": 8.0}).velocity == \
        "recorded"
    with pytest.raises(ValueError, match="qd from q needs q"):
        prep.stream(RATE, [*QD_COLUMNS, *QDD_COLUMNS])


def test_noise_gain_is_the_std_of_filtered_white_noise() -> None:
    """noise_gain against a Monte Carlo: 400,000 samples of white noise through the causal
    filter. The filtered noise is correlated over ~1/(gain^2) = 6 samples, so the std's
    relative standard error is about sqrt(6 / (2 * 400,000)) = 0.3 %: 2 % tolerance."""
    prep = InputPreprocessing("parallel", 10.0)
    x = np.random.default_rng(1).normal(size=(400_000, 1))
    y = prep.lowpass(x, RATE, np.zeros(len(x)))
    gain = prep.noise_gain(RATE)
    assert 0.35 < gain < 0.45  # 0.40 for order 4 at 10 Hz, 125 Hz
    assert abs(y[1000:].std() / gain - 1) < 0.02


def test_per_joint_record_a_perfect_model_meets_the_ceiling() -> None:
    """_effort_per_joint: a prediction equal to the noise-free filtered effort scores an
    RMSE of the filtered noise (ratio ~1 to it, ~0.40 to the raw noise) and an R^2 at the
    printed ceiling. 50,000 samples: the ratio's standard error ~0.6 %: 3 % tolerance; R^2
    and its ceiling agree to 0.3 % of the noise's share."""
    rng = np.random.default_rng(2)
    n = 50_000
    t = np.arange(n) / RATE
    tau = np.stack([np.sin(0.7 * t + j) * (3.0 if j < 3 else 0.5) for j in range(6)], 1)
    sd = np.array([0.3, 0.3, 0.3, 0.06, 0.06, 0.06])
    prep = InputPreprocessing("parallel", 10.0)
    tid = np.zeros(n)
    measured = prep.lowpass(tau + rng.normal(size=tau.shape) * sd, RATE, tid)
    perfect = prep.lowpass(tau, RATE, tid)
    ds = SimpleNamespace(metadata=SimpleNamespace(extra={"noise": {"effort_std": sd.tolist()}}))
    rec = _effort_per_joint(torch.from_numpy(perfect), torch.from_numpy(measured), ds,  # type: ignore[arg-type]
                            noise_gain=prep.noise_gain(RATE), raw=torch.from_numpy(tau))
    for j, e in enumerate(rec):
        assert e["noise_std_Nm"] == sd[j]
        assert abs(e["rmse_over_filtered_noise"] - 1) < 0.03, e  # type: ignore[operator]
        assert abs(e["rmse_over_noise"] - prep.noise_gain(RATE)) < 0.03, e  # type: ignore[operator]
        share = 1 - e["r2_ceiling"]  # type: ignore[operator]
        assert abs(e["r2"] - e["r2_ceiling"]) < 0.03 * share, e  # type: ignore[operator]
        assert e["rmse_against_raw_Nm"] is not None


# ---------------------------------------------------------------------- simulated data


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Six realistic-noise Cartesian training trajectories, two new ones (another seed)
    and their noise-free twin (same motion: the noise is added after the simulation)."""
    d = tmp_path_factory.mktemp("parallel")
    paths = {"train": d / "train.parquet", "test": d / "test.parquet",
             "twin": d / "twin.parquet"}
    generate_dataset(GenerationConfig(trajectories=6, chain_length=6, seed=0,
                                      noise="realistic"), paths["train"], progress=False)
    for name, noise in (("test", "realistic"), ("twin", "none")):
        generate_dataset(GenerationConfig(trajectories=2, chain_length=2, seed=5, noise=noise),
                         paths[name], progress=False)
    return paths


@pytest.mark.parametrize("features", ["effort", "wrench_qd"])
def test_data_module_rows_equal_the_live_stream(recordings: dict[str, Path],
                                                features: str) -> None:
    """Every row of every trajectory the data module serves (inputs ``x``, targets ``y``,
    ``sensors``) is what the live stream builds at that sample, on a simulated
    realistic-noise recording: the effort model's and the wrench model's (targets: the
    filtered wrench). 1e-12 as above."""
    dm = PayloadDataModule(str(recordings["train"]), features=features, val_fraction=0.2,
                           test_fraction=0.0, input_preprocessing="parallel",
                           generate_missing=False)
    dm.setup()
    assert dm.summary["input_preprocessing"]["kind"] == "parallel"
    ds = read_dataset(recordings["train"])
    got = _streamed(InputPreprocessing("parallel"), ds.frame)
    tid = ds.frame["trajectory_id"].to_numpy()
    fs = dm.feature_set
    assert fs is not None
    xi = [SENSOR_COLUMNS.index(c) for c in fs.inputs]
    yi = [SENSOR_COLUMNS.index(c) for c in fs.targets]
    for item in dm.trajectories("all").items:
        rows = np.flatnonzero(tid == int(item["trajectory_id"]))
        np.testing.assert_allclose(item["x"].numpy(), got[rows][:, xi], rtol=0, atol=1e-12)
        np.testing.assert_allclose(item["y"].numpy(), got[rows][:, yi], rtol=0, atol=1e-12)
        np.testing.assert_allclose(item["sensors"].numpy(), got[rows], rtol=0, atol=1e-12)
    # the targets are the filtered measurement, not the recorded one
    raw = ds.frame[list(fs.targets)].to_numpy()
    assert np.abs(dm.train_arrays()[1].numpy().std(0)
                  - raw[dm.split_rows("train")].std(0)).max() > 0


def test_qd_from_q_is_nearer_the_noise_free_twin(recordings: dict[str, Path]) -> None:
    """On the simulator's realistic noise (an 18-bit encoder's q, a 3e-3 rad/s white qd)
    the parallel-filtered qd from q carries less noise than the recorded one: against the
    noise-free twin built the same way (so that the difference's half-sample lag, which
    training and live share, is not counted), measured here 0.09x for qd and 0.14x for
    qdd (0.6x and 0.5x allowed: the claim is "less", the margin is wide); served so by the
    data module (its summary says so)."""
    noisy, twin = (read_dataset(recordings[k]) for k in ("test", "twin"))
    rate = noisy.metadata.sample_rate_hz
    err = {}
    for velocity in ("recorded", "from_q"):
        prep = InputPreprocessing("parallel", velocity=velocity)
        got, exact = (prep.apply(d.frame, rate) for d in (noisy, twin))
        err[velocity] = [float(np.sqrt(((got[c] - exact[c]) ** 2).to_numpy().mean(0)).max())
                         for c in (list(QD_COLUMNS), list(QDD_COLUMNS))]
    assert err["from_q"][0] < 0.6 * err["recorded"][0], err
    assert err["from_q"][1] < 0.5 * err["recorded"][1], err
    dm = PayloadDataModule(str(recordings["test"]), features="effort", val_fraction=0.5,
                           test_fraction=0.0, input_preprocessing="parallel",
                           input_velocity="from_q", generate_missing=False)
    dm.setup()
    assert dm.summary["input_preprocessing"]["velocity"] == "from_q"
    want = InputPreprocessing("parallel", velocity="from_q").apply(noisy.frame, rate)
    rows = dm.split_rows("train")
    np.testing.assert_allclose(dm.train_arrays()[0].numpy(),
                               want[list(dm.feature_set.inputs)].to_numpy()[rows],
                               rtol=0, atol=1e-12)


def _fit(path: Path, kind: str) -> EffortGP:
    for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
        logging.getLogger(name).setLevel(logging.ERROR)
    dm = PayloadDataModule(str(path), features="effort", batch_size=256, val_fraction=0.2,
                           test_fraction=0.0, subsample=800, input_preprocessing=kind,
                           generate_missing=False)
    pl.seed_everything(0, verbose=False)
    model = EffortGP(num_inducing=32, prior="rigid_body", lr=0.05, plot_trajectory=None)
    trainer = pl.Trainer(max_epochs=10, accelerator="cpu", devices=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, num_sanity_val_steps=0,
                         limit_val_batches=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trainer.fit(model, datamodule=dm)
    return model.eval()


def test_a_tiny_parallel_model_predicts_the_filtered_effort_better(
        recordings: dict[str, Path]) -> None:
    """Two tiny effort GPs (URDF prior, 800 noisy rows, 32 inducing points, 10 epochs), one
    on the recorded columns, one with parallel filtering, each fed its own inputs on two new
    trajectories: against the filtered effort of the noise-free twin (the filtered
    effort without its noise) the parallel one's RMSE is lower on every joint. Measured
    here: 17-55 % lower; asserted: lower by at least 10 % (the recorded model's prediction
    carries M(q) times the differentiated qd noise, and its target the current noise).
    Not asserted: that it beats the recorded model's prediction low-passed afterwards; on
    models this small, whose error is mostly the prior's (no friction), that takes most of
    the gain (benchmarks/live.py measures it on the real size)."""
    test, twin = read_dataset(recordings["test"]), read_dataset(recordings["twin"])
    rate = test.metadata.sample_rate_hz
    tid = test.frame["trajectory_id"].to_numpy()
    parallel = InputPreprocessing("parallel")
    truth = parallel.lowpass(twin.frame[list(EFFORT_COLUMNS)].to_numpy(), rate, tid)
    rmse = {}
    for kind in ("recorded", "parallel"):
        model = _fit(recordings["train"], kind)
        built = InputPreprocessing(kind).apply(test.frame, rate)
        x = torch.from_numpy(built[list(model.feature_set.inputs)].to_numpy(copy=True))
        with torch.no_grad():
            pred = model.gp.fast(variance=False).predict_mean(x).numpy()
        rmse[kind] = np.sqrt(((pred - truth) ** 2).mean(0))
    assert (rmse["parallel"] < 0.9 * rmse["recorded"]).all(), rmse
