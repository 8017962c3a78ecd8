"""Identification accuracy and speed over a set of payloads (the identification issue's table).

    .venv/bin/python benchmarks/identification.py [--duration 20] [--repeats 7]

For each payload: one ``excitation`` recording of ``--duration`` seconds (at most 20 s, as
the issue asks) plus one gripper-only calibration recording with the same noise model and
plant, repeated for ``--trials`` independent seeds under ``realistic`` noise (a single
noisy recording is one draw of a noise-limited error: over five seeds the 1 kg cube's
inertia error spread from 7 % to 12 %), on the nominal plant and on a perturbed unit
(``--plant-seed``): the estimators are given only the nominal URDF. Errors against the
metadata's ground truth: mass [%], centre of mass [mm], inertia about the centre of mass
(relative Frobenius norm) [%].
Solve time: median wall time on one thread of identifying one 20 s recording (regressor +
OLS with offsets, the preprocessing included), measured separately.

Preprocessing: parallel filtering (the default: regressor columns and measurements through
the same 10 Hz zero-phase low-pass); the F/T route is also run with the older
filtered-signals preprocessing (``filtering="signals"``) for comparison. ``z_max``: the
largest |estimate - truth| / reported std over the 10 parameters, a check of the std.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

from torch_payload.datasets import read_dataset
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.identify import identify_payload

PAYLOADS = {
    "box 0.2 kg 5 cm": "box:mass=0.2,size=0.05x0.05x0.05",
    "box 1.0 kg 10 cm": "box:mass=1.0,size=0.1x0.1x0.1",
    "box 2.5 kg 15 cm off-centre": "box:mass=2.5,size=0.15x0.1x0.15,offset=0.03,-0.02,0.04",
    "cylinder 1.5 kg off-centre": "cylinder:mass=1.5,radius=0.05,length=0.2,offset=-0.02,0.03,0.05",
    "cylinder 4.5 kg": "cylinder:mass=4.5,radius=0.06,length=0.25",
}
#: the issue's targets: (noise, source) -> (mass %, com mm, inertia % or None); the
#: realistic F/T inertia target applies to payloads of at least 1 kg and 10 cm
TARGETS = {("none", "wrench"): (0.1, 0.5, 2.0), ("realistic", "wrench"): (1.0, 2.0, 10.0),
           ("realistic", "effort"): (3.0, 10.0, None)}
BIG = {"box 1.0 kg 10 cm", "box 2.5 kg 15 cm off-centre", "cylinder 1.5 kg off-centre",
       "cylinder 4.5 kg"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--plant-seed", type=int, default=1)
    p.add_argument("--trials", type=int, default=5,
                   help="independent recordings per payload under realistic noise (other "
                        "seeds; trial 0 uses --seed); the table gives their median and worst")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)

        def record(name: str, payload: str, noise: str, seed: int,
                   plant: str = "nominal") -> Path:
            out = root / f"{name}-{noise}-{plant}.parquet"
            generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=seed,
                                              payload=payload, noise=noise,
                                              excitation_duration=args.duration,
                                              plant=plant, plant_seed=args.plant_seed),
                             out, progress=False)
            return out

        for plant, noise, trial in [("nominal", "none", 0)] + [
                (plant, "realistic", trial) for plant in ("nominal", "perturbed")
                for trial in range(args.trials)]:
            base = args.seed + 100 * trial
            cal = record("calibration", "none", noise, base, plant)
            for k, (name, spec) in enumerate(PAYLOADS.items()):
                data = record(f"p{k}", spec, noise, base + 1 + k, plant)
                for source in ("wrench", "effort", "effort+links", "wrench+signals",
                               "effort+links+signals"):
                    for method in ("ols", "consistent"):
                        ident = identify_payload(
                            data, calibration=cal, source=source.split("+")[0], method=method,
                            calibrate_links="+links" in source,
                            filtering="signals" if source.endswith("+signals") else "regressor",
                            # the URDF route's variants (the calibrated model, the default
                            # for the perturbed unit's currents, has none of them:
                            # perturbed_reference.py measures it on the same kind of unit)
                            effort_model="urdf",
                            allow_uncertain_gains=True)  # the estimate, also where refused
                        err = ident.errors()
                        assert err is not None and ident.truth is not None
                        z = ((ident.parameters.phi - ident.truth.phi).abs()
                             / ident.result.std[:10])
                        err["z_max"] = float(z.max())
                        target = TARGETS.get((noise, source.split("+")[0]))
                        meets = _meets(target, err, noise, name)
                        rows.append({"payload": name, "spec": spec, "noise": noise,
                                     "plant": plant, "trial": trial, "seed": base + 1 + k,
                                     "source": source, "method": method, **err,
                                     "condition_number": ident.result.condition_number,
                                     "consistent": ident.result.physically_consistent,
                                     "target": target, "meets_target": meets})
                        print(f"{trial} {plant:<9} {noise:<9} {source:<6} {method:<10} {name:<28} "
                              f"mass {err['mass_error_pct']:7.3f} %  com "
                              f"{err['com_error_mm']:6.2f} mm  inertia "
                              f"{err['inertia_error_pct']:8.2f} %  target met: {meets}",
                              flush=True)
        # speed: one 20 s recording, identified on its own (effective body)
        data = read_dataset(record("speed", PAYLOADS["box 1.0 kg 10 cm"], "realistic", 1))
        identify_payload(data)  # warm-up (torch's forward-AD set-up, imports)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            identify_payload(data)
            times.append(time.perf_counter() - t0)
        solve_times = []
        for _ in range(args.repeats):
            solve_times.append(identify_payload(data).solve_time_s)
    median = statistics.median(times)
    result = {"duration_s": args.duration, "rows": rows, "trials": args.trials,
              "summary": _summary(rows),
              "identify_20s_median_s": median, "identify_20s_all_s": times,
              "regressor_and_solve_median_s": statistics.median(solve_times),
              "speed_target_s": 0.05, "speed_meets_target": median < 0.05,
              "plant_seed": args.plant_seed}
    out = write_result("identification", result)
    update_readme("identification", _table(result))
    print(f"identify one {args.duration:g} s recording (1 thread): median {1e3 * median:.0f} ms "
          f"(regressor + solve {1e3 * statistics.median(solve_times):.0f} ms; target 50 ms) "
          f"-> {out}")


def _meets(target: tuple[float, float, float | None] | None, err: dict[str, float],
           noise: str, name: str) -> bool | None:
    if target is None:
        return None
    ok = err["mass_error_pct"] < target[0] and err["com_error_mm"] < target[1]
    if target[2] is not None and (noise == "none" or name in BIG):
        ok = ok and err["inertia_error_pct"] < target[2]
    return ok


METRICS = ("mass_error_pct", "com_error_mm", "inertia_error_pct", "z_max")


def _summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median and worst over the trials of each (payload, plant, noise, source, method); the
    target verdict on the medians."""
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["payload"], r["plant"], r["noise"], r["source"], r["method"]),
                          []).append(r)
    out = []
    for (name, plant, noise, source, method), rs in groups.items():
        med = {m: statistics.median(r[m] for r in rs) for m in METRICS}
        worst = {m: max(r[m] for r in rs) for m in METRICS}
        target = TARGETS.get((noise, source.split("+")[0]))
        out.append({"payload": name, "plant": plant, "noise": noise, "source": source,
                    "method": method, "trials": len(rs), "median": med, "worst": worst,
                    "target": target, "meets_target_median": _meets(target, med, noise, name),
                    "trials_meeting": sum(bool(r["meets_target"]) for r in rs)})
    return out


