"""The gripper-only batch calibration that the online estimator starts from
(:class:`Calibration`, :func:`calibrate`), and the regression rows of both routes."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_payload.datasets import (
    Dataset,
)
from torch_payload.description.paths import urdf_text
from torch_payload.rigid_body import InertialParameters
from torch_payload.signal import (
    DEFAULT_CUTOFF_HZ,
    filter_variance_inflation,
)
from torch_payload.usecases._inputs import (
    joint_travel,
    lacks_signal,
    robot_alone,
)
from torch_payload.usecases.online._constants import (
    DEFAULT_WRENCH_NOISE_STD,
    EFFORT_MIN_SPEED,
    MIN_EFFORT_NOISE_STD,
    MIN_WRENCH_NOISE_STD,
    _Array,
)
from torch_payload.usecases.online.signals import OnlineSignals, causal_preprocess


@dataclass(frozen=True)
class Calibration:
    """What a gripper-only batch calibration gives the online estimator.

    ``phi_gripper``: the gripper's body about the MF (F/T route; subtracted from the
    wrench). ``wrench_noise_std`` (6,) [N, N m] and ``effort_noise_std`` (6,) [N m]:
    residual std per row of the online preprocessing (``filtering`` at ``cutoff_hz``).
    ``friction`` / ``friction_std`` (12,): the joints' viscous and Coulomb coefficients and
    their std (effort route prior), or None; ``coulomb_velocity`` the smoothing v_c [rad/s]
    of the Coulomb term they go with (0: sign). ``source`` says where phi_gripper came from
    (``"calibration"``, ``"given"``).
    """

    phi_gripper: InertialParameters | None
    wrench_noise_std: tuple[float, ...] | None = None
    effort_noise_std: tuple[float, ...] | None = None
    friction: tuple[float, ...] | None = None
    friction_std: tuple[float, ...] | None = None
    source: str = "calibration"
    #: (10, 10) covariance of phi_gripper (the batch fit's, Newey–West), or None: added to
    #: the reported covariance of a payload estimated as effective minus gripper
    phi_gripper_covariance: tuple[tuple[float, ...], ...] | None = None
    #: the low-pass cut-off [Hz] of the fits that gave the noise std (None: unfiltered),
    #: for :func:`filter_variance_inflation`
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ
    #: the online preprocessing those noise std belong to: ``"regressor"`` (causal parallel
    #: filtering, the residuals of the online rows) or ``"signals"`` (zero-phase filtered
    #: signals, the older way)
    filtering: str = "regressor"
    coulomb_velocity: float = 0.0
    #: the effort route's robot model calibrated on the robot alone
    #: (:class:`~torch_payload.usecases.online.calibrated.OnlineRobotModel`; the effort
    #: model ``calibrated``), whose prediction the route subtracts and whose gains scale the
    #: payload's torques; None: the URDF's torques (``urdf``), the friction as unknowns
    robot_model: Any = None
    #: (6,) [rad] each joint's travel in the calibration recording (``joint_travel``), or
    #: None (made by hand): what ``run_online`` checks a payload stream's motion against
    #: (:func:`~torch_payload.usecases._inputs.check_calibration_covers`)
    joint_travel: tuple[float, ...] | None = None


def calibrate(
    calibration: Dataset | str | Path,
    *,
    robot: str | Path | None = None,
    base_frame: str = "base",
    sensor_frame: str = "ft_frame",
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
    effort: bool = True,
    filtering: str = "regressor",
    effort_model: str = "auto",
) -> Calibration:
    """Batch calibration on a gripper-only recording.

    The gripper's phi and its covariance: :func:`torch_payload.usecases.identify.identify_payload`
    (zero-phase, offline: the best batch estimate). The noise std that weighs the online
    rows and scales the change detector, and the effort route's friction prior, come from
    a batch fit of the rows the online estimator will see (``filtering``):

    ``"regressor"`` (default): the causal parallel filtering of :func:`run_online`. F/T:
    the effective body plus six offsets fitted to those rows, their residual std per row.
    Efforts (``effort=True``): the efforts minus the URDF's torques without Coulomb friction
    (:meth:`~torch_payload.kinematics.ChainDynamics.effort_terms`) against the friction
    regressor, for each Coulomb smoothing of
    :data:`torch_payload.usecases.identify.COULOMB_VELOCITY_CANDIDATES` (the one with the smallest
    residual is kept); the residual std per joint over the moving samples, and the
    coefficients' std (least squares with those weights, times the causal filter's
    :func:`filter_variance_inflation`).
    ``"signals"``: the older way, zero-phase filtered signals and sign(qd) (the coefficients'
    std times the zero-phase filter's inflation).

    ``effort_model`` (effort route): ``"urdf"`` as above; ``"calibrated"``: the robot alone
    calibrated first (:func:`~torch_payload.usecases.online.calibrated.
    fit_online_robot_model`: friction with its shape, rotor inertia, offsets, load friction,
    the drive gains from the arm's weight), the rows against the efforts minus that model,
    the friction unknowns its change; ``"auto"`` (default): ``calibrated`` for efforts
    imported as currents times torque constants, ``urdf`` for torques (as ``identify``'s,
    :func:`~torch_payload.usecases.effort_calibrated.resolve_effort_model`), and ``urdf``
    with ``filtering="signals"``.

    The noise std are floored at :data:`MIN_WRENCH_NOISE_STD` / :data:`MIN_EFFORT_NOISE_STD`.

    Raises:
        ValueError: a recording of another robot, (effort route) a joint that never
            moves in it, an unknown ``effort_model`` or ``calibrated`` with ``"signals"``.
    """
    from torch_payload.usecases.identify import (
        _robot_dynamics,
        identify_payload,
        preprocess,
    )

    text = urdf_text(robot)
    ds = robot_alone(calibration, text)
    model_name = _effort_model(effort_model, ds, filtering) if effort else "urdf"
    no_wrench = lacks_signal(ds, "wrench")
    if no_wrench and not effort:
        raise ValueError("calibration: the recording has no wrench (imported without an F/T "
                         "sensor), so the F/T route cannot be calibrated; use --source effort")
    if no_wrench:
        # joint currents only: the body behind the sensor frame is the URDF's (none on a
        # bare arm), known, with no covariance; nothing of the F/T route is calibrated
        return _effort_only_calibration(ds, text, base_frame, sensor_frame, cutoff_hz,
                                        filtering, model_name)
    ident = identify_payload(ds, robot=robot, base_frame=base_frame, sensor_frame=sensor_frame,
                             cutoff_hz=cutoff_hz)
    res = ident.result
    fr = fr_std = e_std = None
    rm = None
    vc_best = 0.0
    if filtering == "signals":
        # the residual of the filtered-signals fit (model error of differentiating qd
        # included, as online with filtered signals) is that scale
        noise = identify_payload(ds, robot=robot, base_frame=base_frame,
                                 sensor_frame=sensor_frame, cutoff_hz=cutoff_hz,
                                 filtering="signals").result.noise_std[:6].tolist()
        if effort:
            dyn = _robot_dynamics(text, base_frame, sensor_frame)
            sig = preprocess(ds, cutoff_hz=cutoff_hz)
            F = dyn.friction_regressor(sig.qd)  # (N, 6, 12)
            r = sig.effort - dyn.joint_torques(sig.q, sig.qd, sig.qdd, friction=False)
            theta, e_var, cov = _weighted_fit(F.numpy(), r.numpy(), np.ones(r.shape))
            inflation = filter_variance_inflation(ds.metadata.sample_rate_hz, cutoff_hz,
                                                  zero_phase=True)
            fr = tuple(theta.tolist())
            fr_std = tuple(np.sqrt(np.diag(cov) * inflation).tolist())
            e_std = tuple(np.sqrt(e_var).tolist())
    else:
        sig_c = causal_preprocess(ds, cutoff_hz=cutoff_hz, filtering=filtering)
        A, y = _wrench_stream_rows(_fast_kinematics(text, base_frame, sensor_frame), sig_c,
                                   None)
        _, w_var, _ = _weighted_fit(A, y, np.ones(y.shape))
        noise = np.sqrt(w_var).tolist()
        if effort:
            rm = _robot_model(model_name, ds, text, base_frame, sensor_frame)
            fr, fr_std, e_std, vc_best = _effort_friction(ds, text, base_frame, sensor_frame,
                                                          sig_c, rm)
    # floors: a noise-free simulation's residuals are model error alone (MIN_*_NOISE_STD)
    noise = [max(v, lo) for v, lo in zip(noise, MIN_WRENCH_NOISE_STD, strict=True)]
    if e_std is not None:
        e_std = tuple(max(v, lo) for v, lo in zip(e_std, MIN_EFFORT_NOISE_STD, strict=True))
    return Calibration(phi_gripper=res.parameters,
                       wrench_noise_std=tuple(noise),
                       effort_noise_std=e_std, friction=fr, friction_std=fr_std,
                       phi_gripper_covariance=tuple(map(tuple, res.covariance[:10, :10].tolist())),
                       cutoff_hz=cutoff_hz, filtering=filtering, coulomb_velocity=vc_best,
                       robot_model=rm, joint_travel=tuple(joint_travel(ds).tolist()))


def _effort_model(effort_model: str, ds: Dataset, filtering: str) -> str:
    """:func:`calibrate`'s effort model, resolved (its doc)."""
    from torch_payload.usecases.effort_calibrated import EFFORT_MODELS, resolve_effort_model

    if effort_model != "auto" and effort_model not in EFFORT_MODELS:
        raise ValueError(f"--effort-model: expected one of auto, {', '.join(EFFORT_MODELS)}, "
                         f"got {effort_model!r}")
    if filtering != "regressor" and effort_model == "calibrated":
        raise ValueError("--effort-model: the calibrated robot model is built for the "
                         f"default filtering ('regressor'), got --filtering {filtering!r}")
    return resolve_effort_model(effort_model, ds, filtering=filtering)


def _robot_model(model_name: str, ds: Dataset, text: str, base_frame: str,
                 sensor_frame: str) -> Any:
    """For the ``calibrated`` effort model, the calibrated robot model of the calibration
    recording, the payload's gains at the constants' default uncertainty
    (:func:`~torch_payload.usecases.identify.gain_std_default`); None for ``urdf``."""
    if model_name == "urdf":
        return None
    from torch_payload.usecases.identify import gain_std_default
    from torch_payload.usecases.online.calibrated import fit_online_robot_model

    return fit_online_robot_model(ds, text, base_frame, sensor_frame, gain_std_default(ds))


def _effort_friction(ds: Dataset, text: str, base_frame: str, sensor_frame: str,
                     sig_c: OnlineSignals, robot_model: Any = None
                     ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], float]:
    """The effort route's friction prior from causally filtered rows: coefficients, their
    std, the residual std per joint and the Coulomb smoothing (see :func:`calibrate`);
    with a ``robot_model`` (:class:`~torch_payload.usecases.online.calibrated.
    OnlineRobotModel`) the rows are against the efforts minus that model, and the
    coefficients are the friction's change from it."""
    from torch_payload.usecases.identify import COULOMB_VELOCITY_CANDIDATES, _robot_dynamics

    cutoff_hz = sig_c.pending_cutoff_hz
    dyn = _robot_dynamics(text, base_frame, sensor_frame)
    inflation = filter_variance_inflation(ds.metadata.sample_rate_hz, cutoff_hz)
    # the gripper-only recording: no payload columns; only the friction columns
    # depend on the Coulomb smoothing
    if robot_model is None:
        _, y, moving = _effort_stream_rows(_fast_chain(text, base_frame, sensor_frame),
                                           sig_c)
    else:
        from torch_payload.usecases.online.calibrated import calibrated_effort_rows

        _, y, moving = calibrated_effort_rows(robot_model, sig_c)
    # the samples that count: where the filtered rows come mostly from moving
    # samples (the mask through the same filter)
    counted = (sig_c.filter_rows(moving) > 0.5).astype(np.float64)
    still = [dyn.joint_names[j] for j in np.flatnonzero(counted.sum(0) == 0)]
    if still:
        raise ValueError(
            f"calibration: joint(s) {', '.join(still)} never move faster than "
            f"{EFFORT_MIN_SPEED:g} rad/s in the recording, so their friction "
            "cannot be calibrated; record a motion that moves every joint")
    best: tuple[float, float, _Array, _Array, _Array] | None = None
    for vc in COULOMB_VELOCITY_CANDIDATES:
        A = _friction_rows(dyn, sig_c, moving, vc)
        theta, e_var, cov = _weighted_fit(A, y, counted)
        rss = float((e_var * counted.sum(0)).sum())
        if best is None or rss < best[0]:
            best = (rss, vc, theta, e_var, cov)
    assert best is not None
    _, vc_best, theta, e_var, cov = best
    fr = tuple(theta.tolist())
    fr_std = tuple(np.sqrt(np.diag(cov) * inflation).tolist())
    e_std = tuple(np.sqrt(e_var).tolist())
    return fr, fr_std, e_std, vc_best


def _effort_only_calibration(ds: Dataset, text: str, base_frame: str, sensor_frame: str,
                             cutoff_hz: float | None, filtering: str, model_name: str
                             ) -> Calibration:
    """:func:`calibrate` for a recording of joint efforts without a wrench."""
    from torch_payload.usecases.identify import _robot_dynamics

    if filtering != "regressor":
        raise ValueError("calibration: a recording without a wrench is calibrated with the "
                         "default filtering ('regressor')")
    sig_c = causal_preprocess(ds, cutoff_hz=cutoff_hz, filtering=filtering)
    rm = _robot_model(model_name, ds, text, base_frame, sensor_frame)
    fr, fr_std, e_std, vc = _effort_friction(ds, text, base_frame, sensor_frame, sig_c, rm)
    e_std = tuple(max(v, lo) for v, lo in zip(e_std, MIN_EFFORT_NOISE_STD, strict=True))
    dyn = _robot_dynamics(text, base_frame, sensor_frame)
    behind = dyn.phi_behind_sensor()
    return Calibration(phi_gripper=behind, wrench_noise_std=tuple(DEFAULT_WRENCH_NOISE_STD),
                       effort_noise_std=e_std, friction=fr, friction_std=fr_std,
                       phi_gripper_covariance=tuple((0.0,) * 10 for _ in range(10)),
                       cutoff_hz=cutoff_hz, filtering=filtering, coulomb_velocity=vc,
                       robot_model=rm, joint_travel=tuple(joint_travel(ds).tolist()))


def _weighted_fit(A: _Array, y: _Array, counted: _Array) -> tuple[_Array, _Array, _Array]:
    """Least squares of rows ``A`` (N, n, p) against ``y`` (N, n), in two passes: unweighted,
    then weighted by each row kind's residual variance over the ``counted`` (N, n) samples.

    Returns:
        the estimate (p,), the residual variance per row kind (n,) and the weighted fit's
        covariance (p, p) (independent samples assumed).
    """
    counted = np.asarray(counted, dtype=np.float64)
    n_rows = np.maximum(counted.sum(0), 1.0)
    Af, yf = A.reshape(-1, A.shape[-1]), y.reshape(-1)
    theta = np.linalg.lstsq(Af, yf, rcond=None)[0]
    var = np.maximum(((y - A @ theta) ** 2 * counted).sum(0) / n_rows, 1e-24)
    w = np.sqrt(np.broadcast_to(1.0 / var, y.shape)).reshape(-1)
    theta = np.linalg.lstsq(Af * w[:, None], yf * w, rcond=None)[0]
    var = np.maximum(((y - A @ theta) ** 2 * counted).sum(0) / n_rows, 1e-24)
    Aw = (A / np.sqrt(var)[None, :, None]).reshape(-1, A.shape[-1])
    cov = np.linalg.pinv(Aw.T @ Aw)
    return theta, var, cov


def _wrench_stream_rows(fast: Any, sig: OnlineSignals, phi_g: torch.Tensor | None
                        ) -> tuple[_Array, _Array]:
    """The F/T route's rows (N, 6, 16): the Newton–Euler regressor of the measurement frame
    and six offsets, against the wrench minus the gripper's (when ``phi_g`` is given),
    both through the pending row filter. The physics is the compiled chain (``fast``,
    :class:`~torch_payload.kinematics.compiled.FastChain`, tested equal to ``SensorKinematics``
    and the torch regressor) on the whole recording; :class:`~torch_payload.usecases.
    online.step.OnlineStep` builds the same rows one sample at a time."""
    Y = fast.wrench_regressor(sig.q, sig.qd, sig.qdd)  # (N, 6, 10)
    y = sig.wrench
    if phi_g is not None:
        y = y - Y @ phi_g.detach().cpu().numpy().astype(np.float64)
    # the offsets' identity block through the filter: every diagonal entry is the same
    # signal (and a zero stays zero), so one column filtered is all of them
    ones = sig.filter_rows(np.ones((len(y), 1)))
    A = np.concatenate((sig.filter_rows(Y), ones[:, :, None] * np.eye(6)), -1)
    return np.ascontiguousarray(A), np.ascontiguousarray(sig.filter_rows(y))


@functools.lru_cache(maxsize=4)
def _chain_dynamics(text: str, base: str, sensor: str) -> Any:
    """The one-pass dynamics (``kinematics.ChainDynamics``), built once per description."""
    from torch_payload.kinematics import ChainDynamics

    return ChainDynamics(6, text, base_frame=base, sensor_frame=sensor)


@functools.lru_cache(maxsize=4)
def _fast_chain(text: str, base: str, sensor: str) -> Any:
    """The compiled per-sample physics (``kinematics.compiled.FastChain``) of the same chain,
    built once per description (its kernels are compiled on first use and kept)."""
    from torch_payload.kinematics.compiled import FastChain

    return FastChain(_chain_dynamics(text, base, sensor))


def _fast_kinematics(text: str, base: str, sensor: str) -> Any:
    """The compiled per-sample kinematics alone, the F/T route's: the one the batch
    identification builds and caches (:func:`torch_payload.usecases.identify.
    _fast_kinematics`)."""
    from torch_payload.usecases.identify import _fast_kinematics as shared

    return shared(text, base, sensor)


def _effort_stream_rows(fast: Any, sig: OnlineSignals
                        ) -> tuple[_Array, _Array, _Array]:
    """The effort route's payload rows (N, 6, 10) against the efforts minus the URDF's
    torques, with a joint's row zero while it is slower than :data:`EFFORT_MIN_SPEED`, both
    through the pending row filter (a weight applied to both sides before a linear filter
    keeps the equation); the friction columns that go with them: :func:`_friction_rows`.
    The physics is the compiled one-pass chain (``fast``, :class:`~torch_payload.kinematics.
    fast.FastChain`, tested equal to :class:`~torch_payload.kinematics.ChainDynamics` and
    the link-by-link ``RobotDynamics``) on the whole recording.

    Returns:
        payload rows, measurements, and the (N, 6) 0/1 mask of the samples that counted.
    """
    tau, Yp = fast.effort_terms(sig.q, sig.qd, sig.qdd)
    moving = (np.abs(sig.qd) >= EFFORT_MIN_SPEED).astype(np.float64)  # rows the model explains
    y = (sig.effort - tau) * moving
    return (np.ascontiguousarray(sig.filter_rows(Yp * moving[..., None])),
            np.ascontiguousarray(sig.filter_rows(y)), moving)


def _friction_rows(dyn: Any, sig: OnlineSignals, moving: _Array, coulomb_velocity: float
                   ) -> _Array:
    """The friction columns (N, 6, 12) of :func:`_effort_stream_rows`' rows, the same mask
    and filter (the filter acts column by column, so they can be built apart)."""
    from torch_payload.kinematics.dynamics import check_coulomb_velocity

    vc = check_coulomb_velocity(coulomb_velocity)
    qd = sig.qd
    n = qd.shape[-1]
    if n != dyn.n_joints:
        raise ValueError(f"sig: expected {dyn.n_joints} joints, got {n}")
    shape = np.sign(qd) if vc == 0.0 else np.tanh(qd / vc)
    # dyn.friction_regressor's non-zero columns (joint j: 2 j viscous, 2 j + 1 Coulomb),
    # masked and filtered; the zero ones stay zero through the filter
    cols = sig.filter_rows(np.stack((qd * moving, shape * moving), -1))  # (N, n, 2)
    out = np.zeros((len(qd), n, 2 * n))
    j = np.arange(n)
    out[:, j, 2 * j] = cols[..., 0]
    out[:, j, 2 * j + 1] = cols[..., 1]
    return out
