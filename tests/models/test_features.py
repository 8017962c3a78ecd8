"""Feature sets (presets, lists, groups, refusals) and the Standardizer."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
import torch

from torch_payload.datasets import (
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    WRENCH_COLUMNS,
)
from torch_payload.models import (
    PRESETS,
    FeatureSet,
    Standardizer,
    input_std_floor,
    resolve_features,
)

if TYPE_CHECKING:
    import pandas as pd


def test_presets_are_the_study_models() -> None:
    effort, wrench = resolve_features("effort"), resolve_features("wrench")
    assert effort.inputs == (*Q_COLUMNS, *QD_COLUMNS, *QDD_COLUMNS)
    assert effort.targets == tuple(EFFORT_COLUMNS)
    assert wrench.inputs == (*Q_COLUMNS, *QDD_COLUMNS, *EFFORT_COLUMNS)
    assert wrench.targets == tuple(WRENCH_COLUMNS)
    assert (effort.input_dim, effort.num_tasks, wrench.input_dim, wrench.num_tasks) == (
        18,
        6,
        18,
        6,
    )


def test_lists_with_groups_and_round_trip() -> None:
    fs = resolve_features({"inputs": ["q", "qd", "qdd", "effort"], "targets": ["wrench"]})
    assert fs.name == "custom" and fs.input_dim == 24 and fs.targets == tuple(WRENCH_COLUMNS)
    assert resolve_features(fs.to_dict()) == fs
    # A mapping that spells out a preset is recognised as that preset.
    assert (
        resolve_features({"inputs": ["q", "qdd", "effort"], "targets": ["wrench"]}).name == "wrench"
    )
    single = resolve_features({"inputs": ["q_1", "qd_1"], "targets": ["fz"]})
    assert single.inputs == ("q_1", "qd_1") and single.targets == ("fz",)
    assert resolve_features(PRESETS["effort"]) is PRESETS["effort"]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("torque", "unknown preset 'torque'"),
        ({"inputs": ["q"]}, "lacks ['targets']"),
        ({"inputs": ["q", "x_9"], "targets": ["wrench"]}, "unknown column(s) ['x_9']"),
        ({"inputs": ["q", "q_1"], "targets": ["wrench"]}, "['q_1'] listed more than once"),
        ({"inputs": ["q", "effort"], "targets": ["effort"]}, "both inputs and targets"),
        ({"inputs": "q", "targets": ["wrench"]}, "expected a list"),
        ({"inputs": ["q"], "targets": ["wrench"], "scale": 1}, "unknown key(s) ['scale']"),
    ],
)
def test_bad_feature_specs_are_refused(spec: object, message: str) -> None:
    with pytest.raises(
        ValueError,
        match=message.replace("(", r"\(")
        .replace(")", r"\)")
        .replace("[", r"\[")
        .replace("]", r"\]"),
    ):
        resolve_features(spec)  # type: ignore[arg-type]


def test_same_columns_ignores_the_name() -> None:
    a = FeatureSet("a", ("q_1",), ("fz",))
    assert a.same_columns(FeatureSet("b", ("q_1",), ("fz",)))
    assert not a.same_columns(FeatureSet("a", ("q_2",), ("fz",)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_standardizer_fits_and_inverts(dtype: torch.dtype) -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(500, 3, generator=g, dtype=torch.float64) * torch.tensor([2.0, 0.5, 10.0]) + 3.0
    s = Standardizer(3).fit(x)
    z = s.transform(x.to(dtype))
    # Population statistics of the fitted rows: exactly 0 and 1 up to rounding.
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert z.dtype == dtype
    torch.testing.assert_close(
        z.double().mean(0), torch.zeros(3, dtype=torch.float64), atol=tol, rtol=0
    )
    torch.testing.assert_close(
        z.double().std(0, correction=0), torch.ones(3, dtype=torch.float64), atol=tol, rtol=0
    )
    torch.testing.assert_close(s.inverse(z).double(), x, atol=tol * 30, rtol=tol)
    v = torch.full((4, 3), 2.0, dtype=dtype)
    torch.testing.assert_close(s.inverse_variance(v), (2.0 * s.std**2).to(dtype).expand(4, 3))
    assert s.fitted and not Standardizer(3).fitted


def test_standardizer_floors_constant_columns_and_survives_state_dict() -> None:
    # On Cartesian paths q_5 stays at -pi/2 within ~1e-6 rad: the floor (1e-4 rad) is used.
    x = torch.stack([torch.linspace(-1, 1, 100), -1.5708 + 1e-6 * torch.randn(100)], -1).double()
    s = Standardizer(2, min_std=input_std_floor(["q_1", "q_5"])).fit(x)
    assert s.std[1].item() == pytest.approx(1e-4)
    assert s.std[0].item() == pytest.approx(x[:, 0].std(correction=0).item())
    t = Standardizer(2)
    t.load_state_dict(s.state_dict())
    assert t.fitted
    torch.testing.assert_close(t.transform(x), s.transform(x), rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"x: expected shape \(\*batch, 2\), got \(100, 3\)"):
        s.fit(torch.zeros(100, 3))


# ---- input preprocessing: one function for training (a frame) and live (sample by sample)


def _frame(n_traj: int = 3, n: int = 80, seed: int = 0) -> pd.DataFrame:
    """A frame of all sensor columns, noisy qd, trajectories of different lengths."""
    import numpy as np
    import pandas as pd

    from torch_payload.datasets import SENSOR_COLUMNS

    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n_traj):
        m = n + 7 * k
        cols = {c: rng.normal(size=m) for c in SENSOR_COLUMNS}
        t = np.arange(m) / 125.0
        for j, c in enumerate(QD_COLUMNS):  # a smooth motion plus qd noise
            cols[c] = np.sin(2.0 * t + j) + 3e-3 * rng.normal(size=m)
        parts.append(pd.DataFrame({"trajectory_id": k, "t": t, **cols}))
    return pd.concat(parts, ignore_index=True)


@pytest.mark.parametrize("cutoff", [10.0, None])
def test_causal_inputs_sample_by_sample_equal_the_training_frame(cutoff: float | None) -> None:
    """Live (CausalInputs, one sample at a time, restarted per trajectory) builds exactly
    what training builds from the whole frame: the same float64 recursion, so 1e-12."""
    import numpy as np

    from torch_payload.datasets import SENSOR_COLUMNS
    from torch_payload.models.features import InputPreprocessing

    frame = _frame()
    prep = InputPreprocessing("causal", cutoff)
    train = prep.apply(frame, 125.0)
    live = prep.stream(125.0)
    assert live is not None
    rows = []
    tid = frame["trajectory_id"].to_numpy()
    sensors = torch.from_numpy(frame[list(SENSOR_COLUMNS)].to_numpy(copy=True))
    for i in range(len(frame)):
        if i == 0 or tid[i] != tid[i - 1]:
            live.start()
        rows.append(live(sensors[i][None])[0])
    got = torch.stack(rows).numpy()
    np.testing.assert_allclose(got, train[list(SENSOR_COLUMNS)].to_numpy(), rtol=0, atol=1e-12)
    # only qdd changed; the first sample of each trajectory has no past: zero
    others = [c for c in SENSOR_COLUMNS if c not in QDD_COLUMNS]
    assert train[others].equals(frame[others])
    firsts = np.r_[True, tid[1:] != tid[:-1]]
    assert (train.loc[firsts, list(QDD_COLUMNS)].to_numpy() == 0).all()


def test_causal_inputs_do_not_read_the_future_and_recorded_ones_do() -> None:
    """Changing qd at sample k leaves the causal qdd before k untouched; the recorded
    (logger's central difference) qdd at k - 1 already reads qd[k]."""
    import numpy as np

    from torch_payload.models.features import InputPreprocessing
    from torch_payload.sim.noise import differentiate_velocity

    frame = _frame(n_traj=1)
    k = 40
    later = frame.copy()
    later.loc[k:, list(QD_COLUMNS)] += 0.5
    prep = InputPreprocessing("causal", 10.0)
    a, b = (prep.apply(f, 125.0)[list(QDD_COLUMNS)].to_numpy() for f in (frame, later))
    np.testing.assert_array_equal(a[:k], b[:k])
    # the step is seen from k on (the low-pass's first response, b0 x 62.5 rad/s^2)
    assert (np.abs(a[k] - b[k]) > 0.01).all()
    qd_a, qd_b = (f[list(QD_COLUMNS)].to_numpy() for f in (frame, later))
    rec_a, rec_b = differentiate_velocity(qd_a, 125.0), differentiate_velocity(qd_b, 125.0)
    assert np.abs(rec_a[k - 1] - rec_b[k - 1]).min() > 1.0


def test_input_preprocessing_refuses_and_round_trips() -> None:
    from torch_payload.models.features import InputPreprocessing

    with pytest.raises(ValueError, match="input_preprocessing: expected one of recorded"):
        InputPreprocessing("smooth")
    with pytest.raises(ValueError, match="input_cutoff_hz: expected a positive"):
        InputPreprocessing("causal", 0.0)
    prep = InputPreprocessing("causal", 8.0, 2)
    assert InputPreprocessing.from_dict(prep.to_dict()) == prep
    assert InputPreprocessing.from_dict(None).kind == "recorded"
    frame = _frame(n_traj=1)
    assert InputPreprocessing().apply(frame, 125.0) is frame
    assert InputPreprocessing().stream(125.0) is None
