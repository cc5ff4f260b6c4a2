"""Gymnasium face of the functional environment (env.py): same dynamics, same reward.

Registered on `import parafoil_rl`:

    gymnasium.make("parafoil_rl/Env1-v0")
    gymnasium.make("parafoil_rl/Env2-v0")
    gymnasium.make("parafoil_rl/Parafoil-v0", scenario="my_scenario.toml")

Nothing here integrates the model or computes a reward: `step`, `observation`,
`preview_reward` and `sample_start` of env.py do, under `jax.jit`. To keep one Gymnasium step
cheap, the functional state is packed into one float32 vector and the step returns one packed
float32 vector (observation, reward and info fields), so a step costs one jitted dispatch and
one device-to-host copy. The compiled functions are cached per scenario.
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

from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, load_scenario

_STATE_FIELDS = env.EnvState._fields  # x, y, z, heading, prev_action, turn_rate, time, done, outcome, landing_error
_N_STATE = len(_STATE_FIELDS)
_OUT_STATE = slice(0, _N_STATE)
_OUT_OBS = slice(_N_STATE, _N_STATE + env.OBS_SIZE)
_OUT_REWARD = _N_STATE + env.OBS_SIZE


def _pack(state: env.EnvState) -> jax.Array:
    return jnp.stack([jnp.asarray(getattr(state, f), jnp.float32) for f in _STATE_FIELDS])


def _unpack(vec: jax.Array) -> env.EnvState:
    fields = dict(zip(_STATE_FIELDS, vec))
    fields["done"] = fields["done"] > 0.5
    fields["outcome"] = fields["outcome"].astype(jnp.int32)
    return env.EnvState(**fields)


class _Compiled:
    """The jitted functions of one scenario (params closed over as constants)."""

    def __init__(self, scenario: Scenario):
        params = env.make_params(scenario)
        self.params = params

        @jax.jit
        def step(packed, action):
            _, nxt, reward, _, _ = env.step(None, _unpack(packed), action, params)
            return jnp.concatenate(
                [_pack(nxt), env.observation(nxt, params), jnp.reshape(reward, (1,)).astype(jnp.float32)]
            )

        @jax.jit
        def start(x, y, heading):
            state = env.state_at(x, y, heading, params)
            return jnp.concatenate([_pack(state), env.observation(state, params)])

        @jax.jit
        def sample(key):
            return jnp.stack(env.sample_start(key, params))

        @jax.jit
        def preview(packed, action):
            return env.preview_reward(_unpack(packed), action, params)

        self.step, self.start, self.sample, self.preview = step, start, sample, preview


@lru_cache(maxsize=32)
def _compiled(scenario: Scenario) -> _Compiled:
    return _Compiled(scenario)


def _resolve(scenario: str | Path | Scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(scenario)


class ParafoilEnv(gym.Env):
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
    heading at the scenario's altitude; without a start it draws one as SPEC section 2 says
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

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | Path | Scenario = "env1", render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.scenario = _resolve(scenario)
        self._fn = _compiled(self.scenario)
        self.params = self._fn.params
        self.render_mode = render_mode
        self.observation_space = env.observation_space(self.params)
        self.action_space = env.action_space(self.params)
        self._packed: jax.Array | None = None
        self._state_np: np.ndarray | None = None
        self._path: list[tuple[float, float]] = []

    # -- helpers -------------------------------------------------------------------------------

    @staticmethod
    def _action(action: Any) -> np.float32:
        a = np.asarray(action, dtype=np.float64)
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
        super().reset(seed=seed)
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
        out = np.asarray(self._fn.start(np.float32(x), np.float32(y), np.float32(heading)))
        self._packed = jnp.asarray(out[_OUT_STATE])
        self._state_np = out[_OUT_STATE]
        self._path = [(float(out[0]), float(out[1]))]
        return out[_OUT_OBS].copy(), self._info(self._state_np)

    def step(self, action):
        if self._packed is None:
            raise RuntimeError("call reset() before step()")
        if self._state_np[7] > 0.5:
            raise RuntimeError("the episode has ended (terminated=True); call reset()")
        a = self._action(action)
        out = np.asarray(self._fn.step(self._packed, a))
        self._state_np = out[_OUT_STATE]
        self._packed = jnp.asarray(self._state_np)
        self._path.append((float(out[0]), float(out[1])))
        terminated = bool(out[7] > 0.5)
        return out[_OUT_OBS].copy(), float(out[_OUT_REWARD]), terminated, False, self._info(self._state_np)

    def preview_reward(self, action) -> float:
        """Reward `action` would earn from the current state; the state is not changed."""
        if self._packed is None:
            raise RuntimeError("call reset() before preview_reward()")
        return float(self._fn.preview(self._packed, self._action(action)))

    @property
    def state(self) -> env.EnvState:
        """The current functional state (env.EnvState of jax scalars)."""
        if self._packed is None:
            raise RuntimeError("call reset() first")
        return _unpack(jnp.asarray(self._state_np))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(4, 4), dpi=80)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot(111)
        from parafoil_rl.app.plots import draw_scenario

        draw_scenario(ax, self.scenario)
        if self._path:
            p = np.asarray(self._path)
            ax.plot(p[:, 0], p[:, 1], "b-", lw=1)
            ax.plot(p[-1, 0], p[-1, 1], "bo", ms=3)
        canvas.draw()
        img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        return img


def _register() -> None:
    ids = {
        "parafoil_rl/Env1-v0": {"scenario": "env1"},
        "parafoil_rl/Env2-v0": {"scenario": "env2"},
        "parafoil_rl/Parafoil-v0": {},
    }
    for env_id, kwargs in ids.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="parafoil_rl.sim.gym_env:ParafoilEnv", kwargs=kwargs)


_register()
