r"""The chain's physics at a controller's rate: :class:`ChainDynamics
<torch_payload.kinematics.ChainDynamics>` and :class:`SensorKinematics
<torch_payload.kinematics.SensorKinematics>` as straight-line Python, one sample or a batch.

A torch call on one sample costs tens of microseconds per operator, and the chain's
physics takes hundreds of them (0.6 ms a sample), so a controller's 1-8 ms cycle had little
left. :class:`FastChain` writes the same recursions once over numbers, runs them once on
symbols, and keeps what it recorded as the source of a plain Python function: every
multiplication by a constant 0 or 1 of the robot's geometry folded away, every sub-term
computed once, nothing left that the outputs do not need. The function runs on Python
floats for one sample (tens of microseconds) and on numpy arrays, column by column, for
a batch (about a microsecond a sample); the same straight line is also written as C
(:attr:`Kernel.c_source`), which :mod:`torch_payload.kinematics.native` compiles for the
online step where a C compiler is found (about a microsecond a sample, one sample at a
time). The folding is exact in IEEE arithmetic
(``x * 1``, ``x + 0``, ``-(x * c) = x * (-c)``), so the two modes and the direct
evaluation of the recursions agree to rounding; the constants come from a
:class:`~torch_payload.kinematics.ChainDynamics` (the URDF read once, through the same
kinematics), with entries within ``snap`` (relative) of 0 or of 1 in magnitude set to
them (the ``cos(pi / 2)`` of an ``rpy``; it moves the results by ~1e-15 relative).

The recursion works in each joint's own frame, turned (once, on the constants) so that
its axis is ``z``: with :math:`E_i = R^{fixed}_i R_z(q_i)` the parent-to-joint rotation
and :math:`d_i` the joint frame's origin in its parent's axes,

.. math::

    \omega_i &= E_i^T \omega_{i-1} + \dot q_i e_z, \qquad
    \alpha_i = E_i^T \alpha_{i-1} + \ddot q_i e_z + (E_i^T \omega_{i-1}) \times \dot q_i e_z,

    (a - g)_i &= E_i^T \big((a - g)_{i-1} + \alpha_{i-1} \times d_i
                + \omega_{i-1} \times (\omega_{i-1} \times d_i)\big),

each link's wrench :math:`(f_l, n_l) = Y(\omega_l, \alpha_l, (a-g)_l)\, \phi_l` in its own
axes, summed up the chain as :math:`F_i = f_i + E_{i+1} F_{i+1}`, :math:`N_i = n_i +
E_{i+1} N_{i+1} + d_{i+1} \times E_{i+1} F_{i+1}`, and :math:`\tau_i = N_{i,z}`. The
measurement frame (MF) follows the last joint frame rigidly; its geometric Jacobian in MF
axes comes from a pass back down the chain. The same model as ``ChainDynamics`` (base
frame, cumulative sums), so the tests hold the two equal to 1e-10; and against Pinocchio.

Conventions as :class:`~torch_payload.kinematics.SensorKinematics`: 6-vectors and
Jacobian rows ``[linear; angular]``, wrenches ``[force; torque]``, everything of the MF in
MF axes, ``a`` the classical acceleration of the MF origin (gravity not in it), float64.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import torch

from torch_payload.constants import GRAVITY
from torch_payload.description.urdf import REVOLUTE_TYPES, read_urdf
from torch_payload.kinematics.chain import ChainDynamics, chain_geometry, urdf_bytes
from torch_payload.kinematics.sensor_kinematics import SensorKinematics

__all__ = ["ChainTerms", "FastChain", "FastState", "Kernel"]

_Array = npt.NDArray[np.float64]
_Vec = tuple[Any, ...]  # 3 numbers
_Mat = tuple[tuple[Any, ...], ...]  # 3 x 3

#: samples per block of the batch mode: bounds the temporaries' memory
BATCH_BLOCK = 8192


# ============================================================================ the tracer
class _Code:
    """Straight-line code recorded from arithmetic on :class:`_Sym` values: one line per
    operation, common sub-terms once (operands of ``+`` and ``*`` in a canonical order)."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str, tuple[str, ...]]] = []  # target, op, operands
        self._cache: dict[tuple[str, ...], str] = {}

    def emit(self, op: str, *operands: str) -> str:
        key = (op, *sorted(operands)) if op in ("+", "*") else (op, *operands)
        name = self._cache.get(key)
        if name is None:
            name = f"_{len(self.lines)}"
            self.lines.append((name, op, operands))
            self._cache[key] = name
        return name

    def source(self, fname: str, args: Sequence[str], outputs: Sequence[Any], *,
               lang: str = "python") -> str:
        """The source of ``def fname(*args): return outputs``: lines the outputs do not need
        dropped, names reused after their last use (few live temporaries in batch mode).
        ``lang="c"``: the same lines as the C function ``void fname(const double *in,
        double *out)`` (``in`` the args in order, ``out`` the outputs; the expressions
        are the same binary operations, fully parenthesised, so C evaluates them in the
        same order; see :mod:`torch_payload.kinematics.native`)."""
        out_names = [o.name for o in outputs if isinstance(o, _Sym)]
        live = set(out_names)
        keep = []
        for target, op, operands in reversed(self.lines):
            if target in live:
                keep.append((target, op, operands))
                live.update(operands)
        keep.reverse()
        # a term used once is written into its user's expression (fewer stores and loads;
        # the same operations on the same operands, so the same rounding)
        uses: dict[str, int] = {}
        for _, _, operands in keep:
            for o in operands:
                uses[o] = uses.get(o, 0) + 1
        for o in out_names:
            uses[o] = uses.get(o, 0) + 2
        inline: dict[str, _Expr] = {}
        lines: list[tuple[str, _Expr]] = []
        for target, op, operands in keep:
            expr = _Expr(op, tuple(inline.pop(o) if o in inline else o for o in operands))
            # (not too deep: the parser takes 200 nested parentheses)
            if uses.get(target, 0) == 1 and op not in ("cos", "sin") and expr.depth() < 50:
                inline[target] = expr
            else:
                lines.append((target, expr))
        last: dict[str, int] = {}
        for k, (_, expr) in enumerate(lines):
            for o in expr.leaves():
                last[o] = k
        for o in out_names:
            last[o] = len(lines)
        rename: dict[str, str] = {}
        free: list[str] = []
        n_regs = 0
        body = []
        for k, (target, expr) in enumerate(lines):
            text = expr.render(rename)
            for o in set(expr.leaves()):
                if last.get(o) == k:
                    free.append(rename[o])
            if free:
                reg = free.pop()
            else:
                reg = f"r{n_regs}"
                n_regs += 1
            rename[target] = reg
            body.append(f"    {reg} = {text}")

        def ret(o: Any) -> str:
            if isinstance(o, _Sym):
                return ("" if o.sign > 0 else "-") + rename.get(o.name, o.name)
            return repr(float(o))

        if lang == "c":
            head = [f"void {fname}(const double *in, double *out) {{"]
            head += [f"    const double {a} = in[{i}];" for i, a in enumerate(args)]
            if n_regs:
                head.append("    double " + ", ".join(f"r{i}" for i in range(n_regs)) + ";")
            c_body = [line + ";" for line in body]
            c_body += [f"    out[{i}] = {ret(o)};" for i, o in enumerate(outputs)]
            return "\n".join(head + c_body) + "\n}\n"
        body.append(f"    return ({''.join(ret(o) + ', ' for o in outputs)})")
        return f"def {fname}({', '.join(args)}):\n" + "\n".join(body) + "\n"


