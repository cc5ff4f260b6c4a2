"""A distribution of scenarios, sampled inside `jit`: one planner for any scenario.

The ranges live in a TOML file (`sim/scenario_ranges.toml`, shipped; a user's own file works
anywhere): a rectangular area with sides in [side_min, side_max] and its south-west corner at
the origin; the target uniform at least `target_margin` inside the edges; a number of circular
no-fly zones drawn uniformly in [zones_min, zones_max] (or with the relative `zones_weights`, one
per count from zones_min up), radii uniform in [radius_min, radius_max],
centres uniform over the area with each zone's edge at least `target_clearance` from the target
(zones may overlap each other and overhang the edges); the start altitude uniform in
[altitude_min, altitude_max]; a constant wind of speed uniform in [wind_min, wind_max] from a
uniform direction. Starts are drawn by `env.reset` as for any scenario: uniform over the area,
outside every zone.

`sample_params(key, ranges)` returns `EnvParams` with `MAX_ZONES` zone slots (unused ones are
padding, radius -1), so that every draw has the same shape and a batch of scenarios is one
`vmap`. `to_scenario` turns a draw into an ordinary `Scenario`, and `write_scenario` writes it as
a scenario TOML file that `load_scenario` reads back to the identical `EnvParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, ScenarioError, Zone, scenario_from_dict
from parafoil_rl.sim.validate import data_file, fail, number, read_toml

MAX_ZONES = 6  # zone slots of a sampled scenario: the largest zones_max a ranges file may ask for
ZONE_TRIES = 64  # rejection draws per zone centre (a centre too near the target is drawn again)


@dataclass(frozen=True)
class Ranges:
    """The scenario distribution (module docstring; docs/generalist.md)."""

    side_min: float = 400.0
    side_max: float = 800.0
    target_margin: float = 40.0
    zones_min: int = 0
    zones_max: int = 6
    radius_min: float = 20.0
    radius_max: float = 80.0
    target_clearance: float = 20.0
    altitude_min: float = 300.0
    altitude_max: float = 700.0
    wind_min: float = 0.0
    wind_max: float = 3.0
    zones_weights: tuple[float, ...] = ()
    """Relative weights of the zone counts zones_min, zones_min + 1, ..., zones_max; empty (or all
    equal, which is the same distribution): uniform, drawn as before the field existed."""
    source: str = "<default>"

    def __post_init__(self):
        weights = tuple(float(w) for w in self.zones_weights)
        if weights and len(weights) != self.zones_max - self.zones_min + 1:
            fail(
                self.source,
                "zones_weights",
                f"needs one weight per zone count {self.zones_min}..{self.zones_max} "
                f"({self.zones_max - self.zones_min + 1}), got {len(weights)}",
            )
        if len(set(weights)) == 1:  # uniform: keep randint's draws (the same numbers as without it)
            weights = ()
        object.__setattr__(self, "zones_weights", weights)  # a hashable tuple: Ranges is static under jit

    def problems(self, scenario: Scenario) -> list[str]:
        """Where `scenario` lies outside these ranges: one line per field, naming the range."""
        out = []
        x0, x1, y0, y1 = scenario.area
        for name, side in (("area x extent", x1 - x0), ("area y extent", y1 - y0)):
            if not self.side_min <= side <= self.side_max:
                out.append(f"{name} {side:g} m outside [{self.side_min:g}, {self.side_max:g}] m")
        tx, ty = scenario.target
        inset = min(tx - x0, x1 - tx, ty - y0, y1 - ty)
        if inset < self.target_margin:
            out.append(f"target {inset:g} m from an edge, less than target_margin {self.target_margin:g} m")
        n = len(scenario.zones)
        if not self.zones_min <= n <= self.zones_max:
            out.append(f"no_fly_zones: {n} zones outside [{self.zones_min}, {self.zones_max}]")
        elif self.zones_weights and self.zones_weights[n - self.zones_min] == 0:
            out.append(f"no_fly_zones: {n} zones, a count of weight 0 in zones_weights")
        for i, z in enumerate(scenario.zones):
            if not self.radius_min <= z.radius <= self.radius_max:
                out.append(
                    f"no_fly_zones[{i}].radius {z.radius:g} m outside [{self.radius_min:g}, {self.radius_max:g}] m"
                )
            gap = math.hypot(z.x - tx, z.y - ty) - z.radius
            if gap < self.target_clearance:
                out.append(
                    f"no_fly_zones[{i}] {gap:.1f} m from the target, less than target_clearance {self.target_clearance:g} m"
                )
        if not self.altitude_min <= scenario.altitude <= self.altitude_max:
            out.append(
                f"start.altitude {scenario.altitude:g} m outside [{self.altitude_min:g}, {self.altitude_max:g}] m"
            )
        w = math.hypot(*scenario.wind)
        if not self.wind_min <= w <= self.wind_max:
            out.append(f"wind speed {w:g} m/s outside [{self.wind_min:g}, {self.wind_max:g}] m/s")
        return out


def ranges_path(name_or_path: str | Path | None) -> Path:
    if name_or_path is None or str(name_or_path) == "default":
        return Path(str(resources.files("parafoil_rl.sim") / "scenario_ranges.toml"))
    return data_file(str(name_or_path), "scenario ranges", ScenarioError)


def load_ranges(name_or_path: str | Path | None = None) -> Ranges:
    """The shipped ranges (None or "default") or a user's TOML file. Raises `ScenarioError`."""
    path = ranges_path(name_or_path)
    src = str(path)
    data = read_toml(path, "ranges")
    allowed = {f.name for f in fields(Ranges)} - {"source"}
    values = {}
    for key, value in data.items():
        if key not in allowed:
            fail(src, key, f"unknown key (allowed: {', '.join(sorted(allowed))})")
        if key == "zones_weights":
            values[key] = _weights(src, value)
            continue
        values[key] = number(src, key, value)
        if values[key] < 0:
            fail(src, key, f"must be >= 0, got {values[key]:g}")
    for key in ("zones_min", "zones_max"):
        if key in values:
            if values[key] != int(values[key]):
                fail(src, key, f"must be a whole number, got {values[key]:g}")
            values[key] = int(values[key])
    r = Ranges(**values, source=src)
    for lo, hi in (
        ("side_min", "side_max"),
        ("zones_min", "zones_max"),
        ("radius_min", "radius_max"),
        ("altitude_min", "altitude_max"),
        ("wind_min", "wind_max"),
    ):
        if getattr(r, lo) > getattr(r, hi):
            fail(src, lo, f"must be <= {hi} ({getattr(r, lo):g} > {getattr(r, hi):g})")
    if r.zones_max > MAX_ZONES:
        fail(src, "zones_max", f"at most {MAX_ZONES} (the sampler's zone slots), got {r.zones_max}")
    if r.side_min <= 2 * r.target_margin:
        fail(src, "target_margin", f"must leave room for the target: 2 x {r.target_margin:g} >= side_min")
    if r.side_min <= 0 or r.altitude_min <= 0 or r.radius_min <= 0:
        fail(src, "side_min", "side_min, altitude_min and radius_min must be > 0")
    if r.wind_max >= 7.5:
        fail(src, "wind_max", "must be below the airspeed (7.5 m/s)")
    return r


