"""The virtual-vehicle model that the simulator, the mock driver and every emulator share.

``kinematics``: analytic motion (segments, and the planners for goto, velocity, hold and
vertical moves). ``flight``: the flight state machine (armed, in the air, ground contact).
"""

from .flight import Flight, Refused
from .kinematics import Motion, Segment, plan_goto, plan_hold, plan_velocity, plan_vertical, until_ground

__all__ = ["Flight", "Motion", "Refused", "Segment", "plan_goto", "plan_hold", "plan_velocity", "plan_vertical",
           "until_ground"]
