"""Stable-Baselines3's VecEnv API over the fast vector env (gym_env.ParafoilVectorEnv).

    from parafoil_rl.sim.sb3_vec_env import SB3VecEnv
    model = TD3("MlpPolicy", SB3VecEnv(16, "env1"))

SB3's own `DummyVecEnv` steps N single envs one after another in Python; here one jitted call
steps all N flights, resets the finished ones and builds every observation.

Autoreset: `ParafoilVectorEnv` resets in Gymnasium's next-step mode (the step after an env
ended returns the new flight's first observation, with reward 0, its action ignored). SB3
expects the same-step mode of its `DummyVecEnv`: the step that ends a flight already returns
the new flight's first observation, with the final one in `infos[i]["terminal_observation"]`.
So the step here is compiled anew from the same functional env (gym_env.ParafoilFuncEnv): it
ends and restarts in one step, and draws each new start from the key that the vector env's next
step would use, so flights, rewards and starts are the vector env's, less its idle reset steps.

Stable-Baselines3 is an optional extra: it is imported on the first construction, never at
import. With it installed the instance is also a `stable_baselines3...VecEnv` (a subclass made
then); without it the same methods work on their own.
"""

from __future__ import annotations

import warnings
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import env
from parafoil_rl.sim.gym_env import ParafoilFuncEnv, ParafoilVectorEnv, make_vec_env
from parafoil_rl.sim.scenario import Scenario


def _sb3_base():
    """SB3's VecEnv class, or None where stable-baselines3 is not installed."""
    try:
        from stable_baselines3.common.vec_env.base_vec_env import VecEnv
    except ImportError:
        return None
    return VecEnv


@cache
def _with_base(cls: type, base: type) -> type:
    """`cls` with SB3's VecEnv as a further base, so SB3's isinstance checks accept it."""
    names = {"__module__": cls.__module__, "__qualname__": cls.__qualname__, "_plain": cls}
    return type(cls.__name__, (cls, base), names)


@lru_cache(maxsize=32)
def _compile_step(scenario: Scenario, disturbance, n: int, limit: int, plant: str = "4dof"):
    """The same-step-autoreset step of `n` flights, as one jitted function (cached: compiling
    it takes seconds, and SB3 users build training and evaluation envs alike).

    Returns (packed, state, steps, rng); `packed` is one (n, 2 * OBS_SIZE + 5) float32 array
    (observation, final observation, reward, terminated, truncated, outcome, landing error) so
    that a step costs one device-to-host copy.
    """
    fe = ParafoilFuncEnv(scenario, disturbance, plant)  # the 4-DOF model or the 6-DOF plant, as the vector env
    v_initial, v_obs, v_info = jax.vmap(fe.initial), jax.vmap(fe.observation), jax.vmap(fe.transition_info)

    @jax.jit
    def step(state, steps, action, rng):
        nxt, reward = jax.vmap(fe.transition_reward)(state, action)
        steps = steps + 1
        terminated = jax.vmap(fe.terminal)(nxt)
        truncated = (steps >= limit) & (limit > 0)
        done = terminated | truncated
        rng, _ = jax.random.split(rng)  # the key the vector env's step takes now
        peek = jax.random.split(rng)[1]  # the key its next step would reset with
        fresh = jax.lax.cond(jnp.any(done), lambda k: v_initial(jax.random.split(k, n)), lambda k: nxt, peek)
        new = jnp.where(done[:, None], fresh, nxt)
        both = v_obs(jnp.concatenate([new, nxt]))  # observation traced once, for the new and the final states
        info = v_info(state, action, nxt)
        columns = [reward, terminated, truncated, info["outcome"], info["landing_error"]]
        packed = jnp.concatenate([both[:n], both[n:], jnp.stack(columns, axis=1).astype(jnp.float32)], axis=1)
        return packed, new, jnp.where(done, 0, steps), rng

    return step


