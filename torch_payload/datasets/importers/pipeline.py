"""The pipeline from streams to a dataset (:func:`build_dataset`): arm selection and
repairs, time alignment and interpolation, gaps, rest trimming and splitting, and
:func:`write_import`."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt
import pandas as pd

from torch_payload.datasets.errors import DatasetError
from torch_payload.datasets.importers._core import (
    ImportOptions,
    ImportReport,
    ImportResult,
    JointStream,
    WrenchStream,
    _Array,
    _check_clock,
    _seconds,
    check_sensor_range,
)
from torch_payload.datasets.importers.robot import _robot_text, urdf_joint_names
from torch_payload.datasets.io import Dataset, write_dataset
from torch_payload.datasets.metadata import DatasetMetadata, robot_hash
from torch_payload.datasets.schema import (
    ALL_COLUMNS,
    EFFORT_COLUMNS,
    N_JOINTS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    WRENCH_COLUMNS,
    WRENCH_CONVENTION,
    DatasetKind,
)

__all__ = ["build_dataset", "write_import"]

#: Plausible joint-state rates [Hz]: below 1 Hz or above 100 kHz the time unit is wrong.
_RATE_RANGE: Final = (1.0, 1e5)


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``[start, stop)`` of each run of True."""
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _rest_pieces(qd: _Array, rate: float, opts: ImportOptions
                 ) -> tuple[list[tuple[int, int]], int]:
    """``[start, stop)`` sample ranges of one continuous piece after cutting at rests, and
    how many of the rests found (at least ``min_rest_s`` long) were trimmed."""
    n = len(qd)
    still = np.all(np.abs(qd) < opts.rest_velocity_rad_s, axis=1)
    min_len = max(1, math.ceil(opts.min_rest_s * rate))
    keep = round(opts.keep_rest_s * rate)
    rests = [(a, b) for a, b in _runs(still) if b - a >= min_len]
    if rests == [(0, n)]:
        return [(0, n)], 0  # no motion at all: one piece, kept whole
    trimmed = len(rests)
    start, stop = 0, n
    if rests and rests[0][0] == 0:
        start = max(0, rests[0][1] - keep)
        rests = rests[1:]
    if rests and rests[-1][1] == n:
        stop = min(n, rests[-1][0] + keep)
        rests = rests[:-1]
    pieces = []
    for a, b in rests:
        mid = (a + b) // 2
        pieces.append((start, min(a + keep, mid)))
        start = max(b - keep, mid)
    pieces.append((start, stop))
    return [(a, b) for a, b in pieces if b > a], trimmed


def _interp(t_new: _Array, t: _Array, values: _Array) -> _Array:
    return np.stack([np.interp(t_new, t, values[:, k]) for k in range(values.shape[1])], 1)


def _select_arm(joints: JointStream, names: tuple[str, ...], repairs: list[str]
                ) -> tuple[JointStream, tuple[str, ...]]:
    """The stream with the URDF's joints in URDF order and complete rows only."""
    n_cols = joints.q.shape[1] if joints.q.ndim == 2 else -1
    if joints.names is None:
        if n_cols != N_JOINTS:
            raise DatasetError(f"joint states {joints.source!r}: {n_cols} joint columns, expected"
                               f" {N_JOINTS} (the URDF's {list(names)}); refused")
        order = list(range(N_JOINTS))
        dropped: tuple[str, ...] = ()
    else:
        have = list(joints.names)
        if missing := [n for n in names if n not in have]:
            raise DatasetError(
                f"joint states {joints.source!r}: missing joint(s) {missing}; the recording"
                f" names {have}, the URDF's chain has {list(names)}; refused: record every arm"
                f" joint, or pass the URDF the recording was made with (--robot)"
            )
        order = [have.index(n) for n in names]
        dropped = tuple(n for n in have if n not in names)

    def pick(a: _Array | None) -> _Array | None:
        return None if a is None else np.ascontiguousarray(a[:, order])

    q, qd, eff = pick(joints.q), pick(joints.qd), pick(joints.effort)
    assert q is not None
    present = [a for a in (q, qd, eff) if a is not None]
    nan = np.zeros(len(q), dtype=bool)
    for a in present:
        nan |= np.isnan(a).any(axis=1)
    none_at_all = np.all(np.isnan(q), axis=1)  # messages of other publishers (grippers)
    partial = nan & ~none_at_all
    if partial.any():
        repairs.append(f"repaired: dropped {int(partial.sum())} joint-state message(s) of"
                       f" {joints.source!r} that lack some arm joint's value (first at"
                       f" {joints.record} {int(joints.lines[np.flatnonzero(partial)[0]])})")
    keep = ~nan
    if not keep.any():
        raise DatasetError(f"joint states {joints.source!r}: no message holds all arm joints"
                           f" {list(names)}; refused")
    out = dataclasses.replace(
        joints, t=joints.t[keep], names=names, q=q[keep],
        qd=None if qd is None else qd[keep], effort=None if eff is None else eff[keep],
        lines=joints.lines[keep])
    return out, dropped