class _Expr(NamedTuple):
    """One operation of the emitted code, its operands names, literals or inlined terms."""

    op: str
    args: tuple[Any, ...]  # str | _Expr

    def depth(self) -> int:
        return 1 + max((a.depth() for a in self.args if isinstance(a, _Expr)), default=0)

    def leaves(self) -> list[str]:
        """The temporaries it reads (names starting with ``_``)."""
        out: list[str] = []
        for a in self.args:
            if isinstance(a, _Expr):
                out.extend(a.leaves())
            elif a.startswith("_"):
                out.append(a)
        return out

    def render(self, rename: dict[str, str]) -> str:
        parts = [f"({a.render(rename)})" if isinstance(a, _Expr) else rename.get(a, a)
                 for a in self.args]
        if self.op in ("cos", "sin"):
            return f"{self.op}({parts[0]})"
        return f" {self.op} ".join(parts)


class _Sym:
    """A traced number: ``sign * name``, ``name`` a line of a :class:`_Code` or an input.
    Python floats are the constants; arithmetic with them folds where it is exact."""

    __slots__ = ("code", "name", "sign")

    def __init__(self, code: _Code, name: str, sign: int = 1) -> None:
        self.code, self.name, self.sign = code, name, sign

    def __neg__(self) -> _Sym:
        return _Sym(self.code, self.name, -self.sign)

    def __add__(self, other: Any) -> Any:
        return _add(self, other)

    __radd__ = __add__

    def __sub__(self, other: Any) -> Any:
        return _add(self, -other)

    def __rsub__(self, other: Any) -> Any:
        return _add(-self, other)

    def __mul__(self, other: Any) -> Any:
        return _mul(self, other)

    __rmul__ = __mul__


def _operand(x: Any) -> tuple[str, int] | None:
    """(text, sign) of a symbol or a non-zero constant; None for a constant zero."""
    if isinstance(x, _Sym):
        return x.name, x.sign
    v = float(x)
    if v == 0.0:
        return None
    return repr(abs(v)), (1 if v > 0 else -1)


def _add(a: _Sym, b: Any) -> Any:
    ob = _operand(b)
    if ob is None:
        return a
    nb, sb = ob
    code = a.code
    if a.sign > 0:
        return _Sym(code, code.emit("+" if sb > 0 else "-", a.name, nb))
    if sb > 0:
        return _Sym(code, code.emit("-", nb, a.name))
    return _Sym(code, code.emit("+", a.name, nb), -1)


def _mul(a: _Sym, b: Any) -> Any:
    ob = _operand(b)
    if ob is None:
        return 0.0
    nb, sb = ob
    if nb == "1.0":
        return a if sb > 0 else -a
    return _Sym(a.code, a.code.emit("*", a.name, nb), a.sign * sb)


class _Trig:
    """cos / sin of a traced input."""

    def __init__(self, code: _Code) -> None:
        self.code = code

    def cos(self, x: _Sym) -> _Sym:
        assert x.sign > 0
        return _Sym(self.code, self.code.emit("cos", x.name))

    def sin(self, x: _Sym) -> _Sym:
        assert x.sign > 0
        return _Sym(self.code, self.code.emit("sin", x.name))


