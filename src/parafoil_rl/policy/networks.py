"""Actor and critic MLPs as plain JAX pytrees.

Why no Flax or Equinox: the networks are two-hidden-layer MLPs, which take a dozen lines as
pure functions over a list of {"w", "b"} dicts. Plain pytrees vmap over critics, pass through
`lax.scan` and optax untouched, and save to `.npz` by name with no pickling and no framework
state. Flax would add about 200 MB of dependencies (orbax, tensorstore) for the same result.

Widths default to (64, 64): a TD3 update of 64-wide nets costs about 0.4 ms on one core, so
the paper's 3000-episode budget (about 400k updates) trains in minutes; see docs/design.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

Params = list  # [{"w": (in, out), "b": (out,)}, ...]


def init_mlp(key, sizes: tuple[int, ...], final_scale: float = 3e-3) -> Params:
    """Uniform fan-in init (as PyTorch's Linear), last layer scaled down (as in DDPG) so the
    first outputs are near zero: the actor starts near straight flight, the critic near 0."""
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, fan_in, fan_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        kw, kb = jax.random.split(k)
        bound = 1.0 / jnp.sqrt(fan_in)
        if i == len(sizes) - 2:
            bound = final_scale
        layers.append(
            {
                "w": jax.random.uniform(kw, (fan_in, fan_out), minval=-bound, maxval=bound),
                "b": jax.random.uniform(kb, (fan_out,), minval=-bound, maxval=bound),
            }
        )
    return layers


def mlp(params: Params, x):
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def init_actor(key, obs_size: int, hidden: tuple[int, ...]) -> Params:
    return init_mlp(key, (obs_size, *hidden, 1))


def actor_template(obs_size: int, hidden: tuple[int, ...]) -> Params:
    """Zeros in the structure, shapes and dtype of `init_actor`'s weights, made on the host
    (what a checkpoint is loaded into: no random draw, no compiled program)."""
    sizes = (obs_size, *hidden, 1)
    return [
        {"w": np.zeros((fan_in, fan_out), np.float32), "b": np.zeros((fan_out,), np.float32)}
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:])
    ]


def actor(params: Params, obs):
    """Deterministic policy mu(s) in [-1, 1]; returns shape obs.shape[:-1]."""
    return jnp.tanh(mlp(params, obs))[..., 0]


def init_critic(key, obs_size: int, hidden: tuple[int, ...]) -> Params:
    return init_mlp(key, (obs_size + 1, *hidden, 1))


def critic(params: Params, obs, action):
    """Q(s, a); `action` has shape obs.shape[:-1]."""
    return mlp(params, jnp.concatenate([obs, action[..., None]], axis=-1))[..., 0]
