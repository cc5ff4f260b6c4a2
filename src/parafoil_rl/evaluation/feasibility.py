"""Which starts cannot avoid a crash, whatever the controls (docs/design.md, "Unavoidable starts").

A start (x, y, heading) is labelled **avoidable** when one of a family of Dubins-like escape
manoeuvres survives; otherwise **unavoidable**. A manoeuvre is

    full turn s1 in {left, right} for T1 s   (T1 = 0 .. T_circle; T1 = 0: no first turn)
    straight for T2 s                       (T2 in 0, 2, .., 20)
    full turn s2 in {left, right} for T_circle s

with T_circle = ceil(2 pi R_min / v_xy / dt) (17 s for the paper's vehicle: one full circle).
It survives when no step up to the end of the final circle crashes (the landing, if it comes
first, also counts as survival). Without wind this is exact as a sufficient condition: a full
circle flown without a crash returns to the same state, so it can be repeated until landing;
with wind the horizon is an approximation that the validation in docs/design.md checks.
Full-rate turns are the extremal (Dubins) controls for turning away from a wall or a zone, so
the family is what a minimum-radius escape uses; the straight leg covers escapes along a
corridor before there is room to circle.

The manoeuvres are flown with env.step (the one implementation of the dynamics and the crash
check) under jit/vmap/lax.scan, in two stages: four cheap manoeuvres (circle at once, or after
8 s straight, either way) settle most starts, and only the rest fly the full family.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.evaluation import plant_rollout, rollout
from parafoil_rl.sim import env, plant_env

T2_CHOICES = tuple(range(0, 21, 2))


def circle_steps(params: env.EnvParams) -> int:
    """Steps of one full circle at the maximum turn rate (17 for the paper's vehicle)."""
    v = params.vehicle
    return int(math.ceil(2.0 * math.pi / float(v.max_turn_rate) / float(v.dt) - 1e-9))


def manoeuvres(params: env.EnvParams, full: bool = True) -> np.ndarray:
    """(M, 4) float32 rows (s1, T1, T2, s2) in steps; `full=False`: the four cheap ones."""
    tc = circle_steps(params)
    rows = []
    if full:
        for t1 in range(0, tc + 1):
            for s1 in (1.0,) if t1 == 0 else (-1.0, 1.0):
                for t2 in T2_CHOICES:
                    for s2 in (-1.0, 1.0):
                        rows.append((s1, t1, t2, s2))
    else:
        rows = [(1.0, 0, 0, -1.0), (1.0, 0, 0, 1.0), (1.0, 0, 8, -1.0), (1.0, 0, 8, 1.0)]
    return np.asarray(rows, np.float32)


def _model(params):
    """(the 4-DOF params, batched states from (starts, keys), one batched step, the 4-DOF face of
    a state) of the model that `params` fly: env.EnvParams the 4-DOF model, plant_env.PlantEnvParams
    the 6-DOF plant (the escapes flown under its yaw-rate tracker)."""
    if isinstance(params, plant_env.PlantEnvParams):
        states = lambda starts, keys: plant_rollout.starts_to_states(starts, params, keys)  # noqa: E731
        return params.env, states, jax.vmap(plant_env.step, in_axes=(None, 0, 0, None)), lambda s: s.flight
    states = lambda starts, keys: rollout.starts_to_states(starts, params, keys)  # noqa: E731
    return params, states, jax.vmap(env.step, in_axes=(None, 0, 0, None)), lambda s: s


@partial(jax.jit, static_argnames=("n_steps", "t_circle"))
def _survives(starts, man, params, n_steps: int, t_circle: int, keys=None):
    """(N, M) bool: manoeuvre m flown from start n survives its horizon T1 + T2 + T_circle
    (under a disturbance, in the flight's own draw from `keys` (N, 2)), on the model of `params`."""
    n, m = starts.shape[0], man.shape[0]
    keys = None if keys is None else jnp.repeat(keys, m, axis=0)
    ep, make_states, vstep, face = _model(params)
    states = make_states(jnp.repeat(starts, m, axis=0), keys)
    s1, t1, t2, s2 = (jnp.tile(man[:, i], n) for i in range(4))
    dt = ep.vehicle.dt
    horizon = (t1 + t2 + t_circle) * dt

    def pending(state):  # still flying, not yet past its horizon, and its start not yet settled
        f = face(state)
        flying = ~f.done & (f.time <= horizon + 1e-3 * dt)
        survived = (~f.done | (f.outcome == env.LANDED)) & (f.time > horizon + 1e-3 * dt)
        settled = jnp.any(survived.reshape(n, m), axis=1)
        return flying & ~jnp.repeat(settled, m)

    def cond(carry):
        k, state = carry
        return (k < n_steps) & jnp.any(pending(state))

    def body(carry):  # stops early once every start is settled (some manoeuvre survived, or all crashed)
        k, state = carry
        kf = k.astype(jnp.float32)
        a = jnp.where(kf < t1, s1, jnp.where(kf < t1 + t2, 0.0, s2))
        _, nxt, _, _, _ = vstep(None, state, a, params)
        return k + 1, nxt

    _, final = jax.lax.while_loop(cond, body, (jnp.int32(0), states))
    final = face(final)
    crashed = (final.outcome == env.NO_FLY_ZONE) | (final.outcome == env.OUT_OF_AREA)
    ok = ~crashed | (final.time > horizon + 1e-3 * dt)
    return ok.reshape(n, m)


STAGE1_CHUNK = 1024  # starts per call of the cheap stage (fixed shapes: one compile each)
STAGE2_CHUNK = 64  # starts per call of the full family (64 x 804 manoeuvres)


def unavoidable(starts, params: env.EnvParams, final_circles: int = 1, disturbance_keys=None) -> np.ndarray:
    """(N,) bool: True where no manoeuvre of the family avoids a crash from the (N, 3) starts
    (x, y, heading_rad), at the scenario's altitude. Starts inside a zone or outside the area
    are unavoidable (the first step already crashes).

    Calls are padded to fixed chunk sizes, so each stage compiles once (per vehicle turn
    rate); the scenario's numbers are traced, so env1 and env2 share the compiled code.
    `final_circles` > 1 lengthens the survival horizon (a sensitivity check for wind). Under a
    disturbance, `disturbance_keys` (N, 2) fly each start in its flight's own draw (the wind
    and vehicle that flight really meets): the floor under that disturbance. `params` a
    plant_env.PlantEnvParams: the family flown on the 6-DOF plant (its own floor)."""
    starts = np.asarray(starts, np.float32).reshape(-1, 3)
    n = starts.shape[0]
    if n == 0:
        return np.zeros(0, bool)
    ep = _model(params)[0]
    tc = circle_steps(ep) * int(final_circles)
    result = np.ones(n, bool)
    keys = None if ep.disturbance is None else np.asarray(disturbance_keys)

    def run(idx, man, per):
        """Survival of the starts `idx` under any of `man`, in padded chunks of `per`."""
        ok = np.zeros(idx.size, bool)
        n_steps = int(np.max(man[:, 1] + man[:, 2])) + tc
        man_j = jnp.asarray(man)
        for lo in range(0, idx.size, per):
            part = idx[lo : lo + per]
            padded = np.repeat(starts[part[:1]], per, axis=0)
            padded[: part.size] = starts[part]
            k = None
            if keys is not None:
                k = np.repeat(keys[part[:1]], per, axis=0)
                k[: part.size] = keys[part]
            surv = np.asarray(_survives(jnp.asarray(padded), man_j, params, n_steps, tc, k))
            ok[lo : lo + part.size] = surv[: part.size].any(axis=1)
        return ok

    all_idx = np.arange(n)
    ok1 = run(all_idx, manoeuvres(ep, full=False), STAGE1_CHUNK)
    result[ok1] = False
    rest = all_idx[~ok1]
    if rest.size:
        ok2 = run(rest, manoeuvres(ep, full=True), STAGE2_CHUNK)
        result[rest[ok2]] = False
    return result


def random_search_escapes(
    starts,
    params: env.EnvParams,
    key,
    n_seq: int = 4096,
    horizon: int = 60,
    hold_max: int = 4,
    levels=(-1.0, -0.5, 0.0, 0.5, 1.0),
) -> np.ndarray:
    """(N,) bool: whether any of `n_seq` random piecewise-constant action sequences (levels
    held for 1..hold_max steps) survives `horizon` steps from each start. A denser, unstructured
    check of the manoeuvre family (used to validate `unavoidable`)."""
    starts = np.asarray(starts, np.float32).reshape(-1, 3)
    levels = jnp.asarray(levels, jnp.float32)
    found = np.zeros(starts.shape[0], bool)
    for i, start in enumerate(starts):
        key, k1, k2 = jax.random.split(key, 3)
        found[i] = bool(_random_search_one(jnp.asarray(start), params, k1, n_seq, horizon, hold_max, levels))
    return found


@partial(jax.jit, static_argnames=("n_seq", "horizon", "hold_max"))
def _random_search_one(start, params, key, n_seq, horizon, hold_max, levels):
    k1, k2 = jax.random.split(key)
    lv = jax.random.randint(k1, (n_seq, horizon), 0, levels.shape[0])
    hold = jax.random.randint(k2, (n_seq, horizon), 1, hold_max + 1)
    # piecewise constant: switch to a new level when the running hold counter expires
    switch = jnp.cumsum(hold, axis=1)
    t = jnp.arange(horizon)

    def seq_actions(lv_row, sw_row):
        idx = jnp.clip(jnp.searchsorted(sw_row, t, side="right"), 0, horizon - 1)
        return levels[lv_row[idx]]

    actions = jax.vmap(seq_actions)(lv, switch)  # (n_seq, horizon)
    states = rollout.starts_to_states(jnp.repeat(start[None], n_seq, axis=0), params)
    vstep = jax.vmap(env.step, in_axes=(None, 0, 0, None))

    def body(state, a):
        _, nxt, _, _, _ = vstep(None, state, a, params)
        return nxt, None

    final, _ = jax.lax.scan(body, states, actions.T)
    crashed = (final.outcome == env.NO_FLY_ZONE) | (final.outcome == env.OUT_OF_AREA)
    return jnp.any(~crashed)


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion k / n (scipy.stats.binomtest)."""
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def measure(scenario: str, n: int = 20_000, seed: int = 0) -> dict:
    """Unavoidable share over `n` uniform random starts (the training start distribution, docs/model.md), with a Wilson 95% CI."""
    import time

    params = env.make_params(scenario)
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(seed), n, params))
    unavoidable(starts[:64], params)  # compile
    t0 = time.perf_counter()
    lab = unavoidable(starts, params)
    dt = time.perf_counter() - t0
    k = int(lab.sum())
    lo, hi = wilson(k, n)
    return {
        "scenario": scenario,
        "starts": n,
        "unavoidable": k,
        "share": k / n,
        "lo": lo,
        "hi": hi,
        "seconds": dt,
        "labels": lab,
        "start_array": starts,
    }


def report(scenarios, starts: int = 20_000, seed: int = 0, validate: int = 0):
    """The lines of `parafoil-rl feasibility`: each scenario's unavoidable share with its Wilson CI
    and, with `validate`, the random-search and longer-horizon checks of the labels."""
    for sc in scenarios:
        r = measure(sc, starts, seed)
        yield (
            f"{sc}: {r['unavoidable']}/{r['starts']} unavoidable = {100 * r['share']:.2f}% "
            f"[95% CI {100 * r['lo']:.2f}, {100 * r['hi']:.2f}] in {r['seconds']:.2f} s"
        )
        if validate:
            params = env.make_params(sc)
            rng = np.random.default_rng(seed)
            lab, st = r["labels"], r["start_array"]
            un = rng.permutation(np.nonzero(lab)[0])[:validate]
            esc = random_search_escapes(st[un], params, jax.random.PRNGKey(seed + 1))
            yield f"  random search (4096 seqs x 60 s) escapes from {int(esc.sum())}/{un.size} starts labelled unavoidable"
            if esc.any():
                yield f"  disagreements: {st[un][esc].round(2).tolist()}"
            long = unavoidable(st, params, final_circles=3)
            changed = int((long & ~lab).sum())
            yield (
                f"  horizon x3 final circles: {int(long.sum())} unavoidable ({changed} more than with one circle, "
                f"{int((~long & lab).sum())} fewer)"
            )


if __name__ == "__main__":  # `python -m parafoil_rl.evaluation.feasibility`: the `feasibility` command
    import sys

    from parafoil_rl.app.cli import main

    raise SystemExit(main(["feasibility", *sys.argv[1:]]))
