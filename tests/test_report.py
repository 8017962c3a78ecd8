"""The HTML report: written, self-contained (every image a PNG inside the file), names the
payload, and carries the sections a person looks for."""

from __future__ import annotations

import argparse
import base64
import io
import re
from pathlib import Path

import pytest
from matplotlib import image as mpimg

from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.online import run_online
from torch_payload.usecases.report import write_report

PAYLOAD = "cylinder:mass=1.5,radius=0.05,length=0.2,offset=-0.02,0.03,0.05"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("report")
    out = {}
    for name, spec in (("cal", "none"), ("data", PAYLOAD)):
        out[name] = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=61,
                                          payload=spec, noise="realistic",
                                          excitation_duration=6.0), out[name], progress=False)
    return out


def images(text: str) -> list[bytes]:
    tags = re.findall(r"<img\b[^>]*>", text)
    out = []
    for tag in tags:
        m = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', tag)
        assert m is not None, f"an <img> that is not an embedded PNG: {tag[:80]}"
        out.append(base64.b64decode(m.group(1), validate=True))
    assert len(out) == len(tags)
    return out


def test_report_is_written_self_contained_and_names_the_payload(rec: dict[str, Path],
                                                               tmp_path: Path) -> None:
    out = write_report(rec["data"], out=tmp_path / "sub" / "report.html",
                       calibration=rec["cal"])
    assert out == tmp_path / "sub" / "report.html" and out.exists()
    text = out.read_text(encoding="utf-8")
    assert PAYLOAD in text
    for heading in ("What was recorded", "The trajectories", "Measured and predicted",
                    "The identified payload", "The online estimate over time"):
        assert heading in text
    pngs = images(text)
    # TCP path, wrench, efforts, parameters, convergence of the two online runs (F/T,
    # efforts only)
    assert len(pngs) == 6
    assert "online (RLS, efforts only)" in text
    for png in pngs:
        assert png.startswith(PNG_SIGNATURE)
        arr = mpimg.imread(io.BytesIO(png), format="png")  # decodes, or raises
        assert arr.ndim == 3 and arr.shape[0] > 100 and arr.shape[1] > 100
    # nothing fetched from elsewhere: it opens offline
    assert not re.search(r'(src|href)="(https?:)?//', text)
    assert "ground truth" in text and "mass within 2 %" in text


def test_report_with_given_models(rec: dict[str, Path], tmp_path: Path) -> None:
    run = run_online(rec["data"], calibration=rec["cal"], method="rtls")
    out = write_report(rec["data"], {"online RTLS": run}, out=tmp_path / "r.html",
                       title="Online only")
    text = out.read_text(encoding="utf-8")
    assert "<title>Online only</title>" in text and "online RTLS" in text
    assert "No batch identification was given" in text
    for png in images(text):
        assert png.startswith(PNG_SIGNATURE)
    with pytest.raises(ValueError, match="trajectory: 7"):
        write_report(rec["data"], {"x": run}, out=tmp_path / "bad.html", trajectory=7)
    with pytest.raises(ValueError, match="models: expected"):
        write_report(rec["data"], {"x": 3}, out=tmp_path / "bad.html")


def test_cli_report(rec: dict[str, Path], tmp_path: Path,
                    capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli.online import add_parsers

    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "cli.html"
    args = parser.parse_args(["report", "--data", str(rec["data"]), "--out", str(out)])
    assert args.func(args) == 0
    assert out.exists() and "wrote" in capsys.readouterr().out
    args = parser.parse_args(["report", "--data", str(tmp_path / "missing.parquet")])
    assert args.func(args) == 2
    assert "report: error:" in capsys.readouterr().err


def test_report_with_a_calibration_that_cannot_calibrate_the_efforts(
        rec: dict[str, Path], tmp_path: Path) -> None:
    """A gripper-only Cartesian recording leaves a wrist joint (nearly) still: its friction
    cannot be calibrated, so the report has the F/T online run and no efforts run, instead
    of failing."""
    from torch_payload.usecases.online import calibrate

    cart = tmp_path / "cart.parquet"
    generate_dataset(GenerationConfig(dataset="cartesian", trajectories=2, seed=5,
                                      payload="none"), cart, progress=False)
    with pytest.raises(ValueError, match="never move faster"):
        calibrate(cart, effort=True)
    out = write_report(rec["data"], out=tmp_path / "r.html", calibration=cart)
    text = out.read_text(encoding="utf-8")
    assert "online (RLS)" in text and "online (RLS, efforts only)" not in text


def test_report_leaves_out_the_efforts_run_a_calibration_does_not_cover(
        rec: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """F/T data with a robot-alone excitation of a sixth of the amplitude: its joints move
    (the efforts' friction can be calibrated) but over too little of the payload run's
    travel, so the report keeps the F/T runs and leaves out the efforts-only one."""
    import dataclasses

    from torch_payload.datasets import read_dataset
    from torch_payload.sim import TrajectoryPlanner
    from torch_payload.usecases._inputs import COVER_SHARE, joint_travel
    from torch_payload.usecases.online import calibrate

    plan = TrajectoryPlanner.plan_excitation

    def small(self: TrajectoryPlanner, *args: object, **kw: object) -> object:
        tr = plan(self, *args, **kw)
        return dataclasses.replace(tr, a=tr.a / 6, b=tr.b / 6)

    monkeypatch.setattr(TrajectoryPlanner, "plan_excitation", small)
    cal = tmp_path / "small.parquet"
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=61,
                                      noise="realistic", excitation_duration=6.0), cal,
                     progress=False)
    monkeypatch.undo()
    share = joint_travel(read_dataset(cal)) / joint_travel(read_dataset(rec["data"]))
    assert (share < COVER_SHARE).any()
    assert calibrate(cal).friction is not None  # the efforts alone would have had a run
    text = write_report(rec["data"], out=tmp_path / "r.html", calibration=cal).read_text(
        encoding="utf-8")
    assert "online (RLS)" in text and "online (RLS, efforts only)" not in text
