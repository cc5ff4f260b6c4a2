"""A runtime safety shield: the planner may do what it likes, as long as the next state keeps a way out.

One decision (`shield_action`, under `jit`; `shield_batch` for many vehicles at once):

1. fly the planner's action for one step (env.step) and check the successor state: is there
   an escape manoeuvre from it? If so the action is returned unchanged (bit for bit).
2. Otherwise try the candidates `CANDIDATES` (nine actions from -1 to 1), nearest to the
   planner's action first, and return the first whose successor has an escape.
3. If none has (the state itself has no escape: the start was unavoidable, or wind broke the
   guarantee), return the first action of the manoeuvre that survives longest.

It reports whether it overrode (steps 2 or 3).

The escape family is feasibility.py's, with every straight length (closed under "fly its
first step": the tail of an escape is an escape, which is what makes the shield sound, see
docs/shield.md):

    full turn s1 for T1 steps (T1 = 0 .. T_circle), straight T2 steps (T2 = 0 .. 20),
    full turn s2 for one full circle (T_circle steps)

2 x 35 x 21 = 1470 manoeuvres, flown as a tree: the turns and the straight legs share their
prefixes (34 + 700 steps of env.step), and only the final circles differ. Without wind and
actuator lag the final circle is checked in closed form (its disk inside the area and clear
of every zone: the flown chords lie inside the disk, so the simulator's crash check cannot
fire on it, and the circle repeats forever). In a constant wind without lag its ground track
over its T_circle steps (or until landing) is a trochoid, also checked without env.step
(`trochoid_clear`: the area's edges exactly, the zones through a polyline with a proven
margin, so it never passes a circle that env.step would crash; docs/shield.md). With lag,
or a disturbance, or `config_for(..., stepped=True)`, the circles are flown with env.step
for T_circle steps, as feasibility.py does (`stepped_circles`, the reference).

The check is staged from cheap to full: a few manoeuvres of the family (circle at once, or
after a short straight leg) settle most states, and only the rest build the tree. Under
`vmap` a `lax.cond` runs both branches, so `shield_batch` instead runs the cheap stage on the
whole batch and the full stage on the few vehicles that need it, gathered into fixed-size
chunks.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.evaluation import belief, programs
from parafoil_rl.sim import env

CANDIDATES = np.linspace(-1.0, 1.0, 9).astype(np.float32)  # includes -1, 0 and 1 (the escapes' first actions)
STRAIGHT_MAX = 20  # steps of the straight leg, as feasibility.T2_CHOICES (here every length, not every other)
CHEAP_STRAIGHT = 8  # the cheap stage: circle after 0 .. 8 straight steps
CHUNK = 16  # vehicles per call of the full stage in shield_batch
CHEAP_CHUNK = 64  # vehicles per call of the cheap stage's straight legs in shield_batch
SHORT_TURN = 4  # shield_batch tries the family's first turns of at most this many steps first
# The wind circles in closed form (`trochoid_circles`): samples per decision step of the
# polyline that bounds the distance to a zone, the float32 allowance (m) added to every
# clearance, and the altitude allowance (m) that makes the landing step never shorter than
# env.step's (docs/shield.md, "Wind circles in closed form").
TROCHOID_SUBSTEPS = 2
FLOAT_MARGIN = 0.01
Z_MARGIN = 0.01


class ShieldConfig(NamedTuple):
    """Static (hashable) settings of the shield for one scenario's vehicle; see `config_for`."""

    circle_steps: int  # T_circle
    straight_max: int = STRAIGHT_MAX
    analytic: bool = True  # final circles in closed form (no wind, no lag): the disk test
    chunk: int = CHUNK
    trochoid: bool = False  # wind, no lag: the circles' ground track (a trochoid) in closed form
    substeps: int = TROCHOID_SUBSTEPS  # trochoid: polyline samples per step
    revolutions: int = 2  # trochoid: a bound on the circle's turns within its circle_steps
    robust: bool = False  # under a disturbance: plan on the estimate, within the tube (evaluation/belief.py)
    confidence: float = belief.CONFIDENCE  # robust: the share of the error the tube may leave out


def config_for(
    params: env.EnvParams,
    straight_max: int = STRAIGHT_MAX,
    chunk: int = CHUNK,
    stepped: bool = False,
    confidence: float = belief.CONFIDENCE,
) -> ShieldConfig:
    """The shield's settings for `params` (needs concrete params, as env.max_steps does).

    Calm air, no lag: the closed-form disk test. Wind, no lag, no disturbance: the closed-form
    trochoid test, or with `stepped` the circles flown with env.step (the reference; slower).
    Actuator lag in the scenario: the circles flown with env.step. A disturbance: `robust`, the
    believed vehicle's circles (in the estimated wind) within the tube, by the trochoid test
    without lag in the scenario."""
    belief.k_for(confidence)  # refuses a confidence outside (0, 1) here, not at the first decision
    v = params.vehicle
    tc = int(math.ceil(2.0 * math.pi / float(v.max_turn_rate) / float(v.dt) - 1e-9))  # feasibility.circle_steps
    no_lag = float(v.actuator_lag) == 0.0
    robust = params.disturbance is not None
    calm = not np.any(np.asarray(params.wind) != 0.0) and no_lag and not robust
    trochoid = not calm and no_lag and not stepped
    return ShieldConfig(
        circle_steps=tc,
        straight_max=int(straight_max),
        analytic=bool(calm),
        chunk=int(chunk),
        trochoid=bool(trochoid),
        revolutions=revolutions_for(tc, params),
        robust=bool(robust),
        substeps=1 if robust else TROCHOID_SUBSTEPS,  # the polyline's 35 cm sag is small beside the tube
        confidence=float(confidence),
    )


