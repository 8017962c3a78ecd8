"""The effort-only route on a real UR10e (joint currents, known 2.805 kg payload).

    .venv/bin/python benchmarks/real_ur10e.py          # ~2-4 min on 2 cores

Reads the recordings of ``../shared/reference/real_ur10e/`` (not part of the project; the
script says so and exits 0 when they are absent), imports them through the command line as
a user would (``import --format wide`` with ``header=none`` and ``--torque-constants``, the
bare ``urdf/ur10e.urdf`` from ``base`` to ``tool0``) into a temporary folder, and measures:

- the pair's payload without a reference (drive gains = the torque constants given, with
  their default uncertainty in the std) and with a reference taken from another part of the
  recordings: the pair is cut in two halves in time; one half (loaded + unloaded) is the
  reference with its known mass, the other half is identified (both ways round). The only
  loaded recording of these files is the pair's, so this reference shares the day and the
  motion's kind with the data; the hidden recordings of other days are the real test;
- the honesty of the std on payload-free recordings: each unloaded excitation run
  identified against the next one as calibration must give a mass of 0 within its std;
- the time of each ``identify``.

The torque constants are the dataset authors' identified drive gains (their README), what a
user of these files would pass.
"""

from __future__ import annotations

import itertools
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "reference" / "real_ur10e"
#: The dataset authors' identified drive gains [N m/A] (real_ur10e/README.md).
AUTHORS_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)
MASS_KG = 2.805
COLUMNS = ("header=none,t=1,q=2:3:4:5:6:7,qd=8:9:10:11:12:13,effort=14:15:16:17:18:19,"
           "target_current=20:21:22:23:24:25,target_moment=26:27:28:29:30:31")
ROBOT = ["--robot", str(ROOT / "urdf" / "ur10e.urdf"), "--base-frame", "base",
         "--sensor-frame", "tool0"]


def _cli(*argv: str) -> None:
    from torch_payload.cli import main

    code = main(list(argv))
    if code != 0:
        raise SystemExit(f"torch-payload {' '.join(argv[:1])} failed with status {code}")


def _import(csv: Path, out: Path, constants: str | None = None) -> Path:
    """``constants``: None for the authors' drive gains, ``"controller"`` for the
    controller's own, fitted from its target current and target moment."""
    _cli("import", "--format", "wide", "--columns", COLUMNS, "--torque-constants",
         constants or ",".join(map(str, AUTHORS_GAINS)), "--no-wrench", *ROBOT,
         "--input", str(csv), "--out", str(out), "--quiet")
    return out


