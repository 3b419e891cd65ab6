"""The run configuration: one YAML file, validated into typed, frozen objects.

Every error names the key path (``vehicles[1].options.max_accel_m_s2``), the bad
value and what was expected.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import UnionType
from typing import Any, Literal, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from . import registry
from .errors import ConfigError


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Point2 = tuple[float, float]
Point3 = tuple[float, float, float]


class OriginConfig(_Model):
    lat_deg: float = Field(ge=-90, le=90)
    lon_deg: float = Field(ge=-180, le=180)
    alt_m: float = 0.0


class GeofenceConfig(_Model):
    frame: Literal["local", "geodetic"] = "local"
    #: local: (x east, y north) metres; geodetic: (lat, lon) degrees
    polygon: list[Point2] = Field(min_length=3)
    altitude_min_m: float = -math.inf
    altitude_max_m: float = math.inf

    @model_validator(mode="after")
    def _band(self):
        if self.altitude_min_m >= self.altitude_max_m:
            raise ValueError("altitude_min_m must be below altitude_max_m")
        return self


class LimitsConfig(_Model):
    max_speed_m_s: float = Field(default=math.inf, gt=0)
    max_vertical_speed_m_s: float = Field(default=math.inf, gt=0)
    clip: bool = False


class ReadinessConfig(_Model):
    max_telemetry_age_s: float = Field(default=1.0, gt=0)


class CommsConfig(_Model):
    model: Literal["disk", "lognormal"] = "disk"
    range_m: float = Field(default=1.0, gt=0)
    horizontal: bool = True  # range measured in the horizontal plane
    path_loss_exponent: float = Field(default=3.0, gt=0)  # lognormal only
    sigma_db: float = Field(default=4.0, ge=0)  # lognormal only
    association_delay_s: float = Field(default=0.0, ge=0)  # link set-up before each exchange
    ground_to_ground: bool = False  # ground nodes hear each other


class WorldConfig(_Model):
    origin: OriginConfig = OriginConfig(lat_deg=0.0, lon_deg=0.0)
    geofence: GeofenceConfig | None = None
    limits: LimitsConfig = LimitsConfig()
    readiness: ReadinessConfig = ReadinessConfig()
    comms: CommsConfig = CommsConfig()


class VehicleDefaults(_Model):
    driver: str | None = None
    options: dict[str, Any] = {}


class VehicleConfig(_Model):
    id: str = Field(min_length=1)
    driver: str | None = None
    address: str | None = None
    start: Point3 | None = None  # local ENU metres (simulated vehicles start here)
    options: dict[str, Any] = {}


class GroundNodeConfig(_Model):
    model_config = ConfigDict(extra="allow", frozen=True)  # algorithm-specific attributes
    id: str = Field(min_length=1)
    position: Point3  # local ENU metres


class AlgorithmConfig(_Model):
    name: str = Field(min_length=1)
    params: dict[str, Any] = {}


class LaunchConfig(_Model):
    altitude_m: float = Field(default=10.0, gt=0)
    separation_m: float = Field(default=2.0, ge=0)  # vehicles layered in altitude
    stagger_s: float = Field(default=2.0, ge=0)  # delay between successive takeoffs
    highest_first: bool = True  # the paper launched the higher vehicle first (downwash)
    timeout_s: float = Field(default=120.0, gt=0)
    tolerance_m: float = Field(default=0.3, gt=0)


class LogConfig(_Model):
    dir: str | None = None
    format: Literal["jsonl", "csv"] = "jsonl"
    states: bool = True


class RunConfig(_Model):
    duration_s: float = Field(gt=0)
    seed: int = 0
    clock: Literal["auto", "virtual", "real"] = "auto"
    autonomy: Literal["when_ready", "manual"] = "when_ready"
    on_stop: Literal["hold", "land"] = "hold"
    connect_timeout_s: float = Field(default=15.0, gt=0)
    launch: LaunchConfig = LaunchConfig()
    log: LogConfig = LogConfig()
    progress: bool = True


class Config(_Model):
    world: WorldConfig = WorldConfig()
    defaults: VehicleDefaults = VehicleDefaults()
    vehicles: list[VehicleConfig] = Field(min_length=1)
    ground_nodes: list[GroundNodeConfig] = []
    algorithm: AlgorithmConfig
    run: RunConfig

    @field_validator("vehicles")
    @classmethod
    def _unique_ids(cls, vehicles):
        seen = set()
        for v in vehicles:
            if v.id in seen:
                raise ValueError(f"duplicate vehicle id '{v.id}'")
            seen.add(v.id)
        return vehicles

    @model_validator(mode="after")
    def _distinct_node_ids(self):
        vehicle_ids = {v.id for v in self.vehicles}
        seen = set()
        for node in self.ground_nodes:
            if node.id in vehicle_ids or node.id in seen:
                raise ValueError(f"ground node id '{node.id}' is already used")
            seen.add(node.id)
        return self

    def driver_of(self, vehicle: VehicleConfig) -> str:
        return vehicle.driver or self.defaults.driver or "sim"

    def options_of(self, vehicle: VehicleConfig) -> dict:
        return {**self.defaults.options, **vehicle.options}


def _loc_path(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _expected(err: dict) -> str:
    return err.get("msg", "").removeprefix("Value error, ")


def _known_keys(model: Any, loc: tuple) -> list[str] | None:
    """The keys allowed in the mapping that holds ``loc``'s last key, when a model describes it."""
    tp = model
    for part in loc[:-1]:
        while get_origin(tp) in (Union, UnionType):  # X | None
            tp = next((a for a in get_args(tp) if a is not type(None)), None)
        if isinstance(part, int):
            args = get_args(tp)
            tp = args[0] if get_origin(tp) in (list, tuple) and args else None
        elif isinstance(tp, type) and issubclass(tp, BaseModel) and part in tp.model_fields:
            tp = tp.model_fields[part].annotation
        else:
            return None
    while get_origin(tp) in (Union, UnionType):
        tp = next((a for a in get_args(tp) if a is not type(None)), None)
    if isinstance(tp, type) and issubclass(tp, BaseModel) and tp.model_config.get("extra") == "forbid":
        return sorted(tp.model_fields)
    return None


