"""ChainDynamics, the one-pass recursive Newton–Euler dynamics, against the link-by-link
RobotDynamics (its own kinematics per link, checked against MuJoCo's inverse dynamics in
test_dynamics.py) and SensorKinematics' Jacobian, on random states of two robots."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torch_payload.kinematics import ChainDynamics, RobotDynamics, SensorKinematics
from torch_payload.sim.robot import default_urdf_path

F64 = torch.float64
UR5E = default_urdf_path().parent / "ur5e.urdf"


def _states(n: int, seed: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.randn(n, 6, generator=g, dtype=F64) * s for s in (2.0, 1.5, 3.0))


@pytest.mark.parametrize("urdf", [default_urdf_path(), UR5E], ids=["ur5", "ur5e"])
def test_one_pass_equals_the_link_by_link_dynamics(urdf: Path) -> None:
    text = urdf.read_text()
    chain, ref = ChainDynamics(6, text), RobotDynamics(text)
    q, qd, qdd = _states(40, 1)
    scale = ref.joint_torques(q, qd, qdd).abs().max()
    assert scale > 10.0  # N m: not comparing zeros
    for friction in (False, True):
        torch.testing.assert_close(chain.joint_torques(q, qd, qdd, friction=friction),
                                   ref.joint_torques(q, qd, qdd, friction=friction),
                                   rtol=0, atol=1e-10)
    Yp = ref.payload_regressor(q, qd, qdd)
    torch.testing.assert_close(chain.payload_regressor(q, qd, qdd), Yp, rtol=0, atol=1e-10)
    tau, Yp2 = chain.effort_terms(q, qd, qdd)
    torch.testing.assert_close(tau, ref.joint_torques(q, qd, qdd, friction=False),
                               rtol=0, atol=1e-10)
    torch.testing.assert_close(Yp2, Yp, rtol=0, atol=1e-10)
    J = chain.mf_jacobian(chain.chain_state(q, qd, qdd))
    torch.testing.assert_close(J, SensorKinematics(text).jacobian(q), rtol=0, atol=1e-12)


def test_smoothed_coulomb_and_batch_shapes() -> None:
    chain = ChainDynamics(6, default_urdf_path())
    q, qd, qdd = (x.reshape(4, 5, 6) for x in _states(20, 2))
    tau = chain.joint_torques(q, qd, qdd, coulomb_velocity=0.01)
    assert tau.shape == (4, 5, 6) and tau.dtype == F64
    no_c = chain.joint_torques(q, qd, qdd, friction=False)
    torch.testing.assert_close(tau - no_c, chain.friction * torch.tanh(qd / 0.01))
    assert chain.payload_regressor(q[0, 0], qd[0, 0], qdd[0, 0]).shape == (6, 10)


def test_errors_name_the_problem() -> None:
    with pytest.raises(RuntimeError, match="chain is not set"):
        ChainDynamics(6).joint_torques(*(torch.zeros(6, dtype=F64),) * 3)
    with pytest.raises(ValueError, match="expected 7 joints"):
        ChainDynamics(7, default_urdf_path())
    chain = ChainDynamics(6, default_urdf_path())
    with pytest.raises(ValueError, match="qd: expected shape"):
        chain.joint_torques(torch.zeros(2, 6), torch.zeros(3, 6), torch.zeros(2, 6))
