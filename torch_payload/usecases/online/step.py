"""One sample of the online estimator as a robot's controller runs it (:class:`OnlineStep`):
the chain's physics, the regression rows, the causal row filter, the recursive update and
its change detection, in tens of microseconds.

Per sample, the physics and the rows are one compiled kernel
(:class:`~torch_payload.kinematics.compiled.FastChain`), as machine code where a C
compiler is found (:mod:`torch_payload.kinematics.native`, about a microsecond; else the
same kernel in Python, 15-30 us), writing straight into the row filter's input; only the
channels that the geometry does not make constant are computed, moved and filtered, and
one scatter puts them into the sample ``[A | y]`` that the estimator takes
(:meth:`~torch_payload.rigid_body.recursive.RecursiveEstimator.update_augmented`, itself
machine code where a compiler is found).

:func:`~torch_payload.usecases.online.run_online` builds the same rows vectorised over a
recording (``per_sample=False``, the default) or drives this step sample by sample
(``per_sample=True``); the tests hold the two equal to 1e-10.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from torch_payload.kinematics.compiled import ChainTerms, FastChain
from torch_payload.rigid_body.recursive import RecursiveEstimator
from torch_payload.signal import DEFAULT_CUTOFF_HZ, DEFAULT_ORDER, butter_sos
from torch_payload.usecases.online._constants import EFFORT_MIN_SPEED, SOURCES, _Array

__all__ = ["OnlineStep", "RowFilter"]


class RowFilter:
    """The causal Butterworth low-pass of :meth:`OnlineSignals.filter_rows
    <torch_payload.usecases.online.OnlineSignals.filter_rows>` (started from zero), one
    sample of ``width`` channels per :meth:`step`, as one matrix product.

    The second-order sections (transposed direct form II, as ``scipy.signal.sosfilt``)
    are linear in their state ``z`` and the input ``u``, so one step is
    ``[y; z'] = M [z; u]`` with ``M`` (2 s + 1, 2 s + 1) built once from the sections:
    three numpy calls a sample whatever the width, against eighteen for the sections
    one after the other. The same filter to rounding (tested against ``sosfilt``).

    Write the sample into :attr:`input` ``(width,)``, call :meth:`step`, read
    :attr:`output` ``(width,)`` (both views that stay valid).
    """

    def __init__(self, width: int, rate_hz: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ, *,
                 order: int = DEFAULT_ORDER) -> None:
        sos = butter_sos(rate_hz, cutoff_hz, order)
        n_s = 2 * len(sos)
        M = np.empty((n_s + 1, n_s + 1))
        for j in range(n_s + 1):  # the image of each unit [z; u]
            e = np.zeros(n_s + 1)
            e[j] = 1.0
            z, v = e[:n_s].reshape(-1, 2), e[n_s]
            z_new = np.empty_like(z)
            for k, (b0, b1, b2, _, a1, a2) in enumerate(sos):
                y = b0 * v + z[k, 0]
                z_new[k, 0] = b1 * v - a1 * y + z[k, 1]
                z_new[k, 1] = b2 * v - a2 * y
                v = y
            M[0, j] = v
            M[1:, j] = z_new.reshape(-1)
        self._M = M
        self._n_s = n_s
        self._S = np.zeros((n_s + 1, int(width)))  # [z; u]
        self._T = np.zeros_like(self._S)  # [y; z']
        self.input: _Array = self._S[n_s]
        self.output: _Array = self._T[0]

    def reset(self) -> None:
        """Back to rest at zero (a new trajectory)."""
        self._S[:] = 0.0

    def step(self) -> _Array:
        """Filter :attr:`input`; returns :attr:`output`."""
        np.matmul(self._M, self._S, out=self._T)
        self._S[:self._n_s] = self._T[1:]
        return self.output


class OnlineStep:
    """The online estimator's work on one sample: what a controller calls every cycle.

    Physics (compiled, :class:`~torch_payload.kinematics.compiled.FastChain`), the route's
    rows and measurement, the causal row filter of parallel filtering (:class:`RowFilter`:
    rows and measurement low-passed together, from zero at each trajectory's start, whose
    first sample gives a zero row), then :meth:`RecursiveEstimator.update
    <torch_payload.rigid_body.recursive.RecursiveEstimator.update>` with its change
    detection. The same numbers as :func:`~torch_payload.usecases.online.run_online`'s
    vectorised rows (``calibration._wrench_stream_rows`` / ``_effort_stream_rows`` /
    ``_friction_rows``) fed to the same estimator.

    Args:
        estimator: from :func:`~torch_payload.rigid_body.recursive.wrench_estimator` (16
            unknowns: phi and the six offsets) or :func:`~torch_payload.rigid_body.
            recursive.effort_estimator` (phi and 2 n friction coefficients).
        physics: the robot's chain.
        source: ``"wrench"`` or ``"effort"``.
        rate_hz: the sample rate [Hz] (the row filter's).
        cutoff_hz: the row filter's cut-off [Hz]; None: no row filter (signals filtered
            before, or not at all).
        phi_gripper: (10,) the body subtracted from the wrench (F/T route), or None.
        coulomb_velocity: the smoothing v_c [rad/s] of the effort route's Coulomb column
            (0: sign(qd)).
        min_speed: a joint slower than this [rad/s] gives a zero row (effort route).
        native: run the kernel as machine code where a C compiler is available (the same
            numbers; :attr:`backend` says which ran); False: always the Python kernel.
        robot_model: effort route through the calibrated robot model
            (:class:`~torch_payload.usecases.online.calibrated.OnlineRobotModel`): the
            measurement is the efforts minus its prediction (compiled,
            :class:`~torch_payload.usecases.live.FastPrior`) and the payload's rows are
            scaled by its gains and load friction
            (:func:`~torch_payload.usecases.online.calibrated.calibrated_effort_rows`); None:
            the URDF's torques.

    After a call, :attr:`Ay` ``(k, p + 1)`` is the sample the estimator took, ``[A | y]``,
    and :attr:`A`, :attr:`y` are views of it.
    """

    def __init__(self, estimator: RecursiveEstimator, physics: FastChain, *, source: str,
                 rate_hz: float, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
                 order: int = DEFAULT_ORDER, phi_gripper: Sequence[float] | None = None,
                 coulomb_velocity: float = 0.0, min_speed: float = EFFORT_MIN_SPEED,
                 native: bool = True, robot_model: Any = None) -> None:
        if source not in SOURCES:
            raise ValueError(f"source: expected one of {', '.join(SOURCES)}, got {source!r}")
        n = physics.n_joints
        k, p = estimator.k, estimator.p
        if source == "wrench":
            phi = None if phi_gripper is None else [float(v) for v in phi_gripper]
            if phi is not None and len(phi) != 10:
                raise ValueError(f"phi_gripper: expected 10 values, got {len(phi)}")
            if (k, p) != (6, 16):
                raise ValueError(f"estimator: expected the F/T route's 6 rows and 16 unknowns "
                                 f"(phi, offsets), got {k} and {p}")
            kern = physics.compile(lambda t, x: _wrench_channels(t, x, phi), n_extra=6,
                                   key=("online_wrench", None if phi is None else tuple(phi)),
                                   drop_constants=True)
        else:
            if (k, p) != (n, 10 + 2 * n):
                raise ValueError(f"estimator: expected the effort route's {n} rows and "
                                 f"{10 + 2 * n} unknowns (phi, friction), got {k} and {p}")
            if robot_model is None:
                kern = physics.compile(_effort_channels, n_extra=3 * n, key="online_effort",
                                       drop_constants=True)
            else:
                kern = physics.compile(_scaled_effort_channels, n_extra=4 * n,
                                       key="online_effort_scaled", drop_constants=True)
        if not coulomb_velocity >= 0:
            raise ValueError(f"coulomb_velocity: expected >= 0 rad/s, got {coulomb_velocity}")
        self._kernel = kern.scalar
        nat = physics.native(kern) if native else None
        #: ``"c"``: the physics and rows run as machine code
        #: (:mod:`torch_payload.kinematics.native`); ``"python"``: the Python kernel (no
        #: C compiler here, or ``native=False``); the same numbers either way
        self.backend = "python" if nat is None else "c"
        self._native = None if nat is None else nat.call
        self._in = np.zeros(kern.n_args)
        self._in_addr = self._in.ctypes.data
        self._in_buf = self._in.data.cast("B")  # the samples are packed into it
        self._pack = struct.Struct(f"{kern.n_args}d").pack_into
        # The sample [A | y] (k, p + 1) has channels that the geometry makes constant: the
        # zeros (most of the effort route's friction block) stay zero through the linear
        # filter and are never touched; the kernel returns the computed ones, which are
        # filtered with the non-zero constants (the F/T offsets' identity) and put into
        # place by one scatter.
        computed = [i for i, c in enumerate(kern.constants) if c is None]
        fixed = [(i, c) for i, c in enumerate(kern.constants) if c is not None and c != 0.0]
        if len(kern.constants) != k * (p + 1):
            raise AssertionError("kernel channels do not match the estimator")  # a bug
        self._n_computed = len(computed)
        self._places = np.array(computed + [i for i, _ in fixed], dtype=np.intp)
        self._fixed = np.array([c for _, c in fixed])
        width = len(self._places)
        self._filter = (None if cutoff_hz is None
                        else RowFilter(width, rate_hz, cutoff_hz, order=order))
        self.estimator = estimator
        self.source = source
        self._vc = float(coulomb_velocity)
        self._min_speed = float(min_speed)
        self._raw = np.zeros(width) if self._filter is None else self._filter.input
        self._raw_computed = self._raw[:self._n_computed]
        self._out_addr = self._raw.ctypes.data  # the computed channels come first
        self._raw[self._n_computed:] = self._fixed
        self._out = self._raw if self._filter is None else self._filter.output
        self.Ay: _Array = np.zeros((k, p + 1))  #: the last update's sample [A | y]
        self._Ay_flat = self.Ay.reshape(-1)
        self.A: _Array = self.Ay[:, :p]  # the last update's rows (a view)
        self.y: _Array = self.Ay[:, p]  # and its measurement
        self._first = True
        self._zeroed = False
        self._model: Any = None
        if robot_model is not None:
            from torch_payload.usecases.effort_calibrated import physical_load_friction
            from torch_payload.usecases.live import FastPrior

            if source != "effort":
                raise ValueError("robot_model: the calibrated robot model is the effort "
                                 f"route's, got source {source!r}")
            prior = robot_model.prior
            self._model = FastPrior(prior)
            self._mu = physical_load_friction(prior.load_friction).tolist()
            self._gain = [float(g) for g in robot_model.payload_gain]
            self._model_vc = prior.coulomb_velocity.detach().tolist()

    def start(self) -> None:
        """A new trajectory: the row filter from zero, and the next sample's row zero (its
        qdd was differentiated across the start)."""
        if self._filter is not None:
            self._filter.reset()
        self._first = True

    def __call__(self, q: Sequence[float], qd: Sequence[float], qdd: Sequence[float],
                 measurement: Sequence[float], *, use: bool = True) -> bool:
        """One sample: ``q, qd, qdd`` (n,) [rad, rad/s, rad/s^2] (Python floats are the
        fast path) and the measurement, the wrench (6,) [N, N m] or the efforts (n,)
        [N m]. Returns True when the change detector raised an alarm on it. ``use=False``:
        the row filter takes the sample, the estimator does not (a sample known to be
        off, e.g. a filter's start-up; ``run_online(skip_after_start_s=...)``)."""
        raw = self._raw
        if self._first and self._filter is not None:
            raw[:] = 0.0
            self._zeroed = True
        else:
            if self._zeroed:
                raw[self._n_computed:] = self._fixed
                self._zeroed = False
            if self.source == "wrench":
                extra: list[float] = []
            else:
                ms = self._min_speed
                vc = self._vc
                if vc == 0.0:
                    coul = [1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0) for v in qd]
                else:
                    coul = [math.tanh(v / vc) for v in qd]
                extra = [1.0 if (v if v >= 0.0 else -v) >= ms else 0.0 for v in qd]
                extra += coul
                if self._model is not None:
                    measurement, scale = self._residual(q, qd, qdd, measurement)
                    extra += scale
            if self._native is not None:
                self._pack(self._in_buf, 0, *q, *qd, *qdd, *measurement, *extra)
                self._native(self._in_addr, self._out_addr)
            else:
                self._raw_computed[:] = self._kernel(*q, *qd, *qdd, *measurement, *extra)
        self._first = False
        if self._filter is not None:
            self._filter.step()
        self._Ay_flat[self._places] = self._out
        if not use:
            return False
        return self.estimator.update_augmented(self.Ay)

    def _residual(self, q: Sequence[float], qd: Sequence[float], qdd: Sequence[float],
                  effort: Sequence[float]) -> tuple[list[float], list[float]]:
        """The efforts minus the robot model's, and each joint's payload-torque factor
        ``g + mu t(qd) sign(tau_rb)`` (``calibrated.payload_scale``)."""
        pred, tau = self._model.efforts(np.asarray([q]), np.asarray([qd]), np.asarray([qdd]))
        resid = [float(e - p) for e, p in zip(effort, pred[0].tolist(), strict=True)]
        scale = []
        for g, mu, v, vc, tr in zip(self._gain, self._mu, qd, self._model_vc,
                                    tau[0].tolist(), strict=True):
            t = math.tanh(v / vc) if vc > 0 else (1.0 if v > 0 else -1.0 if v < 0 else 0.0)
            s = 1.0 if tr > 0 else -1.0 if tr < 0 else 0.0
            scale.append(g + mu * t * s)
        return resid, scale