# ============================================================================ 3-vectors
def _cross(a: _Vec, b: _Vec) -> _Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _plus(a: _Vec, b: _Vec) -> _Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _mv(M: _Mat, v: _Vec) -> _Vec:
    """M @ v."""
    return tuple(M[r][0] * v[0] + M[r][1] * v[1] + M[r][2] * v[2]
                 for r in range(3))


def _mtv(M: _Mat, v: _Vec) -> _Vec:
    """M^T @ v."""
    return tuple(M[0][c] * v[0] + M[1][c] * v[1] + M[2][c] * v[2]
                 for c in range(3))


def _mm(A: _Mat, B: _Mat) -> _Mat:
    """A @ B."""
    return tuple(tuple(A[r][0] * B[0][c] + A[r][1] * B[1][c] + A[r][2] * B[2][c]
                       for c in range(3)) for r in range(3))


def _mmt(A: _Mat, B: _Mat) -> _Mat:
    """A @ B^T."""
    return tuple(tuple(A[r][0] * B[c][0] + A[r][1] * B[c][1] + A[r][2] * B[c][2]
                       for c in range(3)) for r in range(3))


def _wrench_regressor(w: _Vec, al: _Vec, ag: _Vec) -> list[list[Any]]:
    """The Newton–Euler regressor (6, 10) of ``rigid_body.newton_euler.regressor`` from w,
    al and a - g (the formulas of ``rigid_body.recursive.wrench_rows``)."""
    wx, wy, wz = w
    ax, ay, az = al
    gx, gy, gz = ag
    xx, yy, zz = wx * wx, wy * wy, wz * wz
    xy, xz, yz = wx * wy, wx * wz, wy * wz
    o = 0.0
    return [
        [gx, -(yy + zz), xy - az, xz + ay, o, o, o, o, o, o],
        [gy, xy + az, -(xx + zz), yz - ax, o, o, o, o, o, o],
        [gz, xz - ay, yz + ax, -(xx + yy), o, o, o, o, o, o],
        [o, o, gz, -gy, ax, ay - xz, az + xy, -yz, yy - zz, yz],
        [o, -gz, o, gx, xz, ax + yz, zz - xx, ay, az - xy, -xz],
        [o, gy, -gx, o, -xy, xx - yy, ax - yz, xy, ay + xz, az],
    ]


def _body_wrench(phi: Sequence[float], w: _Vec, al: _Vec, ag: _Vec) -> tuple[_Vec, _Vec]:
    """``rigid_body.newton_euler.predict_wrench`` of one body: (f, n), n about its origin."""
    m, h = phi[0], (phi[1], phi[2], phi[3])
    xx, xy, xz, yy, yz, zz = phi[4:10]
    f = _plus(_plus((m * ag[0], m * ag[1], m * ag[2]), _cross(al, h)), _cross(w, _cross(w, h)))
    Jw = (xx * w[0] + xy * w[1] + xz * w[2], xy * w[0] + yy * w[1] + yz * w[2],
          xz * w[0] + yz * w[1] + zz * w[2])
    Ja = (xx * al[0] + xy * al[1] + xz * al[2], xy * al[0] + yy * al[1] + yz * al[2],
          xz * al[0] + yz * al[1] + zz * al[2])
    n = _plus(_plus(Ja, _cross(w, Jw)), _cross(h, ag))
    return f, n


# ============================================================================ the model
@dataclass(frozen=True)
class _Constants:
    """The chain's numbers, each joint frame turned so that its axis is z (Python floats)."""

    n: int
    rot_fixed: tuple[_Mat, ...]  # R_{i-1,i} at q = 0
    pos_fixed: tuple[_Vec, ...]  # origin of joint frame i in its parent's axes
    rot_mf: _Mat
    pos_mf: _Vec
    phi: tuple[tuple[float, ...], ...]  # per link, about its origin, its (turned) axes
    #: per link, the 10 x 10 map of its phi in its own frame's axes to the turned axes'
    #: (``phi_turned = T phi_link``: the mass kept, ``Q^T h``, ``Q^T J Q``)
    to_turned: tuple[tuple[tuple[float, ...], ...], ...]
    rotor: tuple[float, ...]
    damping: tuple[float, ...]
    gravity: _Vec  # in base axes


