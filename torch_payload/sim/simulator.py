"""Execute planned joint trajectories in MuJoCo and record the sensor signals.

The controller is a computed-torque feed-forward on the *nominal, gripper-only* model (the
robot does not know what it holds) plus joint PD, the PD part running inside MuJoCo's step
as actuators. The feed-forward is computed by ``mj_inverse`` on a copy of the nominal model
without Coulomb friction, at the recording rate, interpolated linearly to the physics steps,
plus a smooth Coulomb-friction compensation. With all controls precomputed, each trajectory
is one ``mujoco.rollout`` call: no Python per physics step.

What one physics step of index k gives, with MuJoCo's timing (``sensordata`` and ``qacc``
belong to the state *before* the step): q_k, qd_k, effort_k (``jointactuatorfrc``),
wrench_k (force/torque sensor) and qdd_k = (qd_{k+1} - qd_k) / h, exact with the explicit
Euler integrator (see :mod:`torch_payload.sim.model`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from torch_payload.constants import PHYSICS_RATE_HZ, RECORD_RATE_HZ
from torch_payload.sim.model import ControllerGains, build_model
from torch_payload.sim.payload import PayloadSpec
from torch_payload.sim.plant import PlantParameters
from torch_payload.sim.robot import RobotDescription
from torch_payload.sim.trajectories import Trajectory

__all__ = ["Recording", "Simulator", "check_rates"]

#: Velocity scale of the smooth Coulomb compensation tanh(qd / eps) [rad/s]: below ~1 deg/s
#: the controller stops compensating, as real friction feed-forward does to avoid chatter.
FRICTION_SMOOTHING = 0.02


def check_rates(physics_rate_hz: float, record_rate_hz: float) -> int:
    """The number of physics steps per recorded sample; ``ValueError`` naming ``--rate``
    unless the recording rate is positive and divides the physics rate."""
    if not 0 < record_rate_hz <= physics_rate_hz:
        raise ValueError(f"--rate: expected 0 < rate <= the physics rate "
                         f"{physics_rate_hz:g} Hz, got {record_rate_hz:g} Hz")
    ratio = physics_rate_hz / record_rate_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(f"--rate: expected a divisor of the physics rate "
                         f"{physics_rate_hz:g} Hz, got {record_rate_hz:g} Hz")
    return round(ratio)


@dataclass
class Recording:
    """One executed trajectory at the recording rate, noise-free.

    Arrays are (n, 6) except ``t`` (n,) [s], time since the start of the trajectory.
    ``q_ref`` is the planned position, kept to measure tracking.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    effort: np.ndarray
    wrench: np.ndarray
    q_ref: np.ndarray
    physics_steps: int


