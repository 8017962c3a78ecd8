"""Parquet I/O of sensor datasets: validated, deterministic, atomic.

A dataset file is one Parquet file with the 32 columns of
:data:`~torch_payload.datasets.ALL_COLUMNS` in that order (``trajectory_id`` int64, the
rest float64, no index) and the :class:`~torch_payload.datasets.DatasetMetadata` JSON
under the key ``b"torch_payload"`` of the schema's key-value metadata. Identical input
gives byte-identical files: nothing time- or host-dependent is written (pyarrow stores
only its own version in ``created_by``).
"""

from __future__ import annotations

import dataclasses
import errno
import os
import re
import secrets
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from torch_payload.datasets.errors import DatasetError, DatasetWriteError
from torch_payload.datasets.metadata import DatasetMetadata
from torch_payload.datasets.schema import (
    ALL_COLUMNS,
    COLUMN_DTYPES,
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
)

__all__ = [
    "METADATA_KEY",
    "Dataset",
    "concat_datasets",
    "read_dataset",
    "remove_stale_temporaries",
    "write_atomically",
    "write_dataset",
]

#: Key of the metadata JSON in the Parquet schema's key-value metadata.
METADATA_KEY: Final = b"torch_payload"

#: Compression of dataset files. zstd: smaller than snappy on float sensor data at a similar
#: read speed; any pyarrow build with Parquet support ships it.
_COMPRESSION: Final = "zstd"

_ARROW_TYPES: Final = {"int64": pa.int64(), "float64": pa.float64()}
#: Arrow schema of a dataset file (without its metadata); every column is required.
_ARROW_SCHEMA: Final = pa.schema(
    [pa.field(name, _ARROW_TYPES[COLUMN_DTYPES[name]], nullable=False) for name in ALL_COLUMNS]
)

#: Tensor groups of :meth:`Dataset.tensors`: key -> the (N, 6) columns.
_TENSOR_GROUPS: Final = (
    ("q", Q_COLUMNS),
    ("qd", QD_COLUMNS),
    ("qdd", QDD_COLUMNS),
    ("effort", EFFORT_COLUMNS),
    ("wrench", WRENCH_COLUMNS),
)

_FIX_WRITE: Final = "rewrite it with torch_payload.datasets.write_dataset"


# --------------------------------------------------------------------------- validation


def _coerce_frame(frame: pd.DataFrame, where: str) -> pd.DataFrame:
    """A new frame: exactly ALL_COLUMNS in order, schema dtypes, RangeIndex; or refuse."""
    if not isinstance(frame, pd.DataFrame):
        raise DatasetError(f"{where}: expected a pandas DataFrame, got {type(frame).__name__}")
    if frame.columns.has_duplicates:
        dup = sorted({str(c) for c in frame.columns[frame.columns.duplicated()]})
        raise DatasetError(f"{where}: duplicate column(s) {dup}; keep one of each")
    present = set(frame.columns)
    if missing := [c for c in ALL_COLUMNS if c not in present]:
        raise DatasetError(
            f"{where}: missing column(s) {missing}; a dataset has the {len(ALL_COLUMNS)}"
            f" columns of torch_payload.datasets.ALL_COLUMNS"
        )
    if extra := [str(c) for c in frame.columns if c not in set(ALL_COLUMNS)]:
        raise DatasetError(
            f"{where}: unexpected column(s) {extra}; the schema has exactly the columns of"
            f" torch_payload.datasets.ALL_COLUMNS: drop them (frame.drop(columns=...)) or"
            f" keep them in a file of their own"
        )
    out: dict[str, np.ndarray] = {}
    for name in ALL_COLUMNS:
        out[name] = _coerce_column(frame[name], name, where)
    return pd.DataFrame(out, columns=ALL_COLUMNS)


