r"""Pose, velocity and acceleration of the F/T measurement frame (MF) from joint states.

Frames and conventions, used throughout:

- ``base``: the chain's root (``base_frame``); MuJoCo's world frame when the base is the
  URDF root. ``mf``: the measurement frame (``sensor_frame``).
- ``R_base_mf``, ``p_base_mf``: pose of the MF in the base, ``p_base = R_base_mf @ p_mf +
  p_base_mf``.
- 6-vectors and 6-row Jacobians are ``[linear; angular]`` (MuJoCo's are rotation first;
  converting is the caller's job at the MuJoCo boundary).
- Velocities and accelerations are those of the MF origin relative to the (inertial) base,
  differentiated in the base and then *expressed* in MF axes.

The chain comes from pytorch-kinematics; its joint origins and axes are replaced by float64
values read straight from the URDF (pytorch-kinematics parses them in float32: ~1e-7 of
error against MuJoCo, ~1e-15 after the re-read). The Jacobian is computed here from
pytorch-kinematics' forward kinematics of the joint frames, run with
``analytical_grad=False``, rather than with its ``jacobian``: that one runs its forward
kinematics through a custom analytical backward whenever ``q`` requires grad, and the
double backward of that is silently wrong (a Hessian of the position came out 0.65 off in
a check here). Here every derivative, forward mode (:math:`\dot J \dot q` by
``torch.func.jvp``) or reverse, goes through plain autograd.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytorch_kinematics as pk
import torch
from numpy.typing import ArrayLike

from torch_payload._validation import as_tensor, broadcast_shapes
from torch_payload.constants import GRAVITY
from torch_payload.description.urdf import (
    KNOWN_TYPES,
    REVOLUTE_TYPES,
    UrdfModel,
    origin_matrix,
    read_urdf,
)
from torch_payload.kinematics._checks import check_dtype, joint_like, joint_tensor

__all__ = ["SensorKinematics", "SensorState"]



@dataclass(frozen=True)
class SensorState:
    r"""Kinematic state of the measurement frame (MF), one per batch element.

    Attributes:
        R_base_mf: ``(*batch, 3, 3)`` orientation of the MF in the base,
            ``p_base = R_base_mf @ p_mf + p_base_mf``.
        p_base_mf: ``(*batch, 3)`` [m] position of the MF origin in base axes.
        v: ``(*batch, 3)`` [m/s] linear velocity of the MF origin, MF axes.
        w: ``(*batch, 3)`` [rad/s] angular velocity of the MF, MF axes.
        al: ``(*batch, 3)`` [rad/s^2] angular acceleration of the MF, MF axes.
        a: ``(*batch, 3)`` [m/s^2] classical linear acceleration of the MF origin (second
            time derivative of ``p_base_mf``, then rotated into MF axes); gravity is *not*
            in it.
        g: ``(*batch, 3)`` [m/s^2] gravity in MF axes. What an accelerometer at the MF
            origin reads is ``a - g``.
    """

    R_base_mf: torch.Tensor
    p_base_mf: torch.Tensor
    v: torch.Tensor
    w: torch.Tensor
    al: torch.Tensor
    a: torch.Tensor
    g: torch.Tensor


@dataclass(frozen=True)
class _Backend:
    """The chain and its index tensors in one dtype on one device."""

    chain: Any  # pk.SerialChain (pytorch-kinematics is untyped)
    axes: torch.Tensor  # (n, 3) joint axes, each in its joint's (child) frame, unit
    joint_frames: torch.Tensor  # (n,) long: pk frame index of each joint's child frame
    mf_frame: int  # pk frame index of the MF


class SensorKinematics:
    r"""Sensor-frame kinematics of a serial chain of revolute joints from a URDF.

    Args:
        urdf: path to a URDF file, or the URDF XML itself (``str`` starting with ``<``,
            or ``bytes``).
        base_frame: link the results are relative to (default ``"base"``).
        sensor_frame: link of the F/T measurement frame (default ``"ft_frame"``).
        dtype: default dtype, float64 (float32 allowed): that of non-tensor inputs and of
            the chain built up front.
        device: default device (CPU when ``None``), likewise.

    All joints between ``base_frame`` and ``sensor_frame`` must be ``revolute``,
    ``continuous`` or ``fixed``. Joint vectors are ordered as :attr:`joint_names`.

    Every method computes in the dtype and on the device of its ``q`` (a copy of the chain
    is made, once, for a new dtype/device, from the float64 geometry); ``dtype`` and
    ``device`` are what non-tensor inputs and the default gravity are converted to.

    Raises:
        ValueError: a frame that is not a link of the URDF (the message lists the links),
            a sensor frame not below the base frame, a movable joint on the chain that is
            not revolute, a file that cannot be read or parsed.
    """

    def __init__(
        self,
        urdf: str | Path | bytes | UrdfModel,
        base_frame: str = "base",
        sensor_frame: str = "ft_frame",
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        jdot: str = "jvp",
    ) -> None:
        check_dtype("dtype", dtype)
        if jdot not in ("jvp", "analytic"):
            raise ValueError(f"jdot: expected 'jvp' or 'analytic', got {jdot!r}")
        self._jdot = jdot
        model = urdf if isinstance(urdf, UrdfModel) else read_urdf(urdf)
        for arg, name in (("base_frame", base_frame), ("sensor_frame", sensor_frame)):
            if name not in model.links:
                raise ValueError(
                    f"{arg}: expected the name of a link in the URDF, got {name!r}; "
                    f"available links: {', '.join(model.links)}"
                )
        path = model.path(base_frame, sensor_frame)
        for j in path:
            if j.type not in REVOLUTE_TYPES and j.type != "fixed":
                kind = j.type if j.type in KNOWN_TYPES else f"unknown type {j.type!r}"
                raise ValueError(
                    f"urdf: expected only revolute (or continuous) movable joints between "
                    f"base_frame {base_frame!r} and sensor_frame {sensor_frame!r}, found "
                    f"joint {j.name!r} of type {kind}"
                )
        movable = [j for j in path if j.type in REVOLUTE_TYPES]
        if not movable:
            raise ValueError(
                f"sensor_frame: expected at least one revolute joint between base_frame "
                f"{base_frame!r} and sensor_frame {sensor_frame!r}, found none"
            )

        self._model = model
        self._base_frame = base_frame
        self._sensor_frame = sensor_frame
        self._movable_children = [j.child for j in movable]
        self._axes64 = torch.tensor([j.axis for j in movable], dtype=torch.float64)
        self._backends: dict[tuple[torch.dtype, torch.device], _Backend] = {}

        master = self._backend(torch.float64, torch.device("cpu"))
        names = list(master.chain.get_joint_parameter_names())
        if names != [j.name for j in movable]:  # pk's order is its depth-first order
            raise RuntimeError(
                f"pytorch-kinematics ordered the joints {names}, expected "
                f"{[j.name for j in movable]}; please report this URDF"
            )
        self._joint_names = tuple(names)
        self._dtype = dtype
        self._device = torch.device("cpu") if device is None else torch.device(device)
        self._backend(self._dtype, self._device)

    # ----------------------------------------------------------------------- properties
    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints, base to sensor (the order of ``q``)."""
        return self._joint_names

    @property
    def n_joints(self) -> int:
        """Number of movable joints ``n``."""
        return len(self._joint_names)

    @property
    def base_frame(self) -> str:
        """Link the results are relative to."""
        return self._base_frame

    @property
    def sensor_frame(self) -> str:
        """Link of the measurement frame (MF)."""
        return self._sensor_frame

    @property
    def dtype(self) -> torch.dtype:
        """Default dtype (non-tensor inputs and default gravity)."""
        return self._dtype

    @property
    def device(self) -> torch.device:
        """Default device (non-tensor inputs and default gravity)."""
        return self._device

    def to(
        self,
        device: torch.device | str | torch.dtype | None = None,
        dtype: torch.dtype | None = None,
    ) -> SensorKinematics:
        """Set the default device and/or dtype, in place; returns ``self``.

        ``to(torch.float32)`` and ``to("cuda")`` work as for tensors. The geometry stays
        float64 underneath, so ``to(float32).to(float64)`` loses nothing.
        """
        if isinstance(device, torch.dtype):
            device, dtype = None, device
        if dtype is not None:
            check_dtype("dtype", dtype)
            self._dtype = dtype
        if device is not None:
            self._device = torch.device(device)
        self._backend(self._dtype, self._device)
        return self

    def __repr__(self) -> str:
        return (
            f"SensorKinematics(base_frame={self._base_frame!r}, "
            f"sensor_frame={self._sensor_frame!r}, joints={list(self._joint_names)}, "
            f"dtype={self._dtype}, device={self._device})"
        )

    # -------------------------------------------------------------------- computations
    def pose(self, q: torch.Tensor | ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
        """Forward kinematics of the MF.

        Args:
            q: ``(*batch, n)`` [rad] joint positions.

        Returns:
            ``R_base_mf`` ``(*batch, 3, 3)`` and ``p_base_mf`` ``(*batch, 3)`` [m], with
            ``p_base = R_base_mf @ p_mf + p_base_mf``. Differentiable by autograd.
        """
        qt = self._joint_tensor("q", q)
        batch = qt.shape[:-1]
        T, _ = self._fk_jacobian(self._backend(qt.dtype, qt.device), qt.reshape(-1, self.n_joints))
        return T[:, :3, :3].reshape(*batch, 3, 3), T[:, :3, 3].reshape(*batch, 3)

    def jacobian_base(self, q: torch.Tensor | ArrayLike) -> torch.Tensor:
        r"""Geometric Jacobian of the MF origin in base axes, ``(*batch, 6, n)``.

        Rows ``[linear; angular]``: ``[v_base; w_base] = J_base @ qd``. For revolute
        joint :math:`i` with unit axis :math:`z_i` through :math:`p_i` (base axes):

        .. math:: J_i = \begin{bmatrix} z_i \times (p_{mf} - p_i) \\ z_i \end{bmatrix}

        Args:
            q: ``(*batch, n)`` [rad] joint positions.
        """
        qt = self._joint_tensor("q", q)
        batch = qt.shape[:-1]
        _, J = self._fk_jacobian(self._backend(qt.dtype, qt.device), qt.reshape(-1, self.n_joints))
        return J.reshape(*batch, 6, self.n_joints)

    def jacobian(self, q: torch.Tensor | ArrayLike) -> torch.Tensor:
        r"""Geometric Jacobian of the MF origin in MF axes, ``(*batch, 6, n)``.

        Rows ``[linear; angular]``, :math:`J_{mf} = \mathrm{diag}(R^T, R^T)\, J_{base}` with
        :math:`R` = ``R_base_mf``. So ``J.mT @ [f; tau]``, with the force ``f`` [N] and the
        torque ``tau`` [N m] about the MF origin both in MF axes, gives the joint torques
        ``(*batch, n)`` [N m] that balance that wrench acting on the MF.

        Args:
            q: ``(*batch, n)`` [rad] joint positions.
        """
        qt = self._joint_tensor("q", q)
        batch = qt.shape[:-1]
        T, J = self._fk_jacobian(self._backend(qt.dtype, qt.device), qt.reshape(-1, self.n_joints))
        Rt = T[:, :3, :3].mT
        J_mf = torch.cat([Rt @ J[:, :3], Rt @ J[:, 3:]], dim=1)
        return J_mf.reshape(*batch, 6, self.n_joints)

    def __call__(
        self,
        q: torch.Tensor | ArrayLike,
        qd: torch.Tensor | ArrayLike,
        qdd: torch.Tensor | ArrayLike,
        *,
        gravity_base: torch.Tensor | ArrayLike | None = None,
    ) -> SensorState:
        r"""Pose, velocities and accelerations of the MF.

        Args:
            q: ``(*batch, n)`` [rad] joint positions.
            qd: ``(*batch, n)`` [rad/s] joint velocities (converted to ``q``'s dtype/device).
            qdd: ``(*batch, n)`` [rad/s^2] joint accelerations (likewise).
            gravity_base: ``(3,)`` or ``(*batch, 3)`` [m/s^2] gravity in base axes; default
                ``(0, 0, -GRAVITY)``.

        Returns:
            :class:`SensorState`, every field ``(*batch, ...)`` in ``q``'s dtype.

        With :math:`J` = :meth:`jacobian_base` ``[J_v; J_w]`` and :math:`R` = ``R_base_mf``:

        .. math::

            \begin{bmatrix} v \\ \omega \end{bmatrix}
                = \mathrm{diag}(R^T, R^T)\, J(q)\, \dot q, \qquad
            \begin{bmatrix} a \\ \alpha \end{bmatrix}
                = \mathrm{diag}(R^T, R^T) \left( J(q)\, \ddot q + \dot J(q, \dot q)\, \dot q
                \right), \qquad
            g_{mf} = R^T g_{base}

        :math:`a = \ddot p_{base,mf}` is the classical acceleration of the MF origin (it
        contains the centripetal and Coriolis terms), and :math:`\alpha = \dot\omega`.
        :math:`\dot J \dot q` is the directional derivative of :math:`q \mapsto J(q)\dot q`
        along :math:`\dot q`, computed by forward-mode AD (``torch.func.jvp``):

        .. math:: \dot J \dot q = \frac{d}{d\varepsilon} J(q + \varepsilon \dot q)\, \dot q
            \Big|_{\varepsilon = 0}
        """
        qt = self._joint_tensor("q", q)
        batch = qt.shape[:-1]
        n = self.n_joints
        qdt = joint_like("qd", qd, qt)
        qddt = joint_like("qdd", qdd, qt)
        if gravity_base is None:
            gb = torch.tensor([0.0, 0.0, -GRAVITY], dtype=qt.dtype, device=qt.device)
        else:
            gb = as_tensor("gravity_base", gravity_base, (3,), dtype=qt.dtype, device=qt.device)
            try:
                ok = broadcast_shapes(gb.shape[:-1], batch) == batch
            except RuntimeError:
                ok = False
            if not ok:
                raise ValueError(
                    f"gravity_base: expected shape (3,) or (*batch, 3) with batch "
                    f"{tuple(batch)} from q, got {tuple(gb.shape)}"
                )
        gb = gb.expand(*batch, 3).reshape(-1, 3)

        backend = self._backend(qt.dtype, qt.device)
        q2, qd2, qdd2 = qt.reshape(-1, n), qdt.reshape(-1, n), qddt.reshape(-1, n)

        def twist(x: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
            T, J = self._fk_jacobian(backend, x)
            return (J @ qd2.unsqueeze(-1)).squeeze(-1), (T, J)

        if self._jdot == "analytic":
            V_base, Jdot_qd, (T, J) = self._analytic_twist(backend, q2, qd2)
        else:
            V_base, Jdot_qd, (T, J) = self._jvp_twist(twist, q2, qd2)
        A_base = (J @ qdd2.unsqueeze(-1)).squeeze(-1) + Jdot_qd

        R = T[:, :3, :3]
        Rt = R.mT

        def to_mf(x: torch.Tensor) -> torch.Tensor:
            return (Rt @ x.unsqueeze(-1)).squeeze(-1).reshape(*batch, 3)

        return SensorState(
            R_base_mf=R.reshape(*batch, 3, 3),
            p_base_mf=T[:, :3, 3].reshape(*batch, 3),
            v=to_mf(V_base[:, :3]),
            w=to_mf(V_base[:, 3:]),
            al=to_mf(A_base[:, 3:]),
            a=to_mf(A_base[:, :3]),
            g=to_mf(gb),
        )

    @staticmethod
    def _jvp_twist(twist: Any, q2: torch.Tensor, qd2: torch.Tensor) -> Any:
        # primal: J qd = [v; w] in base axes; tangent along qd: Jdot qd.
        with warnings.catch_warnings():
            # torch's first forward-AD call loads its jvp decompositions with
            # torch.jit.script, which torch itself now flags as deprecated; not ours to fix.
            warnings.filterwarnings(
                "ignore", message=r"`torch\.jit\.script` is", category=DeprecationWarning
            )
            return torch.func.jvp(twist, (q2,), (qd2,), has_aux=True)

    def _analytic_twist(self, backend: _Backend, q2: torch.Tensor, qd2: torch.Tensor
                        ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        r"""[v; w], Jdot qd (base axes) and (T, J) without forward-mode AD.

        For revolute joints with axes :math:`z_i` through :math:`p_i` (base frame), the
        frame after joint i turns with :math:`\omega_i = \sum_{k \le i} z_k \dot q_k`, so
        :math:`\dot z_i = \omega_i \times z_i`, the joint's point moves with
        :math:`v_i = \sum_{k<i} z_k \dot q_k \times (p_i - p_k)`, and

        .. math:: \dot J_{v,i} = \dot z_i \times (p_{mf} - p_i) + z_i \times (v_{mf} - v_i),
            \qquad \dot J_{\omega,i} = \dot z_i.

        A faster path for batch identification (no tangents through the chain), tested
        against the ``jvp`` path.
        """
        T, z, p_j = self._fk_parts(backend, q2)
        J = self._jacobian_from(T, z, p_j)
        p_mf = T[:, None, :3, 3]
        c = z * qd2[..., None]  # z_k qd_k
        w_cum = torch.cumsum(c, dim=1)
        cp = torch.linalg.cross(c, p_j, dim=-1)
        cp_cum = torch.cumsum(cp, dim=1)
        w_ex, s_ex = w_cum - c, cp_cum - cp  # sums over k < i
        v_j = torch.linalg.cross(w_ex, p_j, dim=-1) - s_ex
        w_mf = w_cum[:, -1]
        v_mf = torch.linalg.cross(w_mf, T[:, :3, 3], dim=-1) - cp_cum[:, -1]
        zdot = torch.linalg.cross(w_cum, z, dim=-1)
        jdv = (torch.linalg.cross(zdot, p_mf - p_j, dim=-1)
               + torch.linalg.cross(z, v_mf[:, None] - v_j, dim=-1))
        jdot_qd = torch.cat(((jdv * qd2[..., None]).sum(1), (zdot * qd2[..., None]).sum(1)), -1)
        return torch.cat((v_mf, w_mf), -1), jdot_qd, (T, J)

    # ------------------------------------------------------------------------ internals
    @staticmethod
    def _fk_jacobian(backend: _Backend, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``T_base_mf`` (B, 4, 4) and ``J_base`` (B, 6, n) from ``q`` (B, n).

        Plain autograd (``analytical_grad=False``): pytorch-kinematics' analytical backward
        has no forward-mode rule and no correct second derivatives.
        """
        T_mf, z, p_j = SensorKinematics._fk_parts(backend, q)
        return T_mf, SensorKinematics._jacobian_from(T_mf, z, p_j)

    @staticmethod
    def _fk_parts(backend: _Backend, q: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``T_base_mf`` (B, 4, 4), joint axes ``z`` (B, n, 3) and points ``p`` (B, n, 3)."""
        T_all = backend.chain.forward_kinematics_tensor(q, analytical_grad=False)  # (F,B,4,4)
        T_mf = T_all[backend.mf_frame]  # (B, 4, 4)
        T_j = T_all[backend.joint_frames]  # (n, B, 4, 4)
        # A revolute joint's frame rotates about its own axis, so the axis is the same in
        # the frame before and after the joint rotation: z_i = R_base_i @ axis_i.
        z = torch.einsum("nbij,nj->bni", T_j[..., :3, :3], backend.axes)  # (B, n, 3)
        p_j = T_j[..., :3, 3].transpose(0, 1)  # (B, n, 3)
        return T_mf, z, p_j

    @staticmethod
    def _jacobian_from(T_mf: torch.Tensor, z: torch.Tensor, p_j: torch.Tensor) -> torch.Tensor:
        J_v = torch.linalg.cross(z, T_mf[:, None, :3, 3] - p_j, dim=-1)
        return torch.cat([J_v, z], dim=-1).transpose(-1, -2)  # (B, 6, n)

    def _backend(self, dtype: torch.dtype, device: torch.device) -> _Backend:
        key = (dtype, device)
        if key not in self._backends:
            chain = _build_chain(self._model, self._base_frame, self._sensor_frame)
            chain = chain.to(dtype=dtype, device=device)
            idx = [int(chain.frame_to_idx[c]) for c in self._movable_children]
            self._backends[key] = _Backend(
                chain=chain,
                axes=self._axes64.to(dtype=dtype, device=device),
                joint_frames=torch.tensor(idx, dtype=torch.long, device=device),
                mf_frame=int(chain.frame_to_idx[self._sensor_frame]),
            )
        return self._backends[key]

    def _joint_tensor(self, name: str, x: object) -> torch.Tensor:
        """``x`` as a float32/float64 ``(*batch, n)`` tensor, finite."""
        return joint_tensor(name, x, self.n_joints, self._dtype, self._device)


def _build_chain(model: UrdfModel, base_frame: str, sensor_frame: str) -> Any:
    """A float64 CPU ``pk.SerialChain`` with the URDF's joint geometry in float64.

    pytorch-kinematics builds every joint offset from float32 (``_convert_transform``) and
    normalises axes in float32. Before the serial chain is cut out of the tree, each joint
    frame's offset and axis are replaced by float64 ones from :func:`origin_matrix`, and
    each link offset (identity for a URDF) is cast to float64 so that the products the
    chain precomputes stay in float64.
    """
    tree = pk.build_chain_from_urdf(model.text)
    joints = {j.child: j for j in model.joints}
    for link in model.links:
        frame = tree.find_frame(link)
        if frame is None:  # a link that pytorch-kinematics left out of its tree
            continue
        if frame.link.offset is not None:
            frame.link.offset = frame.link.offset.to("cpu", dtype=torch.float64)
        j = joints.get(link)
        if j is not None:
            frame.joint.offset = pk.Transform3d(
                matrix=origin_matrix(j.xyz, j.rpy).unsqueeze(0), dtype=torch.float64
            )
            frame.joint.axis = torch.tensor(j.axis, dtype=torch.float64)
        else:
            frame.joint.axis = frame.joint.axis.to(torch.float64)
    return pk.SerialChain(tree, sensor_frame, base_frame, dtype=torch.float64)
