"""Gymnasium's Pendulum-v1 as a functional JAX environment, for the learner's sanity check.

A line-for-line port of gymnasium/envs/classic_control/pendulum.py (g = 10), with the same
functional interface as `env.py`, so `learn.loop.make_train` runs TD3 on it unchanged. The test
suite checks it against Gymnasium's own Pendulum-v1 step by step; the benchmark
`benchmarks/pendulum_td3.py` checks our TD3 against the return the Stable-Baselines3 zoo
publishes for TD3 on Pendulum-v1.

Actions in [-1, 1] are scaled to the torque range [-2, 2]. Episodes are truncated (not
terminated) after 200 steps, as Gymnasium's TimeLimit does.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium.spaces
import jax
import jax.numpy as jnp
import numpy as np

OBS_SIZE = 3
MAX_SPEED, MAX_TORQUE, DT, G, MASS, LENGTH = 8.0, 2.0, 0.05, 10.0, 1.0, 1.0
MAX_EPISODE_STEPS = 200


class PendulumParams(NamedTuple):
    max_episode_steps: int = MAX_EPISODE_STEPS


default_params = PendulumParams()


def observation_space(params: PendulumParams = default_params) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)


def action_space(params: PendulumParams = default_params) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)  # torque / MAX_TORQUE


class PendulumState(NamedTuple):
    theta: jax.Array
    theta_dot: jax.Array
    t: jax.Array


def _obs(s: PendulumState):
    return jnp.stack([jnp.cos(s.theta), jnp.sin(s.theta), s.theta_dot]).astype(jnp.float32)


def reset(key, params: PendulumParams = PendulumParams()):
    k1, k2 = jax.random.split(key)
    s = PendulumState(
        theta=jax.random.uniform(k1, minval=-jnp.pi, maxval=jnp.pi),
        theta_dot=jax.random.uniform(k2, minval=-1.0, maxval=1.0),
        t=jnp.int32(0),
    )
    return _obs(s), s


def angle_normalize(x):
    return ((x + jnp.pi) % (2 * jnp.pi)) - jnp.pi


def step(key, s: PendulumState, action, params: PendulumParams = PendulumParams()):
    del key
    u = jnp.clip(jnp.reshape(action, ()) * MAX_TORQUE, -MAX_TORQUE, MAX_TORQUE)
    cost = angle_normalize(s.theta) ** 2 + 0.1 * s.theta_dot**2 + 0.001 * u**2
    new_dot = s.theta_dot + (3 * G / (2 * LENGTH) * jnp.sin(s.theta) + 3.0 / (MASS * LENGTH**2) * u) * DT
    new_dot = jnp.clip(new_dot, -MAX_SPEED, MAX_SPEED)
    nxt = PendulumState(theta=s.theta + new_dot * DT, theta_dot=new_dot, t=s.t + 1)
    truncated = nxt.t >= params.max_episode_steps
    info = {"truncated": truncated, "outcome": jnp.int32(0), "landing_error": jnp.float32(jnp.nan)}
    return _obs(nxt), nxt, -cost, jnp.bool_(False), info


def preview_reward(s: PendulumState, action, params: PendulumParams = PendulumParams()):
    return step(None, s, action, params)[2]
