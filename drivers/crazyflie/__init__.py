"""Crazyflie through Bitcraze's cflib (radio:// and udp:// links).

``CrazyflieDriver`` imports cflib only when it connects; ``emulator`` is a CRTP Crazyflie over UDP.
"""

from .driver import CrazyflieDriver

__all__ = ["CrazyflieDriver"]
