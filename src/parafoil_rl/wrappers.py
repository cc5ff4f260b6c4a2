"""Gymnasium wrappers for the parafoil env.

    env = parafoil_rl.wrappers.Shield(gymnasium.make("parafoil_rl/Env1-v0"))
    envs = parafoil_rl.wrappers.VectorShield(parafoil_rl.sim.gym_env.make_vec_env(256, "env2", disturbance="moderate"))

`Shield` passes each action through the safety shield (evaluation/shield.py) before the env
flies it: the action is kept when the state after it still has an escape manoeuvre, and
replaced otherwise. `info["shield_overridden"]` says whether it was replaced, and
`info["shield_action"]` is the action flown. The check reads the wrapped env's functional
state (`env.unwrapped.state`, an `EnvState`) and its `params`. `VectorShield` does the same
for the vector env (`shield_batch` on its batched states; `info["shield_overridden"]` is then
an array). Under a disturbance both run the robust shield, which reads only the estimate
(docs/shield.md, "Under a disturbance").
"""

from __future__ import annotations

import math

import gymnasium as gym
import jax
import numpy as np

from parafoil_rl.evaluation import shield as _shield
from parafoil_rl.sim import env as _env


def _functional(unwrapped):
    params = getattr(unwrapped, "params", None)
    if params is None and hasattr(unwrapped, "func_env"):
        params = getattr(unwrapped.func_env, "params", None)
    if getattr(unwrapped, "plant", "4dof") != "4dof":
        raise TypeError(
            "Shield: the shield predicts with the 4-DOF model; it does not fly the 6-DOF plant (docs/plant.md)"
        )
    if not isinstance(params, _env.EnvParams) or not hasattr(type(unwrapped), "state"):
        raise TypeError(f"Shield needs a parafoil_rl env (with .params and .state), got {type(unwrapped).__name__}")
    return params


class Shield(gym.ActionWrapper):
    """Replace an action whose successor has no escape manoeuvre (see the module docstring)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        params = _functional(env.unwrapped)
        cfg = _shield.config_for(params)
        self._decide = jax.jit(lambda state, a: _shield.shield_action(state, a, params, cfg))
        self.overrides = 0

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.size != 1 or not math.isfinite(float(a.reshape(-1)[0])):
            return self.env.step(action)  # the env's own one-line ValueError
        flown, over = self._decide(self.env.unwrapped.state, np.float32(a.reshape(-1)[0]))
        flown, over = float(flown), bool(over)
        self.overrides += int(over)
        obs, reward, terminated, truncated, info = self.env.step(np.asarray([flown], np.float32))
        info = dict(info, shield_overridden=over, shield_action=flown)
        return obs, reward, terminated, truncated, info

    def action(self, action):  # ActionWrapper's hook; step above does the work
        return action


class VectorShield(gym.vector.VectorWrapper):
    """The shield for `ParafoilVectorEnv`: every env's action through `shield.shield_batch`."""

    def __init__(self, env: gym.vector.VectorEnv):
        super().__init__(env)
        inner = env.unwrapped
        if getattr(inner, "plant", "4dof") != "4dof":
            raise TypeError(
                "VectorShield: the shield predicts with the 4-DOF model; it does not fly the 6-DOF plant (docs/plant.md)"
            )
        if not hasattr(type(inner), "env_states") or not isinstance(getattr(inner, "params", None), _env.EnvParams):
            raise TypeError(f"VectorShield needs a parafoil_rl vector env, got {type(inner).__name__}")
        params = inner.params
        cfg = _shield.config_for(params)
        self._decide = jax.jit(lambda states, a: _shield.shield_batch(states, a, params, cfg))
        self.overrides = 0

    def step(self, actions):
        inner = self.env.unwrapped
        a = inner.check_actions(actions)  # the env's own checks and messages, before the shield
        flown, over = self._decide(inner.env_states, np.reshape(np.asarray(a, np.float32), -1))
        self.overrides += int(np.sum(np.asarray(over)))
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(flown, np.float32))
        return (
            obs,
            reward,
            terminated,
            truncated,
            dict(info, shield_overridden=np.asarray(over), shield_action=np.asarray(flown)),
        )
