"""One off-policy actor-critic learner; DDPG, TD3 and improved TD3 are configurations of it.

    DDPG  one critic, actor updated every step, no target policy smoothing, fixed-std noise
    TD3   two critics (min target), actor delayed by 3, target smoothing N(0, 0.2) clipped 0.5
    ITD3  TD3 + the paper's step 6: the noise std is set by the previewed reward of mu(s)

Everything here is pure and jittable; `train.py` runs it inside `lax.scan`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from parafoil_rl.policy import networks as nets

ALGOS = ("ddpg", "td3", "itd3")


@dataclass(frozen=True)
class AgentConfig:
    """Every value a training run uses. Defaults are Table 2 of the paper plus our documented choices."""

    algo: str = "itd3"
    # Paper Table 2
    episodes: int = 6000
    gamma: float = 0.99
    tau: float = 0.01
    critic_lr: float = 5e-4
    actor_lr: float = 1e-3
    buffer_size: int = 500_000
    batch_size: int = 256
    # Structure (set by the algorithm preset)
    n_critics: int = 2
    policy_delay: int = 3
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    # Exploration: "fixed" (Gaussian, std exploration_std) or "reward_preview" (ITD3 rule, eq. 12)
    exploration: str = "reward_preview"
    exploration_std: float = 0.1
    # Noise decay (paper 5.2: "the noise decreases"): the std is multiplied by a factor that
    # falls linearly from 1 to noise_final_scale over the first noise_decay_fraction of episodes.
    noise_final_scale: float = 0.1
    noise_decay_fraction: float = 1.0
    # Our choices (docs/design.md)
    hidden: tuple[int, ...] = (64, 64)
    warmup_steps: int = 10_000  # uniform random actions, no updates, until the buffer holds this many
    # Exploring starts (docs/design.md): training flights start at an altitude drawn uniformly
    # in [start_altitude_min, 1] x the scenario's; 1.0 is the paper's (always the full height).
    start_altitude_min: float = 0.05
    start_reachable: bool = True  # ... and at least the height a still-air glide to the target needs
    updates_per_step: int = 1  # gradient steps per environment step (1 = the paper's Algorithm 1)
    # Shielded exploration (docs/shield.md): every action flown in training, warm-up included,
    # goes through the safety shield; the buffer stores the action flown.
    shield: bool = False
    # Domain randomization (docs/robustness.md): training flights fly this disturbance (a shipped
    # name or a path; "" = none), each scaled by a level drawn in [level_min, level_max].
    disturbance: str = ""
    disturbance_level_min: float = 1.0
    disturbance_level_max: float = 1.0
    # One planner for any scenario (docs/generalist.md): "" trains on the given scenario; "default"
    # (the shipped sim/scenario_ranges.toml) or a ranges file draws a new scenario every episode.
    scenario_ranges: str = ""
    # OCP demonstrations (learn/demonstrations.py): a file of transitions written into the replay
    # buffer before training starts ("" = none). Flown on the run's scenario and starts.
    demonstrations: str = ""
    seed: int = 0

    def validate(self) -> AgentConfig:
        problems = []
        if self.algo not in ALGOS:
            problems.append(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.exploration not in ("fixed", "reward_preview"):
            problems.append(f"exploration must be 'fixed' or 'reward_preview', got {self.exploration!r}")
        if self.n_critics not in (1, 2):
            problems.append(f"n_critics must be 1 or 2, got {self.n_critics}")
        for name in ("episodes", "buffer_size", "batch_size", "policy_delay", "updates_per_step"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("gamma", "tau", "noise_final_scale", "noise_decay_fraction", "start_altitude_min"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                problems.append(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("critic_lr", "actor_lr"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("exploration_std", "target_noise", "target_noise_clip", "warmup_steps"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            problems.append(f"hidden must be a list of positive widths, got {list(self.hidden)}")
        problems += self._number_problems()
        if any(int(h) > 4096 for h in self.hidden) or len(self.hidden) > 16:
            problems.append(f"hidden must be at most 16 layers of at most 4096 units, got {list(self.hidden)}")
        if not 0.0 <= self.disturbance_level_min <= self.disturbance_level_max <= 10.0:
            problems.append(
                "disturbance levels must satisfy 0 <= disturbance_level_min <= disturbance_level_max <= 10, "
                f"got {self.disturbance_level_min:g} and {self.disturbance_level_max:g}"
            )
        if self.disturbance:
            from parafoil_rl.sim.disturbance import DisturbanceError, load_disturbance

            try:
                load_disturbance(self.disturbance)
            except DisturbanceError as exc:
                problems.append(f"disturbance: {exc}")
        if self.scenario_ranges:
            from parafoil_rl.sim.sampler import load_ranges
            from parafoil_rl.sim.scenario import ScenarioError

            try:
                load_ranges(self.scenario_ranges)
            except ScenarioError as exc:
                problems.append(f"scenario_ranges: {exc}")
        if self.warmup_steps < self.batch_size:
            problems.append(f"warmup_steps ({self.warmup_steps}) must be >= batch_size ({self.batch_size})")
        if self.demonstrations and (self.scenario_ranges or self.disturbance):
            problems.append(
                "demonstrations are flown on one nominal scenario: not with scenario_ranges or a disturbance"
            )
        if problems:
            raise ValueError("invalid training config: " + "; ".join(problems))
        return self

    def _number_problems(self) -> list[str]:
        """Every float finite, every int within int32 (the seed within uint32)."""
        problems = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                problems.append(f"{f.name} must be finite, got {value}")
            elif isinstance(value, int) and not isinstance(value, bool):
                if f.name == "seed" and not 0 <= value <= 2**32 - 1:
                    problems.append(f"seed must lie in 0..{2**32 - 1}, got {value}")
                elif value > 2**31 - 1:
                    problems.append(f"{f.name} must be <= {2**31 - 1}, got {value}")
        return problems

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d


def config_path(algo: str):
    return resources.files("parafoil_rl.learn") / "configs" / f"{algo}.toml"


def load_config(algo: str, overrides: dict[str, Any] | None = None, path: str | None = None) -> AgentConfig:
    """The shipped config of `algo` (configs/ALGO.toml), or a user's TOML file, with overrides."""
    if path is None and algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r} (choose from {', '.join(ALGOS)})")
    source = path or str(config_path(algo))
    try:
        text = open(source, encoding="utf-8").read() if path else config_path(algo).read_text()
        data = tomllib.loads(text)
    except OSError as exc:
        raise ValueError(f"config {source}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ValueError(f"config {source}: not a UTF-8 text file (TOML expected)") from None
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ValueError(f"config {source}: not valid TOML ({exc})") from None
    data.update(overrides or {})
    return config_from_dict(data, source)


def config_from_dict(data: dict[str, Any], source: str = "config") -> AgentConfig:
    known = {f.name: f for f in dataclasses.fields(AgentConfig)}
    kwargs = {}
    for key, value in data.items():
        if key not in known:
            raise ValueError(f"{source}: unknown config key {key!r} (known: {', '.join(known)})")
        default = known[key].default
        try:
            if key == "hidden":
                value = tuple(int(v) for v in value)
            elif isinstance(default, bool):
                value = bool(value)
            elif isinstance(default, int):
                if isinstance(value, float) and not value.is_integer():
                    raise ValueError
                value = int(value)
            elif isinstance(default, float):
                value = float(value)
            elif isinstance(default, str):
                value = str(value)
        except (TypeError, ValueError, OverflowError):
            shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
            raise ValueError(f"{source}: config key {key!r}: cannot use {shown} as {type(default).__name__}") from None
        kwargs[key] = value
    return AgentConfig(**kwargs).validate()


# ---------------------------------------------------------------------------------------------
# The ITD3 noise rule


def preview_sigma(r_predict):
    """Paper eq. 12: sigma = 1 / (0.8 r + 0.5) for r > 0, else 2. Lies in (0, 2]; 0.4 at r = 2.5."""
    safe = jnp.maximum(r_predict, 0.0)
    return jnp.where(r_predict > 0.0, 1.0 / (0.8 * safe + 0.5), 2.0)


def noise_scale(config: AgentConfig, episode):
    """Decay factor of the exploration std at `episode` (linear to noise_final_scale)."""
    span = jnp.maximum(config.noise_decay_fraction * config.episodes, 1.0)
    progress = jnp.clip(episode / span, 0.0, 1.0)
    return 1.0 + (config.noise_final_scale - 1.0) * progress


# ---------------------------------------------------------------------------------------------
# Learner state and update


class LearnerState(NamedTuple):
    actor: nets.Params
    critics: nets.Params  # each leaf has a leading axis of size n_critics
    target_actor: nets.Params
    target_critics: nets.Params
    actor_opt: Any
    critic_opt: Any
    updates: jax.Array  # number of critic updates done


def optimizers(config: AgentConfig):
    return optax.adam(config.actor_lr), optax.adam(config.critic_lr)


def init_learner(key, config: AgentConfig, obs_size: int) -> LearnerState:
    ka, kc = jax.random.split(key)
    actor = nets.init_actor(ka, obs_size, config.hidden)
    critics = jax.vmap(lambda k: nets.init_critic(k, obs_size, config.hidden))(jax.random.split(kc, config.n_critics))
    actor_tx, critic_tx = optimizers(config)
    return LearnerState(
        actor=actor,
        critics=critics,
        target_actor=actor,
        target_critics=critics,
        actor_opt=actor_tx.init(actor),
        critic_opt=critic_tx.init(critics),
        updates=jnp.int32(0),
    )


class Batch(NamedTuple):
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    done: jax.Array  # true terminal: landed or crashed; no bootstrap
    next_obs: jax.Array


def _all_critics(critics, obs, action):
    return jax.vmap(nets.critic, in_axes=(0, None, None))(critics, obs, action)  # (n_critics, B)


def update(key, state: LearnerState, batch: Batch, config: AgentConfig):
    """One critic update, and every `policy_delay`-th call an actor update with soft target updates.

    Returns (new state, UpdateInfo)."""
    actor_tx, critic_tx = optimizers(config)

    # Critic: y = r + gamma (1 - done) min_j Q'_j(s', mu'(s') + clip(N(0, s), -c, c))
    noise = jnp.clip(
        config.target_noise * jax.random.normal(key, batch.action.shape),
        -config.target_noise_clip,
        config.target_noise_clip,
    )
    next_action = jnp.clip(nets.actor(state.target_actor, batch.next_obs) + noise, -1.0, 1.0)
    next_q = jnp.min(_all_critics(state.target_critics, batch.next_obs, next_action), axis=0)
    target = jax.lax.stop_gradient(batch.reward + config.gamma * (1.0 - batch.done) * next_q)

    def critic_loss(critics):
        q = _all_critics(critics, batch.obs, batch.action)
        return jnp.mean(jnp.sum((q - target[None]) ** 2, axis=0)), jnp.mean(q[0])

    (c_loss, q_mean), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critics)
    c_updates, critic_opt = critic_tx.update(c_grads, state.critic_opt, state.critics)
    critics = optax.apply_updates(state.critics, c_updates)
    state = state._replace(critics=critics, critic_opt=critic_opt, updates=state.updates + 1)

    def actor_step(s: LearnerState):
        def actor_loss(actor):
            first = jax.tree_util.tree_map(lambda x: x[0], s.critics)
            return -jnp.mean(nets.critic(first, batch.obs, nets.actor(actor, batch.obs)))

        a_loss, grads = jax.value_and_grad(actor_loss)(s.actor)
        a_updates, actor_opt = actor_tx.update(grads, s.actor_opt, s.actor)
        actor = optax.apply_updates(s.actor, a_updates)
        return s._replace(
            actor=actor,
            actor_opt=actor_opt,
            target_actor=optax.incremental_update(actor, s.target_actor, config.tau),
            target_critics=optax.incremental_update(s.critics, s.target_critics, config.tau),
        ), (a_loss, jnp.bool_(True))

    def no_actor_step(s: LearnerState):
        return s, (jnp.float32(0.0), jnp.bool_(False))

    state, (a_loss, actor_updated) = jax.lax.cond(
        state.updates % config.policy_delay == 0, actor_step, no_actor_step, state
    )
    return state, UpdateInfo(critic_loss=c_loss, q_mean=q_mean, actor_loss=a_loss, actor_updated=actor_updated)


class UpdateInfo(NamedTuple):
    """Diagnostics of one `update`: the critic loss, mean Q of the first critic on the batch, and
    the actor loss (-mean Q(s, mu(s))) where the actor was updated (`actor_updated`), else 0."""

    critic_loss: jax.Array
    q_mean: jax.Array
    actor_loss: jax.Array
    actor_updated: jax.Array


def explore(key, config: AgentConfig, mean_action, r_predict, episode):
    """The behaviour action clip(N(mu(s), sigma^2), -1, 1) and its sigma (before clipping)."""
    base = preview_sigma(r_predict) if config.exploration == "reward_preview" else config.exploration_std
    sigma = base * noise_scale(config, episode)
    return jnp.clip(mean_action + sigma * jax.random.normal(key, ()), -1.0, 1.0), sigma
