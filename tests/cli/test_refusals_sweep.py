"""Issue 18, the second sweep: what an independent hostile run of every sub-command still
found after ``test_refusals.py`` (each case through :func:`torch_payload.cli.main`, asserting
the exit status, one stderr line naming the input, and the files left).

Also the rated payload by robot: the mass limit is the arm's own (the URDF's ``<robot
name>``: UR5 5 kg, UR5e 5 kg, UR10e 12.5 kg, ...), and an arm not known has no rated-load
refusal, only the reach check.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from torch_payload.cli import main
from torch_payload.description import default_urdf_path
from torch_payload.sim import parse_payload
from torch_payload.sim.payload import rated_payload_kg

REPO = Path(__file__).resolve().parents[2]
UR5E = REPO / "urdf" / "ur5e.urdf"
UR10E = REPO / "urdf" / "ur10e.urdf"
INERTIA = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]]


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory,
        tiny_recordings: dict[str, Path]) -> dict[str, Path]:
    """Two tiny recordings (one 2 s excitation each) and payload / URDF files."""
    root = tmp_path_factory.mktemp("sweep")
    out = dict(tiny_recordings)
    bodies = {"bool": {"mass": True, "com": [0, 0, 0.05], "inertia": INERTIA},
              "com_text": {"mass": 1, "com": "0,0,0", "inertia": INERTIA},
              "huge_inertia": {"mass": 1, "com": [0, 0, 0.05],
                               "inertia": [[1e6, 0, 0], [0, 1e6, 0], [0, 0, 1e6]]}}
    for name, body in bodies.items():
        out[name] = root / f"{name}.json"
        out[name].write_text(json.dumps(body))
    urdf = default_urdf_path().read_text()
    out["unknown_arm"] = root / "unknown_arm.urdf"
    out["unknown_arm"].write_text(re.sub(r'<robot name="[^"]*"', '<robot name="mystery_arm"',
                                         urdf, count=1))
    return out


def refused(capsys: pytest.CaptureFixture[str], argv: list[object], *names: str) -> str:
    """Run ``argv``; assert exit status 2 and one stderr line naming ``names``."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err and "usage:" not in err
    assert lines[0].startswith("torch-payload "), lines[0]
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# -- simulate: refused at once, nothing written ----------------------------------------------

@pytest.mark.parametrize(("flag", "value", "says"), [
    # a typo that used to plan 1e11 trajectory ids and fill the memory
    ("--trajectories", "100000000000", "--trajectories: expected 1 to 1,000,000"),
    ("--payload", "box:mass=1,mass=2,size=0.1x0.1x0.1", "mass is given twice"),
    ("--payload", "box:mass=1,size=1e-9x1e-9x1e-9", "denser than any material"),
    ("--payload", "cylinder:mass=4,radius=0.001,length=0.01", "denser than any material"),
    ("--payload", "box:mass=6,size=0.1x0.1x0.1", "over the UR5's rated payload of 5.0 kg")])
def test_simulate_refuses_at_once(flag: str, value: str, says: str, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--trajectories", "1", flag, value, "--out",
                     tmp_path / "o.parquet"], flag.split()[0], says)
    assert _files(tmp_path) == set()


@pytest.mark.parametrize(("body", "says"), [
    ("bool", "expected numbers for mass"), ("com_text", "expected numbers for mass"),
    ("huge_inertia", "radius of gyration")])
def test_simulate_refuses_implausible_json_bodies(body: str, says: str, rec: dict[str, Path],
                                                  tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--payload", rec[body], "--out", tmp_path / "o.parquet"],
            "--payload", says)
    assert _files(tmp_path) == set()


