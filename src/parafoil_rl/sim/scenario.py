"""Scenarios as data: TOML files that describe the area, target, no-fly zones, wind and vehicle.

The paper's two environments ship as `scenarios/env1.toml` and `scenarios/env2.toml` inside
the package. Anywhere a scenario name is accepted, a path to a user's own file works too.
Loading validates every field and raises `ScenarioError` with one message that names the file,
the field and the problem.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from parafoil_rl.sim.validate import (  # noqa: F401  (ScenarioError, read_toml: public here too)
    ScenarioError,
    check_keys,
    data_file,
    fail,
    file_name,
    is_regular_file,
    number,
    read_toml,
    shadowed_warning,
    within,
)

SHIPPED = ("env1", "env2")

# Bounds on a scenario (docs/reliability.md): what the tools handle in seconds, with float32 state.
MAX_COORD = 1e6  # m; |x|, |y| of the area, target and zones
MAX_AREA_SIDE = 1e5  # m
MAX_ALTITUDE = 1e4  # m
DT_RANGE = (0.01, 60.0)  # s
MAX_FLIGHT_STEPS = 20_000  # altitude / (sink_rate dt): steps of one flight
MAX_ZONES = 200  # a plan (policy or OCP) with this many zones answers in seconds
MIN_FREE_SHARE = 0.01  # share of the area outside every zone, where starts are drawn
REWARD_KINDS = ("precision", "paper")


@dataclass(frozen=True)
class Zone:
    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class RewardConfig:
    """Reward constants (docs/model.md, "Reward"; see docs/design.md for the choice of K and M)."""

    K: float = 100.0  # terminal reward scale, K > 50
    M: float = -100.0  # crash / miss penalty, M < 0
    # the glide mismatch d (reward and observation) with the ground speed toward the target instead
    # of the airspeed; a file that does not set it gets True for kind "precision", False for "paper"
    wind_aware: bool = True
    # "precision" (ours, the default) or "paper" (eq. 21's tiers); docs/design.md, "The precision reward"
    kind: str = "precision"
    precision_scale: float = 5.0  # m; e-folding length of the precision peak
    precision_weight: float = 100.0  # height of the precision peak at 0 m
    clearance_weight: float = 0.0  # weight of the potential-based clearance shaping (0: off)
    clearance_margin: float = 30.0  # m; clearance to a zone or edge below which the potential falls
    shaping_gamma: float = 0.99  # discount of the clearance shaping; set it to the learner's gamma


@dataclass(frozen=True)
class VehicleConfig:
    airspeed: float = 7.5
    sink_rate: float = 3.7
    min_turn_radius: float = 20.0
    yaw_rate_bias: float = 0.0
    actuator_lag: float = 0.0
    dt: float = 1.0


@dataclass(frozen=True)
class Scenario:
    name: str
    area: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max
    target: tuple[float, float]
    altitude: float
    wind: tuple[float, float]
    zones: tuple[Zone, ...]
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    description: str = ""
    source: str = "<memory>"

    @property
    def flight_time(self) -> float:
        return self.altitude / self.vehicle.sink_rate

    def start_problem(self, x: float, y: float) -> str | None:
        """Why (x, y) cannot start a flight (non-finite, outside the area, inside zone i), or None.

        The one check behind `plan`, the Gymnasium `reset(options={"start": ...})` and the OCP.
        Zones are numbered from 0, in file order.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            return f"start ({x}, {y}) must be finite numbers"
        x0, x1, y0, y1 = self.area
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return (
                f"start ({x:g}, {y:g}) lies outside the area x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}] "
                f"of scenario '{self.name}'"
            )
        for i, z in enumerate(self.zones):
            d = math.hypot(x - z.x, y - z.y)
            if d < z.radius:
                return (
                    f"start ({x:g}, {y:g}) lies inside no-fly zone {i} (centre ({z.x:g}, {z.y:g}), radius "
                    f"{z.radius:g} m; {z.radius - d:.1f} m inside) of scenario '{self.name}'"
                )
        return None

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some top-level fields changed (`vehicle=`, `reward=`, ...), re-validated."""
        data = asdict(self)
        data.update({k: (asdict(v) if hasattr(v, "__dataclass_fields__") else v) for k, v in changes.items()})
        return _build(data, self.source)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------------------------
# Loading and validation

_TOP_KEYS = {"name", "description", "area", "target", "start", "wind", "no_fly_zones", "vehicle", "reward"}
_REQUIRED = {"area", "target", "start"}


def scenario_path(name_or_path: str | Path) -> Path:
    """Resolve a shipped scenario name (`env1`) or a file path to a path that exists."""
    text = str(name_or_path)
    if text in SHIPPED:
        shadowed_warning(text, "scenario")
        return Path(str(resources.files("parafoil_rl.sim") / "scenarios" / f"{text}.toml"))
    return data_file(text, "scenario", ScenarioError, f"shipped scenarios: {', '.join(SHIPPED)}")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by shipped name or path. Raises `ScenarioError`."""
    path = scenario_path(name_or_path)
    data = read_toml(path, "scenario", hint=f" (at most {MAX_ZONES} zones)")
    # The on-disk layout nests start altitude and zones; flatten it to the dataclass layout.
    flat = _from_file_layout(data, path)
    return _build(flat, str(path), default_name=path.stem)