def revolutions_for(n_steps: int, params: env.EnvParams) -> int:
    """A static bound on the full turns of a full-rate circle flown for `n_steps` steps (concrete params)."""
    v = params.vehicle
    rate = float(v.max_turn_rate) + abs(float(v.yaw_rate_bias))
    if params.disturbance is not None:  # the estimated bias: 5 std of the drawn one is never reached in float32 draws
        rate += 5.0 * float(params.disturbance.level_high) * float(params.disturbance.yaw_rate_bias_std)
    return int(math.floor(n_steps * float(v.dt) * rate / (2.0 * math.pi) * (1.0 + 1e-6))) + 1


def _broadcast(state: env.EnvState, n: int) -> env.EnvState:
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), state)


def _step(state: env.EnvState, action, params: env.EnvParams, tube: belief.Tube | None = None) -> env.EnvState:
    """env.step's next state; with a `tube`, in the zones and area grown by its margin at the step's end."""
    if tube is not None:
        v = params.vehicle
        params = belief.inflated(params, belief.margin_at(tube, state.time + v.dt - tube.t0))
    return env.next_state(state, action, params)


def _fly(states: env.EnvState, actions, n_steps: int, params: env.EnvParams, tube=None) -> env.EnvState:
    """Fly each lane of `states` (L,) at its constant action (L,) for n_steps; all states (n_steps, L)."""
    vstep = jax.vmap(_step, in_axes=(0, 0, None, None))

    def body(st, _):
        nxt = vstep(st, actions, params, tube)
        return nxt, nxt

    _, traj = jax.lax.scan(body, states, None, length=n_steps)
    return traj


def _flying(state):
    return state.outcome == env.FLYING


def _landed(state):
    return state.outcome == env.LANDED


def _circle_clear(state: env.EnvState, direction, params: env.EnvParams):
    """Whether the full-rate circle turning `direction` (+1 left, -1 right) from `state` stays
    inside the area and out of every zone (closed form; no wind, no lag)."""
    v = params.vehicle
    rate = direction * v.max_turn_rate + v.yaw_rate_bias
    rho = v.airspeed / jnp.maximum(jnp.abs(rate), 1e-9)
    cx = state.x - v.airspeed / rate * jnp.sin(state.heading)
    cy = state.y + v.airspeed / rate * jnp.cos(state.heading)
    a = params.area
    inside = (cx - rho >= a[0]) & (cx + rho <= a[1]) & (cy - rho >= a[2]) & (cy + rho <= a[3])
    z = params.zones
    d2 = (z[:, 0, None] - cx) ** 2 + (z[:, 1, None] - cy) ** 2  # (Z, ...)
    clear = (d2 >= (rho + z[:, 2, None]) ** 2) | (z[:, 2, None] <= 0)
    return inside & jnp.all(clear, axis=0) & (jnp.abs(rate) > 1e-6)


def stepped_circles(states: env.EnvState, params: env.EnvParams, n_steps: int, tube=None):
    """The reference: (survive, score) (2, L) of the full-rate circles left then right from each
    of `states` (L,), flown with env.step for `n_steps` steps (or until landing).

    survive: the circle (or the landing, or an earlier landing) completes without a crash.
    score: the time of the crash when there is one (the fallback picks the longest survival),
    +inf when it survives."""
    dirs = jnp.asarray([1.0, -1.0], jnp.float32)
    n = states.x.shape[0]
    both = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, a]), states)
    final = jax.tree_util.tree_map(lambda a: a[-1], _fly(both, jnp.repeat(dirs, n), n_steps, params, tube))
    survive = (_flying(final) | _landed(final)).reshape(2, n)
    score = jnp.where(survive, jnp.inf, final.time.reshape(2, n))
    return survive, score


def circle_window(z, params: env.EnvParams, n_steps: int):
    """The length (s) of a flight of `n_steps` steps from altitude `z`, or less when it lands
    first; never shorter than env.step's flight, which lands at or before z / v_z (its landing
    step is cut at z / v_z, or called up to 1 mm early and flown for dt): (z + Z_MARGIN) / v_z."""
    v = params.vehicle
    return jnp.clip((z + Z_MARGIN) / v.sink_rate, 0.0, n_steps * v.dt)