def _to_z(axis: _Array) -> _Array:
    """A rotation Q with Q e_z = axis (unit)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(axis @ z)
    k = np.cross(z, axis)
    s = float(np.linalg.norm(k))
    if s < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = k / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _snap(x: _Array, tol: float, *, unit: bool = False) -> _Array:
    """Entries within ``tol`` of 0 (relative to the largest), or for a rotation (``unit``)
    within ``tol`` of +-1, set to it."""
    out = np.array(x, dtype=np.float64)
    scale = 1.0 if unit else float(np.abs(out).max(initial=0.0))
    out[np.abs(out) <= tol * scale] = 0.0
    if unit:
        one = np.abs(np.abs(out) - 1.0) <= tol
        out[one] = np.sign(out[one])
    return out


def _tup(M: _Array) -> Any:
    if M.ndim == 1:
        return tuple(float(v) for v in M)
    return tuple(_tup(r) for r in M)


def _chain_arrays(chain: ChainDynamics) -> dict[str, _Array]:
    return {k: v.detach().cpu().to(torch.float64).numpy() for k, v in (
        ("rot_fixed", chain.rot_fixed), ("pos_fixed", chain.pos_fixed), ("axis", chain.axis),
        ("rot_mf", chain.rot_mf), ("pos_mf", chain.pos_mf), ("phi", chain.phi_links),
        ("rotor", chain.rotor_inertia), ("damping", chain.damping),
        ("gravity", chain.gravity_base))}


#: (row, column) of the inertia matrix for phi's entries 4..9 (Ixx, Ixy, Ixz, Iyy, Iyz, Izz)
_VECH = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _phi_rotation(Q: _Array) -> _Array:
    """The 10 x 10 linear map ``T`` with ``T phi = [m, Q^T h, vech(Q^T J Q)]``."""
    T = np.zeros((10, 10))
    T[0, 0] = 1.0
    T[1:4, 1:4] = Q.T
    for k, (r, c) in enumerate(_VECH):
        E = np.zeros((3, 3))
        E[r, c] = E[c, r] = 1.0
        Jq = Q.T @ E @ Q
        T[4:, 4 + k] = [Jq[a, b] for a, b in _VECH]
    return T


def _constants(g: dict[str, _Array], snap: float) -> _Constants:
    n = len(g["axis"])
    Q = [_to_z(a / np.linalg.norm(a)) for a in g["axis"]]
    rot, pos, phi, maps = [], [], [], []
    Q_prev = np.eye(3)
    for i in range(n):
        # F_i = T_i Q_i: F_i = F_{i-1} [Q_{i-1}^T R_fixed Q_i] Rz(q_i)
        rot.append(_snap(Q_prev.T @ g["rot_fixed"][i] @ Q[i], snap, unit=True))
        pos.append(Q_prev.T @ g["pos_fixed"][i])
        p = g["phi"][i]
        J = np.array([[p[4], p[5], p[6]], [p[5], p[7], p[8]], [p[6], p[8], p[9]]])
        Jq = Q[i].T @ J @ Q[i]
        phi.append(_snap(np.concatenate(([p[0]], Q[i].T @ p[1:4],
                                         Jq[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]])), snap))
        maps.append(_snap(_phi_rotation(Q[i]), snap))
        Q_prev = Q[i]
    pos_all = _snap(np.array(pos), snap)
    return _Constants(
        n=n, rot_fixed=tuple(_tup(r) for r in rot), pos_fixed=_tup(pos_all),
        rot_mf=_tup(_snap(Q_prev.T @ g["rot_mf"], snap, unit=True)),
        pos_mf=_tup(_snap(Q_prev.T @ g["pos_mf"], snap)), phi=tuple(_tup(p) for p in phi),
        to_turned=tuple(_tup(t) for t in maps),
        rotor=_tup(g["rotor"]), damping=_tup(g["damping"]), gravity=_tup(g["gravity"]))


class ChainTerms(NamedTuple):
    """The chain's quantities of one sample, as numbers (floats, or traced symbols that
    take ``+``, ``-`` and ``*`` with floats) for :meth:`FastChain.compile`.

    ``q, qd, qdd`` (n,) the inputs; of the MF, MF axes: ``R`` (3, 3) ``R_base_mf``, ``p``
    (3,) ``p_base_mf``, ``v, w, al, a, g`` (3,) as :class:`~torch_payload.kinematics.
    SensorState`, ``ag`` = a - g; ``J`` (6, n) the MF's geometric Jacobian (MF axes,
    ``[linear; angular]``), ``Y`` (6, 10) the Newton–Euler regressor of the MF (``[f; tau]
    = Y @ phi``), ``tau_rb`` (n,) the links' rigid-body torques, ``tau`` (n,) plus rotor
    inertia and viscous friction (no Coulomb), ``Yp`` (n, 10) = J^T Y; ``L`` (n, 10 n) the
    links' regressor (``tau_rb = L @ phi_links``, each link's phi about its own frame, as
    :meth:`ChainDynamics.link_regressor <torch_payload.kinematics.ChainDynamics.
    link_regressor>`), only when the terms were traced with ``links=True`` (else empty).
    """

    q: Sequence[Any]
    qd: Sequence[Any]
    qdd: Sequence[Any]
    R: Sequence[Sequence[Any]]
    p: Sequence[Any]
    v: Sequence[Any]
    w: Sequence[Any]
    al: Sequence[Any]
    a: Sequence[Any]
    g: Sequence[Any]
    ag: Sequence[Any]
    J: Sequence[Sequence[Any]]
    Y: Sequence[Sequence[Any]]
    tau_rb: Sequence[Any]
    tau: Sequence[Any]
    Yp: Sequence[Sequence[Any]]
    L: Sequence[Sequence[Any]] = ()


def _link_rows(k: _Constants, frames: Sequence[tuple[_Mat, _Vec, _Vec, _Vec, _Vec]]
               ) -> list[list[Any]]:
    """The links' regressor ``(n, 10 n)``: link l's wrench regressor (its turned axes)
    carried down the chain by the torque recursion's own steps, ``z`` of the moment at
    each joint ``j <= l``, mapped to the link's phi in its own frame (``to_turned``)."""
    n = k.n
    rows: list[list[Any]] = [[0.0] * (10 * n) for _ in range(n)]
    for lk in range(n):
        _, _, w_l, al_l, ag_l = frames[lk]
        Y = _wrench_regressor(w_l, al_l, ag_l)
        Fb = [tuple(Y[r][c] for r in range(3)) for c in range(10)]  # per column: force
        Nb = [tuple(Y[3 + r][c] for r in range(3)) for c in range(10)]  # and moment
        T = k.to_turned[lk]
        for j in range(lk, -1, -1):
            if j < lk:
                E1, d1 = frames[j + 1][0], frames[j + 1][1]
                Fe = [_mv(E1, f) for f in Fb]
                Nb = [_plus(_mv(E1, nb), _cross(d1, fe)) for nb, fe in zip(Nb, Fe, strict=True)]
                Fb = Fe
            turned = [nb[2] for nb in Nb]
            for c in range(10):
                rows[j][10 * lk + c] = sum((turned[r] * T[r][c] for r in range(10)
                                            if T[r][c] != 0.0), 0.0)
    return rows


