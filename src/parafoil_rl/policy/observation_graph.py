"""The planner's observation as a JAX function of the navigation state, written for the ONNX
exporter: `parafoil-rl export --state-input` puts it in front of the network, so the file takes
what a flight computer has (position, heading, last action, turn rate, the wind and sink-rate
estimate) and returns the action.

Why a second implementation: `env.observation` uses two constructs jax2onnx does not convert
(`jnp.full` of a traced shape, and the nearest-zone insertion in a `fori_loop` over traced
values), and rewriting it would put the simulator's bit-identical trajectories at risk. This one
follows `policy/observation_numpy.py` line by line in float32 (the nearest zones by `lax.top_k`,
which keeps the lower index first on ties, as numpy's stable sort does), with the scenario's
constants taken from the file's metadata. tests/policy/test_observation_graph.py checks it
against `env.observation`.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp

from parafoil_rl.policy.observation_numpy import MIN_BEARING_DISTANCE, MIN_UNIT_DISTANCE

STATE_NAMES = ("x", "y", "z", "heading", "prev_action", "turn_rate")  # the `state` input's columns
ESTIMATE_NAMES = ("wind_x", "wind_y", "sink_rate")  # the `estimate` input's columns


def _glide_speed(dx, dy, dist, wind_x, wind_y, airspeed: float, wind_aware: bool):
    if not wind_aware:
        return jnp.zeros_like(dist) + airspeed
    floor = jnp.maximum(dist, MIN_UNIT_DISTANCE)
    w_par = wind_x * (dx / floor) + wind_y * (dy / floor)
    w_perp2 = jnp.maximum(wind_x**2 + wind_y**2 - w_par**2, 0.0)
    return jnp.maximum(jnp.sqrt(jnp.maximum(airspeed**2 - w_perp2, 0.0)) + w_par, 0.0)


def _nearest_zones(x, y, c, s, meta: Mapping, scale: float) -> list:
    n_obs = int(meta["n_zone_obs"])
    rows = [list(map(float, z)) for z in meta["zones"]]
    rows += [[0.0, 0.0, -1.0]] * max(n_obs - len(rows), 0)
    zones = jnp.asarray(rows, jnp.float32)
    zx, zy, zr = zones[:, 0] - x[:, None], zones[:, 1] - y[:, None], zones[:, 2]
    active = zr > 0
    clearance = jnp.where(active, jnp.sqrt(zx**2 + zy**2) - zr, 2.0 * scale)
    fwd = jnp.where(active, zx * c[:, None] + zy * s[:, None], 0.0)
    left = jnp.where(active, -zx * s[:, None] + zy * c[:, None], 0.0)
    _, order = jax.lax.top_k(-clearance, n_obs)  # least clearance first
    picked = [jnp.take_along_axis(v, order, axis=-1) / scale for v in (fwd, left, clearance)]
    return [picked[k][:, i] for i in range(n_obs) for k in range(3)]


def observation(state, estimate, meta: Mapping):
    """(B, obs_size) float32 observations of `state` (B, 6), columns STATE_NAMES, and `estimate`
    (B, 3), columns ESTIMATE_NAMES (pass the scenario's wind and nominal sink rate without an
    estimator). `meta` is an exported file's metadata (`observation_numpy.parse_metadata`)."""
    x, y, z, heading, prev_action, turn_rate = (state[:, i] for i in range(6))
    wind_x, wind_y, sink = estimate[:, 0], estimate[:, 1], estimate[:, 2]
    scale, fine, airspeed = float(meta["obs_scale"]), float(meta["fine_scale"]), float(meta["airspeed"])
    c, s = jnp.cos(heading), jnp.sin(heading)
    dx, dy = float(meta["target"][0]) - x, float(meta["target"][1]) - y
    dist = jnp.sqrt(dx**2 + dy**2)
    speed = _glide_speed(dx, dy, dist, wind_x, wind_y, airspeed, bool(meta["wind_aware"]))
    mismatch = z / sink * speed - dist
    fwd, left = dx * c + dy * s, -dx * s + dy * c
    bearing = jnp.maximum(dist, MIN_BEARING_DISTANCE)
    head = [
        dx / scale,
        dy / scale,
        fwd / scale,
        left / scale,
        dist / scale,
        jnp.tanh(fwd / fine),
        jnp.tanh(left / fine),
        fwd / bearing,
        left / bearing,
        (mismatch + dist) / scale,
        mismatch / scale,
        jnp.tanh(mismatch / fine),
        c,
        s,
        prev_action,
        turn_rate / float(meta["max_turn_rate"]),
        wind_x / airspeed,
        wind_y / airspeed,
    ]
    x0, x1, y0, y1 = (float(v) for v in meta["area"])
    edges = [(x - x0) / scale, (x1 - x) / scale, (y - y0) / scale, (y1 - y) / scale]
    return jnp.stack(head + _nearest_zones(x, y, c, s, meta, scale) + edges, axis=-1).astype(jnp.float32)
