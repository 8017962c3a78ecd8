"""The online effort route through the robot model calibrated on the robot alone
(``identify-online --source effort --effort-model calibrated``, the default for efforts
imported as currents times torque constants): the rows of
:mod:`~torch_payload.usecases.effort_calibrated`'s batch route, built causally.

The batch route (:func:`~torch_payload.usecases.effort_calibrated.identify_calibrated`)
subtracts the calibrated model of the robot alone (friction with its shape, rotor inertia,
offsets, load-dependent friction, and the drive gains that the arm's weight calibrates)
from the efforts and fits the payload's torques, scaled by those gains and the load
friction, to what is left. Online the same: per sample the measurement is
``(effort - model(q, qd, qdd)) * moving`` and the payload's rows ``Y_p * (g + mu t
sign(tau_rb)) * moving`` (the load friction's secant at the robot alone's torque, the batch
route's first pass), beside the friction columns, whose unknowns are now the change of each
joint's viscous and Coulomb friction from the model's (prior mean from the calibration's own
rows, about zero), all through the causal row filter of parallel filtering.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torch_payload.usecases.online._constants import EFFORT_MIN_SPEED, _Array
from torch_payload.usecases.online.signals import OnlineSignals

__all__ = ["OnlineRobotModel", "calibrated_effort_rows", "fit_online_robot_model"]


@dataclass(frozen=True)
class OnlineRobotModel:
    """The robot alone as the online effort route subtracts it.

    Attributes:
        model: the :class:`~torch_payload.usecases.effort_calibrated.RobotModel` (its
            calibrated prior, held-out error, gains).
        payload_gain: ``(6,)`` the drive gains that scale the payload's torques
            (:func:`~torch_payload.usecases.effort_calibrated.payload_gains`).
        gain_std: ``(6,)`` their relative std (the estimate's std includes their effect).
    """

    model: Any
    payload_gain: tuple[float, ...]
    gain_std: tuple[float, ...]

    @property
    def prior(self) -> Any:
        return self.model.prior

    def to_dict(self) -> dict[str, Any]:
        """What the JSON says of it: the weight's gains, the payload's, their std, the
        held-out error."""
        m = self.model
        return {"effort_model": "calibrated",
                "gain": {str(j): float(m.gain[j - 1]) for j in m.gain_joints},
                "payload_gain": {str(j + 1): g for j, g in enumerate(self.payload_gain)},
                "gain_std": {str(j + 1): s for j, s in enumerate(self.gain_std)},
                "held_out_rms_Nm": m.held_out_rms.tolist()}


def fit_online_robot_model(cal: Any, urdf: str, base_frame: str, sensor_frame: str,
                           gain_std: float) -> OnlineRobotModel:
    """The robot model of the calibration recording ``cal`` (:func:`~torch_payload.
    usecases.effort_calibrated.fit_robot_model`, its qd and qdd low-passed first) and the
    payload's gains, the constants' relative std ``gain_std`` where the weight does not
    calibrate a joint better."""
    from torch_payload.usecases.effort_calibrated import fit_robot_model, payload_gains

    model = fit_robot_model(cal, urdf, base_frame, sensor_frame)
    gain, gstd = payload_gains(model, torch.full((6,), float(gain_std), dtype=torch.float64))
    return OnlineRobotModel(model=model, payload_gain=tuple(gain.tolist()),
                            gain_std=tuple(gstd.tolist()))


def _inputs(prior: Any, sig: OnlineSignals) -> torch.Tensor:
    """The prior's input rows ``(N, D)`` from the signals (its q, qd, qdd columns)."""
    n = len(sig.q)
    d = int(max(int(prior.q_index.max()), int(prior.qd_index.max()),
                int(prior.qdd_index.max()))) + 1
    x = torch.zeros(n, d, dtype=torch.float64)
    for idx, a in ((prior.q_index, sig.q), (prior.qd_index, sig.qd),
                   (prior.qdd_index, sig.qdd)):
        x[:, idx] = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))
    return x


def payload_scale(prior: Any, gain: _Array, qd: _Array, tau_rb: _Array) -> _Array:
    """``(N, 6)`` the factor on each joint's payload torque: the drive gain plus the load
    friction's share at the robot alone's torque, ``g + mu t(qd) sign(tau_rb)`` (``mu``
    only where physical, as the batch route takes it)."""
    from torch_payload.kinematics.dynamics import coulomb_term
    from torch_payload.usecases.effort_calibrated import physical_load_friction

    mu = physical_load_friction(prior.load_friction).numpy()
    t = coulomb_term(torch.from_numpy(np.asarray(qd, dtype=np.float64)),
                     prior.coulomb_velocity).numpy()
    return np.asarray(gain) + mu * t * np.sign(tau_rb)


def calibrated_effort_rows(rm: OnlineRobotModel, sig: OnlineSignals
                           ) -> tuple[_Array, _Array, _Array]:
    """The online effort route's payload rows ``(N, 6, 10)`` and measurements ``(N, 6)``
    through the calibrated robot model (module doc), each joint's row zero while it is
    slower than :data:`EFFORT_MIN_SPEED`, both through the pending row filter.

    Returns:
        payload rows, measurements, and the ``(N, 6)`` 0/1 mask of the samples that
        counted.
    """
    prior = rm.prior
    x = _inputs(prior, sig)
    q, qd, qdd = (torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))
                  for a in (sig.q, sig.qd, sig.qdd))
    with torch.no_grad():
        pred = prior(x).numpy()
        tau_rb = prior.chain_torques(prior.chain_state(q, qd, qdd)).numpy()
        Y = prior.payload_regressor(q, qd, qdd).to(torch.float64).numpy()
    scale = payload_scale(prior, np.asarray(rm.payload_gain), sig.qd, tau_rb)
    moving = (np.abs(sig.qd) >= EFFORT_MIN_SPEED).astype(np.float64)
    resid = sig.effort - pred
    Yp = Y * (scale * moving)[..., None]
    return (np.ascontiguousarray(sig.filter_rows(Yp)),
            np.ascontiguousarray(sig.filter_rows(resid * moving)), moving)