def _from_file_layout(data: dict, path: Path) -> dict:
    src = str(path)
    check_keys(src, "", data, _TOP_KEYS, _REQUIRED)
    area = check_keys(
        src, "area", data["area"], {"x_min", "x_max", "y_min", "y_max"}, {"x_min", "x_max", "y_min", "y_max"}
    )
    target = check_keys(src, "target", data["target"], {"x", "y"}, {"x", "y"})
    start = check_keys(src, "start", data["start"], {"altitude"}, {"altitude"})
    wind = check_keys(src, "wind", data.get("wind", {}), {"x", "y", "z"}, set())
    if number(src, "wind.z", wind.get("z", 0.0)) != 0.0:
        fail(src, "wind.z", "vertical wind is not modelled (the sink rate is fixed); set it to 0")
    zones = data.get("no_fly_zones", [])
    if not isinstance(zones, list):
        fail(src, "no_fly_zones", "must be an array of tables ([[no_fly_zones]])")
    for i, zone in enumerate(zones):
        check_keys(src, f"no_fly_zones[{i}]", zone, {"x", "y", "radius"}, {"x", "y", "radius"})
    return {
        "name": data.get("name", path.stem),
        "description": data.get("description", ""),
        "area": (area["x_min"], area["x_max"], area["y_min"], area["y_max"]),
        "target": (target["x"], target["y"]),
        "altitude": start["altitude"],
        "wind": (wind.get("x", 0.0), wind.get("y", 0.0)),
        "zones": [dict(z) for z in zones],
        "vehicle": data.get("vehicle", {}),
        "reward": data.get("reward", {}),
    }


def _build(data: dict, source: str, default_name: str = "scenario") -> Scenario:
    src = source
    name = file_name(src, "name", data.get("name", default_name))
    description = data.get("description", "")
    if not isinstance(description, str):
        fail(src, "description", "must be a string")

    x_min, x_max, y_min, y_max, tx, ty = _area_and_target(data, src)
    altitude = number(src, "start.altitude", data["altitude"])
    if altitude <= 0:
        fail(src, "start.altitude", f"must be > 0, got {altitude}")
    within(src, "start.altitude", altitude, 0.0, MAX_ALTITUDE, " m")
    wx, wy = (number(src, f"wind.{k}", v) for k, v in zip("xy", data["wind"]))

    zones = _zones(data, src, (x_min, x_max, y_min, y_max), (tx, ty))
    vehicle = _vehicle(data, src, altitude, (wx, wy))
    reward = _reward(data, src)
    free = free_share((x_min, x_max, y_min, y_max), zones)
    if free < MIN_FREE_SHARE:
        fail(
            src,
            "no_fly_zones",
            f"the zones cover {1 - free:.2%} of the area; at least {MIN_FREE_SHARE:.0%} must be free to draw starts",
        )

    return Scenario(
        name=name,
        area=(x_min, x_max, y_min, y_max),
        target=(tx, ty),
        altitude=altitude,
        wind=(wx, wy),
        zones=tuple(zones),
        vehicle=vehicle,
        reward=reward,
        description=description,
        source=src,
    )


