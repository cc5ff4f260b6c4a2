"""The compiled training loop: DDPG, TD3 or improved TD3 in one jitted `lax.scan`.

Acting (with ITD3's reward preview), the environment, the replay buffer, sampling and the
updates all run inside one jitted `lax.scan` over a chunk of steps (`make_train`). Python
only sees chunks (`learn/training_run.py` logs them and writes checkpoints). The full training
state is one pytree, so a checkpoint of it resumes exactly.

The loop knows environments only through the functional-env contract (`sim.contract`): what a
training flight draws at reset (exploring starts, disturbance levels, a scenario per episode)
is the env's business (`sim/randomization.py` builds the parafoil one). An env may also have
`log_start(state)`, three float32 numbers about an episode's start for the log (zeros without).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.learn import agents, priorities
from parafoil_rl.learn import buffer as replay
from parafoil_rl.policy import networks as nets
from parafoil_rl.sim import contract

CHUNK_STEPS = 4096


class TrainState(NamedTuple):
    learner: agents.LearnerState
    buffer: replay.ReplayBuffer
    env_state: Any  # the env's state (with a scenario distribution, the episode's scenario too)
    obs: jax.Array
    key: jax.Array
    steps: jax.Array  # env steps taken
    episodes: jax.Array  # episodes finished
    ep_return: jax.Array
    ep_length: jax.Array
    ep_sigma: jax.Array  # sum of sigma over the episode, for the log
    ep_start: jax.Array  # (3,) the env's `log_start` of the episode (x, y, heading: Fig. 8)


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


def _no_start(state) -> jax.Array:
    return jnp.zeros((3,), jnp.float32)


def make_train(
    config: agents.AgentConfig, env, params, chunk_steps: int = CHUNK_STEPS, *, demonstrations=None, action_filter=None
):
    """Returns (init(key) -> TrainState, run_chunk(TrainState) -> (TrainState, StepLog)); both jitted.

    `env` is a functional environment (`parafoil_rl.sim.contract.FunctionalEnv`) run with
    `params`: for the parafoil env, `sim.randomization.training_env` (which
    `learn.training_run.make_parafoil_train` calls); the Pendulum port for the sanity check. Its
    `done` is a true terminal (no bootstrap); `info["truncated"]` only ends the episode.
    `demonstrations` (learn/demonstrations.py) are written into the fresh replay buffer by `init`.
    `action_filter(state, action, params) -> action` (e.g. the safety shield) changes every action
    flown, warm-up included; the buffer stores the action flown.
    """
    contract.check_env(env)
    init = _make_init(config, env, params, contract.obs_size(env, params))
    live_step = _make_live_step(config, env, params, action_filter)

    def scan_body(ts, _):
        return jax.lax.cond(ts.episodes < config.episodes, live_step, _idle_step, ts)

    def run_chunk(ts):
        if config.prioritized_replay:  # the tree's sums, exact again (priorities.rebuilt)
            ts = ts._replace(buffer=ts.buffer._replace(priority=priorities.rebuilt(ts.buffer.priority)))
        return jax.lax.scan(scan_body, ts, None, length=chunk_steps)

    jit_init, jit_chunk = jax.jit(init), jax.jit(run_chunk, donate_argnums=0)
    if demonstrations is None:
        return jit_init, jit_chunk
    from parafoil_rl.learn.demonstrations import prefill

    def init_with_demonstrations(key):  # outside jit: the transitions are data, not constants of the program
        ts = jit_init(key)
        return ts._replace(buffer=replay.mark_filled(prefill(ts.buffer, demonstrations)))

    return init_with_demonstrations, jit_chunk


def _progress(config: agents.AgentConfig, episodes):
    """The share of the run's episodes done, in [0, 1] (a curriculum's and the priority exponent's clock)."""
    return jnp.clip(episodes / jnp.float32(max(config.episodes, 1)), 0.0, 1.0)


def _reset(config: agents.AgentConfig, env):
    """reset(key, params, episodes done) -> (obs, state): the env's `reset_at` at the run's progress
    where it has one (a curriculum, sim.contract), else its `reset`."""
    at = getattr(env, "reset_at", None)
    if at is None:
        return lambda key, params, episodes: env.reset(key, params)
    return lambda key, params, episodes: at(key, params, _progress(config, episodes))


def _make_init(config: agents.AgentConfig, env, params, obs_size: int):
    log_start = getattr(env, "log_start", _no_start)

    def init(key):
        k_learner, k_env, k_run = jax.random.split(key, 3)
        obs, env_state = _reset(config, env)(k_env, params, jnp.int32(0))
        f0 = jnp.float32(0.0)
        return TrainState(
            learner=agents.init_learner(k_learner, config, obs_size),
            buffer=replay.init_buffer(config.buffer_size, obs_size, config.prioritized_replay),
            env_state=env_state,
            obs=obs,
            key=k_run,
            steps=jnp.int32(0),
            episodes=jnp.int32(0),
            ep_return=f0,
            ep_length=jnp.int32(0),
            ep_sigma=f0,
            ep_start=log_start(env_state),
        )

    return init


