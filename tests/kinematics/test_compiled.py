"""FastChain, the compiled per-sample physics, against the torch classes it replaces in a
controller loop (ChainDynamics, SensorKinematics, the Newton–Euler regressor) on random
states of the shipped robots and of the test arm (oblique and negative joint axes, rotated
fixed frames), one sample and batched; and the compiled code against the recursions
evaluated directly. Pinocchio's checks of the same numbers: test_pinocchio.py."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from torch_payload.kinematics import ChainDynamics, SensorKinematics
from torch_payload.kinematics.compiled import FastChain
from torch_payload.rigid_body import regressor
from torch_payload.sim.robot import default_urdf_path

URDF = default_urdf_path().parent
#: (URDF, sensor frame): the shipped descriptions, as the online driver reads them
ROBOTS = {"ur5": (URDF / "ur5.urdf", "ft_frame"), "ur5e": (URDF / "ur5e.urdf", "ft_frame"),
          "ur10e": (URDF / "ur10e.urdf", "tool0")}
ATOL = 1e-10  # the issue's: equal to today's torch path


@pytest.fixture(scope="module", params=[*ROBOTS, "arm"])
def pair(request: pytest.FixtureRequest, arm_urdf: str
         ) -> tuple[str, ChainDynamics, FastChain, SensorKinematics]:
    if request.param == "arm":
        text, sensor = arm_urdf, "ft_frame"
    else:
        path, sensor = ROBOTS[request.param]
        text = Path(path).read_text()
    chain = ChainDynamics(6, text, sensor_frame=sensor)
    return text, chain, FastChain(chain), SensorKinematics(text, sensor_frame=sensor,
                                                           jdot="analytic")


def _np(*xs: torch.Tensor) -> list[np.ndarray]:
    return [x.numpy() for x in xs]


def test_batch_equals_the_torch_chain_and_kinematics(
        pair: tuple[str, ChainDynamics, FastChain, SensorKinematics],
        make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    _, chain, fast, kin = pair
    q, qd, qdd = make_states(200, 7)
    qn, qdn, qddn = _np(q, qd, qdd)
    tau, Yp = chain.effort_terms(q, qd, qdd)
    assert tau.abs().max() > 1.0  # N m: not comparing zeros
    tau_f, Yp_f = fast.effort_terms(qn, qdn, qddn)
    np.testing.assert_allclose(tau_f, tau.numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(Yp_f, Yp.numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(fast.payload_regressor(qn, qdn, qddn), Yp.numpy(), rtol=0,
                               atol=ATOL)
    ch = chain.chain_state(q, qd, qdd)
    np.testing.assert_allclose(fast.rigid_body_torques(qn, qdn, qddn),
                               chain.chain_torques(ch).numpy(), rtol=0, atol=ATOL)
    for friction, vc in ((False, 0.0), (True, 0.0), (True, 0.02)):
        np.testing.assert_allclose(
            fast.joint_torques(qn, qdn, qddn, friction=friction, coulomb_velocity=vc),
            chain.joint_torques(q, qd, qdd, friction=friction, coulomb_velocity=vc).numpy(),
            rtol=0, atol=ATOL)
    s = kin(q, qd, qdd)
    st = fast.sensor_state(qn, qdn, qddn)
    for name in ("R_base_mf", "p_base_mf", "v", "w", "al", "a", "g"):
        np.testing.assert_allclose(getattr(st, name), getattr(s, name).numpy(), rtol=0,
                                   atol=ATOL, err_msg=name)
    np.testing.assert_allclose(fast.wrench_regressor(qn, qdn, qddn),
                               regressor(s.w, s.al, s.a, s.g).numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(fast.jacobian(qn), kin.jacobian(q).numpy(), rtol=0, atol=ATOL)


def test_the_links_regressor_equals_the_torch_chains(
        pair: tuple[str, ChainDynamics, FastChain, SensorKinematics],
        make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    """The links' regressor that the batch effort identification reads (each link's phi in
    its own frame, the compiled chain's joint frames turned to z in between): equal to
    ChainDynamics.link_regressor, its product with the links' phi is the chain's torques,
    one sample is the batch, and the directly evaluated recursion is the compiled code."""
    _, chain, fast, _ = pair
    q, qd, qdd = make_states(150, 17)
    qn, qdn, qddn = _np(q, qd, qdd)
    L = chain.link_regressor(q, qd, qdd)
    assert L.abs().max() > 1.0
    tau_f, Yp_f, L_f = fast.identification_terms(qn, qdn, qddn)
    assert L_f.shape == (150, 6, 60)
    np.testing.assert_allclose(L_f, L.numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(fast.link_regressor(qn, qdn, qddn), L.numpy(), rtol=0, atol=ATOL)
    tau, Yp = chain.effort_terms(q, qd, qdd)
    np.testing.assert_allclose(tau_f, tau.numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(Yp_f, Yp.numpy(), rtol=0, atol=ATOL)
    phi = chain.phi_links.detach().reshape(-1).numpy()
    np.testing.assert_allclose(L_f @ phi, chain.chain_torques(chain.chain_state(q, qd, qdd)
                                                              ).numpy(), rtol=0, atol=ATOL)
    one = fast.link_regressor(qn[3], qdn[3], qddn[3])
    assert one.shape == (6, 60)
    np.testing.assert_allclose(one, L_f[3], rtol=0, atol=1e-12)
    t = fast.terms(qn[3], qdn[3], qddn[3])
    assert t.L == ()  # traced only on request
    from torch_payload.kinematics.compiled import _terms

    direct = _terms(fast._k, [float(x) for x in qn[3]], [float(x) for x in qdn[3]],
                    [float(x) for x in qddn[3]], math.cos, math.sin, links=True)
    np.testing.assert_array_equal(one, np.array(direct.L, dtype=float))


def test_one_pass_dynamics_takes_the_compiled_path_where_it_can(
        make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    """OnePassDynamics runs the compiled chain on plain CPU tensors and the torch pass on
    tensors that need their gradient: the same numbers either way."""
    from torch_payload.kinematics import OnePassDynamics

    path, sensor = ROBOTS["ur10e"]
    dyn = OnePassDynamics(Path(path).read_text(), sensor_frame=sensor)
    q, qd, qdd = make_states(40, 5)
    tau, Yp, L = dyn.identification_terms(q, qd, qdd)
    assert dyn._fast_chain is not None
    qg = q.clone().requires_grad_(True)
    tau_t = dyn.joint_torques(qg, qd, qdd, friction=False)
    assert tau_t.requires_grad  # the torch pass: autograd kept
    np.testing.assert_allclose(tau.numpy(), tau_t.detach().numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(Yp.numpy(), dyn.payload_regressor(qg, qd, qdd).detach().numpy(),
                               rtol=0, atol=ATOL)
    np.testing.assert_allclose(L.numpy(), dyn.link_regressor(qg, qd, qdd).detach().numpy(),
                               rtol=0, atol=ATOL)
    np.testing.assert_allclose(dyn.rigid_body_torques(q, qd, qdd).numpy(),
                               dyn.rigid_body_torques(qg, qd, qdd).detach().numpy(),
                               rtol=0, atol=ATOL)
    np.testing.assert_allclose(dyn.link_regressor(q, qd, qdd).numpy(), L.numpy(), rtol=0,
                               atol=0)


def test_one_sample_is_the_batch_and_the_direct_recursion(
        pair: tuple[str, ChainDynamics, FastChain, SensorKinematics],
        make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    _, _, fast, _ = pair
    q, qd, qdd = _np(*make_states(5, 11))
    tau_b, Yp_b = fast.effort_terms(q, qd, qdd)
    Y_b = fast.wrench_regressor(q, qd, qdd)
    for i in range(len(q)):
        tau, Yp = fast.effort_terms(q[i], qd[i], qdd[i])
        assert tau.shape == (6,) and Yp.shape == (6, 10)
        # the same code on floats and on numpy columns: np.sin / math.sin may differ in
        # the last bit, nothing else
        np.testing.assert_allclose(tau, tau_b[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(Yp, Yp_b[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.wrench_regressor(q[i], qd[i], qdd[i]), Y_b[i],
                                   rtol=0, atol=1e-12)
        # the compiled code against the recursions run directly on floats: folding,
        # shared sub-terms and inlining change no operation, so no bit
        t = fast.terms(q[i], qd[i], qdd[i])
        np.testing.assert_array_equal(tau, np.array(t.tau, dtype=float))
        np.testing.assert_array_equal(Yp, np.array(t.Yp, dtype=float))


def test_batch_shapes_and_blocks(make_states: Callable[..., tuple[torch.Tensor, ...]],
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    fast = FastChain.from_urdf(ROBOTS["ur5"][0])
    q, qd, qdd = (x.reshape(3, 7, 6) for x in _np(*make_states(21, 3)))
    tau, Yp = fast.effort_terms(q, qd, qdd)
    assert tau.shape == (3, 7, 6) and Yp.shape == (3, 7, 6, 10) and tau.dtype == np.float64
    assert fast.sensor_state(q, qd, qdd).R_base_mf.shape == (3, 7, 3, 3)
    # blocks of the batch code: the same numbers
    import torch_payload.kinematics.compiled as fast_mod

    monkeypatch.setattr(fast_mod, "BATCH_BLOCK", 4)
    tau4, Yp4 = fast.effort_terms(q, qd, qdd)
    np.testing.assert_array_equal(tau4, tau)
    np.testing.assert_array_equal(Yp4, Yp)
    empty = fast.effort_terms(np.zeros((0, 6)), np.zeros((0, 6)), np.zeros((0, 6)))
    assert empty[0].shape == (0, 6) and empty[1].shape == (0, 6, 10)


def test_the_code_is_folded(pair: tuple[str, ChainDynamics, FastChain, SensorKinematics]
                            ) -> None:
    """Multiplications by 0 and 1 of the geometry are gone, and every line is needed."""
    _, _, fast, _ = pair
    k = fast.compile(lambda t, _: [*t.tau, *(x for r in t.Yp for x in r)], key="effort")
    folded = re.findall(r"(?:\* (?:0\.0|1\.0)|[+-] 0\.0)(?![\d.e])", k.source)
    assert not folded, folded
    assert k.size == 66 and k.n_args == 18
    # a smaller output set gives less code (the rest is dropped)
    kw = fast.compile(lambda t, _: [x for r in t.Y for x in r])
    assert kw.source.count("\n") < k.source.count("\n") / 2
    # extra inputs and constant outputs
    ke = fast.compile(lambda t, x: [t.w[0] * x[0] - 2.0 * x[1], 0.0, 3.5], n_extra=2)
    assert ke.scalar(*[0.0] * 18, 1.0, 2.0) == (-4.0, 0.0, 3.5)
    out = ke.columns(*np.zeros((18, 4)), np.ones(4), np.ones(4))
    np.testing.assert_array_equal(out, np.tile([-2.0, 0.0, 3.5], (4, 1)))


def test_dropped_constants_and_their_pattern(
        pair: tuple[str, ChainDynamics, FastChain, SensorKinematics]) -> None:
    """``drop_constants``: the computed outputs alone, in order, and the pattern that puts
    the constants back gives the full kernel's outputs."""
    _, _, fast, _ = pair

    def build(t: Any, x: Sequence[Any]) -> list[Any]:
        return [t.w[0] * x[0], 0.0, 3.5, *t.tau, -x[1]]

    full = fast.compile(build, n_extra=2)
    sparse = fast.compile(build, n_extra=2, drop_constants=True)
    assert full.constants == sparse.constants
    assert [c for c in full.constants[:3]] == [None, 0.0, 3.5]
    assert sparse.size == full.size - 2
    args = np.random.default_rng(3).uniform(-2, 2, 20).tolist()
    got = iter(sparse.scalar(*args))
    back = [next(got) if c is None else c for c in sparse.constants]
    assert back == list(full.scalar(*args))


