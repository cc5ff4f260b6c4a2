"""The planner's observation as a JAX function of the navigation state, written for the ONNX
exporter: `parafoil-rl export --state-input` puts it in front of the network, so the file takes
what a flight computer has (position, heading, last action, turn rate, the wind and sink-rate
estimate) and returns the action.

Why a second implementation: `env.observation` uses two constructs jax2onnx does not convert
(`jnp.full` of a traced shape, and the nearest-zone insertion in a `fori_loop` over traced
values), and rewriting it would put the simulator's bit-identical trajectories at risk. This one
runs `policy/observation_numpy.py`'s own feature functions with jax.numpy, in float32, and only
its nearest-zone selection is its own (`lax.top_k`, which keeps the lower index first on ties,
as numpy's stable sort does); the scenario's constants come from the file's metadata.
tests/policy/test_observation_graph.py checks it against `env.observation`.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp

from parafoil_rl.policy.observation_numpy import edges, target_and_motion

STATE_NAMES = ("x", "y", "z", "heading", "prev_action", "turn_rate")  # the `state` input's columns
ESTIMATE_NAMES = ("wind_x", "wind_y", "sink_rate")  # the `estimate` input's columns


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
    head, (c, s) = target_and_motion(x, y, z, heading, prev_action, turn_rate, wind_x, wind_y, sink, meta, jnp)
    scale = float(meta["obs_scale"])
    features = head + _nearest_zones(x, y, c, s, meta, scale) + edges(x, y, meta)
    return jnp.stack(features, axis=-1).astype(jnp.float32)