def _halves(load: Path, unload: Path, tmp: Path) -> tuple[Path, Path, Path, Path]:
    """The pair cut in two at the same point of the motion: (load A, load B, unload A,
    unload B), A the first half; the cut in the unloaded run is placed through the clock
    shift that aligns the two runs (:func:`torch_payload.usecases.drive_gains.align_pair`)."""
    from torch_payload.datasets import read_dataset, write_dataset
    from torch_payload.usecases.drive_gains import align_pair

    a, b = read_dataset(load), read_dataset(unload)
    # the longest loaded trajectory (the excitation; the import splits off short pieces at
    # rests and gaps) and its unloaded twin, each cut at the same point of the motion
    ta = max(a.trajectories(), key=lambda kv: len(kv[1]))[0]
    m = next(x for x in align_pair(a, b) if x.reference_id == ta)
    fa, fb = a.select([ta]).frame, b.select([m.alone_id]).frame
    cut = float(fa["t"].iloc[len(fa) // 2])
    out = []
    for ds, f, c, stem in ((a, fa, cut, "load"), (b, fb, cut + m.shift_s, "unload")):
        for name, part in (("a", f[f["t"] < c]), ("b", f[f["t"] >= c])):
            path = tmp / f"{load.stem}_{stem}_{name}.parquet"
            write_dataset(part.reset_index(drop=True), ds.metadata, path)
            out.append(path)
    return out[0], out[1], out[2], out[3]


def _identify(data: Path, cal: Path, **kw: Any) -> dict[str, Any]:
    from torch_payload.usecases.identify import identify_payload

    t0, c0 = time.perf_counter(), time.process_time()
    r = identify_payload(data, calibration=cal, source="effort", robot=ROOT / "urdf" /
                         "ur10e.urdf", base_frame="base", sensor_frame="tool0", **kw)
    d = r.to_dict()
    return {"mass_kg": d["mass_kg"], "mass_std": d["std"][0], "com_m": d["com_m"],
            "calibrated": d["calibrated"], "notes": d["notes"],
            "time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def main() -> int:
    if not SHARED.is_dir():
        print(f"real_ur10e: {SHARED} is absent; nothing measured (the real recordings are "
              "not part of the project)")
        return 0
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        t0 = time.perf_counter()
        pair = SHARED / "pair_2805g"
        unload = _import(pair / "ur-20_01_31-unload.csv", tmp / "unload.parquet")
        load = _import(pair / "ur-20_01_31-load.csv", tmp / "load.parquet")
        unload_c = _import(pair / "ur-20_01_31-unload.csv", tmp / "unload_c.parquet",
                           "controller")
        load_c = _import(pair / "ur-20_01_31-load.csv", tmp / "load_c.parquet", "controller")
        runs = [_import(p, tmp / f"{p.stem}.parquet", "controller")
                for p in sorted((SHARED / "unloaded").glob("*.csv"))]
        import_s = time.perf_counter() - t0
        rows: list[dict[str, Any]] = []
        rows.append({"case": "pair, authors' constants, no reference", "truth_kg": MASS_KG,
                     **_identify(load, unload)})
        rows.append({"case": "pair, controller's constants, no reference",
                     "truth_kg": MASS_KG, **_identify(load_c, unload_c)})
        la, lb, ua, ub = _halves(load, unload, tmp)
        lca, lcb, uca, ucb = _halves(load_c, unload_c, tmp)
        for name, (dat, cal, ref, refcal, datc, calc) in {
            "half B": (lb, ub, la, ua, lcb, ucb),
            "half A": (la, ua, lb, ub, lca, uca),
        }.items():
            rows.append({"case": f"{name}, authors' constants, reference = the other half",
                         "truth_kg": MASS_KG, **_identify(
                             dat, cal, reference=ref, reference_mass=MASS_KG,
                             reference_calibration=refcal)})
            import torch_payload.usecases.drive_gains as dg

            dg.LOAD_FRICTION = False
            rows.append({"case": f"{name}, the same without the load-dependent friction",
                         "truth_kg": MASS_KG, "ablation": True, **_identify(
                             dat, cal, reference=ref, reference_mass=MASS_KG,
                             reference_calibration=refcal)})
            dg.LOAD_FRICTION = True
            rows.append({"case": f"{name}, authors' constants, no reference",
                         "truth_kg": MASS_KG, **_identify(dat, cal)})
            rows.append({"case": f"{name}, controller's constants, no reference",
                         "truth_kg": MASS_KG, **_identify(datc, calc)})
        for a, b in itertools.pairwise(runs):
            rows.append({"case": f"payload-free, controller's: {b.stem[3:]} vs {a.stem[3:]}",
                         "truth_kg": 0.0, **_identify(b, a)})
        # the timing: the whole identify of a 50 s, 100 Hz recording (with its 40 s
        # calibration) on one thread, files read and everything; median of 3
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        long_run = next(r for r in runs if "50sec" in r.stem)
        prev = next(r for r in runs if "40sec" in r.stem)
        timed = [_identify(long_run, prev) for _ in range(3)]
        times = sorted(t["time_s"] for t in timed)
        cpu = sorted(t["cpu_s"] for t in timed)
        torch.set_num_threads(threads)
    for r in rows:
        r["error_pct"] = (100 * (r["mass_kg"] - r["truth_kg"]) / r["truth_kg"]
                          if r["truth_kg"] else None)
        r["z"] = (r["mass_kg"] - r["truth_kg"]) / r["mass_std"]
    write_result("real_ur10e", {"import_s": import_s, "rows": rows,
                                "identify_50s_one_thread_s": times,
                                "identify_50s_one_thread_cpu_s": cpu,
                                "torque_constants": AUTHORS_GAINS})
    lines = [
        "## A real UR10e, joint currents only (`real_ur10e.py`)",
        "",
        "Real recordings (`../shared/reference/real_ur10e/`, not in the project), imported",
        "with `--torque-constants` the dataset authors' drive gains or `controller` (the",
        "controller's own, fitted from its target current and target moment);",
        "`urdf/ur10e.urdf`, `base` -> `tool0`. Payload 2.805 kg (mass only known). *z* =",
        "error / reported std (target |z| < 3). Without a reference the std carries 10 % per",
        "drive gain for given constants (`DEFAULT_GAIN_STD`), 5 % for the controller's",
        "(`CONTROLLER_GAIN_STD`); with one, the gains of the joints that the known mass's",
        "weight loads are calibrated on the loaded / unloaded difference first. The reference",
        "here is the other half of the same pair (same day, same motion's kind): the only",
        "loaded recording in these files; the halves are 11-12 s each.",
        "",
        "| case | mass kg | std kg | error | z | gains calibrated (true/recorded) | time s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        err = "–" if r["error_pct"] is None else f"{r['error_pct']:+.1f} %"
        if r["truth_kg"] == 0:
            err = f"{1000 * r['mass_kg']:+.0f} g"
        scale = r["calibrated"].get("scale", {})
        gains = ", ".join(f"J{j} {v:.3f}" for j, v in scale.items()) or "–"
        lines.append(f"| {r['case']} | {r['mass_kg']:.3f} | {r['mass_std']:.3f} | {err} | "
                     f"{r['z']:+.2f} | {gains} | {r['time_s']:.1f} |")
    shipped = [r for r in rows if not r.get("ablation")]
    worst = max(abs(r["z"]) for r in shipped)
    lines += ["", f"Largest |z| over the {len(shipped)} identifications as shipped (the "
              f"ablation rows left out): {worst:.2f}. Import of "
              f"{4 + len(runs)} recordings: {import_s:.1f} s. Each identify includes reading "
              "the files and the calibration (times on a shared 2-core machine). The whole "
              "identify of the 50 s run (5,000 samples at 100 Hz) against the 40 s one, one "
              f"thread: median {times[1]:.2f} s, worst {times[2]:.2f} s of 3 wall clock; CPU "
              f"time of the process median {cpu[1]:.2f} s, worst {cpu[2]:.2f} s (what the other "
              "load does not inflate; target 2 s)."]
    update_readme("real_ur10e", "\n".join(lines))
    print("\n".join(lines))
    print(json.dumps({"worst_abs_z": worst}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
