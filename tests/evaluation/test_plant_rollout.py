"""Shipped planners fly the 6-DOF plant through evaluation/plant_rollout.py unchanged."""

import jax
import numpy as np
import pytest

from parafoil_rl.evaluation import plant_rollout
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env, plant_env
from parafoil_rl.sim.scenario import load_scenario

# starts clear of env1's zones and edges, headings all round
STARTS = np.array([[200.0, 300.0, 0.0], [420.0, 250.0, 1.5], [150.0, 420.0, 3.0], [400.0, 200.0, 4.5]], np.float32)


@pytest.mark.slow  # about 10 s: a planner loaded and a full batch flight compiled
def test_shipped_itd3_lands_on_the_plant_within_10m():
    planner = load_planner("itd3-env1")
    params = plant_env.make_params(planner.params_for(load_scenario("env1")))
    r = plant_rollout.fly_plant(planner.apply, planner.params, params, STARTS)
    assert np.all(np.asarray(r.outcome) == env.LANDED)
    assert np.all(np.asarray(r.landing_error) < 10.0), np.asarray(r.landing_error)
    # the rollout's states are the 4-DOF faces: z ends at 0 and the time is about altitude / sink
    assert np.all(np.asarray(r.states.z[-1]) == 0.0)
    assert r.states.x.shape == (plant_env.max_steps(params) + 1, len(STARTS))


@pytest.mark.slow  # about 8 s of compiles
def test_guidance_law_flies_the_plant_and_records_what_it_flew():
    params = plant_env.make_params("env1")
    r = plant_rollout.fly_plant(guidance_policy, None, params, STARTS[:2], n_steps=20)
    alive = np.asarray(r.alive)
    assert alive[:, 0].all()  # still flying after 20 s from 500 m
    assert np.all(np.abs(np.asarray(r.actions)) <= 1.0)
    assert not np.asarray(r.overridden).any()


@pytest.mark.slow  # about 20 s: three batch flights compiled
def test_moderate_disturbance_flies_on_the_plant_and_is_the_same_for_the_same_keys():
    params = plant_env.make_params("env1", "moderate")
    keys = env.disturbance_keys(jax.random.PRNGKey(3), 2)
    a = plant_rollout.fly_plant(guidance_policy, None, params, STARTS[:2], n_steps=15, disturbance_keys=keys)
    b = plant_rollout.fly_plant(guidance_policy, None, params, STARTS[:2], n_steps=15, disturbance_keys=keys)
    calm = plant_rollout.fly_plant(guidance_policy, None, plant_env.make_params("env1"), STARTS[:2], n_steps=15)
    np.testing.assert_array_equal(np.asarray(a.states.x), np.asarray(b.states.x))
    assert np.max(np.abs(np.asarray(a.states.x) - np.asarray(calm.states.x))) > 1.0  # the wind moved it
    with pytest.raises(ValueError, match="disturbance_keys"):
        plant_rollout.fly_plant(guidance_policy, None, params, STARTS[:2], n_steps=15)


@pytest.mark.slow
def test_the_escape_family_flown_on_the_plant_labels_its_own_floor():
    """feasibility.unavoidable with plant params flies the escapes on the plant: a start at the
    area's centre is avoidable, one 1 m from an edge heading straight out is not, on either model,
    and a start that only the plant's slower roll-in loses is unavoidable on the plant alone."""
    from parafoil_rl.evaluation.feasibility import unavoidable

    params = env.make_params("env1")
    x_max = float(params.area[1])
    starts = np.asarray([[400.0, 250.0, 0.0], [x_max - 1.0, 250.0, 0.0]], np.float32)
    four = unavoidable(starts, params)
    plant = unavoidable(starts, plant_env.make_params(params))
    np.testing.assert_array_equal(four, [False, True])
    np.testing.assert_array_equal(plant, [False, True])
    # heading straight at the east edge from d m: the 4-DOF model turns at once (its circle needs
    # one radius ahead); find a distance it just makes and the plant does not
    gaps = np.arange(20.0, 30.0, 0.5, dtype=np.float32)
    line = np.stack([x_max - gaps, np.full_like(gaps, 250.0), np.zeros_like(gaps)], axis=1)
    four, plant = unavoidable(line, params), unavoidable(line, plant_env.make_params(params))
    assert np.all(plant >= four)  # the plant never escapes where the 4-DOF model cannot, here
    assert np.any(plant & ~four)  # and loses some the 4-DOF model saves
