"""The functional environment: starts, crash check along the whole segment, observation, purity."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.evaluation import rollout
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario

P1 = env.make_params("env1")


_STEP = jax.jit(lambda s, a, p: env.step(None, s, a, p))


def one_step(state, action, params):
    return _STEP(state, jnp.float32(action), params)


def test_random_starts_are_in_the_area_outside_zones_and_reproducible():
    st = np.asarray(rollout.random_starts(jax.random.PRNGKey(0), 1000, P1))
    assert np.all((st[:, :2] >= 0) & (st[:, :2] <= 500))
    assert np.all((st[:, 2] >= 0) & (st[:, 2] < 2 * np.pi))
    for zx, zy, r in np.asarray(P1.zones):
        if r > 0:
            assert np.all(np.hypot(st[:, 0] - zx, st[:, 1] - zy) >= r)
    again = np.asarray(rollout.random_starts(jax.random.PRNGKey(0), 1000, P1))
    np.testing.assert_array_equal(st, again)
    obs, s = jax.jit(env.reset)(jax.random.PRNGKey(4), P1)
    assert obs.shape == (env.OBS_SIZE,) and float(s.z) == 500.0


def test_chord_between_endpoints_clipping_a_zone_is_a_crash():
    # a 1 m zone centred 0.5 m off the middle of a straight 7.5 m step: both end points are
    # 3.78 m away (outside), the segment passes at 0.5 m (inside)
    sc = load_scenario("env1").replace(zones=[{"x": 103.75, "y": 100.5, "radius": 1.0}])
    params = env.make_params(sc)
    s = env.state_at(100.0, 100.0, 0.0, params)
    _, s2, r, done, _ = one_step(s, 0.0, params)
    assert math.hypot(float(s2.x) - 103.75, float(s2.y) - 100.5) > 1.0
    assert bool(done) and int(s2.outcome) == env.NO_FLY_ZONE and float(r) == float(params.M)
    # the same step 2 m further north misses
    _, s3, _, done3, _ = one_step(env.state_at(100.0, 102.0, 0.0, params), 0.0, params)
    assert not bool(done3)


def test_arc_bulge_clipping_a_zone_is_a_crash():
    # a full-rate left turn: the arc's midpoint bulges 0.35 m past the chord between the step's
    # end points; a 0.3 m zone on the arc's midpoint is missed by that chord but hit by the arc
    R_, theta = 20.0, 0.375
    mid = (100.0 + R_ * math.sin(theta / 2), 100.0 + R_ * (1 - math.cos(theta / 2)))
    sc = load_scenario("env1").replace(zones=[{"x": mid[0], "y": mid[1], "radius": 0.3}])
    params = env.make_params(sc)
    _, s2, _, done, _ = one_step(env.state_at(100.0, 100.0, 0.0, params), 1.0, params)
    end = np.array([float(s2.x), float(s2.y)])
    # distance from the zone centre to the end-point chord exceeds the radius ...
    a, b, c = np.array([100.0, 100.0]), end, np.array(mid)
    t = np.clip(np.dot(c - a, b - a) / np.dot(b - a, b - a), 0, 1)
    assert np.linalg.norm(a + t * (b - a) - c) > 0.3
    # ... yet the step is a crash
    assert bool(done) and int(s2.outcome) == env.NO_FLY_ZONE


def test_leaving_the_area_mid_step_is_a_crash():
    # a right turn from heading +theta/2 to -theta/2 rises 0.35 m (the sagitta) mid-step and
    # ends at the start's y: from y = 499.8 both end points are inside, the arc is not
    theta = 0.375
    s = env.state_at(250.0, 499.8, theta / 2, P1)
    _, s2, _, done, _ = one_step(s, -1.0, P1)
    assert float(s2.y) == pytest.approx(499.8, abs=1e-3) and float(s2.y) < 500.0
    assert bool(done) and int(s2.outcome) == env.OUT_OF_AREA
    _, s3, _, done3, _ = one_step(env.state_at(250.0, 499.5, theta / 2, P1), -1.0, P1)
    assert not bool(done3)


def test_done_state_is_frozen_with_zero_reward():
    s = env.state_at(498.0, 250.0, 0.0, P1)
    _, s2, _, _, _ = one_step(s, 0.0, P1)
    _, s3, r3, done3, _ = one_step(s2, 1.0, P1)
    assert bool(done3) and float(r3) == 0.0
    for a, b in zip(s2, s3):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_preview_reward_is_the_step_reward_and_pure():
    s = env.state_at(200.0, 300.0, 1.0, P1)
    before = [np.asarray(v) for v in s]
    pr = jax.jit(env.preview_reward)(s, jnp.float32(0.4), P1)
    _, _, r, _, _ = one_step(s, 0.4, P1)
    assert float(pr) == pytest.approx(float(r), abs=1e-6)
    for a, b in zip(before, s):
        np.testing.assert_array_equal(a, np.asarray(b))


def _reference_observation(state, params):
    """The observation with a plain argsort (the original formulation), to pin the fast one."""
    L = env.OBS_SCALE
    c, s = math.cos(float(state.heading)), math.sin(float(state.heading))
    x, y, z = float(state.x), float(state.y), float(state.z)
    tx, ty = np.asarray(params.target, np.float64)
    dx, dy = tx - x, ty - y
    fwd, left = dx * c + dy * s, -dx * s + dy * c
    dist = math.hypot(dx, dy)
    speed = float(params.vehicle.airspeed)
    if bool(params.wind_aware):  # ground speed when tracking the target: sqrt(v^2 - w_perp^2) + w_par
        wx, wy = np.asarray(params.wind, np.float64)
        ux, uy = dx / max(dist, 1e-6), dy / max(dist, 1e-6)
        w_par = wx * ux + wy * uy
        speed = max(math.sqrt(max(speed**2 - (wx**2 + wy**2 - w_par**2), 0.0)) + w_par, 0.0)
    glide = z / float(params.vehicle.sink_rate) * speed
    mis = glide - dist
    zones = np.asarray(params.zones, np.float64)
    clear = np.where(zones[:, 2] > 0, np.hypot(zones[:, 0] - x, zones[:, 1] - y) - zones[:, 2], 2 * L)
    order = np.argsort(clear, kind="stable")[: env.N_ZONE_OBS]
    zf = np.where(zones[:, 2] > 0, (zones[:, 0] - x) * c + (zones[:, 1] - y) * s, 0.0)
    zl = np.where(zones[:, 2] > 0, -(zones[:, 0] - x) * s + (zones[:, 1] - y) * c, 0.0)
    zone_feats = np.stack([zf[order] / L, zl[order] / L, clear[order] / L], axis=-1).reshape(-1)
    a = np.asarray(params.area, np.float64)
    w = np.asarray(params.wind, np.float64) / float(params.vehicle.airspeed)
    named = dict(
        target_dx=dx / L,
        target_dy=dy / L,
        target_forward=fwd / L,
        target_left=left / L,
        target_distance=dist / L,
        target_forward_fine=math.tanh(fwd / 25),
        target_left_fine=math.tanh(left / 25),
        target_bearing_cos=fwd / max(dist, 1e-3),
        target_bearing_sin=left / max(dist, 1e-3),
        glide_distance=glide / L,
        glide_mismatch=mis / L,
        glide_mismatch_fine=math.tanh(mis / 25),
        heading_cos=c,
        heading_sin=s,
        previous_action=float(state.prev_action),
        turn_rate=float(state.turn_rate) / float(params.vehicle.max_turn_rate),
        wind_x=w[0],
        wind_y=w[1],
        edge_west=(x - a[0]) / L,
        edge_east=(a[1] - x) / L,
        edge_south=(y - a[2]) / L,
        edge_north=(a[3] - y) / L,
    )
    for i in range(env.N_ZONE_OBS):
        for j, k in enumerate(("forward", "left", "clearance")):
            named[f"zone{i}_{k}"] = zone_feats[3 * i + j]
    missing = set(env.OBS_NAMES) - set(named)
    assert not missing, f"reference lacks observation components {missing}"
    return np.array([named[k] for k in env.OBS_NAMES])


@pytest.mark.parametrize("scenario", ["env1", "env2"])
def test_observation_matches_reference(scenario):
    params = env.make_params(scenario)
    obs_fn = jax.jit(jax.vmap(env.observation, in_axes=(0, None)))
    st = np.asarray(rollout.random_starts(jax.random.PRNGKey(2), 50, params))
    states = rollout.starts_to_states(st, params)._replace(z=jnp.linspace(5.0, 500.0, 50))
    obs = np.asarray(obs_fn(states, params))
    assert obs.shape == (50, env.OBS_SIZE) and obs.dtype == np.float32 and np.all(np.isfinite(obs))
    states_np = jax.tree_util.tree_map(np.asarray, states)
    params_np = jax.tree_util.tree_map(np.asarray, params)
    for i in range(50):
        s = jax.tree_util.tree_map(lambda v: v[i], states_np)
        np.testing.assert_allclose(obs[i], _reference_observation(s, params_np), atol=2e-5)
    assert len(env.OBS_NAMES) == env.OBS_SIZE


def test_nearest_zone_order_with_more_zones_than_slots():
    zones = [{"x": 50.0 + 80 * i, "y": 100.0, "radius": 20.0} for i in range(6)]
    params = env.make_params(load_scenario("env1").replace(zones=zones))
    s = env.state_at(300.0, 160.0, 0.0, params)
    obs = np.asarray(jax.jit(env.observation)(s, params))
    np.testing.assert_allclose(obs, _reference_observation(s, params), atol=2e-5)
    first = env.OBS_NAMES.index("zone0_forward")
    clear = obs[first : first + 3 * env.N_ZONE_OBS].reshape(env.N_ZONE_OBS, 3)[:, 2]
    assert np.all(np.diff(clear) >= 0)


def test_batch_rollout_matches_single_steps():
    st = np.array([[150.0, 150.0, 0.3], [420.0, 60.0, 2.0]], np.float32)
    policy = lambda p, obs: jnp.tanh(3 * obs[3])  # noqa: E731  (steer toward the target)
    roll = rollout.to_numpy(rollout.fly(policy, None, P1, st))
    s = env.state_at(*st[1], P1)
    obs_fn = jax.jit(env.observation)
    step = lambda s: one_step(s, policy(None, obs_fn(s, P1)), P1)[1]  # noqa: E731
    for t in range(20):
        s = step(s)
        assert float(s.x) == pytest.approx(float(roll.states.x[t + 1, 1]), abs=1e-4)
    assert roll.outcome.shape == (2,)


def test_exploring_starts_draw_the_altitude_and_keep_the_position():
    params = env.make_params("env1")
    low = env.with_exploring_starts(params, 0.05, reachable=False)
    keys = jax.random.split(jax.random.PRNGKey(3), 2000)
    _, full = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    _, explore = jax.vmap(env.reset, in_axes=(0, None))(keys, low)
    assert np.all(np.asarray(full.z) == 500.0)
    z = np.asarray(explore.z)
    assert z.min() >= 25.0 and z.max() <= 500.0 and abs(z.mean() - 262.5) < 10  # U(25, 500)
    for name in ("x", "y", "heading"):  # the position draw is the same with and without
        np.testing.assert_array_equal(np.asarray(getattr(full, name)), np.asarray(getattr(explore, name)))


def test_reachable_exploring_starts_can_glide_to_the_target():
    params = env.make_params("env1")
    keys = jax.random.split(jax.random.PRNGKey(4), 2000)
    _, plain = jax.vmap(env.reset, in_axes=(0, None))(keys, env.with_exploring_starts(params, 0.05, reachable=False))
    _, reach = jax.vmap(env.reset, in_axes=(0, None))(keys, env.with_exploring_starts(params, 0.05))
    need = np.hypot(np.asarray(reach.x) - 400.0, np.asarray(reach.y) - 400.0) * 3.7 / 7.5
    z, z_plain = np.asarray(reach.z), np.asarray(plain.z)
    assert np.all(z >= np.minimum(need, 500.0) - 1e-3) and np.all(z <= 500.0)
    np.testing.assert_allclose(z, np.clip(np.maximum(z_plain, need), None, 500.0), rtol=1e-5)
    assert np.mean(z_plain < np.minimum(need, 500.0)) > 0.2  # plain exploring starts often cannot reach
