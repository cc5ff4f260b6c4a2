"""Adversarial baselines for the safety shield: policies that do not care about crashing.

    random_policy        a uniform random action in [-1, 1] at every decision
    zone_seeking_policy  full-rate turn toward the nearest no-fly zone's centre

Both have the rollout's signature `(policy_params, obs) -> action`. The random policy's
`policy_params` is a PRNG key; its draw at a decision is a hash of the key and the
observation's bits, so the same key and start give the same flight (no key threading through
the rollout), and every decision gets a fresh-looking draw.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from parafoil_rl.sim import env

_I = {name: i for i, name in enumerate(env.OBS_NAMES)}


def random_policy(key, obs):
    """Uniform in [-1, 1], a deterministic function of (key, obs)."""
    bits = jax.lax.bitcast_convert_type(jnp.asarray(obs, jnp.float32), jnp.uint32)
    mix = jnp.sum(bits * (jnp.arange(bits.shape[0], dtype=jnp.uint32) * jnp.uint32(2654435761) + jnp.uint32(1)))
    return jax.random.uniform(jax.random.fold_in(key, mix), minval=-1.0, maxval=1.0)


def zone_seeking_policy(params_unused, obs):
    """Steer at the nearest zone: the bearing of its centre, saturating at 45 degrees (full rate)."""
    del params_unused
    fwd, left = obs[_I["zone0_forward"]], obs[_I["zone0_left"]]
    return jnp.clip(jnp.arctan2(left, fwd) / (jnp.pi / 4), -1.0, 1.0)
