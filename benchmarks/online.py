"""Online identification: time to converge, cost per update, time to notice a payload swap.

    .venv/bin/python benchmarks/online.py [--duration 20] [--seed 300] [--no-browser]

For payloads of 0.5, 1, 2 and 4 kg, each on its own ``excitation`` recording of
``--duration`` seconds with ``realistic`` noise, after a batch calibration of the gripper on
a gripper-only recording (realistic too, another seed, so other F/T offsets): the seconds,
from the start of the recording, until the online mass estimate stayed within 2 % and 1 %
of the truth and the centre of mass within 5 mm, for RLS and RTLS on the F/T route and on
the effort route (the recordings start at rest; the motion fades in over its first 2 s,
so "seconds of excitation motion" and "seconds of recording" are the same clock here).
``--trials`` independent sets of recordings (calibration and payloads, other seeds): one
recording's time is one draw of a noisy statistic, so the table gives the median and the
worst. The default preprocessing (causal parallel filtering) is compared with filtering
the signals first.

Cost per update: the median wall time of ``RecursiveEstimator.update`` on one thread
(numpy/BLAS/torch limited to one thread before they are imported), over precomputed rows,
with and without the per-sample numpy regressor (``wrench_rows``); one per-sample call of
the compiled physics the driver's per-sample path uses (``kinematics.FastChain``), and for
comparison of the torch kinematics; and the driver's whole step, ``run_online(per_sample=
True)``, median and p99.

Swap detection: two recordings with the same seed and motion, spliced at ``--swap-at``
seconds (``online.swap_payload``): grasp (none -> 1 kg), swap (1 -> 2 kg) and release
(2 kg -> none); the delay from the swap to the detector's alarm.

Finally a report (``torch_payload.usecases.report.write_report``) is rendered in headless Chromium
and its screenshot saved (``--shots``), to be looked at as a person would.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: before numpy and torch are imported

import argparse  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import update_readme, write_result  # noqa: E402

from torch_payload.datasets import read_dataset  # noqa: E402
from torch_payload.kinematics import SensorKinematics  # noqa: E402
from torch_payload.rigid_body import regressor, wrench_estimator, wrench_rows  # noqa: E402
from torch_payload.rigid_body.recursive import forgetting_factor  # noqa: E402
from torch_payload.sim import GenerationConfig, default_urdf_path, generate_dataset  # noqa: E402
from torch_payload.usecases.online import (  # noqa: E402
    Calibration,
    OnlineRun,
    calibrate,
    run_online,
    swap_payload,
)

PAYLOADS = {
    "0.5 kg box 8 cm": "box:mass=0.5,size=0.08x0.08x0.08",
    "1 kg box 10 cm": "box:mass=1.0,size=0.1x0.1x0.1",
    "2 kg cylinder off-centre": "cylinder:mass=2.0,radius=0.05,length=0.2,offset=0.02,-0.01,0.03",
    "4 kg box off-centre": "box:mass=4.0,size=0.15x0.1x0.15,offset=0.03,-0.02,0.04",
}
SWAPS = {
    "grasp (none -> 1 kg)": ("none", PAYLOADS["1 kg box 10 cm"]),
    "swap (1 kg -> 2 kg)": (PAYLOADS["1 kg box 10 cm"], PAYLOADS["2 kg cylinder off-centre"]),
    "release (2 kg -> none)": (PAYLOADS["2 kg cylinder off-centre"], "none"),
}
#: The issue's targets: mass within 2 % in under 2 s of motion; an update under 100 us.
TARGET_MASS_2PCT_S = 2.0
TARGET_UPDATE_US = 100.0
#: (source, method, filtering) of the convergence table: the default preprocessing for RLS
#: and RTLS on both routes (the first three also run on the swaps), then the older
#: preprocessing for comparison.
RUNS = (("wrench", "rls", "regressor"), ("wrench", "rtls", "regressor"),
        ("effort", "rls", "regressor"), ("effort", "rtls", "regressor"),
        ("wrench", "rls", "signals"), ("effort", "rls", "signals"))
SWAP_RUNS = RUNS[:3]
#: When the information bound is evaluated [s from the start of the recording].
BOUND_AT_S = 2.0


def _key(source: str, method: str, filtering: str) -> str:
    return f"{source}_{method}" + ("" if filtering == "regressor" else f"_{filtering}")


def _record(root: Path, name: str, payload: str, seed: int, duration: float,
            noise: str = "realistic") -> Path:
    out = root / f"{name}.parquet"
    generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=seed,
                                      payload=payload, noise=noise,
                                      excitation_duration=duration), out, progress=False)
    return out


def _bound(noise_free: Path, cal: Calibration) -> dict[str, float]:
    """Cramér–Rao bound of the mass std [% of the mass] at BOUND_AT_S, and the earliest time
    [s] from which 1.96 times it is within 2 %, per route: the information of the rows an
    estimator would see with *exact* signals (the noise-free twin of the recording: same
    seed, same motion) and the ``realistic`` sensor noise, white, unfiltered; F/T: phi and
    six unknown offsets, the gripper known; efforts: phi and the joints' friction with the
    calibration's std as prior, joints slower than EFFORT_MIN_SPEED giving no row. No
    unbiased estimator's std is smaller (regressor noise, ignored here, only adds)."""
    from torch_payload.kinematics import ChainDynamics, RobotDynamics
    from torch_payload.sim.noise import NoiseModel
    from torch_payload.usecases.online._constants import EFFORT_MIN_SPEED

    ds = read_dataset(noise_free)
    T = ds.tensors()
    q, qd, qdd = T["q"], T["qd"], T["qdd"]
    t = ds.frame["t"].to_numpy()
    t = t - t[0]
    m = float(ds.metadata.phi_payload[0]) if ds.metadata.phi_payload else math.nan
    nm = NoiseModel.from_name("realistic")
    text = default_urdf_path().read_text()
    kin = SensorKinematics(text, jdot="analytic")
    s = kin(q, qd, qdd)
    Yw = regressor(s.w, s.al, s.a, s.g).numpy()
    A_w = np.concatenate((Yw, np.broadcast_to(np.eye(6), (len(t), 6, 6))), -1)
    sd_w = np.array([nm.force_std] * 3 + [nm.torque_std] * 3)
    chain, dyn = ChainDynamics(6, text), RobotDynamics(text)
    _, Yp = chain.effort_terms(q, qd, qdd)
    F = dyn.friction_regressor(qd, coulomb_velocity=cal.coulomb_velocity)
    moving = (qd.abs() >= EFFORT_MIN_SPEED).numpy()[..., None]
    A_e = np.concatenate((Yp.numpy(), F.numpy()), -1) * moving
    sd_e = np.asarray(nm.effort_std)
    assert cal.friction_std is not None
    prior_e = np.diag(np.concatenate((np.zeros(10), 1.0 / np.asarray(cal.friction_std) ** 2)))
    out: dict[str, float] = {}
    for route, A, sd, prior in (("wrench", A_w, sd_w, 0.0), ("effort", A_e, sd_e, prior_e)):
        Aw = A / sd[None, :, None]
        info = np.cumsum(np.einsum("nkp,nkq->npq", Aw, Aw), 0) + prior
        std_m = np.full(len(t), math.inf)
        for i in range(0, len(t), 5):
            d = np.sqrt(np.diag(info[i]))
            if not (d > 0).all():
                continue
            # rank test on the unit-free (diagonally scaled) information: kg, kg m, ...
            lam, vec = np.linalg.eigh(info[i] / np.outer(d, d))
            if lam[0] <= 1e-12 * lam[-1]:  # not all unknowns determined yet: no bound
                continue
            std_m[i] = math.sqrt(float((vec[0] ** 2 / lam).sum())) / d[0]
        i_at = min(int(np.searchsorted(t, BOUND_AT_S)) // 5 * 5, len(t) - 1)
        ok = np.flatnonzero(1.96 * std_m <= 0.02 * m)
        out[f"{route}_std_pct_at"] = 100 * std_m[i_at] / m
        out[f"{route}_95pct_within_2pct_s"] = float(t[ok[0]]) if ok.size else math.inf
    return out


def _summary(run: OnlineRun) -> dict[str, Any]:
    d = run.to_dict()
    out = {k: d[k] for k in ("convergence", "detections", "false_alarms", "final_mass_kg",
                             "final_com_m", "update_us_median", "update_us_p99")}
    # honesty of the reported std: final (estimate - truth) / std of m, m c (first segment
    # only, the body of a recording without a swap)
    _, _, body = run.truth[-1]
    if body is not None and len(run.truth) == 1:
        z = (run.estimate[-1, :4] - body.phi[:4].numpy()) / run.std[-1, :4]
        out["final_z_m_mc"] = z.tolist()
    return out


def _cost(cal: Calibration, data: Path, repeats: int) -> dict[str, Any]:
    """Median per-update wall time [us] on precomputed rows, one thread."""
    run = run_online(data, calibration=cal, detect=True)  # rows as the driver builds them
    ds = read_dataset(data)
    from torch_payload.usecases.online import causal_preprocess

    sig = causal_preprocess(ds)
    kin = SensorKinematics(default_urdf_path().read_text())
    s = kin(*(torch.from_numpy(v) for v in (sig.q, sig.qd, sig.qdd)))
    w, al, a, g = (x.numpy() for x in (s.w, s.al, s.a, s.g))
    Y = regressor(s.w, s.al, s.a, s.g)
    assert cal.phi_gripper is not None
    y = (torch.from_numpy(sig.wrench) - Y @ cal.phi_gripper.phi).numpy()
    A = np.concatenate((Y.numpy(), np.broadcast_to(np.eye(6), (len(y), 6, 6))), -1)
    # the rows the driver feeds: parallel filtering (rows and measurements, from zero)
    A_f = np.ascontiguousarray(sig.filter_rows(A))
    y_f = np.ascontiguousarray(sig.filter_rows(y))
    assert cal.wrench_noise_std is not None
    from torch_payload.signal import StreamingLowpass
    out: dict[str, Any] = {}
    clock = time.perf_counter_ns
    for method in ("rls", "rtls"):
        for with_rows in (False, True):
            meds = []
            for _ in range(repeats):
                from torch_payload.rigid_body import ChangeDetector

                est = wrench_estimator(noise_std=cal.wrench_noise_std, method=method,
                                       forgetting=forgetting_factor(10.0, 125.0),
                                       detector=ChangeDetector(6, 125.0))
                buf = np.zeros((6, 16))
                flat = np.zeros(6 * 17)
                filt = StreamingLowpass(6 * 17, 125.0, start="zero")
                times = np.empty(len(y))
                for i in range(len(y)):
                    t0 = clock()
                    if with_rows:  # a robot's loop: rows, the row filter, the update
                        flat[:96] = wrench_rows(w[i], al[i], a[i], g[i], out=buf).ravel()
                        flat[96:] = y[i]
                        z = filt(flat if i else np.zeros_like(flat))
                        est.update(z[:96].reshape(6, 16), z[96:])
                    else:
                        est.update(A_f[i], y_f[i])
                    times[i] = clock() - t0
                meds.append(float(np.median(times)) * 1e-3)
            key = f"{method}{'_with_numpy_rows' if with_rows else ''}_us"
            out[key] = statistics.median(meds)
    # the per-sample torch kinematics that would feed it on a robot: forward-mode AD Jdot
    # qd, and the analytic one the driver uses (tested equal to 1e-12)
    q, qd, qdd = (torch.from_numpy(v[:1]) for v in (sig.q, sig.qd, sig.qdd))
    kin_an = SensorKinematics(default_urdf_path().read_text(), jdot="analytic")
    for key, k_, n_rep in (("torch_kinematics_one_sample_us", kin, 50),
                           ("torch_kinematics_analytic_one_sample_us", kin_an, 400)):
        k_(q, qd, qdd)
        times = []
        for _ in range(n_rep):
            t0 = time.perf_counter()
            st = k_(q, qd, qdd)
            regressor(st.w, st.al, st.a, st.g)
            times.append(time.perf_counter() - t0)
        out[key] = statistics.median(times) * 1e6
    # the effort route's per-sample physics (URDF torques and the payload's J^T Y rows):
    # the one-pass ChainDynamics the driver uses, and the link-by-link reference
    from torch_payload.kinematics import ChainDynamics, RobotDynamics

    dyn = RobotDynamics(default_urdf_path().read_text())
    chain = ChainDynamics(6, default_urdf_path().read_text())
    for key, fn, n_rep in (
            ("effort_physics_one_sample_us",
             lambda: (chain.effort_terms(q, qd, qdd), dyn.friction_regressor(qd)), 400),
            ("effort_physics_link_by_link_one_sample_us",
             lambda: (dyn.joint_torques(q, qd, qdd, friction=False),
                      dyn.payload_regressor(q, qd, qdd)), 20)):
        fn()
        times = []
        for _ in range(n_rep):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        out[key] = statistics.median(times) * 1e6
    # parallel filtering on a robot: one StreamingLowpass step over a sample's rows and
    # measurements (F/T: 6 x 16 + 6 channels; efforts: 6 x 22 + 6)
    from torch_payload.signal import StreamingLowpass

    for key, width in (("row_filter_wrench_one_sample_us", 6 * 17),
                       ("row_filter_effort_one_sample_us", 6 * 23)):
        out[key.replace("one_sample_us", "channels")] = width
        f = StreamingLowpass(width, 125.0, start="zero")
        x = np.random.default_rng(0).normal(size=(2000, width))
        times = []
        for i in range(len(x)):
            t0 = time.perf_counter_ns()
            f(x[i])
            times.append(time.perf_counter_ns() - t0)
        out[key] = float(np.median(times)) * 1e-3
    out["driver_loop_update_us_median"] = run.update_us_median
    # what the driver runs per sample since issue 20: the compiled FastChain physics (one
    # sample, Python floats) and the whole online step (physics, rows, row filter, update,
    # change detection) timed by run_online(per_sample=True), median and p99
    from torch_payload.kinematics import FastChain

    fast = FastChain(chain)
    q1, qd1, qdd1 = (v[0].tolist() for v in (sig.q, sig.qd, sig.qdd))
    for key, fn in (("fastchain_wrench_one_sample_us",
                     lambda: fast.wrench_regressor(q1, qd1, qdd1)),
                    ("fastchain_effort_one_sample_us",
                     lambda: fast.effort_terms(q1, qd1, qdd1))):
        fn()
        times = []
        for _ in range(2000):
            t0 = time.perf_counter_ns()
            fn()
            times.append(time.perf_counter_ns() - t0)
        out[key] = float(np.median(times)) * 1e-3
        out[key.replace("_us", "_p99_us")] = float(np.percentile(times, 99)) * 1e-3
    step = run_online(data, calibration=cal, detect=True, per_sample=True)
    out["driver_step_us_median"] = step.update_us_median
    out["driver_step_us_p99"] = float(np.percentile(step.update_us, 99))
    return out


def _screenshot(html: Path, png: Path) -> str:
    exe = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                if shutil.which(n)), None)
    if exe is None:
        return "chromium not found (apt-get install -y chromium)"
    with tempfile.TemporaryDirectory() as profile:
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
               "--hide-scrollbars", "--window-size=1200,8000", f"--screenshot={png}",
               html.resolve().as_uri()]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    if res.returncode != 0 or not png.exists():
        return f"chromium failed (status {res.returncode}): {res.stderr.strip()[-300:]}"
    return f"rendered, {png.stat().st_size} bytes"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=300)
    p.add_argument("--swap-at", type=float, default=10.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--trials", type=int, default=5,
                   help="independent sets of recordings (calibration + payloads)")
    p.add_argument("--shots", default=None,
                   help="folder for the report and its screenshots (default: a temp folder)")
    p.add_argument("--no-browser", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    shots = Path(args.shots) if args.shots else Path(tempfile.mkdtemp(prefix="online_report_"))
    shots.mkdir(parents=True, exist_ok=True)
    payload_rows: list[dict[str, Any]] = [
        {"payload": name, "spec": spec, "seeds": [], "bound": [],
         **{_key(*r): [] for r in RUNS}}
        for name, spec in PAYLOADS.items()]
    swap_rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for trial in range(args.trials):
            base = args.seed + 20 * trial  # trial 0: the seeds of the earlier single trial
            cal_path_t = _record(root, f"calibration{trial}", "none", base, args.duration)
            cals = {f: calibrate(cal_path_t, effort=True, filtering=f)
                    for f in ("regressor", "signals")}
            for k, (name, spec) in enumerate(PAYLOADS.items()):
                data = _record(root, f"t{trial}p{k}", spec, base + 1 + k, args.duration)
                row = payload_rows[k]
                row["seeds"].append(base + 1 + k)
                twin = _record(root, f"t{trial}p{k}_exact", spec, base + 1 + k, args.duration,
                               noise="none")
                row["bound"].append(_bound(twin, cals["regressor"]))
                for source, method, filtering in RUNS:
                    run = run_online(data, calibration=cals[filtering], source=source,
                                     method=method, filtering=filtering)
                    row[_key(source, method, filtering)].append(_summary(run))
                    seg = run.convergence[0]
                    print(f"trial {trial} {name:26s} {source:6s} {method:4s} {filtering:9s}: "
                          f"mass 2 % {seg['mass_2pct_s']} s, 1 % {seg['mass_1pct_s']} s, com "
                          f"5 mm {seg['com_5mm_s']} s, final "
                          f"{seg['final_mass_error_pct']:.3f} % / "
                          f"{seg['final_com_error_mm']:.2f} mm, false alarms "
                          f"{run.false_alarms}", flush=True)
                if trial == 0 and k == 2:
                    cal, cal_path = cals["regressor"], cal_path_t
                    effort_noise = {f: list(c.effort_noise_std or ()) for f, c in cals.items()}
                    cost = _cost(cal, data, args.repeats)
                    print("cost per update [us]:",
                          {k2: round(v, 1) for k2, v in cost.items()}, flush=True)
                    report_data = data
        for j, (name, (before, after)) in enumerate(SWAPS.items()):
            ds = None
            tried = []
            for seed in range(args.seed + 50 + 10 * j, args.seed + 60 + 10 * j):
                a = _record(root, f"s{j}a{seed}", before, seed, args.duration)
                b = _record(root, f"s{j}b{seed}", after, seed, args.duration)
                try:
                    ds = swap_payload(a, b, args.swap_at)
                    break
                except ValueError as err:  # the planner chose another motion: next seed
                    tried.append((seed, str(err)[:80]))
            if ds is None:
                swap_rows.append({"swap": name, "error": f"no seed with one motion: {tried}"})
                continue
            srow: dict[str, Any] = {"swap": name, "seed": seed, "seeds_skipped": len(tried)}
            for source, method, _ in SWAP_RUNS:
                run = run_online(ds, calibration=cal, source=source, method=method)
                srow[f"{source}_{method}"] = _summary(run)
                det = run.detections[0]
                after_seg = run.convergence[1]
                print(f"{name:24s} {source:6s} {method:4s}: detected after "
                      f"{det['delay_s']} s, false alarms {run.false_alarms}, after the swap "
                      f"mass 2 % {after_seg['mass_2pct_s']} s, 1 % {after_seg['mass_1pct_s']} "
                      f"s, com 5 mm {after_seg['com_5mm_s']} s", flush=True)
                if j == 1 and source == "wrench" and method == "rls":
                    swap_for_report = (ds, run)
            swap_rows.append(srow)

        # ---- the report, looked at in a browser
        from torch_payload.usecases.identify import identify_payload
        from torch_payload.usecases.report import write_report

        html = write_report(report_data, out=shots / "report.html", calibration=cal_path)
        ds_sw, run_sw = swap_for_report
        html_sw = write_report(ds_sw, {"online RLS (F/T)": run_sw,
                                       "batch (OLS), one body assumed": identify_payload(
                                           ds_sw, calibration=cal_path)},
                               out=shots / "report_swap.html")
    browser = {"note": "skipped (--no-browser)"}
    if not args.no_browser:
        browser = {"report": _screenshot(html, shots / "report.png"),
                   "report_swap": _screenshot(html_sw, shots / "report_swap.png")}
    print("browser:", browser, "in", shots)

    targets: dict[str, Any] = {}
    for source, method, filtering in RUNS:
        key = _key(source, method, filtering)
        med = max(_median_s([s["convergence"][0]["mass_2pct_s"] for s in r[key]])
                  for r in payload_rows)
        worst = max(_worst_s([s["convergence"][0]["mass_2pct_s"] for s in r[key]])
                    for r in payload_rows)
        n_over = sum(1 for r in payload_rows for s in r[key]
                     if _worst_s([s["convergence"][0]["mass_2pct_s"]]) >= TARGET_MASS_2PCT_S)
        targets[f"mass_2pct_under_2s_{key}"] = {
            "target_s": TARGET_MASS_2PCT_S, "largest_median_s": med, "worst_s": worst,
            "recordings_over": n_over, "recordings": sum(len(r[key]) for r in payload_rows),
            "met_on_medians": med < TARGET_MASS_2PCT_S, "met": worst < TARGET_MASS_2PCT_S}
    targets.update({
        "update_under_100us_rls": {"target_us": TARGET_UPDATE_US,
                                   "median_us": cost["rls_us"],
                                   "met": cost["rls_us"] < TARGET_UPDATE_US},
        "update_under_100us_rtls": {"target_us": TARGET_UPDATE_US,
                                    "median_us": cost["rtls_us"],
                                    "met": cost["rtls_us"] < TARGET_UPDATE_US},
    })
    path = write_result("online", {
        "args": vars(args), "payloads": payload_rows, "swaps": swap_rows,
        "cost_per_update_us": cost, "targets": targets, "browser": browser,
        "calibrated_effort_noise_std_trial0": effort_noise, "bound_at_s": BOUND_AT_S,
        "filter": _filter_facts(125.0),
        "screenshots": str(shots), "wall_s": time.perf_counter() - t_start})
    print("targets:", targets)
    print("wrote", path)
    import json

    update_readme("online", _table(json.loads(path.read_text())))


def _filter_facts(rate: float) -> dict[str, float]:
    """The causal low-pass's variance inflation and its group delay at low frequency."""
    from scipy import signal as sps

    from torch_payload.signal import DEFAULT_CUTOFF_HZ, DEFAULT_ORDER, filter_variance_inflation

    sos = sps.butter(DEFAULT_ORDER, DEFAULT_CUTOFF_HZ, fs=rate, output="sos")
    b, a = sps.sos2tf(sos)
    _, gd = sps.group_delay((b, a), w=[0.5], fs=rate)  # samples, at 0.5 Hz
    return {"inflation": filter_variance_inflation(rate, DEFAULT_CUTOFF_HZ),
            "group_delay_ms": float(gd[0]) / rate * 1e3}


def _median_s(vals: list[float | None]) -> float:
    """Median of times, a time never reached counting as infinite."""
    return float(np.median([math.inf if v is None else v for v in vals]))


def _worst_s(vals: list[float | None]) -> float:
    return max(math.inf if v is None else v for v in vals)


def _t(x: float | None) -> str:
    return "not reached" if x is None or x == math.inf else f"{x:.2f}"


def _cell(seg: dict[str, Any]) -> str:
    com = _t(seg["com_5mm_s"])
    if seg["com_5mm_s"] is None and seg["truth"]["com_m"] is not None:
        com += f" ({seg['final_com_error_mm']:.1f} mm at the end)"
    if seg["truth"]["com_m"] is None:
        com = "n/a"
    return f"{_t(seg['mass_2pct_s'])} / {_t(seg['mass_1pct_s'])} / {com}"


def _stats_cell(runs: list[dict[str, Any]]) -> str:
    """median (worst) over the trials of the three times of the first segment."""
    parts = []
    for k in ("mass_2pct_s", "mass_1pct_s", "com_5mm_s"):
        vals = [r["convergence"][0][k] for r in runs]
        parts.append(f"{_t(_median_s(vals))} ({_t(_worst_s(vals))})")
    return " / ".join(parts)


def _zcell(runs: list[dict[str, Any]]) -> str:
    z = [max(abs(v) for v in r["final_z_m_mc"]) for r in runs if r.get("final_z_m_mc")]
    return "–" if not z else f"{float(np.median(z)):.1f} ({max(z):.1f})"


def _bound_lines(r: dict[str, Any]) -> list[str]:
    """The information bound's table (medians over the trials)."""
    if not all(row.get("bound") for row in r["payloads"]):
        return []
    at = r.get("bound_at_s", BOUND_AT_S)
    lines = [f"A lower bound on the mass std at {at:g} s: the Cramér–Rao bound of the rows"
             " built from *exact* signals with the `realistic` sensor noise, white and"
             " unfiltered (F/T: phi and the offsets unknown, the gripper known; efforts: phi and"
             " the friction with the calibration's prior, which makes it the Bayesian (van"
             " Trees) bound). It leaves out the noise of the rows themselves (the"
             " differentiated qd), so it is optimistic, the more so on the efforts: there the"
             " calibrated residual std of joints 1-3 is"
             f" {_excess(r)} times that of the filtered sensor noise alone. With the earliest"
             " time from which 1.96 times it fits within 2 %, median over the trials:", "",
             f"| payload | F/T: bound at {at:g} s [% of m] / 1.96 bound within 2 % from [s] |"
             f" efforts: bound at {at:g} s / 1.96 bound within 2 % from |", "|---|---|---|"]
    for row in r["payloads"]:
        b = row["bound"]
        cells = []
        for route in ("wrench", "effort"):
            sd = float(np.median([x[f"{route}_std_pct_at"] for x in b]))
            t95 = float(np.median([x[f"{route}_95pct_within_2pct_s"] for x in b]))
            cells.append(f"{sd:.2f} / {_t(t95)}")
        lines.append(f"| {row['payload']} | " + " | ".join(cells) + " |")
    light = r["payloads"][0]
    ks = {route: 2.0 / float(np.median([x[f"{route}_std_pct_at"] for x in light["bound"]]))
          for route in ("wrench", "effort")}
    lines += ["", f"For the {light['payload']}, 2 % is {ks['wrench']:.1f} (F/T) and"
              f" {ks['effort']:.1f} (efforts) bound std at {at:g} s: even an efficient"
              " (unbiased, Gaussian) estimator is then off by more than 2 % with probability at"
              " least"
              f" {math.erfc(ks['wrench'] / math.sqrt(2)):.1%} and"
              f" {math.erfc(ks['effort'] / math.sqrt(2)):.1%}."]
    return lines


def _excess(r: dict[str, Any]) -> str:
    """Calibrated effort residual std of joints 1-3 over the filtered sensor noise's."""
    en = r.get("calibrated_effort_noise_std_trial0", {}).get("regressor", [])
    infl = r.get("filter", {}).get("inflation", math.nan)
    if len(en) < 3 or not math.isfinite(infl):
        return "?"
    from torch_payload.sim.noise import NoiseModel

    raw = NoiseModel.from_name("realistic").effort_std
    ratios = [en[j] / (raw[j] / math.sqrt(infl)) for j in range(3)]
    return f"{min(ratios):.1f}-{max(ratios):.1f}"


def _rtls_gap(r: dict[str, Any]) -> float:
    """Largest |final mass RTLS - RLS| [kg] on the effort route over the trials."""
    return max(abs(a["final_mass_kg"] - b["final_mass_kg"]) for row in r["payloads"]
               for a, b in zip(row["effort_rls"], row["effort_rtls"], strict=True))


def _ratio(tg: dict[str, Any]) -> str:
    a = tg["mass_2pct_under_2s_effort_rls_signals"]["largest_median_s"]
    b = tg["mass_2pct_under_2s_effort_rls"]["largest_median_s"]
    return f"{a / b:.1f}" if b and math.isfinite(a) else "?"


def _cycles(c: dict[str, Any]) -> str:
    """Which controller cycles the per-sample physics fits, from the measured time."""
    ms = c.get("effort_physics_one_sample_us", math.nan) / 1e3
    fits = [name for name, limit in (("a UR CB3 controller's 8 ms cycle", 8.0),
                                     ("an e-Series' 2 ms", 2.0)) if ms < limit]
    if not fits:
        return "within neither a CB3's 8 ms cycle nor an e-Series' 2 ms"
    return "within " + " and ".join(fits)


def _zsummary(r: dict[str, Any]) -> str:
    parts = []
    for key, label in (("wrench_rls", "F/T RLS"), ("wrench_rtls", "F/T RTLS"),
                       ("effort_rls", "efforts RLS")):
        z = [max(abs(v) for v in s["final_z_m_mc"]) for row in r["payloads"] for s in row[key]
             if s.get("final_z_m_mc")]
        if z:
            parts.append(f"{label} {float(np.median(z)):.1f} ({max(z):.1f})")
    return ", ".join(parts) or "–"


def _table(r: dict[str, Any]) -> str:
    """The README section from ``results/online.json``."""
    c = r["cost_per_update_us"]
    tg = r["targets"]
    n_tr = r["args"].get("trials", 1)
    lines = [
        "## Online identification (`online.py`, nominal plant)", "",
        "Recursive estimator of `torch_payload/rigid_body/online.py` run sample by sample over"
        f" {r['args']['duration']:g} s `excitation` recordings with `realistic` noise"
        " (`torch_payload.usecases.online.run_online`: causal 10 Hz Butterworth with parallel"
        " filtering, gripper subtracted from a batch calibration on a separate gripper-only"
        " recording, F/T offsets as unknowns, forgetting memory 10 s, CUSUM change"
        " detection). Times are seconds from the start of the recording (the motion fades in"
        " over the first 2 s) until the estimate *stayed* within the tolerance to the end:"
        f" **median (worst) over {n_tr} independent trials** (each its own calibration and"
        " payload recordings). F/T = wrench route, efforts = effort route (URDF model,"
        " friction as unknowns with the calibration as prior). z: final (estimate - truth) /"
        " reported std of m, m cx, m cy, m cz (F/T RLS), the largest of the four, median"
        " (worst).", "",
        "| payload | F/T RLS: mass 2 % / 1 % / com 5 mm [s] | F/T RTLS: 2 % / 1 % / com [s] |"
        " efforts RLS: 2 % / 1 % / com [s] | efforts RTLS: 2 % / 1 % / com [s] | F/T RLS max"
        " z |", "|---|---|---|---|---|---|"]
    for row in r["payloads"]:
        lines.append(f"| {row['payload']} | {_stats_cell(row['wrench_rls'])} |"
                     f" {_stats_cell(row['wrench_rtls'])} | {_stats_cell(row['effort_rls'])} |"
                     f" {_stats_cell(row['effort_rtls'])} | {_zcell(row['wrench_rls'])} |")

    def verdict(key: str) -> str:
        t = tg[f"mass_2pct_under_2s_{key}"]
        return (f"{'met' if t['met_on_medians'] else 'not met'} on the medians (largest"
                f" {_t(t['largest_median_s'])} s), {t['recordings_over']} of"
                f" {t['recordings']} recordings over (worst {_t(t['worst_s'])} s)")

    lines += ["", "Target \"mass within 2 % in under 2 s of excitation motion\": F/T RLS "
              f"**{verdict('wrench_rls')}**; F/T RTLS **{verdict('wrench_rtls')}**; efforts"
              f" RLS **{verdict('effort_rls')}**; efforts RTLS **{verdict('effort_rtls')}**.",
              "", *_bound_lines(r), "",
              "On the efforts the final RTLS and RLS masses differ by at most"
              f" {_rtls_gap(r) * 1e3:.2f} g over the runs, so their times mostly coincide to the"
              " 8 ms sample.", "",
              "The older preprocessing, the signals low-passed first and the rows built from"
              " them (`filtering=\"signals\"`), on the same recordings:", "",
              "| payload | F/T RLS, filtered signals | efforts RLS, filtered signals |",
              "|---|---|---|"]
    for row in r["payloads"]:
        lines.append(f"| {row['payload']} | {_stats_cell(row['wrench_rls_signals'])} |"
                     f" {_stats_cell(row['effort_rls_signals'])} |")
    en = r.get("calibrated_effort_noise_std_trial0", {})

    def big3(f: str) -> str:
        v = en.get(f, [])
        return "–" if len(v) < 3 else "/".join(f"{x:.2f}" for x in v[:3])

    lines += ["", "Filtering the signals breaks the effort route's equation at every friction"
              " reversal (the low-pass does not commute with sign(qd)): the calibrated"
              f" residual std of joints 1-3 is {big3('signals')} N m with filtered signals"
              f" against {big3('regressor')} N m with parallel filtering (trial 0), so it"
              f" needs {_ratio(tg)} times longer on the largest median (efforts"
              f" {verdict('effort_rls_signals')}).", "",
              "The reported std is the recursion's covariance times the variance inflation of"
              " the filter that gave the calibrated noise std (`online."
              f"filter_variance_inflation`, {r.get('filter', {}).get('inflation', math.nan):.1f}"
              " for the causal 10 Hz low-pass: filtered"
              " noise is correlated, the recursion treats samples as independent), times the"
              " residuals' reduced chi-square where it exceeds 1 (the model error of the"
              " differentiated acceleration grows with the held mass; the gripper-only"
              " calibration does not see it), plus, for the payload, the calibrated gripper's"
              " covariance. z of all three default runs, median (worst) over the trials and"
              " payloads: " + _zsummary(r) + ".", "",
              f"Cost per update (median, one core: numpy/BLAS/torch limited to one thread):"
              f" RLS **{c['rls_us']:.1f} us**, RTLS **{c['rtls_us']:.1f} us** on precomputed"
              f" rows; a robot's whole loop after the kinematics (the per-sample numpy"
              " regressor `wrench_rows`, one `StreamingLowpass` step over the rows and"
              f" measurements, the update) {c['rls_with_numpy_rows_us']:.1f} /"
              f" {c['rtls_with_numpy_rows_us']:.1f} us."
              " Target < 100 us:"
              f" **{'met' if tg['update_under_100us_rls']['met'] else 'not met'}**."
              " It is a numpy fast path over preallocated arrays with two LAPACK Cholesky"
              " solves (`dposv`), not torch: checked against a plain torch reference to 1e-10."
              " Parallel filtering adds one `StreamingLowpass` step over the sample's rows and"
              " measurements:"
              f" {c.get('row_filter_wrench_one_sample_us', float('nan')):.1f} us (F/T,"
              f" {c.get('row_filter_wrench_channels', '?')} channels),"
              f" {c.get('row_filter_effort_one_sample_us', float('nan')):.1f} us (efforts,"
              f" {c.get('row_filter_effort_channels', '?')})."
              " Not in those numbers: the motion signals. One per-sample call of the torch"
              " kinematics and regressor takes"
              f" {c.get('torch_kinematics_analytic_one_sample_us', float('nan')) / 1e3:.2f} ms"
              " with the analytic Jdot qd (`SensorKinematics(jdot=\"analytic\")`, what the"
              " driver uses) and"
              f" {c['torch_kinematics_one_sample_us'] / 1e3:.1f} ms with forward-mode AD; the"
              " effort route's per-sample physics (the URDF's torques and the payload rows in"
              " one recursive Newton–Euler pass, `kinematics.ChainDynamics.effort_terms`, plus"
              " the friction rows) takes"
              f" {c.get('effort_physics_one_sample_us', float('nan')) / 1e3:.2f} ms, against"
              f" {c.get('effort_physics_link_by_link_one_sample_us', float('nan')) / 1e3:.1f}"
              " ms for the link-by-link reference (`RobotDynamics`, one kinematics per link;"
              f" tested equal to 1e-10): {_cycles(c)}. The driver runs them vectorised over the"
              " recording (causal per sample, so the numbers are what a loop would give)."
              " The compiled physics the driver's per-sample path uses (`kinematics.FastChain`,"
              " the same recursions as straight-line Python, tested equal to Pinocchio to"
              " 1e-10), called through its numpy-in, numpy-out methods:"
              f" {c.get('fastchain_wrench_one_sample_us', float('nan')):.1f} us (F/T route's"
              " motion and regressor, `wrench_regressor`),"
              f" {c.get('fastchain_effort_one_sample_us', float('nan')):.1f} us (effort route's"
              " torques and payload rows, `effort_terms`) a sample, median (the compiled kernel"
              " alone, without the array conversions, is in `physics_speed.py`: 4-15 us);"
              " the whole online step of the F/T"
              " route (physics, rows, row filter, update, change detection;"
              " `run_online(per_sample=True)`, `identify-online --per-sample`)"
              f" {c.get('driver_step_us_median', float('nan')):.1f} us median,"
              f" {c.get('driver_step_us_p99', float('nan')):.1f} us p99"
              " (`physics_speed.py` has both routes beside Pinocchio).", "",
              "Payload change, spliced at 10 s into one motion (two recordings with the same"
              " seed and motion, `online.swap_payload`): delay from the change to the alarm,"
              " then seconds after the change until the estimate stayed within the tolerance"
              " (com not scored without a payload).", "",
              "| change | F/T RLS: delay [ms], then mass 2 % / 1 % / com [s] | F/T RTLS: delay,"
              " 2 % / 1 % / com | efforts RLS: delay, 2 % / 1 % / com |", "|---|---|---|---|"]
    runs = 0
    false_alarms = 0
    for row in r["swaps"]:
        if "error" in row:
            lines.append(f"| {row['swap']} | {row['error']} | | |")
            continue
        cells = []
        for key in ("wrench_rls", "wrench_rtls", "effort_rls"):
            d = row[key]
            runs += 1
            false_alarms += d["false_alarms"]
            det = d["detections"][0] if d["detections"] else None
            delay = "missed" if det is None or det["delay_s"] is None else (
                f"{1e3 * det['delay_s']:.0f}")
            cells.append(f"{delay}, {_cell(d['convergence'][1])}")
        lines.append(f"| {row['swap']} | " + " | ".join(cells) + " |")
    for row in r["payloads"]:
        for key in ("wrench_rls", "wrench_rtls", "effort_rls", "effort_rtls"):
            for d in row[key]:
                runs += 1
                false_alarms += d["false_alarms"]
    b = r["browser"]
    lines += ["", f"False alarms in the {runs} runs: {false_alarms}. The delay is the causal"
              f" filter's lag ({r.get('filter', {}).get('group_delay_ms', math.nan):.0f} ms"
              " group delay at low frequency, partly) plus the samples the CUSUM needs."
              " The report (`torch_payload.usecases.report.write_report`) of the 2 kg recording"
              " and of"
              " the swap, rendered in headless Chromium (`chromium --headless --screenshot`):"
              f" {b.get('report', b.get('note'))}; {b.get('report_swap', '')}."]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
