"""Test tools: a scriptable ``MockDriver``, the driver conformance suite, pytest fixtures."""

from .conformance import ConformanceReport, check_driver
from .mock import Applied, Call, MockDriver

__all__ = ["Applied", "Call", "ConformanceReport", "MockDriver", "check_driver"]
