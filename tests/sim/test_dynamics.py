"""Kinematic invariants of the vehicle model (docs/model.md, "Vehicle")."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.sim import dynamics, env

V = dynamics.VehicleParams()
STEP = jax.jit(lambda s, a, p: env.step(None, s, jnp.float32(a), p))


def fly(x, y, phi, action, seconds, wind=(0.0, 0.0), vehicle=V):
    """Positions after each 1 s step at a constant action (exact arcs)."""
    w = jnp.asarray(wind, jnp.float32)
    pts = []
    z = 1e4
    for _ in range(seconds):
        x, y, z, phi = dynamics.propagate(x, y, z, phi, action * vehicle.max_turn_rate, 1.0, w, vehicle)
        pts.append((float(x), float(y)))
    return np.array(pts), float(phi)


@pytest.mark.parametrize("action,centre_y", [(1.0, 270.0), (-1.0, 230.0)])
def test_turn_radius_is_20m_at_full_action(action, centre_y):
    pts, _ = fly(250.0, 250.0, 0.0, action, 40)
    r = np.hypot(pts[:, 0] - 250.0, pts[:, 1] - centre_y)
    assert np.max(np.abs(r - 20.0)) < 0.01
    # the sub-step crash-check points lie on the same circle
    p = np.asarray(dynamics.path_points(250.0, 250.0, 0.0, action * V.max_turn_rate, 1.0, jnp.zeros(2), V, 8))
    assert np.max(np.abs(np.hypot(p[:, 0] - 250.0, p[:, 1] - centre_y) - 20.0)) < 0.01


def test_half_action_doubles_the_radius():
    pts, _ = fly(250.0, 250.0, 0.0, 0.5, 30)
    r = np.hypot(pts[:, 0] - 250.0, pts[:, 1] - 290.0)
    assert np.max(np.abs(r - 40.0)) < 0.01


def test_straight_flight_covers_v_times_t():
    heading = 0.7
    pts, phi = fly(100.0, 50.0, heading, 0.0, 12)
    d = np.hypot(pts[-1, 0] - 100.0, pts[-1, 1] - 50.0)
    assert d == pytest.approx(7.5 * 12, abs=1e-3)
    assert math.atan2(pts[-1, 1] - 50.0, pts[-1, 0] - 100.0) == pytest.approx(heading, abs=1e-5)
    assert phi == pytest.approx(heading, abs=1e-6)


def test_wind_drift_straight_and_circling():
    w = (-2.0, -1.0)
    pts, _ = fly(250.0, 250.0, 0.0, 0.0, 10, wind=w)
    np.testing.assert_allclose(pts[-1], [250.0 + 75.0 - 20.0, 250.0 - 10.0], atol=1e-3)
    # a full circle in the air closes, so the ground displacement is the wind times its duration
    T = 2 * math.pi / float(V.max_turn_rate)
    x, y, _, _ = dynamics.propagate(250.0, 250.0, 500.0, 0.3, V.max_turn_rate, T, jnp.asarray(w), V)
    np.testing.assert_allclose([float(x), float(y)], [250.0 - 2.0 * T, 250.0 - 1.0 * T], atol=1e-3)


def test_zero_turn_rate_is_finite_and_smooth():
    dx, dy, _ = dynamics.arc_displacement(0.0, 0.0, 1.0, 7.5)
    assert float(dx) == pytest.approx(7.5) and float(dy) == pytest.approx(0.0)
    g = jax.grad(lambda r: dynamics.arc_displacement(0.0, r, 1.0, 7.5)[1])(0.0)
    assert np.isfinite(float(g)) and float(g) == pytest.approx(7.5 / 2, rel=1e-4)


def test_flight_time_is_z0_over_vz_and_landing_is_cut():
    params = env.make_params("env1")
    n = env.max_steps(params)
    assert n == math.ceil(500.0 / 3.7) == 136
    s = env.state_at(250.0, 250.0, 0.0, params)
    step = lambda s: STEP(s, 1.0, params)[1]  # noqa: E731  (circle in the open)
    for _ in range(n - 1):
        s = step(s)
        assert not bool(s.done)
    z_before, x_before, y_before, phi_before = float(s.z), s.x, s.y, s.heading
    s = step(s)
    assert bool(s.done) and int(s.outcome) == env.LANDED
    assert float(s.time) == pytest.approx(500.0 / 3.7, abs=1e-3)
    assert float(s.z) == 0.0
    # the last step lasts z / v_z, and the landing point is the position at that instant
    h = z_before / 3.7
    assert 0 < h < 1
    x, y, _, _ = dynamics.propagate(
        x_before, y_before, z_before, phi_before, float(params.vehicle.max_turn_rate), h, params.wind, params.vehicle
    )
    assert float(s.x) == pytest.approx(float(x), abs=1e-4)
    assert float(s.y) == pytest.approx(float(y), abs=1e-4)


def test_landing_cut_straight_half_step():
    params = env.make_params("env1")
    s = env.state_at(100.0, 300.0, 0.0, params)._replace(z=jnp.float32(1.85))
    s2 = STEP(s, 0.0, params)[1]
    assert int(s2.outcome) == env.LANDED
    assert float(s2.x) == pytest.approx(100.0 + 7.5 * 0.5, abs=1e-4)
    assert float(s2.time) == pytest.approx(0.5, abs=1e-6)
    assert float(s2.landing_error) == pytest.approx(math.hypot(400 - 103.75, 100.0), abs=1e-3)


def test_fast_crash_check_matches_reference():
    rng = np.random.default_rng(0)
    zones = jnp.asarray([[100, 200, 50], [250, 400, 50], [300, 100, 50], [0, 0, -1]], jnp.float32)
    area = jnp.asarray([0, 500, 0, 500], jnp.float32)
    wind = jnp.asarray([-2.0, -1.0], jnp.float32)
    n = 2000
    x = rng.uniform(-5, 505, n).astype(np.float32)
    y = rng.uniform(-5, 505, n).astype(np.float32)
    phi = rng.uniform(0, 2 * np.pi, n).astype(np.float32)
    rate = rng.uniform(-0.375, 0.375, n).astype(np.float32)
    fast = jax.jit(jax.vmap(lambda x, y, p, r: dynamics.path_crash_check(x, y, p, r, 1.0, wind, V, zones, area, 8)))(
        x, y, phi, rate
    )

    def ref(x, y, p, r):
        pts = dynamics.path_points(x, y, p, r, 1.0, wind, V, 8)
        return dynamics.segments_hit_circles(pts, zones[:, :2], zones[:, 2]), dynamics.points_leave_area(pts, area)

    slow = jax.jit(jax.vmap(ref))(x, y, phi, rate)
    assert np.asarray(slow[0]).sum() > 10 and np.asarray(slow[1]).sum() > 10  # the sample has crashes
    np.testing.assert_array_equal(np.asarray(fast[0]), np.asarray(slow[0]))
    np.testing.assert_array_equal(np.asarray(fast[1]), np.asarray(slow[1]))


def test_actuator_lag_slows_the_turn():
    lag = V._replace(actuator_lag=2.0)
    r1 = float(dynamics.applied_turn_rate(1.0, 0.0, 1.0, lag))
    assert r1 == pytest.approx(V.max_turn_rate * (1 - math.exp(-0.5)), rel=1e-5)
    assert float(dynamics.applied_turn_rate(1.0, 0.0, 1.0, V)) == pytest.approx(V.max_turn_rate)
