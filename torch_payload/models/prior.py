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
Coulomb and viscous friction, the rotor inertia, a constant offset, a Coulomb friction
that grows with the torque the joint carries and, on the joints that carry the arm's
weight, a factor g on the rigid-body torque (on request also the identifiable
combinations of the links' inertial parameters, ``terms=(..., "links")``); and the
gripper's inertial parameters (wrench targets). The effort model is then

.. math:: m_\tau = g\, \tau_{rb}(q, \dot q, \ddot q; \phi_{links} + \delta)
          + I_{rotor} \ddot q + f_v \dot q
          + (f_c + \mu\, |\tau_{rb}|) \tanh(\dot q / v_c) + o
          + \sum_k c_k \tanh(\dot q / v_k)
          + \sum_h a_h \sin(h G q) + b_h \cos(h G q)

(the first sum, ``friction_shape``, is the Coulomb friction's shape through zero speed at
the scales :data:`FRICTION_SHAPE_VELOCITIES` other than the joint's v_c: MuJoCo's soft
frictionloss and a real gear are not one tanh; the second, ``ripple``, is a torque ripple
locked to the motor angle G q, G the gear ratio :data:`RIPPLE_GEAR_RATIO`, at the
harmonics :data:`RIPPLE_HARMONICS`).

A GP on the residual of a wrong friction model has to learn a sharp function of each qd
from a few thousand rows and does that badly on new trajectories; a few numbers per joint
do it from the same rows. A real arm (the UR10e of ``benchmarks/real_ur10e_gp.py``) also
needs the load-dependent friction of its gears and the offsets of its current sensors; its
links' corrections did not carry over to new runs there. The factor g (the ``gain`` term)
is what a drive gain (a torque constant that is not the unit's) does to the rigid-body
torque; the friction's numbers take the rest of it. It is fitted for prediction only, on
the joints where the rigid-body torque is most of the effort and varies in the rows
(:data:`GAIN_MIN_SHARE`, :data:`GAIN_MIN_VARIATION`); it is not a calibration of the drive
gains for the payload (with ``links`` it trades off against the links' numbers, and
without a known mass a common scale of everything is not identifiable): import the
efforts with the controller's constants (``--torque-constants controller``) or calibrate
them on a reference with ``identify --reference``.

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
from torch_payload.kinematics.chain import ChainDynamics, ChainState, urdf_bytes
from torch_payload.kinematics.dynamics import check_coulomb_velocity, coulomb_term
from torch_payload.models.features import FeatureSet
from torch_payload.rigid_body import PHI_NAMES, predict_wrench, regressor

__all__ = ["CALIBRATION_TERMS", "COULOMB_VELOCITY", "COULOMB_VELOCITY_CANDIDATES",
           "DEFAULT_CALIBRATION_TERMS", "FRICTION_SHAPE_VELOCITIES", "PRIORS", "RigidBodyPrior",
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
#: on each joint's inertia), 1e-2 is the best single one; :meth:`RigidBodyPrior.calibrate`
#: chooses one per joint.
#: (It belongs in ``_settings`` with the other knobs; kept here, next to its only use, as
#: long as that module is someone else's.)
COULOMB_VELOCITY: Final = 1e-2

_N_JOINTS: Final = len(Q_COLUMNS)

#: The effort terms :meth:`RigidBodyPrior.calibrate` can fit:
#: ``friction`` (viscous f_v and Coulomb f_c, with v_c), ``rotor_inertia``, ``offset`` (a
#: constant per joint: a current sensor's zero), ``load_friction`` (mu |tau_rb| tanh(qd /
#: v_c): gear friction grows with the carried torque; mu 0.06-0.07 on the real UR10e's J2,
#: J3, ``usecases/identify.py``), ``links`` (the identifiable combinations of the links'
#: inertial parameters; only with all six efforts as targets).
#: ``friction_shape`` (the Coulomb friction's shape through zero speed, a sum of
#: :math:`c_k \tanh(\dot q / v_k)` at the fixed scales :data:`FRICTION_SHAPE_VELOCITIES`
#: besides the joint's own v_c: MuJoCo's soft frictionloss, a real gear's Stribeck dip and
#: pre-sliding are not one tanh).
#: ``ripple`` (torque ripple locked to the motor angle, :math:`a_{jh} \sin(h G q_j) +
#: b_{jh} \cos(h G q_j)` at the harmonics :data:`RIPPLE_HARMONICS` of the gear ratio
#: :data:`RIPPLE_GEAR_RATIO`: a motor's cogging and a harmonic drive's kinematic error, a
#: function of q that no smooth model of the state reaches).
#: ``gain`` (a factor g_j on the rigid-body torque, ``rigid_body_gain``, where
#: :data:`GAIN_MIN_SHARE` and :data:`GAIN_MIN_VARIATION` allow: a drive gain that is not
#: the unit's scales the whole recorded effort, and the friction's numbers take only the
#: friction's part of it).
CALIBRATION_TERMS: Final = ("friction", "rotor_inertia", "offset", "load_friction", "links",
                            "friction_shape", "ripple", "gain")
#: What ``prior="rigid_body_calibrated"`` fits (:meth:`RigidBodyPrior.calibrate`'s
#: default): all but ``links``. On the real UR10e (``benchmarks/real_ur10e_gp.py``, 6 runs
#: for training, 3 other runs to test) the link corrections left the calibrated physics'
#: held-out RMSE the same to +-0.1 N m per joint (34 combinations fitted) and took 3x the
#: time; the load friction took J2 from 4.5 to 3.9 N m and J3 from 2.2 to 1.9.
#: ``friction_shape``: see :data:`FRICTION_SHAPE_VELOCITIES`. ``ripple`` is not among them:
#: on that UR10e it took J2-J6 down by 0.01-0.05 N m but J1, which shows no ripple, from
#: 3.28 to 3.46 N m (its 24 columns fit part of J1's slow residual, which does not carry
#: over to new runs); on the simulated perturbed unit 1 (its ripple drawn from the real
#: spectrum, ``sim.plant``; noise-free, 5,000 rows of 40 Cartesian trajectories, 10 new
#: ones; one-off 2026-12-18) it took J1 / J2 from 0.27 / 0.51 to 0.13 / 0.39 N m.
#: ``gain``: on the perturbed UR5 unit 1 (drive gains +-17 %; noise-free, 5,000 rows of
#: 40 Cartesian trajectories, 10 new ones; one-off 2026-12-18) it took the calibrated
#: physics' J3 from 0.83 to 0.56 N m (its gain 1.110 for the unit's 1.118); on the nominal
#: robot it changed no joint by more than 0.001 N m (gains 1.000-1.001); on the real
#: UR10e's unseen runs it took J2 / J3 from 4.39 / 1.98 to 4.26 / 1.87 N m (gains 1.010 /
#: 1.021 of the controller's constants), the other joints not fitted.
DEFAULT_CALIBRATION_TERMS: Final = ("friction", "rotor_inertia", "offset", "load_friction",
                                    "friction_shape", "gain")

#: The velocity scales v_k [rad/s] of the ``friction_shape`` term, c_k tanh(qd / v_k) per
#: joint (the joint's own v_c left out: its Coulomb f_c is that column): the candidates of
#: v_c and two slower scales, where a gear's Stribeck region lies. On the nominal UR5 of
#: ``benchmarks/live.py`` (realistic noise, qd from q) 92 % / 78 % of the GP's squared error
#: on J2 / J3 of new trajectories was in rows below 0.01 rad/s, where MuJoCo's
#: soft frictionloss is not one tanh; with the shape the calibrated physics alone (5,000
#: training rows, the noise-free twin of the 20 new trajectories; one-off, 2026-12-18) went
#: from 0.47 / 0.49 to 0.19 / 0.21 N m on J2 / J3. On the real UR10e's held-out runs
#: (``benchmarks/real_ur10e_gp.py``) from 3.75 / 4.53 / 0.96 to 3.28 / 4.39 / 0.89 N m on
#: J1 / J2 / J5, every joint lower.
FRICTION_SHAPE_VELOCITIES: Final = (3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1)

#: The gear ratio whose harmonics the ``ripple`` term fits (joint angle times this is the
#: motor angle): UR's harmonic drives, 101 on every joint of a UR5 and a UR10e (the
#: simulator's ``sim.plant.GEAR_RATIO``, the URDF's rotor-inertia assumption). On the real
#: UR10e's payload-free runs (``benchmarks/real_ur10e_gp.py``, residual of the calibrated
#: physics, fitted on the training runs, judged on the others) the residual's q-locked
#: peaks lie at 101, 202, 808, 1010 and 1212 rad^-1 (J2-J6; none on J1), 0.04-0.88 N m.
RIPPLE_GEAR_RATIO: Final = 101.0
#: Harmonics h of the motor angle the ``ripple`` term fits (two columns each per joint):
#: every one up to 12, which covers the real UR10e's peaks (and the simulated units', drawn
#: from them).
RIPPLE_HARMONICS: Final = tuple(range(1, 13))

#: The ``gain`` term fits a joint's factor on its rigid-body torque only where that torque's
#: rms is at least this fraction of the joint's measured effort's: the shoulder and elbow
#: joints that carry the arm's weight. Elsewhere (the base joint, the wrists, whose
#: rigid-body torques are mostly inertial and a few percent of their friction) the factor
#: trades off against the rotor inertia and friction: on the perturbed unit 1's J6 it came
#: out -54 (noise-free, 5,000 rows of 40 Cartesian trajectories; one-off 2026-12-18).
GAIN_MIN_SHARE: Final = 0.5
#: ... and where that torque's std is at least this fraction of the effort's: a torque that
#: hardly varies in the rows (a wrist holding its own weight still) is a gain or an offset
#: alike (the same unit's J4: its gain came out 0.55 for 0.92, its torque's std 2 % of the
#: effort's; J3's 22 %).
GAIN_MIN_VARIATION: Final = 0.1

#: Relative pivot below which a link combination is not fitted (the column-scaled,
#: projected link columns' pivoted QR): rounding is ~1e-12; 1e-6 also leaves combinations
#: the training motion hardly excites, which would fit noise and not transfer to new motion.
LINK_PIVOT_TOL: Final = 1e-6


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
        coulomb_velocity: v_c [rad/s] of the smoothed Coulomb term (module doc), every
            joint's until :meth:`calibrate` chooses one per joint; 0 gives the URDF
            model's ``sign``.

    :meth:`forward` maps ``x: (*batch, D)`` (physical units, columns
    ``feature_set.inputs``) to ``(*batch, T)`` in the targets' units, float64.
    """

    # The chain's buffers (float64) are ChainDynamics'; these are the prior's own.
    coulomb_velocity: torch.Tensor  # (n,) [rad/s], per joint (0: sign)
    q_index: torch.Tensor  # (n,) long, positions of q_1.. in x
    qd_index: torch.Tensor
    qdd_index: torch.Tensor
    target_index: torch.Tensor  # (T,) long, into cat(effort (6), wrench (6))
    effort_offset: torch.Tensor  # (n,) [N m], calibrated constant per joint (0: the URDF)
    rigid_body_gain: torch.Tensor  # (n,) the rigid-body torque's factor per joint (1: the URDF)
    load_friction: torch.Tensor  # (n,) mu, Coulomb friction per N m carried (0: the URDF)
    friction_shape: torch.Tensor  # (n, K) [N m], c_k of tanh(qd / v_k) (0: the URDF)
    friction_shape_velocity: torch.Tensor  # (K,) [rad/s], the v_k
    ripple: torch.Tensor  # (n, H, 2) [N m], (a, b) of sin / cos(w_h q) (0: the URDF)
    ripple_frequency: torch.Tensor  # (H,) [1/rad], the w_h = h x gear ratio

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
                             torch.full((_N_JOINTS,), float(coulomb_velocity),
                                        dtype=torch.float64))
        self.register_buffer("effort_offset", torch.zeros(_N_JOINTS, dtype=torch.float64))
        self.register_buffer("rigid_body_gain", torch.ones(_N_JOINTS, dtype=torch.float64))
        self.register_buffer("load_friction", torch.zeros(_N_JOINTS, dtype=torch.float64))
        self.register_buffer("friction_shape", torch.zeros(
            _N_JOINTS, len(FRICTION_SHAPE_VELOCITIES), dtype=torch.float64))
        self.register_buffer("friction_shape_velocity", torch.tensor(
            FRICTION_SHAPE_VELOCITIES, dtype=torch.float64))
        self.register_buffer("ripple", torch.zeros(
            _N_JOINTS, len(RIPPLE_HARMONICS), 2, dtype=torch.float64))
        self.register_buffer("ripple_frequency", RIPPLE_GEAR_RATIO * torch.tensor(
            RIPPLE_HARMONICS, dtype=torch.float64))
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
        self.effort_offset.zero_()
        self.rigid_body_gain.fill_(1.0)
        self.load_friction.zero_()
        self.friction_shape.zero_()
        self.ripple.zero_()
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
            effort = self._efforts(chain, q, qd, qdd)
        if self._needs_wrench:
            wrench = predict_wrench(self.phi_gripper, *self.mf_motion(chain), q.new_zeros(3))
        return effort, wrench

    def _efforts(self, chain: ChainState, q: torch.Tensor, qd: torch.Tensor,
                 qdd: torch.Tensor) -> torch.Tensor:
        """The motor torques ``(B, n)`` of the module doc's effort model at ``chain``."""
        tau_rb = self.chain_torques(chain)
        return (self.rigid_body_gain * tau_rb + self.rotor_inertia * qdd + self.damping * qd
                + (self.friction + self.load_friction * tau_rb.abs())
                * coulomb_term(qd, self.coulomb_velocity)
                + self.effort_offset + self.shape_torque(qd) + self.ripple_torque(q))

    def shape_torque(self, qd: torch.Tensor) -> torch.Tensor:
        r"""The ``friction_shape`` term :math:`\sum_k c_{jk} \tanh(\dot q_j / v_k)`,
        ``(B, n)`` [N m] of ``qd: (B, n)``."""
        return (torch.tanh(qd.unsqueeze(-1) / self.friction_shape_velocity)
                * self.friction_shape).sum(-1)

    def ripple_torque(self, q: torch.Tensor) -> torch.Tensor:
        r"""The ``ripple`` term :math:`\sum_h a_{jh} \sin(w_h q_j) + b_{jh} \cos(w_h q_j)`,
        ``(B, n)`` [N m] of ``q: (B, n)``; zeros without evaluating the harmonics while
        no coefficient is set (the default: ``ripple`` is an opt-in term)."""
        if not bool(self.ripple.any()):
            return torch.zeros_like(q)
        angle = q.unsqueeze(-1) * self.ripple_frequency
        return (torch.sin(angle) * self.ripple[..., 0]
                + torch.cos(angle) * self.ripple[..., 1]).sum(-1)

    def _load_from_state_dict(self, state_dict: dict[str, torch.Tensor], prefix: str,
                              *args: object, **kwargs: object) -> None:
        # a prior saved before the offset and load friction existed had neither: zeros
        for name in ("effort_offset", "load_friction"):
            state_dict.setdefault(prefix + name, torch.zeros(_N_JOINTS, dtype=torch.float64))
        # nor the friction's shape (its scales: this version's)
        state_dict.setdefault(prefix + "friction_shape", torch.zeros_like(self.friction_shape))
        state_dict.setdefault(prefix + "friction_shape_velocity",
                              self.friction_shape_velocity.clone())
        # nor the rigid-body torque's gain
        state_dict.setdefault(prefix + "rigid_body_gain",
                              torch.ones(_N_JOINTS, dtype=torch.float64))
        # nor the ripple (its frequencies: this version's)
        state_dict.setdefault(prefix + "ripple", torch.zeros_like(self.ripple))
        state_dict.setdefault(prefix + "ripple_frequency", self.ripple_frequency.clone())
        # one v_c for all joints before it was chosen per joint: every joint's
        vc = state_dict.get(prefix + "coulomb_velocity")
        if vc is not None and vc.dim() == 0:
            state_dict[prefix + "coulomb_velocity"] = vc.expand(_N_JOINTS).clone()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def calibrate(self, x: torch.Tensor, y: torch.Tensor, *,
                  terms: tuple[str, ...] | list[str] = DEFAULT_CALIBRATION_TERMS
                  ) -> dict[str, object]:
        r"""Fit the prior's unit-specific numbers to training rows (``prior=
        "rigid_body_calibrated"``), by linear least squares.

        - Efforts: the ``terms`` of :data:`CALIBRATION_TERMS` (default
          :data:`DEFAULT_CALIBRATION_TERMS`) for each joint with an effort target
          (``links`` only when all six are), of

          .. math:: y_j - g_j \tau_{rb,j} = f_{c,j} t_j + f_{v,j} \dot q_j + I_{r,j} \ddot q_j
                    + o_j + \mu_j |\tau_{rb,j}| t_j + L_j \delta
                    + \textstyle\sum_k c_{jk} \tanh(\dot q_j / v_k)
                    + \textstyle\sum_h a_{jh} \sin(w_h q_j) + b_{jh} \cos(w_h q_j),
                    \quad t_j = \tanh(\dot q_j / v_{c,j})

          with each joint's :math:`v_{c,j}` the candidate of
          :data:`COULOMB_VELOCITY_CANDIDATES` that leaves that joint the smallest residual
          (with ``links``, which couple the joints, one for all: the smallest product of
          the joints' residual rms), chosen with one tanh (the shape's sum and the ripple
          left out); with ``friction_shape`` or ``ripple`` everything is then fitted again
          at those v_c with the shape's scales :data:`FRICTION_SHAPE_VELOCITIES` other than
          v_{c,j} and the ripple's frequencies ``ripple_frequency`` beside them. With
          ``gain`` the g_j of the joints that :data:`GAIN_MIN_SHARE` and
          :data:`GAIN_MIN_VARIATION` allow is fitted too (its column on the right-hand
          side; the others keep theirs, 1 unless set). The
          columns f_c, f_v, c_jk, a_jh and b_jh carry a weak prior (their values before, or
          0, each with the std of the joint's measured effort): only where the rows cannot
          tell them apart does it decide. Measured on the realistic-noise nominal UR5 of
          ``benchmarks/live.py`` (the calibrated physics alone on new trajectories, J1-3):
          2.24 / 1.87 / 1.11 N m against 2.78 / 2.41 / 1.76 with one v_c for all, which
          the joint weights had made a tie broken by rounding. Each joint's
          rows are weighted by its residual's rms (two passes); columns are scaled to unit
          norm and solved by SVD. The links' corrections :math:`\delta` are those of the
          combinations the rows identify (pivoted QR of the link columns with the joint
          terms projected out, :data:`LINK_PIVOT_TOL`), added to ``phi_links``; the
          :math:`|\tau_{rb}|` of the load friction is the nominal links', refitted once
          with the corrected ones. A unit's friction differs from its datasheet's by tens
          of percent (the perturbed plant's 0.7-1.5x), and MuJoCo's soft Coulomb friction
          has no single v_c; a real arm's links, gears and current sensors are not its
          URDF's either.
        - Wrench (all six columns targets): the gripper's 10 inertial parameters (of the
          wrench physics only; the efforts' links keep the URDF's gripper) with six
          constant offsets (which are not kept: the GP's constant mean takes them), by
          :func:`~torch_payload.rigid_body.identification.identify` (a unit's gripper
          differs from its datasheet by a few percent).

        Args:
            x: ``(N, D)`` training inputs (physical units, ``feature_set.inputs``).
            y: ``(N, T)`` training targets.
            terms: the effort terms to fit (the others keep their values: the URDF's, or
                zero for ``offset`` and ``load_friction``).

        Returns:
            what changed (also kept in :attr:`calibration`): per joint ``friction``,
            ``damping``, ``rotor_inertia``, ``effort_offset``, ``rigid_body_gain``,
            ``load_friction``, ``friction_shape`` (per joint, the c_k of
            ``friction_shape_velocity``),
            ``ripple`` (per joint and harmonic, the (a, b) of ``ripple_frequency``), the chosen
            ``coulomb_velocity`` (``before`` and ``after``), ``terms``, the fitted
            ``link_parameters`` (``link.<phi name>`` of :attr:`link_names`) with their
            ``link_delta``, the joints whose gain was fitted (``gain_joints``, with
            ``gain``), the training ``residual_rms`` per joint, and the
            ``phi_gripper``, each before and after.

        Raises:
            ValueError: bad shapes, too few rows, unknown terms, or only some of the wrench
                columns among the targets.
        """
        from torch_payload.rigid_body.identification import identify

        self._check_built()
        fs = self.feature_set
        check_shape("x", x, (fs.input_dim,))
        check_shape("y", y, (fs.num_tasks,))
        if x.shape[0] != y.shape[0] or x.shape[0] < 20:
            raise ValueError(f"x, y: expected the same number of rows, at least 20, got "
                             f"{x.shape[0]} and {y.shape[0]}")
        if unknown := sorted(set(terms) - set(CALIBRATION_TERMS)):
            raise ValueError(f"terms: unknown {unknown}; expected some of {CALIBRATION_TERMS}")
        terms = tuple(dict.fromkeys(terms))  # a term named twice is fitted once
        x = x.to(torch.float64)
        y = y.to(torch.float64)
        q, qd, qdd = x[:, self.q_index], x[:, self.qd_index], x[:, self.qdd_index]
        out: dict[str, object] = {}
        targets = list(fs.targets)
        joints = [j for j, c in enumerate(EFFORT_COLUMNS) if c in targets]
        chain = self.chain_state(q, qd, qdd)
        if joints:
            names = ("friction", "damping", "rotor_inertia", "effort_offset", "rigid_body_gain",
                     "load_friction",
                     "friction_shape", "ripple")
            before = {k: getattr(self, k).tolist() for k in names}
            before["coulomb_velocity"] = self.coulomb_velocity.tolist()
            ycols = torch.stack([y[:, targets.index(EFFORT_COLUMNS[j])] for j in joints], -1)
            out.update(self._calibrate_efforts(chain, q, qd, qdd, ycols, joints, tuple(terms)))
            out["effort_joints"] = [j + 1 for j in joints]
            out["terms"] = list(terms)
            out["before"] = before
            after = {k: getattr(self, k).tolist() for k in names}
            after["coulomb_velocity"] = self.coulomb_velocity.tolist()
            out["after"] = after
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

    @property
    def link_names(self) -> tuple[str, ...]:
        """Names of :meth:`~torch_payload.kinematics.ChainDynamics.link_regressor`'s
        columns: ``link<l>.<phi name>``, l = 1..n (the child link of joint l)."""
        return tuple(f"link{j + 1}.{p}" for j in range(self.n_joints) for p in PHI_NAMES)

    def _calibrate_efforts(self, chain: ChainState, q: torch.Tensor, qd: torch.Tensor,
                           qdd: torch.Tensor,
                           ycols: torch.Tensor, joints: list[int], terms: tuple[str, ...]
                           ) -> dict[str, object]:
        """The effort part of :meth:`calibrate`: sets the buffers, returns the link fit and
        the training residual (``ycols: (N, len(joints))``).

        Two stages: each joint's v_c is chosen with one tanh for its Coulomb friction (the
        candidates' fits, the ripple left out); with ``friction_shape`` or ``ripple`` all
        the terms are then fitted again at those v_c with the shape's other scales and the
        ripple's columns beside them (so that a friction that is one tanh comes back as
        one, its shape coefficients zero)."""
        n = self.n_joints
        L = (self.link_regressor(q, qd, qdd) if "links" in terms and len(joints) == n
             else None)  # (N, n, 10 n)
        phi0 = self.phi_links.clone()
        names = [name for term in terms for name in _TERM_BUFFERS.get(term, ())]
        keep: list[int] | None = None
        k = len(joints)
        if "friction_shape" in terms:
            self.friction_shape.zero_()  # fitted again below, beside the other terms
        if "ripple" in terms:
            self.ripple.zero_()
        y_rms = ycols.square().mean(0).sqrt()
        # the gain only where the rigid-body torque is much of the joint's effort (elsewhere
        # it trades off against the rotor inertia and friction: GAIN_MIN_SHARE)
        # the links' rigid-body torque: without their corrections the same in every fit
        tau_urdf = self.chain_torques(chain)
        tau_links = tau_urdf if L is None else None
        gain_mask = torch.zeros(n, dtype=torch.float64)
        if "gain" in terms:
            tau0 = tau_urdf[:, joints]
            share = tau0.square().mean(0).sqrt() / y_rms
            varies = tau0.std(0) / ycols.std(0).clamp_min(1e-12)
            gain_mask[[j for i, j in enumerate(joints) if float(share[i]) >= GAIN_MIN_SHARE
                       and float(varies[i]) >= GAIN_MIN_VARIATION]] = 1

        def fit(shape: torch.Tensor, extra: list[torch.Tensor]
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            """The solution, each joint's residual rms and the corrected links, for the
            Coulomb shape ``shape: (N, n)`` and ``extra`` columns ``(N, n)`` each."""
            nonlocal keep
            self.phi_links.copy_(phi0)
            passes = 2 if L is not None and "load_friction" in terms else 1
            for _ in range(passes):  # the load friction's |tau_rb| with the corrected links
                tau_rb = self.chain_torques(chain) if tau_links is None else tau_links
                cols = {"friction": shape, "damping": qd, "rotor_inertia": qdd,
                        "effort_offset": torch.ones_like(qd),
                        "load_friction": tau_rb.abs() * shape}
                # the terms not fitted keep their values, on the measured side
                fixed = self.shape_torque(qd) + self.ripple_torque(q)
                if "rigid_body_gain" in names:  # a joint left out keeps its gain
                    cols["rigid_body_gain"] = tau_rb * gain_mask
                    fixed = fixed + self.rigid_body_gain * tau_rb * (1 - gain_mask)
                else:
                    cols["rigid_body_gain"] = tau_rb
                for name, col in cols.items():
                    if name not in names:
                        fixed = fixed + getattr(self, name) * col
                A = _joint_blocks([cols[nm][:, joints] for nm in names]
                                  + [c[:, joints] for c in extra])  # (N, k, k p)
                r = ycols - fixed[:, joints]
                if L is not None:
                    # the full correction from the URDF's links, on the identifiable columns
                    r = r + (L @ (self.phi_links - phi0).reshape(-1))
                    if keep is None:
                        keep = _identifiable(A, L, LINK_PIVOT_TOL)
                    A = torch.cat((A, L[..., keep]), -1)
                sol, rms = _weighted_lstsq(A, r, _friction_prior(
                    A.shape[-1], k, names, len(extra), self.friction[joints],
                    self.damping[joints], y_rms),
                    joint_of=None if L is not None else torch.arange(A.shape[-1]) % k)
                if L is not None:
                    assert keep is not None
                    delta = torch.zeros(10 * n, dtype=torch.float64)
                    delta[keep] = sol[A.shape[-1] - len(keep):].nan_to_num(0.0)
                    self.phi_links.copy_(phi0 + delta.reshape(n, 10))
            return sol, rms, self.phi_links.clone()

        # per candidate: the solution, each joint's residual rms and the corrected links
        fits = [(vc, *fit(torch.tanh(qd / vc), [])) for vc in COULOMB_VELOCITY_CANDIDATES]
        if L is None:
            # joints apart (each joint's columns are its own): each its best v_c, the one
            # whose fit leaves that joint the smallest residual (MuJoCo's soft friction and a
            # real gear differ per joint: one v_c for all cost 0.5 N m on J1-2, live.py)
            rms_by_fit = torch.stack([f[2] for f in fits])  # (candidates, k)
            pick = rms_by_fit.argmin(0).tolist()
            sol = torch.stack([fits[pick[i]][1].reshape(-1, k)[:, i] for i in range(k)], 1
                              ).reshape(-1)
            phi = phi0
            vcs = [fits[pick[i]][0] for i in range(k)]
        else:
            # the links couple the joints: one v_c, the smallest product of the joints'
            # residual rms (scale-free: a wrist's N m count as much as a shoulder's)
            best = min(fits, key=lambda f: float(f[2].log().sum()))
            _, sol, _, phi = best
            vcs = [best[0]] * k
        c_f = names.index("friction") if "friction" in names else None
        vc_rows = self.coulomb_velocity.clone()
        for i, j in enumerate(joints):
            if c_f is not None and not bool(torch.isfinite(sol[c_f * k + i])):
                continue  # the joint's Coulomb shape is not in the rows: its v_c is kept
            vc_rows[j] = vcs[i]
        shape_sol = ripple_sol = None
        if "friction_shape" in terms or "ripple" in terms:
            extra: list[torch.Tensor] = []
            vk = self.friction_shape_velocity
            if "friction_shape" in terms:
                # the shape's scales beside each joint's own v_c (that column is its f_c)
                mine = torch.isclose(vk[None, :], vc_rows[:, None], rtol=1e-9, atol=0.0)
                extra += [torch.where(mine[:, c], 0.0, torch.tanh(qd / vk[c]))
                          for c in range(len(vk))]
            n_shape = len(extra)
            if "ripple" in terms:
                angle = q.unsqueeze(-1) * self.ripple_frequency  # (N, n, H)
                extra += [f(angle[..., h]) for h in range(angle.shape[-1])
                          for f in (torch.sin, torch.cos)]
            sol, _, phi = fit(coulomb_term(qd, vc_rows), extra)
            start = len(names) * k
            if n_shape:
                shape_sol = sol[start:start + n_shape * k].reshape(n_shape, k)
            if len(extra) > n_shape:
                ripple_sol = sol[start + n_shape * k:start + len(extra) * k].reshape(
                    -1, 2, k)  # (H, 2, k)
        self.phi_links.copy_(phi)
        self.coulomb_velocity.copy_(vc_rows)
        for c, name in enumerate(names):
            buf = getattr(self, name)
            for i, j in enumerate(joints):
                if bool(torch.isfinite(sol[c * k + i])):  # NaN: not in the rows, kept
                    buf[j] = sol[c * k + i]
        if shape_sol is not None:
            for i, j in enumerate(joints):  # NaN: that scale is the joint's v_c, or not moved
                self.friction_shape[j] = shape_sol[:, i].nan_to_num(0.0)
        if ripple_sol is not None:
            for i, j in enumerate(joints):  # NaN: the joint did not move
                self.ripple[j] = ripple_sol[..., i].nan_to_num(0.0)
        out: dict[str, object] = {}
        if "gain" in terms:
            out["gain_joints"] = [j + 1 for j in range(n) if gain_mask[j] > 0]
        if L is not None and keep is not None:
            dphi = (phi - phi0).reshape(-1)
            out["link_parameters"] = [self.link_names[i] for i in keep]
            out["link_delta"] = [float(dphi[i]) for i in keep]
        model = self._efforts(chain, q, qd, qdd)
        out["residual_rms"] = (ycols - model[:, joints]).square().mean(0).sqrt().tolist()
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


#: A calibration column whose norm is below this fraction of the largest column's is taken
#: as zero (not in the rows): float64 rounding of sums of O(1) terms is ~1e-16 relative.
ZERO_COLUMN_RTOL: Final = 1e-12

#: The buffers (per joint) each calibration term fits, in the design matrix's order.
_TERM_BUFFERS: Final[dict[str, tuple[str, ...]]] = {
    "friction": ("friction", "damping"), "rotor_inertia": ("rotor_inertia",),
    "offset": ("effort_offset",), "load_friction": ("load_friction",),
    "gain": ("rigid_body_gain",),
}


def _friction_prior(p: int, k: int, names: list[str], n_extra: int, friction: torch.Tensor,
                    damping: torch.Tensor, y_rms: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """The weak prior of :func:`_weighted_lstsq` on a calibration's design (``p`` columns,
    ``k`` joints, the terms ``names`` then ``n_extra`` extra columns: the friction shape's
    scales and the ripple's sines and cosines): f_c and f_v about their values before, the
    extra columns' coefficients about 0, each with the std of that joint's measured effort
    (``y_rms``; f_v's per rad/s: no friction or ripple of a joint is larger than its whole
    effort, scale-free, a wrist's N m and a shoulder's alike); other columns free."""
    mean = torch.zeros(p, dtype=torch.float64)
    std = torch.full((p,), float("inf"), dtype=torch.float64)
    s = y_rms.clamp_min(1e-6)
    for name, before in (("friction", friction), ("damping", damping)):
        if name in names:
            c = names.index(name)
            mean[c * k:(c + 1) * k] = before
            std[c * k:(c + 1) * k] = s
    start = len(names) * k
    for c in range(n_extra):
        std[start + c * k:start + (c + 1) * k] = s
    return mean, std


def _joint_blocks(columns: list[torch.Tensor]) -> torch.Tensor:
    """Per-joint columns ``(N, k)`` each as a block-diagonal design ``(N, k, k p)``: column
    ``c k + i`` is term ``c`` of joint ``i``, non-zero in row ``i`` only."""
    if not columns:
        raise ValueError("terms: expected at least one effort term to fit, got none")
    N, k = columns[0].shape
    A = columns[0].new_zeros(N, k, k * len(columns))
    idx = torch.arange(k)
    for c, col in enumerate(columns):
        A[:, idx, c * k + idx] = col
    return A


def _identifiable(A: torch.Tensor, L: torch.Tensor, tol: float) -> list[int]:
    """Columns of ``L: (N, n, P)`` independent of ``A: (N, n, p)`` and of each other (pivoted
    QR of the unit-norm link columns with ``A``'s span projected out), sorted."""
    import scipy.linalg

    a = A.reshape(-1, A.shape[-1])
    a = a / a.norm(dim=0).clamp_min(1e-300)
    lf = L.reshape(-1, L.shape[-1])
    norms = lf.norm(dim=0)
    live = torch.nonzero(norms > 1e-12 * norms.max().clamp_min(1e-300))[:, 0]
    lf = lf[:, live] / norms[live]
    Q, _ = torch.linalg.qr(a)
    lf = lf - Q @ (Q.T @ lf)
    _, R, piv = scipy.linalg.qr(lf.numpy(), mode="economic", pivoting=True)
    d = abs(R.diagonal())
    if d.size == 0 or d[0] <= 0:
        return []
    rank = int((d > tol * d[0]).sum())
    return sorted(int(live[i]) for i in piv[:rank])


def _weighted_lstsq(A: torch.Tensor, r: torch.Tensor,
                    prior: tuple[torch.Tensor, torch.Tensor] | None = None, *,
                    joint_of: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Least squares of ``r: (N, k)`` on ``A: (N, k, p)``, each joint's rows weighted by its
    residual's rms (two passes: the joints' efforts differ by 100x on a UR); columns scaled
    to unit norm, SVD with a relative cut-off. Returns the solution ``(p,)`` and each
    joint's residual rms ``(k,)`` (what the v_c candidates are compared by; the weighted
    sum of squares is not: the weights make it N k for every candidate).

    A column that is numerically zero (norm below :data:`ZERO_COLUMN_RTOL` of the largest):
    the rows say nothing of its term, e.g. the velocity terms of a joint that never moved
    (its qd from q exactly 0). Its solution is NaN (the caller keeps the value it had);
    scaling it to unit norm would have turned the solver's rounding into a coefficient of
    1e287.

    ``prior``: ``(mean, std)`` per column (``std`` inf: none), one pseudo-row
    :math:`(x_c - m_c) / s_c` each beside the weighted rows (whose squares sum to about
    N k): a weak ridge that only bites where the rows cannot tell columns apart (a joint
    that hardly moves has every ``tanh(qd / v)`` in its linear range, collinear with qd:
    without it a perturbed unit's wrist came out with cancelling coefficients of 1e7).

    ``joint_of``: ``(p,)`` the joint (row) each column acts on, for a block-diagonal design
    (every column non-zero in one joint's rows only, :func:`_joint_blocks`): each joint is
    then solved on its own, the same least squares (its rows, its columns, its prior rows)
    at a 36th of the work on a UR's six joints (the SVD's cut-off relative to each joint's
    own block)."""
    norms = A.reshape(-1, A.shape[-1]).norm(dim=0)
    live = norms > ZERO_COLUMN_RTOL * norms.max().clamp_min(1e-300)
    sol = torch.full((A.shape[-1],), float("nan"), dtype=A.dtype)
    if joint_of is None:
        sol[live], rms = _two_pass_lstsq(A[..., live], r, prior, live)
        return sol, rms
    rms = torch.zeros(r.shape[1], dtype=r.dtype)
    for i in range(r.shape[1]):
        cols = live & (joint_of == i)
        if not bool(cols.any()):
            rms[i] = r[:, i].square().mean().sqrt()
            continue
        part, rms[i:i + 1] = _two_pass_lstsq(A[:, i:i + 1][..., cols], r[:, i:i + 1], prior,
                                             cols)
        sol[cols] = part
    return sol, rms


def _two_pass_lstsq(Al: torch.Tensor, r: torch.Tensor,
                    prior: tuple[torch.Tensor, torch.Tensor] | None, live: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`_weighted_lstsq` on the live columns ``Al: (N, k, p_live)`` (``live`` picks
    them out of the prior's): the solution ``(p_live,)`` and each row kind's rms ``(k,)``."""
    w = torch.ones(r.shape[1], dtype=r.dtype)
    rows_p: torch.Tensor | None = None
    if prior is not None:
        mean, std = prior[0][live], prior[1][live]
        pen = torch.isfinite(std)
        rows_p = torch.zeros(int(pen.sum()), int(live.sum()), dtype=Al.dtype)
        rows_p[torch.arange(len(rows_p)), torch.nonzero(pen)[:, 0]] = 1.0 / std[pen]
        target_p = (mean[pen] / std[pen]).reshape(-1, 1)
    sol = torch.zeros(Al.shape[-1], dtype=Al.dtype)
    for _ in range(2):
        Aw = (Al * w[None, :, None]).reshape(-1, Al.shape[-1])
        rw = (r * w).reshape(-1, 1)
        if rows_p is not None:
            Aw, rw = torch.cat((Aw, rows_p)), torch.cat((rw, target_p))
        scale = Aw.norm(dim=0).clamp_min(1e-300)
        sol = torch.linalg.lstsq(Aw / scale, rw, rcond=1e-10,
                                 driver="gelsd").solution[:, 0] / scale
        res = r - Al @ sol
        rms = res.square().mean(0).sqrt()
        w = 1.0 / rms.clamp_min(1e-12)
    return sol, rms
