"""Sensor-frame kinematics from a URDF with pytorch-kinematics (pure torch, no MuJoCo).

:class:`SensorKinematics` maps joint states ``(q, qd, qdd)`` to the pose, velocity and
acceleration of the F/T measurement frame, in the measurement frame's axes
(:class:`SensorState`), and gives its geometric Jacobian. :class:`RobotDynamics` gives the
robot's joint torques link by link (the reference), :class:`ChainDynamics` the same in one
recursive Newton–Euler pass. :class:`FastChain` (:mod:`~torch_payload.kinematics.compiled`) is
the same physics compiled to straight-line Python for one sample (tens of microseconds:
what a controller loop calls) or numpy batches; the torch classes stay for autograd and
GPU batches.
"""

from torch_payload.kinematics.chain import ChainDynamics, ChainState, OnePassDynamics
from torch_payload.kinematics.compiled import FastChain
from torch_payload.kinematics.dynamics import RobotDynamics
from torch_payload.kinematics.sensor_kinematics import SensorKinematics, SensorState

__all__ = ["ChainDynamics", "ChainState", "FastChain", "OnePassDynamics", "RobotDynamics",
           "SensorKinematics", "SensorState"]
