"""A fixed-size replay buffer as arrays, so adding and sampling run inside `jit`.

Old transitions are overwritten first-in first-out once it is full (paper Section 5.2).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.learn.agents import Batch


class ReplayBuffer(NamedTuple):
    obs: jax.Array  # (capacity, obs_size)
    action: jax.Array  # (capacity,)
    reward: jax.Array
    done: jax.Array
    next_obs: jax.Array
    size: jax.Array  # int32, number of valid transitions
    ptr: jax.Array  # int32, next slot to write


def init_buffer(capacity: int, obs_size: int) -> ReplayBuffer:
    z = jnp.zeros
    return ReplayBuffer(
        obs=z((capacity, obs_size), jnp.float32),
        action=z((capacity,), jnp.float32),
        reward=z((capacity,), jnp.float32),
        done=z((capacity,), jnp.float32),
        next_obs=z((capacity, obs_size), jnp.float32),
        size=jnp.int32(0),
        ptr=jnp.int32(0),
    )


def add(buf: ReplayBuffer, obs, action, reward, done, next_obs) -> ReplayBuffer:
    i = buf.ptr
    capacity = buf.action.shape[0]
    return buf._replace(
        obs=buf.obs.at[i].set(obs),
        action=buf.action.at[i].set(action),
        reward=buf.reward.at[i].set(reward),
        done=buf.done.at[i].set(done.astype(jnp.float32)),
        next_obs=buf.next_obs.at[i].set(next_obs),
        size=jnp.minimum(buf.size + 1, capacity),
        ptr=(i + 1) % capacity,
    )


def sample(key, buf: ReplayBuffer, batch_size: int) -> Batch:
    """Uniform sample with replacement from the valid part of the buffer."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return Batch(
        obs=buf.obs[idx], action=buf.action[idx], reward=buf.reward[idx], done=buf.done[idx], next_obs=buf.next_obs[idx]
    )
