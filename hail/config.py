"""The run configuration: one YAML file, validated into typed, frozen objects.

Every error names the key path (``vehicles[1].options.max_accel_m_s2``), the bad
value and what was expected. All errors of a configuration are collected: the
``ConfigError`` raised names the first and carries every one in ``errors``.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from . import configfile, geometry, registry
from .errors import ConfigError
from .layers import launch_altitudes
from .frames import Frame
from .types import Geodetic


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Point2 = tuple[float, float]
Point3 = tuple[float, float, float]

# Upper bounds on values that would make a run absurd (documented in the README).
MAX_COORD_M = 1e7  # local coordinates: 10,000 km about the origin
MIN_DURATION_S = 1.0
MAX_DURATION_S = 1e7  # about 116 days
MAX_WAIT_S = 86_400.0  # timeouts, delays and staggers: one day
MAX_SEED = 2**63 - 1

#: a local coordinate: finite, within MAX_COORD_M of the origin
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COORD_M, le=MAX_COORD_M)]
Position3 = tuple[Coord, Coord, Coord]


class _Broken(ValueError):
    """A rule a value breaks, stated in full (reported as ``path: rule``); ``key`` names a sub-key."""

    def __init__(self, rule: str, *key: str | int):
        super().__init__(rule)
        self.key = key


class OriginConfig(_Model):
    """The geodetic point of local (0, 0, 0); ``alt_m`` is metres above mean sea level (AMSL)."""

    lat_deg: float = Field(ge=-90, le=90, allow_inf_nan=False)
    lon_deg: float = Field(ge=-180, le=180, allow_inf_nan=False)
    alt_m: float = Field(default=0.0, allow_inf_nan=False)
    #: N: ellipsoid height minus AMSL at the origin (0 treats AMSL as ellipsoid height)
    geoid_separation_m: float = Field(default=0.0, ge=-120, le=100, allow_inf_nan=False)


class GeofenceConfig(_Model):
    frame: Literal["local", "geodetic"] = "local"
    #: local: (x east, y north) metres; geodetic: (lat, lon) degrees. A simple polygon (no crossing edges).
    polygon: list[Point2] = Field(min_length=3)
    altitude_min_m: float = -math.inf
    altitude_max_m: float = math.inf

    @field_validator("polygon")
    @classmethod
    def _simple(cls, polygon, info: ValidationInfo):
        if info.data.get("frame") == "geodetic":
            # Simplicity is checked once projected (WorldConfig): in degrees, a fence across the
            # antimeridian would look self-crossing.
            for i, (lat, lon) in enumerate(polygon):
                if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
                    raise _Broken(f"vertex {i} ({lat:g}, {lon:g}) is not a latitude and longitude "
                                  "(expected finite degrees, lat in [-90, 90], lon in [-180, 180])")
            return polygon
        for i, (x, y) in enumerate(polygon):
            if math.isfinite(x) and math.isfinite(y) and not (abs(x) <= MAX_COORD_M and abs(y) <= MAX_COORD_M):
                raise _Broken(f"vertex {i} ({x:g}, {y:g}) is farther than {MAX_COORD_M:g} m from the origin")
        problem = geometry.polygon_problem(polygon)
        if problem:
            raise _Broken(problem)
        return polygon

    @field_validator("altitude_max_m")
    @classmethod
    def _band(cls, altitude_max_m, info: ValidationInfo):
        # A field (not a model) check, so that it is reported even when the polygon is wrong too.
        altitude_min_m = info.data.get("altitude_min_m")
        if altitude_min_m is not None and not altitude_min_m < altitude_max_m:  # NaN fails too
            raise _Broken(f"altitude_max_m ({altitude_max_m:g}) must be above altitude_min_m ({altitude_min_m:g})")
        return altitude_max_m


class LimitsConfig(_Model):
    max_speed_m_s: float = Field(default=math.inf, gt=0)
    max_vertical_speed_m_s: float = Field(default=math.inf, gt=0)
    clip: bool = False


class ReadinessConfig(_Model):
    max_telemetry_age_s: float = Field(default=1.0, gt=0)
    # a NOT_READY flag (position unknown, not armed, not airborne) must stay bad this long to close the gate
    hold_off_s: float = Field(default=0.5, ge=0, le=60)


class CommsConfig(_Model):
    model: Literal["disk", "lognormal"] = "disk"
    range_m: float = Field(default=1.0, gt=0, le=MAX_COORD_M)
    horizontal: bool = True  # range measured in the horizontal plane
    path_loss_exponent: float = Field(default=3.0, gt=0, le=10)  # lognormal only
    sigma_db: float = Field(default=4.0, ge=0, le=100)  # lognormal only
    association_delay_s: float = Field(default=0.0, ge=0, le=MAX_WAIT_S)  # link set-up before each exchange
    ground_to_ground: bool = False  # ground nodes hear each other


class SafetyConfig(_Model):
    """The safety monitor (hail.safety_monitor): bounds checked on telemetry, trips and recovery."""

    enabled: bool = True
    #: outside the geofence by more than this (m) for fence_for_s trips (0: any excursion)
    fence_margin_m: float = Field(default=0.0, ge=0, le=MAX_COORD_M, allow_inf_nan=False)
    fence_for_s: float = Field(default=0.3, ge=0, le=MAX_WAIT_S, allow_inf_nan=False)
    #: faster than a limit by more than this (m/s) for speed_for_s trips
    speed_margin_m_s: float = Field(default=0.3, ge=0, le=1000, allow_inf_nan=False)
    speed_for_s: float = Field(default=1.0, ge=0, le=MAX_WAIT_S, allow_inf_nan=False)
    #: the recovery point is this far inside the fence's polygon and altitude band
    recovery_inset_m: float = Field(default=1.0, ge=0, le=MAX_COORD_M, allow_inf_nan=False)
    #: the recovery's speed, lowered to world.limits if they are lower
    recovery_speed_m_s: float = Field(default=1.0, gt=0, le=1000, allow_inf_nan=False)
    #: back means within this of the recovery point (and inside, and within the limits)
    recovery_tolerance_m: float = Field(default=1.0, gt=0, le=MAX_COORD_M, allow_inf_nan=False)
    resume: bool = True  # Autonomy Mode back on once recovered (if the trip closed the gate)


class WorldConfig(_Model):
    origin: OriginConfig = OriginConfig(lat_deg=0.0, lon_deg=0.0)
    geofence: GeofenceConfig | None = None
    limits: LimitsConfig = LimitsConfig()
    readiness: ReadinessConfig = ReadinessConfig()
    comms: CommsConfig = CommsConfig()
    safety: SafetyConfig = SafetyConfig()

    @field_validator("geofence")
    @classmethod
    def _projected_fence(cls, fence, info: ValidationInfo):
        origin = info.data.get("origin")
        if fence is None or fence.frame != "geodetic" or origin is None:
            return fence
        frame = Frame(Geodetic(origin.lat_deg, origin.lon_deg, origin.alt_m), origin.geoid_separation_m)
        local = [frame.to_enu((lat, lon, origin.alt_m))[:2] for lat, lon in fence.polygon]
        problem = geometry.polygon_problem(local)
        if problem:
            raise _Broken(f"{problem}, on the local plane about world.origin", "polygon")
        return fence


class VehicleDefaults(_Model):
    driver: str | None = None
    options: dict[str, Any] = {}


class VehicleConfig(_Model):
    id: str = Field(min_length=1)
    driver: str | None = None
    address: str | None = None
    start: Position3 | None = None  # local ENU metres (simulated vehicles start here)
    options: dict[str, Any] = {}


class GroundNodeConfig(_Model):
    model_config = ConfigDict(extra="allow", frozen=True)  # algorithm-specific attributes
    id: str = Field(min_length=1)
    position: Position3  # local ENU metres


class AlgorithmConfig(_Model):
    name: str = Field(min_length=1)
    params: dict[str, Any] = {}


class LaunchConfig(_Model):
    altitude_m: float = Field(default=10.0, gt=0, le=MAX_COORD_M)
    separation_m: float = Field(default=2.0, ge=0, le=MAX_COORD_M)  # vehicles layered in altitude
    stagger_s: float = Field(default=2.0, ge=0, le=MAX_WAIT_S)  # delay between successive takeoffs
    highest_first: bool = True  # the paper launched the higher vehicle first (downwash)
    timeout_s: float = Field(default=120.0, gt=0, le=MAX_WAIT_S)
    tolerance_m: float = Field(default=0.3, gt=0, le=MAX_COORD_M)
    # a vehicle that refuses to arm is asked again for this long (PX4 refuses for seconds after boot)
    arm_timeout_s: float = Field(default=30.0, ge=0, le=MAX_WAIT_S)


LOG_FORMATS = ("jsonl", "csv", "mcap")


class LogConfig(_Model):
    dir: str | None = Field(default=None, min_length=1)
    #: jsonl or csv files, an MCAP file in Foxglove's schemas (mcap, docs/gui.md), or a list: [jsonl, mcap]
    format: str | list[str] = "jsonl"
    states: bool = True

    @field_validator("format", mode="before")
    @classmethod
    def _formats(cls, fmt):
        names = [fmt] if isinstance(fmt, str) else fmt
        if not isinstance(names, list) or not names or not all(isinstance(n, str) and n in LOG_FORMATS for n in names):
            raise _Broken(f"{_short(fmt, 60)} is not jsonl, csv or mcap, nor a list of them such as [jsonl, mcap]")
        if len(set(names)) != len(names) or {"jsonl", "csv"} <= set(names):
            raise _Broken(f"{_short(fmt, 60)}: the formats of a list are distinct, at most one of jsonl and csv")
        return fmt


class RunConfig(_Model):
    # at least a second: the progress display ticks duration_s / 200 apart on the run's clock
    duration_s: float = Field(ge=MIN_DURATION_S, le=MAX_DURATION_S)
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    clock: Literal["auto", "virtual", "real"] = "auto"
    autonomy: Literal["when_ready", "manual"] = "when_ready"
    on_stop: Literal["hold", "land"] = "hold"
    connect_timeout_s: float = Field(default=15.0, gt=0, le=MAX_WAIT_S)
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
        for i, v in enumerate(vehicles):
            if v.id in seen:
                raise _Broken(f"duplicate vehicle id '{v.id}' (expected a different id for each vehicle)", i, "id")
            seen.add(v.id)
        return vehicles

    @model_validator(mode="after")
    def _distinct_node_ids(self):
        vehicle_ids = {v.id for v in self.vehicles}
        seen = set()
        for i, node in enumerate(self.ground_nodes):
            if node.id in vehicle_ids or node.id in seen:
                raise _Broken(f"ground node id '{node.id}' is already used (expected an id no vehicle or other "
                              "ground node has)", "ground_nodes", i, "id")
            seen.add(node.id)
        return self

    @model_validator(mode="after")
    def _inside_the_fence(self):
        """Every start inside the fence, every launch layer inside its altitude band."""
        fence = self.world.geofence
        if fence is None:
            return self
        polygon = fence.polygon
        if fence.frame == "geodetic":
            o = self.world.origin
            frame = Frame(Geodetic(o.lat_deg, o.lon_deg, o.alt_m), o.geoid_separation_m)
            polygon = [frame.to_enu((lat, lon, o.alt_m))[:2] for lat, lon in polygon]
        for i, v in enumerate(self.vehicles):
            if v.start is None:
                continue
            x, y, z = v.start
            if not geometry.contains(polygon, (x, y)):
                raise _Broken(f"start ({x:g}, {y:g}, {z:g}) is outside world.geofence (expected a start "
                              "inside the fence)", "vehicles", i, "start")
            if z > fence.altitude_max_m:
                raise _Broken(f"start altitude {z:g} m is above world.geofence.altitude_max_m "
                              f"({fence.altitude_max_m:g})", "vehicles", i, "start")
        if self.run.autonomy != "when_ready":
            return self
        launch = self.run.launch
        # The layer each vehicle that takes off climbs to; a vehicle placed above the ground starts
        # airborne and keeps its altitude.
        plan = launch_altitudes((v.id for v in self.vehicles), launch.altitude_m, launch.separation_m,
                                launch.highest_first)
        layers = [plan[v.id] for v in self.vehicles if _takes_off(v)]
        if layers and not (fence.altitude_min_m <= min(layers) and max(layers) <= fence.altitude_max_m):
            raise _Broken(f"the launch layers ({min(layers):g} to {max(layers):g} m) leave the fence's altitude "
                          f"band ({fence.altitude_min_m:g} to {fence.altitude_max_m:g} m)", "run", "launch",
                          "altitude_m")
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
            text = str(part)
            out += ("." if out else "") + (text if len(text) <= 60 else f"{text[:40]}...({len(text)} characters)")
    return out


def _expected(err: dict) -> str:
    return err.get("msg", "").removeprefix("Value error, ").removeprefix("Input should be ")


def _required(model: Any, loc: tuple) -> str:
    """What a missing key should hold, from the model's annotation of it."""
    tp = _type_at(model, loc[:-1])
    field = tp.model_fields.get(loc[-1]) if isinstance(tp, type) and issubclass(tp, BaseModel) else None
    ann = _unwrap(field.annotation) if field is not None else None
    origin = get_origin(ann) or ann
    names = {float: "a number", int: "an integer", str: "a string", bool: "true or false", list: "a list",
             tuple: "a list", dict: "a mapping"}
    if isinstance(origin, type) and issubclass(origin, BaseModel):
        return "a mapping: this key is required"
    return f"{names.get(origin, 'a value')}: this key is required"


