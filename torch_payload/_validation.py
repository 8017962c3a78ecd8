"""Argument checks at the public boundary, with one way of writing the message.

Every message names the argument, what was expected and what was found, e.g.
``q: expected shape (*batch, 6), got (3, 7)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = ["as_tensor", "broadcast_shapes", "check_finite", "check_shape"]


def broadcast_shapes(*shapes: Sequence[int]) -> torch.Size:
    """``torch.broadcast_shapes`` by the same rule, in plain Python: torch's goes through
    its reference implementations, whose first call imports SymPy (0.5 s of an identify's
    first call, measured 2026-12-18 with torch 2.13).

    Under ``torch.jit.trace`` (the exported predictor traces the prior) it is torch's, whose
    sizes the trace keeps symbolic: ints taken from them here would freeze the traced batch.

    Raises:
        RuntimeError: shapes that do not broadcast (as torch's)."""
    if torch.jit.is_tracing():
        return torch.broadcast_shapes(*shapes)
    ndim = max((len(sh) for sh in shapes), default=0)
    out = []
    for i in range(-ndim, 0):
        sizes = {int(sh[i]) for sh in shapes if len(sh) >= -i} - {1}
        if len(sizes) > 1:
            raise RuntimeError(f"shapes {[tuple(sh) for sh in shapes]} do not broadcast")
        out.append(sizes.pop() if sizes else 1)
    return torch.Size(out)


def _fmt(shape: Sequence[int | None]) -> str:
    inner = ", ".join("*batch" if s is None else str(s) for s in shape)
    return f"({inner})"


def check_shape(name: str, x: torch.Tensor, trailing: Sequence[int]) -> None:
    """Raise ``ValueError`` unless ``x.shape`` ends with ``trailing``.

    ``trailing`` lists the core dimensions; any number of leading batch dimensions is allowed.
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    n = len(trailing)
    if x.dim() < n or tuple(x.shape[x.dim() - n :]) != tuple(trailing):
        raise ValueError(
            f"{name}: expected shape {_fmt([None, *trailing])}, got {tuple(x.shape)}"
        )


def check_finite(name: str, x: torch.Tensor) -> None:
    """Raise ``ValueError`` if ``x`` holds NaN or infinite values, saying how many."""
    # a finite sum means every entry is finite (a NaN or an inf would make it NaN or inf);
    # the sum is one pass without a mask (30x cheaper on a regressor of millions of
    # entries), and only a sum that is not finite (bad entries, or an overflow) is looked
    # at entry by entry
    if x.dtype == torch.bool or bool(torch.isfinite(x.sum())):
        return
    bad = ~torch.isfinite(x)
    if bool(bad.any()):
        raise ValueError(
            f"{name}: expected finite values, found {int(bad.sum())} NaN/inf of {x.numel()}"
        )


def as_tensor(
    name: str,
    x: object,
    trailing: Sequence[int],
    *,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Convert ``x`` (tensor, array or nested sequence) to a tensor and check it.

    Floating tensors keep their dtype unless ``dtype`` is given; everything else becomes
    ``dtype`` or float64 (the default for physics, see DESIGN.md).
    """
    if isinstance(x, torch.Tensor):
        t = x if dtype is None else x.to(dtype)
        if not t.is_floating_point():
            t = t.to(torch.float64)
    else:
        t = torch.as_tensor(x, dtype=dtype or torch.float64)
    if device is not None:
        t = t.to(device)
    check_shape(name, t, trailing)
    check_finite(name, t)
    return t
