"""What the ``torch-payload`` commands share: the robot arguments and the one-line refusal
(no heavy imports: the commands' ``--help`` stays fast)."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from torch_payload.constants import DEFAULT_BASE_FRAME, DEFAULT_SENSOR_FRAME


def add_robot_arguments(p: argparse.ArgumentParser,
                        robot_help: str = "URDF (default: the shipped urdf/ur5.urdf)") -> None:
    """``--robot``, ``--base-frame`` and ``--sensor-frame``: the URDF a recording was made
    with and the chain from the inertial base to the F/T measurement frame."""
    p.add_argument("--robot", default=None, help=robot_help)
    p.add_argument("--base-frame", default=DEFAULT_BASE_FRAME)
    p.add_argument("--sensor-frame", default=DEFAULT_SENSOR_FRAME)


def check_robot_file(robot: str | os.PathLike[str] | None, base_frame: str,
                     sensor_frame: str, flag: str = "--robot") -> None:
    """Refuse, before any data is read, a URDF that the command cannot use: missing, not
    URDF XML or with bad inertials (the reader's message), a ``--base-frame`` or
    ``--sensor-frame`` that is not a link of it or not on one chain, or a chain between them
    that is not six revolute (or continuous) joints.

    ``robot`` ``None``: the shipped ``urdf/ur5.urdf`` (its frames are still checked).

    Raises:
        CommandError: naming the file (and the frame or joint) and what to do.
    """
    from torch_payload.description.paths import default_urdf_path
    from torch_payload.description.urdf import read_urdf

    check_input_file(robot, flag)
    path = Path(robot) if robot is not None else default_urdf_path()
    name = f"{flag} {os.fspath(robot)}" if robot is not None else f"the shipped {path.name}"
    try:
        model = read_urdf(path)
    except (ValueError, OSError) as err:
        text = " ".join(str(err).split()).removeprefix(f"urdf {path}: ")
        raise CommandError(f"{name}: {text}; pass the URDF of the robot") from err
    for arg, frame in (("--base-frame", base_frame), ("--sensor-frame", sensor_frame)):
        if frame not in model.links:
            links = ", ".join(model.links[:20]) + (" ..." if len(model.links) > 20 else "")
            raise CommandError(f"{arg} {frame!r}: not a link of {path} ({name}); its links: "
                               f"{links}")
    try:
        joints = model.path(base_frame, sensor_frame)
    except ValueError:
        raise CommandError(f"--sensor-frame {sensor_frame!r}: not below --base-frame "
                           f"{base_frame!r} in {path}; pick frames on one chain from the "
                           "root to the sensor") from None
    movable = [j for j in joints if j.movable]
    if bad := [j for j in movable if j.type not in ("revolute", "continuous")]:
        raise CommandError(f"{name}: joint {bad[0].name!r} between {base_frame!r} and "
                           f"{sensor_frame!r} is {bad[0].type}; the arm's joints must be "
                           "revolute or continuous")
    if len(movable) != 6:
        raise CommandError(f"{name}: {len(movable)} movable joints between {base_frame!r} and "
                           f"{sensor_frame!r} ({', '.join(j.name for j in movable)}), "
                           "expected the arm's 6; check --base-frame and --sensor-frame")


class CommandError(Exception):
    """A bad argument or input: printed as one line ``torch-payload COMMAND: error: ...``,
    exit status 2 (:func:`torch_payload.cli.main`)."""


def _number(text: str, kind: type, what: str, ok: Any) -> Any:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An ``argparse`` type: a whole number >= 0 (seeds, counts)."""
    return int(_number(text, int, "a whole number >= 0", lambda v: v >= 0))


def positive_int(text: str) -> int:
    """An ``argparse`` type: a whole number >= 1."""
    return int(_number(text, int, "a whole number >= 1", lambda v: v >= 1))


#: the deployed predictor's default variance rank per output (= ``torch_payload.models.
#: export.DEFAULT_RANK``, not imported here so that ``--help`` stays fast; a test checks)
DEFAULT_RANK = 32


def variance_rank(text: str) -> int | None:
    """An ``argparse`` type: ``--rank``, a whole number >= 1, or ``full`` (the exact
    variance, None)."""
    if text.strip().lower() == "full":
        return None
    return positive_int(text)


def positive_float(text: str) -> float:
    """An ``argparse`` type: a finite number > 0 (rates, cut-offs, durations)."""
    return float(_number(text, float, "a finite number > 0", lambda v: v > 0))


def non_negative_float(text: str) -> float:
    """An ``argparse`` type: a finite number >= 0."""
    return float(_number(text, float, "a finite number >= 0", lambda v: v >= 0))


def relative_std(text: str) -> float:
    """An ``argparse`` type: a relative standard deviation, a finite number from 0 to 1
    (0.1 is 10 %; a drive gain known to no better than 100 % is not calibrated)."""
    return float(_number(text, float, "a relative std from 0 to 1 (0.1 is 10 %)",
                         lambda v: 0 <= v <= 1))


def finite_float(text: str) -> float:
    """An ``argparse`` type: a finite number."""
    return float(_number(text, float, "a finite number", lambda v: True))


def payload_spec(text: str) -> str:
    """An ``argparse`` type for ``--payload``: an empty SPEC is refused, not read as none."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty SPEC; give 'none' for no payload, or "
                                         "box:mass=KG,size=XxYxZ, cylinder:... or FILE.json")
    return text


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _writable_folder(folder: Path, flag: str, path: str, *, create: bool) -> None:
    """``folder`` (or, with ``create``, its nearest existing ancestor) is a writable folder."""
    probe = folder
    if create:
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
    if not probe.exists():
        raise CommandError(f"{flag} {path}: folder {str(folder)!r} does not exist; create it "
                           "first")
    if not probe.is_dir():
        raise CommandError(f"{flag} {path}: {str(probe)!r} is a file, not a folder; choose "
                           "another path")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise CommandError(f"{flag} {path}: folder {str(probe)!r} is not writable; choose "
                           "another path or fix its permissions")


def check_output_file(path: str | os.PathLike[str], flag: str = "--out", *,
                      inputs: Sequence[str | os.PathLike[str] | None] = (),
                      create_parents: bool = False, example: str = "out.parquet") -> None:
    """Refuse an output file before any work: empty, a folder, in a folder that is missing
    (unless ``create_parents``) or not writable, or the same file as one of ``inputs``.

    Raises:
        CommandError: naming ``flag`` and what to do.
    """
    text = os.fspath(path)
    if not text.strip():
        raise CommandError(f"{flag}: empty path; give a file such as {example}")
    target = Path(text)
    if target.is_dir():
        raise CommandError(f"{flag} {text}: is a folder; give a file path such as "
                           f"{str(target / example)!r}")
    if text.endswith(("/", os.sep)):  # Path() drops the slash: a file would be written
        raise CommandError(f"{flag} {text}: ends with a slash, a folder's name; give a file "
                           f"path such as {str(target / example)!r}")
    if target.exists() and not os.access(target, os.W_OK):
        raise CommandError(f"{flag} {text}: the existing file is not writable; choose "
                           "another path or fix its permissions")
    _writable_folder(target.parent, flag, text, create=create_parents)
    for item in inputs:
        if item is not None and _same(target, Path(item)):
            raise CommandError(f"{flag} {text}: is the same file as the input {os.fspath(item)}"
                               "; write to another path")


def check_output_dir(path: str | os.PathLike[str], flag: str = "--out-dir") -> None:
    """Refuse an output folder before any work: empty, an existing file, or not creatable
    / writable (it is created where missing).

    Raises:
        CommandError: naming ``flag`` and what to do.
    """
    text = os.fspath(path)
    if not text.strip():
        raise CommandError(f"{flag}: empty path; give a folder such as data/out")
    target = Path(text)
    if target.exists() and not target.is_dir():
        raise CommandError(f"{flag} {text}: is an existing file, not a folder; give a folder "
                           "path")
    _writable_folder(target, flag, text, create=True)


def check_input_file(path: str | os.PathLike[str] | None, flag: str) -> None:
    """Refuse an input that is empty, missing or a folder (``None``: not given, accepted).

    Raises:
        CommandError: naming ``flag`` and what to do.
    """
    if path is None:
        return
    text = os.fspath(path)
    if not text.strip():
        raise CommandError(f"{flag}: empty path; give the file")
    target = Path(text)
    if not target.exists():
        raise CommandError(f"{flag} {text!r}: no such file; check the path")
    if target.is_dir():
        raise CommandError(f"{flag} {text!r}: is a folder; give a file")


class StoreExplicit(argparse.Action):
    """Store the value and mark ``DEST_given`` (a default and a given value told apart)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)
        setattr(namespace, self.dest + "_given", True)


