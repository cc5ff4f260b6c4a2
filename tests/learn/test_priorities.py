"""Prioritized replay: the sum tree (learn/priorities.py), the buffer's draw by priority, and the
training loop with `prioritized_replay` on."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.learn import agents, priorities
from parafoil_rl.learn import buffer as replay
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario


def _tree(values):
    values = np.asarray(values, np.float32)
    return priorities.update(priorities.init_tree(len(values)), jnp.arange(len(values)), jnp.asarray(values))


def test_every_inner_node_is_the_sum_of_its_children():
    rng = np.random.default_rng(0)
    tree = _tree(rng.uniform(0.1, 5.0, 37))
    for _ in range(20):
        slots = jnp.asarray(rng.integers(0, 37, 16))
        tree = priorities.update(tree, slots, jnp.asarray(rng.uniform(0.1, 5.0, 16), jnp.float32))
    t = np.asarray(tree)
    p = t.shape[0] // 2
    assert p == 64
    np.testing.assert_allclose(t[1:p], t[2 : 2 * p : 2] + t[3 : 2 * p : 2], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(priorities.rebuilt(tree)), t, rtol=1e-5)
    assert np.all(t[p + 37 :] == 0)  # slots past the capacity stay empty


def test_a_slot_named_twice_takes_its_first_value():
    tree = priorities.update(_tree([1, 2, 3, 4]), jnp.asarray([2, 0, 2]), jnp.asarray([10.0, 5.0, 99.0]))
    np.testing.assert_array_equal(np.asarray(priorities.leaf_values(tree, jnp.arange(4))), [5, 2, 10, 4])
    assert float(priorities.total(tree)) == 21.0


def test_draws_follow_the_priorities():
    values = np.array([1, 0, 3, 6, 0, 10], np.float32)
    tree = _tree(values)
    n = 200_000
    slots = np.asarray(priorities.sample(jax.random.PRNGKey(0), tree, n, 0))
    freq = np.bincount(slots, minlength=8) / n
    np.testing.assert_allclose(freq[:6], values / values.sum(), atol=0.003)
    assert freq[1] == freq[4] == 0 and freq[6:].sum() == 0  # zero priorities are never drawn


def test_a_draw_at_the_top_of_the_total_falls_back_to_a_filled_slot():
    # three filled slots of eight leaves: a draw past the filled part (float32 rounding) takes slot 2
    tree = _tree([1.0, 1.0, 1.0]).at[1].add(1e-3)  # the root a little above the leaves' sum
    slots = np.asarray(priorities.sample(jax.random.PRNGKey(1), tree, 4096, 2))
    assert slots.max() <= 2


def test_importance_weights():
    tree = _tree([1.0, 3.0])
    w = np.asarray(priorities.importance_weights(tree, jnp.asarray([0, 1]), jnp.int32(2), 1.0))
    # N P(i) = 0.5 and 1.5: weights 2 and 2/3, normalised by the largest
    np.testing.assert_allclose(w, [1.0, 1.0 / 3.0], rtol=1e-6)
    w0 = np.asarray(priorities.importance_weights(tree, jnp.asarray([0, 1]), jnp.int32(2), 0.0))
    np.testing.assert_array_equal(w0, [1.0, 1.0])


def test_a_new_transition_gets_the_largest_priority():
    buf = replay.init_buffer(4, 2, prioritized=True)
    buf = buf._replace(max_priority=jnp.float32(7.0))
    one = jnp.ones(2)
    buf = replay.add(buf, one, 0.0, 0.0, jnp.bool_(False), one)
    buf = replay.add(buf, one, 0.0, 0.0, jnp.bool_(False), one)
    np.testing.assert_array_equal(np.asarray(priorities.leaf_values(buf.priority, jnp.arange(4))), [7, 7, 0, 0])
    batch, slots = replay.sample_prioritized(jax.random.PRNGKey(0), buf, 64, 0.4)
    assert set(np.asarray(slots).tolist()) <= {0, 1} and batch.weight.shape == (64,)
    filled = replay.mark_filled(buf._replace(size=jnp.int32(3)))
    np.testing.assert_array_equal(np.asarray(priorities.leaf_values(filled.priority, jnp.arange(4))), [7, 7, 7, 0])
    assert replay.init_buffer(4, 2).priority is None


def test_the_weights_scale_the_critic_loss():
    cfg = agents.load_config("td3", {"hidden": [8, 8], "batch_size": 4})
    learner = agents.init_learner(jax.random.PRNGKey(0), cfg, 3)
    k = jax.random.split(jax.random.PRNGKey(1), 3)
    batch = agents.Batch(
        obs=jax.random.normal(k[0], (4, 3)),
        action=jnp.zeros(4),
        reward=jax.random.normal(k[1], (4,)),
        done=jnp.zeros(4),
        next_obs=jax.random.normal(k[2], (4, 3)),
    )
    _, plain = agents.update(jax.random.PRNGKey(2), learner, batch, cfg)
    _, halved = agents.update(jax.random.PRNGKey(2), learner, batch._replace(weight=jnp.full(4, 0.5)), cfg)
    np.testing.assert_allclose(float(halved.critic_loss), 0.5 * float(plain.critic_loss), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(plain.td_abs), np.asarray(halved.td_abs))


@pytest.mark.parametrize(
    "kw, words",
    [({"priority_alpha": 1.5}, "priority_alpha"), ({"priority_eps": 0.0}, "priority_eps")],
)
def test_bad_priority_settings_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        agents.load_config("itd3", kw)


@pytest.mark.slow
def test_training_with_prioritized_replay_learns_reprioritizes_and_resumes_exactly(tmp_path):
    base = {"episodes": 10**6, "warmup_steps": 64, "buffer_size": 1000, "batch_size": 32, "hidden": [8, 8]}
    cfg = agents.load_config("itd3", {**base, "prioritized_replay": True})
    params = env.make_params("env1")
    init, run = trainer.make_parafoil_train(cfg, params, 256)
    first, log = run(init(jax.random.PRNGKey(0)))
    assert bool(np.all(np.asarray(log.updated)[64:]))
    leaves = np.asarray(priorities.leaf_values(first.buffer.priority, jnp.arange(1000)))
    n = int(first.buffer.size)
    assert n == 256 and np.all(leaves[:n] > 0) and np.all(leaves[n:] == 0)
    assert len(np.unique(leaves[:n])) > 50  # set from TD errors, not all the new-transition value
    assert float(first.buffer.max_priority) >= leaves.max()
    trainer.save_checkpoints(tmp_path, first, cfg, load_scenario("env1"), int(first.episodes), 0.0)
    restored, _ = trainer.load_train_state(tmp_path, cfg, params)
    weights = np.asarray(first.learner.actor[0]["w"])  # `run` donates its argument
    a, _ = run(first)
    b, _ = run(restored)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    uniform = agents.load_config("itd3", base)
    init_u, run_u = trainer.make_parafoil_train(uniform, params, 256)
    plain, _ = run_u(init_u(jax.random.PRNGKey(0)))
    assert plain.buffer.priority is None
    assert not np.array_equal(np.asarray(plain.learner.actor[0]["w"]), weights)
