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
    r = _cli("plan", "--start", "150", "150", "--model", "ocp", "--shield", "--out", str(tmp_path))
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


# --- The wind circles in closed form (shield.trochoid_clear) against the env.step reference ---

P2 = env.make_params("env2")
WINDY = {
    "env2": P2,
    # another wind, a yaw-rate bias (the circles turn at different rates left and right)
    "wind(3,-2.5)+bias": P2._replace(
        wind=jnp.asarray([3.0, -2.5], jnp.float32), vehicle=P2.vehicle._replace(yaw_rate_bias=jnp.float32(0.02))
    ),
    "strong wind(-4.5,3)": P2._replace(wind=jnp.asarray([-4.5, 3.0], jnp.float32)),
}


def _windy_states(params, n, seed, z_max):
    """Flying states (inside the area, outside every zone): a third uniform, a third within 45 m
    of a zone's edge, a third within 45 m of the area's edge (where circles graze); altitude
    uniform in [0.5, z_max] (low ones land within the circle: the landing cut)."""
    rng = np.random.default_rng(seed)
    a = np.asarray(params.area)
    zones = np.asarray(params.zones)
    zones = zones[zones[:, 2] > 0]
    x, y = rng.uniform(a[0], a[1], n), rng.uniform(a[2], a[3], n)
    k = n // 3
    pick = zones[rng.integers(len(zones), size=k)]
    ang, dist = rng.uniform(0, 2 * np.pi, k), pick[:, 2] + rng.uniform(0.0, 45.0, k)
    x[:k], y[:k] = pick[:, 0] + dist * np.cos(ang), pick[:, 1] + dist * np.sin(ang)
    side = rng.integers(4, size=k)
    off = rng.uniform(0.0, 45.0, k)
    e = slice(k, 2 * k)
    x[e] = np.where(side == 0, a[0] + off, np.where(side == 1, a[1] - off, x[e]))
    y[e] = np.where(side == 2, a[2] + off, np.where(side == 3, a[3] - off, y[e]))
    clear = np.all(np.hypot(x[:, None] - zones[:, 0], y[:, None] - zones[:, 1]) > zones[:, 2], axis=1)
    clear &= (x > a[0]) & (x < a[1]) & (y > a[2]) & (y < a[3])
    heading = rng.uniform(0, 2 * np.pi, n)
    st = rollout.starts_to_states(np.stack([x, y, heading], -1)[clear].astype(np.float32), params)
    return st._replace(z=jnp.asarray(rng.uniform(0.5, z_max, int(clear.sum())).astype(np.float32)))


def _path_clearance(st, direction, params, n_steps):
    """The least clearance (m) of the circle's path from the zones and the edges over its window,
    sampled every 1/64 s with no margin: what a disagreement is explained by."""
    v = params.vehicle
    rate = direction * v.max_turn_rate + v.yaw_rate_bias
    t_end = np.asarray(shield.circle_window(st.z, params, n_steps))
    t = np.linspace(0.0, 1.0, 64 * n_steps + 1)[None] * t_end[:, None]
    px, py = (
        np.asarray(p) for p in shield._trochoid(st.x[:, None], st.y[:, None], st.heading[:, None], rate, t, params)
    )
    z, a = np.asarray(params.zones), np.asarray(params.area)
    zone = [np.hypot(px - zx, py - zy).min(1) - r for zx, zy, r in z if r > 0]
    edge = [px.min(1) - a[0], a[1] - px.max(1), py.min(1) - a[2], a[3] - py.max(1)]
    return np.min(np.stack(zone + edge), axis=0)


@pytest.mark.parametrize("name", list(WINDY))
@pytest.mark.parametrize("n_steps", [None, 60])
def test_trochoid_circles_never_pass_a_circle_env_step_crashes(name, n_steps):
    """Soundness against the reference (`stepped_circles`, the circles flown with env.step) on
    12,000 states per wind, most of them near a zone or an edge: no circle passed in closed form
    crashes when flown; the other way (closed form doubtful, flown fine) is rare, and only where
    the path comes within the closed form's margin of a zone or an edge. n_steps=60: circles
    flown until landing from up to 222 m (several turns; the window's landing cut)."""
    params = WINDY[name]
    cfg = shield.config_for(params)
    assert cfg.trochoid and not cfg.analytic
    steps = cfg.circle_steps if n_steps is None else n_steps
    revs = shield.revolutions_for(steps, params)
    st = _windy_states(params, 12_000, seed=11, z_max=80.0 if n_steps is None else 222.0)
    ref_survive, ref_score = jax.jit(lambda s: shield.stepped_circles(s, params, steps))(st)
    survive, score = jax.jit(lambda s: shield.trochoid_circles(s, params, steps, cfg.substeps, revs))(st)
    ref_survive, survive = np.asarray(ref_survive), np.asarray(survive)
    assert 0.2 < ref_survive.mean() < 0.9  # both outcomes are common
    assert not (survive & ~ref_survive).any()  # sound: never clear where env.step crashes
    doubtful = ~survive & ref_survive
    assert doubtful.mean() < 0.005
    v = params.vehicle
    margin = shield.FLOAT_MARGIN + (v.max_turn_rate + 0.02) * v.airspeed / 8.0 * (
        (1 / cfg.substeps) ** 2 + (1 / 8) ** 2
    )
    for i, d in enumerate((1.0, -1.0)):
        idx = np.flatnonzero(doubtful[i])
        if idx.size:
            sub = jax.tree_util.tree_map(lambda a, idx=idx: a[idx], st)
            assert (_path_clearance(sub, d, params, steps) < margin + 1e-3).all()
    # the crash time (the fallback's score) is never later than the flown one
    both = ~survive & ~ref_survive
    assert (np.asarray(score)[both] <= np.asarray(ref_score)[both] + 0.01).all()