def _trochoid(x, y, phi, rate, t, params: env.EnvParams):
    """Ground positions at times `t` of the full-rate circle at turn rate `rate` (bias included)
    from (x, y, phi): centre c = p - R (sin phi, -cos phi), R = v / rate, p(t) = c + w t +
    R (sin(phi + rate t), -cos(phi + rate t)). All arguments broadcast."""
    radius = params.vehicle.airspeed / rate
    ang = phi + rate * t
    px = x - radius * jnp.sin(phi) + params.wind[0] * t + radius * jnp.sin(ang)
    py = y + radius * jnp.cos(phi) + params.wind[1] * t - radius * jnp.cos(ang)
    return px, py


def _edge_extremes(x, y, phi, rate, t_end, params: env.EnvParams, revolutions: int):
    """(min x, max x, min y, max y) of the trochoid over [0, t_end], exactly: the extremes of a
    coordinate lie at an end of the window or where its ground velocity w + v (cos, sin)(heading)
    vanishes, at a heading psi with cos psi = -w_x / v (x) or sin psi = -w_y / v (y), so where
    the offset from the centre, R (sin psi, -cos psi), is known without a sin/cos. Every such
    time in the window is a candidate (`revolutions` bounds the turns in the window,
    `revolutions_for`); a candidate past the window is replaced by the window's start."""
    v = params.vehicle.airspeed
    w = params.wind
    radius = v / rate
    cen_x, cen_y = x - radius * jnp.sin(phi), y + radius * jnp.cos(phi)
    end_x, end_y = _trochoid(x, y, phi, rate, t_end, params)
    cos_x = jnp.clip(-w[0] / v, -1.0, 1.0)  # x' = 0: cos psi = -w_x / v, sin psi = +-sqrt(1 - cos^2)
    sin_y = jnp.clip(-w[1] / v, -1.0, 1.0)  # y' = 0: sin psi = -w_y / v, cos psi = +-sqrt(1 - sin^2)
    root_x, root_y = jnp.arccos(cos_x), jnp.arcsin(sin_y)
    other_x, other_y = jnp.sqrt(1.0 - cos_x * cos_x), jnp.sqrt(1.0 - sin_y * sin_y)
    period = 2.0 * jnp.pi / jnp.abs(rate)
    two_pi = 2.0 * jnp.pi
    lo_x, hi_x = jnp.minimum(x, end_x), jnp.maximum(x, end_x)
    lo_y, hi_y = jnp.minimum(y, end_y), jnp.maximum(y, end_y)
    for psi, sin_psi, cos_psi in (
        (root_x, other_x, cos_x),
        (-root_x, -other_x, cos_x),
        (root_y, sin_y, other_y),
        (jnp.pi - root_y, sin_y, -other_y),
    ):
        d = jnp.sign(rate) * (psi - phi)
        base = (d - two_pi * jnp.floor(d / two_pi)) / jnp.abs(rate)  # the first time the heading is psi
        for n in range(revolutions):
            t = base + n * period
            inside = t <= t_end
            px = jnp.where(inside, cen_x + w[0] * t + radius * sin_psi, x)
            py = jnp.where(inside, cen_y + w[1] * t - radius * cos_psi, y)
            lo_x, hi_x = jnp.minimum(lo_x, px), jnp.maximum(hi_x, px)
            lo_y, hi_y = jnp.minimum(lo_y, py), jnp.maximum(hi_y, py)
    return lo_x, hi_x, lo_y, hi_y