def _terms(k: _Constants, q: Sequence[Any], qd: Sequence[Any], qdd: Sequence[Any],
           cos: Callable[[Any], Any], sin: Callable[[Any], Any], *,
           links: bool = False) -> ChainTerms:
    """The recursions of the module docstring on numbers (floats or traced symbols);
    ``links``: the links' regressor too (:func:`_link_rows`)."""
    n = k.n
    zero: _Vec = (0.0, 0.0, 0.0)
    R: _Mat = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    p = v = w = al = a = zero
    g = k.gravity
    ag: _Vec = (-g[0], -g[1], -g[2])
    frames: list[tuple[_Mat, _Vec, _Vec, _Vec, _Vec]] = []
    for i in range(n):
        c, s = cos(q[i]), sin(q[i])
        F, d = k.rot_fixed[i], k.pos_fixed[i]
        E: _Mat = tuple((F[r][0] * c + F[r][1] * s, F[r][1] * c - F[r][0] * s, F[r][2])
                        for r in range(3))
        # the parent's motion at this joint's origin (parent axes)
        wd = _cross(w, d)
        cen = _plus(_cross(al, d), _cross(w, wd))
        ag_o, a_o, v_o = _plus(ag, cen), _plus(a, cen), _plus(v, wd)
        u = _mtv(E, w)
        t = _mtv(E, al)
        w = (u[0], u[1], u[2] + qd[i])
        al = (t[0] + u[1] * qd[i], t[1] - u[0] * qd[i], t[2] + qdd[i])
        ag, a, v, g = _mtv(E, ag_o), _mtv(E, a_o), _mtv(E, v_o), _mtv(E, g)
        p = _plus(p, _mv(R, d))
        R = _mm(R, E)
        frames.append((E, d, w, al, ag))
    Rm, pm = k.rot_mf, k.pos_mf
    wd = _cross(w, pm)
    cen = _plus(_cross(al, pm), _cross(w, wd))
    w_m, al_m = _mtv(Rm, w), _mtv(Rm, al)
    ag_m, a_m = _mtv(Rm, _plus(ag, cen)), _mtv(Rm, _plus(a, cen))
    v_m, g_m = _mtv(Rm, _plus(v, wd)), _mtv(Rm, g)
    p_m = _plus(p, _mv(R, pm))
    R_m = _mm(R, Rm)

    # the links' torques, back up the chain
    tau_rb: list[Any] = [0.0] * n
    Fc: _Vec = zero
    Nc: _Vec = zero
    for i in reversed(range(n)):
        _, _, w_i, al_i, ag_i = frames[i]
        f, nn = _body_wrench(k.phi[i], w_i, al_i, ag_i)
        if i + 1 < n:
            E1, d1 = frames[i + 1][0], frames[i + 1][1]
            Fe = _mv(E1, Fc)
            f = _plus(f, Fe)
            nn = _plus(_plus(nn, _mv(E1, Nc)), _cross(d1, Fe))
        Fc, Nc = f, nn
        tau_rb[i] = nn[2]
    tau = [tau_rb[i] + k.rotor[i] * qdd[i] + k.damping[i] * qd[i] for i in range(n)]

    # the MF's Jacobian, MF axes: B_i turns joint frame i's axes into the MF's
    B: _Mat = tuple(tuple(Rm[c][r] for c in range(3)) for r in range(3))
    r_i = _mv(B, pm)  # p_mf - p_i, MF axes
    cols: list[tuple[_Vec, _Vec]] = [(zero, zero)] * n
    for i in reversed(range(n)):
        z = (B[0][2], B[1][2], B[2][2])
        cols[i] = (_cross(z, r_i), z)
        if i > 0:
            B = _mmt(B, frames[i][0])
            r_i = _plus(r_i, _mv(B, frames[i][1]))
    J = [[cols[i][0][r] for i in range(n)] for r in range(3)] + [
        [cols[i][1][r] for i in range(n)] for r in range(3)]
    Y = _wrench_regressor(w_m, al_m, ag_m)
    Yp = [[sum((J[r][i] * Y[r][c] for r in range(6)), 0.0) for c in range(10)]
          for i in range(n)]
    return ChainTerms(q=q, qd=qd, qdd=qdd, R=R_m, p=p_m, v=v_m, w=w_m, al=al_m, a=a_m, g=g_m,
                      ag=ag_m, J=J, Y=Y, tau_rb=tau_rb, tau=tau, Yp=Yp,
                      L=_link_rows(k, frames) if links else ())