def test_trochoid_path_is_env_step_path():
    """The closed-form ground track is the one env.step flies, to float32 precision: under 1 mm
    after 135 steps, a tenth of FLOAT_MARGIN."""
    for params in WINDY.values():
        st = _windy_states(params, 600, seed=3, z_max=float(params.altitude))
        st = st._replace(z=jnp.full(st.x.shape, params.altitude))
        for d in (1.0, -1.0):
            traj = jax.jit(lambda s, d=d, params=params: shield._fly(s, jnp.full(s.x.shape, d), 135, params))(st)
            rate = d * params.vehicle.max_turn_rate + params.vehicle.yaw_rate_bias
            px, py = shield._trochoid(st.x[None], st.y[None], st.heading[None], rate, traj.time, params)
            err = np.hypot(np.asarray(px) - np.asarray(traj.x), np.asarray(py) - np.asarray(traj.y))
            assert err.max() < 1e-3 <= shield.FLOAT_MARGIN / 10


def test_trochoid_in_calm_air_is_the_disk_test_within_its_margin():
    """Without wind the trochoid is the circle: over a whole circle (no landing within it) the
    closed-form trochoid test and the disk test `_circle_clear` agree on 20,000 states, except
    where the circle's clearance is within the trochoid test's margin (there it is stricter).
    The calm shield itself still uses the disk test, unchanged (bit for bit)."""
    assert CFG1.analytic and not CFG1.trochoid
    st = _states(20_000, seed=8)._replace(z=jnp.float32(400.0))
    v = P1.vehicle
    margin = shield.FLOAT_MARGIN + v.max_turn_rate * v.airspeed / 8.0 * (
        (1 / shield.TROCHOID_SUBSTEPS) ** 2 + (1 / 8) ** 2
    )
    rho = float(v.airspeed / v.max_turn_rate)
    z, a = np.asarray(P1.zones), np.asarray(P1.area)
    for d in (1.0, -1.0):
        disk = np.asarray(shield._circle_clear(st, d, P1))
        tro, _ = shield.trochoid_clear(st, d, P1, CFG1.circle_steps, shield.TROCHOID_SUBSTEPS, 2)
        tro = np.asarray(tro)
        assert not (tro & ~disk).any()
        cx = np.asarray(st.x - v.airspeed / (d * v.max_turn_rate) * jnp.sin(st.heading))
        cy = np.asarray(st.y + v.airspeed / (d * v.max_turn_rate) * jnp.cos(st.heading))
        gap = [np.hypot(cx - zx, cy - zy) - rho - r for zx, zy, r in z if r > 0]
        gap += [cx - rho - a[0], a[1] - cx - rho, cy - rho - a[2], a[3] - cy - rho]
        in_band = np.abs(np.min(np.stack(gap), axis=0)) < margin
        assert np.array_equal(tro[~in_band], disk[~in_band])
        assert 0.2 < disk.mean() < 0.95 and in_band.mean() < 0.005


def test_config_picks_the_closed_form_in_wind_only_without_lag():
    cfg = shield.config_for(P2)
    assert cfg.trochoid and not cfg.analytic and cfg.revolutions == 2
    assert not shield.config_for(P2, stepped=True).trochoid
    lag = P2._replace(vehicle=P2.vehicle._replace(actuator_lag=jnp.float32(0.5)))
    assert not shield.config_for(lag).trochoid and not shield.config_for(lag).analytic


_P2_STEPPED = shield.config_for(P2, stepped=True)
_P2_CLOSED = shield.config_for(P2)


@pytest.mark.slow
def test_wind_shield_decides_as_the_stepped_reference():
    """env2, the whole shield: whether a state has an escape (the 1470 manoeuvres, 3000 random
    states) and the shielded action (1000 states, a random planner) agree between the closed-form
    circles and the circles flown with env.step; the closed form never finds an escape the
    reference does not."""
    st = _windy_states(P2, 3000, seed=21, z_max=float(P2.altitude))
    has = {
        k: np.asarray(jax.jit(jax.vmap(lambda s, c=c: jnp.any(shield.escapes(s, P2, c)[0])))(st))
        for k, c in (("stepped", _P2_STEPPED), ("closed", _P2_CLOSED))
    }
    assert 0.7 < has["stepped"].mean() < 1.0
    assert not (has["closed"] & ~has["stepped"]).any()
    assert (has["stepped"] & ~has["closed"]).sum() <= 3
    st = jax.tree_util.tree_map(lambda a: a[:1000], st)
    actions = jax.random.uniform(jax.random.PRNGKey(4), (1000,), minval=-1.0, maxval=1.0)
    ref = jax.jit(lambda s, a: shield.shield_batch(s, a, P2, _P2_STEPPED))(st, actions)
    new = jax.jit(lambda s, a: shield.shield_batch(s, a, P2, _P2_CLOSED))(st, actions)
    assert np.asarray(ref[1]).any()
    assert np.mean(np.asarray(ref[0]) != np.asarray(new[0])) <= 0.002