def trochoid_clear(
    state: env.EnvState, direction, params: env.EnvParams, n_steps: int, substeps: int, revolutions: int, tube=None
):
    """Whether the full-rate circle turning `direction` (+1 left, -1 right) from `state` (any batch
    shape) stays in the area and out of every zone over its `n_steps` steps (or until landing)
    in the scenario's constant wind, without env.step; and the time into the circle of the end
    of the first step where it may crash (the whole window when only the exact edge test fails).

    Sound against env.step (docs/shield.md): edges by the exact extremes of the path (env.step
    tests the ends of its chords, which lie on the path); zones by the chords between samples
    of the path every dt / `substeps` (the path lies within v |rate| (dt / substeps)^2 / 8 of
    them), the same bound for env.step's own chords, and FLOAT_MARGIN on top.

    The samples are walked in a `fori_loop` over the steps, the heading turned by rotation (no
    sin/cos in the loop), elementwise over the batch, as env.step's crash check is. With a
    `tube` (evaluation/belief.py) every sample's zones and edges also grow by the tube's margin
    at its time since the decision."""
    v = params.vehicle
    rate = jnp.broadcast_to(direction * v.max_turn_rate + v.yaw_rate_bias, jnp.shape(state.x))
    turning = jnp.abs(rate) > 1e-6
    rate = jnp.where(turning, rate, 1.0)  # no circle without a turn rate: never clear (below)
    t_end = circle_window(state.z, params, n_steps)
    radius = v.airspeed / rate
    c0, s0 = jnp.cos(state.heading), jnp.sin(state.heading)
    cx, cy = state.x - radius * s0, state.y + radius * c0
    wx, wy = params.wind[0], params.wind[1]
    end_x, end_y = _trochoid(state.x, state.y, state.heading, rate, t_end, params)
    sub_dt = v.dt / substeps
    cr, sr = jnp.cos(rate * sub_dt), jnp.sin(rate * sub_dt)
    sag = jnp.abs(rate) * v.airspeed / 8.0 * (sub_dt**2 + (v.dt / env.N_SUBSTEPS) ** 2)
    a = params.area
    edge_m = FLOAT_MARGIN + jnp.abs(rate) * v.airspeed / 8.0 * sub_dt**2
    zones = [(params.zones[j, 0], params.zones[j, 1], params.zones[j, 2]) for j in range(params.zones.shape[0])]
    reach = [(r + sag + FLOAT_MARGIN) ** 2 for _, _, r in zones]
    if tube is not None:  # every sample's margin, gathered once (not inside the loop)
        t_grid = jnp.arange(1, n_steps * substeps + 1, dtype=jnp.float32) * sub_dt
        t_grid = t_grid.reshape((-1,) + (1,) * jnp.ndim(state.x))
        grows = belief.margin_at(tube, jnp.expand_dims(state.time - tube.t0, 0) + t_grid)  # (samples, ...)

    def body(j, carry):
        ax, ay, ca, sa, hit, first = carry
        bad = jnp.zeros(jnp.shape(hit), bool)
        for m in range(1, substeps + 1):
            ca, sa = ca * cr - sa * sr, sa * cr + ca * sr  # heading + rate * t
            t = (j * substeps + m).astype(jnp.float32) * sub_dt
            late = t >= t_end
            bx = jnp.where(late, end_x, cx + wx * t + radius * sa)
            by = jnp.where(late, end_y, cy + wy * t - radius * ca)
            abx, aby = bx - ax, by - ay
            inv = 1.0 / jnp.maximum(abx * abx + aby * aby, 1e-12)
            grow = 0.0 if tube is None else jax.lax.dynamic_index_in_dim(grows, j * substeps + m - 1, keepdims=False)
            for (zx, zy, r), m2 in zip(zones, reach):
                qx, qy = zx - ax, zy - ay
                u = jnp.clip((qx * abx + qy * aby) * inv, 0.0, 1.0)
                qx, qy = qx - u * abx, qy - u * aby
                m2 = m2 if tube is None else (r + sag + FLOAT_MARGIN + grow) ** 2
                bad = bad | ((qx * qx + qy * qy < m2) & (r > 0.0))
            hit = hit | bad
            e = edge_m + grow
            bad = bad | (bx < a[0] + e) | (bx > a[1] - e) | (by < a[2] + e) | (by > a[3] - e)
            ax, ay = bx, by
        first = jnp.where(bad & (first == n_steps), j, first)
        return ax, ay, ca, sa, hit, first

    one = jnp.ones_like(cx)
    init = (state.x * one, state.y * one, c0 * one, s0 * one, jnp.zeros(cx.shape, bool), jnp.full(cx.shape, n_steps))
    _, _, _, _, hit, first = jax.lax.fori_loop(0, n_steps, body, init)
    lo_x, hi_x, lo_y, hi_y = _edge_extremes(state.x, state.y, state.heading, rate, t_end, params, revolutions)
    e = FLOAT_MARGIN
    if tube is not None:  # the tube's widest, at the window's end (it only grows)
        e = e + belief.margin_at(tube, state.time - tube.t0 + t_end)
    inside = (lo_x >= a[0] + e) & (hi_x <= a[1] - e)
    inside = inside & (lo_y >= a[2] + e) & (hi_y <= a[3] - e)
    finite = jnp.isfinite(lo_x) & jnp.isfinite(hi_x) & jnp.isfinite(lo_y) & jnp.isfinite(hi_y)
    clear = inside & finite & turning & ~hit
    crash_t = jnp.minimum((first + 1).astype(jnp.float32) * v.dt, t_end)
    return clear, crash_t


def trochoid_circles(
    states: env.EnvState, params: env.EnvParams, n_steps: int, substeps: int, revolutions: int, tube=None
):
    """`stepped_circles` in closed form (wind, no lag): (survive, score) (2, L), via `trochoid_clear`."""
    flying, landed = _flying(states), _landed(states)
    # both directions in one call (one copy of the test in the program, not two), elementwise as before
    both = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (2, *jnp.shape(a))), states)
    dirs = jnp.asarray([1.0, -1.0], jnp.float32).reshape((2,) + (1,) * jnp.ndim(states.x))
    clear, crash_t = trochoid_clear(both, dirs, params, n_steps, substeps, revolutions, tube)
    survive = landed[None] | (flying[None] & clear)
    score = jnp.where(survive, jnp.inf, states.time[None] + jnp.where(flying[None], crash_t, 0.0))
    return survive, score