def _weights(src: str, value) -> tuple[float, ...]:
    """`zones_weights` as a tuple of finite numbers >= 0 with a positive sum."""
    if not isinstance(value, list) or not value:
        got = "an empty list" if isinstance(value, list) else type(value).__name__
        fail(src, "zones_weights", f"must be a non-empty list of numbers, got {got}")
    weights = tuple(number(src, f"zones_weights[{i}]", w) for i, w in enumerate(value))
    if min(weights) < 0 or sum(weights) <= 0:
        fail(src, "zones_weights", "must be >= 0 with a positive sum")
    return weights


def sample_params(key, ranges: Ranges, template: env.EnvParams | None = None, count_weights=None) -> env.EnvParams:
    """One scenario of the distribution as `EnvParams` (jit/vmap-able; `ranges` is static data).

    The vehicle and the reward come from `template` (default: env1's, the nominal vehicle and the
    precision reward). `count_weights` (an array of zones_max - zones_min + 1 relative weights,
    may be traced: a curriculum's) replaces the ranges' zone-count weights."""
    template = env.default_params if template is None else template
    r = ranges
    k_side, k_target, k_count, k_zones, k_alt, k_wind = jax.random.split(key, 6)
    side = jax.random.uniform(k_side, (2,), minval=r.side_min, maxval=r.side_max)
    target = jax.random.uniform(k_target, (2,), minval=r.target_margin, maxval=side - r.target_margin)
    if count_weights is not None:
        w = jnp.asarray(count_weights, jnp.float32)
        count = r.zones_min + jax.random.choice(k_count, w.shape[0], p=w / jnp.sum(w))
    elif r.zones_weights:
        total = sum(r.zones_weights)  # normalised in float64 first: tiny or huge weights stay finite
        p = jnp.asarray([w / total for w in r.zones_weights], jnp.float32)
        count = r.zones_min + jax.random.choice(k_count, len(r.zones_weights), p=p)
    else:  # uniform: the draw every run before zones_weights made (the same numbers)
        count = jax.random.randint(k_count, (), r.zones_min, r.zones_max + 1)

    def zone(k):
        k_r, k_c = jax.random.split(k)
        radius = jax.random.uniform(k_r, minval=r.radius_min, maxval=r.radius_max)

        def draw(kk):
            return jax.random.uniform(kk, (2,), minval=0.0, maxval=side)

        def cond(c):
            _, centre, tries = c
            return (jnp.linalg.norm(centre - target) < radius + r.target_clearance) & (tries < ZONE_TRIES)

        def body(c):
            kk, _, tries = c
            kk, sub = jax.random.split(kk)
            return kk, draw(sub), tries + 1

        kk, first = jax.random.split(k_c)
        _, centre, _ = jax.lax.while_loop(cond, body, (kk, draw(first), jnp.int32(0)))
        ok = jnp.linalg.norm(centre - target) >= radius + r.target_clearance  # else the slot stays empty
        return jnp.concatenate([centre, jnp.where(ok, radius, -1.0)[None]])

    zones = jax.vmap(zone)(jax.random.split(k_zones, MAX_ZONES))
    zones = jnp.where((jnp.arange(MAX_ZONES) < count)[:, None], zones, jnp.asarray([0.0, 0.0, -1.0]))
    pad = max(env.N_ZONE_OBS, MAX_ZONES) - MAX_ZONES
    zones = jnp.concatenate([zones, jnp.tile(jnp.asarray([[0.0, 0.0, -1.0]]), (pad, 1))]).astype(jnp.float32)
    altitude = jax.random.uniform(k_alt, minval=r.altitude_min, maxval=r.altitude_max)
    k_speed, k_dir = jax.random.split(k_wind)
    speed = jax.random.uniform(k_speed, minval=r.wind_min, maxval=r.wind_max)
    direction = jax.random.uniform(k_dir, minval=0.0, maxval=2 * jnp.pi)
    f = jnp.float32
    return template._replace(
        area=jnp.stack([f(0.0), side[0], f(0.0), side[1]]).astype(jnp.float32),
        target=target.astype(jnp.float32),
        zones=zones,
        wind=(speed * jnp.stack([jnp.cos(direction), jnp.sin(direction)])).astype(jnp.float32),
        altitude=altitude.astype(jnp.float32),
        start_altitude_low=altitude.astype(jnp.float32),
    )