class SB3VecEnv:
    """`num_envs` parafoil flights as one SB3 VecEnv, stepped in one jitted call (module docstring).

    `SB3VecEnv(num_envs, scenario="env1", **kwargs)` builds `make_vec_env(num_envs, scenario,
    **kwargs)` (`disturbance`, `max_episode_steps`, `render_mode`); `SB3VecEnv.from_vector_env`
    wraps one already built. Spaces are the single env's (float32 Box (34,) and (1,)). Every
    `infos[i]` has `TimeLimit.truncated`; an env whose flight ended also has
    `terminal_observation`, `outcome` (a name of env.OUTCOMES) and, when landed, `landing_error`.
    `seed(s)` makes the next `reset()` that of `ParafoilVectorEnv.reset(seed=s)`: one key for the
    batch, not one seed per env.
    """

    def __new__(cls, *args, **kwargs):
        base = _sb3_base()
        if base is not None and not issubclass(cls, base):
            cls = _with_base(cls, base)
        return object.__new__(cls)

    def __init__(self, num_envs: int, scenario: str | Path | Scenario = "env1", **kwargs):
        self._attach(make_vec_env(num_envs, scenario, **kwargs))

    @classmethod
    def from_vector_env(cls, venv: ParafoilVectorEnv) -> SB3VecEnv:
        """The adapter over an existing `ParafoilVectorEnv` (not a wrapper of one: its step is replaced)."""
        if not isinstance(venv, ParafoilVectorEnv):
            raise TypeError(f"SB3VecEnv needs a ParafoilVectorEnv itself, got {type(venv).__name__}")
        self = cls.__new__(cls)
        self._attach(venv)
        return self

    def _attach(self, venv: ParafoilVectorEnv) -> None:
        """Set what SB3's VecEnv.__init__ sets, from the vector env (its __init__ asks get_attr)."""
        self.venv = venv
        self.num_envs = venv.num_envs
        self.observation_space = venv.single_observation_space
        self.action_space = venv.single_action_space
        self.render_mode = venv.render_mode
        self.metadata = {"render_modes": ["rgb_array"] if venv.render_mode == "rgb_array" else []}
        self.reset_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        plant = getattr(venv, "plant", "4dof")
        self._step = _compile_step(venv.scenario, venv.disturbance, venv.num_envs, int(venv.time_limit), plant)
        self._pending = None

    def __reduce__(self):  # the SB3 subclass is made at run time: pickle as the plain class
        return (type(self).__dict__.get("_plain", type(self)).from_vector_env, (self.venv,))

    # -- reset and step --------------------------------------------------------------------------

    def reset(self) -> np.ndarray:
        """Start every flight: from the seed of `seed()` if given, and the starts of `set_options`."""
        seed, starts = self._seeds[0], [o.get("start") for o in self._options]
        self._reset_seeds()  # used once, as SB3's envs use them, even by a reset that fails
        self._reset_options()
        if any(s is not None for s in starts) and any(s is None for s in starts):
            raise ValueError("set_options: give every env a 'start' (x, y, heading_rad), or none")
        options = {"start": np.asarray(starts, np.float64)} if starts[0] is not None else None
        obs, _ = self.venv.reset(seed=seed, options=options)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._pending = None
        return np.array(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Dispatch the step (JAX runs it asynchronously); step_wait collects it."""
        v = self.venv
        if getattr(v, "state", None) is None:
            raise RuntimeError("call reset() before step()")
        a = np.reshape(v.check_actions(actions), (self.num_envs,))
        self._pending, v.state, v.steps, v.rng = self._step(v.state, v.steps, a, v.rng)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """(obs, rewards, dones, infos) as SB3's DummyVecEnv returns them (same-step autoreset)."""
        if self._pending is None:
            raise RuntimeError("step_wait() without a step_async() before it")
        out, self._pending = np.asarray(self._pending), None
        k = env.OBS_SIZE
        reward, terminated, truncated = out[:, 2 * k], out[:, 2 * k + 1] > 0.5, out[:, 2 * k + 2] > 0.5
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            code = int(round(float(out[i, 2 * k + 3])))
            info = infos[i]
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            info["terminal_observation"] = out[i, k : 2 * k].copy()
            info["outcome"] = env.OUTCOMES[code]
            if code == env.LANDED:
                info["landing_error"] = float(out[i, 2 * k + 4])
        return out[:, :k].copy(), reward.copy(), dones, infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        self.step_async(actions)
        return self.step_wait()

    # -- seeds, options, attributes: the rest of SB3's VecEnv API -------------------------------

    def seed(self, seed: int | None = None) -> list[int | None]:
        """As SB3's VecEnv.seed (seed + i per env, used at the next reset); the batch's key is `seed`."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options of the next reset: {"start": (x, y, heading_rad)} per env (a dict: the same for all)."""
        options = options or {}
        self._options = [dict(options) for _ in range(self.num_envs)] if isinstance(options, dict) else list(options)

    def _reset_seeds(self) -> None:
        self._seeds: list[int | None] = [None] * self.num_envs

    def _reset_options(self) -> None:
        self._options: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [int(indices)] if isinstance(indices, (int, np.integer)) else [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The vector env's attribute, once per index (every env shares the one vector env)."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set on the shared vector env, so only for all envs at once."""
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"set_attr({attr_name!r}): the envs share one vector env; set it for all of them")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Call the shared vector env's method once; its result is repeated per index."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        """No env is wrapped: the flights are the vector env's, stepped here."""
        return [False for _ in self._indices(indices)]

    def has_attr(self, attr_name: str) -> bool:
        return hasattr(self.venv, attr_name)

    def get_images(self) -> list[np.ndarray | None]:
        return [self.venv.render()]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """One top view with every flight's position (render_mode="rgb_array"), not N tiled views."""
        if self.render_mode != "rgb_array" or mode not in (None, "rgb_array"):
            warnings.warn(f"render(mode={mode!r}) needs render_mode='rgb_array', which this env has not", stacklevel=2)
            return None
        return self.venv.render()

    def close(self) -> None:
        self.venv.close()

    @property
    def unwrapped(self) -> SB3VecEnv:
        return self