def _area_and_target(data: dict, src: str) -> tuple[float, float, float, float, float, float]:
    x_min, x_max, y_min, y_max = (
        number(src, f"area.{k}", v) for k, v in zip(("x_min", "x_max", "y_min", "y_max"), data["area"])
    )
    for k, v in zip(("x_min", "x_max", "y_min", "y_max"), (x_min, x_max, y_min, y_max)):
        within(src, f"area.{k}", v, -MAX_COORD, MAX_COORD, " m")
    if not (x_max > x_min):
        fail(src, "area.x_max", f"must be greater than area.x_min ({x_max} <= {x_min})")
    if not (y_max > y_min):
        fail(src, "area.y_max", f"must be greater than area.y_min ({y_max} <= {y_min})")
    for k, side in (("x", x_max - x_min), ("y", y_max - y_min)):
        if not 1.0 <= side <= MAX_AREA_SIDE:
            fail(src, "area", f"{k} extent must lie in [1, {MAX_AREA_SIDE:g}] m, got {side:g}")

    tx, ty = (number(src, f"target.{k}", v) for k, v in zip("xy", data["target"]))
    if not (x_min <= tx <= x_max and y_min <= ty <= y_max):
        fail(src, "target", f"({tx}, {ty}) lies outside the area")
    return x_min, x_max, y_min, y_max, tx, ty


def _zones(data: dict, src: str, area: tuple[float, float, float, float], target: tuple[float, float]) -> list[Zone]:
    x_min, x_max, y_min, y_max = area
    tx, ty = target
    if not isinstance(data["zones"], (list, tuple)):
        fail(src, "no_fly_zones", "must be an array of tables ([[no_fly_zones]])")
    if len(data["zones"]) > MAX_ZONES:
        fail(src, "no_fly_zones", f"{len(data['zones'])} zones; at most {MAX_ZONES} are supported")
    zones = []
    for i, z in enumerate(data["zones"]):
        if not isinstance(z, dict):
            fail(src, f"no_fly_zones[{i}]", "must be a table with x, y, radius")
        zx = number(src, f"no_fly_zones[{i}].x", z.get("x"))
        zy = number(src, f"no_fly_zones[{i}].y", z.get("y"))
        zr = number(src, f"no_fly_zones[{i}].radius", z.get("radius"))
        if zr <= 0:
            fail(src, f"no_fly_zones[{i}].radius", f"must be > 0, got {zr}")
        if not (x_min <= zx <= x_max and y_min <= zy <= y_max):
            fail(src, f"no_fly_zones[{i}]", f"centre ({zx}, {zy}) lies outside the area")
        if math.hypot(tx - zx, ty - zy) <= zr:
            fail(src, "target", f"({tx}, {ty}) lies inside no_fly_zones[{i}]")
        zones.append(Zone(zx, zy, zr))
    return zones


