"""The batched step (`vmap(env.step)`, env._step_batched) against the step it replaced
(`vmap(env._reference_step)`: JAX's generic batching of the one-state step, `_step_one`).

What is pinned (docs/benchmarks.md, "Environment", has the measured evidence):
- open-loop flights (a fixed random action sequence, out-of-range and NaN actions included),
  the observation of every step consumed: every output bit for bit, in every scenario here
  (no wind, wind, a windy custom scenario with seven zones and clearance shaping, actuator
  lag, a disturbance);
- closed-loop flights (the guidance law on env.observation, as evaluation/rollout.py flies):
  outcomes, positions, headings, landing errors bit for bit; what XLA fuses with the policy
  differently may round differently in the last bits (the estimator's wind under a
  disturbance, the clearance shaping's reward), within the tolerances below;
- the crash check in pieces (dynamics.zones_in_reach, crash_sweep_*) gives the booleans of
  path_crash_check on grazing paths, chords that clip a zone, and two zones in reach.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.evaluation import rollout
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.sim import dynamics, env

WINDY = """
name = "windy"
description = "test: strong wind, seven zones (two 3 m apart, two overlapping), yaw bias, clearance shaping"
[area]
x_min = -100.0
x_max = 600.0
y_min = 0.0
y_max = 400.0
[start]
altitude = 420.0
[target]
x = 450.0
y = 300.0
[wind]
x = 3.0
y = -2.5
[vehicle]
yaw_rate_bias = 0.02
min_turn_radius = 15.0
[reward]
kind = "precision"
clearance_weight = 0.5
clearance_margin = 40.0
"""
WINDY_ZONES = [
    (100, 200, 40),
    (183, 200, 40),
    (300, 100, 30),
    (320, 110, 25),
    (0, 350, 60),
    (450, 150, 35),
    (250, 320, 20),
]
LAG = """
name = "lag"
description = "test: actuator lag, wind, paper reward, dt 0.5"
[area]
x_min = 0.0
x_max = 500.0
y_min = 0.0
y_max = 500.0
[start]
altitude = 300.0
[target]
x = 400.0
y = 400.0
[wind]
x = -1.0
y = 0.5
[vehicle]
actuator_lag = 1.5
dt = 0.5
[reward]
kind = "paper"
"""
LAG_ZONES = [(100, 200, 50), (250, 400, 50), (300, 100, 50)]


def _scenario_file(tmp_path_factory, name, text, zones):
    path = tmp_path_factory.mktemp("scenarios") / f"{name}.toml"
    body = "".join(f"[[no_fly_zones]]\nx = {x}\ny = {y}\nradius = {r}\n" for x, y, r in zones)
    path.write_text(text + body, encoding="utf-8")
    return str(path)


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    return {
        "env1": ("env1", None),
        "env2": ("env2", None),
        "windy": (_scenario_file(tmp_path_factory, "windy", WINDY, WINDY_ZONES), None),
        "lag": (_scenario_file(tmp_path_factory, "lag", LAG, LAG_ZONES), None),
        "env1_moderate": ("env1", "moderate"),
        "windy_strong": (_scenario_file(tmp_path_factory, "windy", WINDY, WINDY_ZONES), "strong"),
    }


def _starts(params, n, seed):
    key = jax.random.PRNGKey(seed)
    starts = rollout.random_starts(key, n, params)
    keys = env.disturbance_keys(key, n) if params.disturbance is not None else None
    return rollout.starts_to_states(starts, params, keys)


def _actions(params, n, seed):
    """(T, n): random jumps beyond [-1, 1] for half the flights, a smooth walk for the other
    half (so that some land), and a few NaN."""
    rng = np.random.default_rng(seed)
    t = env.max_steps(params)
    acts = rng.uniform(-1.3, 1.3, (t, n)).astype(np.float32)
    acts[:, : n // 2] = np.clip(np.cumsum(rng.normal(0, 0.15, (t, n // 2)), axis=0), -1.2, 1.2)
    acts[rng.random((t, n)) < 2e-4] = np.nan
    return jnp.asarray(acts)


def _open_loop(step_fn):
    def run(params, states, actions):
        def body(s, a):
            obs, s2, r, d, info = jax.vmap(step_fn, in_axes=(None, 0, 0, None))(None, s, a, params)
            return s2, (obs, s2, r, d, info["landing_error"])

        return jax.lax.scan(body, states, actions)

    return jax.jit(run)


def _closed_loop(step_fn):
    """The loop of evaluation/rollout.rollout: obs = env.observation(state), the guidance law."""

    def run(params, states, n_steps):
        def body(s, _):
            obs = jax.vmap(env.observation, in_axes=(0, None))(s, params)
            a = jnp.reshape(jax.vmap(guidance_policy, in_axes=(None, 0))(None, obs), (-1,))
            _, s2, r, _, _ = jax.vmap(step_fn, in_axes=(None, 0, 0, None))(None, s, a, params)
            return s2, (s2, r)

        return jax.lax.scan(body, states, None, length=n_steps)

    return jax.jit(run, static_argnums=2)


OPEN_NEW, OPEN_REF = _open_loop(env.step), _open_loop(env._reference_step)
CLOSED_NEW, CLOSED_REF = _closed_loop(env.step), _closed_loop(env._reference_step)


def _assert_bitwise(got, want, what):
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(got)[0]]
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want), what
    for path, a, b in zip(paths, jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, f"{what}{path}"
        differ = int(np.sum(~((a == b) | ((a != a) & (b != b)))))
        assert differ == 0, f"{what}{path}: {differ} of {a.size} elements differ"


@pytest.mark.parametrize(
    "name",
    ["env1", "windy", pytest.param("env2", marks=pytest.mark.slow), pytest.param("lag", marks=pytest.mark.slow)]
    + [pytest.param("env1_moderate", marks=pytest.mark.slow), pytest.param("windy_strong", marks=pytest.mark.slow)],
)
def test_open_loop_flights_are_bitwise_the_reference(scenarios, name):
    scenario, disturbance = scenarios[name]
    params = env.make_params(scenario, disturbance)
    n = 512
    states, actions = _starts(params, n, 3), _actions(params, n, 4)
    got = OPEN_NEW(params, states, actions)
    want = OPEN_REF(params, states, actions)
    if params.disturbance is not None:
        # the estimator's wind, fused differently, rounds differently in a few steps, and the
        # observation shows it: a few ulps (docs/benchmarks.md, "Environment")
        (final, (obs, traj, *rest)), (final_r, (obs_r, traj_r, *rest_r)) = got, want
        for a, b in ((traj.estimate.wind, traj_r.estimate.wind), (obs, obs_r)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
        got = (final._replace(estimate=None), (traj._replace(estimate=None), *rest))
        want = (final_r._replace(estimate=None), (traj_r._replace(estimate=None), *rest_r))
    _assert_bitwise(got, want, name)
    final = got[0]
    outcomes = np.bincount(np.asarray(final.outcome), minlength=5)
    assert outcomes[env.LANDED] > 0 and outcomes[env.NO_FLY_ZONE] > 0 and outcomes[env.OUT_OF_AREA] > 0
    assert outcomes[env.INVALID] > 0 and outcomes[env.FLYING] == 0  # the NaN actions, and every flight ended


@pytest.mark.parametrize(
    "name",
    ["env2", pytest.param("windy", marks=pytest.mark.slow), pytest.param("env1_moderate", marks=pytest.mark.slow)],
)
def test_closed_loop_flights_keep_their_outcomes(scenarios, name):
    scenario, disturbance = scenarios[name]
    params = env.make_params(scenario, disturbance)
    states = _starts(params, 400, 5)
    (final, (traj, rew)) = CLOSED_NEW(params, states, env.max_steps(params))
    (final_r, (traj_r, rew_r)) = CLOSED_REF(params, states, env.max_steps(params))
    for field in ("outcome", "done", "x", "y", "z", "heading", "turn_rate", "landing_error"):
        np.testing.assert_array_equal(
            np.asarray(getattr(traj, field)), np.asarray(getattr(traj_r, field)), err_msg=field
        )
    # XLA fuses the reward's clearance shaping and the estimator with the rest differently: a
    # few ulps (docs/benchmarks.md, "Environment")
    np.testing.assert_allclose(np.asarray(rew), np.asarray(rew_r), rtol=1e-6, atol=1e-6)
    if traj.estimate is not None:
        np.testing.assert_allclose(np.asarray(traj.estimate.wind), np.asarray(traj_r.estimate.wind), atol=1e-4)
        np.testing.assert_array_equal(np.asarray(traj.estimate.sink_rate), np.asarray(traj_r.estimate.sink_rate))
    assert np.sum(np.asarray(final.outcome) == env.LANDED) > 100


def _crash_cases(params, n, seed):
    """Steps from points near the zones' edges and the area's edges, every heading and turn
    rate, some grazing a zone to a few mm, some with a NaN rate."""
    rng = np.random.default_rng(seed)
    zones = np.asarray(params.zones)
    zones = zones[zones[:, 2] > 0]
    k = rng.integers(0, len(zones), n)
    ang = rng.uniform(0, 2 * np.pi, n)
    dist = zones[k, 2] + rng.uniform(-2.0, 12.0, n)
    x = zones[k, 0] + dist * np.cos(ang)
    y = zones[k, 1] + dist * np.sin(ang)
    edge = rng.random(n) < 0.2  # near the west edge instead
    x = np.where(edge, float(params.area[0]) + rng.uniform(-1.0, 9.0, n), x)
    phi = rng.uniform(0, 2 * np.pi, n)
    rate = rng.uniform(-1.0, 1.0, n) * float(params.vehicle.max_turn_rate)
    # grazing: straight steps whose closest approach to the zone is its radius +- a few mm
    g = rng.random(n) < 0.3
    off = zones[k, 2] + rng.uniform(-0.005, 0.005, n)
    x = np.where(g, zones[k, 0] - 3.0 * np.cos(ang) + off * np.sin(ang), x)
    y = np.where(g, zones[k, 1] - 3.0 * np.sin(ang) - off * np.cos(ang), y)
    phi = np.where(g, ang, phi)
    rate = np.where(g, 0.0, rate)
    rate[rng.random(n) < 0.01] = np.nan
    h = np.where(rng.random(n) < 0.1, rng.uniform(0.0, 1.0, n), float(params.vehicle.dt))
    return [jnp.asarray(v, jnp.float32) for v in (x, y, phi, rate, h)]


@pytest.mark.parametrize("name", ["env1", "windy"])
def test_crash_check_in_pieces_is_path_crash_check(scenarios, name):
    params = env.make_params(scenarios[name][0])
    x, y, phi, rate, h = _crash_cases(params, 20_000, 7)
    v, wind = params.vehicle, params.wind
    want = jax.jit(
        jax.vmap(
            lambda x, y, p, r, h: dynamics.path_crash_check(
                x, y, p, r, h, wind, v, params.zones, params.area, env.N_SUBSTEPS
            )
        )
    )(x, y, phi, rate, h)
    state = env.EnvState(
        x=x, y=y, z=jnp.full_like(x, 100.0), heading=phi, prev_action=x * 0, turn_rate=rate, time=x * 0,
        done=jnp.zeros(x.shape, bool), outcome=jnp.zeros(x.shape, jnp.int32), landing_error=x * jnp.nan,
    )  # fmt: skip
    p_axes = jax.tree_util.tree_map(lambda _: None, params)
    got = jax.jit(lambda s, h, r: env._crash_batched(s, h, r, params, p_axes))(state, h, rate)
    for g, w, what in zip(got, want, ("hit_zone", "left_area")):
        g, w = np.asarray(g), np.asarray(w)
        assert g.sum() > 500, what  # the sample has crashes of both kinds
        np.testing.assert_array_equal(g, w, err_msg=what)
    if name == "windy":  # two zones 3 m apart: some steps reach both (the second loop runs)
        near = jax.vmap(lambda x, y, h: dynamics.zones_in_reach(x, y, h, wind, v, params.zones))(x, y, h)
        assert int(jnp.sum(jnp.sum(near, axis=1) >= 2)) > 10


def test_zones_out_of_reach_are_never_hit(scenarios):
    """zones_in_reach drops only zones the full test finds clear, zone by zone."""
    params = env.make_params(scenarios["windy"][0])
    x, y, phi, rate, h = _crash_cases(params, 20_000, 8)
    v, wind = params.vehicle, params.wind

    def per_zone(x, y, p, r, h):
        pts = dynamics.path_points(x, y, p, r, h, wind, v, env.N_SUBSTEPS)
        hits = jnp.stack([dynamics.segments_hit_circles(pts, params.zones[j : j + 1, :2], params.zones[j : j + 1, 2])
                          for j in range(params.zones.shape[0])])  # fmt: skip
        return hits, dynamics.zones_in_reach(x, y, h, wind, v, params.zones)

    hits, near = (np.asarray(a) for a in jax.jit(jax.vmap(per_zone))(x, y, phi, rate, h))
    assert hits.sum() > 1000
    assert not np.any(hits & ~near)


def _assert_close_same_outcomes(got, want):
    """Integer and bool leaves (outcomes, done) equal, floats within float32 rounding: the
    glide mismatch is a difference of terms up to ~1000 m (an ulp: 6e-5 m), which the
    shaping reward 0.1 (d_t - d_t+1) and tanh(mismatch / 25) carry as a few 1e-6 per ulp."""
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        a, b = np.asarray(a), np.asarray(b)
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-4)
        else:
            np.testing.assert_array_equal(a, b)


def test_nested_vmap_and_batched_params_give_the_same_numbers():
    params = env.make_params("env2")
    other = params._replace(wind=jnp.asarray([1.0, 2.0], jnp.float32), zones=params.zones.at[0, 2].set(70.0))
    states = _starts(params, 64, 9)
    actions = _actions(params, 64, 10)[:40]
    flat = OPEN_NEW(params, states, actions)

    def nested(states, actions):
        def body(s, a):
            s2 = jax.tree_util.tree_map(lambda v: v.reshape((8, 8) + v.shape[1:]), s)
            inner = jax.vmap(env.step, in_axes=(None, 0, 0, None))
            out = jax.vmap(inner, in_axes=(None, 0, 0, None))(None, s2, a.reshape(8, 8), params)
            obs, nxt, r, d, info = jax.tree_util.tree_map(lambda v: v.reshape((64,) + v.shape[2:]), out)
            return nxt, (obs, nxt, r, d, info["landing_error"])

        return jax.lax.scan(body, states, actions)

    got = jax.jit(nested)(states, actions)
    _assert_close_same_outcomes(got, flat)

    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), params, other)
    step2 = jax.jit(jax.vmap(jax.vmap(env.step, in_axes=(None, 0, 0, None)), in_axes=(None, None, None, 0)))
    got = step2(None, states, actions[0], both)
    for i, p in enumerate((params, other)):
        want = jax.jit(jax.vmap(env._reference_step, in_axes=(None, 0, 0, None)))(None, states, actions[0], p)
        _assert_close_same_outcomes(jax.tree_util.tree_map(lambda v: v[i], got), want)


def test_single_state_and_empty_batch():
    params = env.make_params("env1")
    s = env.state_at(120.0, 260.0, 0.3, params)
    one = jax.jit(lambda s, a: env.step(None, s, a, params))(s, jnp.float32(0.4))
    ref = jax.jit(lambda s, a: env._reference_step(None, s, a, params))(s, jnp.float32(0.4))
    _assert_bitwise(one, ref, "single")  # one state runs _step_one: the reference itself
    batch = jax.tree_util.tree_map(lambda v: jnp.broadcast_to(v, (3,) + jnp.shape(v)), s)
    got = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))(None, batch, jnp.full((3,), 0.4), params)
    np.testing.assert_allclose(np.asarray(got[0][0]), np.asarray(one[0]), rtol=1e-6, atol=1e-6)
    empty = jax.tree_util.tree_map(lambda v: v[:0], batch)
    obs, nxt, r, d, info = jax.vmap(env.step, in_axes=(None, 0, 0, None))(None, empty, jnp.zeros((0,)), params)
    assert obs.shape == (0, env.OBS_SIZE) and r.shape == (0,) and nxt.x.shape == (0,)
