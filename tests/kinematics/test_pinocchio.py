"""Pinocchio (PyPI ``pin``, a dev dependency) as an independent oracle of the physics: its
own URDF reader, its own recursive Newton–Euler (``rnea``) and regressors, on the shipped
UR5, UR5e (sensor frame ``ft_frame``) and UR10e (``tool0``) at random states, against the
torch classes and the compiled :class:`~torch_payload.kinematics.compiled.FastChain`.

Conventions, checked here rather than assumed: Pinocchio's ``Motion`` and ``Force`` are
``[linear; angular]`` as ours; its ``LOCAL`` frame quantities are in the frame's axes about
its origin, as ours in the MF; its *spatial* acceleration's linear part is not the
classical acceleration of the origin (it lacks ``w x v``), ours is the classical one
(``getFrameClassicalAcceleration``). Its dynamic parameters are ``[m, m c, Ixx, Ixy, Iyy,
Ixz, Iyz, Izz]`` (inertia about the frame origin), ours ``[..., Ixx, Ixy, Ixz, Iyy, Iyz,
Izz]``. It reads the URDF files as shipped: the ``<mujoco>`` element and the custom
``<rotor_inertia>`` are ignored (the rotor inertia is set as its ``armature`` here), and
there are no meshes to load (no geometry model is built).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import torch

from torch_payload.constants import GRAVITY
from torch_payload.kinematics import (
    ChainDynamics,
    OnePassDynamics,
    RobotDynamics,
    SensorKinematics,
)
from torch_payload.kinematics.compiled import FastChain
from torch_payload.rigid_body import regressor
from torch_payload.sim.robot import default_urdf_path

URDF = default_urdf_path().parent
ROBOTS = {"ur5": (URDF / "ur5.urdf", "ft_frame"), "ur5e": (URDF / "ur5e.urdf", "ft_frame"),
          "ur10e": (URDF / "ur10e.urdf", "tool0")}
ATOL = 1e-10
#: our phi's inertia order [xx, xy, xz, yy, yz, zz] -> Pinocchio's [xx, xy, yy, xz, yz, zz]
TO_PIN = [0, 1, 2, 3, 4, 5, 7, 6, 8, 9]
N_STATES = 30


class Robot:
    """One description read by both libraries."""

    def __init__(self, path: Path, sensor: str) -> None:
        text = path.read_text()
        self.model = pin.buildModelFromXML(text)
        self.model.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
        self.data = self.model.createData()
        self.sensor = sensor
        self.fid = self.model.getFrameId(sensor)
        self.chain = ChainDynamics(6, text, sensor_frame=sensor)
        self.dyn = RobotDynamics(text, sensor_frame=sensor)
        self.one_pass = OnePassDynamics(text, sensor_frame=sensor)
        self.fast = FastChain(self.chain)
        self.kin = SensorKinematics(text, sensor_frame=sensor, jdot="analytic")

    def states(self, seed: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        rng = np.random.default_rng(seed)
        for _ in range(N_STATES):
            yield (rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3, 3, 6),
                   rng.uniform(-10, 10, 6))


@pytest.fixture(scope="module", params=list(ROBOTS))
def robot(request: pytest.FixtureRequest) -> Robot:
    return Robot(*ROBOTS[request.param])


def _t(*xs: np.ndarray) -> list[torch.Tensor]:
    return [torch.from_numpy(x) for x in xs]


def test_pinocchio_reads_the_same_chain(robot: Robot) -> None:
    m = robot.model
    assert (m.nq, m.nv) == (6, 6)
    assert [m.names[i] for i in range(1, m.njoints)] == list(robot.dyn.joint_names)
    assert robot.model.existFrame(robot.sensor)
    # its reading of <dynamics damping friction>, beside ours
    np.testing.assert_array_equal(m.damping, robot.dyn.damping.numpy())
    np.testing.assert_array_equal(m.friction, robot.dyn.friction.numpy())


def test_joint_torques(robot: Robot) -> None:
    m, d = robot.model, robot.data
    rotor = robot.dyn.rotor_inertia.numpy()
    scale = 0.0
    for q, v, a in robot.states(1):
        m.armature[:] = 0.0
        tau_rb = pin.rnea(m, d, q, v, a).copy()  # rigid bodies only
        m.armature[:] = rotor
        tau = pin.rnea(m, d, q, v, a) + m.damping * v  # + rotor inertia, viscous
        scale = max(scale, float(np.abs(tau_rb).max()))
        np.testing.assert_allclose(robot.fast.rigid_body_torques(q, v, a), tau_rb, rtol=0,
                                   atol=ATOL)
        qt, vt, at = _t(q, v, a)
        np.testing.assert_allclose(robot.chain.chain_torques(robot.chain.chain_state(
            qt[None], vt[None], at[None]))[0].numpy(), tau_rb, rtol=0, atol=ATOL)
        np.testing.assert_allclose(robot.dyn.rigid_body_torques(qt, vt, at).numpy(), tau_rb,
                                   rtol=0, atol=ATOL)
        for got in (robot.fast.joint_torques(q, v, a, friction=False),
                    robot.chain.joint_torques(qt, vt, at, friction=False).numpy()):
            np.testing.assert_allclose(got, tau, rtol=0, atol=ATOL)
        np.testing.assert_allclose(robot.fast.joint_torques(q, v, a),
                                   tau + m.friction * np.sign(v), rtol=0, atol=ATOL)
    m.armature[:] = 0.0
    assert scale > 10.0  # N m: not comparing zeros


def _frame(robot: Robot, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> dict[str, Any]:
    """Pinocchio's view of the sensor frame (LOCAL: its axes, about its origin)."""
    m, d, fid = robot.model, robot.data, robot.fid
    pin.forwardKinematics(m, d, q, v, a)
    pin.updateFramePlacements(m, d)
    vel = pin.getFrameVelocity(m, d, fid, pin.LOCAL)
    return {"placement": d.oMf[fid].copy(), "v": vel.linear.copy(), "w": vel.angular.copy(),
            "classical": pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL),
            "spatial": pin.getFrameAcceleration(m, d, fid, pin.LOCAL),
            "J": pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL).copy()}


