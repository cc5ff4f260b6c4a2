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
fire on it, and the circle repeats forever); with wind or lag the circles are flown with
env.step for T_circle steps, as feasibility.py does.

The check is staged from cheap to full: a few manoeuvres of the family (circle at once, or
after a short straight leg) settle most states, and only the rest build the tree. Under
`vmap` a `lax.cond` runs both branches, so `shield_batch` instead runs the cheap stage on the
whole batch and the full stage on the few vehicles that need it, gathered into fixed-size
chunks.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import env

CANDIDATES = np.linspace(-1.0, 1.0, 9).astype(np.float32)  # includes -1, 0 and 1 (the escapes' first actions)
STRAIGHT_MAX = 20  # steps of the straight leg, as feasibility.T2_CHOICES (here every length, not every other)
CHEAP_STRAIGHT = 8  # the cheap stage: circle after 0 .. 8 straight steps
CHUNK = 16  # vehicles per call of the full stage in shield_batch


class ShieldConfig(NamedTuple):
    """Static (hashable) settings of the shield for one scenario's vehicle; see `config_for`."""

    circle_steps: int  # T_circle
    straight_max: int = STRAIGHT_MAX
    analytic: bool = True  # final circles in closed form (no wind, no lag)
    chunk: int = CHUNK


def config_for(params: env.EnvParams, straight_max: int = STRAIGHT_MAX, chunk: int = CHUNK) -> ShieldConfig:
    """The shield's settings for `params` (needs concrete params, as env.max_steps does)."""
    v = params.vehicle
    tc = int(math.ceil(2.0 * math.pi / float(v.max_turn_rate) / float(v.dt) - 1e-9))  # feasibility.circle_steps
    calm = not np.any(np.asarray(params.wind) != 0.0) and float(v.actuator_lag) == 0.0
    return ShieldConfig(circle_steps=tc, straight_max=int(straight_max), analytic=bool(calm), chunk=int(chunk))


def _broadcast(state: env.EnvState, n: int) -> env.EnvState:
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), state)


def _fly(states: env.EnvState, actions, n_steps: int, params: env.EnvParams) -> env.EnvState:
    """Fly each lane of `states` (L,) at its constant action (L,) for n_steps; all states (n_steps, L)."""
    vstep = jax.vmap(env.step, in_axes=(None, 0, 0, None))

    def body(st, _):
        _, nxt, _, _, _ = vstep(None, st, actions, params)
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


def _circles(states: env.EnvState, params: env.EnvParams, cfg: ShieldConfig):
    """(survive, score) of circling left then right from each of `states` (L,): arrays (2, L).

    survive: the circle (or the landing, or an earlier landing) completes without a crash.
    score: the time of the crash when there is one (the fallback picks the longest survival),
    +inf when it survives."""
    flying, landed = _flying(states), _landed(states)
    dirs = jnp.asarray([1.0, -1.0], jnp.float32)
    if cfg.analytic:
        clear = jnp.stack([_circle_clear(states, d, params) for d in (1.0, -1.0)])
        survive = landed[None] | (flying[None] & clear)
        # no crash time for a circle checked in closed form: half a circle past its start
        partial = states.time[None] + jnp.where(flying[None], 0.5 * cfg.circle_steps * params.vehicle.dt, 0.0)
        score = jnp.where(survive, jnp.inf, partial)
        return survive, score
    n = states.x.shape[0]
    both = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, a]), states)
    final = jax.tree_util.tree_map(lambda a: a[-1], _fly(both, jnp.repeat(dirs, n), cfg.circle_steps, params))
    survive = (_flying(final) | _landed(final)).reshape(2, n)
    score = jnp.where(survive, jnp.inf, final.time.reshape(2, n))
    return survive, score


