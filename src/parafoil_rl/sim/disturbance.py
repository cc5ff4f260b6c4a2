"""Disturbances: wind the planner does not know, and a vehicle that differs from its model.

A *disturbance* is a TOML file (shipped: `calm`, `moderate`, `strong` in `sim/disturbances/`;
a path to a user's own file works anywhere a name does). Every field is optional and 0 by
default (docs/robustness.md, "The disturbance model"):

    wind_bias_std       m/s   per axis, an unknown constant wind offset drawn per flight
    gust_std            m/s   per axis, stationary std of a first-order Gauss-Markov gust
    gust_time_constant  s     its correlation time (> 0 when gust_std > 0)
    shear               -     mean wind scales as (z / z0) ** shear, z0 = the start altitude
    airspeed_rel_std    -     true airspeed = nominal x (1 + N(0, std)), drawn per flight
    sink_rate_rel_std   -     the same for the sink rate
    yaw_rate_bias_std   rad/s a constant yaw-rate bias drawn per flight
    actuator_lag        s     a first-order lag of the turn rate the planner does not model

Each flight's draw is a pure function of one PRNG key carried in its state (`FlightDisturbance`),
so the same key gives the same wind and vehicle whatever the planner does, and every planner of
a comparison can fly the very same disturbance. The gust is integrated exactly per step:
g' = a g + sqrt(1 - a^2) sigma eps with a = exp(-h / T), which has stationary std sigma and
autocorrelation exp(-|lag| / T) for any step length h. Per-flight relative errors are
truncated at 3 std so that a vehicle never flies backward or climbs.

A disturbance with every field 0 (`calm`) is the nominal model: `make_params` then leaves
`EnvParams.disturbance` as None and the simulator runs exactly the nominal code.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.sim.scenario import ScenarioError
from parafoil_rl.sim.validate import data_file, fail, number, read_toml, shadowed_warning, within

SHIPPED = ("calm", "moderate", "strong")
TRUNCATE = 3.0  # per-flight relative errors are clipped to +- TRUNCATE std
# field -> (upper bound, unit): what the model stays physical under (a 20% rel std truncated at
# 3 std leaves 40% of the nominal speed)
BOUNDS = {
    "wind_bias_std": (5.0, " m/s"),
    "gust_std": (5.0, " m/s"),
    "gust_time_constant": (1000.0, " s"),
    "shear": (1.0, ""),
    "airspeed_rel_std": (0.2, ""),
    "sink_rate_rel_std": (0.2, ""),
    "yaw_rate_bias_std": (0.1, " rad/s"),
    "actuator_lag": (10.0, " s"),
}


class DisturbanceError(ScenarioError):
    """A disturbance file is missing, malformed, or out of the model's range."""


@dataclass(frozen=True)
class Disturbance:
    """A disturbance level, as read from its TOML file (module docstring for each field)."""

    name: str = "calm"
    wind_bias_std: float = 0.0
    gust_std: float = 0.0
    gust_time_constant: float = 0.0
    shear: float = 0.0
    airspeed_rel_std: float = 0.0
    sink_rate_rel_std: float = 0.0
    yaw_rate_bias_std: float = 0.0
    actuator_lag: float = 0.0
    description: str = ""
    source: str = "<memory>"

    @property
    def is_calm(self) -> bool:
        """Every field 0: the nominal model."""
        return all(getattr(self, k) == 0.0 for k in BOUNDS)

    def scaled(self, factor: float) -> Disturbance:
        """Every std (and the shear and lag) times `factor`; the gust time constant stays."""
        return replace(self, **{k: getattr(self, k) * factor for k in BOUNDS if k != "gust_time_constant"})

    def to_dict(self) -> dict:
        return asdict(self)