@dataclass(frozen=True)
class Kernel:
    """A compiled function of one sample: ``scalar(*q, *qd, *qdd, *extra)`` on Python
    floats returns a tuple of ``size`` floats; ``batch`` is the same code on numpy columns
    ``(B,)`` (its outputs are arrays or, where constant, floats); ``source`` its text.

    ``constants`` is the pattern of what ``build`` returned, one entry per output: None
    where the output is computed, its value where the geometry made it a constant. With
    ``compile(..., drop_constants=True)`` the kernel returns the computed outputs alone
    (``size`` of them, in order), and this pattern says where they go."""

    scalar: Callable[..., tuple[float, ...]]
    batch: Callable[..., tuple[Any, ...]]
    size: int
    n_args: int
    source: str
    constants: tuple[float | None, ...] = ()
    #: the same code as a C function (:mod:`torch_payload.kinematics.native` compiles it)
    c_source: str = ""

    def columns(self, *args: npt.ArrayLike) -> _Array:
        """``batch`` over columns of ``B`` samples (blocks of :data:`BATCH_BLOCK`), stacked
        as ``(B, size)``."""
        cols = [np.asarray(c, dtype=np.float64) for c in args]
        if len(cols) != self.n_args:
            raise ValueError(f"expected {self.n_args} columns, got {len(cols)}")
        m = len(cols[0]) if cols else 0
        # filled output by output (contiguous rows of the transpose: the outputs are
        # columns of B samples), returned as its (B, size) view
        out = np.empty((self.size, m))
        for a in range(0, m, BATCH_BLOCK):
            vals = self.batch(*(c[a:a + BATCH_BLOCK] for c in cols))
            blk = out[:, a:a + BATCH_BLOCK]
            for j, v in enumerate(vals):
                blk[j] = v
        return out.T


class FastState(NamedTuple):
    """The MF's state as :class:`~torch_payload.kinematics.SensorState`, numpy float64:
    ``R_base_mf`` (*batch, 3, 3), ``p_base_mf``, ``v``, ``w``, ``al``, ``a``, ``g``
    (*batch, 3), MF axes."""

    R_base_mf: _Array
    p_base_mf: _Array
    v: _Array
    w: _Array
    al: _Array
    a: _Array
    g: _Array