def _coerce_column(series: pd.Series, name: str, where: str) -> np.ndarray:
    dtype = series.dtype
    numeric = pd.api.types.is_numeric_dtype(dtype) and not pd.api.types.is_bool_dtype(dtype)
    if not numeric:
        raise DatasetError(
            f"{where}: column {name!r} has dtype {dtype}, expected {COLUMN_DTYPES[name]}"
            f" (or a numeric dtype that converts to it); convert it with"
            f" pd.to_numeric(frame[{name!r}])"
        )
    if COLUMN_DTYPES[name] == "float64":
        # Nullable dtypes' NA becomes NaN here and is refused by _check_frame.
        return series.to_numpy(dtype=np.float64, na_value=np.nan)
    # trajectory_id: any integer dtype, or floats that hold whole numbers.
    if pd.api.types.is_integer_dtype(dtype):
        if n_na := int(series.isna().sum()):
            raise DatasetError(
                f"{where}: column {name!r} has {n_na} missing value(s); every row needs a"
                f" trajectory id"
            )
        if len(series) and int(series.max()) > np.iinfo(np.int64).max:
            raise DatasetError(f"{where}: column {name!r} has values beyond int64")
        return series.to_numpy(dtype=np.int64)
    values = series.to_numpy(dtype=np.float64, na_value=np.nan)
    bad = ~np.isfinite(values) | (values != np.round(values)) | (np.abs(values) >= 2.0**63)
    if bad.any():
        raise DatasetError(
            f"{where}: column {name!r} must hold whole numbers (int64), found"
            f" {int(bad.sum())} of {len(values)} that are not (first: {values[bad][0]!r})"
        )
    return values.astype(np.int64)


def _check_frame(frame: pd.DataFrame, where: str) -> None:
    """Refuse NaN/inf and time going backwards; ``frame`` has the schema already."""
    for name in ["t", *SENSOR_COLUMNS]:
        values = frame[name].to_numpy()
        bad = ~np.isfinite(values)
        if bad.any():
            raise DatasetError(
                f"{where}: column {name!r} has {int(bad.sum())} NaN/inf value(s) of"
                f" {len(values)} (first at row {int(np.flatnonzero(bad)[0])}); drop or"
                f" repair those rows before writing"
            )
    ids = frame["trajectory_id"].to_numpy()
    t = frame["t"].to_numpy()
    # Rows of one trajectory need not be contiguous; in row order, their t must not drop.
    order = np.argsort(ids, kind="stable")
    ids_s, t_s = ids[order], t[order]
    back = (ids_s[1:] == ids_s[:-1]) & (t_s[1:] < t_s[:-1])
    if back.any():
        k = int(np.flatnonzero(back)[0])
        raise DatasetError(
            f"{where}: t decreases inside trajectory {int(ids_s[k + 1])} at row"
            f" {int(order[k + 1])} ({t_s[k]!r} -> {t_s[k + 1]!r} s; {int(back.sum())} such"
            f" step(s) in all); sort each trajectory by t"
            f" (frame.sort_values(['trajectory_id', 't'], kind='stable'))"
        )


# --------------------------------------------------------------------------- Dataset


