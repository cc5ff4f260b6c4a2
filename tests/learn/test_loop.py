"""The training loop on the functional-env contract, and the parafoil env's training flights
(`sim/randomization.py`): what a checkpoint holds, what the shield refuses."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from parafoil_rl.learn import agents
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.sim import env, randomization
from parafoil_rl.sim.scenario import load_scenario


def tiny(algo="td3", **kw):
    base = {"episodes": 10**6, "warmup_steps": 64, "buffer_size": 1000, "batch_size": 32, "hidden": [8, 8]}
    return agents.load_config(algo, {**base, **kw})


def test_training_flights_are_drawn_by_the_env():
    params = env.make_params("env1")
    plain, p = randomization.training_env(params, trainer.training_distribution(tiny()))
    assert isinstance(plain, randomization.Flights) and float(p.start_altitude_low) < float(params.altitude)
    cfg = tiny(disturbance="moderate", disturbance_level_min=0.0, disturbance_level_max=2.0)
    _, p = randomization.training_env(params, trainer.training_distribution(cfg))
    assert p.disturbance is not None
    draws, p = randomization.training_env(params, trainer.training_distribution(tiny(scenario_ranges="default")))
    obs, state = draws.reset(jax.random.PRNGKey(0), p)
    assert isinstance(state, randomization.EpisodeScenario) and obs.shape == (env.OBS_SIZE,)
    _, other = draws.reset(jax.random.PRNGKey(1), p)
    assert float(state.params.altitude) != float(other.params.altitude)  # a new scenario per reset
    _, moved, _, _, _ = draws.step(None, state, 0.0, p)
    assert float(moved.params.altitude) == float(state.params.altitude)  # ... kept to the flight's end


@pytest.mark.slow
def test_a_scenario_distribution_checkpoint_keeps_its_layout_and_resumes_exactly(tmp_path):
    """The episode's scenario lives in the env state; checkpoints keep it beside the env state
    as `env_params`, as every checkpoint so far did, so older runs resume."""
    cfg = tiny(scenario_ranges="default")
    params = env.make_params("env1")
    init, run = trainer.make_parafoil_train(cfg, params, 128)
    first, _ = run(init(jax.random.PRNGKey(0)))
    trainer.save_checkpoints(tmp_path, first, cfg, load_scenario("env1"), int(first.episodes), 0.0)
    with np.load(tmp_path / "checkpoint" / "state.npz") as z:
        assert ".env_params.altitude" in z.files and ".env_state.x" in z.files
    restored, _ = trainer.load_train_state(tmp_path, cfg, params)
    for x, y in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(restored)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    a, _ = run(first)
    b, _ = run(restored)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"disturbance": "moderate"}, "shield = true with a disturbance is not supported"),
        ({"scenario_ranges": "default"}, "shield = true with a scenario distribution is not supported"),
    ],
)
def test_the_shield_refuses_what_it_cannot_read(kw, words):
    with pytest.raises(ValueError, match=words):
        trainer.make_parafoil_train(tiny(shield=True, **kw), env.make_params("env1"))


def test_a_zone_curriculum_moves_from_the_fewest_zones_to_the_ranges_weights():
    params = env.make_params("env1")
    draws, p = randomization.training_env(
        params, trainer.training_distribution(tiny(scenario_ranges="default", zones_curriculum=0.5))
    )
    n = draws.ranges.zones_max - draws.ranges.zones_min + 1
    np.testing.assert_allclose(np.asarray(draws.count_weights(0.0)), np.eye(n)[0])
    np.testing.assert_allclose(np.asarray(draws.count_weights(0.25)), 0.5 * np.eye(n)[0] + 0.5 / n, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(draws.count_weights(0.9)), np.full(n, 1.0 / n), rtol=1e-6)
    keys = jax.random.split(jax.random.PRNGKey(0), 200)

    def counts(progress):
        states = jax.vmap(lambda k: draws.reset_at(k, p, progress)[1])(keys)
        return (np.asarray(states.params.zones)[:, :, 2] > 0).sum(1)

    assert counts(0.0).max() == 0  # the start of the run: open layouts only
    late = counts(1.0)
    assert late.max() == 6 and np.mean(late) > 2.0  # the end: the ranges' own draw (uniform 0..6)
    plain, _ = randomization.training_env(params, trainer.training_distribution(tiny(scenario_ranges="default")))
    assert not hasattr(plain, "reset_at")  # no curriculum: the loop calls reset, the draws as before


def test_the_training_loop_resets_through_the_curriculum():
    """At the start of a long run the curriculum draws open layouts only: the loop's resets (the
    first and every later one) go through `reset_at`; the same run without it draws zones."""

    def zones_after_a_chunk(**kw):
        cfg = tiny(scenario_ranges="default", **kw)
        init, run = trainer.make_parafoil_train(cfg, env.make_params("env1"), 512)
        state, log = run(init(jax.random.PRNGKey(0)))
        assert int(state.episodes) >= 3
        return int((np.asarray(state.env_state.params.zones)[:, 2] > 0).sum())

    assert zones_after_a_chunk(zones_curriculum=1.0) == 0  # progress ~ 1e-5 of 10**6 episodes
    assert zones_after_a_chunk() > 0
    with pytest.raises(ValueError, match="zones_curriculum needs scenario_ranges"):
        tiny(zones_curriculum=0.5)
