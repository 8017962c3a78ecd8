"""Issue 18: every refusal of the argparse commands is exit status 2 and one line on stderr
naming the argument, checked before any work; an unexpected error is exit 1 and one line
(the traceback with ``--debug`` / ``TORCH_PAYLOAD_DEBUG=1``); Ctrl-C 130 and a closed pipe
141, quietly; nothing half-written and inputs untouched.

Through the real entry point :func:`torch_payload.cli.main`, in process (fast), and a few
through a subprocess for the exit status and the broken pipe.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from torch_payload.cli import main
from torch_payload.datasets import read_dataset, write_dataset
from torch_payload.description import default_urdf_path

CLI = [sys.executable, "-c",
       "import sys; from torch_payload.cli import main; sys.exit(main(sys.argv[1:]))"]


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory,
        tiny_recordings: dict[str, Path]) -> dict[str, Path]:
    """Tiny recordings (one 2 s excitation each), a zero-row one, and bad URDFs / payloads."""
    root = tmp_path_factory.mktemp("refusals")
    out = dict(tiny_recordings)
    ds = read_dataset(out["gripper"])
    out["empty"] = root / "empty.parquet"
    write_dataset(ds.frame.iloc[:0], ds.metadata, out["empty"])
    urdf = default_urdf_path().read_text()
    bad = {"garbage": "garbage<<",
           "no_ft": urdf.replace("ft_frame", "xx_frame"),
           "prismatic": urdf.replace('type="revolute"', 'type="prismatic"', 1),
           "negative_mass": _first_mass(urdf, "-1"),
           "nan_mass": _first_mass(urdf, "nan")}
    for name, text in bad.items():
        out[name] = root / f"{name}.urdf"
        out[name].write_text(text)
    out["heavy"] = root / "heavy.json"
    out["heavy"].write_text('{"mass": "heavy", "com": [0, 0, 0], '
                            '"inertia": [1, 0, 0, 1, 0, 1]}')
    return out


def _first_mass(urdf: str, value: str) -> str:
    import re

    return re.sub(r'<mass value="[^"]*"', f'<mass value="{value}"', urdf, count=1)


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], *names: str,
            status: int = 2) -> str:
    """Run ``argv``; assert the exit status and one stderr line naming ``names``."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == status, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("torch-payload"), lines[0]
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


def _nothing_written(folder: Path, before: set[str]) -> None:
    assert {p.name for p in folder.iterdir()} == before


# -- simulate -----------------------------------------------------------------------------

@pytest.mark.parametrize(("flag", "value"), [
    ("--seed", "-1"), ("--trajectories", "0"), ("--trajectories", "many"), ("--rate", "0"),
    ("--duration", "nan"), ("--chain-length", "-2"), ("--plant-seed", "-1"),
    ("--payload", ""), ("--payload", "  ")])
