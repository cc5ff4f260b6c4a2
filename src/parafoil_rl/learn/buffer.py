"""A fixed-size replay buffer as arrays, so adding and sampling run inside `jit`.

Old transitions are overwritten first-in first-out once it is full (paper Section 5.2).
Sampling is uniform, or with `prioritized` proportional to each transition's priority
(learn/priorities.py: a new transition gets the largest priority seen so far).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.learn import priorities
from parafoil_rl.learn.agents import Batch


class ReplayBuffer(NamedTuple):
    obs: jax.Array  # (capacity, obs_size)
    action: jax.Array  # (capacity,)
    reward: jax.Array
    done: jax.Array
    next_obs: jax.Array
    size: jax.Array  # int32, number of valid transitions
    ptr: jax.Array  # int32, next slot to write
    # prioritized replay only (None otherwise): the sum tree of the slots' priorities, and the
    # largest priority given so far (what a new transition gets, so it is drawn soon)
    priority: jax.Array | None = None
    max_priority: jax.Array | None = None


def init_buffer(capacity: int, obs_size: int, prioritized: bool = False) -> ReplayBuffer:
    z = jnp.zeros
    tree = priorities.init_tree(capacity) if prioritized else None
    return ReplayBuffer(
        obs=z((capacity, obs_size), jnp.float32),
        action=z((capacity,), jnp.float32),
        reward=z((capacity,), jnp.float32),
        done=z((capacity,), jnp.float32),
        next_obs=z((capacity, obs_size), jnp.float32),
        size=jnp.int32(0),
        ptr=jnp.int32(0),
        priority=tree,
        max_priority=jnp.float32(1.0) if prioritized else None,
    )


def add(buf: ReplayBuffer, obs, action, reward, done, next_obs) -> ReplayBuffer:
    i = buf.ptr
    capacity = buf.action.shape[0]
    if buf.priority is not None:
        buf = buf._replace(priority=priorities.update(buf.priority, i[None], buf.max_priority[None]))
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
    return _batch_at(buf, idx)


def _batch_at(buf: ReplayBuffer, idx, weight=None) -> Batch:
    """The transitions in slots `idx`, with their importance-sampling `weight` if any."""
    return Batch(
        obs=buf.obs[idx],
        action=buf.action[idx],
        reward=buf.reward[idx],
        done=buf.done[idx],
        next_obs=buf.next_obs[idx],
        weight=weight,
    )


def mark_filled(buf: ReplayBuffer) -> ReplayBuffer:
    """A prioritized `buf` whose first `size` slots were written directly (the demonstrations'
    prefill) with the largest priority each, as `add` gives; an unprioritized one unchanged."""
    if buf.priority is None:
        return buf
    capacity = buf.action.shape[0]
    slots = jnp.arange(capacity)
    filled = jnp.where(slots < buf.size, buf.max_priority, 0.0)
    return buf._replace(priority=priorities.update(priorities.init_tree(capacity), slots, filled))


def sample_prioritized(key, buf: ReplayBuffer, batch_size: int, beta) -> tuple[Batch, jax.Array]:
    """A batch drawn by priority, its `weight` the importance-sampling weights at exponent
    `beta`, and the slots drawn (whose priorities the training loop then sets from their TD errors)."""
    capacity = buf.action.shape[0]
    last = (buf.ptr - 1) % capacity  # the newest transition: always filled
    idx = priorities.sample(key, buf.priority, batch_size, last)
    return _batch_at(buf, idx, priorities.importance_weights(buf.priority, idx, buf.size, beta)), idx
