"""The shared core of the importers: the two streams every format reads into
(:class:`JointStream`, :class:`WrenchStream`), the options, report and result types of the
pipeline, and the CSV reading helpers and clock checks that all formats use."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from torch_payload.datasets.errors import DatasetError
from torch_payload.datasets.io import Dataset
from torch_payload.datasets.schema import N_JOINTS

__all__ = [
    "SENSOR_LIMITS",
    "TIME_UNITS",
    "ImportOptions",
    "ImportReport",
    "ImportResult",
    "JointStream",
    "WrenchHook",
    "WrenchStream",
    "check_sensor_range",
]

_Array = npt.NDArray[np.float64]

#: Time units of a source's time column, as factors to seconds.
TIME_UNITS: Final[Mapping[str, float]] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

#: Column-name aliases, compared after :func:`_norm` (lowercase, letters and digits only).
#: Time columns in order of preference: a message's header stamp before receipt time.
_TIME_ALIASES: Final = (
    "headerstamp",
    "fieldheaderstamp",
    "stamp",
    "timestamp",
    "time",
    "t",
)
#: Suffixes that identify each wrench component (after :func:`_norm`), fx .. tz.
_WRENCH_SUFFIXES: Final = (
    ("forcex", "fx"),
    ("forcey", "fy"),
    ("forcez", "fz"),
    ("torquex", "tx", "mx"),
    ("torquey", "ty", "my"),
    ("torquez", "tz", "mz"),
)
_AXES: Final = ("fx", "fy", "fz", "tx", "ty", "tz")

WrenchHook = Callable[[_Array, _Array], _Array]


# --------------------------------------------------------------------------- streams


@dataclass(frozen=True)
class JointStream:
    """Joint states as recorded, before alignment.

    Attributes:
        t: (N,) [s] sample times on the source's clock, strictly increasing.
        names: the joint of each column, or ``None`` when the columns are already the
            URDF chain's movable joints in order (RTDE, an unnamed wide CSV).
        q: (N, n) [rad]. May hold NaN only where a long-form source's message lacked that
            joint (handled by :func:`build_dataset`).
        qd: (N, n) [rad/s], or ``None`` when not recorded (then derived).
        effort: (N, n) [N m], or ``None`` when not recorded.
        lines: (N,) the file line of each sample (header = line 1), or the number of its
            message in a ROS bag's topic (1 = the first), for messages.
        source: the file (a bag: ``path:topic``), for messages and the metadata.
        effort_source: what the effort columns are (for the metadata).
        notes: facts about the source that the metadata should keep.
        record: what :attr:`lines` count, ``"line"`` (CSV) or ``"message"`` (ROS bag).
    """

    t: _Array
    names: tuple[str, ...] | None
    q: _Array
    qd: _Array | None
    effort: _Array | None
    lines: npt.NDArray[np.int64]
    source: str
    effort_source: str = "none"
    notes: tuple[str, ...] = ()
    record: Literal["line", "message"] = "line"


@dataclass(frozen=True)
class WrenchStream:
    """A wrench stream as recorded.

    Attributes:
        t: (M,) [s] sample times on the source's clock, strictly increasing.
        wrench: (M, 6) ``[force (N), torque (N m)]`` in the source's sign convention.
        lines: (M,) file line of each sample (or message number, as in
            :class:`JointStream`).
        source: the file (a bag: ``path:topic``).
        columns: the six source columns (or message fields), fx .. tz.
        frame: ``"sensor"``: in the F/T measurement frame, torque about its origin;
            ``"base_tcp"``: base axes, torque about the TCP (RTDE ``actual_TCP_force``),
            which needs :attr:`ImportOptions.wrench_to_sensor`.
        record: what :attr:`lines` count, ``"line"`` or ``"message"``.
    """

    t: _Array
    wrench: _Array
    lines: npt.NDArray[np.int64]
    source: str
    columns: tuple[str, ...]
    frame: Literal["sensor", "base_tcp"] = "sensor"
    record: Literal["line", "message"] = "line"


@dataclass(frozen=True)
class ImportOptions:
    """How :func:`build_dataset` aligns, splits and derives (see the package docstring).

    Defaults, with the reason for each number:

    - ``rest_velocity_rad_s = 0.01``: a joint at standstill reads well below 0.01 rad/s
      (0.57 deg/s) of velocity noise, an identification motion moves at tenths of rad/s
      or more; 0.01 sits between (an assumption about the encoder noise, not a UR figure).
    - ``min_rest_s = 1.0``: all six joints pass through zero velocity together only at a
      real stop, and then for far less than a second in a smooth motion.
    - ``keep_rest_s = 0.5``: stillness kept on each side of a cut; longer than the zero-phase
      low-pass filter's edge transient (about ``rate / cutoff`` samples, 0.1 s at 10 Hz).
    - ``max_gap_periods = 2.5``: one missed sample makes a step of 2 periods; 2.5 tolerates
      that plus jitter, anything longer is a gap.
    - ``jitter_tolerance = 0.01``: steps within 1 % of the nominal period count as uniform;
      beyond that the joint states are resampled onto a uniform grid.
    - ``cutoff_hz``, ``order``: ``None`` means the identification's own defaults
      (:data:`~torch_payload.signal.DEFAULT_CUTOFF_HZ`,
      :data:`~torch_payload.signal.DEFAULT_ORDER`), looked up when used (scipy's filters
      are imported then, not with :mod:`torch_payload.datasets`).

    Attributes:
        wrench_sign: ``+1`` (the source reports the sensor's wrench on the body) or ``-1``
            (it reports the body's wrench on the sensor: the data are negated).
        wrench_time_offset_s: added to the wrench stream's times before alignment [s]
            (for a sensor whose clock runs offset from the robot's).
        on_gap: ``"split"`` (default) or ``"refuse"``.
        allow_missing_wrench: write zeros when there is no wrench stream (an efforts-only
            recording for ``identify --source effort``), instead of refusing.
        allow_missing_effort: write zeros when there are no efforts, instead of refusing.
        wrench_to_sensor: ``f(q (N, 6) rad, wrench (N, 6)) -> (N, 6)``: maps a ``base_tcp``
            wrench into the measurement frame (the CLI builds it from the URDF).
    """

    rest_velocity_rad_s: float = 0.01
    min_rest_s: float = 1.0
    keep_rest_s: float = 0.5
    max_gap_periods: float = 2.5
    jitter_tolerance: float = 0.01
    on_gap: Literal["split", "refuse"] = "split"
    wrench_sign: float = 1.0
    wrench_time_offset_s: float = 0.0
    cutoff_hz: float | None = None
    order: int | None = None
    allow_missing_wrench: bool = False
    allow_missing_effort: bool = False
    wrench_to_sensor: WrenchHook | None = None

    def __post_init__(self) -> None:
        if self.wrench_sign not in (1, -1):
            raise DatasetError(
                f"wrench_sign: expected +1 or -1, got {self.wrench_sign!r}; refused: pass -1"
                " to negate a sensor that reports the body's wrench on the sensor"
            )
        if self.on_gap not in ("split", "refuse"):
            raise DatasetError(f"on_gap: expected 'split' or 'refuse', got {self.on_gap!r}")
        for name in ("rest_velocity_rad_s", "min_rest_s", "max_gap_periods", "cutoff_hz"):
            value = getattr(self, name)
            if value is None and name == "cutoff_hz":
                continue
            if not (math.isfinite(value) and value > 0):
                raise DatasetError(f"{name}: expected a positive number, got {value!r}")
        if not (math.isfinite(self.keep_rest_s) and self.keep_rest_s >= 0):
            raise DatasetError(f"keep_rest_s: expected >= 0 s, got {self.keep_rest_s!r}")
        if not (math.isfinite(self.jitter_tolerance) and 0 <= self.jitter_tolerance < 0.5):
            raise DatasetError(
                f"jitter_tolerance: expected a fraction of a period in [0, 0.5), got"
                f" {self.jitter_tolerance!r}"
            )
        if not math.isfinite(self.wrench_time_offset_s):
            raise DatasetError(
                f"wrench_time_offset_s: expected a finite number of seconds, got"
                f" {self.wrench_time_offset_s!r}"
            )


@dataclass(frozen=True)
class ImportReport:
    """What an import did: counts, rate, repairs, notes; ``path`` once written."""

    samples: int
    trajectories: int
    sample_rate_hz: float
    source_format: str
    repairs: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    path: Path | None = None

    def line(self) -> str:
        """One line for the command line."""
        where = "" if self.path is None else f"wrote {self.path}: "
        fixes = f"; {len(self.repairs)} repair(s)" if self.repairs else ""
        return (f"{where}{self.trajectories} trajectories, {self.samples} samples at "
                f"{self.sample_rate_hz:g} Hz from {self.source_format}{fixes}")


@dataclass(frozen=True)
class ImportResult:
    """The imported :class:`~torch_payload.datasets.Dataset` and its :class:`ImportReport`."""

    dataset: Dataset
    report: ImportReport


# --------------------------------------------------------------------------- CSV reading


def _norm(name: str) -> str:
    """Column name for matching: lowercase letters and digits only."""
    return re.sub(r"[^a-z0-9]", "", str(name).lower())


def _read_csv(path: str | os.PathLike[str], what: str, *, header: bool = True
              ) -> pd.DataFrame:
    """A CSV as a frame of strings-or-numbers, delimiter sniffed from the first line.

    ``header=False``: the file has no header row; the columns are named by their 1-based
    position (``"1"``, ``"2"``, ...)."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{what} {str(p)!r}: no such file; refused: check the path")
    with p.open("r", encoding="utf-8", errors="replace") as fh:
        first = fh.readline()
    if not first.strip():
        raise DatasetError(f"{what} {str(p)!r}: empty file or empty header line; refused")
    sep: str
    if "," in first:
        sep = ","
    elif ";" in first:
        sep = ";"
    elif "\t" in first:
        sep = "\t"
    else:
        sep = r"\s+"  # UR's RTDE client writes space-separated columns
    # round_trip: a number reads back as the float64 that wrote it (pandas 2's default C
    # parser may be one unit in the last place off), so that a CSV export and the recording
    # it came from (a ROS bag) import to the same dataset; pandas 3 parses exactly by
    # default (and deprecates the option), the python engine's float() is exact already
    exact = sep != r"\s+" and int(pd.__version__.split(".")[0]) < 3
    fast = {"float_precision": "round_trip"} if exact else {}
    try:
        frame = pd.read_csv(p, sep=sep, engine="python" if sep == r"\s+" else "c",
                            skip_blank_lines=False, header=0 if header else None, **fast)
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        raise DatasetError(f"{what} {str(p)!r}: not a readable CSV ({exc}); refused") from exc
    frame.columns = ([str(c).strip() for c in frame.columns] if header
                     else [str(i + 1) for i in range(frame.shape[1])])
    if frame.columns.has_duplicates:
        dup = sorted({c for c in frame.columns[frame.columns.duplicated()]})
        raise DatasetError(f"{what} {str(p)!r}: duplicate column(s) {dup}; refused")
    if not len(frame):
        raise DatasetError(f"{what} {str(p)!r}: a header but no data rows; refused")
    return frame


def _lines(frame: pd.DataFrame) -> npt.NDArray[np.int64]:
    """File line of each row: the header is line 1, the first data row line 2."""
    return np.asarray(frame.index.to_numpy(), dtype=np.int64) + 2


def _numeric(frame: pd.DataFrame, columns: Sequence[str], source: str, what: str,
             *, allow_missing: bool = False) -> _Array:
    """(N, len(columns)) float64 of these columns; refuse text, NaN, inf (naming the line)."""
    out = np.empty((len(frame), len(columns)), dtype=np.float64)
    lines = _lines(frame)
    for k, col in enumerate(columns):
        raw = frame[col]
        values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)
        bad = ~np.isfinite(values)
        if allow_missing:
            bad &= raw.notna().to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            cell = raw.iloc[i]  # text as quoted text, a number (inf, nan) as a number
            shown = repr(cell) if isinstance(cell, str) else str(cell)
            raise DatasetError(
                f"{what} {source!r}: column {col!r} has {int(bad.sum())} value(s) that are not"
                f" finite numbers (first at line {int(lines[i])}: {shown}); refused:"
                f" drop or repair those rows"
            )
        out[:, k] = values
    return out


#: What no robot arm's sensors read, per signal: (limit, unit, what to check). A value
#: beyond it is a unit or parsing error (degrees read as radians, a counter read as a
#: value, an overflow), not a measurement. Generous on purpose: a multi-turn continuous
#: joint stays far below 100 rad (16 turns), a UR joint below 3.2 rad/s and 330 N m, a
#: large industrial arm below 10 rad/s and a few kN m; a wrist F/T sensor's range is
#: 100-2,500 N and 10-300 N m (ATI's, Robotiq's, OnRobot's datasheets).
SENSOR_LIMITS: Final[Mapping[str, tuple[float, str, str]]] = {
    "q": (100.0, "rad", "the angle unit (--columns angle_unit=deg for degrees)"),
    "qd": (100.0, "rad/s", "the angle and time units"),
    "effort": (1e4, "N m", "the torque constants (--torque-constants) and the effort columns"),
    "force": (1e4, "N", "the wrench columns and their unit"),
    "torque": (1e4, "N m", "the wrench columns and their unit (N m, not N mm)"),
}


def check_sensor_range(values: _Array | None, signal: str, columns: Sequence[str],
                       lines: npt.NDArray[np.int64], source: str, what: str,
                       record: str = "line") -> None:
    """Refuse a value beyond :data:`SENSOR_LIMITS` (NaN is left to the other checks).

    Args:
        values: (N, k) in SI units, or ``None`` (not recorded: nothing to check).
        signal: a key of :data:`SENSOR_LIMITS`.
        columns: the k column (or joint) names, for the message.
        lines: (N,) the file line (or message number) of each row.

    Raises:
        DatasetError: naming the file, the column, the line and the value found.
    """
    if values is None or not len(values):
        return
    limit, unit, check = SENSOR_LIMITS[signal]
    with np.errstate(invalid="ignore"):
        bad = np.abs(values) > limit
    if not bad.any():
        return
    row, col = (int(x[0]) for x in np.nonzero(bad))
    raise DatasetError(
        f"{what} {source!r}: {columns[col]} is {values[row, col]:g} {unit} at {record}"
        f" {int(lines[row])} ({int(bad.sum())} value(s) beyond {limit:g} {unit}, which no"
        f" sensor reads); refused: check {check}, or drop those rows"
    )


def _unknown_layout(what: str, source: str, found: Sequence[str], expected: str) -> DatasetError:
    shown = list(found)[:40]
    more = f" (+{len(found) - 40} more)" if len(found) > 40 else ""
    return DatasetError(
        f"{what} {source!r}: unknown column layout; found columns {shown}{more}; expected"
        f" {expected}; refused: rename the columns or use the wide format with a column"
        f" mapping (--format wide --columns ...)"
    )


def _find(columns: Sequence[str], aliases: Sequence[str]) -> str | None:
    """The first column (in alias order) whose normalised name, or last dotted part, is an
    alias."""
    for alias in aliases:
        for col in columns:
            last = re.split(r"[./]", col)[-1]
            if _norm(col) == alias or _norm(last) == alias:
                return col
    return None


def _time_columns(columns: Sequence[str]) -> tuple[str, ...] | None:
    """``(sec, nanosec)`` of a ROS stamp, or ``(time,)``; ``None`` when there is neither."""
    for sec_suffix, nsec_suffix in (("stampsec", "stampnanosec"), ("stampsecs", "stampnsecs")):
        sec = [c for c in columns if _norm(c).endswith(sec_suffix)]
        nsec = [c for c in columns if _norm(c).endswith(nsec_suffix)]
        if len(sec) == 1 and len(nsec) == 1:
            return (sec[0], nsec[0])
    col = _find(columns, _TIME_ALIASES)
    return None if col is None else (col,)


def _times(frame: pd.DataFrame, cols: tuple[str, ...], unit: str, source: str,
           what: str) -> _Array:
    if unit not in TIME_UNITS:
        raise DatasetError(f"time_unit: expected one of {', '.join(TIME_UNITS)}, got {unit!r}")
    if len(cols) == 2:
        v = _numeric(frame, cols, source, what)
        return v[:, 0] + 1e-9 * v[:, 1]
    return _numeric(frame, cols, source, what)[:, 0] * TIME_UNITS[unit]


def _seconds(x: float) -> str:
    """A time or duration [s] for a message, as a plain number to the microsecond
    (``127.562``, not ``np.float64(127.562)`` nor float noise in the last digits)."""
    text = f"{float(x):.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def _check_clock(t: _Array, lines: npt.NDArray[np.int64], source: str, what: str,
                 *, record: str = "line") -> None:
    """Refuse a clock that runs backwards, naming the line (or message, ``record``)."""
    step = np.diff(t)
    back = step < 0
    if back.any():
        i = int(np.flatnonzero(back)[0]) + 1
        raise DatasetError(
            f"{what} {source!r}: the clock runs backwards at {record} {int(lines[i])}: t ="
            f" {_seconds(t[i])} s after {_seconds(t[i - 1])} s at {record}"
            f" {int(lines[i - 1])} (a step of {float(step[i - 1]):.3g} s;"
            f" {int(back.sum())} such step(s)); refused: a recording's time must not"
            f" decrease (sort the file by time if its rows were shuffled, or cut it there)"
        )


