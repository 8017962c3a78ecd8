"""Issue 18, the writers under faults: ``torch-payload simulate`` killed (SIGKILL) or
interrupted (SIGINT, SIGTERM) at several points, the final write included; a damaged part
found on resume; two writers of one ``--out``; a full disk and a read-only folder (mocked:
these machines run as root); ``report`` interrupted while it writes.

What must hold: the rerun resumes to the bytes of an uninterrupted run and leaves nothing
behind (no ``OUT.partial``, no ``.tmp-*`` file, no ``MUJOCO_LOG.TXT``); every refusal is
exit status 2 and one stderr line; nothing is half-written.

The killed runs are real ``torch-payload simulate`` processes. To kill one at a chosen
point, not at a moment a timer guesses, the process runs the entry point with one hook in
place (``HOOKED`` below): at the point named by ``FAULT_AT`` it writes a marker file and
waits for a ``.go`` file; the test kills it while it waits.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from torch_payload.cli import main
from torch_payload.datasets import io as dio

#: tiny: 3 Cartesian lines of one chain (about a second of simulation)
ARGS = ["simulate", "--dataset", "cartesian", "--trajectories", "3", "--seed", "5",
        "--quiet"]

#: The entry point with a pause at FAULT_AT: ``run:K`` before the K-th trajectory is
#: simulated (K-1 parts finished), ``part:K`` half-way through writing the K-th part,
#: ``final`` half-way through the final write, ``final-whole`` with the final temporary
#: file whole but not yet renamed.
HOOKED = r"""
import os, sys, time
from pathlib import Path
from torch_payload.cli import main
from torch_payload.datasets import io as dio
from torch_payload.sim import generate

at = os.environ["FAULT_AT"]
marker = Path(os.environ["FAULT_MARKER"])
counts = {"run": 0, "part": 0}

def pause():
    marker.write_text(str(os.getpid()))
    go = marker.with_name(marker.name + ".go")
    deadline = time.monotonic() + 120
    while not go.exists() and time.monotonic() < deadline:
        time.sleep(0.05)

real_run = generate.Simulator.run
def run(self, traj):
    counts["run"] += 1
    if at == f"run:{counts['run']}":
        pause()
    return real_run(self, traj)
generate.Simulator.run = run

