"""Batch rollout: fly a policy from N starts at once under `jit`/`vmap`.

Evaluation, plots, the demo, the planners' comparison and the feasibility check all use it.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.evaluation import programs
from parafoil_rl.evaluation.shield import ShieldConfig, config_for, shield_batch
from parafoil_rl.sim import env


class Rollout(NamedTuple):
    """Time-major trajectories of N flights over T steps (T + 1 states).

    After a flight ends its state stays frozen, so `states[t]` for t past the end repeats
    the final state; `alive[t]` says whether step t was still flown.
    """

    states: env.EnvState  # each field (T + 1, N)
    actions: jax.Array  # (T, N), the clipped actions flown
    rewards: jax.Array  # (T, N)
    alive: jax.Array  # (T, N) bool
    outcome: jax.Array  # (N,) outcome codes
    landing_point: jax.Array  # (N, 2) position at the end (the landing point when landed)
    landing_error: jax.Array  # (N,) m, NaN unless landed
    returns: jax.Array  # (N,) undiscounted
    overridden: jax.Array  # (T, N) bool: the safety shield replaced the policy's action (all False unshielded)


PolicyFn = Callable[[object, jax.Array], jax.Array]  # (policy_params, observation) -> action ()


def starts_to_states(starts, params: env.EnvParams, disturbance_keys=None) -> env.EnvState:
    """(N, 3) array of (x, y, heading_rad) -> batched EnvState. Under a disturbance,
    `disturbance_keys` (N, 2) draws each flight's wind and vehicle (env.disturbance_keys)."""
    starts = jnp.asarray(starts, jnp.float32)
    if params.disturbance is None:
        return jax.vmap(lambda s: env.state_at(s[0], s[1], s[2], params))(starts)
    if disturbance_keys is None:
        raise ValueError("these params fly a disturbance: pass disturbance_keys (env.disturbance_keys(key, n))")
    return jax.vmap(lambda s, k: env.state_at(s[0], s[1], s[2], params, k))(starts, disturbance_keys)


_states_jit = jax.jit(starts_to_states)


def states_for(starts, params: env.EnvParams, disturbance_keys=None) -> env.EnvState:
    """`starts_to_states`, from one compiled program in calm air. Called eagerly, each jnp
    operation of the vmapped `state_at` is a program of its own, lowered and looked up once per
    process (about 1 s of a `plan`). A disturbance's draw stays eager: compiled whole, its vehicle
    scales come out 1 ulp apart, and every disturbed flight would change."""
    if params.disturbance is None:
        return _states_jit(np.asarray(starts, np.float32), params, None)
    return starts_to_states(starts, params, disturbance_keys)


def random_starts(key, n: int, params: env.EnvParams):
    """(n, 3) starts (x, y, heading in rad) from the start distribution of docs/model.md."""
    keys = jax.random.split(key, n)
    x, y, h = jax.vmap(lambda k: env.sample_start(k, params))(keys)
    return jnp.stack([x, y, h], axis=-1)


@partial(jax.jit, static_argnames=("policy", "n_steps", "shield"))
def rollout(
    policy: PolicyFn,
    policy_params,
    params: env.EnvParams,
    states: env.EnvState,
    n_steps: int,
    shield: ShieldConfig | None = None,
) -> Rollout:
    """Fly `policy` from each of the batched `states` for `n_steps` steps (env.max_steps for a full flight).

    `policy(policy_params, obs)` maps one observation to one action. It is a static argument
    (a module-level function), and its weights `policy_params` are traced, so new weights do
    not recompile. With `shield` (a `shield.ShieldConfig`, `shield.config_for(params)`) every
    action goes through the safety shield (evaluation/shield.py) before it is flown.
    """

    def one_step(state, _):
        obs = jax.vmap(env.observation, in_axes=(0, None))(state, params)
        action = jnp.reshape(jax.vmap(policy, in_axes=(None, 0))(policy_params, obs), (-1,))
        if shield is None:
            over = jnp.zeros(action.shape, bool)
        else:
            action, over = shield_batch(state, action, params, shield)
        _, nxt, reward, _, _ = jax.vmap(env.step, in_axes=(None, 0, 0, None))(None, state, action, params)
        return nxt, (nxt, jnp.clip(action, -1, 1), reward, ~state.done, over & ~state.done)

    final, (traj, actions, rewards, alive, overridden) = jax.lax.scan(one_step, states, None, length=n_steps)
    return from_scan(states, final, traj, actions, rewards, alive, overridden)


