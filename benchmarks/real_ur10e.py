"""The effort-only route on a real UR10e (joint currents, known 2.805 kg payload).

    .venv/bin/python benchmarks/real_ur10e.py [--part all|shipped|ablation]  # ~4-6 min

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
- the calibration from another day and motion: the pair's loaded run (whole, and each
  half with the other as reference) identified with each payload-free run as its
  calibration instead of its unloaded twin, the closest these files come to a recording
  of another day;
- the joint-by-joint runs (one joint swept at a time): as the data (truth 0) and as the
  loaded run's calibration, where the route must refuse what such a motion cannot do;
- the honesty of the std on payload-free recordings: each unloaded excitation run
  identified against the next one as calibration must give a mass of 0 within its std;
- the time of each ``identify``;
- with ``--part ablation`` (or ``all``, the default), the ablation of two effects of the
  real recordings: the lag of the joint currents behind the motion
  (:func:`torch_payload.usecases.effort_delay.estimate_effort_delay` on each recording,
  and the mass with the efforts shifted back by it) and the sampling jitter (the recorded
  clock against a uniform one, and linear against cubic resampling onto the grid).

The torque constants are the dataset authors' identified drive gains (their README), what a
user of these files would pass.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

from torch_payload.usecases.effort_calibrated import EFFORT_MODELS

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "reference" / "real_ur10e"
#: The dataset authors' identified drive gains [N m/A] (real_ur10e/README.md).
AUTHORS_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)
MASS_KG = 2.805
#: The shifts of the currents [s] whose effect on the route's residual and on the mass the
#: ablation measures (a positive shift undoes a lag of the currents behind the motion).
LAG_SCAN_S = (-0.02, -0.01, -0.005, 0.0, 0.005, 0.01, 0.02)
#: The simulated perturbed units (no lag) on which the lag estimate's bias is measured.
SIM_UNITS = (1, 2, 3)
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


def _identify(data: Path, cal: Path, effort_model: str = "urdf", **kw: Any) -> dict[str, Any]:
    """One identify as the command runs it (``effort_model``: the ablation measures the
    ``urdf`` route's effects); where it refuses (the uncalibrated gains too uncertain for
    the mass), the refusal and the estimate it would have given (``allow_uncertain_gains``)
    both."""
    kw["effort_model"] = effort_model
    from torch_payload.usecases.identify import identify_payload

    t0, c0 = time.perf_counter(), time.process_time()
    refused = None
    try:
        r = identify_payload(data, calibration=cal, source="effort", robot=ROOT / "urdf" /
                             "ur10e.urdf", base_frame="base", sensor_frame="tool0", **kw)
    except ValueError as err:
        if "--allow-uncertain-gains" not in str(err):
            raise  # (only the gains' refusal has an estimate behind it)
        refused = str(err)
        r = identify_payload(data, calibration=cal, source="effort", robot=ROOT / "urdf" /
                             "ur10e.urdf", base_frame="base", sensor_frame="tool0",
                             allow_uncertain_gains=True, **kw)
    d = r.to_dict()
    return {"mass_kg": d["mass_kg"], "mass_std": d["std"][0], "com_m": d["com_m"],
            "calibrated": d["calibrated"], "notes": d["notes"],
            "residual_rms": d.get("fit_quality", {}).get("residual_rms"), "refused": refused,
            "time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def _online(data: Path, cal: Path, model: str, case: str, *, per_sample: bool = True
            ) -> dict[str, Any]:
    """``identify-online --source effort --effort-model model`` over ``data``, driven
    per sample as a controller would (``per_sample``: the step timed whole; else the
    vectorised run, the same estimates)."""
    from torch_payload.usecases.online import run_online

    run = run_online(data, calibration=cal, source="effort", effort_model=model,
                     per_sample=per_sample, robot=ROOT / "urdf" / "ur10e.urdf", base_frame="base",
                     sensor_frame="tool0")
    m, s = float(run.final.mass), float(run.std[-1, 0])
    return {"case": case, "model": model, "mass_kg": m, "mass_std": s,
            "error_pct": 100 * (m / MASS_KG - 1), "z": (m - MASS_KG) / s,
            "step_us": run.update_us_median}


def _fresh_identify(data: Path, cal: Path, model: str) -> dict[str, float]:
    """The first ``identify_payload`` of a new interpreter, one thread, after the package's
    import: wall and CPU seconds."""
    import subprocess

    code = (
        "import sys, time, torch\n"
        "torch.set_num_threads(1)\n"
        "from torch_payload.usecases.identify import identify_payload\n"
        "t, c = time.perf_counter(), time.process_time()\n"
        "identify_payload(sys.argv[1], calibration=sys.argv[2], source='effort', "
        "robot=sys.argv[3], base_frame='base', sensor_frame='tool0', "
        "effort_model=sys.argv[4], allow_uncertain_gains=True)\n"
        "print(time.perf_counter() - t, time.process_time() - c)\n")
    out = subprocess.run([sys.executable, "-c", code, str(data), str(cal),
                          str(ROOT / "urdf" / "ur10e.urdf"), model],
                         capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    wall, cpu = map(float, out.stdout.split()[-2:])
    return {"wall_s": wall, "cpu_s": cpu}


def _calibrated_ablation(add: Any, rows: list[dict[str, Any]], load: Path,
                         unload: Path) -> None:
    """The calibrated model's real effects, each left out on the pair (authors'
    constants; rows marked ``ablation``): the gains from the arm's weight (``--gain-std
    0``: the constants kept for the payload), the payload's share of the load-dependent
    friction (``effort_calibrated.LOAD_FRICTION``) and the change of that friction fitted
    beside the payload (``FRICTION_CHANGE``)."""
    import torch_payload.usecases.effort_calibrated as ec

    add("pair, authors', the same with the constants kept (no gains from the weight)",
        MASS_KG, load, unload, gain_std=0.0)
    rows[-1]["ablation"] = True
    for flag, what in (("LOAD_FRICTION", "the payload's load-dependent friction"),
                       ("FRICTION_CHANGE", "the friction change fitted beside it")):
        setattr(ec, flag, False)
        add(f"pair, authors', the same without {what}", MASS_KG, load, unload)
        rows[-1]["ablation"] = True
        setattr(ec, flag, True)


def _shipped() -> dict[str, Any]:
    """The route as shipped: the pair, the halves with a reference, the payload-free runs,
    the time; writes its README block and returns its part of the result."""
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
        la, lb, ua, ub = _halves(load, unload, tmp)
        lca, lcb, uca, ucb = _halves(load_c, unload_c, tmp)
        for model in EFFORT_MODELS:
            def add(case: str, truth: float, data: Path, cal: Path, model: str = model,
                    **kw: Any) -> None:
                rows.append({"case": case, "model": model, "truth_kg": truth,
                             **_identify(data, cal, effort_model=model, **kw)})

            add("pair, authors' constants, no reference", MASS_KG, load, unload)
            if model == "calibrated":
                _calibrated_ablation(add, rows, load, unload)
            add("pair, controller's constants, no reference", MASS_KG, load_c, unload_c)
            for name, (dat, cal, ref, refcal, datc, calc) in {
                "half B": (lb, ub, la, ua, lcb, ucb),
                "half A": (la, ua, lb, ub, lca, uca),
            }.items():
                add(f"{name}, authors' constants, reference = the other half", MASS_KG,
                    dat, cal, reference=ref, reference_mass=MASS_KG,
                    reference_calibration=refcal)
                if model == "urdf":
                    import torch_payload.usecases.drive_gains as dg

                    dg.LOAD_FRICTION = False
                    add(f"{name}, the same without the load-dependent friction", MASS_KG,
                        dat, cal, reference=ref, reference_mass=MASS_KG,
                        reference_calibration=refcal)
                    rows[-1]["ablation"] = True
                    dg.LOAD_FRICTION = True
                add(f"{name}, authors' constants, no reference", MASS_KG, dat, cal)
                add(f"{name}, controller's constants, no reference", MASS_KG, datc, calc)
            for a, b in itertools.pairwise(runs):
                add(f"payload-free, controller's: {b.stem[3:]} vs {a.stem[3:]}", 0.0, b, a)
        # the calibration from another day and motion (each payload-free run in turn), as a
        # recording of another day would be identified; the calibrated model (the default)
        cross = _cross_day(runs, tmp, load, load_c, la, lb, ua, ub)
        jointwise = _jointwise(tmp, load, runs[-1])
        # identify-online --source effort on the pair, both models, both constants
        online = [_online(dat, cal, model, label)
                  for label, (dat, cal) in (("authors' constants", (load, unload)),
                                            ("controller's constants", (load_c, unload_c)))
                  for model in EFFORT_MODELS]
        # the timing: the whole identify of a 50 s, 100 Hz recording (with its 40 s
        # calibration) on one thread, files read and everything; median of 3
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        long_run = next(r for r in runs if "50sec" in r.stem)
        prev = next(r for r in runs if "40sec" in r.stem)
        times: dict[str, list[float]] = {}
        cpu: dict[str, list[float]] = {}
        for model in EFFORT_MODELS:
            timed = [_identify(long_run, prev, effort_model=model) for _ in range(3)]
            times[model] = sorted(t["time_s"] for t in timed)
            cpu[model] = sorted(t["cpu_s"] for t in timed)
        torch.set_num_threads(threads)
        # ... and the first call of a fresh process (the package imported before the clock:
        # what one `torch-payload identify` spends beyond Python's and torch's start)
        fresh = {m: _fresh_identify(long_run, prev, m) for m in EFFORT_MODELS}
    for r in rows:
        r["error_pct"] = (100 * (r["mass_kg"] - r["truth_kg"]) / r["truth_kg"]
                          if r["truth_kg"] else None)
        r["z"] = (r["mass_kg"] - r["truth_kg"]) / r["mass_std"]
    result = {"import_s": import_s, "rows": rows, "online": online, "cross_day": cross,
              "jointwise": jointwise,
              "identify_50s_one_thread_s": times,
              "identify_50s_one_thread_cpu_s": cpu, "identify_50s_fresh_process": fresh,
              "torque_constants": AUTHORS_GAINS}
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
        "loaded recording in these files; the halves are 11-12 s each. *Model*: `identify",
        "--effort-model` (`urdf`: friction, link corrections and payload in one solve over",
        "both recordings, the gains as given; `calibrated`: the robot alone calibrated on the",
        "unloaded recording first, the gains of the joints that carry the arm from its own",
        "weight, then the payload isolated through it, `usecases/effort_calibrated.py`).",
        "",
        "| case | model | mass kg | std kg | error | z | gains (reference: true/recorded; "
        "else the weight's: recorded/URDF) | time s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        err = "–" if r["error_pct"] is None else f"{r['error_pct']:+.1f} %"
        if r["truth_kg"] == 0:
            err = f"{1000 * r['mass_kg']:+.0f} g"
        cal = r["calibrated"]
        gains = ", ".join(f"J{j} {v:.3f}" for j, v in cal.get("scale", {}).items())
        used = {j: v for j, v in cal.get("gain", {}).items()
                if abs(cal.get("payload_gain", {}).get(j, 1.0) - 1.0) > 0}
        if used:
            gains += ("; " if gains else "") + "weight: " + ", ".join(
                f"J{j} {v:.3f}" for j, v in used.items())
        case = r["case"] + (" (**refused** by default: gains too uncertain; estimate with "
                            "`--allow-uncertain-gains`)" if r.get("refused") else "")
        lines.append(f"| {case} | {r['model']} | {r['mass_kg']:.3f} | {r['mass_std']:.3f} | "
                     f"{err} | {r['z']:+.2f} | {gains or '–'} | {r['time_s']:.1f} |")
    shipped = [r for r in rows if not r.get("ablation")]
    worst = {m: max(abs(r["z"]) for r in shipped if r["model"] == m) for m in EFFORT_MODELS}
    for m in EFFORT_MODELS:
        noref = [r for r in shipped if "no reference" in r["case"] and r["model"] == m]
        answered = [r for r in noref if not r.get("refused")]
        ref = [r for r in shipped if "reference =" in r["case"] and r["model"] == m]
        lines += ["", f"`{m}`: without a reference (issue 14: mass within 5 %, or a refusal "
                  f"that says what is missing) {len(noref) - len(answered)} of {len(noref)} "
                  f"refused, the answered ones within "
                  f"{max((abs(r['error_pct']) for r in answered), default=float('nan')):.1f} %"
                  f"; with a reference (target 2 %) within "
                  f"{max(abs(r['error_pct']) for r in ref):.1f} %; largest |z| over its "
                  f"{sum(r['model'] == m for r in shipped)} identifications as shipped (the "
                  f"ablation rows left out) {worst[m]:.2f}; the whole identify of the 50 s run "
                  f"(5,000 samples at 100 Hz) against the 40 s one, one thread, median "
                  f"{times[m][1]:.2f} s, worst {times[m][2]:.2f} s of 3 wall clock, CPU time "
                  f"of the process median {cpu[m][1]:.2f} s, worst {cpu[m][2]:.2f} s; "
                  f"the first call of a fresh process {fresh[m]['wall_s']:.2f} s wall, "
                  f"{fresh[m]['cpu_s']:.2f} s CPU (target 2 s)."]
    lines += _cross_day_lines(cross)
    lines += _jointwise_lines(jointwise)
    lines += ["", "`identify-online --source effort` over the pair (the recursive estimator "
              "sample by sample, causal filtering; its final estimate):", "",
              "| constants | model | final mass kg | std kg | error | z | step us (median) |",
              "|---|---|---|---|---|---|---|"]
    for o in online:
        lines.append(f"| {o['case']} | {o['model']} | {o['mass_kg']:.3f} | "
                     f"{o['mass_std']:.3f} | {o['error_pct']:+.1f} % | {o['z']:+.2f} | "
                     f"{o['step_us']:.0f} |")
    lines += ["", f"Import of {4 + len(runs)} recordings: {import_s:.1f} s. Each identify "
              "includes reading the files and the calibration (times on a shared 2-core "
              "machine; the CPU time is what the other load does not inflate)."]
    update_readme("real_ur10e", "\n".join(lines))
    print("\n".join(lines))
    print(json.dumps({"worst_abs_z": worst}))
    return result


#: The cases of :func:`_cross_day`: (label, data, reference half, its unloaded twin, the
#: constants), the data and reference keys of its ``halves``.
CROSS_CASES = (("no reference, authors'", "load", None, None, None),
               ("no reference, controller's", "load", None, None, "controller"),
               ("half B, reference = half A", "lb", "la", "ua", None),
               ("half A, reference = half B", "la", "lb", "ub", None))


#: ... and ``identify-online --source effort`` over the whole loaded run (its final
#: estimate), with either constants.
ONLINE_CASES = ("online, authors'", "online, controller's")


def _cross_day(runs: list[Path], tmp: Path, load: Path, load_c: Path, la: Path, lb: Path,
               ua: Path, ub: Path) -> list[dict[str, Any]]:
    """The pair's loaded run (whole, and each half with the other as the reference, its
    own unloaded half as the reference's calibration) identified with each payload-free
    run of another day as the calibration (``calibrated`` model): what a user does with a
    recording of a day whose unloaded twin they do not have. The authors' constants
    (imported again for these runs) except where the case says the controller's."""
    data = {"load": load, "la": la, "lb": lb, "ua": ua, "ub": ub}
    out = []
    for run in runs:  # imported with the controller's constants
        csv = SHARED / "unloaded" / f"{run.stem}.csv"
        authors = _import(csv, tmp / f"{run.stem}_authors.parquet")
        for label, dat, ref, refcal, constants in CROSS_CASES:
            cal, d = (run, load_c) if constants else (authors, data[dat])
            kw = ({"reference": data[ref], "reference_mass": MASS_KG,
                   "reference_calibration": data[refcal]}
                  if ref is not None and refcal is not None else {})
            r = _identify(d, cal, effort_model="calibrated", **kw)
            err = 100 * (r["mass_kg"] - MASS_KG) / MASS_KG
            out.append({"calibration": run.stem, "case": label, "mass_kg": r["mass_kg"],
                        "mass_std": r["mass_std"], "error_pct": err,
                        "z": (r["mass_kg"] - MASS_KG) / r["mass_std"],
                        "refused": r["refused"], "time_s": r["time_s"]})
        for label, d, cal in ((ONLINE_CASES[0], load, authors), (ONLINE_CASES[1], load_c, run)):
            o = _online(d, cal, "calibrated", label, per_sample=False)
            out.append({"calibration": run.stem, "case": label, "mass_kg": o["mass_kg"],
                        "mass_std": o["mass_std"], "error_pct": o["error_pct"], "z": o["z"],
                        "refused": None})
    return out


