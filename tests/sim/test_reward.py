"""Reward terms on hand-computed cases: the paper's reward and the precision reward."""

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.sim import env, reward
from parafoil_rl.sim.scenario import load_scenario

STEP = jax.jit(lambda s, a, p: env.step(None, s, jnp.float32(a), p))
DATA = Path(__file__).parents[1] / "data"


def paper_params(name="env1", **reward):
    return env.make_params(load_scenario(name).replace(reward={"kind": "paper", **reward}))


def precision_params(name="env1", **reward):
    return env.make_params(load_scenario(name).replace(reward={"kind": "precision", **reward}))


def test_r_d_sign_rewards_a_shrinking_mismatch():
    assert float(reward.shaping_reward(10.0, 5.0, 0.0, 0.0)) == pytest.approx(0.5 + 0.5)  # r_d = 0.5, r_u = 1
    assert float(reward.shaping_reward(5.0, 10.0, 0.0, 0.0)) == pytest.approx(-0.5 + 0.5)
    assert float(reward.shaping_reward(0.5, 0.9, 0.0, 0.0)) == pytest.approx(2.0 + 0.5)
    assert float(reward.shaping_reward(0.5, 1.5, 0.0, 0.0)) == pytest.approx(0.1 * (0.5 - 1.5) + 0.5)


def test_r_u_penalises_effort_and_change():
    # r_u = 1 - |0.5| - |0.5 - (-0.5)| = -0.5
    assert float(reward.shaping_reward(3.0, 3.0, 0.5, -0.5)) == pytest.approx(0.5 * -0.5)
    assert float(reward.shaping_reward(3.0, 3.0, -1.0, 1.0)) == pytest.approx(0.5 * (1 - 1 - 2))


@pytest.mark.parametrize(
    "D,expected",
    [
        (0.0, 50.0),
        (3.0, 48.5),
        (5.0, 47.5),
        (5.01, (100 - 5.01) / 4),
        (10.0, 22.5),
        (20.0, 20.0),
        (30.0, 70.0 / 6),
        (50.0, 50.0 / 6),
        (50.5, -100.0),
        (300.0, -100.0),
    ],
)
def test_terminal_tiers(D, expected):
    assert float(reward.terminal_reward(D, 100.0, -100.0)) == pytest.approx(expected, rel=1e-6)


def test_glide_mismatch_by_hand():
    # 370 m / 3.7 m/s = 100 s of glide at 7.5 m/s = 750 m; the target is 500 m away
    m = reward.glide_mismatch(0.0, 0.0, 370.0, jnp.asarray([300.0, 400.0]), jnp.zeros(2), 7.5, 3.7, False)
    assert float(m) == pytest.approx(250.0, abs=1e-3)


def test_wind_aware_glide_speed():
    target, wind = jnp.asarray([400.0, 0.0]), jnp.asarray([-2.0, -1.0])
    g = reward.glide_speed(0.0, 0.0, target, wind, 7.5, True)
    assert float(g) == pytest.approx(math.sqrt(7.5**2 - 1.0) - 2.0, rel=1e-6)
    assert float(reward.glide_speed(0.0, 0.0, target, wind, 7.5, False)) == 7.5


def _d(x, y, z):
    return abs(z / 3.7 * 7.5 - math.hypot(400 - x, 400 - y))


def test_step_reward_matches_hand_computation():
    params = env.make_params("env1")
    s = env.state_at(250.0, 250.0, 0.0, params)._replace(prev_action=jnp.float32(0.2))
    _, s2, r, _, _ = STEP(s, 0.0, params)
    expected = 0.1 * (_d(250, 250, 500) - _d(257.5, 250, 500 - 3.7)) + 0.5 * (1 - 0 - 0.2)
    assert float(r) == pytest.approx(expected, abs=1e-3)
    assert float(s2.x) == pytest.approx(257.5, abs=1e-4)


def test_crash_reward_replaces_the_step_reward():
    params = env.make_params("env1")
    s = env.state_at(498.0, 250.0, 0.0, params)
    _, s2, r, done, _ = STEP(s, 0.0, params)
    assert bool(done) and int(s2.outcome) == env.OUT_OF_AREA
    assert float(r) == -100.0
    # inside a no-fly zone's reach
    s = env.state_at(300.0, 153.0, -math.pi / 2, params)
    _, s2, r, done, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.NO_FLY_ZONE and float(r) == -100.0