real_write = dio._write_parquet
def write(table, file, compression="zstd"):
    import io
    final = compression != "none"
    if not final:
        counts["part"] += 1
    half = (final and at == "final") or (not final and at == f"part:{counts['part']}")
    if half:
        buf = io.BytesIO()
        real_write(table, buf, compression)
        data = buf.getvalue()
        file.write(data[: len(data) // 2]); file.flush()
        pause()
        file.write(data[len(data) // 2:])
        return
    real_write(table, file, compression)
    if final and at == "final-whole":
        file.flush()
        pause()
dio._write_parquet = write
sys.exit(main(sys.argv[1:]))
"""


def _argv(out: Path, *extra: str) -> list[str]:
    return [*ARGS, *extra, "--out", str(out)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The bytes of an uninterrupted run."""
    out = tmp_path_factory.mktemp("reference") / "o.parquet"
    assert main(_argv(out)) == 0
    return out.read_bytes()


def _start(at: str, out: Path, *extra: str) -> tuple[subprocess.Popen[str], Path]:
    """A hooked ``simulate`` of ``out``, waiting at ``at`` when this returns."""
    marker = out.with_name("marker")
    env = {**os.environ, "FAULT_AT": at, "FAULT_MARKER": str(marker), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", HOOKED, *_argv(out, *extra)],
                            cwd=out.parent, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    while not marker.exists():
        if proc.poll() is not None:
            raise AssertionError(f"finished before {at}: {proc.returncode} {proc.stderr.read()}")
        time.sleep(0.05)
    marker.unlink()
    return proc, marker


def _left(folder: Path) -> set[str]:
    """Everything in ``folder`` (recursively, relative names) but the test's markers."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if "marker" not in p.name}


def _temporaries(folder: Path) -> list[str]:
    return sorted(p for p in _left(folder) if ".tmp-" in p)


def _one_line(err: str, *names: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("torch-payload simulate"), lines[0]
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


def _resume(out: Path, capsys: pytest.CaptureFixture[str],
            monkeypatch: pytest.MonkeyPatch) -> str:
    """Rerun the same command through the entry point in ``out``'s folder; its stderr."""
    monkeypatch.chdir(out.parent)
    assert main(_argv(out)) == 0
    return capsys.readouterr().err


@pytest.mark.parametrize(("at", "parts", "temporary"), [
    ("run:1", 0, False),          # lock and run.json there, no part yet
    ("run:3", 2, False),          # two parts finished
    ("part:2", 1, True),          # the second part half-written
    ("final", 3, True),           # the final file half-written
    ("final-whole", 3, True)])    # the final file whole, not yet renamed
def test_kill_9_resumes_to_identical_bytes(at: str, parts: int, temporary: bool,
                                           reference: bytes, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o.parquet"
    proc, _ = _start(at, out)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()  # never half-written under its own name
    partial = tmp_path / "o.parquet.partial"
    assert len(list(partial.glob("traj_*.parquet"))) == parts
    assert bool(_temporaries(tmp_path)) == temporary  # what the kill left ...
    err = _resume(out, capsys, monkeypatch)
    assert err == ""
    assert out.read_bytes() == reference
    assert _left(tmp_path) == {"o.parquet"}  # ... the rerun cleaned: no .tmp-*, no .partial
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_damaged_part_is_simulated_again_with_a_note(reference: bytes, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o.parquet"
    proc, _ = _start("run:3", out)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    part = tmp_path / "o.parquet.partial" / "traj_000000.parquet"
    data = part.read_bytes()
    part.write_bytes(data[: len(data) // 3])  # a disk error or a hand edit
    err = _resume(out, capsys, monkeypatch)
    line = _one_line(err, "note", "traj_000000.parquet", "damaged", "trajectory 0 again")
    assert "error" not in line
    assert out.read_bytes() == reference
    assert _left(tmp_path) == {"o.parquet"}


def test_damaged_run_json_starts_afresh(reference: bytes, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o.parquet"
    proc, _ = _start("run:2", out)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    (tmp_path / "o.parquet.partial" / "run.json").write_text('{"config": ')
    _one_line(_resume(out, capsys, monkeypatch), "note", "run.json", "damaged")
    assert out.read_bytes() == reference
    assert _left(tmp_path) == {"o.parquet"}


@pytest.mark.parametrize("same_arguments", [True, False])
def test_two_writers_one_wins(same_arguments: bool, reference: bytes, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.parquet"
    first, marker = _start("run:2", out)
    try:
        argv = _argv(out) if same_arguments else [*_argv(out), "--seed", "6"]
        assert main(argv) == 2
        _one_line(capsys.readouterr().err, "--out", "another run", str(first.pid), "wait")
        assert len(list((tmp_path / "o.parquet.partial").glob("traj_*.parquet"))) == 1
    finally:
        marker.with_name(marker.name + ".go").write_text("")
        _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert out.read_bytes() == reference
    assert _left(tmp_path) == {"o.parquet"}


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize(("at", "parts"), [("run:2", 1), ("final", 3)])
def test_sigint_sigterm_one_line_nothing_half_written(at: str, parts: int, sig: int,
                                                      status: int, reference: bytes,
                                                      tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o.parquet"
    proc, _ = _start(at, out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    line = _one_line(err, "interrupted", "resume")
    assert "error" not in line
    assert not out.exists() and _temporaries(tmp_path) == []  # a clean stop: no temporaries
    assert len(list((tmp_path / "o.parquet.partial").glob("traj_*.parquet"))) == parts
    assert _resume(out, capsys, monkeypatch) == ""
    assert out.read_bytes() == reference
    assert _left(tmp_path) == {"o.parquet"}


# -- a full disk, a read-only folder (mocked) -----------------------------------------------

def _enospc_when(final: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    real = dio._write_parquet

    def full(table: object, file: object, compression: str = "zstd") -> None:
        if (compression != "none") == final:
            file.write(b"PAR1 a part of it")  # type: ignore[attr-defined]
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(table, file, compression)  # type: ignore[arg-type]

    monkeypatch.setattr(dio, "_write_parquet", full)


def test_full_disk_at_the_final_write(reference: bytes, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o.parquet"
    _enospc_when(True, monkeypatch)
    assert main(_argv(out)) == 2
    _one_line(capsys.readouterr().err, str(out), "No space left", "free some space")
    assert not out.exists() and _temporaries(tmp_path) == []
    assert len(list((tmp_path / "o.parquet.partial").glob("traj_*.parquet"))) == 3
    monkeypatch.undo()
    assert _resume(out, capsys, monkeypatch) == ""  # space freed: the rerun only joins
    assert out.read_bytes() == reference
    assert _left(tmp_path) == {"o.parquet"}


def test_full_disk_at_the_first_part(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o.parquet"
    _enospc_when(False, monkeypatch)
    assert main(_argv(out)) == 2
    _one_line(capsys.readouterr().err, "traj_000000.parquet", "No space left")
    assert _left(tmp_path) == set()  # nothing to resume: no folder left either


def test_read_only_folder_seen_before_work(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_payload.cli import _args

    real = os.access

    def access(path: object, mode: int, **kw: object) -> bool:
        if Path(str(path)) == tmp_path and mode & os.W_OK:
            return False
        return real(path, mode, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(_args.os, "access", access)
    from torch_payload.sim import generate

    monkeypatch.setattr(generate.Simulator, "run", lambda *a: pytest.fail("simulated"))
    assert main(_argv(tmp_path / "o.parquet")) == 2
    _one_line(capsys.readouterr().err, "--out", "not writable")
    assert _left(tmp_path) == set()


def test_permission_denied_at_the_write(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The folder turns read-only while the run works: the temporary file's open fails."""
    real = os.open

    def open_(path: object, flags: int, *a: object, **kw: object) -> int:
        if ".tmp-" in str(path) and str(path).endswith(tuple("0123456789abcdef")) \
                and Path(str(path)).parent == tmp_path:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real(path, flags, *a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(dio.os, "open", open_)
    out = tmp_path / "o.parquet"
    assert main(_argv(out)) == 2
    line = _one_line(capsys.readouterr().err, str(out), "Permission denied", "not writable")
    assert ".tmp-" not in line  # the target is named, not its temporary file
    assert not out.exists() and _temporaries(tmp_path) == []
    assert len(list((tmp_path / "o.parquet.partial").glob("traj_*.parquet"))) == 3


def test_partial_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "o.parquet.partial").write_text("keep")
    assert main(_argv(tmp_path / "o.parquet")) == 2
    _one_line(capsys.readouterr().err, "o.parquet.partial", "is a file")
    assert (tmp_path / "o.parquet.partial").read_text() == "keep"
    assert _left(tmp_path) == {"o.parquet.partial"}


# -- report: a real SIGINT while it writes ------------------------------------------------

#: ``report`` with a pause just before its HTML (whole, under its temporary name) is
#: renamed into place.
REPORT_HOOKED = r"""
import os, sys, time
from pathlib import Path
from torch_payload.cli import main
from torch_payload.datasets import io as dio

marker = Path(os.environ["FAULT_MARKER"])
real_replace = os.replace
def replace(src, dst, *a, **kw):
    if str(dst).endswith(".html"):
        marker.write_text(str(os.getpid()))
        time.sleep(120)  # the test interrupts it here
    return real_replace(src, dst, *a, **kw)
dio.os.replace = replace
sys.exit(main(sys.argv[1:]))
"""


def test_sigint_during_the_report_write(tmp_path: Path) -> None:
    data = tmp_path / "p.parquet"
    assert main([*ARGS, "--trajectories", "1", "--out", str(data)]) == 0
    out = tmp_path / "r.html"
    marker = tmp_path / "marker"
    env = {**os.environ, "FAULT_MARKER": str(marker), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", REPORT_HOOKED, "report", "--data", str(data),
                             "--out", str(out)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while not marker.exists():
        if proc.poll() is not None:
            raise AssertionError(f"finished before the write: {proc.stderr.read()}")
        time.sleep(0.05)
    assert _temporaries(tmp_path)  # the whole report under its temporary name ...
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 1
    assert _left(tmp_path) == {"p.parquet"}  # ... and nothing after the interrupt


def _entry_point_child(pause_s: float) -> subprocess.Popen[str]:
    """``torch-payload simulate --help`` through the console script's entry, writing
    ``ready`` to stderr from inside the entry point's ``signal.signal`` call (its handler
    installed), then pausing ``pause_s`` there."""
    child = "\n".join([
        "import signal, sys, time",
        "install = signal.signal",
        "def installed(signum, handler):",
        "    previous = install(signum, handler)",
        "    signal.signal = install",
        "    sys.stderr.write('ready\\n'); sys.stderr.flush()",
        f"    time.sleep({pause_s})",
        "    return previous",
        "signal.signal = installed",
        "from torch_payload._console import run",
        "run()",
    ])
    return subprocess.Popen([sys.executable, "-c", child, "simulate", "--help"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_ctrl_c_right_after_the_entry_point_installs_its_handler() -> None:
    """The Ctrl-C lands after the handler is installed and before the import's ``try``
    (the child pauses there): a quiet 130 too. The fresh clone's test run caught one such
    landing once, as a traceback."""
    import signal

    proc = _entry_point_child(pause_s=0.5)
    assert proc.stderr is not None
    assert proc.stderr.readline() == "ready\n"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err, err


def test_ctrl_c_inside_a_callback_of_the_import() -> None:
    """The Ctrl-C lands inside a weak reference's callback that runs during the import (as
    importlib's module locks have; a fresh clone's test run caught one there): Python cannot
    raise it there and printed it as "Exception ignored in ..." with a traceback. Now a
    quiet 130. The child makes it happen every time: a finder, asked for the command line's
    module, drops an object whose callback sends SIGINT and runs bytecode."""
    child = "\n".join([
        "import os, signal, sys, weakref",
        "class Obj: pass",
        "class Finder:",
        "    def find_spec(self, name, path=None, target=None):",
        "        if name == 'torch_payload.cli.main':",
        "            sys.meta_path.remove(self)",
        "            def cb(_):",
        "                os.kill(os.getpid(), signal.SIGINT)",
        "                for _ in range(100000): pass",
        "            o = Obj(); r = weakref.ref(o, cb); del o",
        "        return None",
        "sys.meta_path.insert(0, Finder())",
        "from torch_payload._console import run",
        "run()",
    ])
    proc = subprocess.run([sys.executable, "-c", child, "simulate", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Exception ignored" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("delay_s", [0.02 * i for i in range(11)])
def test_ctrl_c_while_the_command_line_is_imported(delay_s: float) -> None:
    """Ctrl-C during start-up (the console script importing numpy and the command modules,
    ~0.2 s): a quiet exit 130, no traceback, at whatever moment it lands (inside numpy's C
    import it arrives as an ImportError, which the entry point also reads as the Ctrl-C it
    was; every 20 ms of the start-up is tried). Run through the
    console script's own entry (``torch_payload._console:run``, what pip generates). The
    signal is sent once the entry point has installed its handler (``ready``, written from
    inside that ``signal.signal`` call, so delay 0 lands at once after it, before the import
    starts: a Ctrl-C there escaped as a traceback once); before the entry point runs it
    lands in Python's own start-up (``site``) or the import of the entry module, which no
    program can catch."""
    import signal
    import time

    proc = _entry_point_child(pause_s=0.0)
    assert proc.stderr is not None
    assert proc.stderr.readline() == "ready\n"
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    # 130 from the entry point or the command line; --help may have finished first (0)
    assert proc.returncode in (0, 130), (proc.returncode, err)
    assert "Traceback" not in err, err
