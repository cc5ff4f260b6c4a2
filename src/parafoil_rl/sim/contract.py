"""What the learner and the rollout need from an environment: the functional-env contract.

An environment is anything with these members; `parafoil_rl.sim.env` (a module) is one, and
the Pendulum port used as a sanity check (`tests/pendulum_env.py`) is another. It follows
gymnax's functional API, with two differences that the training loop relies on:

    member                               gymnax                      here
    reset(key, params) -> (obs, state)   same                        same
    step(key, state, action, params)     auto-resets when done       never resets: a done state
      -> (obs, state, reward, done, info)                            stays as it is, reward 0
    preview_reward(state, action, params)  -                         the reward `action` would
                                                                     earn (ITD3's step 6), pure
    observation_space(params)            gymnax Box                  gymnasium.spaces.Box
    action_space(params)                 gymnax Box                  gymnasium.spaces.Box
    default_params                       same (a property there)     a module-level value

The done / truncated convention, beside Gymnasium's `terminated` / `truncated`:

- `done` is a true terminal (Gymnasium's `terminated`): the learner does not bootstrap past it.
- `info["truncated"]` (a bool array) ends an episode without being terminal (Gymnasium's
  `truncated`, for a time limit). The parafoil env has no time limit (every flight lands or
  crashes), so it is always False there; the Pendulum port uses it for its 200-step limit.
- `info["outcome"]` (int32, the env's outcome code; 0 while running) and
  `info["landing_error"]` (float32, NaN when not applicable) are what the training log records.

An env may also have `reset_at(key, params, progress)`: a reset that depends on how far
training has gone (`progress`, the finished share of the run's episodes, in [0, 1]; a
curriculum). The training loop calls it instead of `reset` where it exists.

Sizes come from the spaces: the learner sizes its networks and buffer with
`observation_space(params).shape[0]`, never from a module constant.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import gymnasium.spaces

INFO_KEYS = ("truncated", "outcome", "landing_error")


@runtime_checkable
class FunctionalEnv(Protocol):
    """The members a functional environment provides (see the module docstring)."""

    default_params: Any

    def reset(self, key, params) -> tuple[Any, Any]: ...

    def step(self, key, state, action, params) -> tuple[Any, Any, Any, Any, dict]: ...

    def preview_reward(self, state, action, params) -> Any: ...

    def observation_space(self, params) -> gymnasium.spaces.Box: ...

    def action_space(self, params) -> gymnasium.spaces.Box: ...


def obs_size(env: FunctionalEnv, params) -> int:
    """The length of the flat observation vector, read from the env's observation space."""
    return int(env.observation_space(params).shape[0])


def check_env(env: Any) -> FunctionalEnv:
    """Return `env` if it provides every member of the contract; otherwise raise `TypeError`
    naming what is missing."""
    missing = [
        m
        for m in ("reset", "step", "preview_reward", "observation_space", "action_space", "default_params")
        if not hasattr(env, m)
    ]
    if missing:
        name = getattr(env, "__name__", type(env).__name__)
        raise TypeError(f"{name} is not a functional env: missing {', '.join(missing)} (see parafoil_rl.sim.contract)")
    return env
