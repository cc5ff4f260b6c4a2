"""Gymnasium face of the functional environment (env.py): same dynamics, same reward.

Registered on `import parafoil_rl`:

    gymnasium.make("parafoil_rl/Env1-v0")
    gymnasium.make("parafoil_rl/Env2-v0")
    gymnasium.make("parafoil_rl/Parafoil-v0", scenario="my_scenario.toml")

    gymnasium.make_vec("parafoil_rl/Env1-v0", num_envs=1024, vectorization_mode="vector_entry_point")

Built on Gymnasium's functional-JAX classes: `ParafoilFuncEnv` is the env as a Gymnasium
`FuncEnv` (initial / transition / observation / reward / terminal over one packed float32 state
vector), `ParafoilEnv` is a `FunctionalJaxEnv` and `ParafoilVectorEnv` a `FunctionalJaxVectorEnv`.
Nothing here integrates the model or computes a reward: `step`, `observation`,
`preview_reward` and `sample_start` of env.py do, under `jax.jit`. Each face overrides the
stock step (docs/design.md, "Gymnasium face"): the single env so that a step costs one jitted
dispatch and one device-to-host copy (a packed float32 vector of state, observation and
reward) and returns numpy values; the vector env so that a step of all its envs, autoreset
included, is one jitted call. The compiled functions are cached per scenario. The ids have
`max_episode_steps` (a flight's length, never reached before it lands), the envs pickle (as
their scenario and state), and `render()` draws on a private matplotlib Figure with its own
Agg canvas, so the process's matplotlib backend is never changed.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.envs.functional_jax_env import FunctionalJaxEnv, FunctionalJaxVectorEnv
from gymnasium.experimental.functional import FuncEnv
from gymnasium.vector import AutoresetMode

from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env, estimator, plant6dof, plant_env
from parafoil_rl.sim.scenario import Scenario, load_scenario

# x, y, z, heading, prev_action, turn_rate, time, done, outcome, landing_error
_STATE_FIELDS = tuple(f for f in env.EnvState._fields if f not in ("disturbance", "estimate"))
_N_STATE = len(_STATE_FIELDS)
# under a disturbance the packed state goes on with the flight's draw and the estimate:
# key (as four 16-bit halves, exact in float32), step, level, wind_bias (2), gust (2),
# airspeed_scale, sink_scale, yaw_rate_bias, estimated wind (2), estimated sink rate, estimated yaw-rate bias
_N_DISTURBED = 4 + 11 + 2
_DONE, _OUTCOME, _ERROR = (_STATE_FIELDS.index(f) for f in ("done", "outcome", "landing_error"))
PLANTS = plant_env.PLANTS


def _pack(state: env.EnvState) -> jax.Array:
    base = jnp.stack([jnp.asarray(getattr(state, f), jnp.float32) for f in _STATE_FIELDS])
    if state.disturbance is None:
        return base
    d, e = state.disturbance, state.estimate
    key = jnp.asarray(d.key, jnp.uint32)
    halves = jnp.concatenate([key >> 16, key & 0xFFFF]).astype(jnp.float32)
    scalars = jnp.stack([d.step, d.level]).astype(jnp.float32)
    rest = [
        d.wind_bias,
        d.gust,
        jnp.stack([d.airspeed_scale, d.sink_scale, d.yaw_rate_bias]),
        e.wind,
        e.sink_rate[None],
        e.yaw_rate_bias[None],
    ]
    return jnp.concatenate([base, halves, scalars] + [jnp.asarray(v, jnp.float32) for v in rest])


_N_PLANT = 13  # on the 6-DOF plant the packed state goes on with the plant's 12 states and the tracker's integral
_PLANT_SIZES = (_N_STATE + _N_PLANT, _N_STATE + _N_DISTURBED + _N_PLANT)


def _pack_plant(state: plant_env.PlantEnvState) -> jax.Array:
    tail = jnp.stack([jnp.asarray(v, jnp.float32) for v in (*state.plant, state.integral)])
    return jnp.concatenate([_pack(state.flight), tail])


def _unpack_plant(vec: jax.Array) -> plant_env.PlantEnvState:
    x = vec[-_N_PLANT:]
    return plant_env.PlantEnvState(flight=_unpack(vec), plant=plant6dof.PlantState(*x[:12]), integral=x[12])


def _unpack(vec: jax.Array) -> env.EnvState:
    """The 4-DOF state (on the plant: its 4-DOF face) of a packed state."""
    if vec.shape[-1] in _PLANT_SIZES:  # static: a plant env's packed state; the face comes first
        vec = vec[:-_N_PLANT]
    fields = dict(zip(_STATE_FIELDS, vec[:_N_STATE]))
    fields["done"] = fields["done"] > 0.5
    fields["outcome"] = fields["outcome"].astype(jnp.int32)
    if vec.shape[-1] > _N_STATE:  # static: a disturbed env's packed state
        x = vec[_N_STATE:]
        h = x[:4].astype(jnp.uint32)
        fields["disturbance"] = disturbance_model.FlightDisturbance(
            key=(h[:2] << 16) | h[2:],
            step=x[4].astype(jnp.int32),
            level=x[5],
            wind_bias=x[6:8],
            gust=x[8:10],
            airspeed_scale=x[10],
            sink_scale=x[11],
            yaw_rate_bias=x[12],
        )
        fields["estimate"] = estimator.Estimate(wind=x[13:15], sink_rate=x[15], yaw_rate_bias=x[16])
    return env.EnvState(**fields)


class ParafoilFuncEnv(FuncEnv):
    """The parafoil env as Gymnasium's functional env (`gymnasium.experimental.functional.FuncEnv`).

    The state is one packed float32 vector (the fields of `env.EnvState`, in order), so that
    Gymnasium's vector machinery can index and batch it. Every method only unpacks and calls
    env.py; the scenario's `EnvParams` are closed over as constants. `params` arguments are
    accepted for the FuncEnv signature and ignored. Pickles as its scenario and disturbance.
    `disturbance` (a shipped name, a path or a `Disturbance`; docs/robustness.md): each flight
    draws its own unknown wind and vehicle error, and the observation holds the estimator's wind.
    """

    def __init__(self, scenario: str | Path | Scenario = "env1", disturbance=None, plant: str = "4dof"):
        plant_env.check_plant(plant)
        self.scenario = _resolve(scenario)
        self.disturbance = disturbance_model.load_disturbance(disturbance)
        self.plant = plant
        self.env_params = env.make_params(self.scenario, self.disturbance)  # the 4-DOF model (the planner's)
        # the model flown: the 4-DOF params, or the plant's (docs/plant.md, "Scenarios on the plant")
        self.params = self.env_params if plant == "4dof" else plant_env.make_params(self.env_params)
        if plant == "6dof":  # the observation believes the plant's trimmed sink rate, as evaluate --plant 6dof
            self.env_params = self.params.env
        self.state_size = _N_STATE + (0 if self.env_params.disturbance is None else _N_DISTURBED)
        self.state_size += _N_PLANT if plant == "6dof" else 0
        self.observation_space = env.observation_space(self.env_params)
        self.action_space = env.action_space(self.env_params)
        self.max_episode_steps = env.max_steps(self.env_params) if plant == "4dof" else plant_env.max_steps(self.params)
        super().__init__()

    def get_default_params(self, **kwargs):
        return None

    def __getstate__(self):
        return {"scenario": self.scenario, "disturbance": self.disturbance, "plant": self.plant}

    def __setstate__(self, state):
        self.__init__(state["scenario"], state.get("disturbance"), state.get("plant", "4dof"))

    # -- the functional API (rng unused except by `initial`: the model is deterministic) --------

    def initial(self, rng, params=None):
        x, y, heading = env.sample_start(rng, self.env_params)
        return self.start(x, y, heading, jax.random.fold_in(rng, 11))

    def start(self, x, y, heading, key=None):
        """The packed state at the start of a flight from (x, y) with `heading` (rad); under a
        disturbance, `key` draws the flight's disturbance (PRNGKey(0) when not given). On the
        plant: a trimmed straight glide."""
        if key is None and self.env_params.disturbance is not None:
            key = jax.random.PRNGKey(0)
        if self.plant == "6dof":
            return _pack_plant(plant_env.state_at(x, y, heading, self.params, key))
        return _pack(env.state_at(x, y, heading, self.params, key))

    def _step(self, state, action):
        """(next packed state, its 4-DOF face, reward): env.step, or plant_env.step on the plant."""
        if self.plant == "6dof":
            _, nxt, reward, _, _ = plant_env.step(None, _unpack_plant(state), action, self.params)
            return _pack_plant(nxt), nxt.flight, reward
        _, nxt, reward, _, _ = env.step(None, _unpack(state), action, self.params)
        return _pack(nxt), nxt, reward

    def transition(self, state, action, rng=None, params=None):
        return self._step(state, action)[0]

    def observation(self, state, rng=None, params=None):
        return env.observation(_unpack(state), self.env_params)

    def reward(self, state, action, next_state=None, rng=None, params=None):
        return self._step(state, action)[2]

    def transition_reward(self, state, action):
        """(next state, reward) from one step: a caller of both `transition` and `reward`
        would trace and compile the step twice."""
        packed, _, reward = self._step(state, action)
        return packed, reward

    def terminal(self, state, rng=None, params=None):
        return state[_DONE] > 0.5

    def state_info(self, state, params=None):
        return {}

    def transition_info(self, state, action, next_state, params=None):
        return {"outcome": next_state[_OUTCOME].astype(jnp.int32), "landing_error": next_state[_ERROR]}

    # -- rendering: matplotlib's object API (a Figure on its own Agg canvas), no global backend ---

    def render_init(self, params=None, **kwargs):
        return _Canvas(self.scenario)

    def render_image(self, state, render_state, params=None):
        xy = np.asarray(state, np.float64).reshape(-1, self.state_size)[:, :2]
        return render_state, render_state.draw(paths=[], points=xy)

    def render_close(self, render_state, params=None):
        render_state.close()


class _Canvas:
    """A top view of one scenario drawn on a private Figure + Agg canvas (no pyplot, no backend switch)."""

    def __init__(self, scenario: Scenario):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.scenario = scenario
        self.fig = Figure(figsize=(4, 4), dpi=80)
        self.canvas = FigureCanvasAgg(self.fig)

    def draw(self, paths, points=None) -> np.ndarray:
        from parafoil_rl.sim.render import draw_scenario

        self.fig.clear()
        ax = self.fig.add_subplot(111)
        draw_scenario(ax, self.scenario)
        for p in paths:
            p = np.asarray(p)
            ax.plot(p[:, 0], p[:, 1], "b-", lw=1)
            ax.plot(p[-1, 0], p[-1, 1], "bo", ms=3)
        if points is not None and len(points):
            ax.plot(points[:, 0], points[:, 1], "b.", ms=3)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.fig.clear()


class _Compiled:
    """The jitted functions of one scenario, built on the FuncEnv's methods."""

    def __init__(self, scenario: Scenario, disturbance: disturbance_model.Disturbance, plant: str = "4dof"):
        fe = ParafoilFuncEnv(scenario, disturbance, plant)
        self.func_env, self.params = fe, fe.params

        @jax.jit
        def step(packed, action):
            nxt, face, reward = fe._step(packed, action)
            return jnp.concatenate(
                [nxt, env.observation(face, fe.env_params), jnp.reshape(reward, (1,)).astype(jnp.float32)]
            )

        @jax.jit
        def start(x, y, heading, key):
            packed = fe.start(x, y, heading, key)
            return jnp.concatenate([packed, fe.observation(packed)])

        @jax.jit
        def sample(key):
            return jnp.stack(env.sample_start(key, fe.env_params))

        @jax.jit
        def preview(packed, action):  # the planner's prediction: the 4-DOF model's, on the plant too
            return env.preview_reward(_unpack(packed), action, fe.env_params)

        self.step, self.start, self.sample, self.preview = step, start, sample, preview