def disturbance_path(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    if text in SHIPPED:
        shadowed_warning(text, "disturbance")
        return Path(str(resources.files("parafoil_rl.sim") / "disturbances" / f"{text}.toml"))
    return data_file(text, "disturbance", DisturbanceError, f"shipped disturbances: {', '.join(SHIPPED)}")


def load_disturbance(name_or_path: str | Path | Disturbance | None) -> Disturbance:
    """Load and validate a disturbance by shipped name or path (None: calm). Raises `DisturbanceError`."""
    if isinstance(name_or_path, Disturbance):
        return name_or_path
    if name_or_path is None:
        return Disturbance()
    path = disturbance_path(name_or_path)
    data = read_toml(path, "disturbance", DisturbanceError)
    return disturbance_from_dict(data, str(path), default_name=path.stem)


def disturbance_from_dict(data, source: str = "<dict>", default_name: str = "disturbance") -> Disturbance:
    """Validate a parsed disturbance table. Raises `DisturbanceError` naming the field."""
    try:
        return _build(data, source, default_name)
    except DisturbanceError:
        raise
    except ScenarioError as exc:  # the shared field checks raise the scenario error type
        raise DisturbanceError(str(exc)) from None


def _build(data, source: str, default_name: str) -> Disturbance:
    if not isinstance(data, dict):
        raise DisturbanceError(f"{source}: must be a table, got {type(data).__name__}")
    allowed = {f.name for f in fields(Disturbance)} - {"source"}
    for key in data:
        if key not in allowed:
            fail(source, key, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    values = {}
    for key, (hi, unit) in BOUNDS.items():
        if key in data:
            values[key] = number(source, key, data[key])
            within(source, key, values[key], 0.0, hi, unit)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            fail(source, key, f"must be a string, got {type(data[key]).__name__}")
    if values.get("gust_std", 0.0) > 0 and values.get("gust_time_constant", 0.0) <= 0:
        fail(source, "gust_time_constant", "must be > 0 when gust_std > 0 (the gusts' correlation time, s)")
    return Disturbance(
        name=data.get("name", default_name), description=data.get("description", ""), source=source, **values
    )


# ---------------------------------------------------------------------------------------------
# In the simulator


class DisturbanceParams(NamedTuple):
    """A disturbance as arrays, in `EnvParams.disturbance` (None there for the nominal model).

    `level_low` / `level_high`: each flight scales every std (and the shear and lag) by a level
    drawn uniformly in [level_low, level_high] (domain randomization; both 1 for one level)."""

    wind_bias_std: jax.Array
    gust_std: jax.Array
    gust_time_constant: jax.Array
    shear: jax.Array
    shear_altitude: jax.Array  # z0 of the shear law: the scenario's start altitude
    airspeed_rel_std: jax.Array
    sink_rate_rel_std: jax.Array
    yaw_rate_bias_std: jax.Array
    actuator_lag: jax.Array
    level_low: jax.Array
    level_high: jax.Array


def to_params(d: Disturbance, shear_altitude: float, levels: tuple[float, float] = (1.0, 1.0)) -> DisturbanceParams:
    f = jnp.float32
    lo, hi = (float(v) for v in levels)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise DisturbanceError(f"disturbance levels must satisfy 0 <= low <= high, got ({lo:g}, {hi:g})")
    return DisturbanceParams(
        **{k: f(getattr(d, k)) for k in BOUNDS}, shear_altitude=f(shear_altitude), level_low=f(lo), level_high=f(hi)
    )


class FlightDisturbance(NamedTuple):
    """One flight's hidden truth (never in the observation): drawn at the start, then the gust
    evolves. `key` drives the gust increments: step k uses fold_in(key, k)."""

    key: jax.Array
    step: jax.Array  # int32 steps flown
    level: jax.Array
    wind_bias: jax.Array  # (2,) m/s
    gust: jax.Array  # (2,) m/s, the gust of the current step
    airspeed_scale: jax.Array
    sink_scale: jax.Array
    yaw_rate_bias: jax.Array  # rad/s


def draw(key, dp: DisturbanceParams) -> FlightDisturbance:
    """The disturbance of one flight, a pure function of `key`."""
    k_level, k_bias, k_gust, k_air, k_sink, k_yaw, k_run = jax.random.split(key, 7)
    level = jax.random.uniform(k_level, minval=dp.level_low, maxval=dp.level_high)
    normal = jax.random.normal

    def rel(k, std):
        return 1.0 + level * std * jnp.clip(normal(k), -TRUNCATE, TRUNCATE)

    return FlightDisturbance(
        key=k_run,
        step=jnp.int32(0),
        level=level,
        wind_bias=level * dp.wind_bias_std * normal(k_bias, (2,)),
        gust=level * dp.gust_std * normal(k_gust, (2,)),  # stationary from the start
        airspeed_scale=rel(k_air, dp.airspeed_rel_std),
        sink_scale=rel(k_sink, dp.sink_rate_rel_std),
        yaw_rate_bias=level * dp.yaw_rate_bias_std * normal(k_yaw),
    )


def true_vehicle(vehicle, fd: FlightDisturbance, dp: DisturbanceParams):
    """The vehicle as it really flies this flight."""
    return vehicle._replace(
        airspeed=vehicle.airspeed * fd.airspeed_scale,
        sink_rate=vehicle.sink_rate * fd.sink_scale,
        yaw_rate_bias=vehicle.yaw_rate_bias + fd.yaw_rate_bias,
        actuator_lag=vehicle.actuator_lag + fd.level * dp.actuator_lag,
    )


def true_wind(wind, z, fd: FlightDisturbance, dp: DisturbanceParams):
    """Wind at altitude z, held over the step: the mean wind (scenario + bias) under the shear law, plus the gust."""
    shear = jnp.power(jnp.maximum(z, 0.0) / dp.shear_altitude, fd.level * dp.shear)
    return (wind + fd.wind_bias) * shear + fd.gust


def advance(fd: FlightDisturbance, h, dp: DisturbanceParams) -> FlightDisturbance:
    """The gust after a step of h seconds (exact first-order Gauss-Markov update)."""
    tau = dp.gust_time_constant
    a = jnp.where(tau > 0, jnp.exp(-h / jnp.maximum(tau, 1e-6)), 0.0)
    eps = jax.random.normal(jax.random.fold_in(fd.key, fd.step), (2,))
    gust = a * fd.gust + jnp.sqrt(jnp.maximum(1.0 - a * a, 0.0)) * fd.level * dp.gust_std * eps
    return fd._replace(step=fd.step + 1, gust=gust)


def slowest_sink_scale(dp: DisturbanceParams | None) -> float:
    """The smallest sink-rate scale a flight can draw (sizes the rollouts; needs concrete params)."""
    if dp is None:
        return 1.0
    return max(1.0 - TRUNCATE * float(dp.level_high) * float(dp.sink_rate_rel_std), 0.05)


def resolved(dp: DisturbanceParams | None) -> dict:
    """The parameters of a disturbance as plain floats (for JSON reports); {} for the nominal model."""
    if dp is None:
        return {}
    return {k: float(v) for k, v in dp._asdict().items()}