def refuse_cutoff_with_no_filter(args: argparse.Namespace) -> None:
    """``--no-filter`` and an explicit ``--cutoff`` contradict each other."""
    if getattr(args, "no_filter", False) and getattr(args, "cutoff_given", False):
        raise CommandError(f"--no-filter and --cutoff {args.cutoff:g}: give one of them "
                           "(--no-filter uses the signals unfiltered)")


def check_recording(path: str | os.PathLike[str] | None, flag: str, *,
                    frames: tuple[str, str] | None = None) -> None:
    """:func:`check_input_file`, and a Parquet recording with no rows refused by name.

    ``frames``: the ``(--base-frame, --sensor-frame)`` a wrench is read in; refused where
    the recording says it was measured in others (an import's ``base_frame`` /
    ``sensor_frame``; a simulation's F/T sensor is at :data:`DEFAULT_SENSOR_FRAME`).

    Raises:
        CommandError: naming ``flag`` and what to do.
    """
    check_input_file(path, flag)
    if path is None:
        return
    try:
        import pyarrow.parquet as pq

        file = pq.ParquetFile(os.fspath(path))
        rows = file.metadata.num_rows
        recorded = _recorded_frames(file.schema_arrow.metadata)
    except Exception:  # not Parquet: the reader below says so in its own words
        return
    if rows == 0:
        raise CommandError(f"{flag} {os.fspath(path)}: the recording has no rows; record or "
                           "simulate it again")
    if frames is not None and recorded is not None and (
            recorded[1] != frames[1] or recorded[0] not in (None, frames[0])):
        base = recorded[0] or frames[0]
        raise CommandError(
            f"{flag} {os.fspath(path)}: its wrench was measured in {recorded[1]!r}"
            + (f" below {recorded[0]!r}" if recorded[0] else "")
            + f", not in --sensor-frame {frames[1]!r} below --base-frame {frames[0]!r}; give "
            f"--base-frame {base} --sensor-frame {recorded[1]}")


def _recorded_frames(kv: dict[bytes, bytes] | None) -> tuple[str | None, str] | None:
    """The (base, sensor) frames a recording's metadata says its wrench was measured in
    (base ``None``: a simulation, whose base is the URDF's root, any name)."""
    import json

    from torch_payload.datasets import METADATA_KEY

    raw = (kv or {}).get(METADATA_KEY)
    if raw is None:
        return None
    meta = json.loads(raw)
    extra = meta.get("extra") or {}
    if meta.get("kind") == "imported":
        base, sensor = extra.get("base_frame"), extra.get("sensor_frame")
        if str(extra.get("wrench_source", "")).startswith("none"):
            return None  # no wrench was imported: nothing measured in any frame
        return (base, sensor) if isinstance(base, str) and isinstance(sensor, str) else None
    if "physics_rate_hz" in extra:  # simulated: the sensor site of the simulator
        return None, DEFAULT_SENSOR_FRAME
    return None
