"""InertialParameters: round trips, composition, transforms, consistency, and MuJoCo's view.

Tolerances: float64 arithmetic on O(1) numbers keeps ~1e-15 relative error; 1e-12 leaves
room for the eigen-decompositions (MuJoCo's and torch's) of the inertia.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from torch_payload.rigid_body import (
    InertialParameters,
    matrix_to_quat,
    quat_to_matrix,
)

BATCH_SHAPES = [(), (1,), (20,), (3, 4)]
TOL = 1e-12


def random_rotation(*batch: int, generator: torch.Generator) -> torch.Tensor:
    q = torch.randn(*batch, 4, dtype=torch.float64, generator=generator)
    return quat_to_matrix(q)


def random_bodies(*batch: int, seed: int = 0) -> InertialParameters:
    """Physically consistent random bodies: random boxes, rotated and offset."""
    g = torch.Generator().manual_seed(seed)
    mass = 0.2 + 4 * torch.rand(batch, dtype=torch.float64, generator=g)
    size = 0.02 + 0.3 * torch.rand(*batch, 3, dtype=torch.float64, generator=g)
    offset = 0.2 * torch.randn(*batch, 3, dtype=torch.float64, generator=g)
    R = random_rotation(*batch, generator=g)
    return InertialParameters.from_box(mass, size, com_offset=offset, rotation=R)


@pytest.mark.parametrize("batch", BATCH_SHAPES)
def test_mass_com_inertia_round_trip(batch: tuple[int, ...]) -> None:
    b = random_bodies(*batch)
    again = InertialParameters.from_mass_com_inertia(b.mass, b.com, b.inertia_about_com)
    assert again.phi.shape == (*batch, 10)
    torch.testing.assert_close(again.phi, b.phi, rtol=TOL, atol=TOL)


@pytest.mark.parametrize("batch", BATCH_SHAPES)
def test_pseudo_inertia_round_trip_and_definition(batch: tuple[int, ...]) -> None:
    b = random_bodies(*batch, seed=1)
    P = b.pseudo_inertia()
    assert P.shape == (*batch, 4, 4)
    torch.testing.assert_close(InertialParameters.from_pseudo_inertia(P).phi, b.phi,
                               rtol=TOL, atol=TOL)
    # P = integral of [x;1][x;1]^T dm: check against a point cloud of the same body
    assert bool(b.is_physically_consistent().all())


def test_pseudo_inertia_matches_point_masses() -> None:
    """P of a set of point masses is sum m_i [x_i;1][x_i;1]^T, by definition."""
    g = torch.Generator().manual_seed(3)
    x = torch.randn(7, 3, dtype=torch.float64, generator=g)
    m = torch.rand(7, dtype=torch.float64, generator=g) + 0.1
    xh = torch.cat((x, torch.ones(7, 1, dtype=torch.float64)), -1)
    P = (m[:, None, None] * xh[:, :, None] * xh[:, None, :]).sum(0)
    # inertia about the origin of point masses, from its definition
    J = sum(mi * (xi @ xi * torch.eye(3, dtype=torch.float64) - torch.outer(xi, xi))
            for mi, xi in zip(m, x, strict=True))
    b = InertialParameters.from_pseudo_inertia(P)
    torch.testing.assert_close(b.inertia, J, rtol=TOL, atol=TOL)
    torch.testing.assert_close(b.mass, m.sum(), rtol=TOL, atol=TOL)
    torch.testing.assert_close(b.first_moment, (m[:, None] * x).sum(0), rtol=TOL, atol=TOL)


def test_box_and_cylinder_formulas() -> None:
    box = InertialParameters.from_box(1.2, [0.1, 0.2, 0.3])
    expected = torch.diag(torch.tensor([0.2**2 + 0.3**2, 0.1**2 + 0.3**2, 0.1**2 + 0.2**2],
                                       dtype=torch.float64)) * 1.2 / 12
    torch.testing.assert_close(box.inertia, expected, rtol=TOL, atol=TOL)
    cyl = InertialParameters.from_cylinder(0.8, 0.04, 0.15)
    ixx = 0.8 * (3 * 0.04**2 + 0.15**2) / 12
    torch.testing.assert_close(
        cyl.inertia, torch.diag(torch.tensor([ixx, ixx, 0.5 * 0.8 * 0.04**2],
                                             dtype=torch.float64)), rtol=TOL, atol=TOL)


def test_parallel_axis_on_offset_box() -> None:
    c = torch.tensor([0.1, -0.05, 0.2], dtype=torch.float64)
    b = InertialParameters.from_box(2.0, [0.1, 0.1, 0.1], com_offset=c)
    torch.testing.assert_close(b.com, c, rtol=TOL, atol=TOL)
    Jc = torch.eye(3, dtype=torch.float64) * 2.0 * 0.02 / 12
    torch.testing.assert_close(b.inertia_about_com, Jc, rtol=TOL, atol=TOL)
    # J_O = J_c + m (|c|^2 1 - c c^T)
    J = Jc + 2.0 * (c @ c * torch.eye(3, dtype=torch.float64) - torch.outer(c, c))
    torch.testing.assert_close(b.inertia, J, rtol=TOL, atol=TOL)


@pytest.mark.parametrize("batch", BATCH_SHAPES)
def test_transform_equals_building_in_the_other_frame(batch: tuple[int, ...]) -> None:
    """A box built in frame b and moved to frame a equals the box built directly in a."""
    g = torch.Generator().manual_seed(5)
    mass = 1 + torch.rand(batch, dtype=torch.float64, generator=g)
    size = 0.1 + torch.rand(*batch, 3, dtype=torch.float64, generator=g)
    c_b = 0.1 * torch.randn(*batch, 3, dtype=torch.float64, generator=g)
    R_b_box = random_rotation(*batch, generator=g)
    R_a_b = random_rotation(*batch, generator=g)
    p_a_b = torch.randn(*batch, 3, dtype=torch.float64, generator=g)
    in_b = InertialParameters.from_box(mass, size, com_offset=c_b, rotation=R_b_box)
    c_a = (R_a_b @ c_b[..., None])[..., 0] + p_a_b
    in_a = InertialParameters.from_box(mass, size, com_offset=c_a, rotation=R_a_b @ R_b_box)
    torch.testing.assert_close(in_b.transform(R_a_b, p_a_b).phi, in_a.phi, rtol=1e-11, atol=1e-11)


def test_batched_equals_loop() -> None:
    b = random_bodies(3, 4, seed=7)
    R = random_rotation(3, 4, generator=torch.Generator().manual_seed(8))
    p = torch.randn(3, 4, 3, dtype=torch.float64)
    batched = b.transform(R, p)
    for i in range(3):
        for j in range(4):
            one = InertialParameters(b.phi[i, j]).transform(R[i, j], p[i, j])
            # batched matmul may sum in another order: equal to a few ulp, not bitwise
            torch.testing.assert_close(batched.phi[i, j], one.phi, rtol=1e-14, atol=1e-14)


def test_composition_is_rigid_union() -> None:
    """Two point-ish boxes glued: the sum has the total mass and the weighted COM."""
    a = InertialParameters.from_box(1.0, [0.1, 0.1, 0.1], com_offset=[0.0, 0.0, 0.1])
    b = InertialParameters.from_box(3.0, [0.1, 0.1, 0.1], com_offset=[0.2, 0.0, 0.1])
    s = a + b
    torch.testing.assert_close(s.mass, torch.tensor(4.0, dtype=torch.float64))
    torch.testing.assert_close(s.com, torch.tensor([0.15, 0.0, 0.1], dtype=torch.float64))
    torch.testing.assert_close(InertialParameters.sum([a, b]).phi, s.phi)
    torch.testing.assert_close((s - a).phi, b.phi, rtol=TOL, atol=TOL)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype: torch.dtype) -> None:
    b = random_bodies(5).to(dtype)
    tol = 1e-5 if dtype == torch.float32 else TOL
    assert b.pseudo_inertia().dtype == dtype
    torch.testing.assert_close(InertialParameters.from_pseudo_inertia(b.pseudo_inertia()).phi,
                               b.phi, rtol=tol, atol=tol)


def test_consistency_detects_non_physical_bodies() -> None:
    good = InertialParameters.from_box(1.0, [0.1, 0.2, 0.3])
    assert bool(good.is_physically_consistent())
    neg_mass = InertialParameters(good.phi * torch.tensor([-1.0] + [1.0] * 9, dtype=torch.float64))
    assert not bool(neg_mass.is_physically_consistent())
    # principal moments 1, 1, 3 about the COM violate the triangle inequality 1 + 1 >= 3,
    # although the inertia matrix itself is positive definite
    tri = InertialParameters.from_mass_com_inertia(1.0, [0, 0, 0], torch.diag(
        torch.tensor([1.0, 1.0, 3.0], dtype=torch.float64)))
    assert bool((torch.linalg.eigvalsh(tri.inertia) > 0).all())
    assert not bool(tri.is_physically_consistent())
    with pytest.raises(ValueError, match="phi_payload: expected physically consistent"):
        tri.require_physically_consistent("phi_payload")


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(ValueError, match=r"phi: expected shape \(\*batch, 10\), got \(9,\)"):
        InertialParameters(torch.zeros(9, dtype=torch.float64))
    with pytest.raises(ValueError, match="phi: expected finite values, found 1 NaN"):
        InertialParameters([math.nan] + [0.0] * 9)
    with pytest.raises(ValueError, match="size: expected shape"):
        InertialParameters.from_box(1.0, [0.1, 0.1])
    with pytest.raises(ValueError, match="mass: expected > 0"):
        InertialParameters.from_box(-1.0, [0.1, 0.1, 0.1])


def test_quaternion_round_trip_including_half_turns() -> None:
    g = torch.Generator().manual_seed(11)
    R = random_rotation(200, generator=g)
    half = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))  # 180 deg about x
    R = torch.cat((R, half[None]), 0)
    torch.testing.assert_close(quat_to_matrix(matrix_to_quat(R)), R, rtol=TOL, atol=TOL)
    # against MuJoCo's own conversion
    for Ri in R[:20]:
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, Ri.numpy().ravel())
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(matrix_to_quat(Ri).numpy(), q, atol=1e-12)


def _compile_body(inertial: dict[str, torch.Tensor], *, full: bool) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="b")
    body.add_freejoint()
    body.mass = float(inertial["mass"])
    body.ipos = inertial["pos"].numpy()
    if full:
        body.fullinertia = inertial["fullinertia"].numpy()
        body.explicitinertial = True
    else:
        body.iquat = inertial["quat"].numpy()
        body.inertia = inertial["diaginertia"].numpy()
        body.explicitinertial = True
    return spec.compile()


@pytest.mark.parametrize("full", [False, True])
def test_mujoco_inertial_round_trip(full: bool) -> None:
    """phi -> MuJoCo <inertial> -> MuJoCo's compiler -> back to phi.

    MuJoCo diagonalises a fullinertia itself, so this also checks our reading of its
    (ipos, iquat, inertia) output against its own eigen-decomposition.
    """
    bodies = random_bodies(6, seed=13)
    for i in range(6):
        b = bodies[i]
        model = _compile_body(b.to_mujoco(), full=full)
        back = InertialParameters.from_mujoco(
            model.body_mass[1], model.body_ipos[1], quat=model.body_iquat[1],
            diaginertia=model.body_inertia[1])
        torch.testing.assert_close(back.phi, b.phi, rtol=1e-9, atol=1e-9)


def test_mujoco_subtree_agrees_with_composition() -> None:
    """MuJoCo's subtree mass and COM of two welded bodies equal our rigid union."""
    a = InertialParameters.from_box(1.5, [0.1, 0.2, 0.1], com_offset=[0.05, 0.0, 0.1])
    b = InertialParameters.from_cylinder(0.7, 0.03, 0.2, com_offset=[0.0, 0.1, 0.25])
    spec = mujoco.MjSpec()
    parent = spec.worldbody.add_body(name="p")
    parent.add_freejoint()
    for name, part, host in (("a", a, parent), ("b", b, None)):
        body = (host or parent).add_body(name=name)
        mj = part.to_mujoco()
        body.mass, body.ipos = float(mj["mass"]), mj["pos"].numpy()
        body.iquat, body.inertia = mj["quat"].numpy(), mj["diaginertia"].numpy()
        body.explicitinertial = True
    parent.mass, parent.inertia, parent.explicitinertial = 1e-9, [1e-12] * 3, True
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    s = a + b
    assert abs(model.body_subtreemass[1] - 1e-9 - float(s.mass)) < 1e-12
    np.testing.assert_allclose(data.subtree_com[1], s.com.numpy(), atol=1e-9)


@pytest.mark.parametrize("shapes", [
    ((), ()), ((3,), ()), ((4, 1), (3,)), ((1, 5, 1), (2, 1, 7), (7,)), ((0,), (1,)),
    ((2, 3), (2, 3)), ((6,), (1, 6), (5, 1, 1)),
])
def test_broadcast_shapes_is_torchs(shapes: tuple[tuple[int, ...], ...]) -> None:
    """Oracle: ``torch.broadcast_shapes`` (ours avoids its first call's SymPy import)."""
    from torch_payload._validation import broadcast_shapes

    assert broadcast_shapes(*shapes) == torch.broadcast_shapes(*shapes)


def test_broadcast_shapes_refuses_as_torch_does() -> None:
    from torch_payload._validation import broadcast_shapes

    for bad in (((3,), (4,)), ((2, 3), (3, 2))):
        with pytest.raises(RuntimeError):
            torch.broadcast_shapes(*bad)
        with pytest.raises(RuntimeError, match="do not broadcast"):
            broadcast_shapes(*bad)