def validation_to_config_error(exc: ValidationError, path: str = "", model: Any = None) -> ConfigError:
    errors = exc.errors()
    first = errors[0]
    loc = _loc_path(first["loc"])
    full = ".".join(p for p in (path, loc) if p)
    value = first.get("input") if first["type"] != "missing" else None  # a missing key has no value
    message = f"bad value {value!r}" if first["type"] != "missing" else "missing key"
    expected = _expected(first)
    if first["type"] == "extra_forbidden":
        message = "unknown key"
        known = _known_keys(model, tuple(first["loc"]))
        if known:
            expected = f"one of: {', '.join(known)}"
    err = ConfigError(full, message, value, expected)
    if len(errors) > 1:
        err.args = (f"{err.args[0]} (and {len(errors) - 1} more error{'s' if len(errors) > 2 else ''})",)
    err.all_errors = errors  # type: ignore[attr-defined]
    return err


def validate_model(model: type[BaseModel], data: Any, path: str = "") -> Any:
    try:
        return model.model_validate(data if data is not None else {})
    except ValidationError as exc:
        raise validation_to_config_error(exc, path, model) from None


def parse_config(data: Any, *, check_plugins: bool = True) -> Config:
    """Validate a mapping into a ``Config``; also resolve the driver and algorithm names."""
    if not isinstance(data, dict):
        raise ConfigError("", f"the configuration must be a mapping, not {type(data).__name__}")
    cfg = validate_model(Config, data)
    if check_plugins:
        for i, v in enumerate(cfg.vehicles):
            path = f"vehicles[{i}]"
            named_at = f"{path}.driver" if v.driver or not cfg.defaults.driver else "defaults.driver"
            cls = registry.load_driver(cfg.driver_of(v), named_at)
            try:
                cls.parse_address(v.address)
            except ConfigError as exc:
                err = ConfigError(f"{path}.{exc.path}", str(exc).split(": ", 1)[-1])
                err.value, err.expected = exc.value, exc.expected
                raise err from None
            try:
                cls.parse_options(cfg.options_of(v))
            except ConfigError as exc:
                # Name the key where it was written: the vehicle's own options or the defaults.
                key = exc.path.split(".")[1] if exc.path.startswith("options.") else None
                where = "defaults" if key is not None and key not in v.options and key in cfg.defaults.options \
                    else path
                err = ConfigError(f"{where}.{exc.path}", str(exc).split(": ", 1)[-1])
                err.value, err.expected = exc.value, exc.expected
                raise err from None
        algo = registry.load_algorithm(cfg.algorithm.name)
        params_model = getattr(algo, "Params", None)
        if params_model is not None:
            validate_model(params_model, cfg.algorithm.params, "algorithm.params")
    if cfg.run.autonomy == "manual" and cfg.run.clock == "virtual":
        raise ConfigError("run.autonomy", "manual autonomy needs an operator in real time", "manual",
                          "run.clock 'real' or 'auto' with a real-time driver, or autonomy 'when_ready'")
    return cfg


def load_config(path: str | Path, overrides: dict | None = None, **kw) -> Config:
    """Read and validate a YAML file; ``overrides`` maps dotted keys (``run.seed``) to values."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError("", f"cannot read {p}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError("", f"{p} is not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value)
    return parse_config(data, **kw)


def _set_dotted(data: Any, key: str, value: Any) -> None:
    if not isinstance(data, dict):
        raise ConfigError("", f"the configuration must be a mapping, not {type(data).__name__}")
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        if node.get(part) is None:
            node[part] = {}
        node = node[part]
        if not isinstance(node, dict):
            raise ConfigError(".".join(parts[: i + 1]), f"bad value {node!r}", node, f"a mapping (to set {key})")
    node[parts[-1]] = value
