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

from parafoil_rl import files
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
    # A curriculum from sparse to dense layouts (sim/randomization.py): with scenario_ranges, the
    # zone-count weights move from only the fewest zones to the ranges' own over this share of
    # the episodes (0: none).
    zones_curriculum: float = 0.0
    # OCP demonstrations (learn/demonstrations.py): a file of transitions written into the replay
    # buffer before training starts ("" = none). Flown on the run's scenario and starts.
    demonstrations: str = ""
    # Prioritized replay (learn/priorities.py, Schaul et al. 2016): transitions drawn with
    # probability ~ (|TD error| + priority_eps)^priority_alpha, the critic's loss weighted by
    # importance-sampling weights whose exponent rises linearly from priority_beta to 1 over
    # the episodes. Off: uniform replay, the paper's.
    prioritized_replay: bool = False
    priority_alpha: float = 0.6
    priority_beta: float = 0.4
    priority_eps: float = 1e-3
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
        names = ("gamma", "tau", "noise_final_scale", "noise_decay_fraction", "start_altitude_min")
        for name in (*names, "priority_alpha", "priority_beta", "zones_curriculum"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                problems.append(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("critic_lr", "actor_lr", "priority_eps"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("exploration_std", "target_noise", "target_noise_clip", "warmup_steps"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            problems.append(f"hidden must be a list of positive widths, got {list(self.hidden)}")
        problems += self._number_problems()
        if self.buffer_size >= 1:
            from parafoil_rl.sim.env import OBS_SIZE

            try:
                check_buffer_memory(self, OBS_SIZE)
            except ValueError as exc:
                problems.append(str(exc))
        if any(int(h) > 4096 for h in self.hidden) or len(self.hidden) > 16:
            problems.append(f"hidden must be at most 16 layers of at most 4096 units, got {list(self.hidden)}")
        if self.zones_curriculum > 0.0 and not self.scenario_ranges:
            problems.append("zones_curriculum needs scenario_ranges (a curriculum over the drawn layouts' zone counts)")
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
        if self.demonstrations and self.disturbance:
            problems.append("demonstrations are flown on the nominal model: not with a disturbance")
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


CONFIG_MAX_BYTES = 1_000_000  # a config file larger than this is refused before parsing
MAX_BUFFER_BYTES = 8 * 2**30  # the replay buffer and its checkpoint copy may take at most this much memory
BUFFER_FIELDS = 2  # obs and next_obs (obs_size floats each) ...
BUFFER_SCALARS = 3  # ... action, reward and done (one float each)


def load_config(
    algo: str, overrides: dict[str, Any] | None = None, path: str | None = None, *, overrides_from: str = "override"
) -> AgentConfig:
    """The shipped config of `algo` (configs/ALGO.toml), or a user's TOML file, with overrides.

    Every value is typed by the `AgentConfig` field it sets; an override's errors name it as
    `{overrides_from} KEY` (the command's `--set KEY`), the file's errors name the file."""
    if path is None and algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r} (choose from {', '.join(ALGOS)})")
    source = path or str(config_path(algo))
    try:
        if path:
            text = files.read_limited(path, CONFIG_MAX_BYTES, "config file").decode("utf-8")
        else:
            text = config_path(algo).read_text()
        data = tomllib.loads(text)
    except OSError as exc:
        raise ValueError(f"config {source}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ValueError(f"config {source}: not a UTF-8 text file (TOML expected)") from None
    except RecursionError:
        raise ValueError(f"config {source}: not valid TOML (nested too deeply)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {source}: not valid TOML ({exc})") from None
    except ValueError as exc:  # files.InputError: not a regular file, or too large
        raise ValueError(f"config {exc}") from None
    try:
        data = typed_values(data, source)
    except RecursionError:
        raise ValueError(f"config {source}: a value is nested too deeply") from None
    for key, value in (overrides or {}).items():
        data[key] = typed_value(key, value, f"{overrides_from} {key}")
    return config_from_dict(data, source)


def _hints() -> dict[str, Any]:
    import typing

    return typing.get_type_hints(AgentConfig)


def _shown(value: Any) -> str:
    try:
        text = repr(value)
    except RecursionError:
        return f"a deeply nested {type(value).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."


_KINDS = {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list", tuple: "a list"}
_EXPECTED = {
    bool: ("bool", "true or false, unquoted"),
    int: ("int", "a whole number"),
    float: ("float", "a number"),
    str: ("str", "a string"),
}


def typed_value(key: str, value: Any, where: str) -> Any:
    """`value` as the type of the `AgentConfig` field `key` (its dataclass annotation), or a
    ValueError naming `where` (e.g. `--set start_reachable`), the value and the type expected.

    No conversion that changes meaning: a bool field takes only true or false (not the string
    "false", not 0), an int field an integer (or a float with an integral value), a float field
    a number, a str field a string, `hidden` a list of integers."""
    hints = _hints()
    if key not in hints:
        raise ValueError(f"{where}: unknown config key {key!r} (known: {', '.join(hints)})")
    hint = hints[key]
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is bool and isinstance(value, bool):
        return value
    if hint is int and number and (isinstance(value, int) or (math.isfinite(value) and value.is_integer())):
        return int(value)
    if hint is float and number:
        try:
            return float(value)
        except OverflowError:
            raise ValueError(f"{where}: {_shown(value)} must be finite (it is beyond the float range)") from None
    if hint is str and isinstance(value, str):
        return value
    if hint == tuple[int, ...]:
        if isinstance(value, (list, tuple)):
            if all(isinstance(v, int) and not isinstance(v, bool) for v in value):
                return tuple(value)
        raise ValueError(f"{where}: cannot use {_shown(value)} as a list of integers (e.g. [64, 64])")
    name, expected = _EXPECTED[hint]
    kind = _KINDS.get(type(value), type(value).__name__)
    raise ValueError(f"{where}: cannot use {_shown(value)} as {name} ({kind}; expected {expected})")


def typed_values(data: dict[str, Any], source: str = "config") -> dict[str, Any]:
    """Every value of `data` through `typed_value`, its errors naming `source` and the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: a config must be a table, got {type(data).__name__}")
    return {key: typed_value(key, value, f"{source}: config key {key!r}") for key, value in data.items()}


def config_from_dict(data: dict[str, Any], source: str = "config") -> AgentConfig:
    """The validated `AgentConfig` of `data` (keys as its fields, values of their types)."""
    return AgentConfig(**typed_values(data, source)).validate()


def replay_buffer_bytes(buffer_size: int, obs_size: int) -> int:
    """The memory a run's replay buffer takes: `buffer_size` transitions of 2 x obs_size + 3
    float32 values (obs, next_obs, action, reward, done), twice (the buffer, and the copy a
    checkpoint makes of it)."""
    return 2 * buffer_size * (BUFFER_FIELDS * obs_size + BUFFER_SCALARS) * 4


def check_buffer_memory(config: AgentConfig, obs_size: int) -> None:
    """Refuse a `buffer_size` whose replay buffer (with its checkpoint copy) would exceed
    MAX_BUFFER_BYTES, before anything is allocated."""
    need = replay_buffer_bytes(config.buffer_size, obs_size)
    if need > MAX_BUFFER_BYTES:
        most = MAX_BUFFER_BYTES // replay_buffer_bytes(1, obs_size)
        raise ValueError(
            f"buffer_size {config.buffer_size:,} needs about {need / 2**30:,.1f} GiB for the replay buffer and its "
            f"checkpoint copy ({BUFFER_FIELDS * obs_size + BUFFER_SCALARS} float32 values per transition, twice), "
            f"more than the {MAX_BUFFER_BYTES // 2**30} GiB allowed: buffer_size may be at most {most:,}"
        )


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
    weight: jax.Array | None = None  # prioritized replay: each transition's importance-sampling weight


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
        per_sample = jnp.sum((q - target[None]) ** 2, axis=0)
        if batch.weight is not None:
            per_sample = batch.weight * per_sample
        return jnp.mean(per_sample), (jnp.mean(q[0]), jnp.mean(jnp.abs(q - target[None]), axis=0))

    (c_loss, (q_mean, td_abs)), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critics)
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
    info = UpdateInfo(critic_loss=c_loss, q_mean=q_mean, actor_loss=a_loss, actor_updated=actor_updated, td_abs=td_abs)
    return state, info


class UpdateInfo(NamedTuple):
    """Diagnostics of one `update`: the critic loss, mean Q of the first critic on the batch, and
    the actor loss (-mean Q(s, mu(s))) where the actor was updated (`actor_updated`), else 0;
    `td_abs` (B,): each transition's |TD error| before the step, averaged over the critics
    (what prioritized replay sets its priority from)."""

    critic_loss: jax.Array
    q_mean: jax.Array
    actor_loss: jax.Array
    actor_updated: jax.Array
    td_abs: jax.Array | None = None


def explore(key, config: AgentConfig, mean_action, r_predict, episode):
    """The behaviour action clip(N(mu(s), sigma^2), -1, 1) and its sigma (before clipping)."""
    base = preview_sigma(r_predict) if config.exploration == "reward_preview" else config.exploration_std
    sigma = base * noise_scale(config, episode)
    return jnp.clip(mean_action + sigma * jax.random.normal(key, ()), -1.0, 1.0), sigma
