"""Sensor-frame kinematics from a URDF with pytorch-kinematics (pure torch, no MuJoCo).

:class:`SensorKinematics` maps joint states ``(q, qd, qdd)`` to the pose, velocity and
acceleration of the F/T measurement frame, in the measurement frame's axes
(:class:`SensorState`), and gives its geometric Jacobian. :class:`RobotDynamics` gives the
robot's joint torques link by link (the reference), :class:`ChainDynamics` the same in one
recursive Newton–Euler pass (what a controller loop calls).
"""

from torch_payload.kinematics.chain import ChainDynamics, ChainState
from torch_payload.kinematics.dynamics import RobotDynamics
from torch_payload.kinematics.sensor_kinematics import SensorKinematics, SensorState

__all__ = ["ChainDynamics", "ChainState", "RobotDynamics", "SensorKinematics", "SensorState"]
