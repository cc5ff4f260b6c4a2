"""Model-predictive control (planners/mpc.py): the OCP replanned in flight from the estimates."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from parafoil_rl.planners import mpc
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def low():
    """env1 from 120 m: 33 steps, so a flight replans a dozen times in seconds."""
    return load_scenario("env1").replace(altitude=120.0)


def test_mpc_lands_on_the_target_in_calm_air(low):
    f = mpc.fly(env.make_params(low), (330.0, 330.0, 0.5), replan_every=5)
    assert f.outcome == env.LANDED and f.landing_error < 0.5
    assert f.solves == 7 and f.failed_solves == 0 and f.decisions == 33


def test_open_loop_ocp_misses_what_mpc_corrects_under_an_unknown_wind(low):
    """A 2 m/s unknown wind bias: the one plan flown open loop drifts with it, the replanned one lands."""
    p = env.make_params(low, "moderate")
    key = jax.random.PRNGKey(0)
    s = env.state_at(330.0, 330.0, 0.5, p, key)
    bias = np.asarray(s.disturbance.wind_bias)
    open_loop = mpc.fly(p, (330.0, 330.0, 0.5), key, replan_every=None)
    closed = mpc.fly(p, (330.0, 330.0, 0.5), key, replan_every=2)
    assert closed.outcome == env.LANDED and closed.landing_error < 5.0
    assert open_loop.solves == 1
    if np.linalg.norm(bias) > 0.5:  # the draw of this key (checked, not assumed)
        assert not open_loop.outcome == env.LANDED or open_loop.landing_error > closed.landing_error


def test_mpc_plans_with_the_estimate_not_the_truth(low):
    p = env.make_params(low, "strong")
    s = env.state_at(330.0, 330.0, 0.5, p, jax.random.PRNGKey(1))
    belief = mpc._belief_params(p, s)
    hidden = s._replace(disturbance=s.disturbance._replace(wind_bias=s.disturbance.wind_bias + 5.0))
    again = mpc._belief_params(p, hidden)
    np.testing.assert_array_equal(np.asarray(belief.wind), np.asarray(again.wind))
    np.testing.assert_array_equal(np.asarray(belief.wind), np.asarray(s.estimate.wind))
    assert belief.disturbance is None


def test_mpc_on_the_plant_flies_the_plant_from_its_own_state(low):
    """On the 6-DOF plant the MPC's actions go through the plant: replaying them with
    plant_env.step retraces its flight, which the 4-DOF model's replay does not."""
    from parafoil_rl.sim import plant_env

    p = env.make_params(low)
    f = mpc.fly(p, (330.0, 330.0, 0.5), replan_every=5, plant="6dof")
    assert f.outcome == env.LANDED and f.landing_error < 10.0  # 7.0 m: the plant is not what it plans with
    rows = np.asarray(f.trajectory)
    pp = plant_env.make_params(p)
    step4, step6 = jax.jit(env.step), jax.jit(plant_env.step)
    s6, s4 = plant_env.state_at(330.0, 330.0, 0.5, pp), env.state_at(330.0, 330.0, 0.5, p)
    for a in rows[:-1, 5]:
        s6 = step6(None, s6, np.float32(a), pp)[1]
        s4 = step4(None, s4, np.float32(a), p)[1]
    end = rows[-1, 1:3]
    np.testing.assert_allclose([float(s6.flight.x), float(s6.flight.y)], end, atol=1e-3)
    assert np.hypot(float(s4.x) - end[0], float(s4.y) - end[1]) > 0.1  # the plant is not the 4-DOF model
    with pytest.raises(ValueError, match="plant must be"):
        mpc.fly(p, (330.0, 330.0, 0.5), plant="7dof")
