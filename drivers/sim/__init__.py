"""The event-driven pure-kinematic simulator driver (virtual time)."""

from .driver import SimDriver
from .world import SimWorld

__all__ = ["SimDriver", "SimWorld"]