def _unwrap(tp):
    while get_origin(tp) in (Union, UnionType):  # X | None
        tp = next((a for a in get_args(tp) if a is not type(None)), None)
    return tp


def _type_at(model: Any, loc: tuple):
    tp = model
    for part in loc:
        tp = _unwrap(tp)
        if isinstance(part, int):
            args = get_args(tp)
            tp = args[0] if get_origin(tp) in (list, tuple) and args else None
        elif isinstance(tp, type) and issubclass(tp, BaseModel) and part in tp.model_fields:
            tp = tp.model_fields[part].annotation
        else:
            return None
    return _unwrap(tp)


def _known_keys(model: Any, loc: tuple) -> list[str] | None:
    """The keys allowed in the mapping that holds ``loc``'s last key, when a model describes it."""
    tp = _type_at(model, loc[:-1])
    if isinstance(tp, type) and issubclass(tp, BaseModel) and tp.model_config.get("extra") == "forbid":
        return sorted(tp.model_fields)
    return None


def _short(value: Any, limit: int = 100) -> str:
    """A value's repr cut to one readable piece (a config can hold huge values)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 20]}... ({len(text)} characters)"


def _one_error(err: dict, path: str, model: Any) -> ConfigError:
    loc = tuple(err["loc"])
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, _Broken):
        loc += cause.key
    full = ".".join(p for p in (path, _loc_path(loc)) if p)
    if err["type"] == "missing":  # a missing key has no value
        out = ConfigError(full, "missing key", None, _required(model, loc))
    elif isinstance(cause, _Broken):
        out = ConfigError(full, str(cause), err.get("input"))
    elif err["type"] == "value_error" and isinstance(err.get("input"), dict):  # a rule over a whole mapping
        out = ConfigError(full, _expected(err), err.get("input"))
    elif err["type"] == "extra_forbidden":
        known = _known_keys(model, loc)
        out = ConfigError(full, "unknown key", err.get("input"), f"one of: {', '.join(known)}" if known
                          else _expected(err))
    else:
        value = err.get("input")
        out = ConfigError(full, f"bad value {_short(value)}", value, _expected(err))
    return out


def _grouped(errors: list[ConfigError]) -> ConfigError:
    """One error to raise for several: the first (same type), saying how many more, all in ``errors``."""
    first = errors[0]
    err = Exception.__new__(type(first))  # keeps the type (PluginNotFound) and path, value, expected
    err.__dict__.update(vars(first))
    err.args = first.args
    if len(errors) > 1:
        more = len(errors) - 1
        err.args = (f"{first} (and {more} more error{'s' if more > 1 else ''})",)
    err.errors = tuple(errors)  # type: ignore[attr-defined]
    return err


def errors_of(exc: ConfigError) -> tuple[ConfigError, ...]:
    """Every error a ``ConfigError`` stands for, each one line."""
    return getattr(exc, "errors", None) or (exc,)


def _config_errors(exc: ValidationError, path: str = "", model: Any = None) -> list[ConfigError]:
    return [_one_error(e, path, model) for e in exc.errors()]


def validation_to_config_error(exc: ValidationError, path: str = "", model: Any = None) -> ConfigError:
    return _grouped(_config_errors(exc, path, model))


def validate_model(model: type[BaseModel], data: Any, path: str = "") -> Any:
    try:
        return model.model_validate(data if data is not None else {})
    except ValidationError as exc:
        raise validation_to_config_error(exc, path, model) from None


def parse_config(data: Any, *, check_plugins: bool = True) -> Config:
    """Validate a mapping into a ``Config``; also resolve the driver and algorithm names.

    Raises one ``ConfigError`` for all the errors found (see ``errors_of``).
    """
    if not isinstance(data, dict):
        raise ConfigError("", f"the configuration must be a mapping, not {type(data).__name__}")
    errors: list[ConfigError] = []
    cfg = None
    try:
        cfg = Config.model_validate(data)
    except ValidationError as exc:
        errors += _config_errors(exc, "", Config)
    if check_plugins:
        defaults, vehicles, algorithm = (cfg.defaults, list(enumerate(cfg.vehicles)), cfg.algorithm) if cfg \
            else _valid_parts(data)
        errors += _plugin_errors(defaults, vehicles, algorithm, cfg)
    if cfg is not None and check_plugins and cfg.run.clock == "virtual" and not errors:
        real = sorted({d for v in cfg.vehicles if not getattr(registry.load_driver(d := cfg.driver_of(v)), "virtual",
                                                                   False)})
        if real:
            errors.append(ConfigError("run.clock", f"virtual time needs every driver to be virtual ({', '.join(real)} "
                                      "is real-time)", "virtual", "'auto' or 'real' with real-time drivers"))
    if cfg is not None and check_plugins and not errors:
        errors += _layer_errors(cfg)
    if cfg is not None and cfg.run.autonomy == "manual" and cfg.run.clock == "virtual":
        errors.append(ConfigError("run.autonomy", "manual autonomy needs an operator in real time", "manual",
                                  "run.clock 'real' or 'auto' with a real-time driver, or autonomy 'when_ready'"))
    if errors:
        raise _grouped(errors)
    return cfg


def _takes_off(v: VehicleConfig) -> bool:
    return v.start is None or v.start[2] <= 0


def _layer_errors(cfg: Config) -> list[ConfigError]:
    """A launch layer below the height a vehicle's driver needs (a GPS vehicle's: its altitude estimate
    wanders and its home lies off the origin), found now rather than as a refused takeoff in flight."""
    lc = cfg.run.launch
    layers = launch_altitudes((v.id for v in cfg.vehicles), lc.altitude_m, lc.separation_m, lc.highest_first)
    errors = []
    for v in filter(_takes_off, cfg.vehicles):
        cls = registry.load_driver(cfg.driver_of(v))
        minimum_m = cls.min_height_m(cls.parse_options({**cfg.defaults.options, **v.options}))
        if layers[v.id] < minimum_m:
            errors.append(ConfigError(
                "run.launch", f"{v.id} would fly its layer at {layers[v.id]:g} m, below the {minimum_m:g} m that "
                f"driver '{cls.name}' needs (its options.min_height_m)", layers[v.id],
                f"altitude_m and separation_m that put the lowest layer at {minimum_m:g} m or more"))
    return errors


def _valid_parts(data: dict):
    """The parts the plugin checks need, from a configuration that failed validation elsewhere."""
    def valid(model, value):
        try:
            return model.model_validate(value if value is not None else {})
        except ValidationError:
            return None  # already reported

    defaults = valid(VehicleDefaults, data.get("defaults"))
    raw = data.get("vehicles")
    vehicles = [(i, v) for i, item in enumerate(raw) if (v := valid(VehicleConfig, item)) is not None] \
        if isinstance(raw, list) and defaults is not None else []
    return defaults, vehicles, valid(AlgorithmConfig, data.get("algorithm"))


def _plugin_errors(defaults, vehicles, algorithm, cfg: Config | None = None) -> list[ConfigError]:
    """Driver names, addresses and options of each vehicle; the algorithm's name and parameters.

    The parameters are validated with the context ``{"config": cfg}`` (None when the rest of the
    configuration is invalid), so that an algorithm can check them against the world (speed limits,
    radio range, ground nodes)."""
    errors: list[ConfigError] = []
    for i, v in vehicles:
        path = f"vehicles[{i}]"
        named_at = f"{path}.driver" if v.driver or not defaults.driver else "defaults.driver"
        try:
            cls = registry.load_driver(v.driver or defaults.driver or "sim", named_at)
        except ConfigError as exc:
            if not any(str(e) == str(exc) for e in errors):  # a bad default driver: once
                errors.append(exc)
            continue
        try:
            cls.parse_address(v.address)
        except ConfigError as exc:
            errors.extend(_moved(e, f"{path}.{e.path}") for e in errors_of(exc))
        try:
            cls.parse_options({**defaults.options, **v.options})
        except ConfigError as exc:
            for e in errors_of(exc):
                # Name the key where it was written: the vehicle's own options or the defaults.
                key = e.path.split(".")[1] if e.path.startswith("options.") else None
                where = "defaults" if key is not None and key not in v.options and key in defaults.options \
                    else path
                moved = _moved(e, f"{where}.{e.path}")
                if not any(str(m) == str(moved) for m in errors):  # a bad default option: once
                    errors.append(moved)
    if algorithm is not None:
        try:
            algo = registry.load_algorithm(algorithm.name)
        except ConfigError as exc:
            errors.append(exc)
        else:
            params_model = getattr(algo, "Params", None)
            if params_model is not None:
                try:
                    params_model.model_validate(algorithm.params, context={"config": cfg})
                except ValidationError as exc:
                    errors += _config_errors(exc, "algorithm.params", params_model)
    return errors


def _moved(exc: ConfigError, path: str) -> ConfigError:
    """The same error under the key path where the user wrote it."""
    message = str(exc).removeprefix(f"{exc.path}: ") if exc.path else str(exc)
    if exc.expected:
        message = message.removesuffix(f" (expected {exc.expected})")
    return ConfigError(path, message, exc.value, exc.expected)


def load_config(path: str | Path, overrides: dict | None = None, **kw) -> Config:
    """Read and validate a YAML file; ``overrides`` maps dotted keys (``run.seed``) to values."""
    data = configfile.read(path)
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