def cheap_ok(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig):
    """True when one of a few manoeuvres of the family escapes from `state` (circle after 0 ..
    CHEAP_STRAIGHT straight steps; with wind or lag: after 0 or CHEAP_STRAIGHT steps). False
    proves nothing (the full family may still escape); a crashed state is never ok."""
    if cfg.analytic:

        def after_straight(s):
            line = _fly(_broadcast(s, 1), jnp.zeros((1,), jnp.float32), CHEAP_STRAIGHT, params)
            pts = jax.tree_util.tree_map(lambda s0, t: jnp.concatenate([s0[None], t[:, 0]]), s, line)
            return jnp.any(_circles(pts, params, cfg)[0])

        # a circle at once needs no step of env.step: two disk tests (a real branch for one vehicle)
        at_once = jnp.any(_circles(_broadcast(state, 1), params, cfg)[0])
        return jax.lax.cond(at_once, lambda s: jnp.bool_(True), after_straight, state)
    line = _fly(_broadcast(state, 1), jnp.zeros((1,), jnp.float32), CHEAP_STRAIGHT, params)
    pts = jax.tree_util.tree_map(lambda s0, t: jnp.stack([s0, t[-1, 0]]), state, line)
    survive, _ = _circles(pts, params, cfg)
    return jnp.any(survive)


def escapes(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig):
    """The whole family from one `state`: (survive, score, first_action), each (1470,) for the
    paper's vehicle. first_action is the manoeuvre's first action (+1, 0 or -1)."""
    tc, t2 = cfg.circle_steps, cfg.straight_max
    turns = _fly(_broadcast(state, 2), jnp.asarray([1.0, -1.0], jnp.float32), tc, params)  # (tc, 2)
    prefix = jax.tree_util.tree_map(lambda s0, t: jnp.concatenate([s0[None], t.reshape(-1)]), state, turns)
    n_p = 1 + 2 * tc
    first_turn = jnp.concatenate([jnp.zeros(1), jnp.tile(jnp.asarray([1.0, -1.0]), tc)])  # (n_p,)
    legs = _fly(prefix, jnp.zeros((n_p,), jnp.float32), t2, params)  # (t2, n_p)
    ends = jax.tree_util.tree_map(lambda p, q: jnp.concatenate([p[None], q]).reshape(-1), prefix, legs)  # j * n_p + p
    survive, score = _circles(ends, params, cfg)  # (2, (t2 + 1) * n_p)
    j = jnp.repeat(jnp.arange(t2 + 1), n_p)
    ft = jnp.tile(first_turn, t2 + 1)
    circle_dir = jnp.asarray([[1.0], [-1.0]])
    first = jnp.where(ft != 0, ft, jnp.where(j > 0, 0.0, 1.0))[None] * jnp.ones((2, 1))
    first = jnp.where((ft == 0)[None] & (j == 0)[None], circle_dir, first)
    return survive.reshape(-1), score.reshape(-1), first.reshape(-1).astype(jnp.float32)


def admissible(state: env.EnvState, params: env.EnvParams, cfg: ShieldConfig):
    """Whether `state` (not crashed) has an escape in the family: the cheap stage, then the full one."""
    return jax.lax.cond(
        cheap_ok(state, params, cfg), lambda s: jnp.bool_(True), lambda s: jnp.any(escapes(s, params, cfg)[0]), state
    )


def _resolve(state: env.EnvState, action, params: env.EnvParams, cfg: ShieldConfig):
    """Steps 1-3 for a state whose planned successor failed the cheap stage: (action, overridden)."""
    cands = jnp.asarray(CANDIDATES)
    order = jnp.argsort(jnp.abs(cands - action), stable=True)
    n_c = cands.shape[0]
    fallback = n_c + 1  # item 0: the planner's action; 1 .. n_c: the candidates; n_c + 1: the best escape

    def cond(carry):
        i, found, _ = carry
        return ~found & (i <= fallback)

    def body(carry):
        i, _, chosen = carry
        act = jnp.where(i == 0, action, cands[order[jnp.clip(i - 1, 0, n_c - 1)]])
        _, nxt, _, _, _ = env.step(None, state, act, params)
        target = jax.tree_util.tree_map(lambda s, n: jnp.where(i == fallback, s, n), state, nxt)
        quick = (i > 0) & (i < fallback) & cheap_ok(target, params, cfg)

        def full(t):
            survive, score, first = escapes(t, params, cfg)
            return jnp.any(survive), first[jnp.argmax(score)]

        ok, best_first = jax.lax.cond(quick, lambda t: (jnp.bool_(True), jnp.float32(0.0)), full, target)
        hit = (i < fallback) & ok
        chosen = jnp.where(hit, act, jnp.where(i == fallback, best_first, chosen))
        return i + 1, hit | (i == fallback), chosen

    i, _, chosen = jax.lax.while_loop(cond, body, (jnp.int32(0), jnp.bool_(False), action))
    return chosen.astype(jnp.float32), i > 1