def _nominal_period(t: _Array, source: str) -> float:
    if len(t) < 3:
        raise DatasetError(f"joint states {source!r}: {len(t)} sample(s), too few; refused")
    dt = float(np.median(np.diff(t)))
    rate = 1.0 / dt
    lo, hi = _RATE_RANGE
    if not lo <= rate <= hi:
        raise DatasetError(
            f"joint states {source!r}: the median step of {dt:.6g} s means {rate:g} Hz, outside"
            f" {lo:g}-{hi:g} Hz; refused: is the time column in another unit? (time_unit="
            f"'ms'/'us'/'ns')"
        )
    return dt


def build_dataset(
    joints: JointStream,
    wrench: WrenchStream | None,
    *,
    robot: str | os.PathLike[str],
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
    options: ImportOptions | None = None,
    source_format: str = "csv",
) -> ImportResult:
    """Align, split and derive; the dataset and a report (see the package docstring).

    Args:
        joints: the joint stream (any joint order when named).
        wrench: the wrench stream, or ``None`` (refused unless
            ``options.allow_missing_wrench``).
        robot: the URDF (path or XML) the recording was made with; its hash goes into the
            metadata and orders the joints.
        base_frame, sensor_frame: the chain whose movable joints are the 6 columns.
        options: :class:`ImportOptions` (defaults explained there).
        source_format: a short name for the metadata (``rtde``, ``ros``, ``wide``).

    Returns:
        :class:`ImportResult`: the :class:`~torch_payload.datasets.Dataset` (trajectory ids
        0.., ``t`` from each trajectory's first sample) and the :class:`ImportReport`.

    Raises:
        DatasetError: a refusal, naming the file, line or joint, and the fix.
    """
    from torch_payload.signal import (  # scipy: imported on use, not with the package
        DEFAULT_CUTOFF_HZ,
        DEFAULT_ORDER,
        differentiate,
        lowpass,
        lowpass_padlen,
    )

    opts = options or ImportOptions()
    cutoff = DEFAULT_CUTOFF_HZ if opts.cutoff_hz is None else opts.cutoff_hz
    order = DEFAULT_ORDER if opts.order is None else opts.order
    text, where = _robot_text(robot)
    names = urdf_joint_names(text, base_frame, sensor_frame)
    if len(names) != N_JOINTS:
        raise DatasetError(f"robot {where}: {len(names)} movable joints between {base_frame!r}"
                           f" and {sensor_frame!r} ({list(names)}), the schema has"
                           f" {N_JOINTS}; refused: pass the URDF of a 6-joint arm, or make"
                           f" the extra joints fixed in it")
    repairs: list[str] = []
    notes: list[str] = list(joints.notes)
    js, dropped = _select_arm(joints, names, repairs)
    for signal, values in (("q", js.q), ("qd", js.qd), ("effort", js.effort)):
        check_sensor_range(values, signal, [f"{signal} of joint {n!r}" for n in names],
                           js.lines, js.source, "joint states", js.record)
    if wrench is not None:
        for signal, axes in (("force", slice(0, 3)), ("torque", slice(3, 6))):
            check_sensor_range(wrench.wrench[:, axes], signal,
                               [f"column {c!r}" for c in wrench.columns[axes]],
                               wrench.lines, wrench.source, "wrench stream", wrench.record)
    _check_clock(js.t, js.lines, js.source, "joint states", record=js.record)
    dt = _nominal_period(js.t, js.source)
    rate = float(np.round(1.0 / dt, 6))
    max_gap = opts.max_gap_periods * dt

    if js.effort is None and not opts.allow_missing_effort:
        raise DatasetError(
            f"joint states {js.source!r}: no joint efforts ({js.effort_source}); refused: give"
            f" efforts, or allow_missing_effort=True (--no-effort) to write zeros (then only"
            f" the wrench source can identify)"
        )
    valid = np.ones(len(js.t), dtype=bool)
    cut_after = np.zeros(len(js.t), dtype=bool)  # a gap between sample i and i+1
    w_t: _Array | None = None
    if wrench is None:
        if not opts.allow_missing_wrench:
            raise DatasetError(
                f"no wrench stream for {js.source!r}; refused: give the F/T sensor's stream"
                f" (--wrench FILE, or its columns in the same file), or allow_missing_wrench="
                f"True (--no-wrench) to write zeros for an efforts-only recording"
            )
    else:
        if wrench.frame == "base_tcp" and opts.wrench_to_sensor is None:
            raise DatasetError(
                f"wrench stream {wrench.source!r}: columns {list(wrench.columns)} are RTDE"
                f" actual_TCP_force: base axes, torque about the TCP, and payload-compensated by"
                f" the controller; refused: log the F/T sensor itself, or pass a"
                f" wrench_to_sensor transform (the CLI builds one from the URDF with"
                f" --tcp-frame) and set the controller's payload to 0 while recording"
            )
        w_t = wrench.t + opts.wrench_time_offset_s
        lo, hi = max(js.t[0], w_t[0]), min(js.t[-1], w_t[-1])
        if lo >= hi:
            raise DatasetError(
                f"the streams do not overlap in time: joint states {js.source!r} span"
                f" {_seconds(js.t[0])} .. {_seconds(js.t[-1])} s, the wrench"
                f" {wrench.source!r} spans {_seconds(w_t[0])} .. {_seconds(w_t[-1])} s"
                f" (offset {opts.wrench_time_offset_s:g} s"
                f" applied); refused: check that both use the same clock, or shift the wrench"
                f" with wrench_time_offset_s (--wrench-time-offset)"
            )
        inside = (js.t >= w_t[0]) & (js.t <= w_t[-1])
        if not inside.all():
            repairs.append(
                f"repaired: cut {int((~inside).sum())} joint-state sample(s) outside the wrench"
                f" stream's span {_seconds(w_t[0])} .. {_seconds(w_t[-1])} s (no"
                f" extrapolation)")
        valid &= inside
        w_dt = np.diff(w_t)
        w_gap = w_dt > opts.max_gap_periods * float(np.median(w_dt)) if len(w_dt) else w_dt > 0
        for k in np.flatnonzero(w_gap):
            hole = (js.t > w_t[k]) & (js.t < w_t[k + 1])
            _gap(opts, "wrench stream", wrench.source, f"{wrench.record} {wrench.lines[k + 1]}",
                 w_t[k], w_t[k + 1], repairs)
            valid &= ~hole
            # the joint samples on both sides of the hole belong to different pieces
            before = np.flatnonzero(js.t <= w_t[k])
            if len(before):
                cut_after[before[-1]] = True
    j_gap = np.diff(js.t) > max_gap
    for k in np.flatnonzero(j_gap):
        _gap(opts, "joint states", js.source, f"{js.record} {js.lines[k + 1]}", js.t[k],
             js.t[k + 1], repairs)
        cut_after[k] = True

    # continuous pieces of valid samples
    breaks = cut_after[:-1] | ~valid[:-1] | ~valid[1:]
    pieces: list[npt.NDArray[np.int64]] = []
    for idx in np.split(np.arange(len(js.t)), np.flatnonzero(breaks) + 1):
        idx = idx[valid[idx]]  # a chunk is all valid, or one invalid sample
        if len(idx):
            pieces.append(idx)
    need = lowpass_padlen(order) + 1
    derived: dict[str, str] = {
        "qdd": (f"signal.differentiate(signal.lowpass(qd, {rate:g} Hz, cutoff"
                f" {cutoff:g} Hz, order {order})) per trajectory"),
    }
    if js.qd is None:
        derived["qd"] = (f"signal.differentiate(signal.lowpass(q, {rate:g} Hz, cutoff"
                         f" {cutoff:g} Hz, order {order})) per continuous piece")
    if wrench is not None:
        derived["wrench"] = ("linear interpolation of the wrench stream onto the joint-state"
                             " times")
    frames: list[pd.DataFrame] = []
    segments: list[list[float]] = []
    resampled = 0
    short = 0
    rests_trimmed = 0
    rest_samples_trimmed = 0
    for idx in pieces:
        t = js.t[idx]
        q = js.q[idx]
        qd = None if js.qd is None else js.qd[idx]
        eff = None if js.effort is None else js.effort[idx]
        if len(t) < need:
            short += 1
            continue
        steps = np.diff(t)
        if np.max(np.abs(steps - dt)) > opts.jitter_tolerance * dt:
            n = math.floor((t[-1] - t[0]) / dt + 1e-9) + 1
            grid = t[0] + dt * np.arange(n)
            q = _interp(grid, t, q)
            qd = None if qd is None else _interp(grid, t, qd)
            eff = None if eff is None else _interp(grid, t, eff)
            t = grid
            resampled += 1
        if qd is None:
            qd = np.asarray(differentiate(lowpass(q, rate, cutoff, order=order),
                                          rate), dtype=np.float64)
        still_qd = np.asarray(lowpass(qd, rate, cutoff, order=order))
        rest_pieces, n_rests = _rest_pieces(still_qd, rate, opts)
        rests_trimmed += n_rests
        rest_samples_trimmed += len(t) - sum(b - a for a, b in rest_pieces)
        for a, b in rest_pieces:
            if b - a < need:
                short += 1
                continue
            ts, qs, qds = t[a:b], q[a:b], qd[a:b]
            qdd = np.asarray(differentiate(lowpass(qds, rate, cutoff, order=order),
                                           rate), dtype=np.float64)
            if wrench is None or w_t is None:
                ws = np.zeros((b - a, 6))
            else:
                ws = opts.wrench_sign * _interp(ts, w_t, wrench.wrench)
                if wrench.frame == "base_tcp":
                    assert opts.wrench_to_sensor is not None
                    ws = np.asarray(opts.wrench_to_sensor(qs, ws), dtype=np.float64)
            es = np.zeros((b - a, N_JOINTS)) if eff is None else eff[a:b]
            tid = len(frames)
            cols: dict[str, Any] = {"trajectory_id": np.full(b - a, tid, dtype=np.int64),
                                    "t": ts - ts[0]}
            for group, values in ((Q_COLUMNS, qs), (QD_COLUMNS, qds), (QDD_COLUMNS, qdd),
                                  (EFFORT_COLUMNS, es), (WRENCH_COLUMNS, ws)):
                for j, name in enumerate(group):
                    cols[name] = values[:, j]
            frames.append(pd.DataFrame(cols, columns=ALL_COLUMNS))
            segments.append([tid, float(ts[0]), float(ts[-1]), int(b - a)])
    if resampled:
        repairs.append(f"repaired: resampled {resampled} piece(s) of joint states onto a uniform"
                       f" {rate:g} Hz grid (steps jittered by more than"
                       f" {100 * opts.jitter_tolerance:g} % of a period); linear interpolation")
        derived["resampling"] = "joint states linearly interpolated onto a uniform grid"
    if rest_samples_trimmed:
        notes.append(f"trimmed {rest_samples_trimmed / rate:.3g} s of stillness from"
                     f" {rests_trimmed} rest(s) longer than {opts.min_rest_s:g} s (all joints"
                     f" |qd| < {opts.rest_velocity_rad_s:g} rad/s), keeping"
                     f" {opts.keep_rest_s:g} s on each side of the motion; a rest between"
                     f" motions splits the recording there (--keep-rest, --rest-duration"
                     f" change this)")
    if short:
        repairs.append(f"repaired: dropped {short} piece(s) shorter than the {need} samples the"
                       f" low-pass filter needs")
    if not frames:
        raise DatasetError(f"joint states {js.source!r}: nothing left after alignment and"
                           f" splitting (every piece shorter than {need} samples); refused")
    frame = pd.concat(frames, ignore_index=True)
    if dropped:
        notes.append(f"dropped non-arm joints {list(dropped)}")
    sign = int(opts.wrench_sign)
    extra: dict[str, Any] = {
        "source_format": source_format,
        "source_files": [js.source] + ([] if wrench is None or wrench.source == js.source
                                       else [wrench.source]),
        "robot_source": where,
        "base_frame": base_frame,
        "sensor_frame": sensor_frame,
        "joint_names": list(names),
        "dropped_joints": list(dropped),
        "effort_source": js.effort_source if js.effort is not None else "none (zeros)",
        "wrench_source": ("none (zeros)" if wrench is None
                          else f"{wrench.source} columns {list(wrench.columns)}"),
        "wrench_frame_source": "none" if wrench is None else wrench.frame,
        "wrench_sign": sign,
        "source_wrench_convention": (WRENCH_CONVENTION if sign == 1 else "body_on_sensor"),
        "wrench_time_offset_s": opts.wrench_time_offset_s,
        "derived": derived,
        "filter": {"cutoff_hz": cutoff, "order": order},
        "splitting": {"rest_velocity_rad_s": opts.rest_velocity_rad_s,
                      "min_rest_s": opts.min_rest_s, "keep_rest_s": opts.keep_rest_s,
                      "max_gap_s": max_gap, "on_gap": opts.on_gap},
        "segments_source_clock": segments,
        "repairs": repairs,
        "notes": notes,
    }
    meta = DatasetMetadata(robot_hash=robot_hash(text), kind=DatasetKind.IMPORTED, seed=None,
                           sample_rate_hz=rate, noise_model="recorded (unknown)", extra=extra)
    ds = Dataset(frame, meta)
    report = ImportReport(samples=len(frame), trajectories=len(frames), sample_rate_hz=rate,
                          source_format=source_format, repairs=tuple(repairs),
                          notes=tuple(notes))
    return ImportResult(dataset=ds, report=report)


def _gap(opts: ImportOptions, what: str, source: str, where: str, t0: float, t1: float,
         repairs: list[str]) -> None:
    """Refuse or record (a repair) a gap ``t0 -> t1`` [s] before ``where`` (``line 602``)."""
    text = (f"a gap of {float(t1 - t0):.6g} s in the {what} {source!r} at {where}"
            f" ({_seconds(t0)} -> {_seconds(t1)} s)")
    if opts.on_gap == "refuse":
        raise DatasetError(f"{text}, longer than {opts.max_gap_periods:g} periods; refused"
                           f" (on_gap='refuse'): cut the file there, or on_gap='split'"
                           f" (--on-gap split) to split the recording at the gap")
    repairs.append(f"repaired: split the recording at {text}")


def write_import(result: ImportResult, out: str | os.PathLike[str]) -> ImportReport:
    """Write an :class:`ImportResult` atomically (:func:`~torch_payload.datasets.write_dataset`)
    and return its report with ``path`` set."""
    ds = result.dataset
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_dataset(ds.frame, ds.metadata, path)
    return dataclasses.replace(result.report, path=path)