def _circles(states: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube=None):
    """(survive, score) of circling left then right from each of `states` (L,): arrays (2, L),
    as `stepped_circles` (calm air: the disk test, which needs no crash time: half a circle)."""
    if cfg.analytic:
        flying, landed = _flying(states), _landed(states)
        clear = jnp.stack([_circle_clear(states, d, params) for d in (1.0, -1.0)])
        survive = landed[None] | (flying[None] & clear)
        # no crash time for a circle checked in closed form: half a circle past its start
        partial = states.time[None] + jnp.where(flying[None], 0.5 * cfg.circle_steps * params.vehicle.dt, 0.0)
        score = jnp.where(survive, jnp.inf, partial)
        return survive, score
    if cfg.trochoid:
        return trochoid_circles(states, params, cfg.circle_steps, cfg.substeps, cfg.revolutions, tube)
    return stepped_circles(states, params, cfg.circle_steps, tube)


def cheap_ok(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube=None):
    """True when one of a few manoeuvres of the family escapes from `state` (circle after 0 ..
    CHEAP_STRAIGHT straight steps; with lag, or the wind circles flown with env.step: after 0 or
    CHEAP_STRAIGHT steps). False proves nothing (the full family may still escape); a crashed
    state is never ok."""
    if cfg.analytic or cfg.trochoid:
        # a circle at once needs no step of env.step: two closed-form tests (a real branch for one vehicle)
        at_once = _at_once(state, params, cfg, tube)
        return jax.lax.cond(at_once, lambda s: jnp.bool_(True), lambda s: _after_straight(s, params, cfg, tube), state)
    line = _fly(_broadcast(state, 1), jnp.zeros((1,), jnp.float32), CHEAP_STRAIGHT, params, tube)
    pts = jax.tree_util.tree_map(lambda s0, t: jnp.stack([s0, t[-1, 0]]), state, line)
    survive, _ = _circles(pts, params, cfg, tube)
    return jnp.any(survive)


def _at_once(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube=None):
    """The cheap stage's first test (closed-form circles): a full circle at once escapes."""
    return jnp.any(_circles(_broadcast(state, 1), params, cfg, tube)[0])


def _after_straight(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube=None):
    """The cheap stage's second test (closed-form circles): a circle after 0 .. CHEAP_STRAIGHT straight steps."""
    line = _fly(_broadcast(state, 1), jnp.zeros((1,), jnp.float32), CHEAP_STRAIGHT, params, tube)
    pts = jax.tree_util.tree_map(lambda s0, t: jnp.concatenate([s0[None], t[:, 0]]), state, line)
    return jnp.any(_circles(pts, params, cfg, tube)[0])


def _cheap_batch(states: env.EnvState, mask, params, cfg: ShieldConfig, tube, ax, k: int):
    """`cheap_ok` of each of `states` (N,) where `mask` (elsewhere: unspecified). Vmapped, its
    branch would fly the straight legs for every vehicle; here only the vehicles that the circle
    at once does not settle fly them, `k` at a time (`_chunked`). `ax`: 0 when `params` and
    `tube` are batched with the states, None when shared."""
    if not (cfg.analytic or cfg.trochoid):
        return jax.vmap(cheap_ok, in_axes=(0, ax, None, ax))(states, params, cfg, tube)
    at_once = jax.vmap(_at_once, in_axes=(0, ax, None, ax))(states, params, cfg, tube)

    def run(_, s, p, t):
        p = params if ax is None else p
        return (jax.vmap(_after_straight, in_axes=(0, ax, None, ax))(s, p, cfg, t),)

    batched = lambda tree: None if ax is None else tree  # noqa: E731
    (ok,) = _chunked(mask & ~at_once, run, (states, batched(params), batched(tube)), (at_once,), k)
    return ok


def escapes(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube=None, turn_max: int | None = None):
    """The whole family from one `state`: (survive, score, first_action), each (1470,) for the
    paper's vehicle. first_action is the manoeuvre's first action (+1, 0 or -1). `turn_max`:
    only the first turns of at most that many steps (a part of the family, cheaper)."""
    tc, t2 = cfg.circle_steps if turn_max is None else turn_max, cfg.straight_max
    turns = _fly(_broadcast(state, 2), jnp.asarray([1.0, -1.0], jnp.float32), tc, params, tube)  # (tc, 2)
    prefix = jax.tree_util.tree_map(lambda s0, t: jnp.concatenate([s0[None], t.reshape(-1)]), state, turns)
    n_p = 1 + 2 * tc
    first_turn = jnp.concatenate([jnp.zeros(1), jnp.tile(jnp.asarray([1.0, -1.0]), tc)])  # (n_p,)
    legs = _fly(prefix, jnp.zeros((n_p,), jnp.float32), t2, params, tube)  # (t2, n_p)
    ends = jax.tree_util.tree_map(lambda p, q: jnp.concatenate([p[None], q]).reshape(-1), prefix, legs)  # j * n_p + p
    survive, score = _circles(ends, params, cfg, tube)  # (2, (t2 + 1) * n_p)
    j = jnp.repeat(jnp.arange(t2 + 1), n_p)
    ft = jnp.tile(first_turn, t2 + 1)
    circle_dir = jnp.asarray([[1.0], [-1.0]])
    first = jnp.where(ft != 0, ft, jnp.where(j > 0, 0.0, 1.0))[None] * jnp.ones((2, 1))
    first = jnp.where((ft == 0)[None] & (j == 0)[None], circle_dir, first)
    return survive.reshape(-1), score.reshape(-1), first.reshape(-1).astype(jnp.float32)


