"""Crazyflie through Bitcraze's cflib (radio:// and udp:// links)."""
