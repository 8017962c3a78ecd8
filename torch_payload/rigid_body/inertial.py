"""The 10 inertial parameters of a rigid body, and their conversions.

The ordering is defined here once and used everywhere (code, files, docs):

.. math::

    \\phi = [m,\\ m c_x,\\ m c_y,\\ m c_z,
            \\ J_{xx},\\ J_{xy},\\ J_{xz},\\ J_{yy},\\ J_{yz},\\ J_{zz}]

about the origin O of a reference frame (for torch_payload: the F/T measurement frame) and in
its axes. ``J`` is the inertia about O, related to the inertia about the centre of mass by
the parallel-axis theorem :math:`J_O = J_c + m [c]_\\times^T [c]_\\times`.

The pseudo-inertia :math:`P = \\int [x; 1][x; 1]^T dm = [[\\Sigma, h], [h^T, m]]` with
:math:`\\Sigma = \\tfrac12 \\mathrm{tr}(J) 1 - J` and :math:`h = m c` is positive definite
exactly for the physically consistent bodies (Wensing, Kim, Slotine, "Linear matrix
inequalities for physically consistent inertial parameter identification", IEEE RA-L 2018),
and it transforms under a rigid motion as :math:`P_A = T_{AB} P_B T_{AB}^T`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import torch

from torch_payload._validation import as_tensor, broadcast_shapes, check_finite, check_shape
from torch_payload.rigid_body.rotations import matrix_to_quat, quat_to_matrix

__all__ = [
    "PHI_NAMES",
    "InertialParameters",
    "inertia_matrix",
    "inertia_problem",
    "inertia_vector",
    "pack",
    "unpack",
]

#: Names of the entries of phi, in order.
PHI_NAMES: tuple[str, ...] = (
    "m", "mcx", "mcy", "mcz", "Jxx", "Jxy", "Jxz", "Jyy", "Jyz", "Jzz",
)


def inertia_matrix(j6: torch.Tensor) -> torch.Tensor:
    """Symmetric 3x3 matrix from ``[Jxx, Jxy, Jxz, Jyy, Jyz, Jzz]``.

    Args:
        j6: (*batch, 6) [kg m^2].

    Returns:
        (*batch, 3, 3) [kg m^2].
    """
    check_shape("j6", j6, (6,))
    xx, xy, xz, yy, yz, zz = j6.unbind(-1)
    return torch.stack(
        (torch.stack((xx, xy, xz), -1), torch.stack((xy, yy, yz), -1),
         torch.stack((xz, yz, zz), -1)),
        -2,
    )


def inertia_vector(J: torch.Tensor) -> torch.Tensor:
    """``[Jxx, Jxy, Jxz, Jyy, Jyz, Jzz]`` of a (symmetrised) 3x3 matrix.

    Args:
        J: (*batch, 3, 3) [kg m^2].

    Returns:
        (*batch, 6) [kg m^2].
    """
    check_shape("J", J, (3, 3))
    S = 0.5 * (J + J.transpose(-1, -2))
    return torch.stack(
        (S[..., 0, 0], S[..., 0, 1], S[..., 0, 2], S[..., 1, 1], S[..., 1, 2], S[..., 2, 2]), -1
    )


def inertia_problem(J: torch.Tensor, *, rtol: float = 1e-9) -> str | None:
    """Why a 3x3 inertia about a body's centre of mass cannot be a rigid body's, or ``None``.

    A rigid body's :math:`J_c` is symmetric and positive definite, and its principal moments
    obey the triangle inequalities :math:`J_1 \\le J_2 + J_3` (and permutations: each is
    :math:`\\int (r^2 - x_k^2)\\, dm`, so the sum of two is at least the third).

    Args:
        J: (3, 3) [kg m^2].
        rtol: relative tolerance against the largest entry (rounding of a datasheet's
            numbers; 1e-9 is far below any physical difference and far above float64's).

    Returns:
        One phrase for the first property that fails (the input's numbers in it), or
        ``None`` when it is a rigid body's inertia.
    """
    J = torch.as_tensor(J, dtype=torch.float64)
    if tuple(J.shape) != (3, 3):
        return f"must be 3x3, got shape {tuple(J.shape)}"
    if not bool(torch.isfinite(J).all()):
        return "has entries that are not finite numbers"
    scale = float(J.abs().max())
    if scale == 0.0:
        return "is zero (a body has a positive inertia about every axis)"
    tol = rtol * scale
    asym = float((J - J.T).abs().max())
    if asym > tol:
        i, j = divmod(int((J - J.T).abs().argmax()), 3)
        return (f"is not symmetric (J[{i}][{j}] = {float(J[i, j]):g} but J[{j}][{i}] = "
                f"{float(J[j, i]):g})")
    moments = torch.linalg.eigvalsh(0.5 * (J + J.T))
    if float(moments[0]) <= tol:
        return (f"is not positive definite (principal moments "
                f"{', '.join(f'{float(v):.4g}' for v in moments)} kg m^2)")
    a, b, c = (float(v) for v in moments)
    if c > a + b + tol:
        return (f"breaks the triangle inequality of its principal moments ({c:.4g} > "
                f"{a:.4g} + {b:.4g} kg m^2: no mass distribution has them)")
    return None


def pack(mass: torch.Tensor, first_moment: torch.Tensor, inertia: torch.Tensor) -> torch.Tensor:
    """phi from mass, first moment ``m c`` and inertia about the frame origin.

    Args:
        mass: (*batch,) [kg].
        first_moment: (*batch, 3) [kg m], ``m c``.
        inertia: (*batch, 3, 3) [kg m^2], about the frame origin.

    Returns:
        phi: (*batch, 10).
    """
    check_shape("first_moment", first_moment, (3,))
    check_shape("inertia", inertia, (3, 3))
    return torch.cat((mass[..., None], first_moment, inertia_vector(inertia)), -1)


def unpack(phi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inverse of :func:`pack`: ``(mass (*batch,), m c (*batch, 3), J_O (*batch, 3, 3))``."""
    check_shape("phi", phi, (10,))
    return phi[..., 0], phi[..., 1:4], inertia_matrix(phi[..., 4:10])


def _eye3(like: torch.Tensor) -> torch.Tensor:
    return torch.eye(3, dtype=like.dtype, device=like.device)


class InertialParameters:
    """A batch of rigid bodies described by phi (see the module docstring for the order).

    Args:
        phi: (*batch, 10), float (float64 unless given otherwise), about the reference
            frame's origin, in its axes. Units kg, kg m, kg m^2.

    Constructors: :meth:`from_mass_com_inertia`, :meth:`from_box`, :meth:`from_cylinder`,
    :meth:`from_pseudo_inertia`, :meth:`from_mujoco`. Bodies add (``a + b`` is the rigid
    union of two bodies in the same frame) and move (:meth:`transform`).
    """

    __slots__ = ("phi",)

    def __init__(self, phi: torch.Tensor | Sequence[float]) -> None:
        self.phi: torch.Tensor = as_tensor("phi", phi, (10,))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_mass_com_inertia(
        cls,
        mass: torch.Tensor | float,
        com: torch.Tensor | Sequence[float],
        inertia_com: torch.Tensor | Sequence[Sequence[float]],
    ) -> InertialParameters:
        """From mass, centre of mass and inertia about the centre of mass.

        .. math:: J_O = J_c + m\\,(\\lVert c \\rVert^2 1 - c c^T)

        Args:
            mass: (*batch,) [kg].
            com: (*batch, 3) [m], in the reference frame.
            inertia_com: (*batch, 3, 3) [kg m^2], about the centre of mass, reference axes.
        """
        c = as_tensor("com", com, (3,))
        Jc = as_tensor("inertia_com", inertia_com, (3, 3), dtype=c.dtype, device=c.device)
        m = torch.as_tensor(mass, dtype=c.dtype, device=c.device)
        check_finite("mass", m)
        batch = broadcast_shapes(m.shape, c.shape[:-1], Jc.shape[:-2])
        m, c, Jc = m.expand(batch), c.expand(*batch, 3), Jc.expand(*batch, 3, 3)
        cc = (c * c).sum(-1)[..., None, None] * _eye3(c) - c[..., :, None] * c[..., None, :]
        return cls(pack(m, m[..., None] * c, Jc + m[..., None, None] * cc))

    @classmethod
    def from_box(
        cls,
        mass: torch.Tensor | float,
        size: torch.Tensor | Sequence[float],
        *,
        com_offset: torch.Tensor | Sequence[float] | None = None,
        rotation: torch.Tensor | None = None,
    ) -> InertialParameters:
        """A solid box of uniform density.

        Args:
            mass: (*batch,) [kg].
            size: (*batch, 3) full edge lengths [m] along the box's own axes.
            com_offset: (*batch, 3) [m], the box centre in the reference frame; default 0.
            rotation: (*batch, 3, 3) ``R_ref_box``; default identity.

        .. math:: J_{c,xx} = \\tfrac{m}{12}(s_y^2 + s_z^2) \\text{ and cyclic}
        """
        s = as_tensor("size", size, (3,))
        m = torch.as_tensor(mass, dtype=s.dtype, device=s.device)
        sq = s * s
        diag = torch.stack((sq[..., 1] + sq[..., 2], sq[..., 0] + sq[..., 2],
                            sq[..., 0] + sq[..., 1]), -1) * (m[..., None] / 12.0)
        return cls._from_principal(m, diag, com_offset, rotation)

    @classmethod
    def from_cylinder(
        cls,
        mass: torch.Tensor | float,
        radius: torch.Tensor | float,
        length: torch.Tensor | float,
        *,
        com_offset: torch.Tensor | Sequence[float] | None = None,
        rotation: torch.Tensor | None = None,
    ) -> InertialParameters:
        """A solid cylinder of uniform density, its axis along its own z.

        Args:
            mass, radius [m], length [m]: (*batch,).
            com_offset: (*batch, 3) [m], the cylinder centre in the reference frame.
            rotation: (*batch, 3, 3) ``R_ref_cyl``; default identity (axis along ref z).

        .. math:: J_{c,zz} = \\tfrac12 m r^2,\\quad J_{c,xx} = J_{c,yy} = \\tfrac{m}{12}(3r^2 + L^2)
        """
        r = torch.as_tensor(radius, dtype=torch.float64)
        L = torch.as_tensor(length, dtype=r.dtype)
        m = torch.as_tensor(mass, dtype=r.dtype)
        for name, x in (("mass", m), ("radius", r), ("length", L)):
            check_finite(name, x)
        side = m * (3 * r * r + L * L) / 12.0
        diag = torch.stack(torch.broadcast_tensors(side, side, 0.5 * m * r * r), -1)
        return cls._from_principal(m, diag, com_offset, rotation)

    @classmethod
    def _from_principal(
        cls,
        m: torch.Tensor,
        diag: torch.Tensor,
        com_offset: torch.Tensor | Sequence[float] | None,
        rotation: torch.Tensor | None,
    ) -> InertialParameters:
        Jc = torch.diag_embed(diag)
        if rotation is not None:
            R = as_tensor("rotation", rotation, (3, 3), dtype=diag.dtype)
            Jc = R @ Jc @ R.transpose(-1, -2)
        if com_offset is None:
            c = torch.zeros(diag.shape, dtype=diag.dtype)
        else:
            c = as_tensor("com_offset", com_offset, (3,), dtype=diag.dtype)
        if bool((m <= 0).any()):
            raise ValueError(f"mass: expected > 0 kg, got {m.tolist()}")
        return cls.from_mass_com_inertia(m, c, Jc)

    @classmethod
    def from_pseudo_inertia(cls, P: torch.Tensor) -> InertialParameters:
        """From the 4x4 pseudo-inertia (see the module docstring).

        Args:
            P: (*batch, 4, 4) [kg, kg m, kg m^2].
        """
        check_shape("P", P, (4, 4))
        Sigma = P[..., :3, :3]
        J = torch.diagonal(Sigma, dim1=-2, dim2=-1).sum(-1)[..., None, None] * _eye3(P) - Sigma
        return cls(pack(P[..., 3, 3], P[..., :3, 3], J))

    @classmethod
    def from_mujoco(
        cls,
        mass: torch.Tensor | float,
        pos: torch.Tensor | Sequence[float],
        *,
        quat: torch.Tensor | Sequence[float] | None = None,
        diaginertia: torch.Tensor | Sequence[float] | None = None,
        fullinertia: torch.Tensor | Sequence[float] | None = None,
    ) -> InertialParameters:
        """From a MuJoCo body ``<inertial>``: ``pos`` (centre of mass in the body frame) with
        either ``quat`` (``wxyz``, principal axes in the body frame) + ``diaginertia``, or
        ``fullinertia`` in MuJoCo's order ``[ixx, iyy, izz, ixy, ixz, iyz]`` about the centre
        of mass in body axes. The result is about the body frame origin, in body axes.
        """
        p = as_tensor("pos", pos, (3,))
        if (diaginertia is None) == (fullinertia is None):
            raise ValueError(
                "from_mujoco: expected exactly one of diaginertia / fullinertia, got "
                f"{'both' if diaginertia is not None else 'neither'}"
            )
        if fullinertia is not None:
            f = as_tensor("fullinertia", fullinertia, (6,), dtype=p.dtype)
            Jc = inertia_matrix(torch.stack(
                (f[..., 0], f[..., 3], f[..., 4], f[..., 1], f[..., 5], f[..., 2]), -1))
        else:
            d = as_tensor("diaginertia", diaginertia, (3,), dtype=p.dtype)
            R = (quat_to_matrix(as_tensor("quat", quat, (4,), dtype=p.dtype))
                 if quat is not None else _eye3(d))
            Jc = R @ torch.diag_embed(d) @ R.transpose(-1, -2)
        return cls.from_mass_com_inertia(mass, p, Jc)

    # ----------------------------------------------------------------- views
    @property
    def batch_shape(self) -> torch.Size:
        return self.phi.shape[:-1]

    @property
    def dtype(self) -> torch.dtype:
        return self.phi.dtype

    @property
    def mass(self) -> torch.Tensor:
        """(*batch,) [kg]."""
        return self.phi[..., 0]

    @property
    def first_moment(self) -> torch.Tensor:
        """``m c``: (*batch, 3) [kg m]."""
        return self.phi[..., 1:4]

    @property
    def com(self) -> torch.Tensor:
        """Centre of mass (*batch, 3) [m] in the reference frame (NaN where m = 0)."""
        return self.phi[..., 1:4] / self.phi[..., :1]

    @property
    def inertia(self) -> torch.Tensor:
        """Inertia about the reference frame origin, (*batch, 3, 3) [kg m^2]."""
        return inertia_matrix(self.phi[..., 4:10])

    @property
    def inertia_about_com(self) -> torch.Tensor:
        """Inertia about the centre of mass, reference axes, (*batch, 3, 3) [kg m^2].

        .. math::

            J_c = J_O - m (\\lVert c \\rVert^2 1 - c c^T) = J_O - (\\lVert h \\rVert^2 1 - h h^T)/m
        """
        h = self.first_moment
        hh = (h * h).sum(-1)[..., None, None] * _eye3(h) - h[..., :, None] * h[..., None, :]
        return self.inertia - hh / self.mass[..., None, None]

    def pseudo_inertia(self) -> torch.Tensor:
        """The 4x4 pseudo-inertia ``[[Sigma, h], [h^T, m]]``, (*batch, 4, 4)."""
        J = self.inertia
        Sigma = 0.5 * torch.diagonal(J, dim1=-2, dim2=-1).sum(-1)[..., None, None] * _eye3(J) - J
        h = self.first_moment
        top = torch.cat((Sigma, h[..., :, None]), -1)
        bottom = torch.cat((h, self.mass[..., None]), -1)[..., None, :]
        return torch.cat((top, bottom), -2)

    def is_physically_consistent(self, *, tol: float = 0.0) -> torch.Tensor:
        """Whether each body is a real rigid body: pseudo-inertia positive definite.

        This implies m > 0, J_c positive definite and the triangle inequalities of its
        principal moments. ``tol`` is a relative margin: the smallest eigenvalue of P must
        exceed ``tol`` times the largest.

        Returns:
            (*batch,) bool.
        """
        ev = torch.linalg.eigvalsh(self.pseudo_inertia())
        return ev[..., 0] > tol * ev[..., -1].abs()

    def require_physically_consistent(self, name: str = "phi") -> None:
        """Raise ``ValueError`` naming ``name`` if any body is not physically consistent."""
        ok = self.is_physically_consistent()
        if not bool(ok.all()):
            bad = (~ok).nonzero().tolist()
            raise ValueError(
                f"{name}: expected physically consistent inertial parameters (positive "
                f"definite pseudo-inertia), found {len(bad)} that are not, at batch indices "
                f"{bad[:5]}; check the mass (> 0), the inertia (positive definite, triangle "
                "inequalities) or use the consistent solver"
            )

    # ----------------------------------------------------------------- algebra
    def __add__(self, other: InertialParameters) -> InertialParameters:
        """The rigid union of two bodies expressed in the same frame (phi is additive)."""
        if not isinstance(other, InertialParameters):
            return NotImplemented
        return InertialParameters(self.phi + other.phi.to(self.phi))

    def __sub__(self, other: InertialParameters) -> InertialParameters:
        """Remove a known body (for example the gripper) from a composite."""
        if not isinstance(other, InertialParameters):
            return NotImplemented
        return InertialParameters(self.phi - other.phi.to(self.phi))

    @staticmethod
    def sum(bodies: Iterable[InertialParameters]) -> InertialParameters:
        """Union of several bodies expressed in the same frame."""
        items = list(bodies)
        if not items:
            raise ValueError("bodies: expected at least one InertialParameters, got none")
        return InertialParameters(torch.stack([b.phi for b in items]).sum(0))

    def transform(self, R_a_b: torch.Tensor, p_a_b: torch.Tensor) -> InertialParameters:
        """Re-express parameters given about frame b in frame a.

        With ``p_a = R_a_b @ p_b + p_a_b`` the pseudo-inertia maps as
        :math:`P_a = T_{ab} P_b T_{ab}^T`, :math:`T_{ab} = [[R_{ab}, p_{ab}], [0, 1]]`.

        Args:
            R_a_b: (*batch, 3, 3). p_a_b: (*batch, 3) [m].
        """
        R = as_tensor("R_a_b", R_a_b, (3, 3), dtype=self.dtype)
        p = as_tensor("p_a_b", p_a_b, (3,), dtype=self.dtype)
        batch = broadcast_shapes(R.shape[:-2], p.shape[:-1])
        T = torch.zeros(*batch, 4, 4, dtype=self.dtype, device=self.phi.device)
        T[..., :3, :3] = R
        T[..., :3, 3] = p
        T[..., 3, 3] = 1.0
        P_a = T @ self.pseudo_inertia() @ T.transpose(-1, -2)
        return InertialParameters.from_pseudo_inertia(P_a)

    def to_mujoco(self) -> dict[str, torch.Tensor]:
        """MuJoCo ``<inertial>`` attributes: ``mass``, ``pos``, ``quat`` (``wxyz``, principal
        axes, right-handed), ``diaginertia`` (ascending) and ``fullinertia``
        (``[ixx, iyy, izz, ixy, ixz, iyz]`` about the centre of mass)."""
        Jc = self.inertia_about_com
        ev, V = torch.linalg.eigh(0.5 * (Jc + Jc.transpose(-1, -2)))
        # eigh may return a reflection; flip the last axis to make the frame right-handed
        det = torch.linalg.det(V)
        V = torch.cat((V[..., :2], V[..., 2:] * det[..., None, None].sign()), -1)
        full = torch.stack((Jc[..., 0, 0], Jc[..., 1, 1], Jc[..., 2, 2], Jc[..., 0, 1],
                            Jc[..., 0, 2], Jc[..., 1, 2]), -1)
        return {"mass": self.mass, "pos": self.com, "quat": matrix_to_quat(V),
                "diaginertia": ev, "fullinertia": full}

    # ----------------------------------------------------------------- misc
    def to(self, *args: Any, **kwargs: Any) -> InertialParameters:
        """``torch.Tensor.to`` on phi."""
        return InertialParameters(self.phi.to(*args, **kwargs))

    def __getitem__(self, index: Any) -> InertialParameters:
        """Index the batch dimensions."""
        if not isinstance(index, tuple):
            index = (index,)
        return InertialParameters(self.phi[(*index, slice(None))])

    def tolist(self) -> list[Any]:
        """phi as nested Python floats (for JSON metadata)."""
        out: list[Any] = self.phi.tolist()
        return out

    def __repr__(self) -> str:
        if self.phi.dim() == 1:
            c = self.com.tolist()
            return (f"InertialParameters(m={self.mass.item():.6g} kg, "
                    f"c=[{c[0]:.4g}, {c[1]:.4g}, {c[2]:.4g}] m, phi={self.phi.tolist()})")
        return f"InertialParameters(batch_shape={tuple(self.batch_shape)})"