def admissible(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube=None):
    """Whether `state` (not crashed) has an escape in the family: the cheap stage, then the full one."""
    return jax.lax.cond(
        cheap_ok(state, params, cfg, tube),
        lambda s: jnp.bool_(True),
        lambda s: jnp.any(escapes(s, params, cfg, tube)[0]),
        state,
    )


def _cheap_candidate(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig, tube, order):
    """(found, action): the candidate nearest the planner's action whose successor passes the
    cheap stage (the robust shield's shortcut: a farther candidate with a cheap escape before a
    nearer one that needs the whole family)."""
    cands = jnp.asarray(CANDIDATES)[order]
    nxt = jax.vmap(_step, in_axes=(None, 0, None, None))(state, cands, params, tube)
    ok = jax.vmap(cheap_ok, in_axes=(0, None, None, None))(nxt, params, cfg, tube)
    return jnp.any(ok), cands[jnp.argmax(ok)]


def _resolve_robust(state: env.EnvState, action, params: env.EnvParams, cfg: ShieldConfig, tube, order):
    """Steps 2-3 of the robust shield, with no loop over candidates: the nearest candidate with a
    cheap escape; else the first action (-1, 0 or 1) of the state's own surviving escape whose
    first action is nearest the planner's (its tail is an escape of that successor, in the same
    tube: the tube is measured from the decision); else the same in the believed model without
    the tube; else the believed model's longest survival. (action, True)."""
    found, chosen = _cheap_candidate(state, params, cfg, tube, order)

    def nearest(survive, first):
        return first[jnp.argmin(jnp.where(survive, jnp.abs(first - action), jnp.inf))]

    survive, _, first = escapes(state, params, cfg, tube)
    # no escape within the tube: the believed model's own escapes (no tube), else its longest survival
    survive0, score0, first0 = escapes(state, params, cfg, None)
    loose = jnp.where(jnp.any(survive0), nearest(survive0, first0), first0[jnp.argmax(score0)])
    by_escape = jnp.where(jnp.any(survive), nearest(survive, first), loose)
    return jnp.where(found, chosen, by_escape).astype(jnp.float32), jnp.bool_(True)


def _resolve(
    state: env.EnvState,
    action,
    params: env.EnvParams,
    cfg: ShieldConfig,
    tube=None,
    cheap_from: int = 0,
):
    """Steps 1-3 of one decision: (action, overridden). Nominal: items in turn, the planner's
    action, the candidates nearest it first, the best escape; an item is taken when its successor
    passes the cheap stage or has an escape in the whole family (one copy of the step, the cheap
    stage and the family in the program). `cheap_from` = 1: the planned successor is known to
    fail the cheap stage (not tried again). Robust: the planned action is known to have no
    escape, and `_resolve_robust` chooses."""
    cands = jnp.asarray(CANDIDATES)
    order = jnp.argsort(jnp.abs(cands - action), stable=True)
    n_c = cands.shape[0]
    fallback = n_c + 1  # item 0: the planner's action; 1 .. n_c: the candidates; n_c + 1: the best escape
    if cfg.robust:
        return _resolve_robust(state, action, params, cfg, tube, order)
    found, chosen = jnp.bool_(False), action

    def cond(carry):
        i, found, _ = carry
        return ~found & (i <= fallback)

    def body(carry):
        i, _, chosen = carry
        act = jnp.where(i == 0, action, cands[order[jnp.clip(i - 1, 0, n_c - 1)]])
        nxt = _step(state, act, params, tube)
        target = jax.tree_util.tree_map(lambda s, n: jnp.where(i == fallback, s, n), state, nxt)
        quick = (i >= cheap_from) & (i < fallback) & cheap_ok(target, params, cfg, tube)

        def full(t):
            survive, score, first = escapes(t, params, cfg, tube)
            return jnp.any(survive), first[jnp.argmax(score)]

        ok, best_first = jax.lax.cond(quick, lambda t: (jnp.bool_(True), jnp.float32(0.0)), full, target)
        hit = (i < fallback) & ok
        chosen = jnp.where(hit, act, jnp.where(i == fallback, best_first, chosen))
        return i + 1, hit | (i == fallback), chosen

    i, _, chosen = jax.lax.while_loop(cond, body, (jnp.int32(0), found, chosen))
    return chosen.astype(jnp.float32), found | (i > 1)


def _belief(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig):
    """What one decision plans with: (state, params, tube). Nominal: the state and params as
    they are, no tube. Robust: the believed state and params and the decision's tube."""
    if not cfg.robust:
        return state, params, None
    b_state, b_params = belief.believe(state, params)
    bounds = belief.uncertainty_for(params, cfg.confidence)
    horizon = 2 * cfg.circle_steps + cfg.straight_max + 2  # the fallback's longest manoeuvre, one step on
    return b_state, b_params, belief.tube_for(b_state, b_params, bounds, horizon, cfg.substeps)