def _cross_day_lines(cross: list[dict[str, Any]]) -> list[str]:
    """The README lines of :func:`_cross_day`: a table, error (z) per case, and a summary."""
    labels = [c[0] for c in CROSS_CASES] + list(ONLINE_CASES)
    lines = ["", "The loaded run with the calibration from another day and motion (each "
             "payload-free run in turn, `--calibration RUN`; the `calibrated` model; with a "
             "reference, the other half of the pair is the reference and its unloaded half "
             "its `--reference-calibration`): error (z) against 2.805 kg.", "",
             "| calibration | " + " | ".join(labels) + " |",
             "|---|" + "---|" * len(labels)]
    for run in dict.fromkeys(c["calibration"] for c in cross):
        cells = []
        for label in labels:
            r = next(c for c in cross if c["calibration"] == run and c["case"] == label)
            cells.append(("refused, " if r["refused"] else "")
                         + f"{r['error_pct']:+.1f} % ({r['z']:+.2f})")
        lines.append(f"| {run[3:]} | " + " | ".join(cells) + " |")
    noref = [c for c in cross if c["case"].startswith("no reference")]
    ref = [c for c in cross if c["case"].startswith("half")]
    online = [c for c in cross if c["case"] in ONLINE_CASES]

    def within(rs: list[dict[str, Any]], pct: float) -> int:
        return sum(abs(c["error_pct"]) < pct for c in rs)

    lines += ["", f"Without a reference {min(c['error_pct'] for c in noref):+.1f} ... "
              f"{max(c['error_pct'] for c in noref):+.1f} % ({within(noref, 5)} of "
              f"{len(noref)} within 5 %, {sum(bool(c['refused']) for c in noref)} refused); "
              f"with a reference {min(c['error_pct'] for c in ref):+.1f} ... "
              f"{max(c['error_pct'] for c in ref):+.1f} % ({within(ref, 2)} of {len(ref)} "
              f"within 2 %); online {min(c['error_pct'] for c in online):+.1f} ... "
              f"{max(c['error_pct'] for c in online):+.1f} % ({within(online, 5)} of "
              f"{len(online)} within 5 %); largest |z| {max(abs(c['z']) for c in cross):.2f}."]
    return lines


