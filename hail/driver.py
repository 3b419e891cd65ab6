"""The driver contract: the small interface every vehicle backend implements.

A driver reports what the vehicle said. It returns normally when the vehicle
accepted a command, raises ``CommandRejected`` (``VEHICLE_REJECTED`` with the
vehicle's own words, or ``UNSUPPORTED``) when it refused, and ``LinkError``
when the link failed. It implements neither the autonomy gate nor the bounds:
the agent does, before anything reaches a driver.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, AsyncIterator, Callable, ClassVar

from .types import Telemetry, Vec3

CAPABILITIES = ("arm", "takeoff", "land", "goto", "velocity", "hold")


@dataclass
class RunContext:
    """What a run shares with every driver it creates.

    ``shared(key, factory)`` gives all vehicles of a driver one resource per run
    (the simulator's world, a radio dongle), created on first use.
    """

    frame: Any  # hail.frames.Frame
    seed: int = 0
    _shared: dict = field(default_factory=dict)

    def shared(self, key: str, factory: Callable[[], Any]) -> Any:
        if key not in self._shared:
            self._shared[key] = factory()
        return self._shared[key]

    def resource(self, key: str) -> Any:
        """The shared resource made under ``key`` (``KeyError`` if none was): for tools that watch a
        run from outside, e.g. a benchmark counting the sim world's events."""
        return self._shared[key]

    async def close_shared(self) -> None:
        for res in reversed(list(self._shared.values())):
            close = getattr(res, "aclose", None)
            if close is not None:
                await close()
        self._shared.clear()


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle as the configuration names it (driver-neutral)."""

    vehicle_id: str
    driver: str
    address: str | None = None
    start: Vec3 | None = None  # local ENU metres, where a simulated vehicle starts
    options: dict = field(default_factory=dict)


class Driver(abc.ABC):
    """Base class of all drivers. Subclasses set the class variables below."""

    #: registry name (``sim``, ``mavsdk``, ``crazyflie``)
    name: ClassVar[str] = ""
    #: True when the driver does no real I/O and may run on the virtual-time loop
    virtual: ClassVar[bool] = False
    #: commands the driver implements, a subset of ``CAPABILITIES``
    capabilities: ClassVar[frozenset[str]] = frozenset(CAPABILITIES)
    #: one-line description for ``hail drivers``
    summary: ClassVar[str] = ""
    #: pydantic model validating ``VehicleSpec.options`` (None: no options)
    Options: ClassVar[type | None] = None

    def __init__(self, spec: VehicleSpec, context: RunContext):
        self.spec = spec
        self.context = context

    @property
    def vehicle_id(self) -> str:
        return self.spec.vehicle_id

    # -- lifecycle ---------------------------------------------------------
    @abc.abstractmethod
    async def connect(self, timeout_s: float = 10.0) -> None:
        """Open the link and wait for the vehicle; raise ``LinkError`` on timeout."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release every resource; safe to call twice."""

    # -- telemetry ---------------------------------------------------------
    @abc.abstractmethod
    def telemetry(self) -> AsyncIterator[Telemetry]:
        """The one upstream of samples; the agent fans it out to subscribers."""

    def push_telemetry(self, callback: Callable[[Telemetry], None]) -> bool:
        """Optional: deliver each sample by calling ``callback`` at once instead of through
        ``telemetry()``. In-process drivers (the simulator) accept and return True; the
        agent then needs no pump task. Drivers doing I/O keep the default (False)."""
        return False

    def sample(self) -> Telemetry | None:
        """The state at this instant, if the driver can compute it (the simulator can)."""
        return None

    def stopping_time_s(self, speed_m_s: float) -> float:
        """Seconds from a hold at ``speed_m_s`` to standstill (0: the vehicle stops at once).

        The agent's fence guard sends its hold this much earlier (half of it: braking
        at constant deceleration covers speed * time / 2)."""
        return 0.0

    # -- commands ----------------------------------------------------------
    @abc.abstractmethod
    async def arm(self) -> None: ...

    @abc.abstractmethod
    async def takeoff(self, altitude_m: float) -> None:
        """Climb to ``altitude_m`` (local up). Returns once accepted, not when reached."""

    @abc.abstractmethod
    async def land(self) -> None: ...

    @abc.abstractmethod
    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        """Fly straight to ``target`` (local ENU) at ``speed_m_s`` ground speed."""

    @abc.abstractmethod
    async def set_velocity(self, velocity: Vec3) -> None:
        """Fly at ``velocity`` (local ENU m/s) until told otherwise."""

    @abc.abstractmethod
    async def hold(self) -> None:
        """Stop and hold the current position."""

    @classmethod
    def parse_address(cls, address: str | None) -> Any:
        """Check the configured address (``ConfigError`` with path ``address`` if wrong)."""
        return address

    @classmethod
    def min_height_m(cls, options: Any) -> float:
        """The lowest layer (local z, m) this driver's vehicles may be launched to, given the parsed
        ``options``: above the origin, where the configuration puts the ground."""
        return 0.0

    @classmethod
    def parse_options(cls, options: dict) -> Any:
        """Validate ``options`` with ``cls.Options``; errors name the key."""
        if cls.Options is None:
            if options:
                from .errors import ConfigError

                raise ConfigError("options", f"driver '{cls.name}' takes no options", options)
            return None
        from .config import validate_model

        return validate_model(cls.Options, options, path="options")
