"""`torch-payload live --identify` on realistic sensors: the online estimators over the live
stream, on the F/T route and on the serial GP route's isolated wrench (issue 21).

    .venv/bin/python benchmarks/live_identify.py [--datasets cartesian cartesian_oc]
        [--plants nominal perturbed] [--no-readme]

For each dataset and plant (nominal; the perturbed unit of ``--plant-seed``): the models of
``live.py``'s row *calibrated prior on both (wrench_qd), parallel inputs* (the same
checkpoints in ``data/live_bench/ckpt``, trained here when missing exactly as ``live.py``
trains them: 5,000 rows of 100 ``--noise realistic`` trajectories, 256 inducing points, 30
epochs, the wrench model on data re-zeroed at rest), then
:func:`torch_payload.usecases.live.run_live` with ``identify=True``, what the command runs:
20 new trajectories (seed 7007) holding a 1 kg box, ``realistic`` noise, the F/T sensor
re-zeroed at each trajectory's starting rest (the offsets then known). Per route and online
estimator: the final mass error, the time from which it stays within 2 %, the centre of
mass error across gravity (a Cartesian path does not turn the sensor against gravity, so
along gravity it is not in the data; the notes say so) and the time from which it stays
within 5 mm, and the alarms of the change detector (all false: nothing changes). Beside
them the batch payload from each isolated wrench.

Results: ``results/live_identify.json`` and the ``live_identify`` block of the README.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result
from live import (
    DATA,
    PAYLOAD,
    PAYLOAD_NAME,
    TRAIN_SEED,
    VARIANTS,
    Setup,
    _generate,
    _inputs_label,
    _plant_args,
    _quiet,
    baseline_for,
    rezeroed,
    train_model,
)

VARIANT = "calibrated prior on both (wrench_qd)"
log = logging.getLogger("live_identify")


def models_for(dataset: str, plant: str, plant_seed: int, setup: Setup) -> tuple[Path, Path]:
    """The parallel-input calibrated models of ``live.py``'s realistic rows (its cache)."""
    from torch_payload.sim import RobotDescription

    robot = RobotDescription.load(None)
    _, phi_gripper = baseline_for(plant, plant_seed, robot.text, "rest", "realistic")
    tag = f"{dataset}_{plant}{plant_seed}_realistic"
    raw = _generate(DATA / f"train_{tag}_n{setup.train_trajectories}.parquet",
                    dataset=dataset, trajectories=setup.train_trajectories, seed=TRAIN_SEED,
                    noise="realistic", **_plant_args(plant, plant_seed))
    cfg = f"r{setup.rows}_m{setup.inducing}_e{setup.epochs}_{setup.inputs}"
    (ef, ep), (wf, wp) = VARIANTS[VARIANT]
    effort = DATA / "ckpt" / f"{tag}_effort_{ef}_{ep}_{cfg}.ckpt"
    wrench = DATA / "ckpt" / f"{tag}_rezeroed_wrench_{wf}_{wp}_{cfg}.ckpt"
    for kind, feats, prior, train, ckpt in (("effort", ef, ep, raw, effort),
                                            ("wrench", wf, wp, None, wrench)):
        if not (ckpt.exists() and ckpt.with_suffix(".json").exists()):
            train = train if train is not None else rezeroed(raw, phi_gripper)
            rec = train_model(kind, feats, prior, train, setup, ckpt, retrain=False)
            log.info("%s %s trained in %.0f s", tag, kind, rec["train_s"])
    return effort, wrench


def run_one(dataset: str, plant: str, plant_seed: int, setup: Setup) -> dict[str, Any]:
    from torch_payload.usecases.live import run_live

    effort, wrench = models_for(dataset, plant, plant_seed, setup)
    t0 = time.perf_counter()
    res = run_live(effort, wrench, dataset=dataset, trajectories=setup.live_trajectories,
                   seed=setup.live_seed, payload=PAYLOAD, noise="realistic", plant=plant,
                   plant_seed=plant_seed if plant != "nominal" else 0,
                   out_dir=DATA / "live_identify" / f"{dataset}_{plant}{plant_seed}",
                   progress=False, identify=True)
    wall = time.perf_counter() - t0
    row: dict[str, Any] = {"dataset": dataset, "plant": plant, "plant_seed": plant_seed,
                           "wall_s": wall, "online": {}, "batch": {}}
    for name, run in res.online.items():
        (seg,) = run.convergence
        row["online"][name] = {
            "final_mass_error_pct": seg["final_mass_error_pct"],
            "mass_2pct_s": seg["mass_2pct_s"],
            "final_com_error_mm": seg["final_com_error_mm"],
            "com_5mm_s": seg["com_5mm_s"],
            "final_com_across_gravity_error_mm": seg.get("final_com_across_gravity_error_mm"),
            "com_across_gravity_5mm_s": seg.get("com_across_gravity_5mm_s"),
            "alarms": len(run.alarms), "alarms_s": run.alarms,
            "duration_s": float(run.t[-1] - run.t[0]),
            "notes": run.notes}
    for name, entry in res.payload_identified.items():
        row["batch"][name] = {k: entry.get(k) for k in (
            "mass_error_pct", "com_across_gravity_error_mm", "com_error_mm", "identified")}
    print(f"{dataset:<13} {plant:<9} " + " | ".join(
        f"{name.split(',')[0][:22]}: mass {o['final_mass_error_pct']:.3f} %, 2 % after "
        f"{o['mass_2pct_s']} s, com across gravity "
        f"{o['final_com_across_gravity_error_mm']} mm, alarms {o['alarms']}"
        for name, o in row["online"].items()), flush=True)
    return row