class Dataset:
    """A validated sensor dataset: a frame of samples plus its metadata.

    Attributes:
        frame: the samples, one row each: exactly the columns of
            :data:`~torch_payload.datasets.ALL_COLUMNS` in that order, ``trajectory_id``
            int64 and the rest float64, a ``RangeIndex``; no NaN/inf; ``t`` [s]
            non-decreasing inside each trajectory. Treat it as read-only: a change made in
            place is not validated.
        metadata: the :class:`~torch_payload.datasets.DatasetMetadata`.
        path: the file it was read from, or ``None`` (built in memory, selected, joined).

    The constructor copies ``frame`` into the schema's column order and dtypes and checks
    it; it raises :class:`~torch_payload.datasets.DatasetError` on a frame that
    :func:`write_dataset` would refuse.
    """

    __slots__ = ("_frame", "_metadata", "_path")

    def __init__(
        self,
        frame: pd.DataFrame,
        metadata: DatasetMetadata,
        path: str | os.PathLike[str] | None = None,
    ) -> None:
        if not isinstance(metadata, DatasetMetadata):
            raise DatasetError(
                f"metadata: expected a DatasetMetadata, got {type(metadata).__name__}"
            )
        where = "frame" if path is None else str(path)
        frame = _coerce_frame(frame, where)
        _check_frame(frame, where)
        self._frame = frame
        self._metadata = metadata
        self._path = None if path is None else Path(path)

    @classmethod
    def _from_valid(
        cls, frame: pd.DataFrame, metadata: DatasetMetadata, path: Path | None
    ) -> Dataset:
        """Wrap a frame that already has the schema and passed ``_check_frame``."""
        self = cls.__new__(cls)
        self._frame = frame
        self._metadata = metadata
        self._path = path
        return self

    @property
    def frame(self) -> pd.DataFrame:
        """The samples (see the class docstring for the schema)."""
        return self._frame

    @property
    def metadata(self) -> DatasetMetadata:
        """The dataset-level metadata."""
        return self._metadata

    @property
    def path(self) -> Path | None:
        """The file this dataset was read from, or ``None``."""
        return self._path

    def __len__(self) -> int:
        return len(self._frame)

    def __repr__(self) -> str:
        where = "" if self._path is None else f", path={str(self._path)!r}"
        return (
            f"Dataset(rows={len(self)}, trajectories={self._frame['trajectory_id'].nunique()},"
            f" kind={self._metadata.kind!r}{where})"
        )

    def trajectory_ids(self) -> list[int]:
        """The distinct trajectory ids, ascending."""
        return [int(i) for i in np.unique(self._frame["trajectory_id"].to_numpy())]

    def trajectories(self) -> Iterator[tuple[int, pd.DataFrame]]:
        """Yield ``(trajectory_id, rows)`` for each trajectory, ids ascending.

        ``rows`` holds that trajectory's samples in time order (``t`` non-decreasing),
        keeping their row labels in :attr:`frame`.
        """
        for tid, rows in self._frame.groupby("trajectory_id", sort=True):
            # Validation guarantees time order in row order; the stable sort keeps ties.
            yield int(tid), rows.sort_values("t", kind="stable")

    def select(self, trajectory_ids: Iterable[int]) -> Dataset:
        """A new dataset with the rows of these trajectories only, in the current row order.

        Raises :class:`~torch_payload.datasets.DatasetError` naming any id that is not in
        the dataset. The result has a fresh ``RangeIndex``, the same metadata and no path.
        """
        wanted = sorted({int(i) for i in trajectory_ids})
        have = set(self.trajectory_ids())
        if unknown := [i for i in wanted if i not in have]:
            raise DatasetError(
                f"trajectory_ids: {unknown} not in {self._describe()}, which holds"
                f" {_short_list(sorted(have))}"
            )
        mask = self._frame["trajectory_id"].isin(wanted).to_numpy()
        rows = self._frame[mask].reset_index(drop=True)
        return Dataset._from_valid(rows, self._metadata, None)

    def tensors(
        self,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> dict[str, torch.Tensor]:
        """The columns as tensors, one row per sample (N rows, in :attr:`frame` order).

        Returns:
            ``"q"``: (N, 6) rad; ``"qd"``: (N, 6) rad/s; ``"qdd"``: (N, 6) rad/s^2;
            ``"effort"``: (N, 6) N m, joints 1..6 from the base; ``"wrench"``: (N, 6)
            ``[force (N), torque (N m)]`` in the measurement frame (sensor on body);
            ``"t"``: (N,) s; all of ``dtype``. ``"trajectory_id"``: (N,) int64.

        ``dtype`` must be floating. float32 keeps about 7 digits: ``t`` past a few
        thousand seconds loses sub-millisecond resolution, so physics stays in float64.
        """
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise DatasetError(f"dtype: expected a floating torch dtype, got {dtype!r}")
        out: dict[str, torch.Tensor] = {}
        for key, columns in _TENSOR_GROUPS:
            # np.array copies: pandas may hand out a read-only view, which torch refuses to own.
            values = np.array(self._frame[columns].to_numpy(dtype=np.float64), order="C")
            out[key] = torch.from_numpy(values).to(dtype=dtype, device=device)
        t = np.array(self._frame["t"].to_numpy(dtype=np.float64))
        out["t"] = torch.from_numpy(t).to(dtype=dtype, device=device)
        ids = np.array(self._frame["trajectory_id"].to_numpy(dtype=np.int64))
        out["trajectory_id"] = torch.from_numpy(ids).to(device=device)
        return out

    def _describe(self) -> str:
        return "the dataset" if self._path is None else f"dataset {str(self._path)!r}"


def _short_list(values: Sequence[int], limit: int = 10) -> str:
    if len(values) <= limit:
        return str(list(values))
    return f"[{', '.join(map(str, values[:limit]))}, ...] ({len(values)} in all)"


# --------------------------------------------------------------------------- write


def _to_table(frame: pd.DataFrame, metadata: DatasetMetadata) -> pa.Table:
    arrays = [
        pa.array(frame[name].to_numpy(), type=_ARROW_SCHEMA.field(name).type)
        for name in ALL_COLUMNS
    ]
    schema = _ARROW_SCHEMA.with_metadata({METADATA_KEY: metadata.to_json().encode("utf-8")})
    return pa.Table.from_arrays(arrays, schema=schema)


def _write_parquet(table: pa.Table, file: Any, compression: str = _COMPRESSION) -> None:
    """Write ``table`` to an open binary file; one place so tests can make it fail."""
    pq.write_table(table, file, compression=compression)


def write_dataset(
    frame: pd.DataFrame,
    metadata: DatasetMetadata,
    path: str | os.PathLike[str],
    *,
    durable: bool = True,
    compress: bool = True,
) -> Path:
    """Validate ``frame`` and write it with ``metadata`` to the Parquet file ``path``, atomically.

    Args:
        frame: (N rows) the columns of :data:`~torch_payload.datasets.ALL_COLUMNS` (any
            order; units in :data:`~torch_payload.datasets.COLUMN_UNITS`), numeric dtypes
            that convert to int64 (``trajectory_id``, whole numbers) and float64 (the
            rest); no NaN/inf; ``t`` non-decreasing inside each trajectory. Other columns
            are refused. The index is not written.
        metadata: stored as JSON under ``b"torch_payload"`` in the schema metadata.
        path: the target file; its directory must exist.
        durable: fsync the file and its directory, so that the rename survives a power
            cut; ``False`` keeps the write atomic against an interrupted process only
            (for short-lived partial files, where the fsyncs cost more than the data).
        compress: zstd-compress the columns (``False``: uncompressed, faster to write).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    The file is first written to ``.{name}.tmp-<pid>-<token>`` in the same directory,
    fsync'ed and renamed onto ``path`` (``os.replace``), so a reader sees either the old
    file or the whole new one. On any error (Ctrl-C included) the temporary file is removed
    and an existing ``path`` is untouched; after a durable write the temporary files that
    killed writers of ``path`` left are removed (:func:`remove_stale_temporaries`).
    Identical ``frame`` values and ``metadata`` give identical bytes.

    Raises:
        DatasetError: for a frame or target that is refused, naming the column or path.
        DatasetWriteError: an ``OSError`` (full disk, no permission) naming ``path`` and
            what to do.
    """
    if not isinstance(metadata, DatasetMetadata):
        raise DatasetError(f"metadata: expected a DatasetMetadata, got {type(metadata).__name__}")
    target = Path(path)
    if target.is_dir():
        raise DatasetError(f"{str(target)!r} is a directory; give a file path such as"
                           f" {str(target / 'dataset.parquet')!r}")
    if not target.parent.is_dir():
        raise DatasetError(
            f"cannot write {str(target)!r}: directory {str(target.parent)!r} does not exist;"
            f" create it first (Path(...).mkdir(parents=True))"
        )
    clean = _coerce_frame(frame, "frame")
    _check_frame(clean, "frame")
    table = _to_table(clean, metadata)

    def write(file: Any) -> None:
        _write_parquet(table, file) if compress else _write_parquet(table, file, "none")

    return write_atomically(target, write, durable=durable)


def write_atomically(path: str | os.PathLike[str], write: Callable[[Any], None], *,
                     durable: bool = True) -> Path:
    """Write a file through a temporary name and a rename: a reader (and a crash) sees the
    old file or the whole new one, never a part.

    Args:
        path: the target; its folder must exist.
        write: called with the open binary temporary file, writes the content.
        durable: fsync the file and its folder (see :func:`write_dataset`).

    The temporary file is ``.NAME.tmp-<pid>-<token>`` beside ``path``; it is removed on any
    error (Ctrl-C included). After a durable write the temporaries that killed writers of
    ``path`` left are removed (:func:`remove_stale_temporaries`).

    Raises:
        DatasetWriteError: the file system refused (full disk, no permission), naming
            ``path`` and what to do; nothing was written.
    """
    target = Path(path)
    tmp = target.with_name(f".{target.name}{_TEMP_MARK}{os.getpid()}-{secrets.token_hex(4)}")
    try:
        # O_EXCL: never clobber another writer's temp file; mode 0o666 lets the umask decide.
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                     0o666)
        try:
            with os.fdopen(fd, "wb") as file:
                write(file)
                file.flush()
                if durable:
                    os.fsync(file.fileno())
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if durable:
            _fsync_dir(target.parent)
    except DatasetWriteError:
        raise
    except OSError as exc:
        raise _write_error(exc, target) from exc
    if durable:
        remove_stale_temporaries(target)
    return target


