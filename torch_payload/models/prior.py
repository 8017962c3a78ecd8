r"""A physics prior mean for the GPs: the nominal URDF's joint torques and gripper wrench.

With ``prior="rigid_body"`` a :class:`~torch_payload.models.GPPredictor` models the
residual of its targets about the physics of the nominal robot description instead of
the targets themselves:

.. math::

    y = m(q, \dot q, \ddot q) + r(x), \qquad r \sim \mathcal{GP}

with, per target column,

- an effort ``effort_j``: the URDF's motor torque (:meth:`RobotDynamics.joint_torques
  <torch_payload.kinematics.RobotDynamics.joint_torques>`, smoothed Coulomb term, below)

  .. math:: m_\tau = \tau_{rb}(q, \dot q, \ddot q) + I_{rotor} \ddot q + f_v \dot q
            + f_c \tanh(\dot q / v_c)

- a wrench column ``fx .. tz``: Newton–Euler of the URDF's gripper (the body behind the
  sensor, :meth:`RobotDynamics.phi_behind_sensor
  <torch_payload.kinematics.RobotDynamics.phi_behind_sensor>`) moving with the
  measurement frame (MF): :math:`m_w = Y(\omega, \alpha, a - g)\, \phi_{gripper}`,
  ``[force (N), torque (N m)]`` in MF axes, torque about the MF origin, the sensor-on-body
  convention of the data files.

Away from the training data an RBF GP falls back to its mean; with this prior that is the
physics, not a constant. The GP then only has to learn what the URDF does not say (a
unit's differences from its description, friction the model lacks).

**Why tanh and not sign.** MuJoCo solves ``frictionloss`` as a soft constraint: its force
is bounded by :math:`f_c` but goes through zero smoothly and holds a joint at rest. The
URDF model's :math:`f_c\, \mathrm{sign}(\dot q)` is right only while a joint moves clearly.
On Cartesian paths joint 5 barely turns (:math:`|\dot q_5| \sim 10^{-7}` rad/s), so
``sign`` puts a random :math:`\pm f_c` = 1.2 N m into a prior whose truth varies by 0.01
N m (measured on 20 nominal Cartesian trajectories: effort_5 R^2 of the sign prior -1e4; a
GP cannot learn a jump at :math:`\dot q = 0` of a column it sees at 1e-7 rad/s).
:math:`\tanh(\dot q / v_c)` is the same model for :math:`|\dot q| \gg v_c` and
``coulomb_velocity=0`` gives ``sign`` back (then it *is* ``joint_torques``).

**Cost.** ``RobotDynamics.joint_torques`` evaluates one kinematics per link and takes ~6
ms for one sample; a controller needs < 2 ms. This module evaluates the same model in one
pass of the recursive Newton–Euler algorithm: it is a
:class:`~torch_payload.kinematics.ChainDynamics` (the equations are there), checked
against ``joint_torques``.

``prior="rigid_body_calibrated"`` is the same physics with the unit-specific numbers fitted
to the training rows before the GP is (:meth:`RigidBodyPrior.calibrate`): per joint the
Coulomb and viscous friction and the rotor inertia, and the gripper's inertial parameters;
the links stay the URDF's. A GP on the residual of a wrong friction model has to learn a
sharp function of each qd from a few thousand rows and does that badly on new
trajectories; three numbers per joint do it from the same rows.

The chain's numbers are buffers, so a ``state_dict`` (and a checkpoint) carries the
physics the GP was trained against; :class:`RigidBodyPrior` can be made without a URDF
(shapes only) and filled by ``load_state_dict``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import torch

from torch_payload._validation import check_shape
from torch_payload.datasets import (
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    WRENCH_COLUMNS,
    robot_hash,
)
from torch_payload.kinematics.chain import ChainDynamics, urdf_bytes
from torch_payload.kinematics.dynamics import check_coulomb_velocity, coulomb_term
from torch_payload.models.features import FeatureSet
from torch_payload.rigid_body import predict_wrench, regressor

__all__ = ["COULOMB_VELOCITY", "COULOMB_VELOCITY_CANDIDATES", "PRIORS", "RigidBodyPrior",
           "check_prior_features"]

#: The prior options of :class:`~torch_payload.models.GPPredictor`.
PRIORS: Final = ("none", "rigid_body", "rigid_body_calibrated")

#: Candidate v_c [rad/s] that :meth:`RigidBodyPrior.calibrate` chooses from (by the
#: least-squares residual of the efforts); the default :data:`COULOMB_VELOCITY` among them.
COULOMB_VELOCITY_CANDIDATES: Final = (3e-4, 1e-3, 3e-3, 1e-2, 3e-2)

#: Velocity scale v_c [rad/s] of the smoothed Coulomb term f_c tanh(qd / v_c) (module doc).
#: Measured on 20 nominal, noise-free Cartesian trajectories, average effort R^2 of the
#: prior alone: sign 0 (effort_5 -1e4), v_c = 1e-4: -25, 1e-3: 0.49, 3e-3: 0.94, 1e-2:
#: 0.986, 3e-2: 0.95. MuJoCo's soft frictionloss has no single velocity scale (it depends
#: on each joint's inertia), 1e-2 is the best single one; the GP learns what is left.
#: (It belongs in ``_settings`` with the other knobs; kept here, next to its only use, as
#: long as that module is someone else's.)
COULOMB_VELOCITY: Final = 1e-2

_N_JOINTS: Final = len(Q_COLUMNS)


def check_prior_features(fs: FeatureSet, prior: str) -> None:
    """Refuse a feature set that a prior cannot serve, with the fix.

    ``"rigid_body"`` needs all of ``q``, ``qd``, ``qdd`` among the inputs (the physics is a
    function of them).

    Raises:
        ValueError: an unknown prior or missing input columns.
    """
    if prior not in PRIORS:
        raise ValueError(f"prior: expected one of {', '.join(map(repr, PRIORS))}, got {prior!r}")
    if prior == "none":
        return
    if missing := [c for c in (*Q_COLUMNS, *QD_COLUMNS, *QDD_COLUMNS) if c not in fs.inputs]:
        raise ValueError(
            f"prior: 'rigid_body' computes the physics from q, qd and qdd, but the feature set"
            f" {fs.describe()} lacks input(s) {missing}; add them (for the wrench, the preset"
            f" 'wrench_qd' is the study's inputs plus qd) or use prior='none'"
        )
    # The targets are then efforts or wrench columns: a feature set's other columns (q, qd,
    # qdd) are inputs here and cannot be targets too.


class RigidBodyPrior(ChainDynamics):
    """The nominal physics of a feature set's targets, from its ``q, qd, qdd`` inputs.

    Args:
        feature_set: the model's columns (see :func:`check_prior_features`).
        urdf: path to the robot's URDF or its XML text; ``None`` leaves the chain's numbers
            unset (:attr:`built` false) until :meth:`build` or ``load_state_dict``.
        base_frame, sensor_frame: the chain from the inertial base to the F/T measurement
            frame (MF), as :class:`~torch_payload.kinematics.RobotDynamics`; not in the
            ``state_dict`` (a checkpoint's record keeps them); :meth:`build` may replace
            them.
        coulomb_velocity: v_c [rad/s] of the smoothed Coulomb term (module doc); 0 gives
            the URDF model's ``sign``.

    :meth:`forward` maps ``x: (*batch, D)`` (physical units, columns
    ``feature_set.inputs``) to ``(*batch, T)`` in the targets' units, float64.
    """

    # The chain's buffers (float64) are ChainDynamics'; these are the prior's own.
    coulomb_velocity: torch.Tensor  # () [rad/s]
    q_index: torch.Tensor  # (n,) long, positions of q_1.. in x
    qd_index: torch.Tensor
    qdd_index: torch.Tensor
    target_index: torch.Tensor  # (T,) long, into cat(effort (6), wrench (6))

    def __init__(
        self,
        feature_set: FeatureSet,
        urdf: str | Path | bytes | None = None,
        *,
        base_frame: str = "base",
        sensor_frame: str = "ft_frame",
        coulomb_velocity: float = COULOMB_VELOCITY,
    ) -> None:
        super().__init__(_N_JOINTS, base_frame=base_frame, sensor_frame=sensor_frame)
        check_prior_features(feature_set, "rigid_body")
        #: what :meth:`calibrate` changed (None until it ran); not in the state_dict, the
        #: buffers it changed are
        self.calibration: dict[str, object] | None = None
        self.feature_set = feature_set
        self._coulomb_velocity0 = check_coulomb_velocity(coulomb_velocity)
        #: :func:`~torch_payload.datasets.robot_hash` of the URDF it was built from (the
        #: data files' ``robot_hash``); None until built, not in the state_dict.
        self.robot_hash: str | None = None
        self.register_buffer("coulomb_velocity",
                             torch.tensor(float(coulomb_velocity), dtype=torch.float64))
        pos = {c: i for i, c in enumerate(feature_set.inputs)}
        for name, cols in (("q_index", Q_COLUMNS), ("qd_index", QD_COLUMNS),
                           ("qdd_index", QDD_COLUMNS)):
            self.register_buffer(name, torch.tensor([pos[c] for c in cols], dtype=torch.long))
        out = {c: i for i, c in enumerate((*EFFORT_COLUMNS, *WRENCH_COLUMNS))}
        self.register_buffer(
            "target_index", torch.tensor([out[c] for c in feature_set.targets], dtype=torch.long)
        )
        self._needs_effort = any(c in EFFORT_COLUMNS for c in feature_set.targets)
        self._needs_wrench = any(c in WRENCH_COLUMNS for c in feature_set.targets)
        if urdf is not None:
            self.build(urdf)

    @torch.no_grad()
    def build(
        self,
        urdf: str | Path | bytes,
        *,
        base_frame: str | None = None,
        sensor_frame: str | None = None,
    ) -> RigidBodyPrior:
        """Read the chain's constants from ``urdf`` (path or XML text). Returns ``self``.

        A rebuild gives the URDF's numbers back: a calibrated prior (:meth:`calibrate`; also one
        loaded from a checkpoint) loses its fitted friction, rotor inertia, v_c and gripper.
        The chain itself is read by :meth:`~torch_payload.kinematics.ChainDynamics.
        build_chain`.

        Args:
            urdf: path to the URDF or its XML text.
            base_frame, sensor_frame: the chain, replacing :attr:`base_frame` /
                :attr:`sensor_frame` (kept on the module, and in a checkpoint's record, so
                that a rebuild gives the same prior); ``None`` keeps them.
        """
        data = urdf_bytes(urdf)
        self.build_chain(data, base_frame=base_frame, sensor_frame=sensor_frame)
        # the URDF's physics, whole: a calibration (calibrate()) does not survive a rebuild
        self.coulomb_velocity.fill_(self._coulomb_velocity0)
        self.calibration = None
        self.robot_hash = robot_hash(data)
        return self

    # ------------------------------------------------------------------ physics

    def physics(
        self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Motor torques and gripper wrench of the nominal robot.

        Args:
            q, qd, qdd: ``(B, n)`` [rad, rad/s, rad/s^2], float64.

        Returns:
            ``effort: (B, n)`` [N m] (``None`` if no target needs it) and
            ``wrench: (B, 6)`` ``[f (N), tau (N m)]`` in MF axes (likewise).
        """
        chain = self.chain_state(q, qd, qdd)
        effort = wrench = None
        if self._needs_effort:
            effort = (self.chain_torques(chain) + self.rotor_inertia * qdd + self.damping * qd
                      + self.friction * coulomb_term(qd, float(self.coulomb_velocity)))
        if self._needs_wrench:
            wrench = predict_wrench(self.phi_gripper, *self.mf_motion(chain), q.new_zeros(3))
        return effort, wrench

    @torch.no_grad()
    def calibrate(self, x: torch.Tensor, y: torch.Tensor) -> dict[str, object]:
        """Fit the prior's unit-specific numbers to training rows (``prior=
        "rigid_body_calibrated"``), by linear least squares; the link inertias stay the
        URDF's.

        - Efforts: per joint with an effort target, Coulomb :math:`f_c`, viscous
          :math:`f_v` and rotor inertia :math:`I_r` of
          :math:`y_j - \\tau_{rb,j} = f_c \\tanh(\\dot q_j / v_c) + f_v \\dot q_j
          + I_r \\ddot q_j`, with one :math:`v_c` for all joints, the candidate of
          :data:`COULOMB_VELOCITY_CANDIDATES` with the smallest residual. A unit's friction
          differs from its datasheet's by tens of percent (the perturbed plant's 0.7-1.5x),
          and MuJoCo's soft Coulomb friction has no single v_c.
        - Wrench (all six columns targets): the gripper's 10 inertial parameters (of the
          wrench physics only; the efforts' links keep the URDF's gripper) with six
          constant offsets (which are not kept: the GP's constant mean takes them), by
          :func:`~torch_payload.rigid_body.identification.identify` (a unit's gripper
          differs from its datasheet by a few percent).

        Args:
            x: ``(N, D)`` training inputs (physical units, ``feature_set.inputs``).
            y: ``(N, T)`` training targets.

        Returns:
            what changed (also kept in :attr:`calibration`): per joint ``friction``,
            ``damping``, ``rotor_inertia``, the chosen ``coulomb_velocity`` and the
            ``phi_gripper``, each before and after.

        Raises:
            ValueError: bad shapes, too few rows, or only some of the wrench columns among
                the targets.
        """
        from torch_payload.rigid_body.identification import identify

        self._check_built()
        fs = self.feature_set
        check_shape("x", x, (fs.input_dim,))
        check_shape("y", y, (fs.num_tasks,))
        if x.shape[0] != y.shape[0] or x.shape[0] < 20:
            raise ValueError(f"x, y: expected the same number of rows, at least 20, got "
                             f"{x.shape[0]} and {y.shape[0]}")
        x = x.to(torch.float64)
        y = y.to(torch.float64)
        q, qd, qdd = x[:, self.q_index], x[:, self.qd_index], x[:, self.qdd_index]
        out: dict[str, object] = {}
        targets = list(fs.targets)
        joints = [j for j, c in enumerate(EFFORT_COLUMNS) if c in targets]
        chain = self.chain_state(q, qd, qdd)
        if joints:
            before = {"friction": self.friction.tolist(), "damping": self.damping.tolist(),
                      "rotor_inertia": self.rotor_inertia.tolist(),
                      "coulomb_velocity": float(self.coulomb_velocity)}
            tau_rb = self.chain_torques(chain)
            ycols = torch.stack([y[:, targets.index(EFFORT_COLUMNS[j])] for j in joints], -1)
            r = ycols - tau_rb[:, joints]
            best: tuple[float, float, torch.Tensor] | None = None
            for vc in COULOMB_VELOCITY_CANDIDATES:
                coefs, sse = [], 0.0
                for k, j in enumerate(joints):
                    A = torch.stack((torch.tanh(qd[:, j] / vc), qd[:, j], qdd[:, j]), -1)
                    c = torch.linalg.lstsq(A, r[:, k:k + 1]).solution[:, 0]
                    sse += float(((A @ c - r[:, k]) ** 2).sum())
                    coefs.append(c)
                if best is None or sse < best[0]:
                    best = (sse, vc, torch.stack(coefs))
            assert best is not None
            _, vc, C = best
            for k, j in enumerate(joints):
                self.friction[j], self.damping[j], self.rotor_inertia[j] = C[k]
            self.coulomb_velocity.fill_(vc)
            out["effort_joints"] = [j + 1 for j in joints]
            out["before"] = before
            out["after"] = {"friction": self.friction.tolist(), "damping": self.damping.tolist(),
                            "rotor_inertia": self.rotor_inertia.tolist(),
                            "coulomb_velocity": float(vc)}
        wcols = [c for c in WRENCH_COLUMNS if c in targets]
        if wcols and len(wcols) < len(WRENCH_COLUMNS):
            raise ValueError(f"calibrate: the gripper needs all six wrench columns as targets, "
                             f"the feature set has {wcols}")
        if wcols:
            w_mf, al_mf, ag_mf = self.mf_motion(chain)
            Y = regressor(w_mf, al_mf, ag_mf, torch.zeros_like(ag_mf))
            yw = torch.stack([y[:, targets.index(c)] for c in WRENCH_COLUMNS], -1)
            res = identify(Y, yw, offsets=True)
            out["phi_gripper_before"] = self.phi_gripper.tolist()
            self.phi_gripper.copy_(res.parameters.phi)
            out["phi_gripper_after"] = self.phi_gripper.tolist()
        self.calibration = out
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The prior mean ``(*batch, T)`` (targets' units, float64) at ``x: (*batch, D)``."""
        check_shape("x", x, (self.feature_set.input_dim,))
        batch = x.shape[:-1]
        flat = x.reshape(-1, x.shape[-1]).to(torch.float64)
        effort, wrench = self.physics(
            flat[:, self.q_index], flat[:, self.qd_index], flat[:, self.qdd_index]
        )
        zeros = flat.new_zeros(flat.shape[0], 6)
        out = torch.cat((zeros if effort is None else effort, zeros if wrench is None else wrench),
                        -1)
        return out[:, self.target_index].reshape(*batch, self.feature_set.num_tasks)
