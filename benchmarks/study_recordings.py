"""Issue 15's acceptance on the published study's own Gazebo recordings, as a user runs it.

    .venv/bin/python benchmarks/study_recordings.py [--study-dir DIR]

The recordings are the study authors' (github.com/Roblyat/algorithmic_payload_estimation,
commit 13d70682): ``payload_estimation/data/raw/rosbag/{train,test}/cartesian_04x3.bag``, the
same recordings exported to CSV under ``.../raw/csv/{train,test}/``, and the robot
``manipulator_moveit_config/config/gazebo_ur5_manipulator.urdf``. They are read from
``--study-dir`` (default: ``$TORCH_PAYLOAD_STUDY_DIR``, else
``<the repository's parent>/shared/reference/study_data``); where they are absent the script
says so and exits 0. Nothing of them is written into the project: the imports go to a
temporary folder, the results file and the README table hold only the numbers measured.

What it runs, through the ``torch-payload`` command line: ``import --format rosbag`` of each
bag (header stamps, the default, and ``--bag-time receive``), ``import --format ros`` of its
CSV pair, the datasets compared; ``identify`` with its default route on each recording (and
``--no-offsets`` beside it). The truth is the URDF's: the inertials of the links behind
``sensor_robotiq_ft_frame_id`` (the gripper at its recorded, closed, position), summed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

REPO = Path(__file__).resolve().parents[1]
SOURCE = "github.com/Roblyat/algorithmic_payload_estimation, commit 13d70682"
URDF = "manipulator_moveit_config/config/gazebo_ur5_manipulator.urdf"
BAG = "payload_estimation/data/raw/rosbag/{part}/cartesian_04x3.bag"
CSV = "payload_estimation/data/raw/csv/{part}/cartesian_04x3_{what}.csv"
BASE, SENSOR = "ur5_base_link", "sensor_robotiq_ft_frame_id"
PARTS = ("train", "test")
#: The targets of issue 15.
MASS_TARGET_PCT, COM_TARGET_MM, Z_TARGET = 2.0, 20.0, 3.0


def _default_dir() -> Path:
    env = os.environ.get("TORCH_PAYLOAD_STUDY_DIR")
    return Path(env) if env else REPO.parent / "shared" / "reference" / "study_data"


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), \
        math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(el: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if el is not None:
        T[:3, :3] = _rpy(*(float(v) for v in el.get("rpy", "0 0 0").split()))
        T[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    return T


def urdf_truth(urdf: Path, frame: str) -> dict[str, Any]:
    """Mass [kg] and centre of mass [m, in ``frame``] of every link behind ``frame``, every
    joint at zero (the recordings' gripper joints are within 1e-6 rad of it)."""
    root = ET.parse(urdf).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)  # type: ignore[union-attr]
    mass, moment, names = 0.0, np.zeros(3), []

    def walk(name: str, T: np.ndarray) -> None:
        nonlocal mass, moment
        inertial = links[name].find("inertial")
        if inertial is not None:
            m = float(inertial.find("mass").get("value"))  # type: ignore[union-attr, arg-type]
            c = (T @ _origin(inertial.find("origin")))[:3, 3]
            mass += m
            moment = moment + m * c
            names.append(name)
        for j in children.get(name, []):
            walk(j.find("child").get("link"), T @ _origin(j.find("origin")))  # type: ignore[union-attr, arg-type]

    walk(frame, np.eye(4))
    return {"mass_kg": mass, "com_m": (moment / mass).tolist(), "links": names}


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("torch-payload")
    cmd = [str(exe) if exe.exists() else "torch-payload", *args]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def _compare(a: Path, b: Path) -> dict[str, Any]:
    from torch_payload.datasets import read_dataset

    fa, fb = read_dataset(a).frame, read_dataset(b).frame
    if fa.shape != fb.shape or list(fa.columns) != list(fb.columns):
        return {"same_shape": False, "rows": [len(fa), len(fb)]}
    num = fa.select_dtypes("number").columns
    d = np.abs(fa[num].to_numpy() - fb[num].to_numpy())
    return {"same_shape": True, "rows": len(fa), "max_abs_diff": float(d.max()),
            "identical": bool((d == 0).all())}


