"""``hail emulate crazyflie``: Crazyflies speaking CRTP over UDP on loopback.

One process serves N Crazyflies on one asyncio loop; Crazyflie i listens on
127.0.0.1:BASE_PORT+i (cflib URI ``udp://127.0.0.1:BASE_PORT+i``), as the firmware's SITL
does, and the real cflib connects to it unmodified. The vehicle is the shared virtual
vehicle model (``hail.model``), flown by the firmware's commanders and supervisor.

Modules, one job each: ``crtp`` (packet framing), ``toc`` (log and param TOCs v2 and
their CRC), ``params`` (the param port), ``log_blocks`` (log blocks and data packets),
``catalog`` (the log variables and parameters this Crazyflie has), ``trajectory`` (the
high-level commander's polynomials as Motions), ``supervisor`` (arming, locking, the info
bits), ``localization`` (external positions and the estimate), ``vehicle`` (setpoint
priority, watchdogs, the high-level planner's states), ``commander`` (decoding of the
commander ports), ``link`` (UDP with faults), ``timers``, ``mocap`` (the emulated
motion-capture stream), ``node`` (one Crazyflie's CRTP services) and ``cli`` (``main``).
docs/crazyflie-emulator.md describes the behaviour and its sources.
"""


def main(argv=None) -> int:
    from .cli import main as run

    return run(argv)
