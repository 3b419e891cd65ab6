"""PX4 vehicles through MAVSDK: ``MavsdkDriver``, and ``emulator``, a PX4-like MAVLink vehicle.

The driver is imported on first use, so the emulator (pymavlink only) loads without MAVSDK.
"""


def __getattr__(name: str):
    if name == "MavsdkDriver":
        from .driver import MavsdkDriver

        return MavsdkDriver
    raise AttributeError(name)


__all__ = ["MavsdkDriver"]
