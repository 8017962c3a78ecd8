r"""The robot's rigid-body physics in one pass of the recursive Newton–Euler algorithm.

:class:`~torch_payload.kinematics.RobotDynamics` evaluates the joint torques with one
kinematics per link (each with its own forward kinematics and Jacobian): clear, and the
reference, but ~6 ms for one sample. A controller loop needs well under its cycle (8 ms
on a UR CB3, 2 ms on an e-Series). :class:`ChainDynamics` evaluates the same model in one
pass down the chain in the base frame, with all the chain's constants precomputed from
the URDF (through the public :class:`~torch_payload.kinematics.SensorKinematics` /
:class:`~torch_payload.kinematics.RobotDynamics` API); the tests check it against
``RobotDynamics`` (to 1e-10) and against MuJoCo's inverse dynamics (``mj_inverse``).

With :math:`z_i` the axis of joint :math:`i` and :math:`p_i` its frame's origin (base
axes), frame :math:`i` moves with

.. math::

    \omega_i = \sum_{k \le i} z_k \dot q_k, \qquad
    \alpha_i = \sum_{k \le i} \big(z_k \ddot q_k + \omega_{k-1} \times z_k \dot q_k\big),

    a_i - g = -g + \sum_{k \le i} \big(\alpha_{k-1} \times d_k
              + \omega_{k-1} \times (\omega_{k-1} \times d_k)\big),
    \quad d_k = p_k - p_{k-1},

each link's wrench :math:`W_l = (f_l, n_l) = Y(\omega_l, \alpha_l, a_l - g)\, \phi_l` (in
its own axes, then rotated to the base) and

.. math:: \tau_i = z_i \cdot \sum_{l \ge i} \big(n_l + (p_l - p_i) \times f_l\big).

A body held behind the sensor adds :math:`J_{mf}^T Y_{mf}\, \phi`, with the measurement
frame's (MF) motion and geometric Jacobian from the same pass (:meth:`ChainDynamics.
payload_regressor`). Everything is float64 (DESIGN.md: physics in float64).

The chain's numbers are buffers, so a subclass's ``state_dict`` carries them (the GP
prior, :class:`~torch_payload.models.RigidBodyPrior`, is one).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

from torch_payload.constants import GRAVITY
from torch_payload.kinematics._checks import joint_like, joint_tensor
from torch_payload.kinematics.dynamics import (
    RobotDynamics,
    check_coulomb_velocity,
    coulomb_term,
)
from torch_payload.kinematics.sensor_kinematics import SensorKinematics
from torch_payload.rigid_body.newton_euler import predict_wrench, regressor
from torch_payload.rigid_body.rotations import skew

__all__ = ["ChainDynamics", "ChainState", "OnePassDynamics", "chain_geometry"]


class ChainState(NamedTuple):
    """The chain's state of one batch, base axes: rotations R (B, n, 3, 3), origins P
    (B, n, 3), joint axes z, angular velocity w, acceleration al and a - g (B, n, 3)."""

    R: torch.Tensor
    P: torch.Tensor
    z: torch.Tensor
    w: torch.Tensor
    al: torch.Tensor
    ag: torch.Tensor


class ChainDynamics(nn.Module):
    """One-pass rigid-body dynamics of a serial chain of ``n_joints`` revolute joints.

    Args:
        n_joints: the chain's length (buffer shapes).
        urdf: path to the robot's URDF or its XML text; ``None`` leaves the numbers unset
            (:attr:`built` false) until :meth:`build_chain` or ``load_state_dict``.
        base_frame, sensor_frame: the chain from the inertial base to the F/T measurement
            frame (MF), as :class:`~torch_payload.kinematics.RobotDynamics`.
    """

    rot_fixed: torch.Tensor  # (n, 3, 3) R_{i-1,i} at q = 0 (parent -> joint-i frame)
    pos_fixed: torch.Tensor  # (n, 3) joint-i frame origin in its parent's axes [m]
    axis: torch.Tensor  # (n, 3) joint axis z_i in its own frame, unit
    axis_cross: torch.Tensor  # (n, 3, 3) [z_i]x
    axis_cross2: torch.Tensor  # (n, 3, 3) [z_i]x^2
    rot_mf: torch.Tensor  # (3, 3) last link -> MF
    pos_mf: torch.Tensor  # (3,) MF origin in the last link's axes [m]
    phi_links: torch.Tensor  # (n, 10) each moving link (fixed children lumped), own frame
    phi_gripper: torch.Tensor  # (10,) the body behind the sensor, about the MF origin
    rotor_inertia: torch.Tensor  # (n,) [kg m^2]
    damping: torch.Tensor  # (n,) [N m s/rad]
    friction: torch.Tensor  # (n,) [N m]
    gravity_base: torch.Tensor  # (3,) [m/s^2]
    _built: torch.Tensor

    def __init__(self, n_joints: int, urdf: str | Path | bytes | None = None, *,
                 base_frame: str = "base", sensor_frame: str = "ft_frame") -> None:
        super().__init__()
        self.n_joints = int(n_joints)
        self.base_frame, self.sensor_frame = base_frame, sensor_frame
        n, f64 = self.n_joints, torch.float64
        eye = torch.eye(3, dtype=f64)
        for name, value in (
            ("rot_fixed", eye.expand(n, 3, 3)), ("pos_fixed", torch.zeros(n, 3)),
            ("axis", torch.zeros(n, 3)), ("axis_cross", torch.zeros(n, 3, 3)),
            ("axis_cross2", torch.zeros(n, 3, 3)), ("rot_mf", eye), ("pos_mf", torch.zeros(3)),
            ("phi_links", torch.zeros(n, 10)), ("phi_gripper", torch.zeros(10)),
            ("rotor_inertia", torch.zeros(n)), ("damping", torch.zeros(n)),
            ("friction", torch.zeros(n)),
            # float64 from the start: torch.tensor of Python floats is float32 (9.81 -> 9.8100004)
            ("gravity_base", torch.tensor([0.0, 0.0, -GRAVITY], dtype=f64)),
        ):
            self.register_buffer(name, value.to(f64).clone())
        self.register_buffer("_built", torch.tensor(False))
        if urdf is not None:
            self.build_chain(urdf)

    @property
    def built(self) -> bool:
        """Whether the chain's numbers are set (by :meth:`build_chain` or a loaded state)."""
        return bool(self._built)

    @torch.no_grad()
    def build_chain(self, urdf: str | Path | bytes, *, base_frame: str | None = None,
                    sensor_frame: str | None = None) -> RobotDynamics:
        """Read the chain's constants from ``urdf`` (path or XML text).

        Joint frames, axes and the MF's placement come from the URDF's forward kinematics
        at ``q = 0`` (each joint frame is its parent's times a fixed transform times the
        rotation about its axis); inertias, rotor inertia and friction from
        :class:`~torch_payload.kinematics.RobotDynamics`.

        Args:
            urdf: path to the URDF or its XML text.
            base_frame, sensor_frame: the chain, replacing :attr:`base_frame` /
                :attr:`sensor_frame`; ``None`` keeps them.

        Returns:
            the :class:`RobotDynamics` it was read from.

        Raises:
            ValueError: a chain of another length than ``n_joints``.
        """
        base = self.base_frame if base_frame is None else base_frame
        sensor = self.sensor_frame if sensor_frame is None else sensor_frame
        data = urdf_bytes(urdf)
        dyn = RobotDynamics(data, base, sensor)
        if dyn.n_joints != self.n_joints:
            raise ValueError(
                f"urdf: expected {self.n_joints} joints between {base!r} and {sensor!r} "
                f"(the data's q_1..q_{self.n_joints}), found {dyn.n_joints}"
            )
        rot, pos, axis, rot_mf, pos_mf = chain_geometry(
            data, base, sensor, dyn.link_names, mf_kinematics=dyn.sensor_kinematics)
        self.rot_fixed.copy_(rot)
        self.pos_fixed.copy_(pos)
        self.axis.copy_(axis)
        K = skew(axis)
        self.axis_cross.copy_(K)
        self.axis_cross2.copy_(K @ K)
        self.rot_mf.copy_(rot_mf)
        self.pos_mf.copy_(pos_mf)
        self.phi_links.copy_(dyn.link_inertials.phi)
        self.phi_gripper.copy_(dyn.phi_behind_sensor().phi)
        self.rotor_inertia.copy_(dyn.rotor_inertia)
        self.damping.copy_(dyn.damping)
        self.friction.copy_(dyn.friction)
        self.base_frame, self.sensor_frame = base, sensor
        self._built.fill_(True)
        return dyn

    # ------------------------------------------------------------------ the public physics

    def joint_torques(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                      qdd: torch.Tensor | ArrayLike, *, friction: bool = True,
                      coulomb_velocity: float = 0.0) -> torch.Tensor:
        r"""Motor torques of the robot alone, as :meth:`RobotDynamics.joint_torques
        <torch_payload.kinematics.RobotDynamics.joint_torques>`:
        :math:`\tau_{rb} + I_{rotor} \ddot q + f_v \dot q\; [+\, f_c\, \mathrm{sign}(\dot q)]`,
        or with ``coulomb_velocity`` :math:`v_c > 0` the smoothed :math:`f_c \tanh(\dot q /
        v_c)`.

        Args:
            q, qd, qdd: ``(*batch, n)`` [rad, rad/s, rad/s^2].

        Returns:
            ``(*batch, n)`` [N m], float64.
        """
        check_coulomb_velocity(coulomb_velocity)
        qt, qdt, qddt, batch = self._states(q, qd, qdd)
        tau = (self.chain_torques(self.chain_state(qt, qdt, qddt)) + self.rotor_inertia * qddt
               + self.damping * qdt)
        if friction:
            tau = tau + self.friction * coulomb_term(qdt, coulomb_velocity)
        return tau.reshape(*batch, self.n_joints)

    def payload_regressor(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                          qdd: torch.Tensor | ArrayLike) -> torch.Tensor:
        r"""Joint torques of a body held behind the sensor frame, linear in its phi (about
        the MF origin, MF axes): :math:`J_{mf}^T\, Y(\omega, \alpha, a, g)`, as
        :meth:`RobotDynamics.payload_regressor
        <torch_payload.kinematics.RobotDynamics.payload_regressor>`.

        Returns:
            ``(*batch, n, 10)``, columns in phi order.
        """
        qt, qdt, qddt, batch = self._states(q, qd, qdd)
        ch = self.chain_state(qt, qdt, qddt)
        w, al, ag = self.mf_motion(ch)
        Y = regressor(w, al, ag, torch.zeros_like(ag))  # (B, 6, 10)
        out = self.mf_jacobian(ch).mT @ Y
        return out.reshape(*batch, self.n_joints, 10)

    def effort_terms(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                     qdd: torch.Tensor | ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`joint_torques` without the Coulomb term and :meth:`payload_regressor`,
        from one pass: what the effort route of online identification needs per sample.

        Returns:
            ``(*batch, n)`` [N m] and ``(*batch, n, 10)``.
        """
        qt, qdt, qddt, batch = self._states(q, qd, qdd)
        ch = self.chain_state(qt, qdt, qddt)
        tau = self.chain_torques(ch) + self.rotor_inertia * qddt + self.damping * qdt
        w, al, ag = self.mf_motion(ch)
        Yp = self.mf_jacobian(ch).mT @ regressor(w, al, ag, torch.zeros_like(ag))
        return tau.reshape(*batch, self.n_joints), Yp.reshape(*batch, self.n_joints, 10)

    def link_regressor(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                       qdd: torch.Tensor | ArrayLike) -> torch.Tensor:
        r"""The links' rigid-body torques as a linear map of their inertial parameters, from
        one pass: ``chain_torques == link_regressor @ phi_links.reshape(-1)``.

        Block ``l`` (columns ``10 l .. 10 l + 9``, link ``l``'s phi about its own frame, as
        :attr:`phi_links`) at joint ``j <= l`` is the projection on :math:`z_j` of link
        ``l``'s wrench regressor moved to joint ``j``'s origin, in base axes:

        .. math:: z_j^T (Y_{n,l} - p_j \times Y_{f,l}), \quad
                  Y_{f,l} = R_l Y_l^{f},\; Y_{n,l} = R_l Y_l^{n} + p_l \times Y_{f,l}

        and zero for ``j > l``. Every link of the chain has its block, massless ones too
        (:meth:`RobotDynamics.link_regressor
        <torch_payload.kinematics.RobotDynamics.link_regressor>` keeps only links with mass;
        :meth:`~torch_payload.kinematics.RobotDynamics.link_regressor` is the same map
        computed link by link).

        Returns:
            ``(*batch, n, 10 n)``, float64.
        """
        qt, qdt, qddt, batch = self._states(q, qd, qdd)
        ch = self.chain_state(qt, qdt, qddt)
        Rt = ch.R.mT

        def local(v: torch.Tensor) -> torch.Tensor:
            return (Rt @ v[..., None])[..., 0]

        zero = ch.w.new_zeros(3)
        Y = regressor(local(ch.w), local(ch.al), local(ch.ag), zero)  # (B, n, 6, 10) link axes
        Yf = ch.R @ Y[..., :3, :]  # (B, n, 3, 10) base axes
        Yn = ch.R @ Y[..., 3:, :] + skew(ch.P) @ Yf  # moment about the base origin
        # joint j's row of link l's block: z_j . Yn_l - (z_j x p_j) . Yf_l
        zp = torch.linalg.cross(ch.z, ch.P, dim=-1)  # (B, n, 3)
        blocks = (torch.einsum("bjk,blkc->bjlc", ch.z, Yn)
                  - torch.einsum("bjk,blkc->bjlc", zp, Yf))  # (B, j, l, 10)
        n = self.n_joints
        upper = torch.ones(n, n, dtype=torch.bool, device=qt.device).triu()  # l >= j
        blocks = blocks * upper[None, :, :, None]
        return blocks.reshape(*batch, n, 10 * n)

    # ------------------------------------------------------------------ the pass itself

    def chain_state(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> ChainState:
        """Poses, axes, w, al and a - g of every joint frame, base axes (module doc);
        ``q, qd, qdd`` ``(B, n)`` float64."""
        self._check_built()
        cross = torch.linalg.cross
        B, n = q.shape
        s, c = torch.sin(q)[..., None, None], torch.cos(q)[..., None, None]
        eye = torch.eye(3, dtype=q.dtype, device=q.device)
        # Rodrigues: rotation of each joint about its axis, then the fixed part before it.
        rel = self.rot_fixed @ (eye + s * self.axis_cross + (1.0 - c) * self.axis_cross2)
        Rs, ps = [], []
        R = eye.expand(B, 3, 3)
        p = q.new_zeros(B, 3)
        for i in range(n):  # the only sequential part: the poses down the chain
            p = p + (R @ self.pos_fixed[i, :, None])[..., 0]
            R = R @ rel[:, i]
            Rs.append(R)
            ps.append(p)
        R_all = torch.stack(Rs, 1)  # (B, n, 3, 3) R_base_i
        P = torch.stack(ps, 1)  # (B, n, 3) p_base_i
        z = (R_all @ self.axis[..., None])[..., 0]  # (B, n, 3) axes, base axes
        wz = z * qd[..., None]
        w = torch.cumsum(wz, 1)
        w_prev = w - wz
        dal = z * qdd[..., None] + cross(w_prev, wz, dim=-1)
        al = torch.cumsum(dal, 1)
        al_prev = al - dal
        d = P - torch.cat((P.new_zeros(B, 1, 3), P[:, :-1]), 1)
        ag = torch.cumsum(cross(al_prev, d, dim=-1)
                          + cross(w_prev, cross(w_prev, d, dim=-1), dim=-1), 1) - self.gravity_base
        return ChainState(R_all, P, z, w, al, ag)

    def chain_torques(self, ch: ChainState) -> torch.Tensor:
        """The links' rigid-body joint torques ``(B, n)`` (no rotor, friction)."""
        cross = torch.linalg.cross
        Rt = ch.R.mT

        def local(v: torch.Tensor) -> torch.Tensor:
            return (Rt @ v[..., None])[..., 0]

        zero = ch.w.new_zeros(3)
        W = predict_wrench(self.phi_links, local(ch.w), local(ch.al), local(ch.ag), zero)
        f = (ch.R @ W[..., :3, None])[..., 0]
        m = (ch.R @ W[..., 3:, None])[..., 0] + cross(ch.P, f, dim=-1)
        F = torch.flip(torch.cumsum(torch.flip(f, (1,)), 1), (1,))  # sum over l >= i
        M = torch.flip(torch.cumsum(torch.flip(m, (1,)), 1), (1,)) - cross(ch.P, F, dim=-1)
        return (ch.z * M).sum(-1)

    def _mf_pose(self, ch: ChainState) -> tuple[torch.Tensor, torch.Tensor]:
        R_l = ch.R[:, -1]
        return R_l @ self.rot_mf, ch.P[:, -1] + (R_l @ self.pos_mf[:, None])[..., 0]

    def mf_motion(self, ch: ChainState) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """w, al and a - g of the MF in MF axes, each ``(B, 3)``."""
        cross = torch.linalg.cross
        R_l = ch.R[:, -1]
        R_m = R_l @ self.rot_mf
        dm = (R_l @ self.pos_mf[:, None])[..., 0]
        w_l, al_l = ch.w[:, -1], ch.al[:, -1]
        ag_m = ch.ag[:, -1] + cross(al_l, dm, dim=-1) + cross(w_l, cross(w_l, dm, dim=-1), dim=-1)
        Rmt = R_m.mT

        def mf(v: torch.Tensor) -> torch.Tensor:
            return (Rmt @ v[..., None])[..., 0]

        return mf(w_l), mf(al_l), mf(ag_m)

    def mf_jacobian(self, ch: ChainState) -> torch.Tensor:
        r"""Geometric Jacobian of the MF origin in MF axes, ``(B, 6, n)``, rows
        ``[linear; angular]``: :math:`z_i \times (p_{mf} - p_i)` and :math:`z_i`, rotated
        into MF axes (as :meth:`SensorKinematics.jacobian
        <torch_payload.kinematics.SensorKinematics.jacobian>`)."""
        R_m, p_m = self._mf_pose(ch)
        lin = torch.linalg.cross(ch.z, p_m[:, None, :] - ch.P, dim=-1)  # (B, n, 3)
        J = torch.cat((lin, ch.z), -1).mT  # (B, 6, n)
        Rt = R_m.mT
        return torch.cat((Rt @ J[:, :3], Rt @ J[:, 3:]), 1)

    # ------------------------------------------------------------------ helpers

    def _states(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                qdd: torch.Tensor | ArrayLike
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[int, ...]]:
        dev = self.rot_fixed.device
        qt = joint_tensor("q", q, self.n_joints, torch.float64, dev).to(torch.float64)
        qdt = joint_like("qd", qd, qt).to(torch.float64)
        qddt = joint_like("qdd", qdd, qt).to(torch.float64)
        batch = tuple(qt.shape[:-1])
        n = self.n_joints
        return qt.reshape(-1, n), qdt.reshape(-1, n), qddt.reshape(-1, n), batch

    def _check_built(self) -> None:
        if not self.built:
            raise RuntimeError(
                f"{type(self).__name__}: the chain is not set; build it from a URDF "
                f"({'build' if type(self) is not ChainDynamics else 'build_chain'}(urdf)), or "
                "load a trained state_dict / checkpoint"
            )


class OnePassDynamics(RobotDynamics):
    """:class:`~torch_payload.kinematics.RobotDynamics` whose batch terms come from one pass
    down and up the chain: the same numbers (the tests check them against the link-by-link
    reference and Pinocchio to 1e-10), many times faster on a recording, which is what the
    batch identification of the effort route spends most of its time on.

    ``rigid_body_torques``, ``joint_torques``, ``payload_regressor``, ``link_regressor``
    and :meth:`identification_terms` run :class:`~torch_payload.kinematics.FastChain`'s
    compiled straight line over numpy columns where the inputs allow it (CPU, no
    autograd; 5,000 samples of the UR5, one thread: the three terms in ~20 ms against
    ~150 ms for :class:`ChainDynamics`' torch pass), and the torch pass otherwise (a
    tensor that needs its gradient, another device); with an explicit ``gravity_base``
    they fall back to the link-by-link reference. Everything else is ``RobotDynamics``'
    own. Results are float64.
    """

    def __init__(self, urdf: str | Path | bytes, base_frame: str = "base",
                 sensor_frame: str = "ft_frame") -> None:
        data = urdf_bytes(urdf)
        super().__init__(data, base_frame, sensor_frame)
        self._chain = ChainDynamics(self.n_joints, data, base_frame=base_frame,
                                    sensor_frame=sensor_frame)
        self._with_mass = [10 * link.joint + k for link in self._links for k in range(10)]
        self._fast_chain: Any = None

    def _fast(self, *xs: torch.Tensor | ArrayLike) -> Any:
        """The compiled chain (built on first use) when every input can go through numpy,
        else None."""
        for x in xs:
            if isinstance(x, torch.Tensor) and (x.requires_grad or x.device.type != "cpu"):
                return None
        if self._fast_chain is None:
            from torch_payload.kinematics.compiled import FastChain

            self._fast_chain = FastChain(self._chain)
        return self._fast_chain

    @staticmethod
    def _np(x: torch.Tensor | ArrayLike) -> Any:
        if isinstance(x, torch.Tensor):
            return x.detach().to(torch.float64).numpy()
        return np.asarray(x, dtype=np.float64)

    def identification_terms(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                             qdd: torch.Tensor | ArrayLike
                             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`joint_torques` without Coulomb friction ``(*batch, n)``,
        :meth:`payload_regressor` ``(*batch, n, 10)`` and :meth:`link_regressor`
        ``(*batch, n, 10 k)`` from one pass (what the effort route's batch identification
        reads of each recording)."""
        fast = self._fast(q, qd, qdd)
        if fast is None:
            return (self.joint_torques(q, qd, qdd, friction=False),
                    self.payload_regressor(q, qd, qdd), self.link_regressor(q, qd, qdd))
        tau, Yp, L = fast.identification_terms(self._np(q), self._np(qd), self._np(qdd))
        return (torch.from_numpy(tau), torch.from_numpy(Yp),
                torch.from_numpy(np.ascontiguousarray(L[..., self._with_mass])))

    def rigid_body_torques(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                           qdd: torch.Tensor | ArrayLike, *,
                           gravity_base: torch.Tensor | ArrayLike | None = None
                           ) -> torch.Tensor:
        if gravity_base is not None:
            return super().rigid_body_torques(q, qd, qdd, gravity_base=gravity_base)
        fast = self._fast(q, qd, qdd)
        if fast is not None:
            return torch.from_numpy(fast.rigid_body_torques(self._np(q), self._np(qd),
                                                            self._np(qdd)))
        qt, qdt, qddt, batch = self._chain._states(q, qd, qdd)
        tau = self._chain.chain_torques(self._chain.chain_state(qt, qdt, qddt))
        return tau.reshape(*batch, self.n_joints)

    def joint_torques(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                      qdd: torch.Tensor | ArrayLike, *, friction: bool = True,
                      gravity_base: torch.Tensor | ArrayLike | None = None) -> torch.Tensor:
        if gravity_base is not None:
            return super().joint_torques(q, qd, qdd, friction=friction,
                                         gravity_base=gravity_base)
        fast = self._fast(q, qd, qdd)
        if fast is not None:
            return torch.from_numpy(fast.joint_torques(self._np(q), self._np(qd),
                                                       self._np(qdd), friction=friction))
        return self._chain.joint_torques(q, qd, qdd, friction=friction)

    def payload_regressor(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                          qdd: torch.Tensor | ArrayLike, *,
                          gravity_base: torch.Tensor | ArrayLike | None = None
                          ) -> torch.Tensor:
        if gravity_base is not None:
            return super().payload_regressor(q, qd, qdd, gravity_base=gravity_base)
        fast = self._fast(q, qd, qdd)
        if fast is not None:
            return torch.from_numpy(fast.payload_regressor(self._np(q), self._np(qd),
                                                           self._np(qdd)))
        return self._chain.payload_regressor(q, qd, qdd)

    def link_regressor(self, q: torch.Tensor | ArrayLike, qd: torch.Tensor | ArrayLike,
                       qdd: torch.Tensor | ArrayLike, *,
                       gravity_base: torch.Tensor | ArrayLike | None = None
                       ) -> torch.Tensor:
        if gravity_base is not None:
            return super().link_regressor(q, qd, qdd, gravity_base=gravity_base)
        fast = self._fast(q, qd, qdd)
        if fast is not None:
            L = fast.link_regressor(self._np(q), self._np(qd), self._np(qdd))
            return torch.from_numpy(np.ascontiguousarray(L[..., self._with_mass]))
        return self._chain.link_regressor(q, qd, qdd)[..., self._with_mass]


def chain_geometry(data: bytes, base: str, sensor: str, link_names: Sequence[str], *,
                   mf_kinematics: SensorKinematics | None = None) -> tuple[torch.Tensor, ...]:
    """The chain's joint frames from the URDF's forward kinematics at ``q = 0`` (float64):
    each joint frame is its parent's times a fixed transform times the rotation about its
    axis, and the MF rides on the last one.

    Args:
        data: the URDF's bytes; ``base``, ``sensor``: the chain's frames; ``link_names``:
            the child link of each movable joint, base to sensor; ``mf_kinematics``: the
            kinematics ``base`` -> ``sensor`` when there is one already.

    Returns:
        ``rot_fixed`` (n, 3, 3), ``pos_fixed`` (n, 3), ``axis`` (n, 3) unit, ``rot_mf``
        (3, 3) and ``pos_mf`` (3,), as the :class:`ChainDynamics` buffers of those names.
    """
    f64 = torch.float64
    n = len(link_names)
    rot, pos, axis = torch.empty(n, 3, 3, dtype=f64), torch.empty(n, 3, dtype=f64), torch.empty(
        n, 3, dtype=f64)
    T_prev = torch.eye(4, dtype=f64)
    for i, link in enumerate(link_names):
        kin = SensorKinematics(data, base, link, dtype=f64)
        q0 = torch.zeros(i + 1, dtype=f64)
        R, p = kin.pose(q0)
        T = _homogeneous(R, p)
        rel = torch.linalg.solve(T_prev, T)
        z = R.mT @ kin.jacobian_base(q0)[3:, i]
        rot[i], pos[i], axis[i] = rel[:3, :3], rel[:3, 3], z / torch.linalg.vector_norm(z)
        T_prev = T
    kin_mf = (SensorKinematics(data, base, sensor, dtype=f64) if mf_kinematics is None
              else mf_kinematics)
    R, p = kin_mf.pose(torch.zeros(n, dtype=f64))
    rel = torch.linalg.solve(T_prev, _homogeneous(R, p))
    return rot, pos, axis, rel[:3, :3], rel[:3, 3]


def urdf_bytes(urdf: str | Path | bytes) -> bytes:
    """The URDF's bytes: ``bytes`` as given, a ``str`` starting with ``<`` as XML, else a path."""
    if isinstance(urdf, bytes):
        return urdf
    if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
        return urdf.encode()
    path = Path(urdf)
    if not path.is_file():
        raise FileNotFoundError(f"urdf: expected a URDF file or its XML text, found no file at"
                                f" {str(path)!r}")
    return path.read_bytes()


def _homogeneous(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    T = torch.eye(4, dtype=R.dtype)
    T[:3, :3], T[:3, 3] = R, p
    return T
