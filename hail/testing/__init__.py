"""Test tools: a scriptable ``MockDriver``, the driver conformance suite, pytest fixtures."""

from .conformance import ConformanceReport, check_driver
from .mock import Call, MockDriver

__all__ = ["Call", "ConformanceReport", "MockDriver", "check_driver"]
