"""HAIL: write a swarm algorithm once against the mobility agent, run it in the
simulator, in emulation, or on PX4 and Crazyflie vehicles by changing the config."""

from . import clock
from .agent import Command, MobilityAgent
from .algorithm import Algorithm, AlgorithmContext
from .assembly import Run, build_run
from .bounds import Bounds, Geofence, Limits
from .config import Config, load_config, parse_config
from .driver import Driver, RunContext, VehicleSpec
from .errors import (
    ArrivalTimeout,
    AutonomyTimeout,
    CommandCancelled,
    CommandRejected,
    ConfigError,
    DeadlockError,
    DriverError,
    HailError,
    LinkError,
    LivelockError,
    PluginNotFound,
    Reason,
    WaitTimeout,
)
from .events import Event, EventStream
from .frames import Frame
from .recorder import Recorder
from .runner import RunResult, run, run_async
from .swarm import Swarm
from .together import together
from .types import Geodetic, State, Telemetry, Vec3
from .vehicle import Vehicle
from .vloop import VirtualTimeLoop, run_virtual

__version__ = "0.1.0"

__all__ = [
    "Algorithm", "AlgorithmContext", "ArrivalTimeout", "AutonomyTimeout", "Bounds", "Command",
    "CommandCancelled", "CommandRejected", "Config", "ConfigError", "DeadlockError", "Driver", "DriverError",
    "Event", "EventStream", "Frame", "Geodetic", "Geofence", "HailError", "Limits", "LinkError", "LivelockError",
    "MobilityAgent", "PluginNotFound", "Reason", "Recorder", "Run", "RunContext", "RunResult", "State",
    "Swarm", "Telemetry", "Vec3", "Vehicle", "VehicleSpec", "VirtualTimeLoop", "WaitTimeout", "build_run",
    "clock", "load_config", "parse_config", "run", "run_async", "run_virtual", "together",
]
