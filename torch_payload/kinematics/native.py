"""A :class:`~torch_payload.kinematics.compiled.Kernel` as machine code: its straight-line
code (:attr:`Kernel.c_source <torch_payload.kinematics.compiled.Kernel.c_source>`, the same
operations in the same order as the Python kernel) compiled by the system's C compiler and
called through :mod:`ctypes`, for the per-sample path of a controller loop.

A Python kernel pays the interpreter for each of its ~1,000 operations (15-30 us a sample);
the same operations in C take about a microsecond, and they write their outputs straight
into a numpy buffer (no tuple of Python floats to convert). The arithmetic is IEEE double
throughout, compiled without contraction into fused multiply-adds and without fast-math
reassociation, and ``cos`` / ``sin`` are the C library's, which Python's ``math`` calls
too: the results are the Python kernel's (the tests compare them).

Optional by design: where no compiler is found, or compiling fails, :func:`native_kernel`
returns None and the caller keeps the Python kernel (``TORCH_PAYLOAD_NATIVE=0`` turns it
off, ``CC`` names the compiler: :mod:`torch_payload._native`, which builds it).
"""

from __future__ import annotations

import ctypes
import re
from collections.abc import Callable

from torch_payload._native import NATIVE_ENV, compile_c
from torch_payload.kinematics.compiled import Kernel

__all__ = ["NATIVE_ENV", "NativeKernel", "native_kernel"]

_LITERAL = re.compile(r"\b(inf|nan)\b")


class NativeKernel:
    """A compiled kernel: ``kernel(in_address, out_address)`` reads ``n_args`` doubles at
    ``in_address`` and writes ``size`` doubles at ``out_address`` (addresses of C-contiguous
    float64 buffers, ``array.ctypes.data``). Keeps its library loaded while it lives."""

    def __init__(self, lib: ctypes.CDLL, n_args: int, size: int) -> None:
        fn = lib.kernel
        fn.argtypes = (ctypes.c_void_p, ctypes.c_void_p)
        fn.restype = None
        self._lib = lib
        self.n_args, self.size = n_args, size
        self.call: Callable[[int, int], None] = fn


def native_kernel(kernel: Kernel) -> NativeKernel | None:
    """``kernel`` compiled to machine code (:func:`torch_payload._native.compile_c`), or
    None where that is not available (no compiler, a failed compile,
    ``TORCH_PAYLOAD_NATIVE=0``, a kernel without C source)."""
    if not kernel.c_source or _LITERAL.search(kernel.c_source):
        return None  # (a non-finite constant has no C literal)
    lib = compile_c(kernel.c_source)
    return None if lib is None else NativeKernel(lib, kernel.n_args, kernel.size)