#: The temporary file of a write of ``NAME``: ``.NAME.tmp-<pid>-<token>``.
_TEMP_MARK: Final = ".tmp-"

_WRITE_HINTS: Final = {
    errno.ENOSPC: "free some space on that disk (or write elsewhere) and rerun",
    errno.EDQUOT: "free some of your quota (or write elsewhere) and rerun",
    errno.EACCES: "the folder is not writable: choose another path or fix its permissions",
    errno.EPERM: "the folder is not writable: choose another path or fix its permissions",
    errno.EROFS: "the file system is read-only: write elsewhere",
}


def _write_error(exc: OSError, target: Path) -> DatasetWriteError:
    """``exc`` (from writing ``target``'s temporary file) as one line about ``target``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    hint = _WRITE_HINTS.get(exc.errno or -1, "nothing was written; fix that and rerun")
    return DatasetWriteError(exc.errno or 0, f"cannot write it: {reason}; {hint}", str(target))


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists (``True`` when that cannot be told)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process, or no signals here: keep its file
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files that killed writers of ``path`` left beside it.

    A write of ``NAME`` goes through ``.NAME.tmp-<pid>-<token>`` (see
    :func:`write_dataset`); a process killed with SIGKILL (or a power cut) leaves it
    behind. Those of processes that no longer run are removed; a running writer's file is
    left alone. Called after every durable :func:`write_dataset`.

    Returns:
        the files removed.
    """
    target = Path(path)
    pattern = re.compile(re.escape(f".{target.name}{_TEMP_MARK}") + r"(\d+)-[0-9a-f]+")
    removed: list[Path] = []
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None or _running(int(match.group(1))):
            continue
        try:
            os.unlink(entry.path)
        except OSError:
            continue
        removed.append(Path(entry.path))
    return removed


