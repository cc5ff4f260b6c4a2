"""The compiled training loop: DDPG, TD3 or improved TD3 in one jitted `lax.scan`.

Acting (with ITD3's reward preview), the environment, the replay buffer, sampling and the
updates all run inside one jitted `lax.scan` over a chunk of steps (`make_train`). Python
only sees chunks (`learn/trainer.py` logs them and writes checkpoints). The full training
state is one pytree, so a checkpoint of it resumes exactly.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.learn import agents
from parafoil_rl.learn import buffer as replay
from parafoil_rl.policy import networks as nets
from parafoil_rl.sim import contract
from parafoil_rl.sim import env as parafoil_env

CHUNK_STEPS = 4096


class TrainState(NamedTuple):
    learner: agents.LearnerState
    buffer: replay.ReplayBuffer
    env_state: parafoil_env.EnvState
    obs: jax.Array
    key: jax.Array
    steps: jax.Array  # env steps taken
    episodes: jax.Array  # episodes finished
    ep_return: jax.Array
    ep_length: jax.Array
    ep_sigma: jax.Array  # sum of sigma over the episode, for the log
    ep_start: jax.Array  # (3,) x, y, heading at the episode's start, for the log (Fig. 8)
    # with a scenario distribution (config.scenario_ranges): the current episode's scenario;
    # None for one fixed scenario (so a fixed-scenario checkpoint keeps its layout)
    env_params: parafoil_env.EnvParams | None = None


class StepLog(NamedTuple):
    done: jax.Array
    ret: jax.Array
    length: jax.Array
    outcome: jax.Array
    landing_error: jax.Array
    sigma_mean: jax.Array
    start: jax.Array
    # diagnostics of this step's gradient update (the last one, with updates_per_step > 1)
    updated: jax.Array  # bool: a gradient step was taken (false during the warm-up)
    critic_loss: jax.Array
    q_mean: jax.Array
    actor_loss: jax.Array
    actor_updated: jax.Array  # bool: the actor was updated (every policy_delay-th update)
    nonfinite: jax.Array  # bool: a non-finite action, loss or observation at this step


def _start_of(env_state):
    """(x, y, heading) of a parafoil state, for the log (Fig. 8); zeros for another env's state."""
    if isinstance(env_state, parafoil_env.EnvState):
        return jnp.stack([env_state.x, env_state.y, env_state.heading]).astype(jnp.float32)
    return jnp.zeros((3,), jnp.float32)


