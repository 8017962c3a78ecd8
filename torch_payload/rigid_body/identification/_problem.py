"""The identification problem: the error type, the method and offset names, and the stacked
problem every solver works on.

One recording, ``Y (N, k, p)`` / ``y (N, k)`` or flat ``(M, p)`` / ``(M,)``, is checked
(shapes, real finite values, positive weights) and flattened to the M = N k rows
:math:`A x = b` of the measurement model (package docstring). :class:`_Problem` keeps,
besides ``A`` and ``b``, each row's row type (``group``: one noise variance each) and
sample (``cluster``: the k rows of one sample share the noise of its motion signals), the
unknowns' names, where each body's phi block starts, which columns are exact (the offset
identity blocks of :func:`~torch_payload.rigid_body.identification.with_offsets`), the
user's weights, the recordings and the residual correlation length.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch

from torch_payload._validation import check_finite
from torch_payload.rigid_body.inertial import PHI_NAMES

__all__ = [
    "OFFSET_NAMES",
    "_METHODS",
    "IdentificationError",
    "Method",
    "_Problem",
    "_Recording",
    "_as_float64",
    "_check_lags",
    "_extra_names",
    "_finite",
    "_offset_mask",
    "_parse",
    "_single_problem",
    "_user_sqrtw",
]


Method = Literal["ols", "tls", "consistent"]


_METHODS: tuple[str, ...] = ("ols", "tls", "consistent")

#: Names of the 6 constant F/T offsets that :func:`with_offsets` adds (``[force; torque]``).
OFFSET_NAMES: tuple[str, ...] = (
    "offset_fx", "offset_fy", "offset_fz", "offset_tx", "offset_ty", "offset_tz",
)


class IdentificationError(ValueError):
    """Identification cannot give a meaningful answer; the message names the input and a fix."""


@dataclass(frozen=True, eq=False)
class _Recording:
    rows: slice  # rows of the stacked problem
    n_samples: int
    k: int
    group0: int  # index of its first row type among the problem's groups


@dataclass(frozen=True, eq=False)
class _Problem:
    A: torch.Tensor  # (M, p)
    b: torch.Tensor  # (M,)
    group: torch.Tensor  # (M,) long: row type (per recording), for the noise weights
    n_groups: int
    cluster: torch.Tensor  # (M,) long: sample index, rows of one sample share motion noise
    n_clusters: int
    names: tuple[str, ...]
    bodies: tuple[int, ...]  # first column of each phi block
    exact: torch.Tensor  # (p,) bool: columns known without error (offset identity blocks)
    user_sqrtw: torch.Tensor | None  # (M,) sqrt of user weights
    recordings: tuple[_Recording, ...]
    lags: int = 0  # residual correlation length in samples (Newey–West covariance)
    #: each row type's [A_g | b_g] compressed by the caller (any rows with their Gram matrix)
    row_factors: tuple[torch.Tensor, ...] | None = None

    @property
    def p(self) -> int:
        return int(self.A.shape[1])

    @property
    def m(self) -> int:
        return int(self.A.shape[0])

    def phi_cols(self) -> list[int]:
        return [c for b in self.bodies for c in range(b, b + 10)]


def _finite(name: str, x: torch.Tensor, fix: str) -> None:
    try:
        check_finite(name, x)
    except ValueError as err:
        raise IdentificationError(f"{err}; {fix}") from None


def _as_float64(name: str, x: object) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        t = x
    else:
        try:
            t = torch.as_tensor(x, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as err:
            raise IdentificationError(
                f"{name}: expected a tensor or array, got {type(x).__name__}") from err
    if t.is_complex():
        raise IdentificationError(f"{name}: expected real values, got dtype {t.dtype}")
    return t.to(torch.float64)


def _parse(
    Y: object, y: object, name_Y: str = "Y", name_y: str = "y"
) -> tuple[torch.Tensor, torch.Tensor, int, int, bool]:
    """Check and flatten one recording: ``(A (M, p), b (M,), N, k, flat)``."""
    A = _as_float64(name_Y, Y)
    b = _as_float64(name_y, y)
    if A.dim() == 3:
        N, k, p = A.shape
        if tuple(b.shape) != (N, k):
            raise IdentificationError(
                f"{name_y}: expected shape ({N}, {k}) to match {name_Y} of shape "
                f"{tuple(A.shape)} (N samples, k rows, p unknowns), got {tuple(b.shape)}")
    elif A.dim() == 2:
        N, p = A.shape
        k = 1
        if tuple(b.shape) != (N,):
            raise IdentificationError(
                f"{name_y}: expected shape ({N},) to match {name_Y} of shape "
                f"{tuple(A.shape)} (M rows, p unknowns), got {tuple(b.shape)}")
    else:
        raise IdentificationError(
            f"{name_Y}: expected shape (N, k, p) or (M, p), got {tuple(A.shape)}")
    if p < 10:
        raise IdentificationError(
            f"{name_Y}: expected p >= 10 columns (phi first, in PHI_NAMES order, then extra "
            f"unknowns), got {p}; build it with newton_euler.regressor")
    fix = ("drop or interpolate the bad samples (sensor dropouts, a failed differentiation "
           "at the ends) before identifying")
    _finite(name_Y, A, fix)
    _finite(name_y, b, fix)
    return A.reshape(N * k, p), b.reshape(N * k), N, k, A.dim() == 2


def _extra_names(A3: torch.Tensor, k: int, given: Sequence[str] | None) -> tuple[str, ...]:
    """Names of the extra columns: given, or ``offset_*`` for an identity block, or extra_i."""
    p = int(A3.shape[-1])
    n = p - 10
    if given is not None:
        names = tuple(str(s) for s in given)
        if len(names) != n:
            raise IdentificationError(
                f"extra_names: expected {n} names for the {n} columns of Y after phi, got "
                f"{len(names)}")
        return names
    if n == 0:
        return ()
    names_list = [f"extra_{i}" for i in range(n)]
    # an identity block over the k rows of each sample is a constant per-row offset
    if A3.dim() == 3 and n >= k:
        eye = torch.eye(k, dtype=A3.dtype)
        for start in range(10, p - k + 1):
            # the first sample rules out almost every window before the whole column is read
            if (bool((A3[0, :, start:start + k] == eye).all())
                    and bool((A3[:, :, start:start + k] == eye).all())):
                base = OFFSET_NAMES if k == 6 else tuple(f"offset_{j}" for j in range(k))
                names_list[start - 10:start - 10 + k] = base
                break
    return tuple(names_list)


def _offset_mask(A3: torch.Tensor, k: int) -> torch.Tensor:
    """Columns that are an identity block over the k rows (exactly known offset columns)."""
    p = int(A3.shape[-1])
    mask = torch.zeros(p, dtype=torch.bool)
    if A3.dim() != 3:
        return mask
    eye = torch.eye(k, dtype=A3.dtype)
    start = 10
    while start + k <= p:
        # the first sample rules out almost every window before the whole column is read
        if (bool((A3[0, :, start:start + k] == eye).all())
                and bool((A3[:, :, start:start + k] == eye).all())):
            mask[start:start + k] = True
            start += k
        else:
            start += 1
    return mask


def _user_sqrtw(weights: object, N: int, k: int, flat: bool) -> torch.Tensor | None:
    if weights is None:
        return None
    w = _as_float64("weights", weights)
    _finite("weights", w, "pass positive finite inverse variances")
    if flat and tuple(w.shape) in ((1,), (N,)):
        w = w.expand(N)
    elif not flat and tuple(w.shape) == (k,):
        w = w.expand(N, k)
    elif not flat and tuple(w.shape) == (N, k):
        pass
    else:
        expected = f"(1,) or ({N},)" if flat else f"({k},) or ({N}, {k})"
        raise IdentificationError(
            f"weights: expected shape {expected} (inverse noise variances per row type or per "
            f"row), got {tuple(w.shape)}")
    if bool((w <= 0).any()):
        raise IdentificationError("weights: expected positive inverse variances, found <= 0")
    return w.reshape(-1).sqrt()


def _check_lags(lags: object) -> int:
    if isinstance(lags, bool) or not isinstance(lags, int) or lags < 0:
        raise IdentificationError(
            f"correlation_lags: expected a non-negative integer number of samples, got {lags!r}")
    return lags


def _check_row_factors(row_factors: object, k: int, p: int, weights: object
                       ) -> tuple[torch.Tensor, ...] | None:
    if row_factors is None:
        return None
    if weights is not None:
        raise IdentificationError(
            "row_factors: the compressed rows are unweighted; pass either weights or "
            "row_factors, not both")
    items: list[object] = (list(row_factors) if isinstance(row_factors, (list, tuple))
                           else [])
    if (len(items) != k
            or not all(isinstance(R, torch.Tensor) and R.dim() == 2 and R.shape[1] == p + 1
                       for R in items)):
        found = ([tuple(R.shape) if isinstance(R, torch.Tensor) else type(R).__name__
                  for R in items] if isinstance(row_factors, (list, tuple))
                 else type(row_factors).__name__)
        raise IdentificationError(
            f"row_factors: expected {k} tensors (one per row type) of shape (m, {p + 1}) "
            f"(the row type's [Y | y] compressed), got {found}")
    return tuple(R.to(torch.float64) for R in items if isinstance(R, torch.Tensor))


def _single_problem(
    Y: object, y: object, extra_names: Sequence[str] | None, weights: object, lags: int = 0,
    row_factors: object = None,
) -> _Problem:
    A, b, N, k, flat = _parse(Y, y)
    A3 = A if flat else A.reshape(N, k, -1)
    names = PHI_NAMES + _extra_names(A3, k, extra_names)
    M = A.shape[0]
    rows = torch.arange(M)
    return _Problem(
        A=A, b=b, group=rows % k, n_groups=k, cluster=rows // k, n_clusters=N, names=names,
        bodies=(0,), exact=_offset_mask(A3, k), user_sqrtw=_user_sqrtw(weights, N, k, flat),
        recordings=(_Recording(rows=slice(0, M), n_samples=N, k=k, group0=0),),
        lags=_check_lags(lags),
        row_factors=_check_row_factors(row_factors, k, int(A.shape[1]), weights),
    )