def test_terminal_reward_is_added_to_the_last_step():
    params = paper_params()
    # 1.85 m up: half a step; flying straight east from 3.75 m west of the target lands on it
    s = env.state_at(396.25, 400.0, 0.0, params)._replace(z=jnp.float32(1.85))
    _, s2, r, done, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.LANDED and float(s2.landing_error) == pytest.approx(0.0, abs=1e-3)
    d0, d1 = _d(396.25, 400, 1.85), _d(400, 400, 0.0)
    shaping = (2.0 if (d0 < 1 and d1 < 1) else 0.1 * (d0 - d1)) + 0.5
    assert float(r) == pytest.approx(shaping + 50.0, abs=1e-3)


def test_far_landing_gets_M():
    params = paper_params()
    s = env.state_at(100.0, 400.0, 0.0, params)._replace(z=jnp.float32(1.0))
    _, s2, r, _, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.LANDED and float(s2.landing_error) > 50
    assert float(r) < -99.0 and float(r) > -100.0 - 5.0  # shaping + M


def test_K_and_M_configurable():
    from parafoil_rl.sim.scenario import load_scenario

    sc = load_scenario("env1").replace(reward={"K": 200.0, "M": -300.0, "wind_aware": False, "kind": "paper"})
    params = env.make_params(sc)
    s = env.state_at(498.0, 250.0, 0.0, params)
    assert float(STEP(s, 0.0, params)[2]) == -300.0


# ---------------------------------------------------------------------------------------------
# The paper's reward is unchanged, bit for bit


@pytest.mark.slow
@pytest.mark.parametrize("name", ["env1", "env2"])
def test_paper_reward_unchanged_since_before_the_precision_reward(name):
    """Rewards of 64 random flights recorded with the code before the precision reward existed."""
    ref = np.load(DATA / "paper_rewards.npz")
    params = paper_params(name)
    keys = jax.random.split(jax.random.PRNGKey(11), 64)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    step = jax.jit(jax.vmap(lambda s, a: env.step(None, s, a, params)))
    rewards = []
    for a in ref[name + "_actions"]:
        _, states, r, _, _ = step(states, jnp.asarray(a))
        rewards.append(np.asarray(r))
    # Identical to float32 rounding: since the step checks for non-finite actions and states,
    # XLA fuses it differently and 6% of these rewards differ in the last bits (max 6.2e-6).
    np.testing.assert_allclose(np.stack(rewards), ref[name], rtol=0, atol=2e-5)


# ---------------------------------------------------------------------------------------------
# The precision reward


def test_precision_terminal_by_hand():
    # D = 0: K/2 + W = 50 + 100; D = 5 (scale 5): 50 - 5 + 100 / e; D = 200: the line is floored at M
    assert float(reward.precision_terminal_reward(0.0, 100.0, -100.0, 5.0, 100.0)) == pytest.approx(150.0)
    assert float(reward.precision_terminal_reward(5.0, 100.0, -100.0, 5.0, 100.0)) == pytest.approx(45 + 100 / math.e)
    assert float(reward.precision_terminal_reward(200.0, 100.0, -100.0, 5.0, 100.0)) == pytest.approx(
        -100.0 + 100 * math.exp(-40), abs=1e-6
    )


def test_precision_terminal_falls_strictly_down_to_zero():
    D = jnp.linspace(0.0, 149.0, 3000)
    r = np.asarray(reward.precision_terminal_reward(D, 100.0, -100.0, 5.0, 100.0))
    assert np.all(np.diff(r) < 0)
    # near the target it pays W/s + K/100 = 21 per metre: far more than a full-rate correcting turn costs
    slope = (r[0] - r[1]) / float(D[1] - D[0])
    assert slope == pytest.approx(21.0, rel=0.01)
    assert slope > 10 * 0.5 * 3  # r_u's worst step is 0.5 * (1 - 1 - 2) = -1.5 against 0.5


def test_precision_landing_step_by_hand():
    params = precision_params()
    s = env.state_at(396.25, 400.0, 0.0, params)._replace(z=jnp.float32(1.85))
    _, s2, r, _, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.LANDED
    d0, d1 = _d(396.25, 400, 1.85), _d(400, 400, 0.0)
    shaping = (2.0 if (d0 < 1 and d1 < 1) else 0.1 * (d0 - d1)) + 0.5
    D = float(s2.landing_error)
    assert float(r) == pytest.approx(shaping + 50.0 - D + 100.0 * math.exp(-D / 5.0), abs=1e-3)