def _table(result: dict[str, Any]) -> str:
    rows = {(r["payload"], r["plant"], r["noise"], r["source"], r["method"]): r
            for r in result["summary"]}
    n = result["trials"]
    out = [f"## Identification (`identification.py`, {result['duration_s']:g} s excitation + "
           "gripper-only calibration)", "",
           "Errors against ground truth: mass %, centre of mass mm, inertia about the centre "
           "of mass (relative Frobenius) %. Under `realistic` noise each payload was identified "
           f"from {n} independent recordings (other seeds, each with its own calibration "
           "recording): the cells are the **median** of the trials, the inertia column also "
           "the worst; noise `none` is one trial (exact). The target verdict is on the "
           "medians, with the number of trials that met it. "
           "Preprocessing: parallel filtering (regressor "
           "columns and measurements through the same 10 Hz zero-phase low-pass); the column "
           "'filtered signals' is the older preprocessing (low-pass q, qd, wrench, then "
           "differentiate qd), for comparison: exact data stay exact only with parallel "
           "filtering, while under `realistic` noise the older one gives a slightly smaller F/T "
           "inertia error in most rows; parallel filtering is the default for the noise-free "
           "exactness and for the effort route (compare the last two efforts columns). F/T "
           "z max: the median over "
           "the trials of each trial's largest |error| / reported std over the 10 parameters, "
           "and the worst trial's (Newey–West std for the filtered residuals; on noise-free "
           "data errors and std are both at rounding level, ~1e-10, and z says nothing). "
           "F/T: wrench source, OLS with F/T offsets, "
           "calibration and payload in one problem. Efforts: effort-only source (the URDF's "
           "rigid-body model + friction identified from both recordings); efforts + links: also "
           "corrections to the links' identifiable inertial parameters. The perturbed "
           f"unit is `--plant perturbed --plant-seed {result['plant_seed']}`; the estimators "
           "know only the nominal URDF. A target cell is marked **miss** where it is not met.",
           "",
           "| payload | plant | noise | F/T mass % | F/T com mm | F/T inertia % median / worst "
           "| F/T z max median / worst | F/T inertia %, filtered signals | efforts mass % "
           "| efforts com mm "
           "| efforts + links mass % | efforts + links com mm | efforts + links mass % / com "
           "mm, filtered signals | targets (trials meeting) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for plant, noise in (("nominal", "none"), ("nominal", "realistic"),
                         ("perturbed", "realistic")):
        for name in PAYLOADS:
            w = rows[(name, plant, noise, "wrench", "ols")]
            e = rows[(name, plant, noise, "effort", "ols")]
            el = rows[(name, plant, noise, "effort+links", "ols")]
            ws = rows[(name, plant, noise, "wrench+signals", "ols")]
            els = rows[(name, plant, noise, "effort+links+signals", "ols")]["median"]
            verdict = []
            for r, label in ((w, "F/T"), (e, "efforts"), (el, "efforts+links")):
                if r["meets_target_median"] is not None:
                    verdict.append(f"{label} {'met' if r['meets_target_median'] else '**miss**'}"
                                   f" ({r['trials_meeting']}/{r['trials']})")
            wm, em, elm = w["median"], e["median"], el["median"]
            out.append(f"| {name} | {plant} | {noise} | {wm['mass_error_pct']:.3f} | "
                       f"{wm['com_error_mm']:.2f} | {wm['inertia_error_pct']:.2f} / "
                       f"{w['worst']['inertia_error_pct']:.2f} | "
                       f"{wm['z_max']:.1f} / {w['worst']['z_max']:.1f} | "
                       f"{ws['median']['inertia_error_pct']:.2f} | "
                       f"{em['mass_error_pct']:.3f} | {em['com_error_mm']:.2f} | "
                       f"{elm['mass_error_pct']:.3f} | {elm['com_error_mm']:.2f} | "
                       f"{els['mass_error_pct']:.3f} / {els['com_error_mm']:.2f} | "
                       f"{', '.join(verdict) or '-'} |")
    out += ["", "Targets: noise `none`, F/T: mass < 0.1 %, com < 0.5 mm, inertia < 2 %. "
            "`realistic`, F/T: mass < 1 %, com < 2 mm, inertia < 10 % (inertia for payloads "
            ">= 1 kg and 10 cm). `realistic`, efforts: mass < 3 %, com < 10 mm. The targets are "
            "applied to the perturbed unit too. Efforts-only inertia has no target. The "
            "effort route's misses on the perturbed unit come from its motor gain error (see "
            "the ablation below).", "",
            f"Speed: identifying one {result['duration_s']:g} s recording at 125 Hz (filtering, "
            "kinematics, regressor, OLS with offsets) took "
            f"**{1e3 * result['identify_20s_median_s']:.0f} ms** median on one thread (target "
            f"50 ms: **{'met' if result['speed_meets_target'] else 'not met'}**)."]
    return "\n".join(out)


if __name__ == "__main__":
    main()