def test_sensor_frame_motion_is_the_classical_acceleration(robot: Robot) -> None:
    for q, v, a in robot.states(2):
        ref = _frame(robot, q, v, a)
        g_mf = ref["placement"].rotation.T @ robot.model.gravity.linear
        s = robot.kin(*_t(q, v, a))
        st = robot.fast.sensor_state(q, v, a)
        for got in ({k: getattr(s, k).numpy() for k in ("R_base_mf", "p_base_mf", "v", "w",
                                                         "al", "a", "g")},
                    st._asdict()):
            np.testing.assert_allclose(got["R_base_mf"], ref["placement"].rotation, rtol=0,
                                       atol=ATOL)
            np.testing.assert_allclose(got["p_base_mf"], ref["placement"].translation,
                                       rtol=0, atol=ATOL)
            np.testing.assert_allclose(got["v"], ref["v"], rtol=0, atol=ATOL)
            np.testing.assert_allclose(got["w"], ref["w"], rtol=0, atol=ATOL)
            np.testing.assert_allclose(got["a"], ref["classical"].linear, rtol=0, atol=ATOL)
            np.testing.assert_allclose(got["al"], ref["classical"].angular, rtol=0, atol=ATOL)
            np.testing.assert_allclose(got["g"], g_mf, rtol=0, atol=ATOL)
        # the spatial acceleration's linear part differs from ours by w x v, measurably
        sp = ref["spatial"].linear
        np.testing.assert_allclose(sp + np.cross(ref["w"], ref["v"]), st.a, rtol=0, atol=ATOL)
        assert np.abs(sp - st.a).max() > 1e-3
        np.testing.assert_allclose(robot.fast.jacobian(q), ref["J"], rtol=0, atol=ATOL)
        np.testing.assert_allclose(robot.kin.jacobian(torch.from_numpy(q)).numpy(), ref["J"],
                                   rtol=0, atol=ATOL)