def test_simulate_bad_numbers_and_empty_payload(flag: str, value: str, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.parquet"
    refused(capsys, ["simulate", flag, value, "--out", out], flag)
    _nothing_written(tmp_path, set())


def test_simulate_out_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--trajectories", "1", "--out", tmp_path], "--out", "folder")
    _nothing_written(tmp_path, set())


def test_simulate_out_empty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--out", ""], "--out", "empty")


def test_simulate_out_below_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a.txt").write_text("x")
    refused(capsys, ["simulate", "--out", tmp_path / "a.txt" / "o.parquet"], "--out", "a.txt")
    _nothing_written(tmp_path, {"a.txt"})


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_simulate_out_read_only_folder(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        refused(capsys, ["simulate", "--out", ro / "o.parquet"], "--out", "not writable")
    finally:
        ro.chmod(0o755)


def test_simulate_payload_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "p.json"
    folder.mkdir()
    refused(capsys, ["simulate", "--payload", folder, "--out", tmp_path / "o.parquet"],
            "--payload", "folder")
    _nothing_written(tmp_path, {"p.json"})


def test_simulate_payload_json_not_numbers(rec: dict[str, Path], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    line = refused(capsys, ["simulate", "--payload", rec["heavy"], "--out",
                            tmp_path / "o.parquet"], "--payload", "expected numbers", "heavy")
    assert "mass" in line
    _nothing_written(tmp_path, set())


@pytest.mark.parametrize(("urdf", "says"), [
    ("garbage", "XML"), ("no_ft", "ft_frame"), ("prismatic", "prismatic"),
    ("negative_mass", "mass"), ("nan_mass", "mass")])
def test_simulate_bad_urdf(urdf: str, says: str, rec: dict[str, Path], tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--robot", rec[urdf], "--trajectories", "1", "--quiet",
                     "--out", tmp_path / "o.parquet"], "--robot", says)
    _nothing_written(tmp_path, set())  # no output, no empty .partial resume folder


def test_simulate_missing_urdf(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--robot", tmp_path / "none.urdf", "--out",
                     tmp_path / "o.parquet"], "--robot", "no such file")
    _nothing_written(tmp_path, set())


# -- identify, tare -----------------------------------------------------------------------

@pytest.mark.parametrize(("flag", "value"), [
    ("--cutoff", "0"), ("--cutoff", "-3"), ("--cutoff", "inf"), ("--reference-mass", "-1"),
    ("--gain-std", "-0.1")])
def test_identify_bad_numbers(flag: str, value: str, rec: dict[str, Path],
                              capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify", "--data", rec["payload"], flag, value], flag)


def test_identify_no_filter_and_cutoff(rec: dict[str, Path],
                                       capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify", "--data", rec["payload"], "--no-filter", "--cutoff", "5"],
            "--no-filter", "--cutoff")


@pytest.mark.parametrize("flag", ["--data", "--calibration"])
def test_identify_zero_row_recording(flag: str, rec: dict[str, Path],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["identify", "--data", rec["payload"], "--calibration", rec["gripper"]]
    argv[argv.index(flag) + 1] = rec["empty"]
    refused(capsys, argv, flag, "no rows")


def test_identify_data_missing_or_folder(rec: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify", "--data", tmp_path / "no.parquet"], "--data", "no such")
    refused(capsys, ["identify", "--data", tmp_path], "--data", "folder")


def test_tare_out_is_its_input(rec: dict[str, Path], tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "g.parquet"
    data.write_bytes(rec["gripper"].read_bytes())
    before = data.read_bytes()
    refused(capsys, ["tare", "--data", data, "--calibration", rec["gripper"], "--out", data],
            "--out", "same file")
    assert data.read_bytes() == before
    _nothing_written(tmp_path, {"g.parquet"})


def test_tare_out_a_folder(rec: dict[str, Path], tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["tare", "--data", rec["gripper"], "--calibration", rec["gripper"],
                     "--out", tmp_path], "--out", "folder")
    _nothing_written(tmp_path, set())


# -- identify-online, report --------------------------------------------------------------

@pytest.mark.parametrize(("flag", "value"), [
    ("--memory", "-1"), ("--every", "-1"), ("--cutoff", "0"), ("--memory", "nan"),
    ("--gain-std", "-0.1")])
def test_online_bad_numbers(flag: str, value: str, rec: dict[str, Path],
                            capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify-online", "--data", rec["payload"], flag, value], flag)


def test_online_no_filter_and_cutoff(rec: dict[str, Path],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify-online", "--data", rec["payload"], "--no-filter", "--cutoff",
                     "5"], "--no-filter", "--cutoff")


def test_online_zero_row_recording(rec: dict[str, Path],
                                   capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify-online", "--data", rec["empty"]], "--data", "no rows")


def test_report_out_a_folder(rec: dict[str, Path], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["report", "--data", rec["payload"], "--out", tmp_path], "--out", "folder")
    _nothing_written(tmp_path, set())
    assert not tmp_path.with_name(tmp_path.name + ".tmp").exists()


def test_report_out_is_its_input(rec: dict[str, Path], tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "p.parquet"
    data.write_bytes(rec["payload"].read_bytes())
    refused(capsys, ["report", "--data", data, "--out", data], "--out", "same file")
    assert data.read_bytes() == rec["payload"].read_bytes()
    _nothing_written(tmp_path, {"p.parquet"})


def test_report_bad_trajectory(rec: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["report", "--data", rec["payload"], "--trajectory", "-1"], "--trajectory")


# -- demo, live, import -------------------------------------------------------------------

def test_demo_out_dir_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "f"
    f.write_text("keep")
    refused(capsys, ["demo", "--out-dir", f], "--out-dir", "file")
    assert f.read_text() == "keep"


def test_live_out_dir_a_file(rec: dict[str, Path], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "f"
    f.write_text("keep")
    refused(capsys, ["live", "--effort", rec["gripper"], "--wrench", rec["gripper"],
                     "--out-dir", f], "--out-dir", "file")
    assert f.read_text() == "keep"


@pytest.mark.parametrize(("flag", "value"), [
    ("--payload", ""), ("--seed", "-1"), ("--trajectories", "0"), ("--effort", "missing.ckpt")])
def test_live_bad_arguments(flag: str, value: str, rec: dict[str, Path], tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["live", "--effort", rec["gripper"], "--wrench", rec["gripper"],
            "--out-dir", tmp_path / "live", flag, value]
    refused(capsys, argv, flag)
    _nothing_written(tmp_path, set())


def test_import_out_is_its_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "log.csv"
    log.write_text("timestamp,actual_q_0\n0,0\n")
    refused(capsys, ["import", "--format", "rtde", "--input", log, "--out", log],
            "--out", "same file")
    assert log.read_text() == "timestamp,actual_q_0\n0,0\n"


def test_import_input_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["import", "--format", "rtde", "--input", tmp_path / "no.csv", "--out",
                     tmp_path / "o.parquet"], "--input", "no such")
    _nothing_written(tmp_path, set())


@pytest.mark.parametrize("flag", ["--cutoff", "--rest-duration", "--max-gap"])
def test_import_bad_numbers(flag: str, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["import", "--format", "rtde", "--input", "x.csv", "--out",
                     tmp_path / "o.parquet", flag, "0"], flag)


# -- argparse's own errors ----------------------------------------------------------------

@pytest.mark.parametrize(("argv", "names"), [
    (["identify", "--data", "x", "--bogus"], ("identify", "--bogus")),
    (["identify"], ("identify", "--data")),
    (["nonsense"], ("nonsense",)),
    (["identify", "--data", "x", "--method", "magic"], ("--method", "magic")),
    ([], ("COMMAND",))])
def test_argparse_errors_are_one_line(argv: list[str], names: tuple[str, ...],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    line = refused(capsys, argv, *names)
    assert "usage:" not in line


# -- unexpected errors, interrupts, pipes -------------------------------------------------

def _boom(args: object) -> int:
    raise RuntimeError("kaput")


def test_unexpected_error_is_one_line_status_1(monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli import identify

    monkeypatch.delenv("TORCH_PAYLOAD_DEBUG", raising=False)
    monkeypatch.setattr(identify, "_cmd_identify", _boom)
    refused(capsys, ["identify", "--data", "x"], "bug", "--debug", "kaput", status=1)


@pytest.mark.parametrize("how", ["flag_before", "flag_after", "env"])
def test_debug_shows_the_traceback(how: str, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli import identify

    monkeypatch.setattr(identify, "_cmd_identify", _boom)
    argv = ["identify", "--data", "x"]
    monkeypatch.delenv("TORCH_PAYLOAD_DEBUG", raising=False)
    if how == "flag_before":
        argv = ["--debug", *argv]
    elif how == "flag_after":
        argv = [*argv, "--debug"]
    else:
        monkeypatch.setenv("TORCH_PAYLOAD_DEBUG", "1")
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "RuntimeError: kaput" in err
    assert err.strip().splitlines()[-1].startswith("torch-payload identify: internal error")


def test_debug_shows_a_refusals_traceback(rec: dict[str, Path],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--debug", "identify", "--data", str(rec["empty"])]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].count("no rows") == 1


def test_ctrl_c_is_quiet_130(monkeypatch: pytest.MonkeyPatch,
                             capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli import identify

    def interrupted(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(identify, "_cmd_identify", interrupted)
    assert main(["identify", "--data", "x"]) == 130
    assert capsys.readouterr().err == ""


def test_broken_pipe_in_process_is_quiet_141(monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from torch_payload.cli import identify

    def piped(args: object) -> int:
        raise BrokenPipeError

    monkeypatch.setattr(identify, "_cmd_identify", piped)
    assert main(["identify", "--data", "x"]) == 141
    assert capsys.readouterr().err == ""


def test_broken_pipe_subprocess(rec: dict[str, Path]) -> None:
    """``identify --json | head -c 0``: the reader is gone before the output is written."""
    read, write = os.pipe()
    os.close(read)  # the reader closed early
    try:
        proc = subprocess.run([*CLI, "identify", "--data", str(rec["payload"]),
                               "--no-offsets", "--json"],
                              stdout=write, stderr=subprocess.PIPE, text=True, check=False)
    finally:
        os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


def test_help_into_a_closed_pipe_subprocess() -> None:
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([*CLI, "simulate", "--help"], stdout=write,
                              stderr=subprocess.PIPE, text=True, check=False)
    finally:
        os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


@pytest.mark.parametrize(("argv", "name"), [
    (["simulate", "--seed", "-1", "--out", "o.parquet"], "--seed"),
    (["identify", "--data", "x", "--unknown-flag"], "--unknown-flag")])
def test_exit_status_2_subprocess(argv: list[str], name: str, tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, *argv], capture_output=True, text=True, check=False,
                          cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


# -- a calibration recording that holds a payload (its metadata says so) -------------------

@pytest.mark.parametrize(("argv", "flag"), [
    (["identify", "--data", "P", "--calibration", "P"], "--calibration"),
    (["identify", "--source", "effort", "--data", "P", "--calibration", "P"], "--calibration"),
    (["identify", "--source", "effort", "--data", "P", "--calibration", "G", "--reference",
      "P", "--reference-mass", "1", "--reference-calibration", "P"], "--reference-calibration"),
    (["identify-online", "--data", "P", "--calibration", "P"], "--calibration"),
    (["identify-online", "--source", "effort", "--data", "P", "--calibration", "P"],
     "--calibration"),
    (["tare", "--data", "G", "--calibration", "P", "--out", "OUT"], "--calibration"),
    (["tare", "--data", "P", "--calibration", "G", "--offsets-from", "P", "--out", "OUT"],
     "--offsets-from"),
    (["report", "--data", "P", "--calibration", "P", "--out", "OUT"], "--calibration")])
def test_calibration_with_a_payload_is_refused(argv: list[str], flag: str,
                                               rec: dict[str, Path], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    names = {"P": str(rec["payload"]), "G": str(rec["gripper"]),
             "OUT": str(tmp_path / ("o.html" if argv[0] == "report" else "o.parquet"))}
    line = refused(capsys, [names.get(a, a) for a in argv], flag, "holds a payload",
                   str(rec["payload"]))
    assert "1 kg" in line  # the mass its metadata records
    _nothing_written(tmp_path, set())


def test_tare_offsets_from_another_robot(rec: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    import dataclasses

    ds = read_dataset(rec["gripper"])
    other = tmp_path / "other.parquet"
    write_dataset(ds.frame, dataclasses.replace(ds.metadata, robot_hash="0" * 64), other)
    refused(capsys, ["tare", "--data", rec["payload"], "--calibration", rec["gripper"],
                     "--offsets-from", other, "--out", tmp_path / "o.parquet"],
            "--offsets-from", "another robot")
    _nothing_written(tmp_path, {"other.parquet"})


# -- import: values beyond any sensor's range -------------------------------------------

WIDE = "t=t,q=q_{j},qd=qd_{j},wrench=fx:fy:fz:tx:ty:tz"


@pytest.mark.parametrize(("column", "value", "says"), [
    ("fx", 1e30, "column 'fx' is 1e+30 N at line 7"),
    ("q_2", 1e12, "q of joint 'shoulder_lift_joint' is 1e+12 rad at line 7"),
    ("qd_6", -500.0, "qd of joint 'wrist_3_joint' is -500 rad/s at line 7"),
    ("tz", 2e4, "column 'tz' is 20000 N m at line 7")])
def test_import_beyond_sensor_range(column: str, value: float, says: str,
                                    rec: dict[str, Path], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    frame = read_dataset(rec["gripper"]).frame
    cols = ["t", *(f"q_{j}" for j in range(1, 7)), *(f"qd_{j}" for j in range(1, 7)),
            "fx", "fy", "fz", "tx", "ty", "tz"]
    table = frame[cols].copy()
    table.loc[5, column] = value  # data row 5: line 7 (the header is line 1)
    csv = tmp_path / "log.csv"
    table.to_csv(csv, index=False)
    line = refused(capsys, ["import", "--format", "wide", "--input", csv, "--columns", WIDE,
                            "--no-effort", "--out", tmp_path / "o.parquet"], str(csv), says)
    assert "no sensor reads" in line
    _nothing_written(tmp_path, {"log.csv"})


# -- --robot checked before any data is read, by every command that takes one ------------

ROBOT_COMMANDS = {
    "identify": ["identify", "--data", "G"],
    "tare": ["tare", "--data", "G", "--calibration", "G", "--out", "OUT"],
    "identify-online": ["identify-online", "--data", "G"],
    "report": ["report", "--data", "G", "--out", "OUT"],
    "import": ["import", "--format", "wide", "--input", "G", "--columns", WIDE, "--no-effort",
               "--out", "OUT"],
    "live": ["live", "--effort", "G", "--wrench", "G", "--out-dir", "OUT"]}


@pytest.mark.parametrize("command", sorted(ROBOT_COMMANDS))
@pytest.mark.parametrize(("urdf", "says"), [
    ("garbage", "well-formed"), ("no_ft", "--sensor-frame 'ft_frame': not a link"),
    ("prismatic", "prismatic")])
def test_bad_urdf_refused_before_the_data(command: str, urdf: str, says: str,
                                          rec: dict[str, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import pandas as pd
    import pyarrow.parquet as pq

    def no_reading(*args: object, **kwargs: object) -> None:
        raise AssertionError("a recording was read before the URDF was checked")

    # every recording is opened through one of these (looked up at call time)
    monkeypatch.setattr(pq, "ParquetFile", no_reading)
    monkeypatch.setattr(pd, "read_csv", no_reading)
    names = {"G": str(rec["gripper"]), "OUT": str(tmp_path / "out")}
    argv = [names.get(a, a) for a in ROBOT_COMMANDS[command]]
    refused(capsys, [*argv, "--robot", rec[urdf]], str(rec[urdf]), says)
    _nothing_written(tmp_path, set())


def test_bad_sensor_frame_with_the_shipped_urdf(rec: dict[str, Path],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["identify", "--data", rec["payload"], "--sensor-frame", "tool9"],
            "--sensor-frame 'tool9'", "ur5.urdf", "its links")


@pytest.mark.parametrize(("body", "says"), [
    ('{"mass": 1, "com": [0, 0, 0], "inertia": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]}',
     "not symmetric"),
    ('{"mass": 1, "com": [0, 0, 0], "inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 3]]}',
     "triangle inequality"),
    ('{"mass": 1, "com": [0, 0, 5], "inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}',
     "5 m from the TCP"),
    ("box:mass=1,size=2x2x2", "farther than 1 m"),
    ("box:mass=9,size=0.1x0.1x0.1", "rated payload")])
def test_simulate_implausible_payload(body: str, says: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    spec = body
    if body.startswith("{"):
        (tmp_path / "p.json").write_text(body)
        spec = str(tmp_path / "p.json")
    refused(capsys, ["simulate", "--payload", spec, "--quiet", "--out", tmp_path / "o.parquet"],
            "--payload", says)
    assert not (tmp_path / "o.parquet").exists()
    assert not (tmp_path / "o.parquet.partial").exists()


# -- a robot-alone recording that holds still a joint the payload recording moves ---------
@pytest.fixture(scope="module")
def held(rec: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The gripper-only recording with J2-J6 held at their first angle (J1 still moves)."""
    ds = read_dataset(rec["gripper"])
    frame = ds.frame.copy()
    for j in range(2, 7):
        frame[f"q_{j}"] = float(frame[f"q_{j}"].iloc[0])
        frame[[f"qd_{j}", f"qdd_{j}"]] = 0.0
    out = tmp_path_factory.mktemp("held") / "held.parquet"
    write_dataset(frame, ds.metadata, out)
    return out


@pytest.mark.parametrize("command", ["identify", "identify-online"])
def test_effort_calibration_that_holds_joints_still_is_refused(
        command: str, rec: dict[str, Path], held: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    line = refused(capsys, [command, "--source", "effort", "--data", rec["payload"],
                            "--calibration", held], "--calibration", str(held),
                   "moves each joint the payload recording moves", "J2 0.00 of")
    assert "J1" not in line.split("found")[1]  # J1 moves in both: not named