@lru_cache(maxsize=32)
def _compiled(scenario: Scenario, disturbance: disturbance_model.Disturbance, plant: str = "4dof") -> _Compiled:
    return _Compiled(scenario, disturbance, plant)


def _resolve(scenario: str | Path | Scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(scenario)


class ParafoilEnv(FunctionalJaxEnv):
    """The parafoil planning problem of Yu, Sun & Sun (2022) as a Gymnasium env.

    Parameters
    ----------
    scenario : "env1", "env2", a path to a scenario TOML file, or a `Scenario`.
    render_mode : None or "rgb_array" (a top view of the area, zones, target and path).

    Spaces
    ------
    observation : Box(-inf, inf, (env.OBS_SIZE,), float32); components in env.OBS_NAMES,
        scalings in docs/design.md.
    action : Box(-1, 1, (1,), float32), the normalised asymmetric brake; the turn rate is
        action * v_xy / R_min.

    Actions
    -------
    Out-of-range actions are **clipped** to [-1, 1] (the clipped value is what is flown and
    what the reward's r_u sees). NaN or infinite actions raise `ValueError`.

    Episodes
    --------
    `reset(seed=..., options={"start": (x, y, heading_rad)})` starts at (x, y) with that
    heading at the scenario's altitude; without a start it draws one from the start distribution
    of docs/model.md
    (uniform outside the zones, uniform heading) from the env's seeded generator, so the same
    seed gives the same episode. A start inside a no-fly zone or outside the area raises
    `ValueError`.

    `terminated` is True on landing and on a crash (no-fly zone entered or area left anywhere
    along the step's path); both are true terminals. `truncated` is always False: the flight
    ends by itself after ceil(z0 / v_z / dt) steps.

    Every `info` has `position` (x, y, z in m, numpy float64 array) and `heading` (rad). The
    final step's `info` also has `outcome` ("landed", "no_fly_zone" or "out_of_area") and, when
    landed, `landing_error` (m). Stepping after the end raises `RuntimeError`.

    `preview_reward(action)` returns the reward `action` would earn from the current state
    without changing it (the improved TD3's reward prediction).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "jax": False}

    def __init__(
        self,
        scenario: str | Path | Scenario = "env1",
        render_mode: str | None = None,
        disturbance=None,
        plant: str = "4dof",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.scenario = _resolve(scenario)
        self.disturbance = disturbance_model.load_disturbance(disturbance)
        self.plant = plant
        self._fn = _compiled(self.scenario, self.disturbance, plant)
        self.params = self._fn.params
        super().__init__(self._fn.func_env, metadata=dict(type(self).metadata), render_mode=render_mode)
        # observation_space / action_space come from the FuncEnv; FunctionalJaxEnv's `rng` is unused
        # (starts are drawn from the seeded `np_random`, as before the port)
        self.max_episode_steps = self.func_env.max_episode_steps
        self._packed: jax.Array | None = None
        self._state_np: np.ndarray | None = None
        self._path: list[tuple[float, float]] = []

    def __getstate__(self):
        state = self.__dict__.copy()
        for k in ("_fn", "func_env", "_packed", "render_state", "params", "rng"):
            state.pop(k, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._fn = _compiled(self.scenario, self.disturbance, state.get("plant", "4dof"))
        self.func_env, self.params = self._fn.func_env, self._fn.params
        self.rng = jax.random.PRNGKey(0)
        self._packed = None if self._state_np is None else jnp.asarray(self._state_np)
        self.render_state = self.func_env.render_init() if self.render_mode == "rgb_array" else None

    # -- helpers -------------------------------------------------------------------------------

    @staticmethod
    def _action(action: Any) -> np.float32:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be a number, got {type(action).__name__} {action!r:.40}") from None
        if a.size != 1:
            raise ValueError(f"action must be a single number (shape (1,) or ()), got shape {a.shape}")
        value = float(a.reshape(()))
        if not math.isfinite(value):
            raise ValueError(
                f"action must be finite, got {value} (NaN/inf actions are rejected; out-of-range finite actions are clipped to [-1, 1])"
            )
        return np.float32(min(1.0, max(-1.0, value)))

    def _info(self, s: np.ndarray) -> dict:
        info = {
            "position": np.array([s[0], s[1], s[2]], dtype=np.float64),
            "heading": float(s[3]),
        }
        if s[7] > 0.5:
            code = int(round(float(s[8])))
            info["outcome"] = env.OUTCOMES[code]
            if code == env.LANDED:
                info["landing_error"] = float(s[9])
        return info

    def _check_start(self, start) -> tuple[float, float, float]:
        try:
            x, y, heading = (float(v) for v in start)
        except (TypeError, ValueError):
            raise ValueError(f"options['start'] must be (x, y, heading_rad), got {start!r}") from None
        if not all(math.isfinite(v) for v in (x, y, heading)):
            raise ValueError(f"options['start'] must be finite numbers, got {(x, y, heading)}")
        problem = self.scenario.start_problem(x, y)
        if problem:
            raise ValueError(problem)
        return x, y, heading

    # -- Gymnasium API -------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        gym.Env.reset(self, seed=seed)  # seeds np_random; FunctionalJaxEnv.reset is replaced
        options = options or {}
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; the only option is 'start': (x, y, heading_rad)"
            )
        if options.get("start") is not None:
            x, y, heading = self._check_start(options["start"])
        else:
            key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
            x, y, heading = (float(v) for v in np.asarray(self._fn.sample(key)))
        dkey = jax.random.PRNGKey(0)
        if self.func_env.env_params.disturbance is not None:  # the flight's disturbance draw, from the seeded np_random
            dkey = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        out = np.asarray(self._fn.start(np.float32(x), np.float32(y), np.float32(heading), dkey))
        n = self.func_env.state_size
        self._packed = jnp.asarray(out[:n])
        self._state_np = out[:n]
        self._path = [(float(out[0]), float(out[1]))]
        return out[n : n + env.OBS_SIZE].copy(), self._info(self._state_np)

    def step(self, action):
        if self._packed is None:
            raise RuntimeError("call reset() before step()")
        if self._state_np[7] > 0.5:
            raise RuntimeError("the episode has ended (terminated=True); call reset()")
        a = self._action(action)
        out = np.asarray(self._fn.step(self._packed, a))
        n = self.func_env.state_size
        self._state_np = out[:n]
        self._packed = jnp.asarray(self._state_np)
        self._path.append((float(out[0]), float(out[1])))
        terminated = bool(out[7] > 0.5)
        obs, reward = out[n : n + env.OBS_SIZE].copy(), float(out[n + env.OBS_SIZE])
        return obs, reward, terminated, False, self._info(self._state_np)

    def preview_reward(self, action) -> float:
        """Reward `action` would earn from the current state; the state is not changed."""
        if self._packed is None:
            raise RuntimeError("call reset() before preview_reward()")
        return float(self._fn.preview(self._packed, self._action(action)))

    @property
    def state(self) -> env.EnvState:
        """The current functional state (env.EnvState of jax scalars; on the plant its 4-DOF face)."""
        if self._packed is None:
            raise RuntimeError("call reset() first")
        return _unpack(jnp.asarray(self._state_np))

    def render(self):
        """A top view (RGB uint8 array) of the area, zones, target and the path so far; drawn on a
        private matplotlib Figure with its own Agg canvas, so the process's backend is untouched."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_state.draw(paths=[self._path] if self._path else [])


class ParafoilVectorEnv(FunctionalJaxVectorEnv):
    """`num_envs` parafoil envs stepped together in one jitted call (Gymnasium's FunctionalJaxVectorEnv).

    `gym.make_vec("parafoil_rl/Env1-v0", num_envs=1024, vectorization_mode="vector_entry_point")`
    builds it. Observations, rewards and flags are JAX arrays (`metadata["jax"]` is True; wrap in
    `gymnasium.wrappers.vector.JaxToNumpy` for numpy). Autoreset is Gymnasium's next-step mode:
    the step after an env's episode ends resets it (reward 0, its action ignored) and returns the
    first observation of the new flight.

    `reset(seed=..., options={"start": starts})` with `starts` of shape (num_envs, 3): x, y, heading
    (rad) per env, checked as the single env checks one start; otherwise starts are drawn from
    the seeded key. Later autoresets always draw.

    The stock `FunctionalJaxVectorEnv.step` is replaced: it makes six dispatches and a host
    sync per step, and on an autoreset builds the next state from the previous one, so every
    other env loses that step. Here the transition, reward, autoreset and observation are one
    compiled function of (state, action); `info` has `outcome` (int32, 0 while flying) and
    `landing_error` (m, NaN unless landed) of the state the step reached.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "jax": True, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        scenario: str | Path | Scenario = "env1",
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        disturbance=None,
        plant: str = "4dof",
    ):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.scenario = _resolve(scenario)
        self.disturbance = disturbance_model.load_disturbance(disturbance)
        self.plant = plant
        fe = ParafoilFuncEnv(self.scenario, self.disturbance, plant)
        limit = fe.max_episode_steps if max_episode_steps is None else int(max_episode_steps)
        # FunctionalJaxVectorEnv vmaps the FuncEnv's methods in place: give it its own instance
        super().__init__(
            fe, int(num_envs), max_episode_steps=limit, metadata=dict(type(self).metadata), render_mode=render_mode
        )
        self._scalar = ParafoilFuncEnv(self.scenario, self.disturbance, plant)
        self._build()

    def _build(self) -> None:
        fe, n, limit = self._scalar, self.num_envs, self.time_limit
        v_initial, v_obs = jax.vmap(fe.initial), jax.vmap(fe.observation)

        @jax.jit
        def step(state, steps, prev_done, action, rng):
            nxt, reward = jax.vmap(fe.transition_reward)(state, jnp.reshape(jnp.asarray(action, jnp.float32), (n,)))
            steps = steps + 1
            rng, sub = jax.random.split(rng)
            fresh = jax.lax.cond(jnp.any(prev_done), lambda k: v_initial(jax.random.split(k, n)), lambda k: state, sub)
            nxt = jnp.where(prev_done[:, None], fresh, nxt)
            steps = jnp.where(prev_done, 0, steps)
            terminated = (nxt[:, _DONE] > 0.5) & ~prev_done
            truncated = (steps >= limit) & (limit > 0) & ~prev_done
            reward = jnp.where(prev_done, 0.0, reward).astype(jnp.float32)
            info = {"outcome": nxt[:, _OUTCOME].astype(jnp.int32), "landing_error": nxt[:, _ERROR]}
            return v_obs(nxt), reward, terminated, truncated, info, nxt, steps, terminated | truncated, rng

        @jax.jit
        def reset_random(rng):
            rng, sub = jax.random.split(rng)
            state = v_initial(jax.random.split(sub, n))
            return v_obs(state), state, rng

        @jax.jit
        def reset_at(starts, rng):
            if fe.env_params.disturbance is None:  # nothing to draw: the random stream stays as it is
                keys = jnp.zeros((n, 2), jnp.uint32)
            else:  # the flights' disturbance draws
                rng, sub = jax.random.split(rng)
                keys = jax.random.split(sub, n)
            state = jax.vmap(fe.start)(starts[:, 0], starts[:, 1], starts[:, 2], keys)
            return v_obs(state), state, rng

        self._step, self._reset_random, self._reset_at = step, reset_random, reset_at

    def __getstate__(self):
        state = self.__dict__.copy()
        for k in ("_step", "_reset_random", "_reset_at", "func_env", "_scalar", "render_state"):
            state.pop(k, None)
        return {k: (np.asarray(v) if isinstance(v, jax.Array) else v) for k, v in state.items()}

    def __setstate__(self, state):
        self.__dict__.update({k: (jnp.asarray(v) if isinstance(v, np.ndarray) else v) for k, v in state.items()})
        plant = state.get("plant", "4dof")
        self.func_env = ParafoilFuncEnv(self.scenario, self.disturbance, plant)
        self.func_env.transform(jax.vmap)
        self._scalar = ParafoilFuncEnv(self.scenario, self.disturbance, plant)
        self.render_state = self.func_env.render_init() if self.render_mode == "rgb_array" else None
        self._build()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        gym.vector.VectorEnv.reset(self, seed=seed)
        options = options or {}
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; the only option is 'start': (num_envs, 3) x, y, heading_rad"
            )
        if seed is not None:
            self.rng = jax.random.PRNGKey(seed)
        if options.get("start") is not None:
            starts = np.asarray(options["start"], np.float64)
            if starts.shape != (self.num_envs, 3):
                raise ValueError(
                    f"options['start'] must have shape (num_envs, 3) = ({self.num_envs}, 3), got {starts.shape}"
                )
            if not np.all(np.isfinite(starts)):
                raise ValueError("options['start'] must be finite numbers")
            for i, (x, y, _) in enumerate(starts):
                problem = self.scenario.start_problem(float(x), float(y))
                if problem:
                    raise ValueError(f"env {i}: {problem}")
            obs, self.state, self.rng = self._reset_at(jnp.asarray(starts, jnp.float32), self.rng)
        else:
            obs, self.state, self.rng = self._reset_random(self.rng)
        self.steps = jnp.zeros(self.num_envs, jnp.int32)
        self.prev_done = jnp.zeros(self.num_envs, jnp.bool_)
        return obs, {}

    @property
    def params(self) -> env.EnvParams:
        """The scenario's (and disturbance's) `EnvParams`, as every env of the batch flies them
        (a `plant_env.PlantEnvParams` on the 6-DOF plant)."""
        return self._scalar.params

    @property
    def env_states(self) -> env.EnvState:
        """The current functional states, batched (an env.EnvState whose fields are (num_envs,);
        on the plant their 4-DOF faces)."""
        if getattr(self, "state", None) is None:
            raise RuntimeError("call reset() first")
        return jax.vmap(_unpack)(self.state)

    def step(self, action):
        if getattr(self, "state", None) is None:
            raise RuntimeError("call reset() before step()")
        action = self.check_actions(action)
        obs, reward, terminated, truncated, info, self.state, self.steps, self.prev_done, self.rng = self._step(
            self.state, self.steps, self.prev_done, action, self.rng
        )
        return obs, reward, terminated, truncated, info

    def check_actions(self, action):
        """`action` once it is num_envs finite numbers ((num_envs, 1) or (num_envs,)): the same
        ValueError as the single env's, never a JAX TypeError or a NaN flown."""
        n = self.num_envs
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be numbers, got {type(action).__name__}") from None
        if a.shape not in ((n, 1), (n,)):
            raise ValueError(f"actions must have shape ({n}, 1) or ({n},), got {a.shape}")
        if not np.isfinite(a).all():
            bad = int(np.argmin(np.isfinite(a).reshape(n)))
            raise ValueError(
                f"actions must be finite, got {a.reshape(n)[bad]} for env {bad} "
                "(NaN/inf actions are rejected; out-of-range finite actions are clipped to [-1, 1])"
            )
        return action if isinstance(action, jax.Array) and action.dtype == jnp.float32 else a.astype(np.float32)

    def render(self):
        """A top view with every env's current position (RGB uint8 array), on a private Agg canvas."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_state.draw(paths=[], points=np.asarray(self.state)[:, :2])


def make_vec_env(num_envs: int, scenario: str | Path | Scenario = "env1", **kwargs) -> ParafoilVectorEnv:
    """The vector entry point of the registered ids."""
    return ParafoilVectorEnv(num_envs, scenario, **kwargs)


def _register() -> None:
    ids = {
        "parafoil_rl/Env1-v0": {"scenario": "env1"},
        "parafoil_rl/Env2-v0": {"scenario": "env2"},
        "parafoil_rl/Parafoil-v0": {},
    }
    for env_id, kwargs in ids.items():
        if env_id in gym.registry:
            continue
        # a flight always ends by itself after ceil(z0 / (v_z dt)) steps: that is the time limit
        # (Parafoil-v0 takes its scenario at make time; its env has `max_episode_steps` instead)
        steps = _flight_steps(kwargs["scenario"]) if "scenario" in kwargs else None
        gym.register(
            id=env_id,
            entry_point="parafoil_rl.sim.gym_env:ParafoilEnv",
            vector_entry_point="parafoil_rl.sim.gym_env:make_vec_env",
            kwargs=kwargs,
            max_episode_steps=steps,
        )


def _flight_steps(scenario: str) -> int:
    """Steps of a full flight (env.max_steps), from the scenario file alone (no jax at import)."""
    s = load_scenario(scenario)
    return int(math.ceil(s.altitude / s.vehicle.sink_rate / s.vehicle.dt - 1e-6))


_register()