def test_wrench_regressor_is_the_frame_body_regressor(robot: Robot) -> None:
    """Pinocchio's regressor of a body on the sensor frame (after ``rnea``: gravity in) is
    ours, columns reordered."""
    m, d = robot.model, robot.data
    for q, v, a in robot.states(3):
        pin.rnea(m, d, q, v, a)
        pin.updateFramePlacements(m, d)
        ref = pin.frameBodyRegressor(m, d, robot.fid).copy()  # (6, 10), [f; tau]
        s = robot.kin(*_t(q, v, a))
        Y = regressor(s.w, s.al, s.a, s.g).numpy()
        np.testing.assert_allclose(Y[:, TO_PIN], ref, rtol=0, atol=ATOL)
        np.testing.assert_allclose(robot.fast.wrench_regressor(q, v, a)[:, TO_PIN], ref,
                                   rtol=0, atol=ATOL)


def test_payload_joint_torque_regressor(robot: Robot) -> None:
    """Two ways in Pinocchio: the sensor frame's Jacobian transposed times its body
    regressor, and a body held on the sensor frame lumped into the last joint's link,
    through ``computeJointTorqueRegressor``'s block of that joint."""
    m, d = robot.model, robot.data
    placement = m.frames[robot.fid].placement  # MF in the last joint's frame
    assert m.frames[robot.fid].parentJoint == 6
    pin.seed(4)
    for q, v, a in robot.states(5):
        J = _frame(robot, q, v, a)["J"]
        pin.rnea(m, d, q, v, a)
        pin.updateFramePlacements(m, d)
        ref = J.T @ pin.frameBodyRegressor(m, d, robot.fid)
        qt, vt, at = _t(q, v, a)
        Yp_fast = robot.fast.payload_regressor(q, v, a)
        for got in (robot.chain.payload_regressor(qt, vt, at).numpy(),
                    robot.dyn.payload_regressor(qt, vt, at).numpy(), Yp_fast):
            np.testing.assert_allclose(got[:, TO_PIN], ref, rtol=0, atol=ATOL)
        body = pin.Inertia.Random()  # on the MF, in its axes
        phi = body.toDynamicParameters()[TO_PIN]  # ours (TO_PIN is its own inverse)
        block = pin.computeJointTorqueRegressor(m, d, q, v, a)[:, 50:60]
        expected = block @ placement.act(body).toDynamicParameters()
        assert np.abs(expected).max() > 0.1
        np.testing.assert_allclose(Yp_fast @ phi, expected, rtol=0, atol=ATOL)


def test_link_regressor_is_the_joint_torque_regressor(robot: Robot) -> None:
    """Pinocchio's ``computeJointTorqueRegressor`` (each joint's body, fixed children lumped,
    about its joint frame) is ChainDynamics' one-pass link regressor, column for column, and
    the link-by-link RobotDynamics' and OnePassDynamics' (the links with mass) too; the
    batch terms OnePassDynamics takes from the chain equal Pinocchio's rnea."""
    m, d = robot.model, robot.data
    with_mass = [10 * link.joint + k for link in robot.dyn._links for k in range(10)]
    pin_cols = [10 * j + c for j in range(6) for c in TO_PIN]
    states = list(robot.states(6))
    for q, v, a in states:
        ref = pin.computeJointTorqueRegressor(m, d, q, v, a).copy()  # (6, 60)
        assert np.abs(ref).max() > 1.0
        qt, vt, at = _t(q, v, a)
        L = robot.chain.link_regressor(qt, vt, at).numpy()
        np.testing.assert_allclose(L[:, pin_cols], ref, rtol=0, atol=ATOL)
        for got in (robot.dyn.link_regressor(qt, vt, at).numpy(),
                    robot.one_pass.link_regressor(qt, vt, at).numpy()):
            np.testing.assert_allclose(got, L[:, with_mass], rtol=0, atol=ATOL)
    # the batch path (all states at once) of the terms the effort route reads
    q, v, a = (np.stack(x) for x in zip(*states, strict=True))
    qt, vt, at = _t(q, v, a)
    m.armature[:] = robot.dyn.rotor_inertia.numpy()
    tau = np.stack([pin.rnea(m, d, *s) + m.damping * s[1] for s in states])
    m.armature[:] = 0.0
    np.testing.assert_allclose(robot.one_pass.joint_torques(qt, vt, at, friction=False).numpy(),
                               tau, rtol=0, atol=ATOL)
    np.testing.assert_allclose(robot.one_pass.payload_regressor(qt, vt, at).numpy(),
                               robot.dyn.payload_regressor(qt, vt, at).numpy(), rtol=0,
                               atol=ATOL)