def test_native_kernel_is_the_python_kernel(
        pair: tuple[str, ChainDynamics, FastChain, SensorKinematics],
        make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    """The C version of a kernel (kinematics.native) computes the Python kernel's numbers:
    the same IEEE operations in the same order, no contraction into FMAs (equal to the
    last bit with this machine's compiler and libm; 1e-12 relative allowed elsewhere)."""
    _, _, fast, _ = pair
    k = fast.compile(lambda t, _: [*t.tau, *(x for r in t.Yp for x in r), t.a[0]],
                     key="native_test")
    nat = fast.native(k)
    if nat is None:
        pytest.skip("no C compiler here: the native kernels are not available")
    assert fast.native(k) is nat  # compiled once per chain
    q, qd, qdd = _np(*make_states(200, 11))
    inp, out = np.empty(k.n_args), np.empty(k.size)
    for i in range(len(q)):
        inp[:] = np.concatenate((q[i], qd[i], qdd[i]))
        nat.call(inp.ctypes.data, out.ctypes.data)
        ref = np.array(k.scalar(*inp.tolist()))
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-300, err_msg=str(i))


def test_native_kernels_can_be_turned_off(monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_payload.kinematics.native import NATIVE_ENV, native_kernel

    fast = FastChain(ChainDynamics(6, ROBOTS["ur5"][0]))
    k = fast.compile(lambda t, _: list(t.tau))
    monkeypatch.setenv(NATIVE_ENV, "0")
    assert native_kernel(k) is None
    monkeypatch.setenv(NATIVE_ENV, "1")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert native_kernel(k) is None  # no compiler: None, and the caller keeps Python


def test_snapping_moves_nothing_measurable(
        make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    chain = ChainDynamics(6, ROBOTS["ur5"][0])
    q, qd, qdd = _np(*make_states(50, 5))
    a, b = FastChain(chain), FastChain(chain, snap=0.0)
    for x, y in zip(a.effort_terms(q, qd, qdd), b.effort_terms(q, qd, qdd), strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
    # unsnapped, the cos(pi/2) of the rpy stay: more code
    assert len(b.compile(lambda t, _: list(t.tau)).source) > len(
        a.compile(lambda t, _: list(t.tau)).source)


def test_kinematics_only(arm_urdf: str,
                         make_states: Callable[..., tuple[torch.Tensor, ...]]) -> None:
    q, qd, qdd = _np(*make_states(30, 9))
    full, kin_only = FastChain.from_urdf(arm_urdf), FastChain.kinematics_only(arm_urdf)
    assert full.dynamics and not kin_only.dynamics
    np.testing.assert_array_equal(kin_only.wrench_regressor(q, qd, qdd),
                                  full.wrench_regressor(q, qd, qdd))
    np.testing.assert_array_equal(kin_only.rigid_body_torques(q, qd, qdd), 0.0)
    # a movable joint off the chain (a gripper finger): no dynamic model asked for, the
    # kinematics as SensorKinematics
    finger = arm_urdf.replace("</robot>", """
  <link name="finger"/>
  <joint name="finger_joint" type="revolute">
    <parent link="gripper_link"/><child link="finger"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.8" effort="10" velocity="1"/>
  </joint>
</robot>""")
    kf = FastChain.kinematics_only(finger)
    s = SensorKinematics(finger)(q, qd, qdd)
    np.testing.assert_allclose(kf.sensor_state(q, qd, qdd).a, s.a.numpy(), rtol=0, atol=ATOL)


def test_errors_name_the_problem() -> None:
    with pytest.raises(RuntimeError, match="built ChainDynamics"):
        FastChain(ChainDynamics(6))
    fast = FastChain.from_urdf(ROBOTS["ur10e"][0], sensor_frame="tool0")
    with pytest.raises(ValueError, match=r"qd: expected shape \(\*batch, 6\)"):
        fast.effort_terms(np.zeros(6), np.zeros(5), np.zeros(6))
    with pytest.raises(ValueError, match="coulomb_velocity"):
        fast.joint_torques(np.zeros(6), np.zeros(6), np.zeros(6), coulomb_velocity=-1.0)
    assert math.isfinite(float(fast.joint_torques(np.zeros(6), np.zeros(6),
                                                  np.zeros(6)).sum()))