def _jointwise(tmp: Path, load: Path, excitation: Path) -> list[dict[str, Any]]:
    """The joint-by-joint runs (one joint swept at a time, the others held; the J5 and J6
    runs also move others; payload-free; the authors' constants, ``calibrated`` model) as
    the data against the longest excitation run as the calibration (truth 0), and as the
    calibration of the pair's loaded run (which moves every joint). Where the calibration
    is refused for what it does not cover, the estimate without that check beside it."""
    from unittest import mock

    from torch_payload.usecases.identify import identify_payload

    excitation = _import(SHARED / "unloaded" / f"{excitation.stem}.csv",
                         tmp / f"{excitation.stem}_authors.parquet")
    out = []
    for csv in sorted((SHARED / "jointwise").glob("*.csv")):
        run = _import(csv, tmp / f"{csv.stem}.parquet")
        row: dict[str, Any] = {"run": csv.stem}
        for key, data, cal in (("as_data", run, excitation), ("as_calibration", load, run)):
            try:
                r = identify_payload(data, calibration=cal, source="effort",
                                     robot=ROOT / "urdf" / "ur10e.urdf", base_frame="base",
                                     sensor_frame="tool0", effort_model="calibrated",
                                     allow_uncertain_gains=True).to_dict()
                row[key] = {"mass_kg": r["mass_kg"], "mass_std": r["std"][0],
                            "warnings": r.get("warnings", [])}
            except ValueError as err:
                row[key] = {"refused": str(err)}
                if key == "as_calibration":  # what the check keeps from the user
                    # (and the mass check, which such a calibration can trip in turn)
                    with mock.patch("torch_payload.usecases.identify."
                                    "check_calibration_covers"), \
                            mock.patch("torch_payload.usecases.identify."
                                       "_refuse_unidentified_mass"):
                        r = identify_payload(
                            data, calibration=cal, source="effort",
                            robot=ROOT / "urdf" / "ur10e.urdf", base_frame="base",
                            sensor_frame="tool0", effort_model="calibrated",
                            allow_uncertain_gains=True).to_dict()
                    row[key]["unchecked"] = {
                        "mass_kg": r["mass_kg"], "mass_std": r["std"][0],
                        "z": (r["mass_kg"] - MASS_KG) / r["std"][0]}
        out.append(row)
    return out