def from_scan(states, final, traj, actions, rewards, alive, overridden) -> Rollout:
    """A `Rollout` from a scan over steps: the first `states`, the `final` ones, the per-step
    trajectory `traj` (T, N) and the per-step outputs (any flyer of EnvState-shaped states)."""
    all_states = jax.tree_util.tree_map(lambda s0, s: jnp.concatenate([s0[None], s], axis=0), states, traj)
    return Rollout(
        states=all_states,
        actions=actions,
        rewards=rewards,
        alive=alive,
        outcome=final.outcome,
        landing_point=jnp.stack([final.x, final.y], axis=-1),
        landing_error=final.landing_error,
        returns=jnp.sum(rewards, axis=0),
        overridden=overridden,
    )


MAX_ROLLOUT_BYTES = 12 * 2**30  # the peak memory a batch of flights may need: refused above this
# Peak memory of an evaluation over the bytes of its trajectories, measured on env1 with the
# shield (evaluate --tests 5000 and 40000: 37.7 kB per flight against 7.1 kB of trajectory): XLA's
# scan buffers, the observations, the labels and the copies to numpy. Rounded up.
PEAK_FACTOR = 6


def memory_bytes(params: env.EnvParams, n: int) -> int:
    """Peak bytes that `fly` and its scoring need for `n` full flights (trajectories x PEAK_FACTOR)."""
    one = states_for(np.zeros((1, 3), np.float32), params, env.disturbance_keys(jax.random.PRNGKey(0), 1))
    state = sum(np.asarray(leaf).nbytes for leaf in jax.tree_util.tree_leaves(one))
    return int(PEAK_FACTOR * (env.max_steps(params) + 1) * n * (state + 4 * 4))


def check_batch(params: env.EnvParams, n: int, flag: str = "--tests", extra: int = 0) -> None:
    """Refuse, before allocating, a batch of `n` (+ `extra`) flights that would not fit MAX_ROLLOUT_BYTES."""
    need = memory_bytes(params, n + extra)
    if need > MAX_ROLLOUT_BYTES:
        raise ValueError(
            f"{flag} {n:,}: the flights would need about {need / 2**30:.1f} GiB of memory; "
            f"at most {MAX_ROLLOUT_BYTES / 2**30:.0f} GiB (give fewer)"
        )


def fly(
    policy: PolicyFn, policy_params, params: env.EnvParams, starts, shield: bool = False, disturbance_keys=None
) -> Rollout:
    """Full flights of `policy` from (N, 3) starts (x, y, heading_rad); `shield=True` flies
    every action through the safety shield (evaluation/shield.py). Under a disturbance,
    `disturbance_keys` (N, 2) give each flight its draw: the same keys, the same wind for
    every planner."""
    cfg = config_for(params) if shield else None
    states = states_for(starts, params, disturbance_keys)
    n_steps = env.max_steps(params)
    policy_name = programs.function_name(policy)
    if policy_name is None:
        return rollout(policy, policy_params, params, states, n_steps, cfg)
    name = f"rollout|{policy_name}|{n_steps}|{cfg}"
    fields = dict.fromkeys(Rollout._fields[1:], 0)
    out_tree = jax.tree_util.tree_structure(Rollout(states=states, **fields))  # the scan keeps the states' structure
    run = lambda pp, p, s: rollout(policy, pp, p, s, n_steps, cfg)
    return programs.call(name, run, (policy_params, params, states), out_tree)


def to_numpy(r: Rollout) -> Rollout:
    return jax.tree_util.tree_map(np.asarray, r)
