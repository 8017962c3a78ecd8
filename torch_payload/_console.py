"""The ``torch-payload`` console script: Ctrl-C while the command line is still being
imported (numpy and the command modules, ~0.2 s) exits 130 quietly, as it does later.

The script generated from ``pyproject.toml`` imports this module, which imports nothing
itself, and only then the command line (:func:`torch_payload.cli.main`, which keeps the
exit-status promise from there on).
"""

from __future__ import annotations

import sys

__all__ = ["run"]


def run() -> None:
    """Entry point: :func:`torch_payload.cli.main`'s exit status."""
    try:
        from torch_payload.cli.main import main
    except KeyboardInterrupt:
        sys.stderr.write("\n")
        raise SystemExit(130) from None
    raise SystemExit(main())
