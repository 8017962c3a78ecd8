"""The MuJoCo model of the robot, built from its URDF with ``MjSpec`` edits.

MuJoCo's URDF import (with ``fusestatic`` off through the URDF's ``<mujoco>`` element, so the
sensor, gripper and TCP links stay bodies) gives the kinematic tree, inertias, joint limits,
viscous damping and Coulomb friction (``frictionloss``). On top of that this module adds:

- the reflected rotor inertia of each joint as its ``armature``;
- the F/T sensor: a ``force`` + ``torque`` sensor pair on a site at the measurement frame,
  which reads the wrench that the parent exerts on everything behind the site (gripper plus
  payload), in the site frame, torque about the site: the library's convention as it is;
- ``jointactuatorfrc`` sensors, the total motor torque ("effort") at each joint;
- per joint a torque actuator (feed-forward) and a PD actuator (``kp (ctrl - q) - kv qd``),
  so that the joint-space controller runs inside MuJoCo's own step;
- the payload as a body welded at the TCP;
- a floor and contact exclusions, used only to check planned motions for collisions
  (contacts are switched off while simulating: the arm never touches anything).

Physics settings: the Euler integrator with ``eulerdamp`` disabled, so that velocity is
integrated explicitly and ``qacc[t] == (qvel[t+1] - qvel[t]) / h`` holds exactly (with
implicit damping it would not, see DESIGN.md).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import torch

from torch_payload.constants import GRAVITY, PHYSICS_RATE_HZ
from torch_payload.rigid_body import InertialParameters
from torch_payload.sim.payload import PayloadSpec
from torch_payload.sim.plant import PlantParameters
from torch_payload.sim.robot import RobotDescription

__all__ = ["ControllerGains", "SimModel", "build_model"]

SENSOR_FRAME = "ft_frame"
TCP_FRAME = "tcp"
FT_SITE = "ft_site"
TCP_SITE = "tcp_site"
PAYLOAD_BODY = "payload"


@dataclass(frozen=True)
class ControllerGains:
    """Joint-space PD gains of the tracking controller.

    Chosen for a critically damped response of roughly 30-50 rad/s on each joint with the
    UR5's joint-space inertia (incl. rotor inertia): ``kv ~ 2 sqrt(kp M_jj)``; explicit
    Euler at 1 kHz is stable with them by a wide margin (``kv h / M_jj < 0.1``).
    """

    kp: tuple[float, ...] = (3000.0, 3000.0, 1500.0, 400.0, 400.0, 250.0)  # [N m/rad]
    kv: tuple[float, ...] = (200.0, 200.0, 100.0, 15.0, 15.0, 10.0)  # [N m s/rad]


@dataclass
class SimModel:
    """A compiled model and the indices the simulator needs.

    Attributes:
        model: the MuJoCo model (contacts disabled; see :meth:`collision_free`).
        robot: the description it was built from.
        joint_qpos: (6,) qpos addresses of the arm's joints, in URDF order.
        n_joints: number of actuated joints.
        ft_slice / effort_slice: where the F/T wrench ``[f; tau]`` and the joint efforts sit
            in ``sensordata``.
        phi_gripper / phi_payload: ground truth about the measurement frame, MF axes, from
            the compiled model's own inertias (``phi_payload`` is ``None`` without payload).
    """

    model: mujoco.MjModel
    robot: RobotDescription
    payload: PayloadSpec
    joint_qpos: np.ndarray
    ft_slice: slice
    effort_slice: slice
    phi_gripper: InertialParameters
    phi_payload: InertialParameters | None

    @property
    def n_joints(self) -> int:
        return len(self.joint_qpos)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def collision_free(self, data: mujoco.MjData, q: np.ndarray) -> bool:
        """Whether configuration ``q`` (6,) [rad] touches nothing (self, floor, payload)."""
        m = self.model
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        try:
            data.qpos[self.joint_qpos] = q
            mujoco.mj_kinematics(m, data)
            mujoco.mj_collision(m, data)
            return bool(data.ncon == 0)
        finally:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


def _body_phi_about(model: mujoco.MjModel, data: mujoco.MjData, body: int, frame: int
                    ) -> InertialParameters:
    """phi of one body about the frame of body ``frame``, in its axes (needs mj_kinematics)."""
    in_body = InertialParameters.from_mujoco(
        model.body_mass[body], model.body_ipos[body], quat=model.body_iquat[body],
        diaginertia=model.body_inertia[body])
    R_w_f = data.xmat[frame].reshape(3, 3)
    R_w_b = data.xmat[body].reshape(3, 3)
    R_f_b = torch.as_tensor(R_w_f.T @ R_w_b)
    p_f_b = torch.as_tensor(R_w_f.T @ (data.xpos[body] - data.xpos[frame]))
    return in_body.transform(R_f_b, p_f_b)


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    out = [root]
    for b in range(root + 1, model.nbody):
        if model.body_parentid[b] in out:
            out.append(b)
    return out


def build_model(
    robot: RobotDescription,
    payload: PayloadSpec | None = None,
    *,
    physics_rate_hz: float = PHYSICS_RATE_HZ,
    gains: ControllerGains | None = None,
    friction: bool = True,
    floor: bool = True,
    plant: PlantParameters | None = None,
) -> SimModel:
    """Compile the simulation model of ``robot`` holding ``payload``.

    Args:
        robot: the URDF and its joint numbers.
        payload: held at the TCP; ``None`` or ``none`` for the gripper alone.
        physics_rate_hz: 1 / timestep.
        gains: PD gains of the built-in joint controller.
        friction: keep the URDF's Coulomb friction (``frictionloss``); the controller's own
            inverse-dynamics model is built with ``friction=False``.
        floor: add the floor plane used by the collision checks.
        plant: the unit's differences from the URDF (links, gripper, joint friction); the
            default is the nominal robot. Motor gain, ripple, Stribeck friction and F/T
            drift are applied by the :class:`~torch_payload.sim.Simulator`.
    """
    payload = payload or PayloadSpec("none")
    gains = gains or ControllerGains()
    if robot.notes:  # fingers and zero-range joints fixed (sim.robot): said once
        warnings.warn("; ".join(robot.notes), stacklevel=2)
    spec = mujoco.MjSpec.from_string(robot.mujoco_text)
    base = None if robot.source == "<string>" else Path(robot.source).parent
    if dropped := drop_missing_meshes(spec, base):
        warnings.warn(f"robot: mesh file(s) {dropped} of {robot.source} not found; their "
                      "collision shapes are left out (the URDF's inertials are kept)",
                      stacklevel=2)
    spec.option.timestep = 1.0 / physics_rate_hz
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.gravity = [0.0, 0.0, -GRAVITY]
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    if not friction:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)

    names = robot.joint_names
    if len(names) != 6:
        raise ValueError(f"robot: expected 6 movable joints on the chain to {SENSOR_FRAME!r} "
                         f"in {robot.source}, found {len(names)} ({', '.join(names)}); "
                         "refused: the simulator runs 6-joint arms (make any extra joint "
                         "fixed in the URDF)")
    for name, info in zip(names, robot.joints, strict=True):
        joint = spec.joint(name)
        joint.armature = info.rotor_inertia
        if not friction:
            joint.frictionloss = 0.0
    if plant is not None and not plant.is_nominal:
        _perturb(spec, robot, plant)
    for frame in (SENSOR_FRAME, TCP_FRAME):
        if spec.body(frame) is None:
            raise ValueError(f"robot: expected a link {frame!r} in {robot.source} (kept as a "
                             "body: the URDF needs <mujoco><compiler fusestatic=\"false\"/>)")
    spec.body(SENSOR_FRAME).add_site(name=FT_SITE)
    spec.body(TCP_FRAME).add_site(name=TCP_SITE)
    spec.add_sensor(name="ft_force", type=mujoco.mjtSensor.mjSENS_FORCE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
    spec.add_sensor(name="ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
    for name in names:
        spec.add_sensor(name=f"effort_{name}", type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=name)
    for name in names:  # feed-forward torque, ctrl = N m
        act = spec.add_actuator(name=f"ff_{name}", target=name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gainprm[0] = 1.0
    for name, kp, kv in zip(names, gains.kp, gains.kv, strict=True):  # PD, ctrl = q_ref
        act = spec.add_actuator(name=f"pd_{name}", target=name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = kp
        act.biasprm[:3] = [0.0, -kp, -kv]

    if not payload.is_none:
        phi_tcp = payload.inertial_about_tcp()
        assert phi_tcp is not None
        mj = phi_tcp.to_mujoco()
        body = spec.body(TCP_FRAME).add_body(name=PAYLOAD_BODY)
        body.mass = float(mj["mass"])
        body.ipos = mj["pos"].numpy()
        body.iquat = mj["quat"].numpy()
        body.inertia = mj["diaginertia"].numpy()
        body.explicitinertial = True
        geom = payload.geometry()
        if geom is not None:
            kind, size, pos = geom
            g = body.add_geom(name="payload_geom", size=size + [0.0] * (3 - len(size)), pos=pos,
                              type=getattr(mujoco.mjtGeom, f"mjGEOM_{kind.upper()}"))
            g.density = 0.0  # the explicit inertial above is the payload's mass
    if floor:
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[2.0, 2.0, 0.1])

    model = _compile(spec, robot)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    _exclude_resting_contacts(spec, model, payload)
    model = spec.compile()
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mf = model.body(SENSOR_FRAME).id
    behind = _subtree(model, mf)
    pay = model.body(PAYLOAD_BODY).id if not payload.is_none else -1
    phi_g = InertialParameters.sum(
        _body_phi_about(model, data, b, mf) for b in behind if b != pay)
    phi_p = None if pay < 0 else _body_phi_about(model, data, pay, mf)
    ft = model.sensor("ft_force").adr[0]
    eff = model.sensor(f"effort_{names[0]}").adr[0]
    return SimModel(
        model=model, robot=robot, payload=payload,
        joint_qpos=np.array([model.joint(n).qposadr[0] for n in names]),
        ft_slice=slice(ft, ft + 6), effort_slice=slice(eff, eff + 6),
        phi_gripper=phi_g, phi_payload=phi_p,
    )


def _compile(spec: mujoco.MjSpec, robot: RobotDescription) -> mujoco.MjModel:
    """``spec.compile()``, MuJoCo's refusals of the description in one line that names the
    file, the link and the fix."""
    try:
        return spec.compile()
    except ValueError as err:
        text = " ".join(str(err).split())
        found = re.search(r"Element name '([^']*)'", text)
        link = f"link {found.group(1)!r}" if found else "a link"
        if "mass and inertia of moving bodies" in text:
            raise ValueError(
                f"robot: {link} of {robot.source} moves but its mass or a principal inertia "
                "is zero; MuJoCo simulates a moving body only with both positive (> 1e-15); "
                "give it a positive <mass> and <inertia> (the identification routes accept "
                "massless links; only the simulator needs them)") from None
        raise ValueError(f"robot: MuJoCo cannot build {robot.source} ({link}): {text}"
                         ) from None


def drop_missing_meshes(spec: mujoco.MjSpec, base: Path | None) -> list[str]:
    """Make a URDF with meshes simulate even where its mesh files are absent.

    A mesh file found next to the URDF (``base``) gets its absolute path (``from_string``
    resolves relative names against the working directory); a mesh geom whose file cannot
    be found (``package://`` URIs included) is deleted with its asset. A URDF's inertials
    are explicit, so only the collision checks lose those shapes. Returns the files
    dropped, for a warning.
    """
    dropped = []
    missing = set()
    for mesh in list(spec.meshes):
        file = str(mesh.file)
        found = None if file.startswith("package:") else (base / file if base else Path(file))
        if found is not None and found.is_file():
            mesh.file = str(found.resolve())
            continue
        missing.add(mesh.name)
        dropped.append(file)
        spec.delete(mesh)
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH and geom.meshname in missing:
            spec.delete(geom)
    return dropped


def _body_of_joint(spec: mujoco.MjSpec, joint: str) -> mujoco.MjsBody:
    for body in spec.bodies:
        if any(j.name == joint for j in body.joints):
            return body
    raise ValueError(f"robot: no body carries joint {joint!r}")


def _scale_inertial(body: mujoco.MjsBody, mass: float, offset: np.ndarray,
                    spread: np.ndarray) -> None:
    """Scale a body's mass and its mass spread along its axes, move its centre.

    The spread is the second moment ``Sigma = tr(J)/2 1 - J`` about the centre of mass;
    scaling it (``D Sigma D``, ``D = diag(sqrt(spread))``) and the mass keeps the body
    physically consistent, which scaling the principal inertias directly would not (a
    cylinder approximation breaks the triangle inequality).
    """
    full = np.asarray(body.fullinertia, dtype=np.float64)
    if np.isnan(full).any():  # given as principal moments along iquat
        J = np.diag(np.asarray(body.inertia, dtype=np.float64))
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(body.iquat, dtype=np.float64))
        J = R.reshape(3, 3) @ J @ R.reshape(3, 3).T
    else:
        xx, yy, zz, xy, xz, yz = full
        J = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    sigma = 0.5 * np.trace(J) * np.eye(3) - J
    d = np.sqrt(spread)
    sigma = mass * (d[:, None] * sigma * d[None, :])
    J = np.trace(sigma) * np.eye(3) - sigma
    body.fullinertia = [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
    body.mass = body.mass * mass
    body.ipos = np.asarray(body.ipos) + offset
    body.explicitinertial = True


def _perturb(spec: mujoco.MjSpec, robot: RobotDescription, plant: PlantParameters) -> None:
    """Apply a perturbed unit's link, gripper and friction differences to the spec."""
    for i, (name, info) in enumerate(zip(robot.joint_names, robot.joints, strict=True)):
        _scale_inertial(_body_of_joint(spec, name), plant.link_mass_scale[i],
                        np.asarray(plant.link_com_offset[i]),
                        np.asarray(plant.link_inertia_scale[i]))
        joint = spec.joint(name)
        joint.frictionloss = info.friction * plant.coulomb_scale[i]
        joint.damping[0] = info.damping * plant.viscous_scale[i]  # an array in MjSpec 4.x
    gripper = spec.body("gripper_link")
    if gripper is None:
        raise ValueError(f"robot: a perturbed plant needs a 'gripper_link' in {robot.source}")
    _scale_inertial(gripper, plant.gripper_mass_scale, np.asarray(plant.gripper_com_offset),
                    np.asarray(plant.gripper_inertia_scale))


def _exclude_resting_contacts(spec: mujoco.MjSpec, model: mujoco.MjModel,
                              payload: PayloadSpec) -> None:
    """Exclude the body pairs that touch by construction (as MoveIt's SRDF does).

    Neighbouring links' collision primitives overlap at the joints, the base stands on the
    floor and the payload sits in the gripper; MuJoCo already ignores parent-child pairs,
    and the pairs found in contact at the zero configuration are excluded here too.
    """
    data = mujoco.MjData(model)
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    pairs = set()
    for c in data.contact[: data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        pairs.add((min(b1, b2), max(b1, b2)))
    for b1, b2 in sorted(pairs):
        spec.add_exclude(bodyname1=model.body(b1).name, bodyname2=model.body(b2).name)
    if not payload.is_none:
        for name in ("gripper_link", TCP_FRAME, SENSOR_FRAME):
            if spec.body(name) is not None:
                spec.add_exclude(bodyname1=name, bodyname2=PAYLOAD_BODY)
