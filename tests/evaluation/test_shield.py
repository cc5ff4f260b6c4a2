"""The safety shield (evaluation/shield.py): soundness, no invented escapes, no needless changes."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.evaluation import feasibility, metrics, rollout, shield
from parafoil_rl.planners.adversarial import random_policy, zone_seeking_policy
from parafoil_rl.sim import env

P1 = env.make_params("env1")
CFG1 = shield.config_for(P1)


def _states(n, seed, params=P1):
    """Random flying states: uniform position outside the zones, heading, altitude in [5, z0]."""
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(seed), n, params))
    z = np.random.default_rng(seed).uniform(5.0, float(params.altitude), n).astype(np.float32)
    st = rollout.starts_to_states(starts, params)
    return st._replace(z=jnp.asarray(z))


_admissible = jax.jit(jax.vmap(lambda s: jnp.any(shield.escapes(s, P1, CFG1)[0])))
_batch = jax.jit(lambda s, a: shield.shield_batch(s, a, P1, CFG1))
_step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))


@pytest.mark.slow
def test_inductive_step_holds_on_10000_states_against_adversaries():
    """The soundness argument's step: from a state with an escape, whatever the planner asks,
    the shielded successor has not crashed and still has an escape (10,000 random states)."""
    st = _states(10_000, seed=31)
    ok = np.asarray(_admissible(st))
    assert ok.mean() > 0.9  # most random states have an escape; the rest are not tested
    st = jax.tree_util.tree_map(lambda a: a[np.flatnonzero(ok)], st)
    obs = jax.vmap(env.observation, in_axes=(0, None))(st, P1)
    n = st.x.shape[0]
    for actions in (
        jax.vmap(zone_seeking_policy, in_axes=(None, 0))(None, obs),
        jax.random.uniform(jax.random.PRNGKey(2), (n,), minval=-1.0, maxval=1.0),
    ):
        flown, over = _batch(st, actions)
        _, nxt, _, _, _ = _step(None, st, flown, P1)
        crashed = (np.asarray(nxt.outcome) == env.NO_FLY_ZONE) | (np.asarray(nxt.outcome) == env.OUT_OF_AREA)
        assert not crashed.any()
        assert np.asarray(_admissible(nxt)).all()
        over = np.asarray(over)
        assert 0 < over.sum() < n  # the adversary is overridden sometimes, not always
        same = ~over
        assert np.array_equal(np.asarray(flown)[same], np.asarray(actions)[same])  # kept actions untouched


@pytest.mark.slow
@pytest.mark.parametrize("policy,pp", [(zone_seeking_policy, None), (random_policy, jax.random.PRNGKey(5))])
def test_shielded_adversary_never_crashes_from_avoidable_starts(policy, pp):
    """Whole flights (the inductive test above covers 10,000 states; flights are dearer)."""
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(77), 300, P1))
    labels = feasibility.unavoidable(starts, P1)
    free = rollout.to_numpy(rollout.fly(policy, pp, P1, starts))
    r = rollout.to_numpy(rollout.fly(policy, pp, P1, starts, shield=True))
    m_free = metrics.summarize(free.outcome, free.landing_error, labels)
    m = metrics.summarize(r.outcome, r.landing_error, labels)
    assert m_free["avoidable_crash_rate"] > 0.05  # the adversary crashes on its own
    assert m["avoidable_crash_rate"] == 0.0
    assert r.overridden.any()


def constant_policy(c, obs):
    """The action c whatever the observation (module level: one compile for every c)."""
    del obs
    return jnp.float32(c)


WEST_EDGE = (21.0, 300.0, math.pi / 2)  # near the west edge, heading north
OPEN_AIR = [(400.0, 300.0, 0.0), (420.0, 250.0, 1.0)]  # left circles from here touch nothing
AT_ZONE = (100.0, 146.0, math.pi / 2)  # 4 m from zone 0, heading at its centre


def _fly_const(c, starts, shielded):
    return rollout.to_numpy(rollout.fly(constant_policy, jnp.float32(c), P1, np.asarray(starts, np.float32), shielded))


@pytest.mark.slow
def test_start_that_escapes_only_turning_right():
    """Near the west edge heading north: the left circle leaves the area, the right one does not.
    A planner that always turns left crashes alone and lands shielded."""
    s0 = env.state_at(*WEST_EDGE, P1)
    assert not bool(shield._circle_clear(s0, 1.0, P1)) and bool(shield._circle_clear(s0, -1.0, P1))
    assert not feasibility.unavoidable(np.asarray([WEST_EDGE]), P1)[0]
    starts = [WEST_EDGE, *OPEN_AIR]
    alone, shielded = _fly_const(1.0, starts, False), _fly_const(1.0, starts, True)
    assert alone.outcome[0] == env.OUT_OF_AREA
    assert shielded.outcome[0] == env.LANDED
    flown = shielded.actions[shielded.overridden[:, 0], 0]
    assert flown.size and (flown < 1.0).all()


def test_flights_without_override_are_bit_identical():
    """A planner far from every zone and edge (a left circle in open air) is never touched."""
    starts = [WEST_EDGE, *OPEN_AIR]
    a, b = _fly_const(1.0, starts, False), _fly_const(1.0, starts, True)
    assert not b.overridden[:, 1:].any()
    for x, y in zip(jax.tree_util.tree_leaves(a.states), jax.tree_util.tree_leaves(b.states)):
        np.testing.assert_array_equal(x[:, 1:], y[:, 1:])
    np.testing.assert_array_equal(a.actions[:, 1:], b.actions[:, 1:])


def test_unavoidable_start_still_crashes_and_is_reported_unavoidable():
    starts = [AT_ZONE, *OPEN_AIR]
    labels = feasibility.unavoidable(np.asarray(starts, np.float32), P1)
    assert labels.tolist() == [True, False, False]
    r = _fly_const(0.0, starts, True)
    assert r.outcome[0] == env.NO_FLY_ZONE
    m = metrics.summarize(r.outcome[:1], r.landing_error[:1], labels[:1])
    assert m["unavoidable_crash_rate"] == 1.0 and m["avoidable_crash_rate"] == 0.0


@pytest.mark.slow
def test_single_decision_matches_batch():
    st = _states(64, seed=4)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (64,), minval=-1.0, maxval=1.0)
    flown, over = _batch(st, actions)
    one = jax.jit(lambda s, a: shield.shield_action(s, a, P1, CFG1))
    for i in range(0, 64, 8):
        s = jax.tree_util.tree_map(lambda x: x[i], st)
        f1, o1 = one(s, actions[i])
        assert float(f1) == float(flown[i]) and bool(o1) == bool(over[i])


@pytest.mark.slow
def test_gymnasium_wrapper_overrides_a_straight_line_into_a_zone():
    from parafoil_rl.wrappers import Shield

    e = Shield(gym.make("parafoil_rl/Env1-v0"))
    e.reset(seed=0, options={"start": (20.0, 200.0, 0.0)})  # heading east at zone 0
    overrides, info, term = 0, {}, False
    while not term:
        _, _, term, _, info = e.step(np.array([0.0], np.float32))
        overrides += info["shield_overridden"]
    assert info["outcome"] == "landed" and overrides > 0
    with pytest.raises(TypeError, match="parafoil_rl env"):
        Shield(gym.make("CartPole-v1"))


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "parafoil_rl.app.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
def test_plan_shield_refused_with_ocp(tmp_path):
    r = _cli("plan", "--start", "150", "150", "--planner", "ocp", "--shield", "--out", str(tmp_path))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--shield" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_plan_and_evaluate_with_shield_end_to_end(tmp_path):
    r = _cli("plan", "--scenario", "env1", "--start", "30", "200", "--heading", "0", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "trajectory.json").read_text())
    assert res["shield"] is True and res["columns"][-1] == "overridden"
    col = [row[-1] for row in res["trajectory"]]
    assert col[-1] is None and set(col[:-1]) <= {0.0, 1.0}
    assert (tmp_path / "trajectory.csv").read_text().splitlines()[0].endswith(",overridden")
    out = tmp_path / "eval.json"
    r = _cli("evaluate", "--scenario", "env1", "--tests", "16", "--seed", "5", "--shield", "--json", str(out))
    assert r.returncode == 0, r.stderr
    ev = json.loads(out.read_text())
    assert ev["shield"] is True and 0.0 <= ev["shield_override_rate"] <= 1.0
    assert 0 < ev["decision_time_us"] <= ev["decision_time_p99_us"] and ev["timed_decisions"] >= 100