def test_precision_crash_penalty_holds():
    params = precision_params(clearance_weight=5.0)
    s = env.state_at(498.0, 250.0, 0.0, params)
    _, s2, r, done, _ = STEP(s, 0.0, params)
    assert bool(done) and int(s2.outcome) == env.OUT_OF_AREA and float(r) == -100.0
    s = env.state_at(300.0, 153.0, -math.pi / 2, params)
    _, s2, r, _, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.NO_FLY_ZONE and float(r) == -100.0


def test_clearance_term_is_the_potential_difference():
    """Flying south toward zone (300, 100, r 50) from 75 m north of its centre: the step reward is
    the paper's shaping plus gamma Phi(s') - Phi(s), Phi = -w sum relu(1 - c / m)^2."""
    w, m, g = 5.0, 30.0, 0.99
    with_term = precision_params(clearance_weight=w, clearance_margin=m, shaping_gamma=g)
    without = precision_params(clearance_weight=0.0)
    s = env.state_at(300.0, 175.0, -math.pi / 2, with_term)
    _, s1, r1, _, _ = STEP(s, 0.0, with_term)
    _, _, r0, _, _ = STEP(s, 0.0, without)

    def phi(y):  # only the zone is within the margin; x = 300 keeps the edges 200+ m away
        return -w * max(1 - (y - 100.0 - 50.0) / m, 0.0) ** 2

    assert float(s1.y) == pytest.approx(175.0 - 7.5, abs=1e-4)
    assert float(r1) - float(r0) == pytest.approx(g * phi(float(s1.y)) - phi(175.0), abs=1e-4)
    assert float(r1) < float(r0)  # closing on the zone costs


def test_paper_kind_ignores_the_precision_fields():
    a = paper_params(clearance_weight=7.0, precision_weight=3.0)
    b = paper_params()
    s = env.state_at(300.0, 175.0, -math.pi / 2, a)
    assert float(STEP(s, 0.3, a)[2]) == float(STEP(s, 0.3, b)[2])


def test_wind_aware_mismatch_under_vmap_matches_float64():
    """The mismatch is written per component (no stacked (x, y) pairs); under `vmap` and `jit`,
    with wind, it stays within float32 rounding of the same formula in float64."""
    rng = np.random.default_rng(4)
    x, y = rng.uniform(0, 500, 500).astype(np.float32), rng.uniform(0, 500, 500).astype(np.float32)
    z = rng.uniform(1, 500, 500).astype(np.float32)
    target, wind = np.asarray([300.0, 400.0], np.float32), np.asarray([-2.0, 1.5], np.float32)
    fast = jax.jit(jax.vmap(lambda x, y, z: reward.glide_mismatch(x, y, z, target, wind, 7.5, 3.7, True)))(x, y, z)
    dx, dy = target[0] - x.astype(np.float64), target[1] - y.astype(np.float64)
    dist = np.hypot(dx, dy)
    w_par = (wind[0] * dx + wind[1] * dy) / dist
    ground = np.sqrt(7.5**2 - (wind @ wind - w_par**2)) + w_par
    np.testing.assert_allclose(np.asarray(fast), z / 3.7 * ground - dist, atol=2e-3)
    assert np.abs(np.asarray(fast) - (z / 3.7 * 7.5 - dist)).max() > 10  # the wind term is in it


def test_clearance_potential_sums_like_jnp_sum():
    rng = np.random.default_rng(5)
    terms = [jnp.asarray(rng.uniform(-5, 40, 1000).astype(np.float32)) for _ in range(8)]
    ours = jax.jit(lambda t: reward.clearance_potential(t, 25.0, 3.0))(terms)
    stacked = jnp.stack(terms, axis=-1)
    ref = jax.jit(lambda c: -3.0 * jnp.sum(jnp.maximum(1.0 - c / 25.0, 0.0) ** 2, axis=-1))(stacked)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(ref), rtol=2e-6)  # XLA's FMAs: not bit for bit
    assert np.count_nonzero(np.asarray(ours)) > 100