def _fsync_dir(directory: Path) -> None:
    # Make the rename itself durable. POSIX only: Windows cannot open a directory.
    if os.name != "posix":
        return
    dir_fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


# --------------------------------------------------------------------------- read


def read_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a dataset file written by :func:`write_dataset`.

    Returns:
        a :class:`Dataset` whose ``frame`` and ``metadata`` equal exactly what was written
        (columns in schema order, ``RangeIndex``).

    Raises:
        DatasetError: naming the file, the problem and the fix, for a missing file, a file
            that is not Parquet, a Parquet file without torch_payload metadata (foreign
            schema), unreadable metadata, a missing or unexpected column, a column of the
            wrong dtype, nulls or NaN/inf in a column (with the count), or ``t`` going
            backwards inside a trajectory.
    """
    p = Path(path)
    name = str(p)
    if not p.exists():
        raise DatasetError(
            f"{name!r}: no such file; check the path, or generate the dataset with"
            f" `torch-payload simulate`"
        )
    if p.is_dir():
        raise DatasetError(f"{name!r}: is a directory, expected a Parquet file")
    try:
        parquet = pq.ParquetFile(p)
    except (pa.ArrowException, OSError) as exc:
        raise DatasetError(
            f"{name!r}: not a Parquet file ({exc}); give a dataset written by torch_payload,"
            f" or convert a recording with `torch-payload import`"
        ) from exc
    with parquet:
        raw = (parquet.schema_arrow.metadata or {}).get(METADATA_KEY)
        if raw is None:
            raise DatasetError(
                f"foreign schema: {name!r} was not written by torch_payload (no"
                f" {METADATA_KEY.decode()!r} key in its Parquet metadata); import it with"
                f" `torch-payload import`"
            )
        try:
            metadata = DatasetMetadata.from_json(raw)
        except DatasetError as exc:
            raise DatasetError(f"{name!r}: bad torch_payload metadata: {exc}") from exc
        _check_arrow_schema(parquet.schema_arrow, name)
        try:
            table = parquet.read(columns=ALL_COLUMNS)
        except (pa.ArrowException, OSError) as exc:
            raise DatasetError(f"{name!r}: cannot read its data ({exc}); the file is damaged,"
                               f" regenerate or re-import it") from exc
    for column in ALL_COLUMNS:
        nulls = table.column(column).null_count
        if nulls:
            raise DatasetError(
                f"{name!r}: column {column!r} has {nulls} null value(s) of {table.num_rows};"
                f" {_FIX_WRITE} after dropping or repairing those rows"
            )
    frame = pd.DataFrame({c: table.column(c).to_numpy() for c in ALL_COLUMNS},
                         columns=ALL_COLUMNS)
    try:
        _check_frame(frame, name)
    except DatasetError as exc:
        raise DatasetError(f"{exc}; the file was changed after torch_payload wrote it,"
                           f" {_FIX_WRITE}") from exc
    return Dataset._from_valid(frame, metadata, p)


def _check_arrow_schema(schema: pa.Schema, name: str) -> None:
    names = list(schema.names)
    if missing := [c for c in ALL_COLUMNS if c not in names]:
        raise DatasetError(
            f"{name!r}: missing column(s) {missing}; {_FIX_WRITE} with all"
            f" {len(ALL_COLUMNS)} columns of torch_payload.datasets.ALL_COLUMNS"
        )
    if extra := [c for c in names if c not in set(ALL_COLUMNS)]:
        raise DatasetError(f"{name!r}: unexpected column(s) {extra}; {_FIX_WRITE}")
    for column in ALL_COLUMNS:
        found = schema.field(column).type
        expected = _ARROW_SCHEMA.field(column).type
        if found != expected:
            raise DatasetError(
                f"{name!r}: column {column!r} has dtype {found}, expected {expected};"
                f" {_FIX_WRITE}, which converts dtypes"
            )


# --------------------------------------------------------------------------- concat


def _metadata_difference(a: DatasetMetadata, b: DatasetMetadata) -> str | None:
    """Name of the first field where ``a`` and ``b`` differ, ignoring ``extra["shard"]``."""
    da, db = a.to_dict(), b.to_dict()
    ea = {k: v for k, v in da.pop("extra").items() if k != "shard"}
    eb = {k: v for k, v in db.pop("extra").items() if k != "shard"}
    for key in sorted(set(da) | set(db)):
        if da.get(key) != db.get(key):
            return f"{key} ({da.get(key)!r} vs {db.get(key)!r})"
    for key in sorted(set(ea) | set(eb)):
        if key not in ea or key not in eb or ea[key] != eb[key]:
            return f"extra[{key!r}] ({ea.get(key, '<absent>')!r} vs {eb.get(key, '<absent>')!r})"
    return None


def concat_datasets(parts: Sequence[Dataset | str | os.PathLike[str]]) -> Dataset:
    """Join shards or partial files of one dataset into one, rows in part order.

    Args:
        parts: datasets, or paths read with :func:`read_dataset`; at least one. Their
            metadata must be equal apart from ``extra["shard"]``, and no trajectory id may
            appear in two parts.

    Returns:
        a :class:`Dataset` with the parts' rows one after another (fresh ``RangeIndex``),
        the first part's metadata without ``extra["shard"]``, and no path.

    Raises:
        DatasetError: naming the metadata field that differs, or the colliding ids and
            the parts that hold them.
    """
    if isinstance(parts, str | os.PathLike | Dataset):
        raise DatasetError("parts: expected a sequence of datasets or paths, got one item")
    datasets = [p if isinstance(p, Dataset) else read_dataset(p) for p in parts]
    if not datasets:
        raise DatasetError("parts: expected at least one dataset, got none")
    first = datasets[0]

    def label(i: int) -> str:
        path = datasets[i].path
        return f"part {i}" + ("" if path is None else f" ({str(path)!r})")

    owner: dict[int, int] = {}
    for i, ds in enumerate(datasets):
        if i and (diff := _metadata_difference(first.metadata, ds.metadata)) is not None:
            raise DatasetError(
                f"cannot join {label(0)} and {label(i)}: metadata field {diff} differs;"
                f" only extra['shard'] may differ between parts of one dataset"
            )
        ids = ds.trajectory_ids()
        if clash := [t for t in ids if t in owner]:
            other = owner[clash[0]]
            raise DatasetError(
                f"cannot join: trajectory id(s) {_short_list(clash)} of {label(i)} also"
                f" appear in {label(other)}; renumber one part's trajectory_id (e.g. add an"
                f" offset) before joining"
            )
        owner.update(dict.fromkeys(ids, i))
    frame = pd.concat([ds.frame for ds in datasets], ignore_index=True)
    extra = {k: v for k, v in first.metadata.extra.items() if k != "shard"}
    # Each part is valid and ids are disjoint, so the joined frame is valid as it stands.
    return Dataset._from_valid(frame, dataclasses.replace(first.metadata, extra=extra), None)




