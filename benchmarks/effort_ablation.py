"""Which difference of a perturbed unit spoils the effort-only identification (an ablation).

    nice .venv/bin/python benchmarks/effort_ablation.py [--plant-seed 1]

The identification benchmark's effort route (links and friction calibrated from a
gripper-only recording) misses its 10 mm centre-of-mass target on the perturbed unit. Here
the same unit is simulated with one effect (or several) put back to its nominal value
(``GenerationConfig.plant_without``), with the identification benchmark's payloads,
recordings (20 s excitation, ``realistic`` noise) and estimator, so that each row says what
that effect costs. The estimators still know only the nominal URDF.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result
from identification import PAYLOADS

from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.sim.plant import PlantParameters
from torch_payload.usecases.identify import identify_payload

ABLATIONS: dict[str, tuple[str, ...]] = {
    "the unit as it is": (),
    "without motor gain error": ("motor_gain",),
    "without load-dependent friction": ("load_friction",),
    "without torque ripple": ("ripple",),
    "without Stribeck friction": ("stribeck",),
    "without link differences": ("links",),
    "links and friction only (no gain, ripple, Stribeck)": ("motor_gain", "ripple", "stribeck"),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--plant-seed", type=int, default=1)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--trials", type=int, default=5,
                   help="independent recordings per payload (the identification table's seeds)")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for label, without in ABLATIONS.items():

            def record(name: str, payload: str, seed: int, without: tuple[str, ...] = without
                       ) -> Path:
                out = root / f"{'_'.join(without) or 'all'}-{name}-{seed}.parquet"
                generate_dataset(GenerationConfig(
                    dataset="excitation", trajectories=1, seed=seed, payload=payload,
                    noise="realistic", excitation_duration=20.0, plant="perturbed",
                    plant_seed=args.plant_seed, plant_without=without), out, progress=False)
                return out

            for trial in range(args.trials):
                base = args.seed + 100 * trial  # as benchmarks/identification.py
                cal = record("calibration", "none", base)
                for k, (name, spec) in enumerate(PAYLOADS.items()):
                    data = record(f"p{k}", spec, base + 1 + k)
                    # the estimate, also where the gains' uncertainty makes it refused
                    err = identify_payload(data, calibration=cal, source="effort",
                                           allow_uncertain_gains=True,
                                           effort_model="urdf").errors()
                    assert err is not None
                    rows.append({"ablation": label, "without": list(without), "payload": name,
                                 "trial": trial, **err})
                    print(f"{trial} {label:<52} {name:<28} mass {err['mass_error_pct']:6.2f} %"
                          f"  com {err['com_error_mm']:6.2f} mm", flush=True)
    result = {"plant_seed": args.plant_seed, "trials": args.trials, "rows": rows}
    out = write_result("effort_ablation", result)
    update_readme("effort_ablation", _table(result))
    print(f"-> {out}")


def _med(rs: list[dict[str, Any]], key: str) -> float:
    return statistics.median(r[key] for r in rs)


def _table(result: dict[str, Any]) -> str:
    n = result.get("trials", 1)
    out = ["## Effort-only identification: which difference of the unit costs what "
           "(`effort_ablation.py`)", "",
           f"The perturbed unit `--plant-seed {result['plant_seed']}` of the identification "
           "table, with the effects named put back to nominal; the same payloads, recordings "
           f"({n} seeds per payload, those of the identification table: 20 s excitation under "
           "`realistic` noise) and effort-only estimator (links and friction calibrated from "
           "the gripper-only recording). Median and worst over all payloads and seeds; the "
           "last column counts the (payload, seed) pairs within the efforts targets.", "",
           "| unit | mass % median / worst | com mm median / worst | within 3 % and 10 mm |",
           "|---|---|---|---|"]
    for label in ABLATIONS:
        rs = [r for r in result["rows"] if r["ablation"] == label]
        m = [r["mass_error_pct"] for r in rs]
        c = [r["com_error_mm"] for r in rs]
        ok = sum(r["mass_error_pct"] < 3 and r["com_error_mm"] < 10 for r in rs)
        out.append(f"| {label} | {statistics.median(m):.2f} / {max(m):.2f} | "
                   f"{statistics.median(c):.1f} / {max(c):.1f} | {ok} of {len(rs)} |")
    heavy = [name for name in PAYLOADS if name != "box 0.2 kg 5 cm"]
    no_gain = [r for r in result["rows"] if r["ablation"] == "without motor gain error"]
    per = {name: [r for r in no_gain if r["payload"] == name] for name in PAYLOADS}
    hm = max(_med(per[name], "mass_error_pct") for name in heavy)
    hc = max(_med(per[name], "com_error_mm") for name in heavy)
    light = [_med([r for r in result["rows"] if r["ablation"] == label
                   and r["payload"] == "box 0.2 kg 5 cm"], "com_error_mm")
             for label in ABLATIONS]
    out += ["", "Without the motor gain error the payloads of 1 kg and more are within "
            f"{hm:.2f} % and {hc:.1f} mm (worst per-payload median); the 0.2 kg cube's joint "
            "torques are near the effort noise, and its median centre-of-mass error is "
            f"{min(light):.1f}-{max(light):.1f} mm across the rows.", "",
            "The motor's current-to-torque gain (this unit's: " + ", ".join(
                f"J{j} {g:.3f}" for j, g in enumerate(PlantParameters.make(
                    "perturbed", result["plant_seed"]).torque_gain, 1))
            + "; a perturbed unit draws each within +-17 %, the spread the real UR10e showed,"
            " `benchmarks/real_ur10e.py`) scales the "
            "payload's joint torques by the same factor, and a gripper-only recording cannot "
            "calibrate it: a gain error times the robot's own torques is nearly a change of "
            "the link parameters (which are calibrated), so the two cannot be told apart "
            "without a reference of known mass. Tried once (not in the library): per-joint "
            "gains as six more unknowns shared by both recordings made it worse, with gains "
            "estimated at 1.1-1.3 on the nominal robot whose gains are 1 (a common scale of "
            "all torques is not identifiable). Joint torque sensors, or a calibration with a "
            "known test mass, are what removes it on a real robot: `identify --reference` "
            "(`perturbed_reference.py`)."]
    return "\n".join(out)


if __name__ == "__main__":
    main()
