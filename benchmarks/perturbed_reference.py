"""The effort route on simulated perturbed units, before and after the drive-gain fix.

    .venv/bin/python benchmarks/perturbed_reference.py [--units 5]     # ~4 min

The `perturbed` plant now misses the way the real UR10e does (drive gains +-17 %,
Coulomb friction growing with the carried torque, ``torch_payload/sim/plant.py``). For
each unit: a gripper-only calibration and a 1.2 kg box (20 s excitations, realistic
noise), and a reference pair of one motion without and with a 2 kg box; the payload is
identified from the efforts alone without a reference (the constants' uncertainty in the
std) and with the reference pair (gains calibrated on its difference). Targets of the
effort route: mass < 3 %, centre of mass < 10 mm; |error| / std < 3.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result

from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases import identify as identify_mod
from torch_payload.usecases.identify import identify_payload

PAYLOAD_KG = 1.2
REFERENCE_KG = 2.0
#: The case with the ripple columns in the solve and in the reference pair's gain fit.
RIPPLE_CASE = "reference pair, ripple columns"
#: (label, identify_payload's keywords): the URDF route (``effort_model="urdf"``) and the
#: calibrated robot model (``"calibrated"``, ``usecases/effort_calibrated.py``); a label
#: with "reference pair" also gets the pair.
CASES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("no reference", {"effort_model": "urdf"}),
    ("reference pair", {"effort_model": "urdf"}),
    (RIPPLE_CASE, {"effort_model": "urdf"}),
    ("calibrated model, no reference", {"effort_model": "calibrated"}),
    ("calibrated model, reference pair", {"effort_model": "calibrated"}),
)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--units", type=int, default=5)
    args = p.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for unit in range(1, args.units + 1):
            paths = {}
            for name, payload, seed in (
                    ("cal", "none", 11), ("pay", f"box:mass={PAYLOAD_KG},size=0.1x0.1x0.1", 12),
                    ("refcal", "none", 13),
                    ("ref", f"box:mass={REFERENCE_KG},size=0.05x0.05x0.05", 13)):
                paths[name] = Path(tmp) / f"{name}_{unit}.parquet"
                generate_dataset(GenerationConfig(
                    dataset="excitation", trajectories=1, seed=seed, payload=payload,
                    noise="realistic", excitation_duration=20.0, plant="perturbed",
                    plant_seed=unit), paths[name], progress=False)
            pair = {"reference": paths["ref"], "reference_mass": REFERENCE_KG,
                    "reference_calibration": paths["refcal"]}
            for label, kw in CASES:
                identify_mod.RIPPLE = label == RIPPLE_CASE
                kw = {**kw, **(pair if "reference pair" in label else {})}
                refused = None
                try:
                    r = identify_payload(paths["pay"], calibration=paths["cal"],
                                         source="effort", **kw)  # type: ignore[arg-type]
                except ValueError as exc:  # the gains too uncertain: the estimate anyway
                    refused = str(exc)
                    r = identify_payload(paths["pay"], calibration=paths["cal"],
                                         source="effort", allow_uncertain_gains=True,
                                         **kw)  # type: ignore[arg-type]
                err = r.errors() or {}
                m, s = float(r.parameters.mass), float(r.result.std[0])
                rows.append({"unit": unit, "case": label, "mass_kg": m, "mass_std": s,
                             "mass_error_pct": 100 * (m / PAYLOAD_KG - 1),
                             "z": (m - PAYLOAD_KG) / s,
                             "com_error_mm": err.get("com_error_mm"),
                             "gains": r.calibrated.get("scale", {}), "refused": refused})
                print(rows[-1])
            identify_mod.RIPPLE = False
    write_result("perturbed_reference", {"rows": rows})
    lines = ["## Perturbed units before and after the drive-gain fix (`perturbed_reference.py`)",
             "",
             "Effort route, 1.2 kg box, 20 s excitations, realistic noise, perturbed units "
             f"1-{args.units} (gains +-17 %, load-dependent friction, links, Stribeck, "
             "ripple). *No reference*: the given constants' 10 % uncertainty in the std; "
             "*reference pair*: gains from a loaded (2 kg) / unloaded pair of one motion; "
             f"*{RIPPLE_CASE}*: the same with the ripple columns (`usecases.identify.RIPPLE`, "
             "harmonics 1-12 of 101 q) in the payload's solve and the pair's gain fit (the "
             "unit's ripple: per joint two of the harmonics 1, 2, 8, 10, 12, the real "
             "UR10e's spectrum). These three: `--effort-model urdf`; *calibrated model*: "
             "`--effort-model calibrated` (the robot alone calibrated on the gripper-only "
             "run first, the gains of the joints that carry the arm from its own weight, "
             "then the box isolated through it). Targets: mass < 3 %, com < 10 mm, "
             "|z| < 3.", "",
             "| unit | case | mass error | std kg | z | com error mm | gains (true/recorded) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        gains = ", ".join(f"J{j} {v:.3f}" for j, v in r["gains"].items()) or "–"
        case = r["case"] + (" (refused by default; `--allow-uncertain-gains`)"
                            if r.get("refused") else "")
        lines.append(f"| {r['unit']} | {case} | {r['mass_error_pct']:+.2f} % | "
                     f"{r['mass_std']:.4f} | {r['z']:+.2f} | {r['com_error_mm']:.1f} | "
                     f"{gains} |")
    for case, _ in CASES:
        sel = [r for r in rows if r["case"] == case]
        lines.append("")
        lines.append(f"{case}: worst mass error {max(abs(r['mass_error_pct']) for r in sel):.2f} "
                     f"%, worst |z| {max(abs(r['z']) for r in sel):.2f}, worst com "
                     f"{max(r['com_error_mm'] for r in sel):.1f} mm over {len(sel)} units; "
                     f"refused by default (the gains alone leave more than 5 % of the mass) "
                     f"in {sum(1 for r in sel if r.get('refused'))} of {len(sel)}.")
    update_readme("perturbed_reference", "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
