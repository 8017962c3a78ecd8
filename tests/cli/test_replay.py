"""``torch-payload replay`` through the real entry point: a replay that works, and each
refusal one line on stderr, exit status 2, nothing written."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pandas as pd
import pytest

from torch_payload.cli import main
from torch_payload.datasets import read_dataset, robot_hash, write_dataset
from torch_payload.lightning import EffortGP, PayloadDataModule, WrenchGP
from torch_payload.sim import GenerationConfig, generate_dataset

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny effort and wrench checkpoints (a few steps on 6 Cartesian trajectories), a new
    recording (another seed), the same relabelled as a UR5e's and one whose efforts were
    imported without a source."""
    root = tmp_path_factory.mktemp("cli_replay")
    train = root / "train.parquet"
    generate_dataset(GenerationConfig(trajectories=6, chain_length=6, seed=0), train,
                     progress=False)
    out: dict[str, Path] = {}
    for name, cls in (("effort", EffortGP), ("wrench", WrenchGP)):
        pl.seed_everything(0, verbose=False)
        dm = PayloadDataModule(str(train), subsample=800, batch_size=200, seed=0,
                               val_fraction=0.2, test_fraction=0.2)
        trainer = pl.Trainer(max_steps=8, limit_val_batches=0, accelerator="cpu", devices=1,
                             logger=False, enable_checkpointing=False,
                             enable_progress_bar=False, enable_model_summary=False,
                             default_root_dir=str(root))
        trainer.fit(cls(num_inducing=12, lr=0.05), datamodule=dm)
        out[name] = root / f"{name}.ckpt"
        trainer.save_checkpoint(out[name])
    out["data"] = root / "run.parquet"
    generate_dataset(GenerationConfig(trajectories=2, chain_length=3, seed=7), out["data"],
                     progress=False)
    ds = read_dataset(out["data"])
    out["ur5e"] = root / "ur5e.parquet"
    write_dataset(ds.frame, dataclasses.replace(
        ds.metadata, robot_hash=robot_hash((REPO / "urdf" / "ur5e.urdf").read_text())),
        out["ur5e"])
    out["no_effort"] = root / "no_effort.parquet"
    write_dataset(ds.frame, dataclasses.replace(
        ds.metadata, extra={**ds.metadata.extra, "effort_source": "none (zeros)"}),
        out["no_effort"])
    return out


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["replay", *argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_replay_prints_a_table_and_writes_its_files(files: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code, stdout, err = _run(["--effort", str(files["effort"]), "--data", str(files["data"]),
                              "--out-dir", str(out), "--stream-parquet"], capsys)
    assert code == 0, err
    assert "latency per sample (wall" in stdout and "effort_6" in stdout
    assert "payload" in stdout
    record = json.loads((out / "replay.json").read_text())
    n = len(read_dataset(files["data"]).frame)
    assert record["latency_ms"]["wall"]["n"] == n
    assert len(pd.read_parquet(out / "replay_stream.parquet")) == n
    assert sorted(p.name for p in out.iterdir()) == ["replay.json", "replay_stream.parquet"]


@pytest.mark.parametrize("case, match", [
    ("wrench_ckpt", "--effort"),
    ("other_robot", "robot description"),
    ("no_effort", "effort_1"),
    ("wrench_given", "--wrench"),
    ("trajectory", "--trajectory 99"),
    ("out_is_file", "--out-dir"),
    ("missing_data", "--data"),
    ("bad_rank", "--rank"),
])
def test_refusals_are_one_line_with_status_2(files: dict[str, Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str], case: str,
                                             match: str) -> None:
    out = tmp_path / "out"
    argv: dict[str, Any] = {"--effort": str(files["effort"]), "--data": str(files["data"]),
                            "--out-dir": str(out)}
    extra: list[str] = []
    if case == "wrench_ckpt":
        argv["--effort"] = str(files["wrench"])
    elif case == "other_robot":
        argv["--data"] = str(files["ur5e"])
    elif case == "no_effort":
        argv["--data"] = str(files["no_effort"])
    elif case == "wrench_given":
        extra = ["--wrench", str(files["wrench"])]
    elif case == "trajectory":
        extra = ["--trajectory", "99"]
    elif case == "out_is_file":
        out = tmp_path / "a_file"
        out.write_text("x")
        argv["--out-dir"] = str(out)
    elif case == "missing_data":
        argv["--data"] = str(tmp_path / "nothing.parquet")
    elif case == "bad_rank":
        extra = ["--rank", "0"]
    before = {p: p.stat().st_mtime_ns for p in files.values()}
    code, stdout, err = _run([*(x for kv in argv.items() for x in kv), *extra], capsys)
    assert code == 2, (stdout, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("torch-payload replay: error: "), err
    assert match in lines[0], lines[0]
    assert "Traceback" not in err
    if case != "out_is_file":
        assert not out.exists() or not list(out.iterdir())
    assert {p: p.stat().st_mtime_ns for p in files.values()} == before  # inputs untouched


def test_the_command_lines_default_rank_is_the_exports() -> None:
    """``--rank``'s default is written out in the command line (so that ``--help`` does
    not import torch); it must be the export's."""
    from torch_payload.cli._args import DEFAULT_RANK, variance_rank
    from torch_payload.models.export import DEFAULT_RANK as EXPORT_RANK

    assert DEFAULT_RANK == EXPORT_RANK
    assert variance_rank("full") is None and variance_rank(" 8 ") == 8