def shield_action(state: env.EnvState, action, params: env.EnvParams, cfg: ShieldConfig):
    """One shielded decision for one vehicle: (action to fly, overridden). Jittable; `cfg` is
    static (`config_for(params)`). A state already done passes the action through. Under a
    disturbance (`cfg.robust`) it reads only what the vehicle measures and estimates
    (evaluation/belief.py), and an escape must clear the zones and edges by the tube."""
    action = jnp.reshape(jnp.asarray(action, jnp.float32), ())
    state, params, tube = _belief(state, params, cfg)
    keep = lambda: (action, jnp.bool_(False))  # noqa: E731
    if not cfg.robust:  # the planned action is the loop's item 0: one copy of the step and the family
        return jax.lax.cond(state.done, keep, lambda: _resolve(state, action, params, cfg, None))
    nxt = _step(state, action, params, tube)
    ok = state.done | cheap_ok(nxt, params, cfg, tube)

    def full():  # as shield_batch: the planned successor's whole family, then the candidates
        planned_ok = jnp.any(escapes(nxt, params, cfg, tube)[0])
        return jax.lax.cond(planned_ok, keep, lambda: _resolve(state, action, params, cfg, tube))

    return jax.lax.cond(ok, keep, full)


def _chunked(mask, fn, args, outs, k: int):
    """Run `fn` on the lanes of `mask` (N,), `k` at a time (gathered with a fixed size in a
    `while_loop`, so the cost follows the lanes that need it): `fn(real, *gathered args)` returns
    a tuple of (k,) arrays, scattered into `outs` (a tuple of (N,) arrays); `real` (k,) is False
    on the lanes that only pad the last group. `args`: batched pytrees, or None for a value
    shared by every lane."""
    n = mask.shape[0]

    def body(carry):
        need, outs = carry
        idx = jnp.nonzero(need, size=k, fill_value=n)[0]
        take = jnp.minimum(idx, n - 1)
        sub = [None if a is None else jax.tree_util.tree_map(lambda x: x[take], a) for a in args]
        res = fn(idx < n, *sub)
        outs = tuple(o.at[idx].set(r, mode="drop") for o, r in zip(outs, res))
        return need.at[idx].set(False, mode="drop"), outs

    return jax.lax.while_loop(lambda c: jnp.any(c[0]), body, (mask, outs))[1]


def shield_batch(states: env.EnvState, actions, params: env.EnvParams, cfg: ShieldConfig):
    """`shield_action` for a batch (N,) of vehicles: (actions (N,), overridden (N,)).

    The cheap stage runs on the whole batch; the vehicles it does not settle go through the
    full stage `cfg.chunk` at a time (`_chunked`), so the cost follows the number of vehicles
    near a zone or an edge, not the batch size: first the family's short first turns from the
    planned successor (most escapes), then for the rest the candidates' loop of `shield_action`,
    whose first item is the planned action's whole family (the same decisions as
    `shield_action`). Under a disturbance every vehicle has its own belief (its estimated wind),
    so the believed params and tubes are batched with the states, and the whole family of the
    planned successor is a stage of its own before the robust search. A batch of one is
    `shield_action` itself (a third of the program)."""
    actions = jnp.reshape(jnp.asarray(actions, jnp.float32), (-1,))
    n = actions.shape[0]
    if n == 1:  # one vehicle (plan, a drawn case): the single decision's program, a third the size
        one = jax.tree_util.tree_map(lambda a: a[0], states)
        return jax.tree_util.tree_map(lambda a: a[None], shield_action(one, actions[0], params, cfg))
    if cfg.robust:
        states, params, tube = jax.vmap(_belief, in_axes=(0, None, None))(states, params, cfg)
        ax = 0
    else:
        tube, ax = None, None
    nxt = jax.vmap(_step, in_axes=(0, 0, ax, ax))(states, actions, params, tube)
    k = min(cfg.chunk, n)
    need = ~(states.done | _cheap_batch(nxt, ~states.done, params, cfg, tube, ax, min(CHEAP_CHUNK, n)))
    shared = lambda tree: None if ax is None else tree  # noqa: E731
    p_of = lambda p: params if ax is None else p  # noqa: E731

    def planned(turn_max):
        def run(_, nx, p, t):
            one = lambda s, q, u: jnp.any(escapes(s, q, cfg, u, turn_max)[0])  # noqa: E731
            return (jax.vmap(one, in_axes=(0, ax, ax))(nx, p_of(p), t),)

        return run

    # the planned successor's family: first its short first turns (most escapes), then all of it
    args = (nxt, shared(params), shared(tube))
    (short_ok,) = _chunked(need, planned(SHORT_TURN), args, (jnp.zeros((n,), bool),), k)
    if cfg.robust:  # the rest of the family as a stage of its own: the robust search needs its result
        (plan_ok,) = _chunked(need & ~short_ok, planned(None), args, (short_ok,), k)
    else:  # nominal: the rest of the family is the candidates' loop's first item (one copy of it in the program)
        plan_ok = short_ok

    def resolve(real, st, a, p, t):
        if cfg.robust:  # straight-line code (no loop over candidates): vmapped, as it vectorizes
            return jax.vmap(lambda s, b, q, u: _resolve(s, b, q, cfg, u), in_axes=(0, 0, ax, ax))(st, a, p_of(p), t)

        # nominal: one vehicle after another, not vmapped, so that the candidates' loop and its
        # cheap-or-full branch stay real control flow (vmapped, every lane computed the whole
        # family at every candidate); the lanes that only pad are skipped
        def one(x):
            r, s, b = x
            return jax.lax.cond(
                r, lambda: _resolve(s, b, params, cfg, None, cheap_from=1), lambda: (b, jnp.bool_(False))
            )

        return jax.lax.map(one, (real, st, a))

    args = (states, actions, shared(params), shared(tube))
    return _chunked(need & ~plan_ok, resolve, args, (actions, jnp.zeros((n,), bool)), k)