def _vehicle(data: dict, src: str, altitude: float, wind: tuple[float, float]) -> VehicleConfig:
    wx, wy = wind
    vehicle_data = data.get("vehicle", {})
    check_keys(src, "vehicle", vehicle_data, set(VehicleConfig.__dataclass_fields__), set())
    vehicle = VehicleConfig(**{k: number(src, f"vehicle.{k}", v) for k, v in vehicle_data.items()})
    for key in ("airspeed", "sink_rate", "min_turn_radius", "dt"):
        if getattr(vehicle, key) <= 0:
            fail(src, f"vehicle.{key}", f"must be > 0, got {getattr(vehicle, key)}")
    if vehicle.actuator_lag < 0:
        fail(src, "vehicle.actuator_lag", f"must be >= 0, got {vehicle.actuator_lag}")
    within(src, "vehicle.dt", vehicle.dt, *DT_RANGE, " s")
    within(src, "vehicle.airspeed", vehicle.airspeed, 1e-3, 200.0, " m/s")
    within(src, "vehicle.sink_rate", vehicle.sink_rate, 1e-3, 100.0, " m/s")
    within(src, "vehicle.min_turn_radius", vehicle.min_turn_radius, 1e-2, MAX_AREA_SIDE, " m")
    within(src, "vehicle.yaw_rate_bias", vehicle.yaw_rate_bias, -10.0, 10.0, " rad/s")
    within(src, "vehicle.actuator_lag", vehicle.actuator_lag, 0.0, 1e3, " s")
    steps = altitude / (vehicle.sink_rate * vehicle.dt)
    if steps > MAX_FLIGHT_STEPS:
        fail(
            src,
            "start.altitude",
            f"a flight would take {steps:,.0f} steps (altitude / (sink_rate dt)); at most {MAX_FLIGHT_STEPS:,} "
            "are supported: lower the altitude or raise vehicle.dt",
        )
    if math.hypot(wx, wy) >= vehicle.airspeed:
        fail(src, "wind", f"wind speed {math.hypot(wx, wy):.2f} m/s must be below the airspeed {vehicle.airspeed} m/s")
    return vehicle


def _reward(data: dict, src: str) -> RewardConfig:
    reward_data = data.get("reward", {})
    check_keys(src, "reward", reward_data, set(RewardConfig.__dataclass_fields__), set())
    reward_kwargs: dict[str, Any] = {}
    for k, v in reward_data.items():
        if k == "kind":
            if v not in REWARD_KINDS:
                fail(src, "reward.kind", f"must be one of {', '.join(map(repr, REWARD_KINDS))}, got {v!r}")
            reward_kwargs[k] = v
        elif k == "wind_aware":
            if not isinstance(v, bool):
                fail(src, "reward.wind_aware", f"must be true or false, got {v!r}")
            reward_kwargs[k] = v
        else:
            reward_kwargs[k] = number(src, f"reward.{k}", v)
    reward_kwargs.setdefault("wind_aware", reward_kwargs.get("kind", "precision") == "precision")
    reward = RewardConfig(**reward_kwargs)
    if reward.K <= 50:
        fail(src, "reward.K", f"must be > 50 (paper eq. 21), got {reward.K}")
    if reward.M >= 0:
        fail(src, "reward.M", f"must be < 0 (paper eq. 21), got {reward.M}")
    for key in ("precision_scale", "clearance_margin"):
        if getattr(reward, key) <= 0:
            fail(src, f"reward.{key}", f"must be > 0, got {getattr(reward, key)}")
    for key in ("precision_weight", "clearance_weight"):
        if getattr(reward, key) < 0:
            fail(src, f"reward.{key}", f"must be >= 0, got {getattr(reward, key)}")
    if not 0 < reward.shaping_gamma <= 1:
        fail(src, "reward.shaping_gamma", f"must lie in (0, 1], got {reward.shaping_gamma}")
    for key in ("K", "M", "precision_scale", "precision_weight", "clearance_weight", "clearance_margin"):
        within(src, f"reward.{key}", getattr(reward, key), -1e6, 1e6)
    return reward


