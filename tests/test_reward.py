"""Reward terms on hand-computed cases (SPEC section 3)."""

import math

import jax
import jax.numpy as jnp
import pytest

from parafoil_rl.sim import env
from parafoil_rl.sim import reward as Rw

STEP = jax.jit(lambda s, a, p: env.step(None, s, jnp.float32(a), p))


def test_r_d_sign_rewards_a_shrinking_mismatch():
    assert float(Rw.shaping_reward(10.0, 5.0, 0.0, 0.0)) == pytest.approx(0.5 + 0.5)  # r_d = 0.5, r_u = 1
    assert float(Rw.shaping_reward(5.0, 10.0, 0.0, 0.0)) == pytest.approx(-0.5 + 0.5)
    assert float(Rw.shaping_reward(0.5, 0.9, 0.0, 0.0)) == pytest.approx(2.0 + 0.5)
    assert float(Rw.shaping_reward(0.5, 1.5, 0.0, 0.0)) == pytest.approx(0.1 * (0.5 - 1.5) + 0.5)


def test_r_u_penalises_effort_and_change():
    # r_u = 1 - |0.5| - |0.5 - (-0.5)| = -0.5
    assert float(Rw.shaping_reward(3.0, 3.0, 0.5, -0.5)) == pytest.approx(0.5 * -0.5)
    assert float(Rw.shaping_reward(3.0, 3.0, -1.0, 1.0)) == pytest.approx(0.5 * (1 - 1 - 2))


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
    assert float(Rw.terminal_reward(D, 100.0, -100.0)) == pytest.approx(expected, rel=1e-6)


def test_glide_mismatch_by_hand():
    # 370 m / 3.7 m/s = 100 s of glide at 7.5 m/s = 750 m; the target is 500 m away
    m = Rw.glide_mismatch(0.0, 0.0, 370.0, jnp.asarray([300.0, 400.0]), jnp.zeros(2), 7.5, 3.7, False)
    assert float(m) == pytest.approx(250.0, abs=1e-3)


def test_wind_aware_glide_speed():
    target, wind = jnp.asarray([400.0, 0.0]), jnp.asarray([-2.0, -1.0])
    g = Rw.glide_speed(0.0, 0.0, target, wind, 7.5, True)
    assert float(g) == pytest.approx(math.sqrt(7.5**2 - 1.0) - 2.0, rel=1e-6)
    assert float(Rw.glide_speed(0.0, 0.0, target, wind, 7.5, False)) == 7.5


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
    params = env.make_params("env1")
    # 1.85 m up: half a step; flying straight east from 3.75 m west of the target lands on it
    s = env.state_at(396.25, 400.0, 0.0, params)._replace(z=jnp.float32(1.85))
    _, s2, r, done, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.LANDED and float(s2.landing_error) == pytest.approx(0.0, abs=1e-3)
    d0, d1 = _d(396.25, 400, 1.85), _d(400, 400, 0.0)
    shaping = (2.0 if (d0 < 1 and d1 < 1) else 0.1 * (d0 - d1)) + 0.5
    assert float(r) == pytest.approx(shaping + 50.0, abs=1e-3)


def test_far_landing_gets_M():
    params = env.make_params("env1")
    s = env.state_at(100.0, 400.0, 0.0, params)._replace(z=jnp.float32(1.0))
    _, s2, r, _, _ = STEP(s, 0.0, params)
    assert int(s2.outcome) == env.LANDED and float(s2.landing_error) > 50
    assert float(r) < -99.0 and float(r) > -100.0 - 5.0  # shaping + M


def test_K_and_M_configurable():
    from parafoil_rl.sim.scenario import load_scenario

    sc = load_scenario("env1").replace(reward={"K": 200.0, "M": -300.0, "wind_aware": False})
    params = env.make_params(sc)
    s = env.state_at(498.0, 250.0, 0.0, params)
    assert float(STEP(s, 0.0, params)[2]) == -300.0