def _jointwise_lines(rows: list[dict[str, Any]]) -> list[str]:
    lines = ["", "The joint-by-joint runs (one joint swept at a time, the others held; the J5 "
             "and J6 runs move others too; payload-free; the authors' constants, "
             "`calibrated`): as the data with the 50 s excitation as the calibration (truth "
             "0 kg), and as the calibration of the pair's loaded run (truth 2.805 kg; it "
             "moves every joint), with the estimate that the refusal keeps back (the check "
             "switched off, z against 2.805 kg).", "",
             "| run | as the data: mass kg +- std | as the calibration of the loaded run |",
             "|---|---|---|"]

    def cell(r: dict[str, Any]) -> str:
        if "refused" in r:  # what it found, from its one line
            found = r["refused"].split(" found ", 1)[-1].split(": ")[0]
            out = "refused: " + found.split(" (the payload recording ")[0]
            if "unchecked" in r:
                u = r["unchecked"]
                out += (f" (without the check {u['mass_kg']:.3f} +- {u['mass_std']:.3f} kg, "
                        f"z {u['z']:+.2f})")
            return out
        return f"{r['mass_kg']:.3f} +- {r['mass_std']:.3f}"

    for r in rows:
        lines.append(f"| {r['run'][3:]} | {cell(r['as_data'])} | "
                     f"{cell(r['as_calibration'])} |")
    return lines


