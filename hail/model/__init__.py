"""The virtual-vehicle model that the simulator, the mock driver and every emulator share.

``kinematics``: analytic motion (segments, and the planners for goto, velocity, hold and
vertical moves). ``flight``: the flight state machine (armed, in the air, ground contact).
``response``: a second-order point mass flown by a PX4-like cascade on an estimate (the
realistic emulator profiles). ``estimate``: the error of an autopilot's position estimate.
"""

from .flight import Flight, Refused
from .estimate import EstimateError, EstimateSpec, Wander
from .kinematics import Motion, Segment, plan_goto, plan_hold, plan_velocity, plan_vertical, until_ground
from .response import CascadeGains, PointMass, ramped_climb

__all__ = ["CascadeGains", "EstimateError", "EstimateSpec", "Flight", "Motion", "PointMass", "Refused", "Segment",
           "Wander", "plan_goto", "plan_hold", "plan_velocity", "plan_vertical", "ramped_climb", "until_ground"]
