"""The disturbance model, the wind estimator and what the planner may see (docs/robustness.md)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.evaluation import evaluate as evaluation
from parafoil_rl.evaluation import rollout
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.sim import disturbance as dm
from parafoil_rl.sim import env
from parafoil_rl.sim.disturbance import Disturbance, DisturbanceError, load_disturbance


def _params(sc="env1", d=None, **fields):
    d = d if d is not None else Disturbance(name="test", **fields)
    return env.make_params(sc, d)


def test_shipped_levels_have_the_specified_values():
    m, s = load_disturbance("moderate"), load_disturbance("strong")
    assert (m.wind_bias_std, m.gust_std, m.gust_time_constant, m.shear) == (1.0, 0.5, 10.0, 0.1)
    assert (m.airspeed_rel_std, m.sink_rate_rel_std, m.yaw_rate_bias_std) == (0.05, 0.05, 0.01)
    assert s == m.scaled(2.0).__class__(
        **{**m.scaled(2.0).to_dict(), "name": "strong", "description": s.description, "source": s.source}
    )
    assert load_disturbance("calm").is_calm and env.make_params("env1", "calm").disturbance is None


def test_gust_has_the_stationary_std_and_autocorrelation():
    """2000 independent flights x 2 axes: the gust's std at every step and its correlation at lags
    1, 5 and 20 s against sigma and exp(-lag / T), with 4-standard-error tolerances."""
    sigma, tau, h, n = 0.5, 10.0, 1.0, 2000
    dp = dm.to_params(Disturbance(gust_std=sigma, gust_time_constant=tau), 500.0)
    fds = jax.vmap(lambda k: dm.draw(k, dp))(jax.random.split(jax.random.PRNGKey(3), n))

    def body(fd, _):
        nxt = jax.vmap(lambda f: dm.advance(f, h, dp))(fd)
        return nxt, nxt.gust

    _, gusts = jax.lax.scan(body, fds, None, length=60)
    g = np.concatenate([np.asarray(fds.gust)[None], np.asarray(gusts)])  # (61, n, 2)
    samples = 2 * n
    se_std = sigma / math.sqrt(2 * samples)
    for t in (0, 30, 60):
        assert abs(g[t].std() - sigma) < 4 * se_std, (t, g[t].std())
    for lag in (1, 5, 20):
        a, b = g[10].reshape(-1), g[10 + lag].reshape(-1)
        rho = math.exp(-lag * h / tau)
        r = np.corrcoef(a, b)[0, 1]
        assert abs(r - rho) < 4 * (1 - rho**2) / math.sqrt(samples) + 1e-3, (lag, r, rho)


def test_calm_reproduces_the_nominal_trajectories_bit_for_bit():
    nominal = env.make_params("env2")
    calm = env.make_params("env2", "calm")
    starts = rollout.random_starts(jax.random.PRNGKey(1), 64, nominal)
    a = rollout.to_numpy(rollout.fly(guidance_policy, None, nominal, starts))
    b = rollout.to_numpy(rollout.fly(guidance_policy, None, calm, starts, disturbance_keys=None))
    for f in ("x", "y", "z", "heading"):
        np.testing.assert_array_equal(getattr(a.states, f), getattr(b.states, f))
    np.testing.assert_array_equal(a.rewards, b.rewards)


def test_a_zero_disturbance_on_the_disturbed_path_flies_the_nominal_dynamics():
    """The disturbed code path with every std 0 (forced past the calm shortcut) moves the vehicle
    as the nominal model does, for the same actions."""
    nominal = env.make_params("env1")
    forced = nominal._replace(disturbance=dm.to_params(Disturbance(), float(nominal.altitude)))
    actions = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, 40), jnp.float32)
    s0 = env.state_at(150.0, 150.0, 0.3, nominal)
    s1 = env.state_at(150.0, 150.0, 0.3, forced, jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    for a in actions:
        _, s0, r0, _, _ = step(None, s0, a, nominal)
        _, s1, r1, _, _ = step(None, s1, a, forced)
    for f in ("x", "y", "z", "heading"):
        assert float(getattr(s1, f)) == pytest.approx(float(getattr(s0, f)), abs=1e-4)
    np.testing.assert_allclose(np.asarray(s1.estimate.wind), np.asarray(nominal.wind), atol=1e-3)


def test_the_estimator_converges_to_a_constant_wind():
    """A hand-made flight: no scenario wind, an unknown constant wind of (2, -1.5) m/s, no shear,
    a nominal vehicle, a weaving flight. The estimate's error falls as exp(-t / T): below 5.5%
    of the initial error after 3 T = 15 s and below 0.1 m/s after 40 s."""
    p = env.make_params("env1")._replace(wind=jnp.zeros(2, jnp.float32))
    p = env.with_disturbance(p, Disturbance(wind_bias_std=1.0))
    s = env.state_at(200.0, 200.0, 0.0, p, jax.random.PRNGKey(0))
    s = s._replace(disturbance=s.disturbance._replace(wind_bias=jnp.asarray([2.0, -1.5], jnp.float32)))
    truth = np.array([2.0, -1.5])
    e0 = np.linalg.norm(np.asarray(s.estimate.wind) - truth)
    errors = []
    step = jax.jit(env.step)
    for t in range(40):
        _, s, _, _, _ = step(None, s, jnp.float32(0.6 * math.sin(t / 4)), p)
        errors.append(np.linalg.norm(np.asarray(s.estimate.wind) - truth))
    assert e0 == pytest.approx(2.5)
    assert errors[14] / e0 < 0.055 and errors[14] / e0 > 0.045  # exp(-3) = 0.0498
    assert errors[-1] < 0.1
    assert float(s.estimate.sink_rate) == pytest.approx(float(p.vehicle.sink_rate), rel=1e-4)


@pytest.mark.slow
def test_the_same_seed_gives_every_planner_the_same_disturbance():
    p = _params("env2", load_disturbance("moderate"))
    starts = rollout.random_starts(jax.random.PRNGKey(2), 16, p)
    keys = evaluation.draw_disturbance_keys(p, 16, 123)
    np.testing.assert_array_equal(np.asarray(keys), np.asarray(evaluation.draw_disturbance_keys(p, 16, 123)))
    assert not np.array_equal(np.asarray(keys), np.asarray(evaluation.draw_disturbance_keys(p, 16, 124)))

    def steady(_, obs):
        return jnp.float32(0.4)

    a = rollout.to_numpy(rollout.fly(guidance_policy, None, p, starts, disturbance_keys=keys))
    b = rollout.to_numpy(rollout.fly(steady, None, p, starts, disturbance_keys=keys))
    c = rollout.to_numpy(
        rollout.fly(guidance_policy, None, p, starts, disturbance_keys=evaluation.draw_disturbance_keys(p, 16, 124))
    )
    da, db, dc = a.states.disturbance, b.states.disturbance, c.states.disturbance
    np.testing.assert_array_equal(da.wind_bias[0], db.wind_bias[0])
    np.testing.assert_array_equal(da.airspeed_scale[0], db.airspeed_scale[0])
    # the gust sequence does not depend on what the planner does (compare while both fly)
    both = a.alive[:20].all(0) & b.alive[:20].all(0)
    assert both.any()
    np.testing.assert_array_equal(da.gust[:20, both], db.gust[:20, both])
    assert not np.allclose(da.wind_bias[0], dc.wind_bias[0])


def test_the_true_wind_does_not_leak_into_the_observation():
    p = _params("env2", load_disturbance("strong"))
    s = env.state_at(300.0, 200.0, 1.0, p, jax.random.PRNGKey(0))
    for _ in range(5):
        _, s, _, _, _ = env.step(None, s, jnp.float32(0.3), p)
    obs = np.asarray(env.observation(s, p))
    # another hidden truth, the same measurements and estimate: the same observation
    other = env.state_at(300.0, 200.0, 1.0, p, jax.random.PRNGKey(99)).disturbance
    other = other._replace(wind_bias=other.wind_bias + 3.0, gust=other.gust - 2.0, sink_scale=jnp.float32(0.8))
    np.testing.assert_array_equal(obs, np.asarray(env.observation(s._replace(disturbance=other), p)))
    # ... while the estimate does reach it (so this test can fail)
    moved = s._replace(estimate=s.estimate._replace(wind=s.estimate.wind + 1.0))
    assert not np.array_equal(obs, np.asarray(env.observation(moved, p)))
    i = env.OBS_NAMES.index("wind_x")
    assert obs[i] == pytest.approx(float(s.estimate.wind[0]) / float(p.vehicle.airspeed), rel=1e-6)


@pytest.mark.slow
def test_per_flight_errors_are_truncated_and_sized_into_the_rollout():
    p = _params("env1", Disturbance(sink_rate_rel_std=0.2, airspeed_rel_std=0.2))
    fds = jax.vmap(lambda k: dm.draw(k, p.disturbance))(jax.random.split(jax.random.PRNGKey(0), 20000))
    assert float(fds.sink_scale.min()) >= 1 - 3 * 0.2 - 1e-6 and float(fds.airspeed_scale.max()) <= 1 + 0.6 + 1e-6
    # the rollout is long enough for the slowest vehicle: a flight at 40% of the sink rate lands in it
    assert env.max_steps(p) == math.ceil(500.0 / (3.7 * 0.4) - 1e-6)
    s = env.state_at(400.0, 400.0, 0.0, p, jax.random.PRNGKey(0))
    s = s._replace(disturbance=s.disturbance._replace(sink_scale=jnp.float32(0.4), airspeed_scale=jnp.float32(1.0)))
    states = jax.tree_util.tree_map(lambda a: a[None], s)
    r = rollout.rollout(lambda _, obs: jnp.float32(1.0), None, p, states, env.max_steps(p))
    assert int(r.outcome[0]) == env.LANDED


@pytest.mark.parametrize(
    "text, field",
    [
        ("gust_std = -1.0\n", "gust_std"),
        ("wind_bias_std = nan\n", "wind_bias_std"),
        ("gust_std = 0.5\n", "gust_time_constant"),
        ("shear = 'strong'\n", "shear"),
        ("gusts = 1.0\n", "gusts"),
        ("airspeed_rel_std = 0.5\n", "airspeed_rel_std"),
        ("wind_bias_std = [1.0\n", None),
    ],
)
def test_bad_disturbance_files_are_refused_with_one_line(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DisturbanceError) as exc:
        load_disturbance(path)
    message = str(exc.value)
    assert "\n" not in message and str(path) in message
    if field:
        assert f"field '{field}'" in message
    else:
        assert "not valid TOML" in message


def test_a_missing_disturbance_names_the_shipped_ones():
    with pytest.raises(DisturbanceError, match="shipped disturbances: calm, moderate, strong"):
        load_disturbance("windy")


def test_evaluate_refuses_a_bad_disturbance_file_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("gust_std = 1.0\n")
    assert cli_main(["evaluate", "--tests", "5", "--disturbance", str(path)]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "gust_time_constant" in lines[0] and "Traceback" not in err


@pytest.mark.slow
def test_gym_env_flies_a_disturbance_and_pickles_it():
    import pickle

    import gymnasium as gym

    e = gym.make("parafoil_rl/Env2-v0", disturbance="moderate", max_episode_steps=400)
    obs, _ = e.reset(seed=4)
    first = e.unwrapped.state.disturbance.wind_bias
    e2 = pickle.loads(pickle.dumps(e.unwrapped))
    np.testing.assert_array_equal(np.asarray(e2.state.disturbance.wind_bias), np.asarray(first))
    for _ in range(10):
        obs, r, term, trunc, info = e.step(np.array([0.2]))
        if term:
            break
    s = e.unwrapped.state
    assert s.estimate is not None and np.isfinite(obs).all()
    # the packed key survives the float32 round trip exactly
    fresh = env.state_at(0.0, 0.0, 0.0, e.unwrapped.params, jax.random.PRNGKey(2**31 - 5))
    from parafoil_rl.sim.gym_env import _pack, _unpack

    np.testing.assert_array_equal(np.asarray(_unpack(_pack(fresh)).disturbance.key), np.asarray(fresh.disturbance.key))


def test_a_name_the_os_refuses_is_a_clear_error_not_a_crash():
    from parafoil_rl.sim.disturbance import DisturbanceError, load_disturbance

    with pytest.raises(DisturbanceError, match="no such file"):
        load_disturbance("9" * 300)  # longer than a file name may be (ENAMETOOLONG)
