"""The ``torch-payload`` console script: Ctrl-C while the command line is still being
imported (numpy and the command modules, ~0.2 s) exits 130 quietly, as it does later.

The script generated from ``pyproject.toml`` imports this module, which imports nothing
itself but ``signal``, and only then the command line (:func:`torch_payload.cli.main`,
which keeps the exit-status promise from there on). A Ctrl-C inside an extension module's
own import does not always arrive as ``KeyboardInterrupt``: numpy's C import turns it into
an ``ImportError`` ("PyCapsule_Import could not import module ...") with a traceback. So
the import runs under a SIGINT handler that records the signal, and any failure of the
import after one is a Ctrl-C too. A Ctrl-C that lands inside a callback that Python runs
for the import (a weak reference's, as importlib's module locks have) cannot propagate:
Python prints it as "Exception ignored in ..." with a traceback and goes on. While the
handler is installed such a ``KeyboardInterrupt`` is not printed; the recorded signal ends
the run with 130 once the import is done.
"""

from __future__ import annotations

import signal
import sys
from typing import Any

__all__ = ["run"]


def run() -> None:
    """Entry point: :func:`torch_payload.cli.main`'s exit status.

    Everything runs inside one ``except KeyboardInterrupt``: a Ctrl-C that lands between
    two statements of the set-up (after the handler is installed but before the import's
    ``try``, or while the previous handler is put back) is the same quiet 130 (a fresh
    clone's test run once caught one landing there as a traceback)."""
    interrupted: list[int] = []

    def on_sigint(signum: int, frame: Any) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    unraisable = sys.unraisablehook

    def quiet_unraisable(info: Any) -> None:
        # the Ctrl-C raised inside a callback (recorded: the run ends with 130 after the
        # import); anything else is reported as Python would
        if not (interrupted and isinstance(info.exc_value, KeyboardInterrupt)):
            unraisable(info)

    try:
        sys.unraisablehook = quiet_unraisable
        previous = signal.signal(signal.SIGINT, on_sigint)
        try:
            from torch_payload.cli.main import main
        except Exception:
            if interrupted:  # the import failed because of the Ctrl-C
                _quiet_exit()
            raise
        finally:
            signal.signal(signal.SIGINT, previous)
            sys.unraisablehook = unraisable
        if interrupted:  # a Ctrl-C that the import swallowed
            _quiet_exit()
        raise SystemExit(main())
    except KeyboardInterrupt:
        _quiet_exit()


def _quiet_exit() -> None:
    sys.stderr.write("\n")
    raise SystemExit(130) from None