class Simulator:
    """The plant (robot + gripper + payload) and its controller.

    Args:
        robot: the nominal description; also the plant's (a perturbed plant is separate).
        payload: what the gripper holds.
        physics_rate_hz: MuJoCo's step rate; ``record_rate_hz`` must divide it.
    """

    def __init__(
        self,
        robot: RobotDescription,
        payload: PayloadSpec | None = None,
        *,
        physics_rate_hz: float = PHYSICS_RATE_HZ,
        record_rate_hz: float = RECORD_RATE_HZ,
        gains: ControllerGains | None = None,
        plant: PlantParameters | None = None,
    ) -> None:
        ratio = check_rates(physics_rate_hz, record_rate_hz)
        self.gains = gains or ControllerGains()
        self.unit = plant or PlantParameters()
        self.plant = build_model(robot, payload, physics_rate_hz=physics_rate_hz,
                                 gains=self.gains, plant=self.unit)
        self.nominal = build_model(robot, None, physics_rate_hz=physics_rate_hz,
                                   gains=self.gains, friction=False, floor=False)
        self.decimation = ratio
        self.record_rate_hz = record_rate_hz
        self._data = mujoco.MjData(self.plant.model)
        self._ndata = mujoco.MjData(self.nominal.model)
        m = self.plant.model
        sig = mujoco.mjtState
        self._nstate = mujoco.mj_stateSize(m, sig.mjSTATE_FULLPHYSICS)
        self._qpos_at = mujoco.mj_stateSize(m, sig.mjSTATE_TIME)
        self._qvel_at = mujoco.mj_stateSize(m, sig.mjSTATE_TIME | sig.mjSTATE_QPOS)
        self._coulomb = robot.array("friction")  # the controller knows the nominal values
        self._kv = np.asarray(self.gains.kv)
        self._rated = robot.array("effort")
        # link_torques()'s model: the plant without constraints (frictionloss, limits)
        self._link_model: mujoco.MjModel | None = None
        self._link_data: mujoco.MjData | None = None

    @property
    def timestep(self) -> float:
        return self.plant.timestep

    def feedforward(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Inverse dynamics of the nominal gripper-only model, (n, 6) [N m].

        Includes rotor inertia and viscous damping; Coulomb friction is compensated
        separately (smoothly) by :meth:`controls`.
        """
        m, d = self.nominal.model, self._ndata
        if not np.array_equal(self.nominal.joint_qpos, np.arange(m.nq)):
            raise RuntimeError("the nominal model must hold only the arm's joints, in order")
        out = np.empty_like(q)
        inverse, qpos, qvel, qacc, frc = mujoco.mj_inverse, d.qpos, d.qvel, d.qacc, d.qfrc_inverse
        for i in range(len(q)):
            qpos[:], qvel[:], qacc[:] = q[i], qd[i], qdd[i]
            inverse(m, d)
            out[i] = frc
        return out

    def link_torques(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """The torque the links load each joint's gear with along a pass, (nstep, 6) [N m]
        at the steps 0..nstep-1 of ``qpos``, ``qvel`` (nstep + 1, 6): the plant's rigid-body
        inverse dynamics (links, gripper, payload), without the joint's own rotor inertia,
        damping and friction, which act on the motor's side of the load. Evaluated at the
        recording's steps (the acceleration of the Euler step, exact) and interpolated
        linearly to the physics steps, as the feed-forward is."""
        m = self.plant.model
        if self._link_model is None:
            self._link_model = copy.deepcopy(m)
            self._link_model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
            self._link_data = mujoco.MjData(self._link_model)
        lm, d = self._link_model, self._link_data
        assert d is not None
        idx = self.plant.joint_qpos
        nstep = len(qpos) - 1
        h = self.timestep
        coarse = np.unique(np.r_[np.arange(0, nstep, self.decimation), nstep - 1])
        out = np.empty((len(coarse), len(idx)))
        for i, k in enumerate(coarse):
            d.qpos[idx], d.qvel[idx] = qpos[k], qvel[k]
            d.qacc[idx] = (qvel[k + 1] - qvel[k]) / h
            mujoco.mj_inverse(lm, d)
            out[i] = d.qfrc_inverse[idx]
        # qfrc_inverse = M qacc + bias - passive, with the rotor inertia in M and the passive
        # force -damping qd: both taken back out
        acc = (qvel[coarse + 1] - qvel[coarse]) / h
        out -= (np.asarray(lm.dof_armature)[idx] * acc
                + np.asarray(lm.dof_damping)[idx] * qvel[coarse])
        steps = np.arange(nstep)
        return np.stack([np.interp(steps, coarse, out[:, j]) for j in range(len(idx))], 1)

    def controls(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        """Per-step actuator controls (nstep, 12) and the planned q_ref (nstep, 6)."""
        h = self.timestep
        nstep = int(np.ceil(traj.duration / h)) + 1
        t = np.arange(nstep) * h
        q, qd, _qdd = traj.evaluate(t)
        coarse = np.arange(0, nstep + self.decimation, self.decimation)
        coarse = coarse[coarse < nstep + self.decimation]
        tc = np.minimum(coarse, nstep - 1) * h
        ff_c = self.feedforward(*traj.evaluate(tc))
        ff = np.stack([np.interp(t, tc, ff_c[:, j]) for j in range(ff_c.shape[1])], 1)
        ff += self._coulomb * np.tanh(qd / FRICTION_SMOOTHING)
        ctrl = np.concatenate((ff + self._kv * qd, q), 1)
        return ctrl, q

    def _rollout(self, s0: np.ndarray, control: np.ndarray, spec: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """qpos and qvel of the arm at steps 0..nstep (nstep + 1, 6) and sensordata."""
        m = self.plant.model
        state, sensor = rollout.rollout(m, self._data, s0[None], control[None],
                                        control_spec=spec)
        state, sensor = state[0], sensor[0]
        idx = self.plant.joint_qpos
        qpos = np.vstack((s0[None, self._qpos_at:self._qpos_at + m.nq],
                          state[:, self._qpos_at:self._qpos_at + m.nq]))[:, idx]
        qvel = np.vstack((s0[None, self._qvel_at:self._qvel_at + m.nv],
                          state[:, self._qvel_at:self._qvel_at + m.nv]))[:, idx]
        return qpos, qvel, sensor

    def run(self, traj: Trajectory) -> Recording:
        """Execute ``traj`` from rest at its start and record it at the recording rate.

        On a perturbed plant, the Stribeck friction, the torque ripple and the
        load-dependent friction (functions of the joint state and, the last, of the links'
        load torque, :meth:`link_torques`, that MuJoCo's joints do not model) act as
        applied joint torques,
        evaluated along a first pass of the same trajectory (one fixed-point iteration:
        the tracking controller keeps the two passes' states within milliradians), and
        the recorded effort is the motor's current reading, ``torque_gain * torque``,
        ``effort_delay_s`` late (:meth:`~torch_payload.sim.plant.PlantParameters.
        recorded_effort`).
        """
        m, d = self.plant.model, self._data
        ctrl, q_ref = self.controls(traj)
        nstep = len(ctrl)
        mujoco.mj_resetData(m, d)
        d.qpos[self.plant.joint_qpos] = q_ref[0]
        mujoco.mj_forward(m, d)
        s0 = np.empty(self._nstate)
        mujoco.mj_getState(m, d, s0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        sig = mujoco.mjtState
        qpos, qvel, sensor = self._rollout(s0, ctrl, int(sig.mjSTATE_CTRL))
        if self.unit.has_joint_disturbance:
            coulomb = np.asarray(m.dof_frictionloss)[self.plant.joint_qpos]
            carried = (self.link_torques(qpos, qvel) if any(self.unit.load_friction)
                       else None)
            dist = self.unit.joint_disturbance(qpos[:-1], qvel[:-1], coulomb, self._rated,
                                               carried)
            applied = np.zeros((nstep, m.nv))
            applied[:, self.plant.joint_qpos] = dist
            qpos, qvel, sensor = self._rollout(
                s0, np.concatenate((ctrl, applied), 1),
                int(sig.mjSTATE_CTRL | sig.mjSTATE_QFRC_APPLIED))
        k = np.arange(0, nstep, self.decimation)
        qdd = (qvel[k + 1] - qvel[k]) / self.timestep
        effort = self.unit.recorded_effort(k * self.timestep, np.arange(nstep) * self.timestep,
                                           sensor[:, self.plant.effort_slice])
        return Recording(
            t=k * self.timestep, q=qpos[k], qd=qvel[k], qdd=qdd,
            effort=effort, wrench=sensor[k, self.plant.ft_slice],
            q_ref=q_ref[k], physics_steps=nstep,
        )
