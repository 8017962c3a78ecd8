"""A report a person can read: one self-contained HTML file about one recording.

    from torch_payload.usecases.report import write_report
    write_report("data/payload.parquet", calibration="data/gripper.parquet",
                 out="report.html")

Sections: what was recorded (the metadata), the trajectories (the TCP's path in 3-D),
measured against predicted wrench and joint efforts for one trajectory (Newton–Euler with
the identified payload and gripper; the efforts from the URDF's robot model plus the
payload), the identified payload with its uncertainty against the ground truth, and the
convergence of the online estimate over time. Figures are PNGs embedded as base64 ``data:``
URIs, so the file opens offline and can be mailed as it is. Figures are drawn with
``matplotlib.figure.Figure`` on the Agg canvas (no pyplot, no GUI backend touched).
"""

from __future__ import annotations

import base64
import html
import io
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_payload.datasets import COLUMN_UNITS, EFFORT_COLUMNS, WRENCH_COLUMNS, Dataset
from torch_payload.datasets.io import write_atomically
from torch_payload.rigid_body import PHI_NAMES, InertialParameters, regressor
from torch_payload.usecases._inputs import (
    as_dataset,
    check_calibration_covers,
    check_robot,
    lacks_signal,
    robot_alone,
)

__all__ = ["write_report"]

#: The TCP link of the shipped URDF (sim.model.TCP_FRAME), whose path the report draws.
TCP_FRAME = "tcp"
#: At most this many trajectories are drawn in the 3-D path plot (legibility).
MAX_PATHS = 20

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.8em;
       border-bottom: 1px solid #ccc; padding-bottom: 0.2em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f3f3f3; } img { max-width: 100%; height: auto; }