def make_train(
    config: agents.AgentConfig, params, chunk_steps: int = CHUNK_STEPS, env=parafoil_env, demonstrations=None
):
    """Returns (init(key) -> TrainState, run_chunk(TrainState) -> (TrainState, StepLog)); both jitted.
    `demonstrations` (learn/demonstrations.py) are written into the fresh replay buffer by `init`.

    `env` is a functional environment (`parafoil_rl.sim.contract.FunctionalEnv`: the parafoil
    env by default; the Pendulum port for the sanity benchmark). Its `done` is a true terminal
    (no bootstrap); `info["truncated"]` only ends the episode.
    """
    contract.check_env(env)
    if isinstance(params, parafoil_env.EnvParams):  # training starts only; evaluation flies full height
        params = parafoil_env.with_exploring_starts(params, config.start_altitude_min, config.start_reachable)
        if config.disturbance:  # domain randomization: every training flight draws its own disturbance
            levels = (config.disturbance_level_min, config.disturbance_level_max)
            params = parafoil_env.with_disturbance(params, config.disturbance, levels)
    obs_size = contract.obs_size(env, params)
    preview = config.exploration == "reward_preview"
    shield_cfg = None
    if config.shield:
        if not isinstance(params, parafoil_env.EnvParams):
            raise ValueError("shield = true needs the parafoil environment")
        if config.disturbance:
            raise ValueError(
                "shield = true with a disturbance is not supported (the shield would read the hidden truth)"
            )
        if config.scenario_ranges:
            raise ValueError(
                "shield = true with a scenario distribution is not supported (its settings are per scenario)"
            )
        from parafoil_rl.evaluation import shield as safety  # the shield flies env.step, like rollout

        shield_cfg = safety.config_for(params)

    params_fixed = params
    draw = None
    if config.scenario_ranges:  # one planner for any scenario: a new scenario every episode
        if not isinstance(params, parafoil_env.EnvParams):
            raise ValueError("scenario_ranges needs the parafoil environment")
        from parafoil_rl.sim import sampler

        ranges = sampler.load_ranges(config.scenario_ranges)
        template = params

        def draw(k):
            p = sampler.sample_params(k, ranges, template)
            p = p._replace(start_altitude_low=p.altitude * (template.start_altitude_low / template.altitude))
            if p.disturbance is not None:  # the shear law's reference height is the start altitude
                p = p._replace(disturbance=p.disturbance._replace(shear_altitude=p.altitude))
            return p

    def init(key):
        k_learner, k_env, k_run = jax.random.split(key, 3)
        first = None if draw is None else draw(jax.random.fold_in(k_env, 1))
        obs, env_state = env.reset(k_env, params if first is None else first)
        f0 = jnp.float32(0.0)
        return TrainState(
            learner=agents.init_learner(k_learner, config, obs_size),
            buffer=replay.init_buffer(config.buffer_size, obs_size),
            env_state=env_state,
            obs=obs,
            key=k_run,
            steps=jnp.int32(0),
            episodes=jnp.int32(0),
            ep_return=f0,
            ep_length=jnp.int32(0),
            ep_sigma=f0,
            ep_start=_start_of(env_state),
            env_params=first,
        )

    def live_step(ts: TrainState):
        key, k_act, k_rand, k_update, k_reset = jax.random.split(ts.key, 5)
        params = ts.env_params if draw is not None else params_fixed
        mean_action = nets.actor(ts.learner.actor, ts.obs)
        r_predict = env.preview_reward(ts.env_state, mean_action, params) if preview else jnp.float32(0.0)
        noisy, sigma = agents.explore(k_act, config, mean_action, r_predict, ts.episodes)
        warm = ts.steps < config.warmup_steps
        action = jnp.where(warm, jax.random.uniform(k_rand, minval=-1.0, maxval=1.0), noisy)
        if shield_cfg is not None:
            action, _ = safety.shield_action(ts.env_state, action, params, shield_cfg)

        next_obs, env_state, reward, done, info = env.step(None, ts.env_state, action, params)
        buffer = replay.add(ts.buffer, ts.obs, action, reward, done, next_obs)
        done = done | info["truncated"]  # ends the episode, but was stored as non-terminal

        f0 = jnp.float32(0.0)
        no_info = agents.UpdateInfo(critic_loss=f0, q_mean=f0, actor_loss=f0, actor_updated=jnp.bool_(False))

        def learn(learner):
            def one_update(i, carry):
                ks, ku = jax.random.split(jax.random.fold_in(k_update, i))
                return agents.update(ku, carry[0], replay.sample(ks, buffer, config.batch_size), config)

            return jax.lax.fori_loop(0, config.updates_per_step, one_update, (learner, no_info))

        learner, upd = jax.lax.cond(warm, lambda unchanged: (unchanged, no_info), learn, ts.learner)
        nonfinite = ~(
            jnp.isfinite(mean_action)
            & jnp.isfinite(action)
            & jnp.isfinite(upd.critic_loss)
            & jnp.isfinite(upd.actor_loss)
            & jnp.all(jnp.isfinite(next_obs))
        )

        ep_return, ep_length, ep_sigma = ts.ep_return + reward, ts.ep_length + 1, ts.ep_sigma + sigma
        log = StepLog(
            done=done,
            ret=ep_return,
            length=ep_length,
            outcome=info["outcome"].astype(jnp.int32),
            landing_error=info["landing_error"].astype(jnp.float32),
            sigma_mean=ep_sigma / ep_length,
            start=ts.ep_start,
            updated=~warm,
            critic_loss=upd.critic_loss,
            q_mean=upd.q_mean,
            actor_loss=upd.actor_loss,
            actor_updated=upd.actor_updated,
            nonfinite=nonfinite,
        )
        new_params = params  # a new scenario only when the episode ends (a real branch: no draw per step)
        if draw is not None:
            new_params = jax.lax.cond(done, lambda: draw(jax.random.fold_in(k_reset, 1)), lambda: params)
        reset_obs, reset_state = env.reset(k_reset, new_params)
        pick = lambda fresh, cur: jnp.where(done, fresh, cur)  # noqa: E731
        zero = jnp.zeros_like
        ts = TrainState(
            learner=learner,
            buffer=buffer,
            env_state=jax.tree_util.tree_map(pick, reset_state, env_state),
            obs=pick(reset_obs, next_obs),
            key=key,
            steps=ts.steps + 1,
            episodes=ts.episodes + done.astype(jnp.int32),
            ep_return=pick(zero(ep_return), ep_return),
            ep_length=pick(zero(ep_length), ep_length),
            ep_sigma=pick(zero(ep_sigma), ep_sigma),
            ep_start=pick(_start_of(reset_state), ts.ep_start),
            env_params=None if draw is None else jax.tree_util.tree_map(pick, new_params, params),
        )
        return ts, log

    def idle_step(ts: TrainState):
        f = jnp.float32(jnp.nan)
        return ts, StepLog(
            done=jnp.bool_(False),
            ret=f,
            length=jnp.int32(0),
            outcome=jnp.int32(0),
            landing_error=f,
            sigma_mean=f,
            start=jnp.full((3,), jnp.nan),
            updated=jnp.bool_(False),
            critic_loss=f,
            q_mean=f,
            actor_loss=f,
            actor_updated=jnp.bool_(False),
            nonfinite=jnp.bool_(False),
        )

    def scan_body(ts, _):
        return jax.lax.cond(ts.episodes < config.episodes, live_step, idle_step, ts)

    def run_chunk(ts):
        return jax.lax.scan(scan_body, ts, None, length=chunk_steps)

    jit_init, jit_chunk = jax.jit(init), jax.jit(run_chunk, donate_argnums=0)
    if demonstrations is None:
        return jit_init, jit_chunk
    from parafoil_rl.learn.demonstrations import prefill

    def init_with_demonstrations(key):  # outside jit: the transitions are data, not constants of the program
        ts = jit_init(key)
        return ts._replace(buffer=prefill(ts.buffer, demonstrations))

    return init_with_demonstrations, jit_chunk