def _s(v: float | None, fmt: str = ".2f") -> str:
    return "not reached" if v is None else f"{v:{fmt}}"


def markdown(result: dict[str, Any]) -> str:
    lines = [
        "## `live --identify` on realistic sensors (`live_identify.py`)",
        "",
        f"`run_live(..., identify=True)` (what `torch-payload live --identify` runs): the"
        f" models of `live.py`'s row *{VARIANT}, {_inputs_label(result['setup']['inputs'])}*"
        "; 20 new trajectories"
        f" (seed 7007) holding the {PAYLOAD_NAME}, `realistic` noise, the F/T sensor re-zeroed"
        " at each trajectory's starting rest (offsets known). Online RLS over the whole"
        " stream (155-240 s) on the F/T route (calibrated gripper subtracted) and on the"
        " serial GP route's isolated wrench, which skips the first 280 ms of each trajectory"
        " (the start-up of the GPs' filters, restarted there at rest on one noisy sample,"
        " and of the row filter after them; `run_online(skip_after_start_s=...)`). Centre of"
        " mass across gravity where the path"
        " does not turn the sensor against gravity (`cartesian`: along gravity it is not in"
        " the data, the notes say so), else the whole error (3D, `cartesian_oc`). Alarms:"
        " all false (the payload never changes). Batch:"
        " the payload from each isolated wrench (live's batch route). Targets: mass within"
        " 2 %, centre of mass within 5 mm by the end of the run.",
        "",
        "| dataset | plant | route | online mass error | within 2 % after | online com error"
        " (across gravity) | within 5 mm after | false alarms | batch mass error | batch com"
        " error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        for name, o in row["online"].items():
            # the batch payload of the same isolated wrench: live's "Newton-Euler" (the F/T
            # route: measured minus the calibrated gripper) and "serial" entries
            route = "F/T" if name.startswith("F/T") else "serial GP"
            b = row["batch"].get("Newton-Euler" if route == "F/T" else "serial", {})
            # across gravity where the motion does not turn the sensor against it, else
            # the whole centre of mass (marked "3D")
            across = o["final_com_across_gravity_error_mm"] is not None
            com, com_t = ((o["final_com_across_gravity_error_mm"], o["com_across_gravity_5mm_s"])
                          if across else (o["final_com_error_mm"], o.get("com_5mm_s")))
            tag = "" if across else " (3D)"
            # the batch route scores across gravity where it found the motion static
            b_across = b.get("com_across_gravity_error_mm")
            b_com, b_tag = ((b_across, "") if b_across is not None
                            else (b.get("com_error_mm"), " (3D)"))
            lines.append(
                f"| {row['dataset']} | {row['plant']} | {route} |"
                f" {o['final_mass_error_pct']:.3f} % | {_s(o['mass_2pct_s'])} s |"
                f" {_s(com)} mm{tag} | {_s(com_t)} s | {o['alarms']} |"
                f" {_s(b.get('mass_error_pct'), '.3f')} % | {_s(b_com)} mm{b_tag} |")
    lines += ["", f"Whole benchmark: {result['wall_s']:.0f} s wall."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["cartesian", "cartesian_oc"])
    ap.add_argument("--plants", nargs="+", default=["nominal", "perturbed"],
                    choices=["nominal", "perturbed"])
    ap.add_argument("--plant-seed", type=int, default=1)
    ap.add_argument("--inputs", default="parallel", choices=["parallel", "parallel_from_q"],
                    help="the models' input preprocessing (live.py --inputs)")
    ap.add_argument("--no-readme", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _quiet()
    import torch

    torch.set_num_threads(1)
    setup = Setup(100, 5000, 256, 30, 500, 0.02, 20, 7007, args.inputs)
    t0 = time.perf_counter()
    rows = [run_one(ds, plant, args.plant_seed if plant != "nominal" else 0, setup)
            for plant in args.plants for ds in args.datasets]
    result = {"setup": vars(setup), "variant": VARIANT, "payload": PAYLOAD, "rows": rows,
              "wall_s": time.perf_counter() - t0}
    print(write_result("live_identify", result))
    text = markdown(result)
    print(text)
    if not args.no_readme:
        print(update_readme("live_identify", text))


if __name__ == "__main__":
    main()
