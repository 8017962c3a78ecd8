"""``identify-online --per-sample`` (issue 20): each sample through the whole online step,
as a controller runs it, through the real entry point."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from torch_payload.cli import main
from torch_payload.sim import GenerationConfig, generate_dataset


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 3 s excitation with the gripper alone and one with a 1 kg cube."""
    root = tmp_path_factory.mktemp("online_flags")
    out = []
    for name, payload in (("gripper", "none"), ("payload", "box:mass=1.0,size=0.1x0.1x0.1")):
        path = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=4,
                                          payload=payload, excitation_duration=3.0),
                         path, progress=False)
        out.append(path)
    return out[0], out[1]


def _json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict[str, object]:
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    result: dict[str, object] = json.loads(captured.out)
    return result


def test_per_sample_times_the_step_and_gives_the_same_estimate(
        recordings: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    gripper, payload = recordings
    argv = ["identify-online", "--data", str(payload), "--calibration", str(gripper),
            "--json", "--no-detect"]
    vectorised = _json(argv, capsys)
    per_sample = _json([*argv, "--per-sample"], capsys)
    assert vectorised["timed"] == "update" and per_sample["timed"] == "step"
    assert per_sample["n_updates"] == vectorised["n_updates"]
    # the same arithmetic in another order (one sample at a time): equal to rounding,
    # which the recursive update carries over ~400 samples; 1e-6 relative is far above
    # that and far below any modelling difference (the cube is 1 kg)
    np.testing.assert_allclose(per_sample["final_phi"], vectorised["final_phi"],
                               rtol=1e-6, atol=1e-9)
    assert abs(float(per_sample["final_mass_kg"]) - 1.0) < 0.05  # type: ignore[arg-type]