.muted { color: #666; font-size: 0.9em; } .ok { color: #1a7f37; } .bad { color: #b42318; }
"""


def write_report(
    data: Dataset | str | Path,
    models: Mapping[str, Any] | Sequence[Any] | None = None,
    out: str | Path = "report.html",
    *,
    calibration: Dataset | str | Path | None = None,
    robot: str | Path | None = None,
    trajectory: int | None = None,
    title: str | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
) -> Path:
    """Write the HTML report of recording ``data`` to ``out``; returns its path.

    Args:
        data: the recording (path or :class:`~torch_payload.datasets.Dataset`).
        models: what to show, by name: :class:`~torch_payload.usecases.identify.Identified` (batch
            identification) and :class:`~torch_payload.usecases.online.OnlineRun` (online run)
            objects, as a mapping ``{label: result}`` or a sequence. Default: a batch OLS
            identification (:func:`~torch_payload.usecases.identify.identify_payload`) and an
            online RLS run (:func:`~torch_payload.usecases.online.run_online`), both with
            ``calibration`` when given; with it also the online run from the joint efforts
            alone, when the calibration recording moves every joint (its friction is
            calibrated from it).
        out: the HTML file to write (written to a temporary file, then renamed).
        calibration: a gripper-only recording: the payload alone is identified.
        robot: the URDF the recording was made with (default: the shipped UR5).
        trajectory: the trajectory id of the wrench/effort comparison (default: the first).
        title: the page title (default: the payload's specification).
        base_frame, sensor_frame: the robot's base and F/T measurement frames.

    Raises:
        ValueError: an unknown trajectory id, a model of an unknown type, a recording of
            another robot.
    """
    from torch_payload.description.paths import urdf_text
    from torch_payload.usecases.identify import Identified, identify_payload
    from torch_payload.usecases.online import (
        OnlineRun,
        calibrate,
        run_online,
    )

    ds = as_dataset(data, "data")
    text = urdf_text(robot)
    check_robot(ds, text, "data")
    if models is None:
        frames: dict[str, Any] = {"robot": robot, "base_frame": base_frame,
                                  "sensor_frame": sensor_frame}
        cal = None
        effort_only = lacks_signal(ds, "wrench")
        covers = True
        if calibration is not None:
            calibration = robot_alone(calibration, text)
            try:
                check_calibration_covers(ds, calibration)
            except ValueError:
                if effort_only:  # the efforts are all there is: refused for what it lacks
                    raise
                covers = False  # (F/T data: reported without the efforts-only run)
        if calibration is not None and effort_only:
            # (no fallback: the F/T route would need the wrench the recording lacks)
            cal = calibrate(calibration, effort=True, **frames)
        elif calibration is not None:  # once, for both online runs
            try:
                cal = calibrate(calibration, effort=True, **frames)
            except ValueError:  # a joint that never moves there: no friction, F/T only
                cal = calibrate(calibration, effort=False, **frames)
        if effort_only:
            # joint currents only (a bare arm): the effort route, both ways
            if cal is None or cal.friction is None:
                raise ValueError("calibration: a recording without a wrench is reported "
                                 "from its joint efforts, which needs a robot-alone "
                                 "recording that moves every joint (--calibration)")
            # the report shows the estimate with its std even where `identify` refuses
            # it for uncalibrated gains (its notes say how much of the std they are)
            models = {"batch (OLS, efforts)": identify_payload(
                          ds, calibration=calibration, source="effort",
                          allow_uncertain_gains=True, **frames),
                      "online (RLS, efforts only)": run_online(
                          ds, calibration=cal, source="effort", **frames)}
        else:
            models = {"batch (OLS)": identify_payload(ds, calibration=calibration, **frames),
                      "online (RLS)": run_online(ds, calibration=cal, **frames)}
        if (cal is not None and cal.friction is not None and covers
                and "online (RLS, efforts only)" not in models):
            models["online (RLS, efforts only)"] = run_online(ds, calibration=cal,
                                                              source="effort", **frames)
    items = list(models.items()) if isinstance(models, Mapping) else [
        (f"model {i}", m) for i, m in enumerate(models)]
    batch = [(k, m) for k, m in items if isinstance(m, Identified)]
    online = [(k, m) for k, m in items if isinstance(m, OnlineRun)]
    if bad := [k for k, m in items if not isinstance(m, Identified | OnlineRun)]:
        raise ValueError(f"models: expected Identified or OnlineRun results, got {bad} of "
                         "another type")
    tids = ds.trajectory_ids()
    tid = tids[0] if trajectory is None else int(trajectory)
    if tid not in tids:
        raise ValueError(f"trajectory: {tid} is not in the recording, which holds {tids[:10]}")
    md = ds.metadata
    payload = str(md.extra.get("payload", "unknown payload"))
    heading = title or f"Payload report: {payload}"

    parts: list[str] = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(heading)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(heading)}</h1>",
        f'<p class="muted">torch_payload report, written {_e(time.strftime("%Y-%m-%d %H:%M"))}'
        f"{' from ' + _e(str(ds.path)) if ds.path else ''}. Frames: the F/T measurement frame "
        "(MF) for the body, the robot base for the path. Wrenches are [force; torque] that "
        "the sensor exerts on the body behind it.</p>",
        "<h2>1. What was recorded</h2>", _metadata_table(ds),
        "<h2>2. The trajectories</h2>", _paths_section(ds, text, base_frame),
        f"<h2>3. Measured and predicted wrench and efforts (trajectory {tid})</h2>",
        _prediction_section(ds, text, tid, batch, calibration is not None,
                            (base_frame, sensor_frame)),
        "<h2>4. The identified payload</h2>", _parameters_section(ds, batch, online),
        "<h2>5. The online estimate over time</h2>", _convergence_section(online),
        "</body></html>",
    ]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    html = "\n".join(parts).encode("utf-8")
    write_atomically(out, lambda file: file.write(html))  # never a half report
    return out


# ====================================================================== pieces
def _e(x: object) -> str:
    return html.escape(str(x))


def _png(fig: Any) -> str:
    """The figure as an ``<img>`` with a base64 PNG ``data:`` URI."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="figure" src="data:image/png;base64,{data}">'


def _table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = []
    for row in rows:
        cells = []
        for v in row:
            if isinstance(v, float | int) and not isinstance(v, bool):
                cells.append(f'<td class="num">{_e(_num(float(v)))}</td>')
            else:
                cells.append(f"<td>{v if isinstance(v, _Raw) else _e(v)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


class _Raw(str):
    """A table cell that is already HTML."""


def _num(v: float) -> str:
    if math.isnan(v):
        return "–"
    return f"{v:.6g}"


def _metadata_table(ds: Dataset) -> str:
    md = ds.metadata
    frame = ds.frame
    durations = frame.groupby("trajectory_id")["t"].agg(lambda s: s.iloc[-1] - s.iloc[0])
    rows: list[tuple[str, object]] = [
        ("payload", md.extra.get("payload", "–")),
        ("dataset kind", md.kind), ("trajectories", len(ds.trajectory_ids())),
        ("samples", len(frame)), ("sample rate [Hz]", md.sample_rate_hz),
        ("duration [s] (sum of trajectories)", float(durations.sum())),
        ("noise model", md.noise_model), ("seed", "–" if md.seed is None else md.seed),
        ("robot description (SHA-256)", md.robot_hash[:16] + "…"),
        ("plant", md.extra.get("plant", "–")),
        ("wrench convention", md.wrench_convention),
        ("library version", md.library_version),
    ]
    for name, phi in (("payload", md.phi_payload), ("gripper", md.phi_gripper)):
        if phi is not None and phi[0] > 0:
            b = InertialParameters(torch.tensor(phi, dtype=torch.float64))
            c = (b.com * 1000).tolist()
            rows.append((f"true {name} mass [kg]", float(b.mass)))
            rows.append((f"true {name} centre of mass [mm] (MF)",
                         f"[{c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}]"))
    swap = md.extra.get("payload_swap")
    if isinstance(swap, dict):
        rows.append(("payload swap", f"at t = {swap.get('t')} s of trajectory "
                                     f"{swap.get('trajectory_id')} to {swap.get('payload')}"))
    return _table(("field", "value"), rows)


def _paths_section(ds: Dataset, urdf_text: str, base_frame: str = "base") -> str:
    from matplotlib.figure import Figure

    from torch_payload.kinematics import SensorKinematics

    try:
        kin = SensorKinematics(urdf_text, base_frame, TCP_FRAME)
    except ValueError as err:
        return f'<p class="bad">No TCP path: {_e(err)}</p>'
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    shown = 0
    for tid, traj in ds.trajectories():
        if shown == MAX_PATHS:
            break
        q = torch.tensor(traj[[f"q_{j}" for j in range(1, 7)]].to_numpy(np.float64))
        _, p = kin.pose(q)
        xyz = p.numpy()
        line = ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], lw=1.0, label=f"trajectory {tid}")
        ax.scatter(*xyz[0], color=line[0].get_color(), s=12, marker="o")
        shown += 1
    ax.scatter([0], [0], [0], color="black", marker="^", s=40, label="robot base")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("TCP path in the robot base frame (dots: starts)")
    if shown <= 10:
        ax.legend(fontsize=8, loc="upper left")
    note = (f"<p class=\"muted\">{shown} of {len(ds.trajectory_ids())} trajectories shown.</p>"
            if shown < len(ds.trajectory_ids()) else "")
    return _png(fig) + note


def _prediction_section(ds: Dataset, urdf_text: str, tid: int, batch: list[tuple[str, Any]],
                        has_calibration: bool,
                        frames: tuple[str, str] = ("base", "ft_frame")) -> str:
    """Measured vs predicted wrench (Newton–Euler) and efforts (robot model + payload)."""
    from matplotlib.figure import Figure

    from torch_payload.kinematics import RobotDynamics, SensorKinematics
    from torch_payload.usecases.identify import preprocess

    if not batch:
        return "<p>No batch identification was given, so there is nothing to predict with.</p>"
    label, ident = batch[0]
    one = ds.select([tid])
    try:
        sig = preprocess(one)
        filt = "zero-phase low-pass (as the batch identification)"
    except ValueError:
        sig = preprocess(one, cutoff_hz=None)
        filt = "unfiltered (trajectory too short to filter)"
    dyn = RobotDynamics(urdf_text, *frames)
    kin = SensorKinematics(urdf_text, *frames)
    s = kin(sig.q, sig.qd, sig.qdd)
    Y = regressor(s.w, s.al, s.a, s.g)
    phi = ident.parameters.phi
    if ident.body == "payload":
        g = ident.gripper.parameters.phi if ident.gripper is not None else (
            dyn.phi_behind_sensor().phi)
        phi_payload, phi_sensor = phi, phi + g
    else:
        phi_payload, phi_sensor = phi - dyn.phi_behind_sensor().phi, phi
    wrench = Y @ phi_sensor
    extra = ident.result.extra
    if extra is not None and len(extra) == 6 and ident.source == "wrench":
        wrench = wrench + extra
    effort = (dyn.joint_torques(sig.q, sig.qd, sig.qdd)
              + dyn.payload_regressor(sig.q, sig.qd, sig.qdd) @ phi_payload)
    t = one.frame["t"].to_numpy(np.float64)
    meas_w = one.frame[list(WRENCH_COLUMNS)].to_numpy(np.float64)
    meas_e = one.frame[list(EFFORT_COLUMNS)].to_numpy(np.float64)
    html_parts = [
        f"<p>Predicted from the {_e(label)} result ({_e(ident.body)} "
        f"{'+ calibrated gripper' if ident.body == 'payload' else 'body'}) along the "
        f"recorded joint motion, {filt}. The wrench is Newton–Euler of the body behind the "
        "sensor plus the identified F/T offsets; the efforts are the URDF's robot model "
        "(links, gripper, rotor inertia, nominal friction) plus the payload's "
        "J<sup>T</sup> Y phi. Grey: measured, blue: predicted.</p>"]
    rows = []
    panels = [(WRENCH_COLUMNS, meas_w, wrench.numpy(), "wrench"),
              (EFFORT_COLUMNS, meas_e, effort.numpy(), "efforts")]
    if lacks_signal(ds, "wrench"):
        panels = panels[1:]  # no F/T sensor in this recording
    for names, meas, pred, what in panels:
        fig = Figure(figsize=(11, 4.6), layout="constrained")
        axes = fig.subplots(2, 3, sharex=True)
        for j, name in enumerate(names):
            ax = axes[j // 3][j % 3]
            ax.plot(t, meas[:, j], color="0.55", lw=0.8, label="measured")
            ax.plot(t, pred[:, j], color="tab:blue", lw=1.1, label="predicted")
            ax.set_title(f"{name} [{COLUMN_UNITS.get(name, '')}]", fontsize=9)
            ax.tick_params(labelsize=7)
            res = meas[:, j] - pred[:, j]
            var = float(np.var(meas[:, j]))
            r2 = 1 - float(np.mean(res**2)) / var if var > 0 else math.nan
            rows.append((what, name, float(np.sqrt(np.mean(res**2))), r2,
                         COLUMN_UNITS.get(name, "")))
        for ax in axes[1]:
            ax.set_xlabel("t [s]", fontsize=8)
        axes[0][0].legend(fontsize=7)
        fig.suptitle(f"{what}: measured vs predicted, trajectory {tid}", fontsize=10)
        html_parts.append(_png(fig))
    html_parts.append(_table(("signal", "channel", "RMS error", "R²", "unit"), rows))
    if not has_calibration and ident.body != "payload":
        html_parts.append('<p class="muted">Without a calibration recording the gripper '
                          "of the efforts' model is the URDF's.</p>")
    return "\n".join(html_parts)


def _parameters_section(ds: Dataset, batch: list[tuple[str, Any]],
                        online: list[tuple[str, Any]]) -> str:
    from matplotlib.figure import Figure

    from torch_payload.usecases.identify import parameter_errors

    md = ds.metadata
    swapped = isinstance(md.extra.get("payload_swap"), dict)
    truth_body = None
    results: list[tuple[str, InertialParameters, np.ndarray, str]] = [
        (label, ident.parameters, ident.result.std[:10].numpy(), ident.body)
        for label, ident in batch] + [
        (label, run.final, run.std[-1, :10], run.body) for label, run in online]
    for _, run in online:
        bodies = [b for _, _, b in run.truth if b is not None]
        if truth_body is None and bodies:
            truth_body = bodies[-1]  # the truth at the end of the run
    for _, ident in batch:
        if truth_body is None and ident.truth is not None and not swapped:
            truth_body = ident.truth
    if not results:
        return "<p>No results were given.</p>"
    if truth_body is None and md.phi_payload is not None and not swapped:
        truth_body = InertialParameters(torch.tensor(md.phi_payload, dtype=torch.float64))
    units = ("kg", "kg m", "kg m", "kg m", "kg m²", "kg m²", "kg m²", "kg m²", "kg m²",
             "kg m²")
    header = ["parameter", "unit"] + [f"{lb} ± std" for lb, *_ in results] + (
        ["ground truth"] if truth_body is not None else [])
    rows: list[list[object]] = []
    for i, name in enumerate(PHI_NAMES):
        row: list[object] = [name, units[i]]
        for _, body, std, _ in results:
            row.append(f"{float(body.phi[i]):.6g} ± {float(std[i]):.2g}")
        if truth_body is not None:
            row.append(float(truth_body.phi[i]))
        rows.append(row)
    parts = [f"<p>Body: {_e(results[0][3])} (about the MF origin, MF axes). The std is each "
             "method's own: the batch solver's (weighted least squares, estimated noise), the "
             "online estimator's model covariance at the end of the run.</p>",
             _table(header, rows)]
    for label, ident in batch:  # the verdict of each batch fit (per axis or per joint)
        fq = getattr(ident, "fit_quality", None)
        if fq is not None:
            ratios = ", ".join(f"{a} {r:.2g}x" for a, r in zip(fq.axes, fq.ratio, strict=True))
            parts.append(f'<p class="{"bad" if fq.fired else "muted"}">{_e(label)}: '
                         f"{_e(fq.verdict())} (residual rms / expected noise: {ratios}).</p>")
        if getattr(ident, "static", False):
            parts.append(f'<p class="bad">{_e(label)}: a static recording; only the mass and '
                         "the centre of mass across gravity are identified (the other rows' "
                         "std is NaN).</p>")
    if swapped:
        parts.insert(1, '<p class="bad">The payload changes during this recording: the ground '
                        "truth shown is the one at its end. A batch identification assumes one "
                        "body throughout, so its numbers mix the two.</p>")
    if truth_body is not None and float(truth_body.mass) > 0:
        err_rows = []
        for label, body, _, _ in results:
            if float(body.mass) <= 0:
                err_rows.append((label, math.nan, math.nan, math.nan))
                continue
            e = parameter_errors(body, truth_body)
            err_rows.append((label, e["mass_error_pct"], e["com_error_mm"],
                             e["inertia_error_pct"]))
        parts.append(_table(("result", "mass error [%]", "centre of mass error [mm]",
                             "inertia error (about the c.o.m., rel. Frobenius) [%]"), err_rows))
    # mass and centre of mass, 2 sigma error bars, against the truth
    fig = Figure(figsize=(11, 3.2), layout="constrained")
    axes = fig.subplots(1, 4)
    labels = [lb for lb, *_ in results]
    xs = np.arange(len(results))
    for j, (ax, what) in enumerate(zip(axes, ("mass [kg]", "c_x [mm]", "c_y [mm]", "c_z [mm]"),
                                       strict=True)):
        vals, errs = [], []
        for _, body, std, _ in results:
            m = float(body.mass)
            if j == 0:
                vals.append(m)
                errs.append(2 * float(std[0]))
            else:
                # first-order propagation of the std of m c_j and m: c = h / m
                h = float(body.phi[j])
                sc = math.hypot(float(std[j]) / m, h * float(std[0]) / m**2) if m > 0 else 0
                vals.append(1000 * h / m if m > 0 else math.nan)
                errs.append(2000 * sc)
        ax.errorbar(xs, vals, yerr=errs, fmt="o", capsize=4, color="tab:blue",
                    label="estimate ± 2σ")
        if truth_body is not None and float(truth_body.mass) > 0:
            tv = float(truth_body.mass) if j == 0 else 1000 * float(truth_body.com[j - 1])
            ax.axhline(tv, color="tab:red", lw=1, ls="--", label="truth")
        ax.set_xticks(xs, labels, rotation=20, fontsize=7)
        ax.set_title(what, fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7)
    parts.append(_png(fig))
    return "\n".join(parts)


def _convergence_section(online: list[tuple[str, Any]]) -> str:
    from matplotlib.figure import Figure

    if not online:
        return "<p>No online run was given.</p>"
    parts = []
    for label, run in online:
        t = run.t
        mt, ct = run.truth_at()
        m, sm = run.estimate[:, 0], run.std[:, 0]
        com = run.com()
        fig = Figure(figsize=(11, 7.5), layout="constrained")
        ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
        ax1.fill_between(t, m - 2 * sm, m + 2 * sm, color="tab:blue", alpha=0.2, lw=0,
                         label="± 2σ")
        ax1.plot(t, m, color="tab:blue", lw=1.2, label="online estimate")
        ax1.plot(t, mt, color="tab:red", ls="--", lw=1, label="truth")
        finite = np.isfinite(mt)
        if finite.any():
            lo, hi = float(np.nanmin(mt)), float(np.nanmax(mt))
            pad = max(0.25 * (hi - lo), 0.1 * max(abs(hi), 0.1))
            ax1.set_ylim(lo - pad, hi + pad)
        ax1.set_ylabel("mass [kg]")
        ax1.legend(fontsize=8, loc="lower right")
        for j, (c, name) in enumerate(zip(("tab:blue", "tab:orange", "tab:green"), "xyz",
                                          strict=True)):
            ax2.plot(t, 1000 * com[:, j], color=c, lw=1.0, label=f"c_{name}")
            ax2.plot(t, 1000 * ct[:, j], color=c, lw=0.8, ls="--")
        if np.isfinite(ct).any():
            lo, hi = float(np.nanmin(1000 * ct)), float(np.nanmax(1000 * ct))
            ax2.set_ylim(lo - 40, hi + 40)
        ax2.set_ylabel("centre of mass [mm]\n(dashed: truth)")
        ax2.legend(fontsize=8, loc="lower right", ncol=3)
        ax3.semilogy(t, np.maximum(run.nis, 1e-3), color="0.3", lw=0.6)
        ax3.set_ylabel("normalised\ninnovation²")
        ax3.set_xlabel("t [s]")
        for ax in (ax1, ax2, ax3):
            for ts in run.swaps:
                ax.axvline(ts, color="tab:red", lw=1, alpha=0.6)
            for ta in run.alarms:
                ax.axvline(ta, color="tab:purple", lw=1, ls=":")
        fig.suptitle(f"{label}: {run.method} on the {run.source} route, memory "
                     f"{1 / max(1 - run.forgetting, 1e-12) / run.rate_hz:.3g} s "
                     "(red lines: payload changes, purple dotted: detections)", fontsize=10)
        parts.append(_png(fig))
        rows = []
        for i, seg in enumerate(run.convergence):
            def fmt(v: float | None) -> str:
                return "not reached" if v is None else f"{v:.2f}"
            tr = seg.get("truth")
            rows.append((i, f"{seg['t_start']:.2f}",
                         "–" if tr is None else f"{tr['mass_kg']:.4g}",
                         fmt(seg["mass_2pct_s"]), fmt(seg["mass_1pct_s"]),
                         fmt(seg["com_5mm_s"]), seg["final_mass_error_pct"],
                         seg["final_com_error_mm"]))
        parts.append(_table(("segment", "from [s]", "true mass [kg]", "mass within 2 % [s]",
                             "mass within 1 % [s]", "c.o.m. within 5 mm [s]",
                             "final mass error [%]", "final c.o.m. error [mm]"), rows))
        if run.detections:
            parts.append(_table(
                ("payload change at [s]", "detected at [s]", "delay [ms]"),
                [(f"{d['t_swap']:.3f}", "missed" if d["t_alarm"] is None else
                  f"{d['t_alarm']:.3f}", "–" if d["delay_s"] is None else
                  f"{1000 * d['delay_s']:.0f}") for d in run.detections]))
        parts.append(f"<p class=\"muted\">False alarms: {run.false_alarms}. One update took "
                     f"{run.update_us_median:.1f} µs (median) on this machine. "
                     + " ".join(_e(n) for n in run.notes) + "</p>")
    return "\n".join(parts)