def shield_action(state: env.EnvState, action, params: env.EnvParams, cfg: ShieldConfig):
    """One shielded decision for one vehicle: (action to fly, overridden). Jittable; `cfg` is
    static (`config_for(params)`). A state already done passes the action through."""
    action = jnp.reshape(jnp.asarray(action, jnp.float32), ())
    _, nxt, _, _, _ = env.step(None, state, action, params)
    ok = state.done | cheap_ok(nxt, params, cfg)
    return jax.lax.cond(ok, lambda: (action, jnp.bool_(False)), lambda: _resolve(state, action, params, cfg))


def shield_batch(states: env.EnvState, actions, params: env.EnvParams, cfg: ShieldConfig):
    """`shield_action` for a batch (N,) of vehicles: (actions (N,), overridden (N,)).

    The cheap stage runs on the whole batch; the vehicles it does not settle go through the
    full stage `cfg.chunk` at a time (a `while_loop` over chunks, gathered with a fixed size),
    so the cost follows the number of vehicles near a zone or an edge, not the batch size."""
    actions = jnp.reshape(jnp.asarray(actions, jnp.float32), (-1,))
    n = actions.shape[0]
    _, nxt, _, _, _ = jax.vmap(env.step, in_axes=(None, 0, 0, None))(None, states, actions, params)
    need = ~(states.done | jax.vmap(cheap_ok, in_axes=(0, None, None))(nxt, params, cfg))
    k = min(cfg.chunk, n)

    def cond(carry):
        return jnp.any(carry[0])

    def body(carry):
        need, out, over = carry
        idx = jnp.nonzero(need, size=k, fill_value=n)[0]
        take = jnp.minimum(idx, n - 1)
        sub = jax.tree_util.tree_map(lambda a: a[take], states)
        a2, o2 = jax.vmap(_resolve, in_axes=(0, 0, None, None))(sub, actions[take], params, cfg)
        out = out.at[idx].set(a2, mode="drop")
        over = over.at[idx].set(o2, mode="drop")
        need = need.at[idx].set(False, mode="drop")
        return need, out, over

    _, out, over = jax.lax.while_loop(cond, body, (need, actions, jnp.zeros((n,), bool)))
    return out, over


def make_decision(policy, params: env.EnvParams, shield: bool = True):
    """One decision for one vehicle, compiled: `decide(policy_params, state) -> (action, overridden)`
    (observation, policy and, with `shield`, the shield). What `decision_times_us` times and what
    the Gymnasium wrapper calls."""
    cfg = config_for(params) if shield else None

    @jax.jit
    def decide(policy_params, state):
        action = jnp.reshape(policy(policy_params, env.observation(state, params)), ()).astype(jnp.float32)
        if cfg is None:
            return action, jnp.bool_(False)
        return shield_action(state, action, params, cfg)

    return decide


def decision_times_us(policy, policy_params, params: env.EnvParams, states: env.EnvState, shield: bool) -> np.ndarray:
    """CPU microseconds (process time, all threads) of one compiled decision for each of the
    (N,) `states`, one vehicle at a time (batch of one), after one warm-up call."""
    decide = make_decision(policy, params, shield)
    one = [jax.tree_util.tree_map(lambda a, i=i: jnp.asarray(a[i]), states) for i in range(np.shape(states.x)[0])]
    if not one:
        return np.zeros(0)
    jax.block_until_ready(decide(policy_params, one[0]))
    out = np.empty(len(one))
    for i, s in enumerate(one):
        t0 = time.process_time_ns()
        jax.block_until_ready(decide(policy_params, s))
        out[i] = (time.process_time_ns() - t0) / 1e3
    return out


def sample_decisions(r, n: int, seed: int = 0) -> env.EnvState:
    """`n` states (drawn without replacement, seeded) at which the flights of rollout `r` (numpy)
    took a decision: what `decision_times_us` is measured over."""
    t_idx, f_idx = np.nonzero(np.asarray(r.alive))
    pick = np.random.default_rng(seed).permutation(t_idx.size)[: min(n, t_idx.size)]
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[t_idx[pick], f_idx[pick]], r.states)
