"""The verdict of an effort-route identification (issues 14 and 15): the residual per joint
beside what the noise would leave -- the effort noise through the low-pass plus the joint
signals' noise through the dynamics and the fitted friction -- with the noise taken from the
recording's noise model, or estimated from the recording itself when it has none (an
imported log).

Simulated recordings of the nominal UR5 under ``realistic`` noise (efforts 0.3 N m on J1-3,
0.06 N m on J4-6).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_payload.cli import main
from torch_payload.datasets import Dataset, read_dataset
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.identify import (
    MISFIT_RATIO,
    effort_noise_from_data,
    identify_payload,
)

EFFORT_STD = (0.3, 0.3, 0.3, 0.06, 0.06, 0.06)


@pytest.fixture(scope="module")
def paths(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("effort_verdict")
    out = {}
    for name, spec in {"calibration": "none",
                       "box": "box:mass=1.2,size=0.1x0.1x0.1"}.items():
        path = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=23,
                                          payload=spec, noise="realistic",
                                          excitation_duration=10.0), path, progress=False)
        out[name] = path
    return out


def _imported(ds: Dataset) -> Dataset:
    """The recording as an import gives it: no noise model in its metadata."""
    extra = {k: v for k, v in ds.metadata.extra.items() if k != "noise"}
    return Dataset(ds.frame, dataclasses.replace(ds.metadata, extra=extra))


def test_noise_estimate_sees_through_a_smooth_signal() -> None:
    rate, n = 100.0, 5000
    t = np.arange(n) / rate
    rng = np.random.default_rng(0)
    smooth = 50.0 * np.sin(2 * np.pi * 1.0 * t)[:, None] * np.ones(6)
    std = np.array([0.5, 0.3, 0.1, 0.05, 0.02, 0.01])
    x = torch.from_numpy(smooth + rng.normal(size=(n, 6)) * std)
    est = effort_noise_from_data(x, [n // 2, n - n // 2]).numpy()
    np.testing.assert_allclose(est, std, rtol=0.05)
    # the signal alone leaves almost nothing: the estimate is of the noise, not the motion
    assert float(effort_noise_from_data(torch.from_numpy(smooth), [n]).max()) < 0.01


def test_clean_recording_is_explained(paths: dict[str, Path]) -> None:
    ident = identify_payload(paths["box"], calibration=paths["calibration"], source="effort")
    fq = ident.fit_quality
    assert fq is not None and fq.route == "effort"
    assert fq.axes == ("J1", "J2", "J3", "J4", "J5", "J6")
    assert not fq.fired, fq.ratio
    assert max(fq.ratio) < MISFIT_RATIO
    # the noise it expects is above the effort noise itself (the joints' noise adds to it)
    assert all(e > 0.3 * s for e, s in zip(fq.expected, EFFORT_STD, strict=True))
    d = ident.to_dict()["fit_quality"]
    assert d["route"] == "effort" and d["axes"][0] == "J1" and not d["verdict_fired"]
    assert "explains" in d["verdict"]


def test_an_effort_artefact_fires_the_verdict_on_its_joint(paths: dict[str, Path]) -> None:
    ds = read_dataset(paths["box"])
    fr = ds.frame.copy()
    fr["effort_2"] += 4.0 * np.sin(2 * np.pi * 0.3 * fr["t"].to_numpy())
    ident = identify_payload(Dataset(fr, ds.metadata), calibration=paths["calibration"],
                             source="effort")
    fq = ident.fit_quality
    assert fq is not None and fq.fired
    assert int(np.argmax(fq.ratio)) == 1  # J2
    assert "J2" in fq.verdict() and "does not explain" in fq.verdict()
    clean = identify_payload(paths["box"], calibration=paths["calibration"], source="effort")
    # the std comes from the residuals: it grows with the artefact
    assert float(ident.result.std[0]) > float(clean.result.std[0])


def test_an_imported_recording_gets_its_noise_from_itself(paths: dict[str, Path]) -> None:
    ident = identify_payload(_imported(read_dataset(paths["box"])),
                             calibration=_imported(read_dataset(paths["calibration"])),
                             source="effort")
    fq = ident.fit_quality
    assert fq is not None and "estimated from the recording itself" in fq.noise_source
    np.testing.assert_allclose(fq.sensor_std, EFFORT_STD, rtol=0.15)
    assert not fq.fired, fq.ratio


def test_cli_prints_the_effort_verdict(paths: dict[str, Path],
                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "--source", "effort", "--data", str(paths["box"]),
                 "--calibration", str(paths["calibration"])]) == 0
    out = capsys.readouterr().out
    assert "verdict:" in out and "J1" in out
    assert main(["identify", "--source", "effort", "--data", str(paths["box"]),
                 "--calibration", str(paths["calibration"]), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["fit_quality"]["route"] == "effort"
    assert all(math.isfinite(r) for r in d["fit_quality"]["ratio"])
