"""Batch flights on the 6-DOF plant: `fly_plant` is rollout.fly for sim/plant_env.py.

The result is a `rollout.Rollout` whose `states` are the 4-DOF faces of the plant's states
(env.EnvState), so the scorer, the plots and the metrics read it unchanged. No shield: it
predicts with the 4-DOF model.

`check_plant`, `shield_for` and `fly_on` are the one place that resolves which model a command
flies (`--plant 4dof | 6dof`): evaluate, plan and demo all go through them.
"""

from __future__ import annotations

import warnings
from functools import partial

import jax
import jax.numpy as jnp

from parafoil_rl.evaluation import rollout
from parafoil_rl.evaluation.rollout import PolicyFn, Rollout
from parafoil_rl.sim import env, plant_env


def starts_to_states(starts, params: plant_env.PlantEnvParams, disturbance_keys=None) -> plant_env.PlantEnvState:
    """(N, 3) array of (x, y, heading_rad) -> batched trimmed plant states; under a disturbance,
    `disturbance_keys` (N, 2) draws each flight's (env.disturbance_keys), as rollout.starts_to_states."""
    starts = jnp.asarray(starts, jnp.float32)
    if params.env.disturbance is None:
        return jax.vmap(lambda s: plant_env.state_at(s[0], s[1], s[2], params))(starts)
    if disturbance_keys is None:
        raise ValueError("these params fly a disturbance: pass disturbance_keys (env.disturbance_keys(key, n))")
    return jax.vmap(lambda s, k: plant_env.state_at(s[0], s[1], s[2], params, k))(starts, disturbance_keys)


@partial(jax.jit, static_argnames=("policy", "n_steps"))
def rollout_plant(
    policy: PolicyFn, policy_params, params: plant_env.PlantEnvParams, states: plant_env.PlantEnvState, n_steps: int
) -> Rollout:
    """Fly `policy` from each of the batched plant `states` for `n_steps` decisions (a lax.scan,
    as rollout.rollout); `policy(policy_params, obs)` maps one observation to one action."""

    def one_step(state, _):
        obs = jax.vmap(env.observation, in_axes=(0, None))(state.flight, params.env)
        action = jnp.reshape(jax.vmap(policy, in_axes=(None, 0))(policy_params, obs), (-1,))
        _, nxt, reward, _, _ = jax.vmap(plant_env.step, in_axes=(None, 0, 0, None))(None, state, action, params)
        alive = ~state.flight.done
        return nxt, (nxt.flight, jnp.clip(action, -1, 1), reward, alive)

    final, (traj, actions, rewards, alive) = jax.lax.scan(one_step, states, None, length=n_steps)
    return rollout.from_scan(states.flight, final.flight, traj, actions, rewards, alive, jnp.zeros_like(alive))


def fly_plant(
    policy: PolicyFn, policy_params, params, starts, n_steps: int | None = None, disturbance_keys=None
) -> Rollout:
    """Full flights of `policy` on the plant from (N, 3) starts (x, y, heading_rad). `params` is
    a `plant_env.PlantEnvParams`, or `env.EnvParams` / a scenario to build one from. Under a
    disturbance, `disturbance_keys` (N, 2): the same keys give the 4-DOF flights' draws."""
    if not isinstance(params, plant_env.PlantEnvParams):
        params = plant_env.make_params(params)
    states = starts_to_states(starts, params, disturbance_keys)
    n = plant_env.max_steps(params) if n_steps is None else n_steps
    return rollout_plant(policy, policy_params, params, states, n)


PLANTS = plant_env.PLANTS
SHIELD_REFUSED = "--plant 6dof: the shield predicts with the 4-DOF model; pass --no-shield"


def check_plant(plant: str) -> str:
    """`plant` if it names a model to fly ("4dof" or "6dof"), else a ValueError naming --plant."""
    return plant_env.check_plant(plant, "--plant")


def shield_for(plant: str, shield: bool | None, default: bool = True) -> bool:
    """Whether to fly the shield on `plant`: `shield`, or `default` when None (not given). On
    the 6-DOF plant the shield is not supported (it predicts with the 4-DOF model): an explicit
    `shield=True` is refused, and a default of on is turned off with a warning."""
    if check_plant(plant) == "4dof":
        return default if shield is None else bool(shield)
    if shield:
        raise ValueError(SHIELD_REFUSED)
    if shield is None and default:
        warnings.warn(
            "--plant 6dof: the safety shield is OFF (it predicts with the 4-DOF model); "
            "the planner flies alone (pass --no-shield to silence this)",
            stacklevel=2,
        )
    return False


def fly_on(
    plant: str, policy: PolicyFn, policy_params, params, starts, shield: bool = False, disturbance_keys=None
) -> Rollout:
    """Full flights of a JAX `policy` on `plant`: `rollout.fly` on "4dof" (`params` an
    env.EnvParams), `fly_plant` on "6dof" (the plant built from `params`; no shield)."""
    if check_plant(plant) == "4dof":
        return rollout.fly(policy, policy_params, params, starts, shield=shield, disturbance_keys=disturbance_keys)
    if shield:
        raise ValueError(SHIELD_REFUSED)
    return fly_plant(policy, policy_params, params, starts, disturbance_keys=disturbance_keys)
