"""Small C functions compiled at run time with the system's C compiler, loaded through
:mod:`ctypes`: the machinery under the fast paths (:mod:`torch_payload.kinematics.native`,
:class:`~torch_payload.rigid_body.recursive.RecursiveEstimator`'s update, the zero-phase
filter of :mod:`torch_payload.signal.zero_phase`). Beside ``_validation``, below every
layer, so that every layer may use it.

Optional by design: where no compiler is found, or compiling fails, :func:`compile_c`
returns None and the caller keeps its Python / numpy path. ``TORCH_PAYLOAD_NATIVE=0``
turns it off; ``CC`` names the compiler (default ``cc``). The arithmetic is IEEE double:
no contraction into fused multiply-adds, no fast-math reassociation. The shared object is
built in a temporary folder that is removed as soon as it is loaded: nothing is left on
disk, nothing is cached between processes, nothing happens at import time.
"""

from __future__ import annotations

import ctypes
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

__all__ = ["NATIVE_ENV", "compile_c", "lapack_pointer"]

#: the environment variable that turns the native code off (``0``)
NATIVE_ENV = "TORCH_PAYLOAD_NATIVE"
#: IEEE semantics as Python's and numpy's elementwise operations: no FMA contraction, no
#: fast-math; -O2 for straight-line code
_FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99")
#: a compile of one function takes well under a second; a hung compiler is not waited for
_COMPILE_TIMEOUT_S = 60.0


def _compiler() -> list[str] | None:
    cc = shlex.split(os.environ.get("CC", "") or "cc")
    return cc if cc and shutil.which(cc[0]) else None


def compile_c(source: str) -> ctypes.CDLL | None:
    """``source`` (C99, ``math.h`` included) compiled to a loaded shared library, or None
    where that is not available (no compiler, a failed compile, ``TORCH_PAYLOAD_NATIVE=0``)."""
    if os.environ.get(NATIVE_ENV, "1") == "0":
        return None
    cc = _compiler()
    if cc is None:
        return None
    with tempfile.TemporaryDirectory(prefix="torch_payload_native_") as tmp:
        src, lib = Path(tmp) / "native.c", Path(tmp) / "native.so"
        src.write_text("#include <math.h>\n" + source)
        try:
            done = subprocess.run([*cc, *_FLAGS, str(src), "-o", str(lib), "-lm"],
                                  capture_output=True, timeout=_COMPILE_TIMEOUT_S,
                                  check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        if done.returncode != 0 or not lib.exists():
            return None
        try:
            return ctypes.CDLL(str(lib))  # mapped: the file may go with the folder
        except OSError:
            return None


def lapack_pointer(name: str) -> int | None:
    """The address of SciPy's LAPACK routine ``name`` (``scipy.linalg.cython_lapack``: the
    library that ``scipy.linalg.lapack`` calls, so the same factorisations to the bit), or
    None where SciPy does not export it."""
    try:
        from scipy.linalg import cython_lapack
    except ImportError:  # pragma: no cover - scipy is a dependency
        return None
    cap = getattr(cython_lapack, "__pyx_capi__", {}).get(name)
    if cap is None:
        return None
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_ptr = ctypes.pythonapi.PyCapsule_GetPointer
    get_ptr.restype, get_ptr.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    ptr = get_ptr(cap, get_name(cap))
    return int(ptr) if ptr else None