def max_steps(ranges: Ranges, template: env.EnvParams | None = None) -> int:
    """Steps of the longest flight the distribution can draw (sizes a rollout over sampled scenarios)."""
    template = env.default_params if template is None else template
    return env.max_steps(template._replace(altitude=jnp.float32(ranges.altitude_max)))


def to_scenario(params: env.EnvParams, name: str, description: str = "") -> Scenario:
    """A sampled (concrete) `EnvParams` as an ordinary, validated `Scenario` (nominal vehicle, the
    precision reward)."""
    a = [float(v) for v in np.asarray(params.area)]
    zones = [Zone(float(z[0]), float(z[1]), float(z[2])) for z in np.asarray(params.zones) if z[2] > 0]
    data = {
        "name": name,
        "description": description,
        "area": tuple(a),
        "target": tuple(float(v) for v in np.asarray(params.target)),
        "altitude": float(params.altitude),
        "wind": tuple(float(v) for v in np.asarray(params.wind)),
        "zones": [{"x": z.x, "y": z.y, "radius": z.radius} for z in zones],
    }
    return scenario_from_dict(data, source=f"<sampled {name}>")


def _f(v: float) -> str:
    return repr(float(v))  # shortest repr that reads back to the same double (and float32)


def scenario_toml(s: Scenario) -> str:
    """`s` as a scenario file (the layout of the shipped env1.toml)."""
    x0, x1, y0, y1 = s.area
    lines = [
        f"# Sampled from the scenario distribution (parafoil-rl scenarios sample); {s.description}".rstrip("; "),
        f'name = "{s.name}"',
        f'description = "{s.description}"',
        "",
        "[area]",
        f"x_min = {_f(x0)}",
        f"x_max = {_f(x1)}",
        f"y_min = {_f(y0)}",
        f"y_max = {_f(y1)}",
        "",
        "[start]",
        f"altitude = {_f(s.altitude)}",
        "",
        "[target]",
        f"x = {_f(s.target[0])}",
        f"y = {_f(s.target[1])}",
        "",
        "[wind]",
        f"x = {_f(s.wind[0])}",
        f"y = {_f(s.wind[1])}",
    ]
    for z in s.zones:
        lines += ["", "[[no_fly_zones]]", f"x = {_f(z.x)}", f"y = {_f(z.y)}", f"radius = {_f(z.radius)}"]
    return "\n".join(lines) + "\n"


def write_scenario(s: Scenario, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(scenario_toml(s))
    tmp.replace(path)
    return path


_sample_batch = jax.jit(lambda keys, r: jax.vmap(lambda k: sample_params(k, r))(keys), static_argnums=1)


def sample_scenarios(n: int, seed: int, ranges: Ranges, prefix: str = "sampled") -> list[Scenario]:
    """`n` scenarios of the distribution from `seed` (the same seed, the same scenarios)."""
    batch = _sample_batch(jax.random.split(jax.random.PRNGKey(seed), n), ranges)
    out = []
    for i in range(n):
        p = jax.tree_util.tree_map(lambda a, i=i: a[i] if np.ndim(a) else a, batch)
        out.append(to_scenario(p, f"{prefix}-{seed}-{i:04d}", f"seed {seed}, draw {i}"))
    return out
