"""A simple geometric guidance law: a baseline planner that reads only the observation.

The `simulate` command (`app/simulate.py`) flies it from a few random starts. The law (`guidance_policy`) reads only the observation (env.OBS_NAMES), in priority order:

1. **Edge ahead**: if an area edge is closer than 45 m and the heading points at it, turn
   at full rate away from it (the way that increases the angle to the edge's outward normal).
2. **Zone ahead**: if the nearest no-fly zone is ahead, within 25 m of the straight-ahead line
   and its clearance is under 60 m, turn at full rate away from it.
3. **Loiter**: within 80 m of the target and with more than 30 m of spare glide distance
   (glide_mismatch), circle at full rate to burn altitude.
4. **Home**: otherwise turn toward the target, proportionally to the bearing (saturating at
   45 degrees).

It is a baseline and a smoke test of the simulator, not a planner: it takes no account of the
turn radius when choosing the loiter point and ignores the wind except through the geometry.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import env

_I = {name: i for i, name in enumerate(env.OBS_NAMES)}
EDGE_MARGIN = 45.0  # m
ZONE_MARGIN = 25.0  # m lateral, beyond the radius
ZONE_LOOKAHEAD = 60.0  # m of clearance
LOITER_RADIUS = 80.0  # m from the target
LOITER_SPARE = 30.0  # m of spare glide distance


def guidance_policy(params_unused, obs):
    """Action in [-1, 1] for one observation (jit/vmap-friendly; `params_unused` is ignored)."""
    del params_unused
    L = env.OBS_SCALE
    fwd, left = obs[_I["target_forward"]] * L, obs[_I["target_left"]] * L
    dist = obs[_I["target_distance"]] * L
    spare = obs[_I["glide_mismatch"]] * L
    c, s = obs[_I["heading_cos"]], obs[_I["heading_sin"]]
    heading = jnp.arctan2(s, c)

    bearing = jnp.arctan2(left, fwd)
    a = jnp.clip(bearing / (jnp.pi / 4), -1.0, 1.0)
    a = jnp.where((dist < LOITER_RADIUS) & (spare > LOITER_SPARE), 1.0, a)

    # nearest zone (slot 0): centre ahead, close to the straight-ahead line, and near
    zf, zl, zc = (obs[_I[f"zone0_{k}"]] * L for k in ("forward", "left", "clearance"))
    zr = jnp.sqrt(zf**2 + zl**2) - zc
    zone_ahead = (zf > 0) & (jnp.abs(zl) < zr + ZONE_MARGIN) & (zc < ZONE_LOOKAHEAD) & (zr > 0)
    a = jnp.where(zone_ahead, jnp.where(zl > 0, -1.0, 1.0), a)

    # area edges: west, east, south, north, with outward normals pi, 0, -pi/2, pi/2
    for name, normal in (
        ("edge_west", math.pi),
        ("edge_east", 0.0),
        ("edge_south", -math.pi / 2),
        ("edge_north", math.pi / 2),
    ):
        d = obs[_I[name]] * L
        off = jnp.sin(heading - normal)
        toward = jnp.cos(heading - normal) > -0.2
        a = jnp.where((d < EDGE_MARGIN) & toward, jnp.where(off >= 0, 1.0, -1.0), a)
    return a


_BUCKET = 64  # flights are padded to a multiple of this many steps: one compile per bucket


@partial(jax.jit, static_argnames="n_steps")
def _fly(params, state, n_steps: int):
    def body(st, _):
        a = guidance_policy(None, env.observation(st, params))
        _, nxt, _, _, _ = env.step(None, st, a, params)
        return nxt, a

    return jax.lax.scan(body, state, None, length=n_steps)[1]


def guidance_actions(
    params: env.EnvParams, start, *, altitude: float | None = None, prev_action: float = 0.0, turn_rate: float = 0.0
) -> np.ndarray:
    """The actions of the guidance law flown in the simulator from `start` = (x, y, heading_rad),
    one per decision step until the ground (the OCP's `guidance` initial guess). A flight that
    crashes first keeps the actions it would have flown from where it stopped (the state of a done
    flight is frozen), so the array always covers the whole descent."""
    f = jnp.float32
    state = env.state_at(start[0], start[1], start[2], params)
    state = state._replace(prev_action=f(prev_action), turn_rate=f(turn_rate))
    if altitude is not None:
        state = state._replace(z=f(altitude))
    n = max(1, math.ceil(float(state.z) / float(params.vehicle.sink_rate) / float(params.vehicle.dt) - 1e-6))
    padded = -(-n // _BUCKET) * _BUCKET
    return np.asarray(_fly(params, state, padded), np.float64)[:n]
