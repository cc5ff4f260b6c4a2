"""The shield under a disturbance (evaluation/shield.py, robust; evaluation/belief.py)."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.evaluation import belief, feasibility, metrics, rollout, shield
from parafoil_rl.planners.adversarial import zone_seeking_policy
from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env

REFERENCE = Path(__file__).parents[1] / "data" / "shield_reference.npz"
P1 = env.make_params("env1")
M1 = env.with_disturbance(P1, "moderate")


@pytest.mark.parametrize("name", ["env1", "env2"])
def test_no_disturbance_decides_as_the_shield_before_the_robust_one(name):
    """Bit for bit: the decisions (action and override flag) of the shield as it was before the
    robust shield was added, recorded on 1500 random states and actions per scenario."""
    ref = np.load(REFERENCE)
    p = env.make_params(name)
    st = rollout.starts_to_states(ref[f"{name}_starts"], p)._replace(z=jnp.asarray(ref[f"{name}_z"]))
    act, over = jax.jit(lambda s, a: shield.shield_batch(s, a, p, shield.config_for(p)))(st, ref[f"{name}_actions"])
    assert np.array_equal(np.asarray(act), ref[f"{name}_shielded"])
    assert np.array_equal(np.asarray(over), ref[f"{name}_overridden"])
    assert ref[f"{name}_overridden"].mean() > 0.02  # the reference exercises the overrides


@pytest.mark.slow
def test_one_vehicle_decides_as_the_reference_in_wind():
    """The single decision (shield_action: what `plan` and a batch of one fly) on env2's wind
    (the closed-form trochoid circles) gives the reference's decisions bit for bit, on its
    overridden states and as many others."""
    ref = np.load(REFERENCE)
    p = env.make_params("env2")
    over = ref["env2_overridden"]
    pick = np.concatenate([np.flatnonzero(over), np.flatnonzero(~over)[: int(over.sum())]])
    st = rollout.starts_to_states(ref["env2_starts"][pick], p)._replace(z=jnp.asarray(ref["env2_z"][pick]))
    cfg = shield.config_for(p)
    one = lambda x: shield.shield_action(x[0], x[1], p, cfg)  # noqa: E731
    act, flag = jax.jit(lambda s, a: jax.lax.map(one, (s, a)))(st, jnp.asarray(ref["env2_actions"][pick]))
    assert np.array_equal(np.asarray(act), ref["env2_shielded"][pick])
    assert np.array_equal(np.asarray(flag), over[pick]) and over[pick].sum() > 10


def _disturbed_states(n, seed, params=M1):
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(seed), n, params))
    st = rollout.starts_to_states(starts, params, env.disturbance_keys(jax.random.PRNGKey(seed + 1), n))
    z = np.random.default_rng(seed).uniform(5.0, float(params.altitude), n).astype(np.float32)
    return st._replace(z=jnp.asarray(z))


def test_the_truth_is_never_read():
    """Another true wind, gust and vehicle (the hidden draw) with the same estimate: the same
    decision, action and override flag, on 300 states where the shield overrides some."""
    st = _disturbed_states(300, 3)
    cfg = shield.config_for(M1)
    actions = jnp.asarray(np.random.default_rng(3).uniform(-1, 1, 300).astype(np.float32))
    decide = jax.jit(lambda s, a: shield.shield_batch(s, a, M1, cfg))
    a1, o1 = decide(st, actions)
    d = st.disturbance
    other = d._replace(
        wind_bias=d.wind_bias + 3.0,
        gust=-d.gust,
        airspeed_scale=d.airspeed_scale * 1.1,
        yaw_rate_bias=d.yaw_rate_bias + 0.05,
    )
    a2, o2 = decide(st._replace(disturbance=other), actions)
    assert np.array_equal(np.asarray(a1), np.asarray(a2)) and np.array_equal(np.asarray(o1), np.asarray(o2))
    assert np.asarray(o1).any()
    # ... while the estimate is read: another estimated wind changes some decisions
    est = st.estimate._replace(wind=st.estimate.wind + jnp.asarray([2.0, 0.0]))
    a3, _ = decide(st._replace(estimate=est), actions)
    assert not np.array_equal(np.asarray(a1), np.asarray(a3))


def test_single_decision_matches_batch_under_a_disturbance():
    st = _disturbed_states(40, 8)
    cfg = shield.config_for(M1)
    actions = np.random.default_rng(8).uniform(-1, 1, 40).astype(np.float32)
    batch = jax.jit(lambda s, a: shield.shield_batch(s, a, M1, cfg))(st, jnp.asarray(actions))
    one = jax.jit(lambda s, a: shield.shield_action(s, a, M1, cfg))
    for i in range(40):
        a, o = one(jax.tree_util.tree_map(lambda x, i=i: x[i], st), actions[i])
        assert float(a) == float(batch[0][i]) and bool(o) == bool(batch[1][i])


def test_the_tube_grows_with_the_look_ahead_and_with_the_level():
    cfg = shield.config_for(M1)
    st = _disturbed_states(1, 4)
    one = jax.tree_util.tree_map(lambda x: x[0], st)
    tubes = []
    for level in ("moderate", "strong"):
        p = env.with_disturbance(P1, level)
        s, q = belief.believe(one, p)
        tubes.append(np.asarray(belief.tube_for(s, q, belief.uncertainty_for(p, cfg.confidence), 56, 1).table))
    for t in tubes:
        assert t[0] == 0.0 and np.all(np.diff(t) >= 0) and t[17] > 5.0
    assert np.all(tubes[1][1:] > tubes[0][1:])


def test_believed_model_is_nominal_with_the_estimate():
    st = jax.tree_util.tree_map(lambda x: x[0], _disturbed_states(1, 5))
    s, q = belief.believe(st, M1)
    assert s.disturbance is None and s.estimate is None and q.disturbance is None
    assert np.array_equal(np.asarray(q.wind), np.asarray(st.estimate.wind))
    assert float(q.vehicle.sink_rate) < float(M1.vehicle.sink_rate)  # the slowest the model allows


def test_estimator_learns_the_yaw_rate_bias():
    p = env.with_disturbance(P1, disturbance_model.Disturbance(name="yaw", yaw_rate_bias_std=0.05))
    s = rollout.starts_to_states(
        np.asarray([[250.0, 250.0, 0.0]], np.float32), p, env.disturbance_keys(jax.random.PRNGKey(1), 1)
    )
    s = jax.tree_util.tree_map(lambda x: x[0], s)
    truth = float(s.disturbance.yaw_rate_bias)
    assert abs(truth) > 0.005
    step = jax.jit(lambda s, a: env.step(None, s, a, p)[1])
    for i in range(30):
        s = step(s, jnp.float32(0.3 * np.sin(i / 3.0)))
    assert float(s.estimate.yaw_rate_bias) == pytest.approx(truth, abs=0.01 * abs(truth))


@pytest.mark.slow
def test_zone_seeking_adversary_under_moderate_never_crashes_from_robustly_avoidable_starts():
    """1000 starts under `moderate`: the zone-seeking policy crashes often on its own; shielded,
    from the starts whose believed state has an escape within the tube, it crashes rarely. Not
    never: the guarantee holds only while the truth stays in the tube (docs/shield.md); measured
    at p = 0.5: 23 crashes from 770 such starts (3.0%), against 100% of its flights crashing alone."""
    n = 1000
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(2027), n, P1))
    keys = env.disturbance_keys(jax.random.PRNGKey(2028), n)
    labels = feasibility.unavoidable(starts, P1)
    free = rollout.to_numpy(rollout.fly(zone_seeking_policy, None, M1, starts, disturbance_keys=keys))
    r = rollout.to_numpy(rollout.fly(zone_seeking_policy, None, M1, starts, shield=True, disturbance_keys=keys))
    cfg = shield.config_for(M1)
    st0 = rollout.starts_to_states(starts, M1, keys)

    def robustly_avoidable(s):
        b, q, t = shield._belief(s, M1, cfg)
        return shield.admissible(b, q, cfg, t)

    ok = np.asarray(jax.jit(jax.vmap(robustly_avoidable))(st0))
    m_free = metrics.summarize(free.outcome, free.landing_error, labels)
    assert m_free["avoidable_crash_rate"] > 0.05
    crashed = (r.outcome != env.LANDED) & ok
    assert ok.mean() > 0.7 and crashed.sum() <= 0.05 * ok.sum(), f"{crashed.sum()} crashes from {ok.sum()} starts"


@pytest.mark.slow
def test_gymnasium_wrappers_shield_under_a_disturbance():
    """The single and the vector env under `moderate`: heading east at zone 0, the shield turns
    away where flying straight crashes."""
    import gymnasium as gym

    from parafoil_rl.sim.gym_env import make_vec_env
    from parafoil_rl.wrappers import Shield, VectorShield

    e = Shield(gym.make("parafoil_rl/Env1-v0", disturbance="moderate"))
    e.reset(seed=0, options={"start": (20.0, 200.0, 0.0)})
    overrides, term, info = 0, False, {}
    while not term:
        _, _, term, _, info = e.step(np.array([0.0], np.float32))
        overrides += info["shield_overridden"]
    assert overrides > 0 and info["outcome"] in ("landed", "no_fly_zone", "out_of_area")
    v = VectorShield(make_vec_env(4, "env1", disturbance="moderate"))
    v.reset(seed=1, options={"start": np.array([[20.0, 200.0, 0.0]] * 4)})
    _, _, _, _, info = v.step(np.zeros((4, 1), np.float32))
    for _ in range(12):
        _, _, term, _, info = v.step(np.zeros((4, 1), np.float32))
    assert v.overrides > 0 and info["shield_overridden"].shape == (4,)
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((3, 1), np.float32))


@pytest.mark.slow
def test_shield_with_disturbance_end_to_end_in_evaluate_and_plan(tmp_path):
    import json
    import subprocess
    import sys

    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "parafoil_rl.app.cli", *args], capture_output=True, text=True, timeout=600
        )

    out = tmp_path / "eval.json"
    r = cli("evaluate", "--scenario", "env1", "--tests", "12", "--disturbance", "moderate", "--json", str(out))
    assert r.returncode == 0, r.stderr
    ev = json.loads(out.read_text())
    assert ev["shield"] is True and ev["disturbance"]["name"] == "moderate"
    r = cli(
        "plan",
        "--scenario",
        "env1",
        "--start",
        "30",
        "200",
        "--heading",
        "0",
        "--disturbance",
        "moderate",
        "--out",
        str(tmp_path / "plan"),
    )
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "plan" / "trajectory.json").read_text())
    assert res["shield"] is True
