"""Proportional prioritized replay (Schaul et al. 2016, "Prioritized Experience Replay") as arrays.

A sum tree over the replay buffer's slots: leaf i holds slot i's priority p_i = (|TD error| +
eps)^alpha, each inner node the sum of its two children, so drawing a slot with probability
p_i / sum_j p_j is one descent of the tree (`sample`), and changing a batch of priorities is
one pass up it (`update`), both O(batch x log capacity) inside `jit`. Written here rather than
taken from a library: the replay libraries (Reverb, cpprb, SB3's) keep their trees on the host,
outside the compiled training loop; flashbax's prioritised buffer is a JAX one, but it brings a
buffer layout of its own that our checkpoints, demonstrations and fill-level trimming do not use.

The layout: a flat array of 2 x P float32, P the capacity rounded up to a power of two; node 1
is the root, node k's children are 2k and 2k + 1, and slot i is leaf P + i. Slots past the
capacity, and slots never written, have priority 0 and are never drawn.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def leaves_for(capacity: int) -> int:
    """P: the capacity rounded up to a power of two (at least 1)."""
    return 1 << max(0, int(capacity - 1).bit_length())


def init_tree(capacity: int) -> jax.Array:
    """An empty sum tree (every priority 0) for `capacity` slots."""
    return jnp.zeros((2 * leaves_for(capacity),), jnp.float32)


def total(tree: jax.Array) -> jax.Array:
    """The sum of every priority (the root)."""
    return tree[1]


def leaf_values(tree: jax.Array, slots: jax.Array) -> jax.Array:
    """The priorities of `slots`."""
    return tree[tree.shape[0] // 2 + slots]


def update(tree: jax.Array, slots: jax.Array, priorities: jax.Array) -> jax.Array:
    """`tree` with the priorities of `slots` (B,) set to `priorities` (B,) (a slot named twice
    takes its first value), every ancestor changed by the same difference: one scatter-add of
    B x (log2(P) + 1) entries, which XLA does in place (a pass per level, each a scatter into the
    tree, copied it on every pass and halved the training speed)."""
    p = tree.shape[0] // 2
    depth = p.bit_length() - 1
    order = jnp.argsort(slots, stable=True)
    s_sorted = slots[order]
    first = jnp.concatenate([jnp.ones((1,), bool), s_sorted[1:] != s_sorted[:-1]])
    new = priorities.astype(jnp.float32)[order]
    delta = jnp.where(first, new - tree[p + s_sorted], 0.0)
    nodes = (p + s_sorted)[None, :] >> jnp.arange(depth + 1)[:, None]  # (depth + 1, B): the leaf, ..., the root
    return tree.at[nodes.reshape(-1)].add(jnp.broadcast_to(delta, nodes.shape).reshape(-1))


def rebuilt(tree: jax.Array) -> jax.Array:
    """`tree` with every inner node recomputed from the leaves: `update` adds differences, and
    float32 sums of many differences drift from the sums of the leaves; the training loop
    rebuilds the tree once per chunk of steps (O(P), about a millisecond for 500k slots)."""
    p = tree.shape[0] // 2
    level = tree[p:]
    parts = [level]
    while level.shape[0] > 1:
        level = level[0::2] + level[1::2]
        parts.append(level)
    return jnp.concatenate([jnp.zeros((1,), jnp.float32), *reversed(parts)])


def sample(key, tree: jax.Array, batch_size: int, filled_slot) -> jax.Array:
    """`batch_size` slots drawn with probability proportional to their priorities, stratified
    (one draw in each of `batch_size` equal slices of the total, as Schaul et al. do). The tree
    must hold a positive total; `filled_slot` is a slot known to hold a positive priority."""
    p = tree.shape[0] // 2
    edges = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) / batch_size
    u = edges * total(tree)
    node = jnp.ones((batch_size,), jnp.int32)
    for _ in range(p.bit_length() - 1):
        left = tree[2 * node]
        go_right = u >= left
        u = jnp.where(go_right, u - left, u)
        node = 2 * node + go_right.astype(jnp.int32)
    # float32 rounding can end a descent on a zero leaf past the filled part (a draw at the very
    # top of the total): that draw takes `filled_slot` instead, never an empty slot
    return jnp.where(tree[node] > 0, node - p, filled_slot)


def importance_weights(tree: jax.Array, slots: jax.Array, size: jax.Array, beta) -> jax.Array:
    """The importance-sampling weights (N P(i))^-beta / max_j (N P(j))^-beta of the drawn slots,
    normalised by the batch's largest, which corrects the critic's loss for the skewed draw
    (beta = 1: fully)."""
    prob = leaf_values(tree, slots) / jnp.maximum(total(tree), 1e-30)
    w = (jnp.maximum(size, 1).astype(jnp.float32) * jnp.maximum(prob, 1e-30)) ** (-beta)
    return w / jnp.max(w)