class FastChain:
    """:class:`~torch_payload.kinematics.ChainDynamics`' and the MF's physics as compiled
    straight-line Python (module docstring), per sample or batched over numpy arrays.

    Args:
        chain: a built ``ChainDynamics``: its numbers (read once from the URDF) are the
            model.
        snap: relative tolerance of the constants set to 0 or +-1 (``0`` keeps them all).

    Every method takes ``q, qd, qdd`` of shape ``(n,)`` (one sample: the scalar code) or
    ``(*batch, n)`` (the batch code) and returns numpy float64. No autograd: for that and
    for GPU batches, the torch classes.
    """

    def __init__(self, chain: ChainDynamics, *, snap: float = 1e-14) -> None:
        if not chain.built:
            raise RuntimeError("chain: expected a built ChainDynamics (build_chain(urdf))")
        self._setup(_chain_arrays(chain), snap, chain.base_frame, chain.sensor_frame,
                    chain.friction.detach().cpu().numpy().copy(), dynamics=True)

    def _setup(self, arrays: dict[str, _Array], snap: float, base: str, sensor: str,
               friction: _Array, *, dynamics: bool) -> None:
        self._k = _constants(arrays, float(snap))
        self.n_joints = self._k.n
        self.base_frame, self.sensor_frame = base, sensor
        #: (n,) [N m] the URDF's Coulomb friction (:meth:`joint_torques`)
        self.friction = friction
        #: False for :meth:`kinematics_only` (no masses: its torques are zero)
        self.dynamics = dynamics
        self._kernels: dict[Any, Kernel] = {}
        self._native: dict[str, Any] = {}  # C source -> NativeKernel | None

    @classmethod
    def from_urdf(cls, urdf: str | Path | bytes, base_frame: str = "base",
                  sensor_frame: str = "ft_frame", *, snap: float = 1e-14) -> FastChain:
        """From a URDF (path or XML text), the chain ``base_frame`` -> ``sensor_frame``,
        through :class:`~torch_payload.kinematics.ChainDynamics` (its inertials, rotor
        inertia and friction included)."""
        n = SensorKinematics(urdf, base_frame, sensor_frame).n_joints
        return cls(ChainDynamics(n, urdf, base_frame=base_frame, sensor_frame=sensor_frame),
                   snap=snap)

    @classmethod
    def kinematics_only(cls, urdf: str | Path | bytes, base_frame: str = "base",
                        sensor_frame: str = "ft_frame", *, snap: float = 1e-14) -> FastChain:
        """The chain's geometry alone (what the F/T route needs): the same frames as
        :meth:`from_urdf` read through :class:`~torch_payload.kinematics.SensorKinematics`,
        without the dynamic model, so a URDF that
        :class:`~torch_payload.kinematics.RobotDynamics` refuses (a movable gripper
        joint, inertials missing) still works; the torques it gives are zero."""
        data = urdf_bytes(urdf)
        kin = SensorKinematics(data, base_frame, sensor_frame)
        model = read_urdf(data)
        links = [j.child for j in model.path(base_frame, sensor_frame)
                 if j.type in REVOLUTE_TYPES]
        rot, pos, axis, rot_mf, pos_mf = (
            x.numpy() for x in chain_geometry(data, base_frame, sensor_frame, links,
                                              mf_kinematics=kin))
        n = kin.n_joints
        arrays = {"rot_fixed": rot, "pos_fixed": pos, "axis": axis, "rot_mf": rot_mf,
                  "pos_mf": pos_mf, "phi": np.zeros((n, 10)), "rotor": np.zeros(n),
                  "damping": np.zeros(n), "gravity": np.array([0.0, 0.0, -GRAVITY])}
        out = cls.__new__(cls)
        out._setup(arrays, snap, base_frame, sensor_frame, np.zeros(n), dynamics=False)
        return out

    # ---------------------------------------------------------------- compiling
    def terms(self, q: Sequence[float], qd: Sequence[float], qdd: Sequence[float]
              ) -> ChainTerms:
        """The recursions evaluated directly on Python floats (no compiled code): the
        reference of the compiled kernels, and slow."""
        return _terms(self._k, [float(x) for x in q], [float(x) for x in qd],
                      [float(x) for x in qdd], math.cos, math.sin)

    def compile(self, build: Callable[[ChainTerms, Sequence[Any]], Sequence[Any]], *,
                n_extra: int = 0, key: Any = None, drop_constants: bool = False,
                links: bool = False) -> Kernel:
        """Compile ``build(terms, extra)`` -> a sequence of numbers into a :class:`Kernel`
        of ``(*q, *qd, *qdd, *extra)``.

        ``build`` receives the :class:`ChainTerms` of a symbolic sample and ``n_extra``
        symbolic inputs, and may combine them with ``+``, ``-``, ``*`` and float
        constants (constants fold into the code). ``key``: cache the kernel under it.
        ``drop_constants``: return only the outputs that are computed (the caller places
        them by :attr:`Kernel.constants`; fewer floats to move a sample). ``links``: trace
        the links' regressor too (:attr:`ChainTerms.L`; it costs the tracing, not the
        kernels that do not use it).
        """
        cache_key = None if key is None else (key, bool(drop_constants), bool(links))
        if cache_key is not None and cache_key in self._kernels:
            return self._kernels[cache_key]
        n = self.n_joints
        code = _Code()
        names = ([f"q{i}" for i in range(n)] + [f"qd{i}" for i in range(n)]
                 + [f"qdd{i}" for i in range(n)] + [f"x{i}" for i in range(n_extra)])
        sym = [_Sym(code, a) for a in names]
        trig = _Trig(code)
        t = _terms(self._k, sym[:n], sym[n:2 * n], sym[2 * n:3 * n], trig.cos, trig.sin,
                   links=links)
        outputs = list(build(t, sym[3 * n:]))
        pattern = tuple(None if isinstance(o, _Sym) else float(o) for o in outputs)
        if drop_constants:
            outputs = [o for o in outputs if isinstance(o, _Sym)]
        src = code.source("kernel", names, outputs)
        c_src = code.source("kernel", names, outputs, lang="c")
        fns = []
        for cos, sin in ((math.cos, math.sin), (np.cos, np.sin)):
            scope: dict[str, Any] = {"cos": cos, "sin": sin}
            exec(compile(src, f"<torch_payload.kinematics.compiled {key!r}>", "exec"), scope)
            fns.append(scope["kernel"])
        kern = Kernel(scalar=fns[0], batch=fns[1], size=len(outputs), n_args=len(names),
                      source=src, constants=pattern, c_source=c_src)
        if cache_key is not None:
            self._kernels[cache_key] = kern
        return kern

    def native(self, kernel: Kernel) -> Any:
        """``kernel`` as machine code (:func:`torch_payload.kinematics.native.native_kernel`:
        a :class:`~torch_payload.kinematics.native.NativeKernel`, or None where no C
        compiler is available), compiled once per chain and kernel."""
        from torch_payload.kinematics.native import native_kernel

        if kernel.c_source not in self._native:
            self._native[kernel.c_source] = native_kernel(kernel)
        return self._native[kernel.c_source]

    def _run(self, key: str, build: Callable[[ChainTerms, Sequence[Any]], Sequence[Any]],
             q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, *, links: bool = False,
             contiguous: bool = True) -> tuple[_Array, tuple[int, ...]]:
        kern = self.compile(build, key=key, links=links)
        n = self.n_joints
        qs = [np.asarray(x, dtype=np.float64) for x in (q, qd, qdd)]
        for name, x in zip(("q", "qd", "qdd"), qs, strict=True):
            if x.ndim == 0 or x.shape[-1] != n or x.shape != qs[0].shape:
                raise ValueError(f"{name}: expected shape (*batch, {n}) (that of q), got "
                                 f"{x.shape}")
        batch = qs[0].shape[:-1]
        if not batch:
            return np.array(kern.scalar(*qs[0].tolist(), *qs[1].tolist(), *qs[2].tolist())), ()
        cols = np.ascontiguousarray(np.concatenate(qs, -1).reshape(-1, 3 * n).T)
        out = kern.columns(*cols)
        return (np.ascontiguousarray(out) if contiguous else out), batch

    # ---------------------------------------------------------------- the physics
    def sensor_state(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                     ) -> FastState:
        """The MF's pose, velocities and accelerations, as :meth:`SensorKinematics.__call__
        <torch_payload.kinematics.SensorKinematics.__call__>` (default gravity)."""
        out, b = self._run("state", lambda t, _: [*(x for r in t.R for x in r), *t.p, *t.v,
                                                  *t.w, *t.al, *t.a, *t.g], q, qd, qdd)
        out = out.reshape(*b, 27)
        return FastState(out[..., :9].reshape(*b, 3, 3), *(out[..., 9 + 3 * j:12 + 3 * j]
                                                           for j in range(6)))

    def wrench_regressor(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                         ) -> _Array:
        """The MF's Newton–Euler regressor ``(*batch, 6, 10)``, as
        ``regressor(*SensorKinematics(...)(q, qd, qdd)[w, al, a, g])``."""
        out, b = self._run("wrench", lambda t, _: [x for r in t.Y for x in r], q, qd, qdd)
        return out.reshape(*b, 6, 10)

    def jacobian(self, q: npt.ArrayLike) -> _Array:
        """The MF origin's geometric Jacobian in MF axes ``(*batch, 6, n)``, as
        :meth:`SensorKinematics.jacobian <torch_payload.kinematics.SensorKinematics.jacobian>`."""
        qa = np.asarray(q, dtype=np.float64)
        z = np.zeros_like(qa)
        out, b = self._run("jacobian", lambda t, _: [x for r in t.J for x in r], qa, z, z)
        return out.reshape(*b, 6, self.n_joints)

    def effort_terms(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                     ) -> tuple[_Array, _Array]:
        """The URDF's joint torques without Coulomb friction ``(*batch, n)`` [N m] and the
        payload regressor ``(*batch, n, 10)``, as :meth:`ChainDynamics.effort_terms
        <torch_payload.kinematics.ChainDynamics.effort_terms>`."""
        n = self.n_joints
        out, b = self._run("effort", lambda t, _: [*t.tau, *(x for r in t.Yp for x in r)],
                           q, qd, qdd)
        out = out.reshape(*b, 11 * n)
        return out[..., :n], out[..., n:].reshape(*b, n, 10)

    def identification_terms(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                             ) -> tuple[_Array, _Array, _Array]:
        """What the batch identification of the effort route reads, from one pass: the
        URDF's joint torques without Coulomb friction ``(*batch, n)``, the payload regressor
        ``(*batch, n, 10)`` and the links' regressor ``(*batch, n, 10 n)``, as
        :meth:`ChainDynamics.effort_terms <torch_payload.kinematics.ChainDynamics.
        effort_terms>` and :meth:`ChainDynamics.link_regressor
        <torch_payload.kinematics.ChainDynamics.link_regressor>`."""
        n = self.n_joints
        out, b = self._run("identification", lambda t, _: [
            *t.tau, *(x for r in t.Yp for x in r), *(x for r in t.L for x in r)],
            q, qd, qdd, links=True, contiguous=False)
        # the torques and the payload regressor contiguous; the links' regressor (most of
        # the outputs) as the kernel's (B, size) view, which callers select from anyway
        return (np.ascontiguousarray(out[..., :n]).reshape(*b, n),
                np.ascontiguousarray(out[..., n:11 * n]).reshape(*b, n, 10),
                out[..., 11 * n:].reshape(*b, n, 10 * n))

    def link_regressor(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                       ) -> _Array:
        """:meth:`ChainDynamics.link_regressor
        <torch_payload.kinematics.ChainDynamics.link_regressor>`: ``(*batch, n, 10 n)``."""
        return self.identification_terms(q, qd, qdd)[2]

    def payload_regressor(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                          ) -> _Array:
        """:meth:`ChainDynamics.payload_regressor
        <torch_payload.kinematics.ChainDynamics.payload_regressor>`: ``(*batch, n, 10)``."""
        return self.effort_terms(q, qd, qdd)[1]

    def rigid_body_torques(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
                           ) -> _Array:
        """The links' rigid-body torques ``(*batch, n)`` (no rotor inertia, no friction), as
        :meth:`ChainDynamics.chain_torques
        <torch_payload.kinematics.ChainDynamics.chain_torques>`."""
        out, b = self._run("tau_rb", lambda t, _: list(t.tau_rb), q, qd, qdd)
        return out.reshape(*b, self.n_joints)

    def joint_torques(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, *,
                      friction: bool = True, coulomb_velocity: float = 0.0) -> _Array:
        """:meth:`ChainDynamics.joint_torques
        <torch_payload.kinematics.ChainDynamics.joint_torques>`: ``(*batch, n)`` [N m]."""
        from torch_payload.kinematics.dynamics import check_coulomb_velocity

        vc = check_coulomb_velocity(coulomb_velocity)
        tau = self.effort_terms(q, qd, qdd)[0]
        if friction:
            qda = np.asarray(qd, dtype=np.float64)
            tau = tau + self.friction * (np.sign(qda) if vc == 0.0 else np.tanh(qda / vc))
        return tau
