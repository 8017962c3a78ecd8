"""The plant: the robot unit that the simulator runs, distinct from the nominal description.

Every estimator in torch_payload is given the nominal URDF and the data, nothing else. A
real UR5 differs from its URDF; ``--plant perturbed --plant-seed K`` simulates one such unit
(K fixes it), with these differences (magnitudes are assumptions, with the reason):

- **Links** (the six moving links): mass x U[0.9, 1.1], centre of mass moved by up to
  +-10 mm per axis, principal inertias x U[0.8, 1.2]. The published inertias are cylinder
  approximations (UR's ROS 2 ``physical_parameters.yaml`` says so), and UR flags its base
  mass "might be incorrect"; 10 % / 20 % is the spread seen between published UR5 models.
- **Joint friction** the URDF does not describe: Coulomb x U[0.7, 1.5] and viscous
  x U[0.7, 1.5] of the URDF's values, plus a Stribeck (static friction) bump
  ``(f_s - f_c) exp(-(qd / v_s)^2) sign(qd)`` with ``f_s / f_c`` in U[1.1, 1.5] and
  ``v_s`` in U[0.01, 0.1] rad/s — the usual shape of harmonic-drive friction. And a
  Coulomb friction that grows with the torque the joint carries,
  ``-mu |tau_l| tanh(qd / 0.02 rad/s)`` with ``mu`` in U[0.03, 0.08] on the shoulder and
  elbow joints (1-3) and none on the wrists: measured on the real UR10e (J1 0.03, J2 0.064,
  J3 0.071, J4-J6 not significant; smooth through zero, Coulomb level at 0.02-0.05 rad/s,
  no Stribeck peak there). ``tau_l`` is the load torque the links put on the gear (the
  rigid-body inverse dynamics of links, gripper and payload,
  :meth:`~torch_payload.sim.Simulator.link_torques`), the load of the load-dependent dry
  friction models of the identification literature (e.g. Hamon, Gautier, Garrec, IROS
  2010). Earlier units took the motor's whole torque, the joint's own rotor inertia,
  damping and friction in it: a friction of the friction, a torque even in qd of
  ``mu (f_v |qd| + f_c)``, that pushed the arm's weight's drive gains 1.6 / 2.3 % high
  (unit 1, J2 / J3, noise-free; ``tests/sim/test_sim_plant.py``) and that the real
  UR10e's currents do not show (a column ``sign(tau) |qd|`` beside the calibrated model's
  terms moved its gains by at most 0.2 % and no held-out error down; one-off,
  2026-12-18).
- **Motors**: the current-to-torque gain off by U[-17 %, +17 %] per joint, so the recorded
  effort is ``gain * applied torque`` (a current read with constants that are not the
  unit's: on the real UR10e of ``benchmarks/real_ur10e.py`` the published identified
  constants were 7-20 % off the controller's own per joint, which moved the payload's mass
  by 13 %; the earlier +-5 % was an assumption that real data did not bear out); and a
  torque ripple locked to the motor angle (gear ratio 101, the URDF's assumption), acting
  on the joint but not seen in the current: on each joint two harmonics drawn from 1, 2, 8,
  10 and 12 of the motor angle, each of amplitude U[0.05, 0.35] % of the joint's rated
  torque, with its own phase. That is the real UR10e's spectrum
  (``benchmarks/real_ur10e_gp.py``, the calibrated physics' residual on unseen runs: peaks
  at harmonics 1, 2, 8, 10 and 12 on J2-J6, 0.04-0.88 N m, i.e. 0.07-0.32 % of 330 / 150 /
  56 N m; none on J1), taken as fractions of the rated torque so that it carries to the
  UR5's smaller joints (an assumption). Earlier units drew one 6th harmonic of U[0.2, 1] %,
  2-5 times the real one's and at a harmonic it does not show. A current-loop
  lag (the effort recorded at ``t`` being the torque of ``t - effort_delay_s``) can be set
  (``effort_delay_s``, :meth:`PlantParameters.recorded_effort`) but is not drawn: on the
  real UR10e (``benchmarks/real_ur10e.py``, ablation) the shift of the currents that
  minimises the effort model's residual was +2.2 to +12.4 ms with every row and -6.6 to
  +2.9 ms (median -4.4) with the rows near velocity reversals left out, so a lag of the
  current reading is not told apart from friction at the reversals; shifts of up to 10 ms
  either way
  moved the pair's mass by at most 0.18 % and a half's by at most 1.0 %. The sampling
  jitter of those recordings (steps of 10 or 12 ms) is not simulated either: their clock
  is the sampling instant and the import resamples on it (read on a uniform clock
  instead, the mass moved by at most 0.41 %).
- **Gripper**: its real mass x U[0.95, 1.05] of the datasheet's 0.925 kg, centre of mass
  moved by up to +-5 mm, inertias x U[0.8, 1.2].
- **F/T sensor**: the offset drifts linearly during a recording, up to +-0.3 N and
  +-0.01 N m per minute (thermal drift of a strain-gauge sensor after switch-on; an
  assumption of the order FT 300 users report), as if each trajectory i started at
  ``DRIFT_SLOT_S * i`` seconds into the recording.

The true values are recorded in the dataset metadata (``extra["plant"]``) so that ground
truth stays exact; they are for evaluation only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["DRIFT_SLOT_S", "EFFECTS", "PLANTS", "RIPPLE_HARMONICS", "PlantParameters"]

PLANTS = ("nominal", "perturbed")
#: The seconds between the starts of consecutive trajectories, for the F/T drift.
DRIFT_SLOT_S = 20.0
#: Gear ratio of the UR joints (the URDF's rotor-inertia assumption uses the same number).
GEAR_RATIO = 101.0
#: The harmonics of the motor angle a perturbed unit's ripple is drawn from (the real
#: UR10e's peaks, module docstring), :data:`RIPPLE_PER_JOINT` of them per joint.
RIPPLE_HARMONICS = (1, 2, 8, 10, 12)
RIPPLE_PER_JOINT = 2
#: The range of each harmonic's amplitude, a fraction of the joint's rated torque.
RIPPLE_FRACTION = (0.0005, 0.0035)
#: Smoothing velocity of the load-dependent friction [rad/s] (the real UR10e's friction
#: reached its Coulomb level at 0.02-0.05 rad/s, ``benchmarks/real_ur10e.py``).
LOAD_FRICTION_VELOCITY = 0.02
#: A perturbed unit's effects, each the fields it sets (:meth:`PlantParameters.without`).
EFFECTS: dict[str, tuple[str, ...]] = {
    "links": ("link_mass_scale", "link_com_offset", "link_inertia_scale"),
    "friction": ("coulomb_scale", "viscous_scale"),
    "stribeck": ("stribeck_ratio", "stribeck_velocity"),
    "motor_gain": ("torque_gain",),
    "effort_delay": ("effort_delay_s",),
    "load_friction": ("load_friction",),
    "ripple": ("ripple_fraction", "ripple_phase", "ripple_harmonic"),
    "gripper": ("gripper_mass_scale", "gripper_com_offset", "gripper_inertia_scale"),
    "ft_drift": ("ft_drift_per_s",),
}


@dataclass(frozen=True)
class PlantParameters:
    """The differences of one unit from the nominal description (see the module docstring).

    All arrays are per moving link / joint in URDF order (6,) or (6, 3); the nominal plant
    is all ones and zeros.
    """

    kind: str = "nominal"
    seed: int | None = None
    link_mass_scale: tuple[float, ...] = (1.0,) * 6
    link_com_offset: tuple[tuple[float, ...], ...] = ((0.0,) * 3,) * 6
    link_inertia_scale: tuple[tuple[float, ...], ...] = ((1.0,) * 3,) * 6
    coulomb_scale: tuple[float, ...] = (1.0,) * 6
    viscous_scale: tuple[float, ...] = (1.0,) * 6
    stribeck_ratio: tuple[float, ...] = (1.0,) * 6
    stribeck_velocity: tuple[float, ...] = (0.05,) * 6
    torque_gain: tuple[float, ...] = (1.0,) * 6
    load_friction: tuple[float, ...] = (0.0,) * 6
    #: the torque ripple, (6, K) each: amplitude [fraction of the rated torque], phase
    #: [rad] and harmonic of the motor angle (``GEAR_RATIO`` q) of its K components
    ripple_fraction: tuple[tuple[float, ...], ...] = ((0.0,),) * 6
    ripple_phase: tuple[tuple[float, ...], ...] = ((0.0,),) * 6
    ripple_harmonic: tuple[tuple[float, ...], ...] = ((1.0,),) * 6
    gripper_mass_scale: float = 1.0
    gripper_com_offset: tuple[float, ...] = (0.0,) * 3
    gripper_inertia_scale: tuple[float, ...] = (1.0,) * 3
    ft_drift_per_s: tuple[float, ...] = (0.0,) * 6
    #: the current loop's lag [s]: the recorded effort is the torque ``effort_delay_s``
    #: earlier (:meth:`recorded_effort`); 0 in every unit that :meth:`make` draws (the
    #: module docstring says why); set it with ``dataclasses.replace``. A new draw goes
    #: after the others, so that the units of every seed keep their effects.
    effort_delay_s: float = 0.0

    @classmethod
    def make(cls, kind: str = "nominal", seed: int = 0) -> PlantParameters:
        """The nominal plant, or the perturbed unit number ``seed``."""
        if kind == "nominal":
            return cls()
        if kind != "perturbed":
            raise ValueError(f"--plant: expected one of {', '.join(PLANTS)}, got {kind!r}")
        r = np.random.default_rng([seed, 0x9A17])

        def u(lo: float, hi: float, *shape: int) -> Any:
            return r.uniform(lo, hi, shape).tolist()

        per_min = np.array([0.3] * 3 + [0.01] * 3) / 60.0
        unit = cls(
            kind="perturbed", seed=seed,
            link_mass_scale=tuple(u(0.9, 1.1, 6)),
            link_com_offset=tuple(map(tuple, u(-0.01, 0.01, 6, 3))),
            link_inertia_scale=tuple(map(tuple, u(0.8, 1.2, 6, 3))),
            coulomb_scale=tuple(u(0.7, 1.5, 6)), viscous_scale=tuple(u(0.7, 1.5, 6)),
            stribeck_ratio=tuple(u(1.1, 1.5, 6)), stribeck_velocity=tuple(u(0.01, 0.1, 6)),
            torque_gain=tuple(u(0.83, 1.17, 6)),
            load_friction=(*u(0.03, 0.08, 3), 0.0, 0.0, 0.0),
            # the earlier single-harmonic ripple's draws, thrown away so that every seed's
            # later effects stay what they were; the ripple is drawn last
            **_skip(u(0.002, 0.01, 6), u(0, 2 * np.pi, 6)),
            gripper_mass_scale=float(r.uniform(0.95, 1.05)),
            gripper_com_offset=tuple(u(-0.005, 0.005, 3)),
            gripper_inertia_scale=tuple(u(0.8, 1.2, 3)),
            ft_drift_per_s=tuple((r.uniform(-1, 1, 6) * per_min).tolist()),
        )
        harmonic, fraction, phase = _draw_ripple(r)
        return dataclasses.replace(unit, ripple_harmonic=harmonic, ripple_fraction=fraction,
                                   ripple_phase=phase)

    def without(self, effects: tuple[str, ...] | list[str] = ()) -> PlantParameters:
        """This unit with some of its effects (:data:`EFFECTS`) back at the nominal values:
        for ablations, to see which difference of a unit an estimator suffers from."""
        if bad := [e for e in effects if e not in EFFECTS]:
            raise ValueError(f"--plant-without: expected effects among {', '.join(EFFECTS)}, "
                             f"got {bad}")
        if not effects:
            return self
        nominal = PlantParameters()
        reset = {f: getattr(nominal, f) for e in effects for f in EFFECTS[e]}
        return dataclasses.replace(self, **reset)

    @property
    def is_nominal(self) -> bool:
        return self.kind == "nominal"

    @property
    def has_joint_disturbance(self) -> bool:
        """Whether Stribeck friction or torque ripple act (they need a second pass)."""
        return not self.is_nominal

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantParameters:
        """The unit of :meth:`to_dict`'s (or a dataset's ``extra["plant_true"]``) dict,
        its lists back to tuples."""
        def frozen(v: Any) -> Any:
            return tuple(map(frozen, v)) if isinstance(v, (list, tuple)) else v
        return cls(**{k: frozen(v) for k, v in data.items()})

    def joint_disturbance(self, q: np.ndarray, qd: np.ndarray, coulomb: np.ndarray,
                          rated: np.ndarray, torque: np.ndarray | None = None) -> np.ndarray:
        """Torque [N m] on the joints from the Stribeck bump, the ripple and the
        load-dependent friction, (n, 6).

        Args:
            q, qd: (n, 6) joint positions [rad] and velocities [rad/s].
            coulomb: (6,) the plant's Coulomb friction [N m]; rated: (6,) rated torques.
            torque: (n, 6) the load torques of the joints' gears [N m] (the load-dependent
                friction's; none without it).
        """
        fs = (np.asarray(self.stribeck_ratio) - 1.0) * coulomb
        vs = np.asarray(self.stribeck_velocity)
        stribeck = -fs * np.exp(-((qd / vs) ** 2)) * np.tanh(qd / (0.1 * vs))
        out = stribeck + self.ripple(q, rated)
        if torque is not None:
            out = out - (np.asarray(self.load_friction) * np.abs(torque)
                         * np.tanh(qd / LOAD_FRICTION_VELOCITY))
        return out

    def ripple(self, q: np.ndarray, rated: np.ndarray) -> np.ndarray:
        """The torque ripple [N m] at joint angles ``q`` (n, 6), rated torques ``rated``
        (6,): sum_k a_jk rated_j sin(h_jk GEAR_RATIO q_j + p_jk), (n, 6)."""
        amp = np.asarray(self.ripple_fraction, dtype=np.float64) * np.asarray(rated)[:, None]
        w = GEAR_RATIO * np.asarray(self.ripple_harmonic, dtype=np.float64)
        angle = np.asarray(q)[..., None] * w + np.asarray(self.ripple_phase)
        return (amp * np.sin(angle)).sum(-1)

    def recorded_effort(self, t: np.ndarray, t_torque: np.ndarray, torque: np.ndarray
                        ) -> np.ndarray:
        """The efforts the unit records at times ``t`` (n,) [s]: the motor torque
        ``torque`` (m, 6) [N m], known at times ``t_torque`` (m,) (the physics steps),
        taken ``effort_delay_s`` earlier (linear interpolation; before the first step, the
        first value: the arm starts at rest) and read through the drive gains,
        ``torque_gain * torque(t - effort_delay_s)``, (n, 6) [N m]."""
        gain = np.asarray(self.torque_gain)
        ts = np.asarray(t, dtype=np.float64) - self.effort_delay_s
        at = np.searchsorted(t_torque, ts)
        if np.array_equal(t_torque[np.minimum(at, len(t_torque) - 1)], ts):
            return torque[at] * gain  # on the steps (no lag): the values as they are
        late = np.stack([np.interp(ts, t_torque, torque[:, j]) for j in range(torque.shape[1])],
                        1)
        return late * gain

    def ft_drift(self, trajectory_id: int, t: np.ndarray) -> np.ndarray:
        """The F/T offset drift [N, N m] at times ``t`` (n,) of trajectory ``trajectory_id``."""
        clock = DRIFT_SLOT_S * trajectory_id + np.asarray(t)
        return clock[:, None] * np.asarray(self.ft_drift_per_s)[None, :]


def _skip(*_draws: object) -> dict[str, Any]:
    """Nothing: the draws are made for their place in the random stream only."""
    return {}


_Table = tuple[tuple[float, ...], ...]


def _draw_ripple(r: np.random.Generator) -> tuple[_Table, _Table, _Table]:
    """A unit's torque ripple (module docstring), its harmonics, amplitudes and phases:
    per joint :data:`RIPPLE_PER_JOINT` distinct harmonics of :data:`RIPPLE_HARMONICS`,
    amplitudes in :data:`RIPPLE_FRACTION` of the rated torque, uniform phases."""
    harmonics = tuple(tuple(float(h) for h in sorted(
        r.choice(RIPPLE_HARMONICS, RIPPLE_PER_JOINT, replace=False))) for _ in range(6))
    shape = (6, RIPPLE_PER_JOINT)
    return (harmonics, tuple(map(tuple, r.uniform(*RIPPLE_FRACTION, shape).tolist())),
            tuple(map(tuple, r.uniform(0, 2 * np.pi, shape).tolist())))
