"""``hail emulate px4``: PX4-like MAVLink vehicles over UDP on loopback, in real time.

One process serves N vehicles (system ids 1..N, component 1) on one asyncio loop.
Vehicle i sends to ``127.0.0.1:BASE_PORT+i`` the way PX4 SITL sends to a ground
station or MAVSDK (``udpin://127.0.0.1:BASE_PORT+i``) and replies to whatever
address last sent to it. The vehicle is the virtual-vehicle model the simulator and
the mock share (``hail.model``: kinematics and the flight state machine); faults (loss,
latency, a dropped link, denied commands) are injected from the command line.

Modules, one job each: ``modes`` (PX4 custom modes), ``params`` (the parameter
table), ``setpoints`` (offboard setpoint decoding), ``vehicle`` (PX4's modes,
failsafes and timers over the shared flight model), ``profile`` (``ideal`` and the
``realistic`` numbers calibrated on PX4 SITL), ``commands`` (COMMAND_LONG / COMMAND_INT handling),
``telemetry`` (the streams and their rates), ``timers`` (bounded periodic
timers), ``link`` (UDP with fault injection), ``node`` (one vehicle's MAVLink
endpoint), ``truthlog`` (``--truth-log``) and ``cli`` (``main``). docs/px4-emulator.md
describes both profiles.
"""

from .cli import main

__all__ = ["main"]
