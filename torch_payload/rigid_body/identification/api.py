"""The public functions: :func:`with_offsets`, the solvers :func:`solve_ols`,
:func:`solve_tls`, :func:`solve_consistent`, the dispatch :func:`identify` and
:func:`solve_joint` (gripper calibration and payload recordings together).

And the glue they share: :func:`_run` (weighted least squares, then the method's solver,
the Newey–West covariance where residuals are correlated, and the diagnostics),
:func:`_result` (one body's :class:`IdentificationResult` out of a solution) and
:func:`_single` (one recording, one body).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from torch_payload.rigid_body.identification._knobs import LBFGS_MAX_ITER
from torch_payload.rigid_body.identification._problem import (
    _METHODS,
    OFFSET_NAMES,
    IdentificationError,
    Method,
    _as_float64,
    _check_lags,
    _extra_names,
    _parse,
    _Problem,
    _Recording,
    _single_problem,
)
from torch_payload.rigid_body.identification._solution import _Solution
from torch_payload.rigid_body.identification.consistent import _consistent
from torch_payload.rigid_body.identification.covariance import _correlated_cov
from torch_payload.rigid_body.identification.diagnostics import _diagnose
from torch_payload.rigid_body.identification.ols import _wls
from torch_payload.rigid_body.identification.results import (
    IdentificationResult,
    JointIdentificationResult,
)
from torch_payload.rigid_body.identification.tls import _tls
from torch_payload.rigid_body.inertial import PHI_NAMES, InertialParameters

__all__ = [
    "_result",
    "_run",
    "_single",
    "identify",
    "solve_consistent",
    "solve_joint",
    "solve_ols",
    "solve_tls",
    "with_offsets",
]


def _run(problem: _Problem, method: str, name: str, *, exact: torch.Tensor | None = None,
         max_iter: int = LBFGS_MAX_ITER) -> _Solution:
    if method not in _METHODS:
        raise IdentificationError(f"method: expected one of {_METHODS}, got {method!r}")
    sol, f, sw = _wls(problem, name)
    if method == "tls":
        sol = _tls(problem, sol, sw, name, problem.exact if exact is None else exact)
    elif method == "consistent":
        sol = _consistent(problem, sol, f, sw, max_iter)
    if problem.lags and method != "tls":  # the TLS sandwich has the lags already
        sol.cov = _correlated_cov(problem, sol.x, f, sw)
    _diagnose(problem, sol, f)
    return sol


def _result(problem: _Problem, sol: _Solution, *, phi_col: int, extra_cols: Sequence[int],
            extra_names: Sequence[str], recording: _Recording,
            body_index: int) -> IdentificationResult:
    cols = list(range(phi_col, phi_col + 10)) + list(extra_cols)
    cov = sol.cov[cols][:, cols]
    rows = recording.rows
    r = sol.r[rows].reshape(recording.n_samples, recording.k)
    rms = (r * r).mean(0).sqrt()
    var = sol.noise_var[recording.group0:recording.group0 + recording.k]
    phi = InertialParameters(sol.x[phi_col:phi_col + 10].clone())
    extra = sol.x[list(extra_cols)].clone() if extra_cols else None
    return IdentificationResult(
        parameters=phi, extra=extra, extra_names=tuple(extra_names), covariance=cov,
        std=cov.diagonal().clamp_min(0).sqrt(), condition_number=sol.cond,
        condition_number_raw=sol.cond_raw, rank=sol.rank, residual_rms=rms,
        noise_std=var.clamp_min(0).sqrt(), n_samples=recording.n_samples, method=sol.method,
        physically_consistent=bool(phi.is_physically_consistent()),
        unconstrained_consistent=(None if sol.unconstrained_consistent is None
                                  else sol.unconstrained_consistent[body_index]),
        warnings=tuple(sol.warnings),
    )


def _single(Y: object, y: object, method: str, extra_names: Sequence[str] | None,
            weights: object, lags: int = 0, row_factors: object = None,
            **kw: Any) -> IdentificationResult:
    problem = _single_problem(Y, y, extra_names, weights, lags, row_factors)
    sol = _run(problem, method, "Y", **kw)
    p = problem.p
    return _result(problem, sol, phi_col=0, extra_cols=range(10, p),
                   extra_names=problem.names[10:], recording=problem.recordings[0],
                   body_index=0)


def with_offsets(Y: torch.Tensor) -> torch.Tensor:
    """Append an identity block so that constant per-row offsets become extra unknowns.

    .. math:: y_n = Y_n \\phi + o + \\varepsilon_n \\;=\\; [Y_n \\;\\; I_k] [\\phi; o]

    For the F/T route (k = 6) the offsets are the sensor bias ``[f; tau]``, named
    :data:`OFFSET_NAMES` by the solvers, which recognise the block.

    Args:
        Y: (N, k, p) regressor.

    Returns:
        (N, k, p + k).
    """
    if not isinstance(Y, torch.Tensor) or Y.dim() != 3:
        shape = tuple(Y.shape) if isinstance(Y, torch.Tensor) else type(Y).__name__
        raise IdentificationError(
            f"Y: expected shape (N, k, p) (offsets are per output row type), got {shape}")
    N, k, _ = Y.shape
    eye = torch.eye(k, dtype=Y.dtype, device=Y.device).expand(N, k, k)
    return torch.cat((Y, eye), -1)


def solve_ols(
    Y: torch.Tensor,
    y: torch.Tensor,
    *,
    extra_names: Sequence[str] | None = None,
    weights: torch.Tensor | None = None,
    correlation_lags: int = 0,
) -> IdentificationResult:
    """Weighted linear least squares (see the module docstring for the weights).

    .. math:: \\hat x = \\arg\\min_x \\lVert W^{1/2} (Y x - y) \\rVert^2, \\qquad
              \\mathrm{cov}(\\hat x) = \\hat s^2 (Y^T W Y)^{-1}

    Args:
        Y: (N, k, p) regressor (or (M, p) rows); columns phi (10, PHI_NAMES order) then
            extra unknowns. float64 is used throughout.
        y: (N, k) measurements (or (M,)), in the rows' units (N, N m for the F/T route).
        extra_names: names of the p - 10 extra unknowns; default ``offset_*`` for a block
            made by :func:`with_offsets`, else ``extra_i``.
        weights: inverse noise variances per row type (k,) or per row (N, k); default:
            estimated per row type from a first unweighted pass.
        correlation_lags: residuals are correlated over this many samples (after a
            low-pass filter); the covariance is then the Newey–West sandwich (module
            docstring). 0: independent samples.

    Returns:
        :class:`IdentificationResult` with ``method="ols"``.

    Raises:
        IdentificationError: shape mismatch, NaN/inf, fewer rows than unknowns, or a
            rank-deficient regressor (the message says which parameters the motion did not
            excite).
    """
    return _single(Y, y, "ols", extra_names, weights, correlation_lags)


def solve_tls(
    Y: torch.Tensor,
    y: torch.Tensor,
    *,
    extra_names: Sequence[str] | None = None,
    weights: torch.Tensor | None = None,
    exact_columns: Sequence[int] | None = None,
    correlation_lags: int = 0,
) -> IdentificationResult:
    """Total least squares, for a regressor built from noisy, differentiated signals.

    Ordinary least squares assumes an exact regressor; here Y is computed from measured and
    differentiated joint signals, so its entries carry noise too and OLS is biased toward
    zero (attenuation). TLS perturbs both sides. With the row weights :math:`W` of the OLS
    pass, the column scaling :math:`D` (unit-norm columns of :math:`W^{1/2} Y`) and
    :math:`\\beta = 1 / \\lVert W^{1/2} y \\rVert`, it solves

    .. math::

        \\min_{\\Delta A_2, \\Delta b,\\, z} \\lVert [\\Delta A_2 \\;\\; \\Delta b] \\rVert_F
        \\quad \\text{s.t.} \\quad [A_1 \\;\\; A_2 + \\Delta A_2]\\, z = b + \\Delta b,
        \\qquad A = W^{1/2} Y D, \\; b = \\beta W^{1/2} y, \\; x = D z / \\beta

    where :math:`A_1` are columns known exactly (``exact_columns``; default: the offset
    identity blocks of :func:`with_offsets`), :math:`A_2` the noisy ones. This is the mixed
    LS–TLS problem (Van Huffel & Vandewalle, "The Total Least Squares Problem", SIAM 1991,
    sec. 3.5): a QR factorisation :math:`[A_1\\; A_2\\; b] = Q R` leaves the TLS problem on
    the trailing block :math:`R_{22}` (columns of :math:`A_2` and :math:`b`), solved from the
    right singular vector :math:`v` of its smallest singular value,
    :math:`z_2 = -v_{1:n_2} / v_{n_2+1}`, then :math:`z_1 = R_{11}^{-1}(R_{1b} - R_{12} z_2)`.
    Without exact columns it is the classical TLS of Golub & Van Loan (SIAM J. Numer. Anal.
    17, 1980) via the SVD of the scaled :math:`[A\\; b]`. The scaling assumes errors of equal
    size in every scaled column; structured noise (the same angular velocity noise entering
    several columns, nonlinearly) is not modelled.

    The covariance is the sandwich estimate of the TLS estimating equations,
    :math:`H^{-1} B H^{-1}` for the objective
    :math:`F(z) = \\sum_i r_i^2 / (2 (1 + \\lVert z_2 \\rVert^2))`, :math:`H = \\nabla^2 F`,
    and :math:`B` the outer products of per-sample gradient sums (rows of one sample share
    motion noise).

    Args and Returns: as :func:`solve_ols`; ``method="tls"``. ``exact_columns``: indices of
    error-free columns (0-based, into the p columns).
    """
    problem = _single_problem(Y, y, extra_names, weights, correlation_lags)
    exact = problem.exact.clone()
    if exact_columns is not None:
        exact = torch.zeros(problem.p, dtype=torch.bool)
        idx = list(exact_columns)
        if any(not 0 <= j < problem.p for j in idx):
            raise IdentificationError(
                f"exact_columns: expected indices in [0, {problem.p}), got {idx}")
        exact[idx] = True
    sol = _run(problem, "tls", "Y", exact=exact)
    return _result(problem, sol, phi_col=0, extra_cols=range(10, problem.p),
                   extra_names=problem.names[10:], recording=problem.recordings[0],
                   body_index=0)


def solve_consistent(
    Y: torch.Tensor,
    y: torch.Tensor,
    *,
    extra_names: Sequence[str] | None = None,
    weights: torch.Tensor | None = None,
    max_iter: int = LBFGS_MAX_ITER,
    correlation_lags: int = 0,
) -> IdentificationResult:
    """Physically consistent weighted least squares: a real rigid body, by construction.

    Minimises the weighted squared residual of :func:`solve_ols` over bodies whose
    pseudo-inertia :math:`P(\\phi)` is positive definite (which implies m > 0, a positive
    definite inertia about the centre of mass and its triangle inequalities). Following
    Rucker & Wensing ("Smooth parameterization of rigid-body inertia", IEEE RA-L 7(2), 2022)
    P is parameterised by a log-Cholesky factor, here relative to the starting body
    :math:`P_0 = U_0 U_0^T`:

    .. math::

        P(\\theta) = U U^T, \\quad U = U_0 V(\\theta), \\quad
        V = \\begin{bmatrix} e^{\\theta_1} & \\theta_5 & \\theta_6 & \\theta_7 \\\\
                             0 & e^{\\theta_2} & \\theta_8 & \\theta_9 \\\\
                             0 & 0 & e^{\\theta_3} & \\theta_{10} \\\\
                             0 & 0 & 0 & e^{\\theta_4} \\end{bmatrix}

    with :math:`U_0, V` upper triangular (positive diagonal), so every
    :math:`\\theta \\in \\mathbb{R}^{10}` is a consistent body and every consistent body has
    one :math:`\\theta` (a diffeomorphism onto the cone). :math:`P_0` is the OLS solution's
    pseudo-inertia with its eigenvalues clipped to ``START_MARGIN`` times the largest (the
    nearest consistent body in the Frobenius norm). The extra unknowns stay free: they are
    eliminated exactly by a QR factorisation (for a given phi they are a triangular solve),
    so the objective is :math:`\\lVert R_{\\phi\\phi} D_\\phi (\\phi(\\theta) -
    \\hat\\phi_{OLS}) \\rVert^2` on a p x p triangle, minimised by L-BFGS with a strong-Wolfe
    line search in float64. The problem is convex in phi over a convex set, so when the OLS
    solution is already consistent it is returned unchanged (``unconstrained_consistent``
    True), and otherwise the smooth reparameterisation has no spurious local minima.

    The reported covariance is that of the unconstrained estimator evaluated with the
    constrained residual (it ignores the constraint, so it is conservative where the
    constraint is active).

    Args and Returns: as :func:`solve_ols`; ``method="consistent"``. ``max_iter``: L-BFGS
    iteration budget (a warning says when it ran out before convergence).
    """
    return _single(Y, y, "consistent", extra_names, weights, correlation_lags,
                   max_iter=max_iter)


def identify(
    Y: torch.Tensor,
    y: torch.Tensor,
    *,
    method: Method = "ols",
    offsets: bool = False,
    extra_names: Sequence[str] | None = None,
    weights: torch.Tensor | None = None,
    correlation_lags: int = 0,
    row_factors: Sequence[torch.Tensor] | None = None,
) -> IdentificationResult:
    """Identify phi (and extras) with ``method`` ``"ols"``, ``"tls"`` or ``"consistent"``.

    Args:
        Y: (N, k, p) regressor; y: (N, k) measurements (or flat (M, p) / (M,)).
        method: which solver (:func:`solve_ols`, :func:`solve_tls`, :func:`solve_consistent`).
        offsets: add constant per-row offsets as extra unknowns (:func:`with_offsets`);
            needs the (N, k, p) form.
        extra_names, weights, correlation_lags: as :func:`solve_ols` (``extra_names`` for
            the columns of Y after phi, not counting the offsets added here).
        row_factors: when the caller has them, each row type's rows ``[Y[:, j] | y[:, j]]``
            compressed by an orthogonal transform (k tensors (m_j, p + 1): a QR factor, or
            any rows with the same Gram matrix); the weighted passes then start from them
            instead of compressing the rows again (the same solution, to rounding). Not
            with ``weights`` or ``offsets``.
    """
    if method not in _METHODS:
        raise IdentificationError(f"method: expected one of {_METHODS}, got {method!r}")
    if row_factors is not None:
        if offsets:
            raise IdentificationError(
                "row_factors: they compress the rows as given; with offsets=True the "
                "offsets' columns are not in them (add them to Y with with_offsets first)")
        return _single(Y, y, method, extra_names, weights, correlation_lags,
                       row_factors=row_factors)
    if offsets:
        Yt = _as_float64("Y", Y)
        if extra_names is None and Yt.dim() == 3:
            extra_names = _extra_names(Yt, int(Yt.shape[1]), None)
        Y = with_offsets(Yt)
        if extra_names is not None:
            k = int(Y.shape[1])
            extra_names = (tuple(extra_names)
                           + (OFFSET_NAMES if k == 6 else tuple(f"offset_{j}" for j in range(k))))
    kw: dict[str, Any] = {"extra_names": extra_names, "weights": weights,
                          "correlation_lags": correlation_lags}
    if method == "ols":
        return solve_ols(Y, y, **kw)
    if method == "tls":
        return solve_tls(Y, y, **kw)
    return solve_consistent(Y, y, **kw)


def solve_joint(
    Y_cal: torch.Tensor,
    y_cal: torch.Tensor,
    Y_pay: torch.Tensor,
    y_pay: torch.Tensor,
    *,
    method: Method = "ols",
    offsets: bool = False,
    max_iter: int = LBFGS_MAX_ITER,
    correlation_lags: int = 0,
) -> JointIdentificationResult:
    """Gripper calibration and payload recordings, identified together.

    The sensor sees the gripper alone in the calibration recording and gripper plus payload
    in the payload recording (phi is additive), so with the unknowns
    :math:`x = [\\phi_g; \\phi_p; o_{cal}; o_{pay}]` (offsets only with ``offsets=True``,
    one set per recording since a sensor's bias drifts between recordings):

    .. math::

        \\begin{bmatrix} y_{cal} \\\\ y_{pay} \\end{bmatrix} =
        \\begin{bmatrix} Y_{cal} & 0 & I & 0 \\\\ Y_{pay} & Y_{pay} & 0 & I \\end{bmatrix} x

    This is better than subtracting two separate fits: the payload's std comes from the
    joint covariance (it includes the gripper's uncertainty), and with ``"consistent"``
    both bodies are constrained to be physically consistent (the difference of two
    consistent fits need not be). Noise variances are estimated per recording and row type.

    Args:
        Y_cal, Y_pay: (N1, k, 10), (N2, k, 10) regressors of the two recordings (phi
            columns only; the offsets are added here); or flat (M, 10) without offsets.
        y_cal, y_pay: (N1, k), (N2, k) measurements (or flat).
        method: ``"ols"``, ``"tls"`` (offset columns exact) or ``"consistent"``.
        offsets: a constant per-row offset per recording as extra unknowns.
        max_iter: L-BFGS budget for ``"consistent"``.
        correlation_lags: as :func:`solve_ols` (lags within each recording).

    Returns:
        :class:`JointIdentificationResult`.
    """
    if method not in _METHODS:
        raise IdentificationError(f"method: expected one of {_METHODS}, got {method!r}")
    A1, b1, N1, k1, flat1 = _parse(Y_cal, y_cal, "Y_cal", "y_cal")
    A2, b2, N2, k2, flat2 = _parse(Y_pay, y_pay, "Y_pay", "y_pay")
    for nm, A in (("Y_cal", A1), ("Y_pay", A2)):
        if A.shape[1] != 10:
            raise IdentificationError(
                f"{nm}: expected 10 columns (phi only; offsets are added with offsets=True), "
                f"got {A.shape[1]}")
    flat = flat1 or flat2
    if k1 != k2:
        raise IdentificationError(
            f"Y_cal, Y_pay: expected the same number of rows per sample, got {k1} and {k2}")
    if offsets and flat:
        raise IdentificationError(
            "Y_cal, Y_pay: offsets need the (N, k, 10) form (one offset per row type)")
    k = k1
    M1, M2 = A1.shape[0], A2.shape[0]
    # payload rows see gripper + payload: the same regressor in both phi blocks
    blocks1, blocks2 = [A1, A1.new_zeros(M1, 10)], [A2, A2]
    names = [f"gripper.{n}" for n in PHI_NAMES] + [f"payload.{n}" for n in PHI_NAMES]
    base = OFFSET_NAMES if k == 6 else tuple(f"offset_{j}" for j in range(k))
    if offsets:
        e1 = torch.eye(k, dtype=A1.dtype).repeat(N1, 1)
        e2 = torch.eye(k, dtype=A1.dtype).repeat(N2, 1)
        blocks1 += [e1, A1.new_zeros(M1, k)]
        blocks2 += [A2.new_zeros(M2, k), e2]
        names += [f"cal.{n}" for n in base] + [f"pay.{n}" for n in base]
    A = torch.cat((torch.cat(blocks1, 1), torch.cat(blocks2, 1)), 0)
    b = torch.cat((b1, b2))
    p = A.shape[1]
    rows1, rows2 = torch.arange(M1), torch.arange(M2)
    exact = torch.zeros(p, dtype=torch.bool)
    exact[20:] = True
    rec1 = _Recording(rows=slice(0, M1), n_samples=N1, k=k, group0=0)
    rec2 = _Recording(rows=slice(M1, M1 + M2), n_samples=N2, k=k, group0=k)
    problem = _Problem(
        A=A, b=b, group=torch.cat((rows1 % k, rows2 % k + k)), n_groups=2 * k,
        cluster=torch.cat((rows1 // k, rows2 // k + N1)), n_clusters=N1 + N2,
        names=tuple(names), bodies=(0, 10), exact=exact, user_sqrtw=None,
        recordings=(rec1, rec2), lags=_check_lags(correlation_lags),
    )
    sol = _run(problem, method, "Y_cal, Y_pay", max_iter=max_iter)
    off1 = list(range(20, 20 + k)) if offsets else []
    off2 = list(range(20 + k, 20 + 2 * k)) if offsets else []
    gripper = _result(problem, sol, phi_col=0, extra_cols=off1,
                      extra_names=base if offsets else (), recording=rec1, body_index=0)
    payload = _result(problem, sol, phi_col=10, extra_cols=off2,
                      extra_names=base if offsets else (), recording=rec2, body_index=1)
    return JointIdentificationResult(gripper=gripper, payload=payload, covariance=sol.cov,
                                     names=tuple(names))