def _identify(data: Path, urdf: Path, truth: dict[str, Any], *extra: str) -> dict[str, Any]:
    run = _cli("identify", "--robot", str(urdf), "--base-frame", BASE, "--sensor-frame",
               SENSOR, "--data", str(data), "--json", *extra)
    if run.returncode != 0:
        return {"flags": list(extra), "exit": run.returncode, "refusal": run.stderr.strip()}
    d = json.loads(run.stdout)
    m, s = d["mass_kg"], d["std"][0]
    com, tc = np.array(d["com_m"]), np.array(truth["com_m"])
    out: dict[str, Any] = {"flags": list(extra), "exit": 0, "mass_kg": m, "mass_std_kg": s,
                           "mass_err_pct": 100 * (m / truth["mass_kg"] - 1),
                           "mass_z": (m - truth["mass_kg"]) / s if s else math.inf,
                           "static": d["static"], "notes": d["notes"],
                           "residual_rms": d["fit_quality"]["residual_rms"],
                           "verdict_fired": d["fit_quality"]["verdict_fired"],
                           "verdict": d["fit_quality"]["verdict"],
                           "damping": d.get("damping")}
    if d["static"]:  # the centre of mass across gravity is what a static recording sees
        u = np.array(d["motion"]["gravity_direction"])
        c = np.array(d["identified"]["com_across_gravity_m"])
        out["com_err_mm"] = 1e3 * float(np.linalg.norm(c - (tc - (tc @ u) * u)))
        out["com_scored"] = "across gravity"
    else:
        out["com_err_mm"] = 1e3 * float(np.linalg.norm(com - tc))
        out["com_scored"] = "3-D"
    offsets = [n for n in d["notes"] if "offsets" in n]
    out["offsets_path"] = offsets[0] if offsets else None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study-dir", type=Path, default=None)
    args = ap.parse_args(argv)
    root = args.study_dir or _default_dir()
    need = [root / URDF] + [root / BAG.format(part=p) for p in PARTS] + [
        root / CSV.format(part=p, what=w) for p in PARTS for w in ("jointstates", "wrench")]
    if missing := [p for p in need if not p.is_file()]:
        print(f"study_recordings: skipped: the study's recordings are not here ({missing[0]} "
              f"missing; pass --study-dir or set TORCH_PAYLOAD_STUDY_DIR; source: {SOURCE})")
        return 0
    urdf = root / URDF
    truth = urdf_truth(urdf, SENSOR)
    robot = ["--robot", str(urdf), "--base-frame", BASE, "--sensor-frame", SENSOR,
             "--wrench-sign", "-1", "--quiet"]
    results: dict[str, Any] = {"source": SOURCE, "truth": truth, "recordings": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for part in PARTS:
            files = {k: Path(tmp) / f"{part}_{k}.parquet" for k in ("bag", "bag_receive", "csv")}
            topic = ["--wrench-topic", "/wrench"]  # the test bag also has /predicted_wrench
            runs = {
                "bag": _cli("import", "--format", "rosbag", "--input",
                            str(root / BAG.format(part=part)), *topic, *robot, "--out",
                            str(files["bag"])),
                "bag_receive": _cli("import", "--format", "rosbag", "--bag-time", "receive",
                                    "--input", str(root / BAG.format(part=part)), *topic,
                                    *robot, "--out", str(files["bag_receive"])),
                "csv": _cli("import", "--format", "ros", "--input",
                            str(root / CSV.format(part=part, what="jointstates")), "--wrench",
                            str(root / CSV.format(part=part, what="wrench")), *robot, "--out",
                            str(files["csv"])),
            }
            rec: dict[str, Any] = {"imports": {k: {"exit": r.returncode,
                                                   "stderr": r.stderr.strip()}
                                               for k, r in runs.items()}}
            if all(r.returncode == 0 for r in runs.values()):
                rec["bag_receive_vs_csv"] = _compare(files["bag_receive"], files["csv"])
                rec["bag_header_vs_csv"] = _compare(files["bag"], files["csv"])
                rec["identify_default"] = _identify(files["bag"], urdf, truth)
                rec["identify_no_offsets"] = _identify(files["bag"], urdf, truth,
                                                       "--no-offsets")
                rec["identify_default_csv"] = _identify(files["csv"], urdf, truth)
            results["recordings"][part] = rec
    write_result("study_recordings", results)
    rows = []
    for part, rec in results["recordings"].items():
        eq = rec.get("bag_receive_vs_csv", {})
        for key, label in (("identify_default", "bag, default"),
                           ("identify_no_offsets", "bag, --no-offsets"),
                           ("identify_default_csv", "CSV, default")):
            r = rec.get(key)
            if r is None:
                continue
            if r["exit"] != 0:
                rows.append(f"| {part} | {label} | refused (exit {r['exit']}): "
                            f"{r['refusal'][:90]}... | | | | |")
                continue
            rows.append(
                f"| {part} | {label} | {r['mass_kg']:.4f} +- {r['mass_std_kg']:.2g} | "
                f"{r['mass_err_pct']:+.2f} | {abs(r['mass_z']):.2f} | "
                f"{r['com_err_mm']:.1f} ({r['com_scored']}) | "
                f"{'yes' if r['damping'] else 'no'}; fired: {r['verdict_fired']} |")
        rows.append(f"| {part} | bag (--bag-time receive) vs CSV | identical: "
                    f"{eq.get('identical')} (max diff {eq.get('max_abs_diff', math.nan):.3g}, "
                    f"{eq.get('rows')} rows) | | | | |")
    md = "\n".join([
        "### The study's Gazebo recordings (`study_recordings.py`)",
        "",
        f"Files: the study authors' repository ({SOURCE}), read from `--study-dir`, never "
        f"copied into the project. Truth: the URDF's links behind `{SENSOR}`, "
        f"{truth['mass_kg']:.6f} kg, centre of mass "
        f"[{', '.join(f'{1e3 * v:.2f}' for v in truth['com_m'])}] mm. Targets: mass "
        f"{MASS_TARGET_PCT:g} %, centre of mass {COM_TARGET_MM:g} mm, |z| < {Z_TARGET:g}.",
        "",
        "| recording | route | mass kg | err % | abs(z) | com err mm | damped body named; "
        "verdict |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *rows,
    ])
    update_readme("study_recordings", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
