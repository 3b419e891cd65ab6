"""PX4 vehicles through MAVSDK: the driver (to come) and ``emulator``, a PX4-like MAVLink vehicle for tests."""
