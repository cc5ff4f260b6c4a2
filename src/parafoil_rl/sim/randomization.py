"""What a training flight draws at reset, applied on the env side: exploring starts, the
flight's disturbance level, and (with scenario ranges) a new scenario every episode.

In the spirit of Brax's `randomization_fn` and gymnax's wrappers, these are transforms of the
environment, not of the learner. `training_env(params, distribution)` returns an env that
satisfies the functional-env contract (`sim.contract.FunctionalEnv`) and the params to run it
with; its `reset(key, params)` draws the start (altitude included), the disturbance level and
the scenario. The training loop (`learn/loop.py`) only calls the contract, so the parafoil env
and the Pendulum sanity check go through the same loop.

Beyond the contract, the envs here have `log_start(state)`: the (x, y, heading) of a flight's
start, which the training log records (Fig. 8).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import gymnasium.spaces
import jax
import jax.numpy as jnp

from parafoil_rl.sim import env, sampler


@dataclass(frozen=True)
class TrainingDistribution:
    """The distribution of training flights (AgentConfig holds the same values under these names)."""

    start_altitude_min: float = 1.0
    """Exploring starts: the start altitude is drawn uniformly in [start_altitude_min, 1] x the
    scenario's (1.0: always the full height, the paper's)."""
    start_reachable: bool = False
    """With exploring starts, a start is at least as high as a still-air glide to the target needs."""
    disturbance: str = ""
    """Every flight draws its own wind and vehicle error from this disturbance (a shipped name or a
    TOML path); "" flies the nominal model."""
    disturbance_levels: tuple[float, float] = (1.0, 1.0)
    """Each flight's disturbance is scaled by a level drawn uniformly in [low, high]."""
    scenario_ranges: str = ""
    """"" flies the given scenario; "default" (sim/scenario_ranges.toml) or a ranges file draws a new
    scenario every episode."""
    zones_curriculum: float = 0.0
    """With scenario ranges: the share of the run over which the zone-count weights move from
    only the fewest zones (zones_min) to the ranges' own weights, linearly (0: no curriculum)."""


def training_env(params: env.EnvParams, distribution: TrainingDistribution):
    """(env, params) whose `reset` draws a training flight of `distribution` around the scenario
    `params`. Evaluation flies `params` themselves (full height, nominal)."""
    params = env.with_exploring_starts(params, distribution.start_altitude_min, distribution.start_reachable)
    if distribution.disturbance:  # domain randomization: every training flight draws its own disturbance
        params = env.with_disturbance(params, distribution.disturbance, distribution.disturbance_levels)
    if distribution.scenario_ranges:
        ranges = sampler.load_ranges(distribution.scenario_ranges)
        return ScenarioDraws(ranges, distribution.zones_curriculum), params
    return Flights(), params


class Flights:
    """The parafoil env (`sim.env`) as a FunctionalEnv object, with `log_start`."""

    @property
    def default_params(self) -> env.EnvParams:
        return env.default_params

    def reset(self, key, params: env.EnvParams):
        return env.reset(key, params)

    def step(self, key, state, action, params: env.EnvParams):
        return env.step(key, state, action, params)

    def preview_reward(self, state, action, params: env.EnvParams):
        return env.preview_reward(state, action, params)

    def observation_space(self, params: env.EnvParams) -> gymnasium.spaces.Box:
        return env.observation_space(params)

    def action_space(self, params: env.EnvParams) -> gymnasium.spaces.Box:
        return env.action_space(params)

    def log_start(self, state: env.EnvState) -> jax.Array:
        """(x, y, heading) of `state`, float32."""
        return jnp.stack([state.x, state.y, state.heading]).astype(jnp.float32)


class EpisodeScenario(NamedTuple):
    """The state of a `ScenarioDraws` flight: the parafoil state and the scenario it flies."""

    state: env.EnvState
    params: env.EnvParams


class ScenarioDraws(Flights):
    """One planner for any scenario (docs/generalist.md): every `reset` draws a scenario from
    `ranges` (`sim.sampler`) around the template `params`, and the flight keeps it to its end."""

    def __init__(self, ranges, zones_curriculum: float = 0.0):
        self.ranges = ranges
        self.zones_curriculum = float(zones_curriculum)
        if self.zones_curriculum > 0.0:  # a curriculum: training resets through `reset_at`
            self.reset_at = self._reset_at

    def count_weights(self, progress):
        """The zone-count weights at `progress` (share of the run done): all on zones_min at 0,
        the ranges' own (or uniform) from `zones_curriculum` on, linear in between."""
        r = self.ranges
        n = r.zones_max - r.zones_min + 1
        final = jnp.asarray(r.zones_weights or (1.0,) * n, jnp.float32)
        final = final / jnp.sum(final)
        f = jnp.clip(progress / self.zones_curriculum, 0.0, 1.0)
        return (1.0 - f) * jnp.zeros((n,), jnp.float32).at[0].set(1.0) + f * final

    def draw(self, key, template: env.EnvParams, count_weights=None) -> env.EnvParams:
        """A scenario of the ranges, with the template's exploring starts and disturbance."""
        p = sampler.sample_params(key, self.ranges, template, count_weights)
        p = p._replace(start_altitude_low=p.altitude * (template.start_altitude_low / template.altitude))
        if p.disturbance is not None:  # the shear law's reference height is the start altitude
            p = p._replace(disturbance=p.disturbance._replace(shear_altitude=p.altitude))
        return p

    def reset(self, key, params: env.EnvParams, count_weights=None):
        drawn = self.draw(jax.random.fold_in(key, 1), params, count_weights)
        obs, state = env.reset(key, drawn)
        return obs, EpisodeScenario(state, drawn)

    def _reset_at(self, key, params: env.EnvParams, progress):
        """`reset` with the curriculum's zone-count weights at `progress`."""
        return self.reset(key, params, self.count_weights(progress))

    def step(self, key, state: EpisodeScenario, action, params: env.EnvParams):
        obs, moved, reward, done, info = env.step(key, state.state, action, state.params)
        return obs, EpisodeScenario(moved, state.params), reward, done, info

    def preview_reward(self, state: EpisodeScenario, action, params: env.EnvParams):
        return env.preview_reward(state.state, action, state.params)

    def log_start(self, state: EpisodeScenario) -> jax.Array:
        return super().log_start(state.state)
