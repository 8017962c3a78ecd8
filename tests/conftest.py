"""Fixtures shared by every test folder."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import pytest

from torch_payload.datasets import WRENCH_COLUMNS, read_dataset, write_dataset
from torch_payload.sim import GenerationConfig, generate_dataset


def _effort_only(source: Path | GenerationConfig, dst: Path) -> Path:
    """``source`` (a recording, or a simulation to run first) written to ``dst`` as a
    joint-currents-only import writes it: wrench zeros, the metadata saying there was none
    (``import --no-wrench``)."""
    raw = None
    if isinstance(source, GenerationConfig):
        raw = dst.with_suffix(".raw.parquet")
        generate_dataset(source, raw, progress=False)
        source = raw
    ds = read_dataset(source)
    frame = ds.frame.copy()
    frame[list(WRENCH_COLUMNS)] = 0.0
    meta = dataclasses.replace(ds.metadata, extra={**ds.metadata.extra,
                                                   "wrench_source": "none (--no-wrench)"})
    write_dataset(frame, meta, dst)
    if raw is not None:
        raw.unlink()
    return dst


@pytest.fixture(scope="session")
def effort_only() -> Callable[[Path | GenerationConfig, Path], Path]:
    """A function: ``effort_only(recording_or_config, dst) -> dst``, the recording as a
    joint-currents-only import writes it."""
    return _effort_only
