"""Newton–Euler equations of one rigid body, linear in its inertial parameters.

The wrench that the F/T sensor exerts on the body behind it, about the measurement frame
(MF) origin, in MF axes (DESIGN.md; MuJoCo's force/torque sensor convention):

.. math::

    f &= m (a - g) + \\alpha \\times (m c) + \\omega \\times (\\omega \\times (m c)) \\\\
    \\tau &= J \\alpha + \\omega \\times (J \\omega) + (m c) \\times (a - g)

with the MF's angular velocity :math:`\\omega`, angular acceleration :math:`\\alpha`, the
classical linear acceleration :math:`a` of its origin and gravity :math:`g`, all in MF axes,
and phi ordered as in :mod:`torch_payload.rigid_body.inertial`. Both rows are linear in phi:
``wrench = regressor(w, al, a, g) @ phi``. Wrenches are ``[force, torque]`` everywhere.
At rest, ``f = -m g``: it points up.
"""

from __future__ import annotations

import torch

from torch_payload._validation import broadcast_shapes, check_shape
from torch_payload.rigid_body.inertial import inertia_matrix
from torch_payload.rigid_body.rotations import skew

__all__ = ["inertia_operator", "predict_wrench", "regressor"]


def inertia_operator(v: torch.Tensor) -> torch.Tensor:
    """The 3x6 matrix ``L(v)`` with ``J @ v == L(v) @ [Jxx, Jxy, Jxz, Jyy, Jyz, Jzz]``.

    Args:
        v: (*batch, 3).

    Returns:
        (*batch, 3, 6).
    """
    check_shape("v", v, (3,))
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        (
            torch.stack((x, y, z, o, o, o), -1),
            torch.stack((o, x, o, y, z, o), -1),
            torch.stack((o, o, x, o, y, z), -1),
        ),
        -2,
    )


def _broadcast(
    w: torch.Tensor, al: torch.Tensor, a: torch.Tensor, g: torch.Tensor
) -> tuple[torch.Tensor, ...]:
    for name, x in (("w", w), ("al", al), ("a", a), ("g", g)):
        check_shape(name, x, (3,))
    try:
        return tuple(torch.broadcast_tensors(w, al, a, g))
    except RuntimeError as err:
        raise ValueError(
            "w, al, a, g: expected broadcastable (*batch, 3) shapes, got "
            f"{tuple(w.shape)}, {tuple(al.shape)}, {tuple(a.shape)}, {tuple(g.shape)}"
        ) from err


def regressor(w: torch.Tensor, al: torch.Tensor, a: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """The Newton–Euler regressor ``Y`` with ``[f; tau] = Y @ phi``.

    .. math::

        Y = \\begin{bmatrix} a - g & [\\alpha]_\\times + [\\omega]_\\times^2 & 0 \\\\
                             0 & -[a - g]_\\times & L(\\alpha) + [\\omega]_\\times L(\\omega)
            \\end{bmatrix}

    Args:
        w: (*batch, 3) [rad/s], MF angular velocity in MF axes.
        al: (*batch, 3) [rad/s^2], MF angular acceleration in MF axes.
        a: (*batch, 3) [m/s^2], linear acceleration of the MF origin in MF axes.
        g: (*batch, 3) [m/s^2], gravity in MF axes. Batch shapes broadcast.

    Returns:
        (*batch, 6, 10), rows ``[force (N); torque (N m)]``, columns in phi order.
    """
    w, al, a, g = _broadcast(w, al, a, g)
    ag = a - g
    Sw = skew(w)
    zeros6 = Sw.new_zeros(*Sw.shape[:-1], 6)
    top = torch.cat((ag[..., :, None], skew(al) + Sw @ Sw, zeros6), -1)
    bottom = torch.cat(
        (torch.zeros_like(ag[..., :, None]), -skew(ag),
         inertia_operator(al) + Sw @ inertia_operator(w)),
        -1,
    )
    return torch.cat((top, bottom), -2)


def predict_wrench(
    phi: torch.Tensor, w: torch.Tensor, al: torch.Tensor, a: torch.Tensor, g: torch.Tensor
) -> torch.Tensor:
    """The wrench on the body from the Newton–Euler equations, evaluated directly.

    This does not go through :func:`regressor`; the two are tested against each other and
    against MuJoCo.

    Args:
        phi: (*batch, 10) about the MF origin, MF axes.
        w, al, a, g: (*batch, 3), as in :func:`regressor`.

    Returns:
        (*batch, 6) ``[f (N), tau (N m)]`` in MF axes, torque about the MF origin.
    """
    check_shape("phi", phi, (10,))
    w, al, a, g = _broadcast(w, al, a, g)
    batch = broadcast_shapes(phi.shape[:-1], w.shape[:-1])
    phi = phi.expand(*batch, 10)
    w, al, ag = (x.expand(*batch, 3) for x in (w, al, a - g))
    m, h, J = phi[..., :1], phi[..., 1:4], inertia_matrix(phi[..., 4:10])
    cross = torch.linalg.cross
    f = m * ag + cross(al, h, dim=-1) + cross(w, cross(w, h, dim=-1), dim=-1)
    Jw = (J @ w[..., None])[..., 0]
    tau = (J @ al[..., None])[..., 0] + cross(w, Jw, dim=-1) + cross(h, ag, dim=-1)
    return torch.cat((f, tau), -1)