def _with_clock(csv: Path, out: Path, clock: str) -> Path:
    """``csv`` rewritten with another clock: ``uniform`` (the recorded t replaced by the
    median step times the row number: a log read without its time column), ``uniform_mean``
    (the same with the mean step) or ``cubic`` (resampled onto the median step's grid by a
    cubic spline on the recorded t, so that the import's own linear resampling is not
    used)."""
    import numpy as np

    a = np.loadtxt(csv, delimiter=",")
    t = a[:, 0]
    dt = np.diff(t)
    if clock == "uniform":
        a[:, 0] = t[0] + np.median(dt) * np.arange(len(a))
    elif clock == "uniform_mean":
        a[:, 0] = t[0] + np.mean(dt) * np.arange(len(a))
    elif clock == "cubic":
        from scipy.interpolate import CubicSpline

        step = float(np.median(dt))
        grid = t[0] + step * np.arange(int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1)
        a = np.column_stack((grid, CubicSpline(t, a[:, 1:], axis=0)(grid)))
    else:
        raise ValueError(clock)
    tmp = out.with_suffix(".tmp.csv")
    np.savetxt(tmp, a, delimiter=",", fmt="%.9g")
    tmp.replace(out)
    return out


#: The ablation's variant with the ripple columns in the effort route's solve.
RIPPLE_VARIANT = "as recorded, with ripple columns (harmonics 1-12 of 101 q, every joint)"


def _masses(load: Path, unload: Path, load_c: Path, unload_c: Path, tmp: Path
            ) -> dict[str, dict[str, Any]]:
    """The four identifications the ablation compares: the pair without a reference (both
    constants) and each half with the other half as the reference (authors' constants)."""
    la, lb, ua, ub = _halves(load, unload, tmp)
    return {
        "pair, authors', no reference": _identify(load, unload),
        "pair, controller's, no reference": _identify(load_c, unload_c),
        "half B, reference = half A": _identify(lb, ub, reference=la, reference_mass=MASS_KG,
                                               reference_calibration=ua),
        "half A, reference = half B": _identify(la, ua, reference=lb, reference_mass=MASS_KG,
                                               reference_calibration=ub),
    }


def _brief(est: Any) -> dict[str, Any]:
    """An :class:`~torch_payload.usecases.effort_delay.EffortDelay` without its residual
    curve (kept for the pair's estimate only, to keep the result file short)."""
    d: dict[str, Any] = est.to_dict()
    return {k: v for k, v in d.items() if k not in ("candidates_s", "rss")}