def free_share(area, zones, grid: int = 200) -> float:
    """Share of `area` outside every zone, on a grid x grid lattice of cell centres."""
    import numpy as np

    x0, x1, y0, y1 = area
    xs = x0 + (np.arange(grid) + 0.5) / grid * (x1 - x0)
    ys = y0 + (np.arange(grid) + 0.5) / grid * (y1 - y0)
    px, py = np.meshgrid(xs, ys)
    free = np.ones(px.shape, bool)
    for z in zones:
        free &= (px - z.x) ** 2 + (py - z.y) ** 2 >= z.radius**2
    return float(free.mean())


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """A `Scenario` from `Scenario.to_dict()` (e.g. stored in a run's config.json), validated."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: must be a table, got {type(data).__name__}")
    d = dict(data)
    for key in ("area", "target", "altitude"):
        if key not in d:
            raise ScenarioError(f"{source}: field '{key}': missing")
    for key, n in (("area", 4), ("target", 2), ("wind", 2)):
        value = d.get(key, (0.0, 0.0))
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ScenarioError(f"{source}: field '{key}': must be a list of {n} numbers")
    d.setdefault("wind", (0.0, 0.0))
    d.setdefault("zones", [])
    d.pop("source", None)
    try:
        return _build(d, source)
    except (TypeError, AttributeError) as exc:
        raise ScenarioError(f"{source}: not a scenario ({exc})") from None


WORLD_FIELDS = ("area", "target", "altitude", "wind", "zones", "vehicle")


def world_of(data: dict) -> dict:
    """The world content of a scenario dict (area, target, altitude, wind, zones, vehicle) as
    plain floats: what a planner's fitness depends on. The [reward] table is a training choice
    and the name a label; neither is part of it. Fields missing from an older manifest get the
    defaults they had."""
    out: dict[str, Any] = {}
    out["area"] = [float(v) for v in data["area"]]
    out["target"] = [float(v) for v in data["target"]]
    out["altitude"] = float(data["altitude"])
    out["wind"] = [float(v) for v in data.get("wind", (0.0, 0.0))]
    out["zones"] = [[float(z["x"]), float(z["y"]), float(z["radius"])] for z in data.get("zones", [])]
    vehicle = {**asdict(VehicleConfig()), **(data.get("vehicle") or {})}
    out["vehicle"] = {k: float(v) for k, v in sorted(vehicle.items())}
    return out


def world_difference(a: dict, b: dict, rel: float = 1e-6) -> str | None:
    """The first world field in which scenario dicts `a` and `b` differ (None: the same world)."""
    wa, wb = world_of(a), world_of(b)
    for key in WORLD_FIELDS:
        x, y = wa[key], wb[key]
        if key == "zones" and len(x) != len(y):
            return f"zones ({len(x)} vs {len(y)})"
        if key == "vehicle":
            for k in x:
                if not math.isclose(x[k], y.get(k, math.nan), rel_tol=rel, abs_tol=1e-9):
                    return f"vehicle.{k} ({x[k]:g} vs {y.get(k)})"
            continue
        flat_x = [
            v for item in (x if isinstance(x, list) else [x]) for v in (item if isinstance(item, list) else [item])
        ]
        flat_y = [
            v for item in (y if isinstance(y, list) else [y]) for v in (item if isinstance(item, list) else [item])
        ]
        if len(flat_x) != len(flat_y) or any(
            not math.isclose(p, q, rel_tol=rel, abs_tol=1e-9) for p, q in zip(flat_x, flat_y)
        ):
            return key
    return None


def scenario_sha256(scenario: dict) -> str:
    """The fingerprint of a scenario's content (`Scenario.to_dict()`, or a stored copy of it: a
    run's config.json, a policy manifest, an ONNX file's metadata): its world and reward, less its
    `source` and `description` (SHA-256 of the key-sorted JSON)."""
    content = {k: v for k, v in scenario.items() if k not in ("source", "description")}
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def same_scenario(a: Scenario, b: Scenario, with_reward: bool = False) -> bool:
    """Whether `a` and `b` describe the same world (and, with `with_reward`, the same reward)."""
    if world_difference(a.to_dict(), b.to_dict()) is not None:
        return False
    return not with_reward or a.reward == b.reward