def _drop_repeats(t: _Array, values: Sequence[_Array | None], lines: npt.NDArray[np.int64],
                  source: str, what: str, repairs: list[str], *, record: str = "line"
                  ) -> npt.NDArray[np.bool_]:
    """Mask keeping the first of repeated timestamps; refuse repeats with other values."""
    same = np.concatenate(([False], np.diff(t) == 0))
    if not same.any():
        return ~same
    for v in values:
        if v is None:
            continue
        differ = same & np.any(np.concatenate((np.zeros((1, v.shape[1]), bool),
                                               np.diff(v, axis=0) != 0)), axis=1)
        differ &= ~np.isnan(v).any(axis=1)
        if differ.any():
            i = int(np.flatnonzero(differ)[0])
            raise DatasetError(
                f"{what} {source!r}: two samples with the same time {_seconds(t[i])} s but"
                f" different values ({record}s {int(lines[i - 1])} and {int(lines[i])});"
                f" refused: the clock does not advance, fix the time stamps"
            )
    repairs.append(f"repaired: dropped {int(same.sum())} repeated sample(s) of {what}"
                   f" {source!r} (same time and values as the sample before)")
    return ~same


def _wrench_by_name(columns: Sequence[str], source: str, what: str) -> list[str] | None:
    """The six columns whose names end in the fx .. tz suffixes, or ``None`` if any lacks."""
    found: list[str] = []
    for axis, suffixes in zip(_AXES, _WRENCH_SUFFIXES, strict=True):
        hits = [c for c in columns if any(_norm(c).endswith(s) for s in suffixes)]
        if len(hits) > 1:
            exact = [c for c in hits if _norm(c) in suffixes]
            hits = exact if len(exact) == 1 else hits
        if len(hits) > 1:
            raise DatasetError(
                f"{what} {source!r}: {len(hits)} columns could be the {axis} component"
                f" ({hits}); refused: name the six wrench columns explicitly"
            )
        if not hits:
            return None
        found.append(hits[0])
    return found


def _columns6(columns: Sequence[Any], what: str) -> list[str]:
    cols = [str(c) for c in columns]
    if len(cols) != N_JOINTS:
        raise DatasetError(f"{what}: expected {N_JOINTS} column names, got {len(cols)}: {cols}")
    return cols


def _names6(names: Sequence[Any]) -> tuple[str, ...]:
    out = tuple(str(n) for n in names)
    if len(out) != N_JOINTS or len(set(out)) != N_JOINTS:
        raise DatasetError(f"joints: expected {N_JOINTS} distinct joint names, got {list(out)}")
    return out