def _ablation() -> dict[str, Any]:
    """The lag of the currents and the sampling jitter of the real recordings, each effect's
    size on the mass; writes its README block and returns its part of the result."""
    import numpy as np

    from torch_payload.datasets import read_dataset, write_dataset
    from torch_payload.usecases.effort_delay import (
        REVERSAL_VELOCITY,
        estimate_effort_delay,
        shift_effort,
    )

    robot = {"robot": ROOT / "urdf" / "ur10e.urdf", "base_frame": "base",
             "sensor_frame": "tool0"}
    pair = SHARED / "pair_2805g"
    names = {"load": "ur-20_01_31-load.csv", "unload": "ur-20_01_31-unload.csv"}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        t0 = time.perf_counter()
        base = {f"{k}{c}": _import(pair / v, tmp / f"{k}{c}.parquet",
                                   "controller" if c else None)
                for k, v in names.items() for c in ("", "_c")}
        runs = [_import(p, tmp / f"{p.stem}.parquet", "controller")
                for p in sorted((SHARED / "unloaded").glob("*.csv"))]
        # the lag, recording by recording (controller's constants: a gain does not move it)
        delays = []
        for name, path in [("pair, unloaded", base["unload_c"]),
                           ("pair, loaded", base["load_c"])] + [(p.stem[3:], p) for p in runs]:
            c0 = time.process_time()
            est = estimate_effort_delay(path, **robot)  # type: ignore[arg-type]
            cpu = time.process_time() - c0
            every = estimate_effort_delay(path, reversal_velocity=0.0, **robot)  # type: ignore[arg-type]
            delays.append({"recording": name, **_brief(est), "cpu_s": cpu,
                           "all_rows": _brief(every)})
        pair_lag = estimate_effort_delay([base["load_c"], base["unload_c"]], **robot)  # type: ignore[arg-type]
        # what the same estimate says of simulated units that have no lag at all: the bias
        # that the effects its model lacks leave (UR5 perturbed units, realistic noise)
        sim_bias = []
        for seed in SIM_UNITS:
            out = tmp / f"sim{seed}.parquet"
            _cli("simulate", "--dataset", "excitation", "--trajectories", "1", "--seed",
                 str(seed), "--duration", "20", "--noise", "realistic", "--plant",
                 "perturbed", "--plant-seed", str(seed), "--out", str(out), "--quiet")
            est = estimate_effort_delay(out)
            sim_bias.append({"unit": seed, **_brief(est)})
        variants: dict[str, dict[str, dict[str, Any]]] = {}
        keys = ("load", "unload", "load_c", "unload_c")
        shifts = [(f"currents shifted by {1000 * lag:+.0f} ms", lag) for lag in LAG_SCAN_S]
        shifts.insert(LAG_SCAN_S.index(0.0), ("as recorded", 0.0))
        shifts.remove(("currents shifted by +0 ms", 0.0))
        shifts.append((f"shifted by the pair's estimated lag ({1000 * pair_lag.delay_s:+.1f} "
                       "ms)", pair_lag.delay_s))
        lag_of = dict(shifts)
        for label, lag in shifts:
            paths = {}
            for k in keys:
                ds = shift_effort(read_dataset(base[k]), lag)
                paths[k] = tmp / f"{k}_lag{len(variants)}.parquet"
                write_dataset(ds.frame, ds.metadata, paths[k])
            variants[label] = _masses(*(paths[k] for k in keys), tmp)
        steps = np.diff(np.loadtxt(pair / names["load"], delimiter=",", usecols=(0,)))
        for label, clock in (("uniform clock (t = row x median step 10 ms)", "uniform"),
                             ("uniform clock at the mean step "
                              f"({1000 * float(np.mean(steps)):.2f} ms)", "uniform_mean"),
                             ("recorded t, cubic instead of linear resampling", "cubic")):
            paths = {}
            for k in keys:
                csv = _with_clock(pair / names[k.removesuffix("_c")], tmp / f"{k}_{clock}.csv",
                                  clock)
                paths[k] = _import(csv, tmp / f"{k}_{clock}.parquet",
                                   "controller" if k.endswith("_c") else None)
            variants[label] = _masses(*(paths[k] for k in keys), tmp)
        # the torque ripple locked to the motor angle (real_ur10e_gp.py measured it on J2-J6)
        from torch_payload.usecases import identify as identify_mod

        identify_mod.RIPPLE = True
        try:
            variants[RIPPLE_VARIANT] = _masses(*(base[k] for k in keys), tmp)
        finally:
            identify_mod.RIPPLE = False
        wall = time.perf_counter() - t0
    dts = np.concatenate([np.diff(np.loadtxt(p, delimiter=",", usecols=(0,)))
                          for p in sorted(SHARED.glob("*/*.csv"))])
    jitter = {"files": len(list(SHARED.glob("*/*.csv"))), "steps": len(dts),
              "median_ms": 1000 * float(np.median(dts)), "mean_ms": 1000 * float(np.mean(dts)),
              "share_10ms": float(np.mean(np.abs(dts - 0.010) < 5e-4)),
              "share_12ms": float(np.mean(np.abs(dts - 0.012) < 5e-4)),
              "share_other": float(np.mean((np.abs(dts - 0.010) >= 5e-4)
                                           & (np.abs(dts - 0.012) >= 5e-4))),
              "max_ms": 1000 * float(dts.max()), "min_ms": 1000 * float(dts.min())}
    # whether the recorded t is the sampling instant: qd against the central difference of q
    # on the recorded t and on a uniform clock
    qd_err = {}
    for clock in ("recorded", "uniform"):
        errs = []
        for p in sorted(SHARED.glob("*/*.csv")):
            a = np.loadtxt(p, delimiter=",")
            t = a[:, 0] if clock == "recorded" else a[0, 0] + np.median(np.diff(a[:, 0])) * \
                np.arange(len(a))
            dq = (a[2:, 1:7] - a[:-2, 1:7]) / (t[2:] - t[:-2])[:, None]
            mid = a[1:-1, 7:13]
            moving = np.abs(mid) > 0.05
            errs.append(float(np.sqrt(np.mean((dq - mid)[moving] ** 2))))
        qd_err[clock] = float(np.median(errs))
    truth = MASS_KG
    ref = variants["as recorded"]
    lines = [
        "## A real UR10e: the current's lag and the sampling jitter (`real_ur10e.py`, "
        "ablation)",
        "",
        "The lag of the recorded currents behind the motion, per recording "
        "(`usecases.effort_delay.estimate_effort_delay`: the shift of the efforts that "
        "minimises the effort route's residual, links, friction, offsets and payload fitted; "
        "std Newey–West; controller's constants; positive = the current comes later):",
        "",
        "| recording | all rows: lag ms | lag ms | std ms | z | residual left | J1 | J2 | J3 |"
        " J4 | J5 | J6 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in delays:
        joints = " | ".join(f"{1000 * a:+.1f} +- {1000 * b:.1f}"
                            for a, b in zip(r["per_joint_s"], r["per_joint_std_s"], strict=True))
        a = r["all_rows"]
        lines.append(f"| {r['recording']} | {1000 * a['delay_s']:+.1f} +- "
                     f"{1000 * a['std_s']:.1f} | {1000 * r['delay_s']:+.1f} | "
                     f"{1000 * r['std_s']:.1f}"
                     f" | {r['z']:+.1f} | {100 * r['rss_ratio']:.1f} % | {joints} |")
    lag_ms = sorted(1000 * r["delay_s"] for r in delays)
    all_ms = sorted(1000 * r["all_rows"]["delay_s"] for r in delays)
    bias = ", ".join(f"unit {r['unit']} {1000 * r['delay_s']:+.1f} +- {1000 * r['std_s']:.1f}"
                     for r in sim_bias)
    lines += [
        "",
        f"*lag*: the rows near each joint's velocity reversals left out (below "
        f"{REVERSAL_VELOCITY:g} rad/s, and 0.2 s around); over the {len(delays)} "
        f"recordings median {float(np.median(lag_ms)):+.1f} ms, {lag_ms[0]:+.1f} to "
        f"{lag_ms[-1]:+.1f} ms (the pair's two recordings together "
        f"{1000 * pair_lag.delay_s:+.1f} +- {1000 * pair_lag.std_s:.1f} ms). *all rows*: "
        f"every row, as the effort route fits: median {float(np.median(all_ms)):+.1f} ms, "
        f"{all_ms[0]:+.1f} to {all_ms[-1]:+.1f} ms. Per-joint columns: the shift that "
        "minimises that joint's own residual (reversals left out), +- its std. The same "
        "estimate on simulated perturbed UR5 units that have no lag (20 s excitation, "
        f"realistic noise): {bias} ms.",
        "",
        f"Sampling: {jitter['steps']:,} steps in {jitter['files']} files, median "
        f"{jitter['median_ms']:.0f} ms, mean {jitter['mean_ms']:.2f} ms; "
        f"{100 * jitter['share_10ms']:.0f} % are 10 ms, {100 * jitter['share_12ms']:.0f} % "
        f"12 ms, {100 * jitter['share_other']:.2f} % other ({jitter['min_ms']:.0f} to "
        f"{jitter['max_ms']:.0f} ms). The recorded t is the sampling instant: the central "
        "difference of q on it matches the recorded qd to "
        f"{qd_err['recorded']:.4f} rad/s rms (median over the files, moving joints), on a "
        f"uniform clock to {qd_err['uniform']:.4f} rad/s. The import resamples onto the "
        "median step by linear interpolation on t.",
        "",
        "The payload's mass (2.805 kg) under each variant; in brackets the change against "
        "the recordings as imported. *Residual*: the effort route's own residual (pair, "
        "controller's constants, no reference; both recordings), the mean over the joints "
        "of its square against the recordings as imported:",
        "",
        "| variant | residual | " + " | ".join(ref) + " |",
        "|---|---|" + "---|" * len(ref),
    ]
    r0 = np.asarray(ref["pair, controller's, no reference"]["residual_rms"])
    for label, cases in variants.items():
        rr = np.asarray(cases["pair, controller's, no reference"]["residual_rms"])
        cells = [f"{float(np.mean((rr / r0) ** 2)):.4f}"]
        for case, r in cases.items():
            err = 100 * (r["mass_kg"] - truth) / truth
            delta = 100 * (r["mass_kg"] - ref[case]["mass_kg"]) / truth
            cells.append(f"{err:+.2f} %" + ("" if label == "as recorded"
                                            else f" ({delta:+.2f})"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    def moved(labels: list[str], cases: tuple[str, ...]) -> float:
        """The largest change of the mass [% of the truth] over these variants and cases."""
        return max(abs(100 * (variants[v][c]["mass_kg"] - ref[c]["mass_kg"]) / truth)
                   for v in labels for c in cases)

    pair_cases = tuple(c for c in ref if c.startswith("pair"))
    half_cases = tuple(c for c in ref if c.startswith("half"))
    near = [v for v, lag in lag_of.items() if v != "as recorded" and abs(lag) <= 0.0101]
    clocks = [v for v in variants if v.startswith(("uniform", "recorded t"))]
    best = min((v for v in lag_of), key=lambda v: float(np.mean(
        (np.asarray(variants[v]["pair, controller's, no reference"]["residual_rms"]) / r0) ** 2)))
    half_std = max(100 * ref[c]["mass_std"] / truth for c in half_cases)
    signs = {bool(np.median(lag_ms) > 0), bool(np.median(all_ms) > 0)}
    lines += [
        "",
        "What this says: the lag that the residual prefers "
        + ("changes sign with the rows fitted (all rows against the reversals left out), so "
           "a lag of the current reading is not told apart from friction at the velocity "
           "reversals: **a current lag is not confirmed** on these files"
           if len(signs) > 1 else "has one sign however the rows are chosen")
        + f". The route's own residual is lowest at the shift {lag_of[best] * 1000:+.0f} ms "
        f"of the scan ({best}). Shifts of up to 10 ms either way move the pair's mass by at "
        f"most {moved(near, pair_cases):.2f} % and a half's by at most "
        f"{moved(near, half_cases):.2f} % (a half's own std: up to {half_std:.1f} %). The "
        "jitter is real but the recorded t is the sampling instant, and the import uses it; "
        f"the clock variants move the pair's mass by at most {moved(clocks, pair_cases):.2f} "
        f"% and a half's by at most {moved(clocks, half_cases):.2f} %. Neither effect is "
        "drawn in the simulator's perturbed plant (`sim/plant.py`; its lag can be set, "
        "`effort_delay_s`). The torque ripple (`real_ur10e_gp.py`: 0.04-0.88 N m on J2-J6), "
        "fitted by the ripple columns (`usecases.identify.RIPPLE`, off by default), moves "
        f"the pair's mass by at most {moved([RIPPLE_VARIANT], pair_cases):.2f} % and a "
        f"half's by at most {moved([RIPPLE_VARIANT], half_cases):.2f} %: the halves' +-2 % "
        "is not the ripple. (Its residual column is in-sample, with 144 more unknowns; on "
        "runs they never saw, the same harmonics in the calibrated physics took 0.01-0.05 N "
        "m off J2-J6, `real_ur10e_gp.py`.)",
    ]
    lines += ["", f"Ablation wall time {wall:.0f} s (imports, {len(SIM_UNITS)} simulations, "
              f"{len(delays) + 1 + len(SIM_UNITS)} lag estimates, {4 * len(variants)} "
              "identifications; shared 2-core machine)."]
    update_readme("real_ur10e_ablation", "\n".join(lines))
    print("\n".join(lines))
    return {"delays": delays,
            "pair_delay": pair_lag.to_dict(), "simulated_units_without_lag": sim_bias,
            "jitter": jitter, "qd_vs_central_difference_rms": qd_err,
            "masses": {label: {case: {k: r[k] for k in ("mass_kg", "mass_std", "calibrated",
                                                         "residual_rms")}
                               for case, r in cases.items()}
                       for label, cases in variants.items()},
            "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", choices=("all", "shipped", "ablation"), default="all",
                        help="the route as shipped, the ablation of the current's lag and "
                        "the jitter, or both (default); a part not run keeps its numbers in "
                        "results/real_ur10e.json")
    args = parser.parse_args(argv)
    if not SHARED.is_dir():
        print(f"real_ur10e: {SHARED} is absent; nothing measured (the real recordings are "
              "not part of the project)")
        return 0
    from _common import RESULTS

    old = RESULTS / "real_ur10e.json"
    result: dict[str, Any] = json.loads(old.read_text()) if old.exists() else {}
    result.pop("machine", None)
    if args.part in ("all", "shipped"):
        result.update(_shipped())
    if args.part in ("all", "ablation"):
        result["ablation"] = _ablation()
    write_result("real_ur10e", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
