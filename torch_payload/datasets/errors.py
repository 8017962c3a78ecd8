"""The exception types of :mod:`torch_payload.datasets`."""

from __future__ import annotations

__all__ = ["DatasetError", "DatasetWriteError"]


class DatasetError(ValueError):
    """A dataset file, frame or metadata record that the library refuses to use.

    The message names the file (or argument), the problem, and the fix. A subclass of
    ``ValueError`` so that callers who catch bad input in general catch this too.
    """


class DatasetWriteError(OSError):
    """The file system refused to write a dataset (full disk, no permission, ...).

    An ``OSError`` with ``errno`` of the cause, ``filename`` the target (not its temporary
    name) and a ``strerror`` that says what to do; nothing was written.
    """