def _make_act(config: agents.AgentConfig, env, params, action_filter):
    """act(ts, k_act, k_rand) -> (mean action, action flown, its sigma, warm-up?): the behaviour policy
    (uniform random during the warm-up), through `action_filter` if any."""
    preview = config.exploration == "reward_preview"

    def act(ts: TrainState, k_act, k_rand):
        mean_action = nets.actor(ts.learner.actor, ts.obs)
        r_predict = env.preview_reward(ts.env_state, mean_action, params) if preview else jnp.float32(0.0)
        noisy, sigma = agents.explore(k_act, config, mean_action, r_predict, ts.episodes)
        warm = ts.steps < config.warmup_steps
        action = jnp.where(warm, jax.random.uniform(k_rand, minval=-1.0, maxval=1.0), noisy)
        if action_filter is not None:
            action = action_filter(ts.env_state, action, params)
        return mean_action, action, sigma, warm

    return act


def _make_live_step(config: agents.AgentConfig, env, params, action_filter):
    """One env step: act, store, learn, and start a new episode where this one ended."""
    log_start = getattr(env, "log_start", _no_start)
    act = _make_act(config, env, params, action_filter)
    reset = _reset(config, env)

    def live_step(ts: TrainState):
        key, k_act, k_rand, k_update, k_reset = jax.random.split(ts.key, 5)
        mean_action, action, sigma, warm = act(ts, k_act, k_rand)
        next_obs, env_state, reward, done, info = env.step(None, ts.env_state, action, params)
        buffer = replay.add(ts.buffer, ts.obs, action, reward, done, next_obs)
        done = done | info["truncated"]  # ends the episode, but was stored as non-terminal
        learner, upd, buffer = _learn(config, k_update, ts.learner, buffer, warm, ts.episodes)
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
        # a new episode only where this one ended (a real branch: no reset, no scenario draw per step)
        fresh = lambda: reset(k_reset, params, ts.episodes + 1)  # noqa: E731
        obs, env_state = jax.lax.cond(done, fresh, lambda: (next_obs, env_state))
        pick = lambda fresh, cur: jnp.where(done, fresh, cur)  # noqa: E731
        zero = jnp.zeros_like
        ts = TrainState(
            learner=learner,
            buffer=buffer,
            env_state=env_state,
            obs=obs,
            key=key,
            steps=ts.steps + 1,
            episodes=ts.episodes + done.astype(jnp.int32),
            ep_return=pick(zero(ep_return), ep_return),
            ep_length=pick(zero(ep_length), ep_length),
            ep_sigma=pick(zero(ep_sigma), ep_sigma),
            ep_start=pick(log_start(env_state), ts.ep_start),
        )
        return ts, log

    return live_step


def _learn(config: agents.AgentConfig, key, learner: agents.LearnerState, buffer: replay.ReplayBuffer, warm, episode):
    """`config.updates_per_step` gradient updates on batches of `buffer` (none during the warm-up):
    (learner, the last update's info, buffer). With prioritized replay the batches are drawn by
    priority and the drawn transitions' priorities set from their TD errors."""
    f0 = jnp.float32(0.0)
    no_info = agents.UpdateInfo(critic_loss=f0, q_mean=f0, actor_loss=f0, actor_updated=jnp.bool_(False))
    if config.prioritized_replay:
        return _learn_prioritized(config, key, learner, buffer, warm, episode, no_info)

    def learn(learner):
        def one_update(i, carry):
            ks, ku = jax.random.split(jax.random.fold_in(key, i))
            state, info = agents.update(ku, carry[0], replay.sample(ks, buffer, config.batch_size), config)
            return state, info._replace(td_abs=None)

        return jax.lax.fori_loop(0, config.updates_per_step, one_update, (learner, no_info))

    return (*jax.lax.cond(warm, lambda unchanged: (unchanged, no_info), learn, learner), buffer)


def _learn_prioritized(config, key, learner, buf: replay.ReplayBuffer, warm, episode, no_info):
    """`_learn` by priority. The sum tree is only read inside the warm-up branch and changed
    after it, every step (during the warm-up to the values it has): a branch that returns the
    tree copies its 4 MB on every step, which halved the training speed."""
    beta = config.priority_beta + (1.0 - config.priority_beta) * _progress(config, episode)
    n, b = config.updates_per_step, config.batch_size
    nothing_drawn = (jnp.zeros((n, b), jnp.int32), jnp.zeros((n, b), jnp.float32))  # slots, |TD errors|

    def learn(learner):
        def one_update(i, c):
            learner, _, slots, td = c
            ks, ku = jax.random.split(jax.random.fold_in(key, i))
            batch, drawn = replay.sample_prioritized(ks, buf, b, beta)
            learner, info = agents.update(ku, learner, batch, config)
            return learner, info._replace(td_abs=None), slots.at[i].set(drawn), td.at[i].set(info.td_abs)

        return jax.lax.fori_loop(0, n, one_update, (learner, no_info, *nothing_drawn))

    def unchanged(learner):  # the warm-up: slot 0's priority kept as it is
        return learner, no_info, *nothing_drawn

    learner, info, slots, td = jax.lax.cond(warm, unchanged, learn, learner)
    # the priorities after all the updates (a slot drawn in two of them takes its first value)
    p = (td.reshape(-1) + config.priority_eps) ** config.priority_alpha
    slots = slots.reshape(-1)
    p = jnp.where(warm, priorities.leaf_values(buf.priority, slots), p)
    top = jnp.where(warm, buf.max_priority, jnp.maximum(buf.max_priority, jnp.max(p)))
    return learner, info, buf._replace(priority=priorities.update(buf.priority, slots, p), max_priority=top)


def _idle_step(ts: TrainState):
    """A step after the budget's last episode: nothing changes, the log is empty."""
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