def make_decision(policy, params: env.EnvParams, shield: bool = True):
    """One decision for one vehicle, compiled: `decide(policy_params, state) -> (action, overridden)`
    (observation, policy and, with `shield`, the shield). What `decision_times_us` times and what
    the Gymnasium wrapper calls."""
    cfg = config_for(params) if shield else None

    @jax.jit
    def decide(policy_params, state):
        return _decision(policy, policy_params, params, state, cfg)

    return decide


def _decision(policy, policy_params, params: env.EnvParams, state: env.EnvState, cfg: ShieldConfig | None):
    """One vehicle's observation, action and (with `cfg`) shielded action: (action, overridden)."""
    action = jnp.reshape(policy(policy_params, env.observation(state, params)), ()).astype(jnp.float32)
    if cfg is None:
        return action, jnp.bool_(False)
    return shield_action(state, action, params, cfg)


def decision_times_us(policy, policy_params, params: env.EnvParams, states: env.EnvState, shield: bool) -> np.ndarray:
    """CPU microseconds (process time, all threads) of one compiled decision for each of the
    (N,) `states`, one vehicle at a time (batch of one), after one warm-up call."""
    one = [jax.tree_util.tree_map(lambda a, i=i: jnp.asarray(a[i]), states) for i in range(np.shape(states.x)[0])]
    if not one:
        return np.zeros(0)
    decide = _stored_decision(policy, policy_params, params, one[0], shield)
    jax.block_until_ready(decide(policy_params, params, one[0]))
    out = np.empty(len(one))
    for i, s in enumerate(one):
        t0 = time.process_time_ns()
        jax.block_until_ready(decide(policy_params, params, s))
        out[i] = (time.process_time_ns() - t0) / 1e3
    return out


def compile_decision_in_background(policy, policy_params, params: env.EnvParams, state: env.EnvState, shield: bool):
    """Compile (and run once) the program `decision_times_us` will time, in a background thread;
    returns a function that waits for it. XLA compiles without holding the GIL, so on a second
    core this overlaps the flights' own compile (about 3 s of a cold `evaluate --shield` on env2).
    `state` is one state shaped as the timed ones. A failure here is left to the timed call to
    raise, in the caller's thread, with its own message."""

    def work():
        try:
            decide = _stored_decision(policy, policy_params, params, state, shield)
            jax.block_until_ready(decide(policy_params, params, state))
        except Exception:  # noqa: BLE001  (reported by the timed call itself)
            pass

    thread = threading.Thread(target=work, name="compile-decision", daemon=True)
    thread.start()
    return thread.join


def _stored_decision(policy, policy_params, params: env.EnvParams, state: env.EnvState, shield: bool):
    """`make_decision`'s computation with `params` an argument, its traced program kept on disk
    (evaluation/programs.py) when the policy is a module-level function: a second `evaluate
    --shield` does not trace the shield again (5 s of one in env2)."""
    cfg = config_for(params) if shield else None
    decide = _decide_jit(policy, cfg)
    name = programs.function_name(policy)
    if name is None:
        return decide
    out_tree = jax.tree_util.tree_structure((0, 0))
    return programs.compiled(f"decision|{name}|{cfg}", decide, (policy_params, params, state), out_tree)


@functools.lru_cache(maxsize=32)
def _decide_jit(policy, cfg: ShieldConfig | None):
    """One jitted decision per (policy, settings): a later call with the same pair reuses its
    compiled program instead of tracing and compiling a new function."""

    @jax.jit
    def decide(policy_params, params, state):
        return _decision(policy, policy_params, params, state, cfg)

    return decide


def sample_decisions(r, n: int, seed: int = 0) -> env.EnvState:
    """`n` states (drawn without replacement, seeded) at which the flights of rollout `r` (numpy)
    took a decision: what `decision_times_us` is measured over."""
    t_idx, f_idx = np.nonzero(np.asarray(r.alive))
    pick = np.random.default_rng(seed).permutation(t_idx.size)[: min(n, t_idx.size)]
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[t_idx[pick], f_idx[pick]], r.states)
