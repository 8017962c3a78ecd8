r"""The robot's own joint-torque model from its URDF, in pure torch (no MuJoCo).

For the sensorless (effort-only) route of payload identification (DESIGN.md): the motor
torques of a robot holding a payload behind its F/T measurement frame (MF) are

.. math::

    \tau_{motor} = \tau_{robot}(q, \dot q, \ddot q) + J_{mf}(q)^T F
                 = \tau_{robot}(q, \dot q, \ddot q) + J_{mf}(q)^T Y_{mf}\, \phi_{payload}

with :math:`F = Y_{mf} \phi_{payload}` the wrench the robot exerts on the payload, about
the MF origin in MF axes (:func:`~torch_payload.rigid_body.newton_euler.regressor`), and

.. math::

    \tau_{robot} = \underbrace{\sum_l J_l(q)^T\, Y(\omega_l, \alpha_l, a_l, g_l)\, \phi_l}
                   _{\text{rigid bodies of the URDF}}
                 + I_{rotor} \ddot q + f_v \dot q + f_c\, \mathrm{sign}(\dot q)

summed over the moving links :math:`l` (each with the fixed links rigidly attached to it
lumped in, phi about the link frame origin, in link axes); :math:`J_l` is link
:math:`l`'s geometric Jacobian in its own axes, padded with zero columns for the joints
after it. This is the principle of virtual work: :math:`Y_l \phi_l` is the wrench needed to
move link :math:`l` as it moves, and :math:`J_l^T` maps it to the joint torques that
provide it. Kinematics come from :class:`~torch_payload.kinematics.SensorKinematics`, one
per moving link, so that there is one kinematics in the package.

Conventions: joint vectors ``(*batch, n)`` in the order of :attr:`RobotDynamics.joint_names`
(the revolute joints from ``base_frame`` to ``sensor_frame``), torques in N m, wrenches and
Jacobian rows ``[force/linear; torque/angular]``. Everything is read from the URDF in
float64: each link's ``<inertial>`` (origin xyz/rpy, mass, inertia about the centre of mass
in the inertial frame's axes) and per joint ``<dynamics damping friction>`` (viscous
N m s/rad, Coulomb N m) and the custom ``<rotor_inertia value>`` (reflected rotor inertia,
kg m^2; see ``urdf/README.md``).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import torch
from numpy.typing import ArrayLike

from torch_payload.description.urdf import (
    REVOLUTE_TYPES,
    UrdfInertial,
    UrdfModel,
    origin_matrix,
    read_urdf,
)
from torch_payload.kinematics._checks import check_dtype, joint_like, joint_tensor
from torch_payload.kinematics.sensor_kinematics import SensorKinematics
from torch_payload.rigid_body.inertial import PHI_NAMES, InertialParameters
from torch_payload.rigid_body.newton_euler import regressor

__all__ = ["RobotDynamics"]


def check_coulomb_velocity(coulomb_velocity: float) -> float:
    """``coulomb_velocity`` as a float, refused below 0 (NaN included)."""
    if not coulomb_velocity >= 0:
        raise ValueError(f"coulomb_velocity: expected >= 0 rad/s, got {coulomb_velocity}")
    return float(coulomb_velocity)


def coulomb_term(qd: torch.Tensor, coulomb_velocity: float | torch.Tensor) -> torch.Tensor:
    r"""The Coulomb friction's shape: :math:`\mathrm{sign}(\dot q)` for ``coulomb_velocity``
    0, else :math:`\tanh(\dot q / v_c)` (a soft friction, as MuJoCo's ``frictionloss``, goes
    through zero smoothly). ``coulomb_velocity`` a tensor ``(n,)``: one v_c per joint (the
    last axis of ``qd``), each 0 or not on its own (no check: a calibrated model's)."""
    if isinstance(coulomb_velocity, torch.Tensor):
        smooth = coulomb_velocity > 0
        safe = torch.where(smooth, coulomb_velocity, torch.ones_like(coulomb_velocity))
        return torch.where(smooth, torch.tanh(qd / safe), torch.sign(qd))
    vc = check_coulomb_velocity(coulomb_velocity)
    return torch.sign(qd) if vc == 0.0 else torch.tanh(qd / vc)


@dataclass(frozen=True)
class _Link:
    """A moving link: the child of movable joint ``joint`` (index into the joint order)."""

    name: str
    joint: int
    kin: SensorKinematics  # base -> this link; its joints are the first joint + 1


@dataclass(frozen=True)
class _Params:
    """The model's numbers in one dtype on one device."""

    phi_links: torch.Tensor  # (L, 10) lumped, about each moving link's frame
    rotor_inertia: torch.Tensor  # (n,)
    damping: torch.Tensor  # (n,)
    friction: torch.Tensor  # (n,)


class RobotDynamics:
    r"""Joint torques of a serial robot of revolute joints, and its payload regressor.

    Args:
        urdf: path to a URDF file, or the URDF XML itself (``str`` starting with ``<``,
            or ``bytes``).
        base_frame: link fixed to the (inertial) world; gravity and the base-relative
            kinematics refer to it (default ``"base"``).
        sensor_frame: link of the F/T measurement frame (MF) (default ``"ft_frame"``).
        dtype: default dtype, float64 (float32 allowed): that of non-tensor inputs.
        device: default device (CPU when ``None``), likewise.

    The joints are the revolute (or continuous) joints between ``base_frame`` and
    ``sensor_frame``, in chain order (:attr:`joint_names`). Every link below ``base_frame``
    contributes its ``<inertial>``: a link rigidly attached (fixed joints only) to the child
    of joint ``i`` is lumped into that child with
    :meth:`~torch_payload.rigid_body.InertialParameters.transform`; a link rigidly attached
    to ``base_frame`` does not move and contributes nothing (nor does anything above
    ``base_frame``). Links behind the sensor frame (sensor flange, gripper) are part of the
    robot: they are in :meth:`rigid_body_torques`, and :meth:`phi_behind_sensor` gives
    them lumped about the MF.

    Every method computes in the dtype and on the device of its ``q`` (tensors; the model's
    numbers are cast, once per dtype/device, from float64).

    ``jdot``: how the kinematics of every link take Jdot qd (:class:`~torch_payload.
    kinematics.SensorKinematics`): ``"analytic"`` (default; tested equal to forward-mode AD,
    ~10x faster for one sample) or ``"jvp"``.

    Raises:
        ValueError: unknown frames, a sensor frame not below the base frame, a movable
            joint between them that is not revolute (from
            :class:`~torch_payload.kinematics.SensorKinematics`); a negative or non-finite
            mass, inertia, damping, friction or rotor inertia in the URDF.

    Warns:
        UserWarning: once, naming them, when movable joints off the chain (a gripper's
            fingers, mimic joints) are taken as fixed at zero: this model has only the
            chain's degrees of freedom.
    """

    def __init__(
        self,
        urdf: str | Path | bytes,
        base_frame: str = "base",
        sensor_frame: str = "ft_frame",
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        jdot: str = "analytic",
    ) -> None:
        check_dtype("dtype", dtype)
        model = read_urdf(urdf)
        # frame names, the chain and its joint types are checked here, with their messages
        self._kin_mf = SensorKinematics(
            model, base_frame, sensor_frame, dtype=dtype, device=device, jdot=jdot
        )
        joint_names = self._kin_mf.joint_names
        by_name = {j.name: j for j in model.joints}
        path = [by_name[n] for n in joint_names]
        inertials = {name: None if u is None else _inertial_parameters(u)
                     for name, u in model.inertials.items()}

        # every link below the base joins the moving link it is rigidly attached to
        index_of_child = {j.child: i for i, j in enumerate(path)}
        parts: list[list[InertialParameters]] = [[] for _ in path]
        at_zero: set[str] = set()
        for name in model.descendants(base_frame):
            owner = _rigid_owner(model, name, base_frame, set(joint_names), at_zero)
            body = inertials[name]
            if owner is not None and body is not None:
                T = owner[1]
                parts[index_of_child[owner[0]]].append(body.transform(T[:3, :3], T[:3, 3]))
        if at_zero:
            warnings.warn(_at_zero_note(model, at_zero, base_frame, sensor_frame), stacklevel=2)
        self._phi_links64 = torch.stack([
            InertialParameters.sum(p).phi if p else torch.zeros(10, dtype=torch.float64)
            for p in parts
        ])  # (n, 10), about each moving link's frame

        behind = []
        for name in (sensor_frame, *model.descendants(sensor_frame)):
            body = inertials[name]
            if body is not None:
                T = _fixed_transform(model, sensor_frame, name)
                behind.append(body.transform(T[:3, :3], T[:3, 3]))
        self._phi_behind64 = (
            InertialParameters.sum(behind).phi if behind else torch.zeros(10, dtype=torch.float64)
        )

        self._rotor64 = torch.tensor([by_name[n].rotor_inertia for n in joint_names],
                                     dtype=torch.float64)
        self._damping64 = torch.tensor([by_name[n].damping for n in joint_names],
                                       dtype=torch.float64)
        self._friction64 = torch.tensor([by_name[n].friction for n in joint_names],
                                        dtype=torch.float64)

        # Links without mass (tool0-like frames with nothing attached) need no kinematics.
        self._links = tuple(
            _Link(
                j.child,
                i,
                SensorKinematics(model, base_frame, j.child, dtype=dtype, device=device,
                                 jdot=jdot),
            )
            for i, j in enumerate(path)
            if bool((self._phi_links64[i] != 0).any())
        )
        for link in self._links:
            if link.kin.joint_names != joint_names[: link.joint + 1]:  # serial chain
                raise RuntimeError(
                    f"kinematics of link {link.name!r} has joints {link.kin.joint_names}, "
                    f"expected {joint_names[: link.joint + 1]}; please report this URDF"
                )
        self._link_names = tuple(j.child for j in path)
        self._params: dict[tuple[torch.dtype, torch.device], _Params] = {}
        self._dtype = dtype
        self._device = torch.device("cpu") if device is None else torch.device(device)

    # ----------------------------------------------------------------------- properties
    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints, base to sensor (the order of ``q``)."""
        return self._kin_mf.joint_names

    @property
    def n_joints(self) -> int:
        """Number of movable joints ``n``."""
        return self._kin_mf.n_joints

    @property
    def link_names(self) -> tuple[str, ...]:
        """The moving links, the child of each joint (the order of :attr:`link_inertials`)."""
        return self._link_names

    @property
    def base_frame(self) -> str:
        """Link fixed to the world."""
        return self._kin_mf.base_frame

    @property
    def sensor_frame(self) -> str:
        """Link of the measurement frame (MF)."""
        return self._kin_mf.sensor_frame

    @property
    def dtype(self) -> torch.dtype:
        """Default dtype (non-tensor inputs)."""
        return self._dtype

    @property
    def device(self) -> torch.device:
        """Default device (non-tensor inputs)."""
        return self._device

    @property
    def sensor_kinematics(self) -> SensorKinematics:
        """The kinematics base -> MF that :meth:`payload_regressor` uses."""
        return self._kin_mf

    @property
    def link_inertials(self) -> InertialParameters:
        """``(n,)`` bodies, float64: moving link ``i`` with its fixed links lumped in, about
        its own frame origin, in its axes (the ``phi_l`` of the module docstring)."""
        return InertialParameters(self._phi_links64.clone())

    @property
    def rotor_inertia(self) -> torch.Tensor:
        """``(n,)`` [kg m^2] reflected rotor inertia per joint (MuJoCo's ``armature``), float64."""
        return self._rotor64.clone()

    @property
    def damping(self) -> torch.Tensor:
        """``(n,)`` [N m s/rad] viscous friction per joint (MuJoCo's ``damping``), float64."""
        return self._damping64.clone()

    @property
    def friction(self) -> torch.Tensor:
        """``(n,)`` [N m] Coulomb friction per joint (MuJoCo's ``frictionloss``), float64."""
        return self._friction64.clone()

    @property
    def friction_parameters(self) -> torch.Tensor:
        """``(2 n,)`` the URDF's friction in the column order of :meth:`friction_regressor`:
        ``[fv_1, fc_1, fv_2, fc_2, ...]`` [N m s/rad, N m], float64."""
        return torch.stack((self._damping64, self._friction64), -1).reshape(-1)

    @property
    def friction_names(self) -> tuple[str, ...]:
        """Names of the :meth:`friction_regressor` columns: ``viscous_<joint>``,
        ``coulomb_<joint>`` per joint."""
        return tuple(f"{kind}_{n}" for n in self.joint_names for kind in ("viscous", "coulomb"))

    def to(
        self,
        device: torch.device | str | torch.dtype | None = None,
        dtype: torch.dtype | None = None,
    ) -> RobotDynamics:
        """Set the default device and/or dtype, in place; returns ``self``.

        ``to(torch.float32)`` and ``to("cuda")`` work as for tensors. The model stays
        float64 underneath.
        """
        if isinstance(device, torch.dtype):
            device, dtype = None, device
        if dtype is not None:
            check_dtype("dtype", dtype)
            self._dtype = dtype
        if device is not None:
            self._device = torch.device(device)
        for kin in (self._kin_mf, *(link.kin for link in self._links)):
            kin.to(self._device, self._dtype)
        return self

    def __repr__(self) -> str:
        return (
            f"RobotDynamics(base_frame={self.base_frame!r}, sensor_frame={self.sensor_frame!r}, "
            f"joints={list(self.joint_names)}, dtype={self._dtype}, device={self._device})"
        )

    # -------------------------------------------------------------------- computations
    def phi_behind_sensor(self) -> InertialParameters:
        """The lumped body rigidly behind the sensor frame (the gripper), float64.

        Every link in the subtree of ``sensor_frame``, the sensor frame's own link included
        (what the sensor carries), about the MF origin, in MF axes; from the URDF alone.
        It is the ``phi_gripper`` that the F/T route identifies.
        """
        return InertialParameters(self._phi_behind64.clone())

    def rigid_body_torques(
        self,
        q: torch.Tensor | ArrayLike,
        qd: torch.Tensor | ArrayLike,
        qdd: torch.Tensor | ArrayLike,
        *,
        gravity_base: torch.Tensor | ArrayLike | None = None,
    ) -> torch.Tensor:
        r"""Joint torques of the links' rigid-body dynamics (inverse dynamics).

        .. math:: \tau = \sum_l \begin{bmatrix} J_l(q)^T & 0 \end{bmatrix}
                         Y(\omega_l, \alpha_l, a_l, g_l)\, \phi_l

        over the moving links (everything in the URDF below ``base_frame``, sensor and
        gripper included); no rotor inertia, no friction.

        Args:
            q: ``(*batch, n)`` [rad] joint positions.
            qd: ``(*batch, n)`` [rad/s] joint velocities.
            qdd: ``(*batch, n)`` [rad/s^2] joint accelerations.
            gravity_base: ``(3,)`` or ``(*batch, 3)`` [m/s^2] gravity in base axes; default
                ``(0, 0, -GRAVITY)``.

        Returns:
            ``(*batch, n)`` [N m], in ``q``'s dtype, on its device.
        """
        qt, qdt, qddt = self._states(q, qd, qdd)
        p = self._p(qt)
        tau = qt.new_zeros(qt.shape)
        for link, block in self._link_blocks(qt, qdt, qddt, gravity_base):
            # not in place, so that autograd through the sum works
            tau = tau + block @ p.phi_links[link.joint]
        return tau

    def _link_blocks(self, qt: torch.Tensor, qdt: torch.Tensor, qddt: torch.Tensor,
                     gravity_base: torch.Tensor | ArrayLike | None
                     ) -> Iterator[tuple[_Link, torch.Tensor]]:
        """Per moving link, :math:`J_l^T Y_l` ``(*batch, n, 10)``: its kinematics up to its
        joint ``k`` (``J_l`` in link axes, ``(*batch, 6, k)``), zero rows below ``k``."""
        n = self.n_joints
        for link in self._links:
            k = link.joint + 1
            s = link.kin(qt[..., :k], qdt[..., :k], qddt[..., :k], gravity_base=gravity_base)
            J = link.kin.jacobian(qt[..., :k])
            Yl = J.mT @ regressor(s.w, s.al, s.a, s.g)  # (*batch, k, 10)
            yield link, torch.nn.functional.pad(Yl, (0, 0, 0, n - k))

    def link_regressor(
        self,
        q: torch.Tensor | ArrayLike,
        qd: torch.Tensor | ArrayLike,
        qdd: torch.Tensor | ArrayLike,
        *,
        gravity_base: torch.Tensor | ArrayLike | None = None,
    ) -> torch.Tensor:
        r"""The links' rigid-body torques as a linear map of their inertial parameters.

        ``rigid_body_torques == link_regressor @ concat(phi_l)`` over the moving links with
        mass (order of :attr:`link_regressor_names`, each phi about its link frame):

        .. math:: \tau = \big[\, J_1^T Y_1 \;\cdots\; J_L^T Y_L \,\big]
                  \begin{bmatrix}\phi_1 \\ \vdots \\ \phi_L\end{bmatrix}

        Used to calibrate a real unit's link parameters (their identifiable combinations)
        from recordings, where the URDF's values are only nominal.

        Returns:
            ``(*batch, n, 10 L)``.
        """
        qt, qdt, qddt = self._states(q, qd, qdd)
        return torch.cat([b for _, b in self._link_blocks(qt, qdt, qddt, gravity_base)], -1)

    @property
    def link_regressor_names(self) -> tuple[str, ...]:
        """Column names of :meth:`link_regressor`: ``link.<phi name>``."""
        return tuple(f"{link.name}.{p}" for link in self._links for p in PHI_NAMES)

    def joint_torques(
        self,
        q: torch.Tensor | ArrayLike,
        qd: torch.Tensor | ArrayLike,
        qdd: torch.Tensor | ArrayLike,
        *,
        friction: bool = True,
        gravity_base: torch.Tensor | ArrayLike | None = None,
    ) -> torch.Tensor:
        r"""Motor torques of the robot alone (the URDF, sensor and gripper included).

        .. math:: \tau = \tau_{rb}(q, \dot q, \ddot q) + I_{rotor} \ddot q + f_v \dot q
                         \;[+\, f_c\, \mathrm{sign}(\dot q)]

        :math:`\tau_{rb}` is :meth:`rigid_body_torques`, :math:`I_{rotor}` the
        ``rotor_inertia`` (MuJoCo's armature), :math:`f_v` the ``damping``, :math:`f_c` the
        Coulomb ``friction`` (when ``friction=True``; ``sign(0) = 0``).

        The Coulomb term is the nominal model of MuJoCo's ``frictionloss``: MuJoCo solves it
        as a soft constraint (its force is bounded by ``frictionloss`` but smoothed by the
        solver's impedance, and it holds a joint at rest), so simulated efforts match this
        term only where the joint moves clearly; compare with MuJoCo's frictionloss
        disabled (``mjDSBL_FRICTIONLOSS``) and ``friction=False`` for an exact check.

        Args:
            q, qd, qdd: ``(*batch, n)`` [rad, rad/s, rad/s^2].
            friction: add the Coulomb friction.
            gravity_base: as in :meth:`rigid_body_torques`.

        Returns:
            ``(*batch, n)`` [N m].
        """
        qt, qdt, qddt = self._states(q, qd, qdd)
        p = self._p(qt)
        tau = self.rigid_body_torques(qt, qdt, qddt, gravity_base=gravity_base)
        tau = tau + p.rotor_inertia * qddt + p.damping * qdt
        if friction:
            tau = tau + p.friction * torch.sign(qdt)
        return tau

    def payload_regressor(
        self,
        q: torch.Tensor | ArrayLike,
        qd: torch.Tensor | ArrayLike,
        qdd: torch.Tensor | ArrayLike,
        *,
        gravity_base: torch.Tensor | ArrayLike | None = None,
    ) -> torch.Tensor:
        r"""Joint torques caused by a body held behind the sensor frame, linear in its phi.

        .. math:: \tau_{payload} = J_{mf}(q)^T\, Y(\omega, \alpha, a, g)\, \phi_{payload}

        with the MF's state and Jacobian in MF axes and ``phi_payload`` about the MF origin
        in MF axes. For a robot that follows this model,
        ``effort - joint_torques(q, qd, qdd) == payload_regressor(q, qd, qdd) @ phi_payload``.

        Args:
            q, qd, qdd: ``(*batch, n)`` [rad, rad/s, rad/s^2].
            gravity_base: as in :meth:`rigid_body_torques`.

        Returns:
            ``(*batch, n, 10)`` [N m per kg, kg m, kg m^2], columns in phi order.
        """
        qt, qdt, qddt = self._states(q, qd, qdd)
        s = self._kin_mf(qt, qdt, qddt, gravity_base=gravity_base)
        J = self._kin_mf.jacobian(qt)
        return J.mT @ regressor(s.w, s.al, s.a, s.g)

    def friction_regressor(self, qd: torch.Tensor | ArrayLike, *,
                           coulomb_velocity: float = 0.0) -> torch.Tensor:
        r"""Joint friction, linear in per-joint viscous and Coulomb coefficients.

        .. math:: \tau_j = f_{v,j}\, \dot q_j + f_{c,j}\, \mathrm{sign}(\dot q_j)

        or, with ``coulomb_velocity`` :math:`v_c > 0`, the smoothed Coulomb term
        :math:`f_{c,j} \tanh(\dot q_j / v_c)` (a soft friction model such as MuJoCo's
        ``frictionloss`` goes through zero smoothly).

        Columns ``2 j`` (viscous) and ``2 j + 1`` (Coulomb) belong to joint ``j`` and are
        non-zero only in row ``j`` (:attr:`friction_names`);
        ``friction_regressor(qd) @ friction_parameters`` is the URDF's friction.

        Args:
            qd: ``(*batch, n)`` [rad/s] joint velocities.
            coulomb_velocity: v_c [rad/s] of the smoothed Coulomb term; 0 (default) is sign.

        Returns:
            ``(*batch, n, 2 n)`` [rad/s, 1].
        """
        qdt = self._joint_tensor("qd", qd)
        n = self.n_joints
        cols = torch.stack((qdt, coulomb_term(qdt, coulomb_velocity)), -1)  # (*batch, n, 2)
        eye = torch.eye(n, dtype=qdt.dtype, device=qdt.device)
        return (eye[:, :, None] * cols[..., None, :]).reshape(*qdt.shape[:-1], n, 2 * n)

    # ------------------------------------------------------------------------ internals
    def _p(self, like: torch.Tensor) -> _Params:
        key = (like.dtype, like.device)
        if key not in self._params:

            def cast(x: torch.Tensor) -> torch.Tensor:
                return x.to(dtype=like.dtype, device=like.device)

            self._params[key] = _Params(
                phi_links=cast(self._phi_links64),
                rotor_inertia=cast(self._rotor64),
                damping=cast(self._damping64),
                friction=cast(self._friction64),
            )
        return self._params[key]

    def _joint_tensor(self, name: str, x: object) -> torch.Tensor:
        """``x`` as a float32/float64 ``(*batch, n)`` tensor, finite."""
        return joint_tensor(name, x, self.n_joints, self._dtype, self._device)

    def _states(
        self, q: object, qd: object, qdd: object
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        qt = self._joint_tensor("q", q)
        return qt, joint_like("qd", qd, qt), joint_like("qdd", qdd, qt)


# ============================================================================ helpers
def _rigid_owner(
    model: UrdfModel, link: str, base_frame: str, movable: set[str], at_zero: set[str]
) -> tuple[str, torch.Tensor] | None:
    """The moving link that ``link`` is rigidly attached to and ``T_owner_link`` (4, 4).

    Walks up through fixed joints; ``None`` when it reaches ``base_frame`` (the link does
    not move). A movable joint that is not one of ``movable`` is off the chain (a gripper's
    finger, a mimic joint: ``movable`` is every movable joint from the base to the sensor,
    and :class:`SensorKinematics` has refused any other kind there): it is taken at its
    zero position, where the child frame is the joint's ``<origin>``, and added to
    ``at_zero`` for the note.
    """
    T = torch.eye(4, dtype=torch.float64)
    cur = link
    while cur != base_frame:
        j = model.joint_to_child(cur)
        if j is None:  # pragma: no cover - link is a descendant of base_frame
            raise RuntimeError(f"link {cur!r} has no parent joint")
        if j.name in movable and j.type in REVOLUTE_TYPES:
            return cur, T
        if j.movable:
            at_zero.add(j.name)
        T = origin_matrix(j.xyz, j.rpy) @ T
        cur = j.parent
    return None


def _at_zero_note(model: UrdfModel, at_zero: set[str], base_frame: str, sensor_frame: str
                  ) -> str:
    """The one note on the movable joints off the chain that :func:`_rigid_owner` fixed."""
    names = ", ".join(repr(j.name) for j in model.joints if j.name in at_zero)
    return (f"{model.where}: movable joint(s) {names} are off the chain from {base_frame!r} to "
            f"{sensor_frame!r} (a gripper's fingers, mimic joints): taken as fixed at zero, "
            "where their links sit at the joints' <origin>; the dynamics has the chain's "
            "degrees of freedom only. If the gripper holds another opening, make those "
            "joints fixed in the URDF at it")


def _fixed_transform(model: UrdfModel, top: str, link: str) -> torch.Tensor:
    """``T_top_link`` (4, 4) float64 from ``link`` up to ``top``: through fixed joints, and
    through movable joints off the chain at their zero position (as :func:`_rigid_owner`:
    ``link`` is behind the sensor frame ``top``, where no joint is on the chain)."""
    T = torch.eye(4, dtype=torch.float64)
    cur = link
    while cur != top:
        j = model.joint_to_child(cur)
        if j is None:  # pragma: no cover - link is a descendant of top
            raise ValueError(f"{model.where}: link {link!r} is not below {top!r}")
        T = origin_matrix(j.xyz, j.rpy) @ T
        cur = j.parent
    return T


def _inertial_parameters(u: UrdfInertial) -> InertialParameters:
    """A URDF ``<inertial>`` as phi about the link frame origin, link axes (float64).

    URDF gives the inertia about the centre of mass in the axes of the inertial frame
    ``<origin xyz rpy>`` (``T_link_inertial``); the inertial frame's origin is the centre
    of mass.
    """
    T = origin_matrix(u.xyz, u.rpy)
    xx, xy, xz, yy, yz, zz = u.inertia
    Jc = torch.tensor([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=torch.float64)
    body = InertialParameters.from_mass_com_inertia(
        torch.tensor(u.mass, dtype=torch.float64), torch.zeros(3, dtype=torch.float64), Jc
    )
    return body.transform(T[:3, :3], T[:3, 3])