def _wrench_channels(t: ChainTerms, x: Sequence[Any], phi: Sequence[float] | None
                     ) -> list[Any]:
    """The sample ``[A | y]`` (6, 17) row by row: ``[Y | I]`` and the wrench ``x`` minus
    ``Y @ phi`` (``calibration._wrench_stream_rows``)."""
    out: list[Any] = []
    for r in range(6):
        out.extend(t.Y[r])
        out.extend(1.0 if c == r else 0.0 for c in range(6))
        if phi is None:
            out.append(x[r])
        else:
            out.append(x[r] - sum((t.Y[r][c] * phi[c] for c in range(10)), 0.0))
    return out


def _effort_channels(t: ChainTerms, x: Sequence[Any]) -> list[Any]:
    """The sample ``[A | y]`` (n, 11 + 2 n) row by row: ``[Yp | F] * moving`` and
    ``(effort - tau) * moving`` (``calibration._effort_stream_rows``, ``_friction_rows``),
    with ``x`` = the efforts, the 0/1 moving mask and the Coulomb shape, (n,) each."""
    n = len(t.q)
    effort, moving, coul = x[:n], x[n:2 * n], x[2 * n:]
    return _joint_rows(t, [effort[j] - t.tau[j] for j in range(n)], moving, coul, None)


