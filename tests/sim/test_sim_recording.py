"""The simulator's recordings against independent physics.

The F/T oracle: the recorded wrench must equal the Newton–Euler prediction from the
recorded q, qd, qdd (through the pytorch-kinematics chain of the same URDF, which is
tested against MuJoCo on its own) and the ground-truth phi of gripper + payload from the
metadata. Any error in the sensor convention, the sample timing (sensordata belongs to the
state before a step), qdd, or the ground-truth phi would show as a residual far above the
float64 rounding seen here (~1e-13 N on forces of ~10 N); 1e-9 relative leaves margin.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from torch_payload.datasets import read_dataset
from torch_payload.kinematics import SensorKinematics
from torch_payload.rigid_body import predict_wrench
from torch_payload.sim import (
    GenerationConfig,
    RobotDescription,
    Simulator,
    TrajectoryPlanner,
    default_urdf_path,
    generate_dataset,
)


@pytest.mark.parametrize("kind", ["cartesian_oc", "excitation"])
def test_recorded_wrench_equals_newton_euler(tmp_path: Path, kind: str) -> None:
    out = tmp_path / f"{kind}.parquet"
    generate_dataset(GenerationConfig(
        dataset=kind, trajectories=2, seed=3, excitation_duration=4.0,
        payload="cylinder:mass=0.8,radius=0.04,length=0.15,offset=0.01,-0.02,0.03"),
        out, progress=False)
    ds = read_dataset(out)
    T = ds.tensors()
    assert ds.metadata.phi_payload is not None and ds.metadata.phi_gripper is not None
    phi = (torch.tensor(ds.metadata.phi_gripper, dtype=torch.float64)
           + torch.tensor(ds.metadata.phi_payload, dtype=torch.float64))
    state = SensorKinematics(default_urdf_path())(T["q"], T["qd"], T["qdd"])
    pred = predict_wrench(phi, state.w, state.al, state.a, state.g)
    scale = T["wrench"].abs().max()
    assert scale > 5.0  # the sensor holds ~1.7 kg: the test is not comparing zeros
    assert float((pred - T["wrench"]).abs().max() / scale) < 1e-9


def test_model_takes_joint_numbers_from_the_urdf(loaded_sim: Simulator,
                                                 robot: RobotDescription) -> None:
    m = loaded_sim.plant.model
    np.testing.assert_array_equal(m.dof_armature, robot.array("rotor_inertia"))
    np.testing.assert_array_equal(m.dof_damping, robot.array("damping"))
    np.testing.assert_array_equal(m.dof_frictionloss, robot.array("friction"))
    # the controller's own model knows no Coulomb friction and no payload
    assert not loaded_sim.nominal.model.dof_frictionloss.any()
    assert loaded_sim.nominal.phi_payload is None


def test_ground_truth_phi(loaded_sim: Simulator) -> None:
    """Gripper: the URDF's 2F-85 numbers (0.925 kg, centre 58 mm along the MF z axis);
    payload: its mass and its centre, 0.1445 m (TCP) + offset along the MF axes."""
    g, p = loaded_sim.plant.phi_gripper, loaded_sim.plant.phi_payload
    assert p is not None
    torch.testing.assert_close(g.mass, torch.tensor(0.925, dtype=torch.float64))
    torch.testing.assert_close(g.com, torch.tensor([0.0, 0.0, 0.058], dtype=torch.float64))
    torch.testing.assert_close(p.mass, torch.tensor(0.8, dtype=torch.float64))
    torch.testing.assert_close(p.com, torch.tensor([0.01, -0.02, 0.1445 + 0.03],
                                                   dtype=torch.float64), rtol=0, atol=1e-12)
    assert bool(g.is_physically_consistent()) and bool(p.is_physically_consistent())


def test_tracking_and_effort_limits(loaded_sim: Simulator) -> None:
    """The controller follows the plan (payload unknown to it) within effort limits."""
    planner = TrajectoryPlanner(loaded_sim.plant, "cartesian")
    rng = np.random.default_rng(5)
    q0 = planner.start_configuration(rng)
    for _ in range(3):
        traj = planner.plan_line(q0, rng)
        rec = loaded_sim.run(traj)
        # a 0.8 kg payload unknown to the feed-forward: static PD error ~ m g r / kp ~ 3 mrad
        assert np.abs(rec.q - rec.q_ref).max() < 0.02
        assert (np.abs(rec.effort) <= loaded_sim.plant.robot.array("effort")).all()
        # rest to rest
        assert np.abs(rec.qd[0]).max() < 1e-9 and np.abs(rec.qd[-1]).max() < 0.05
        q0 = traj.evaluate(np.array([traj.duration]))[0][0]


def test_recorded_qdd_is_the_integrators_acceleration(loaded_sim: Simulator) -> None:
    """qdd_k equals MuJoCo's own qacc at the recorded state, from mj_forward."""
    planner = TrajectoryPlanner(loaded_sim.plant, "cartesian")
    rng = np.random.default_rng(8)
    traj = planner.plan_line(planner.start_configuration(rng), rng)
    ctrl, _ = loaded_sim.controls(traj)
    rec = loaded_sim.run(traj)
    m = loaded_sim.plant.model
    d = mujoco.MjData(m)
    for k in (3, len(rec.t) // 2):
        step = k * loaded_sim.decimation
        d.qpos[:], d.qvel[:], d.ctrl[:] = rec.q[k], rec.qd[k], ctrl[step]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qacc, rec.qdd[k], rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(d.sensordata[loaded_sim.plant.ft_slice], rec.wrench[k],
                                   rtol=1e-8, atol=1e-8)


def test_link_torques_are_newton_euler_of_links_and_payload(loaded_sim: Simulator) -> None:
    """The torque the load-dependent friction scales (:meth:`Simulator.link_torques`): the
    links', gripper's and payload's rigid-body torques by the project's own Newton–Euler
    chain (an oracle independent of MuJoCo), without the joint's rotor inertia, damping or
    friction, at the recording's steps (where it is evaluated, the rest interpolated)."""
    from torch_payload.description.paths import urdf_text
    from torch_payload.kinematics import ChainDynamics

    planner = TrajectoryPlanner(loaded_sim.plant, "cartesian")
    rng = np.random.default_rng(4)
    traj = planner.plan_line(planner.start_configuration(rng), rng)
    h = loaded_sim.timestep
    t = np.arange(int(np.ceil(traj.duration / h)) + 2) * h
    q, qd, _ = traj.evaluate(t)
    tau = loaded_sim.link_torques(q, qd)
    k = np.arange(0, len(t) - 1, loaded_sim.decimation)
    qdd = (qd[k + 1] - qd[k]) / h
    dyn = ChainDynamics(6, urdf_text(None), base_frame="base", sensor_frame="ft_frame")
    qt, qdt, qddt = (torch.from_numpy(a.copy()) for a in (q[k], qd[k], qdd))
    phi = loaded_sim.plant.phi_payload
    assert phi is not None
    oracle = (dyn.chain_torques(dyn.chain_state(qt, qdt, qddt))
              + dyn.payload_regressor(qt, qdt, qddt) @ phi.phi.to(torch.float64))
    scale = float(oracle.abs().max())
    assert scale > 10.0  # the shoulder holds the arm: not a comparison of zeros
    np.testing.assert_allclose(tau[k], oracle.numpy(), rtol=0, atol=1e-8 * scale)
    # the joint's own rotor inertia and damping are not in it (a UR5's: 0.57 kg m^2 and
    # 5-7 N m s at the shoulder, far above the tolerance)
    m = loaded_sim.plant.model
    assert np.abs(m.dof_armature[:3] * qdd[:, :3]).max() > 1e-3 * scale