def test_simulate_out_with_a_trailing_slash(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    # Path("new/") is "new": a Parquet file named like the folder the user meant
    refused(capsys, ["simulate", "--out", f"{tmp_path / 'new'}/"], "--out", "slash")
    assert _files(tmp_path) == set()


def test_simulate_ur5e_over_its_rated_payload(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, ["simulate", "--robot", UR5E, "--payload", "box:mass=5.5,size=0.1x0.1x0.1",
                     "--out", tmp_path / "o.parquet"], "--payload",
            "UR5e's rated payload of 5.0 kg")
    assert _files(tmp_path) == set()


# -- the rated payload by robot ---------------------------------------------------------------

@pytest.mark.parametrize(("robot", "expected"), [
    (None, ("UR5", 5.0)), (UR5E, ("UR5e", 5.0)), (UR10E, ("UR10e", 12.5)), ("unknown_arm", None)])
def test_rated_payload_from_the_robot_name(robot: object, expected: object,
                                           rec: dict[str, Path]) -> None:
    path = rec[robot] if robot == "unknown_arm" else robot
    assert rated_payload_kg(path) == expected  # type: ignore[arg-type]


def test_mass_limit_is_the_robots_own(rec: dict[str, Path]) -> None:
    ten = "box:mass=10,size=0.2x0.2x0.2"
    with pytest.raises(ValueError, match=r"UR5's rated payload of 5.0 kg"):
        parse_payload(ten)
    assert parse_payload(ten, robot=UR10E).params["mass"] == 10.0  # a UR10e carries 12.5 kg
    with pytest.raises(ValueError, match=r"UR10e's rated payload of 12.5 kg"):
        parse_payload("box:mass=13,size=0.2x0.2x0.2", robot=UR10E)
    # an arm not known: no rated-load refusal, but the reach check still holds
    assert parse_payload("box:mass=40,size=0.2x0.2x0.2", robot=rec["unknown_arm"]).kind == "box"
    with pytest.raises(ValueError, match="farther than 1 m"):
        parse_payload("box:mass=40,size=0.2x0.2x0.2,offset=2,0,0", robot=rec["unknown_arm"])


def test_an_unknown_arm_simulates_a_heavy_payload(rec: dict[str, Path], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.parquet"
    rc = main(["simulate", "--robot", str(rec["unknown_arm"]), "--dataset", "excitation",
               "--trajectories", "1", "--duration", "0.3", "--quiet",
               "--payload", "box:mass=8,size=0.2x0.2x0.2", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert _files(tmp_path) == {"o.parquet"}


# -- identify / identify-online / tare / report ------------------------------------------------

@pytest.mark.parametrize("command", ["identify", "identify-online"])
def test_gain_std_beyond_100_percent(command: str, rec: dict[str, Path],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    refused(capsys, [command, "--data", rec["payload"], "--calibration", rec["gripper"],
                     "--gain-std", "1e9"], "--gain-std", "from 0 to 1")


def test_online_every_too_fine(rec: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    # 1e-9 used to lay out 1e9 marks a second and fill the memory
    refused(capsys, ["identify-online", "--data", rec["payload"], "--calibration",
                     rec["gripper"], "--every", "1e-9"], "--every", "at least 0.01")


@pytest.mark.parametrize("command", ["identify", "identify-online", "tare", "report"])
def test_sensor_frame_other_than_the_recordings(command: str, rec: dict[str, Path],
                                                tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    # wrist_3_link is a valid frame of the URDF, six joints below base, but the simulated
    # wrench was measured in ft_frame: read in another frame it gave a payload, exit 0
    argv: list[object] = [command, "--data", rec["payload"], "--calibration", rec["gripper"],
                          "--sensor-frame", "wrist_3_link"]
    if command in ("tare", "report"):
        argv += ["--out", tmp_path / ("o.parquet" if command == "tare" else "r.html")]
    refused(capsys, argv, "--data", "'ft_frame'", "--sensor-frame ft_frame")
    assert _files(tmp_path) == set()


def test_effort_route_takes_another_sensor_frame(rec: dict[str, Path],
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    # the effort route reads no wrench: the frame only says where phi is expressed
    rc = main(["identify", "--source", "effort", "--data", str(rec["payload"]),
               "--calibration", str(rec["gripper"]), "--sensor-frame", "wrist_3_link",
               "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert json.loads(captured.out)["mass_kg"] > 0


# -- import ------------------------------------------------------------------------------------

WIDE = "t=t,q=q_{j},qd=qd_{j},effort=effort_{j},wrench=fx:fy:fz:tx:ty:tz"


@pytest.fixture(scope="module")
def wide_csv(rec: dict[str, Path]) -> Path:
    """The gripper recording as a wide CSV that ``import --format wide --columns WIDE``
    reads back."""
    from torch_payload.datasets import read_dataset

    frame = read_dataset(rec["gripper"]).frame
    cols = ["t"] + [f"{p}_{j}" for p in ("q", "qd", "effort") for j in range(1, 7)] + [
        "fx", "fy", "fz", "tx", "ty", "tz"]
    path = rec["gripper"].with_name("wide.csv")
    frame[cols].to_csv(path, index=False)
    return path


@pytest.mark.parametrize(("extra", "says"), [
    (["--torque-constants", "0,0,0,0,0,0"], "each finite and > 0"),
    (["--torque-constants", "1,2,3"], "expected 6 numbers"),
    (["--wrench-columns", "a,b"], "expected 6 column names"),
    (["--wrench-columns", "fx,fy,fz,tx,ty,tz"], "names its wrench in --columns"),
    (["--no-wrench", "--no-effort"], "neither a wrench nor efforts"),
    (["--no-wrench", "--wrench", "WIDE"], "--no-wrench and --wrench")])
def test_import_conflicting_or_meaningless_flags(extra: list[str], says: str, wide_csv: Path,
                                                 tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    extra = [str(wide_csv) if x == "WIDE" else x for x in extra]
    before = wide_csv.read_bytes()
    refused(capsys, ["import", "--format", "wide", "--columns", WIDE, "--input", wide_csv,
                     *extra, "--out", tmp_path / "o.parquet"], extra[0], says)
    assert _files(tmp_path) == set()
    assert wide_csv.read_bytes() == before


def test_import_the_same_csv_is_accepted(wide_csv: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    # the refusals above are of the flags: the file itself imports
    rc = main(["import", "--format", "wide", "--columns", WIDE, "--input", str(wide_csv),
               "--out", str(tmp_path / "o.parquet"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert _files(tmp_path) == {"o.parquet"}


# -- a moving link without mass or inertia ----------------------------------------------------

def _massless_forearm(root: Path, what: str) -> Path:
    """The shipped UR5 with its forearm's mass (or its inertia) set to zero."""
    text = default_urdf_path().read_text()
    start = text.index('<link name="forearm_link">')
    end = text.index("</link>", start)
    link = text[start:end]
    if what == "mass":
        link = re.sub(r'<mass value="[^"]*"', '<mass value="0"', link)
    else:
        link = re.sub(r'(i(?:xx|yy|zz))="[^"]*"', r'\1="0"', link)
    path = root / f"massless_{what}.urdf"
    path.write_text(text[:start] + link + text[end:])
    return path


@pytest.mark.parametrize("what", ["mass", "inertia"])
def test_simulate_refuses_a_moving_link_without_mass_or_inertia(
        what: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    urdf = _massless_forearm(tmp_path, what)
    out = tmp_path / "out"
    out.mkdir()
    line = refused(capsys, ["simulate", "--robot", urdf, "--trajectories", "1", "--out",
                            out / "o.parquet"], "'forearm_link'", urdf.name,
                   "positive <mass> and <inertia>")
    assert "mjMINVAL" not in line  # MuJoCo's words replaced by what to do
    assert _files(out) == set()


def test_identification_accepts_a_massless_moving_link(rec: dict[str, Path], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    """Only the simulator needs the mass: the effort route takes a description whose
    forearm has none (its calibrated link corrections carry what the URDF lacks)."""
    import pandas as pd

    urdf = _massless_forearm(tmp_path, "mass")
    paths = {}
    for name in ("gripper", "payload"):
        frame = pd.read_parquet(rec[name])
        cols = ["t", *(f"{s}_{j}" for s in ("q", "qd", "effort") for j in range(1, 7))]
        csv = tmp_path / f"{name}.csv"
        frame[cols].to_csv(csv, index=False)
        paths[name] = tmp_path / f"{name}.parquet"
        rc = main(["import", "--format", "wide", "--columns",
                   "t=t,q=q_{j},qd=qd_{j},effort=effort_{j}", "--input", str(csv), "--robot",
                   str(urdf), "--no-wrench", "--out", str(paths[name]), "--quiet"])
        assert rc == 0, capsys.readouterr().err
    capsys.readouterr()
    rc = main(["identify", "--robot", str(urdf), "--source", "effort", "--data",
               str(paths["payload"]), "--calibration", str(paths["gripper"]), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    out = json.loads(captured.out)
    # the 1 kg box, within its std (the forearm's 2.33 kg is in the link corrections)
    assert abs(out["mass_kg"] - 1.0) < 3 * out["std"][0] < 0.3, out