def _scaled_effort_channels(t: ChainTerms, x: Sequence[Any]) -> list[Any]:
    """The sample ``[A | y]`` (n, 11 + 2 n) of the calibrated robot model's route:
    ``[Yp * scale * moving | F * moving]`` and ``residual * moving``
    (``calibrated.calibrated_effort_rows``, ``calibration._friction_rows``), with ``x`` =
    the efforts minus the model's, the 0/1 moving mask, the Coulomb shape and the payload
    torques' factor, (n,) each."""
    n = len(t.q)
    resid, moving, coul, scale = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    return _joint_rows(t, resid, moving, coul, scale)


def _joint_rows(t: ChainTerms, y: Sequence[Any], moving: Sequence[Any], coul: Sequence[Any],
                scale: Sequence[Any] | None) -> list[Any]:
    """Per joint: the payload's row (times ``scale`` where given), the friction columns,
    the measurement ``y``, all times the joint's moving mask."""
    n = len(t.q)
    out: list[Any] = []
    for j in range(n):
        m = moving[j]
        ms = m if scale is None else scale[j] * m
        out.extend(t.Yp[j][c] * ms for c in range(10))
        for c in range(2 * n):
            out.append(t.qd[j] * m if c == 2 * j else coul[j] * m if c == 2 * j + 1 else 0.0)
        out.append(y[j] * m)
    return out


def as_lists(x: npt.ArrayLike) -> list[list[float]]:
    """(N, k) samples as lists of Python floats, the step's fast input."""
    out: list[list[float]] = np.asarray(x, dtype=np.float64).tolist()
    return out
