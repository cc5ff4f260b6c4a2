"""The Gymnasium face: contract, registration, determinism, equivalence with the functional env."""

import math

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import parafoil_rl  # noqa: F401  (registers the ids)
from parafoil_rl.sim import env as functional_env
from parafoil_rl.sim.gym_env import ParafoilEnv


@pytest.fixture(scope="module")
def env():
    return ParafoilEnv("env1")


def test_check_env_passes():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the infinite Box bounds are intended
        check_env(ParafoilEnv("env2", render_mode="rgb_array"))


def test_registered_ids(tmp_path):
    e1 = gym.make("parafoil_rl/Env1-v0")
    e2 = gym.make("parafoil_rl/Env2-v0")
    assert e1.unwrapped.scenario.name == "env1" and e2.unwrapped.scenario.name == "env2"
    p = tmp_path / "mine.toml"
    p.write_text(open(parafoil_rl.sim.scenario.scenario_path("env2")).read().replace('name = "env2"', 'name = "mine"'))
    e3 = gym.make("parafoil_rl/Parafoil-v0", scenario=str(p))
    assert e3.unwrapped.scenario.name == "mine"
    assert e1.observation_space.shape == (functional_env.OBS_SIZE,) and e1.action_space.shape == (1,)


def _episode(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], np.float32))
        out.append(np.append(obs, r))
        assert trunc is False
        if term:
            break
    return out


def test_same_seed_same_episode(env):
    acts = np.sin(np.arange(60) * 0.3)
    a, b = _episode(env, 7, acts), _episode(env, 7, acts)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = _episode(env, 8, acts)
    assert not np.array_equal(a[0], c[0])


def test_functional_and_gym_faces_agree(env):
    params = functional_env.make_params("env1")
    start = (150.0, 150.0, 0.4)
    acts = np.clip(np.cos(np.arange(functional_env.max_steps(params)) * 0.1), -1, 1).astype(np.float32)
    obs, info = env.reset(options={"start": start})
    s = functional_env.state_at(*start, params)
    np.testing.assert_allclose(obs, np.asarray(jax.jit(functional_env.observation)(s, params)), atol=1e-5)
    step = jax.jit(lambda s, a: functional_env.step(None, s, a, params))
    for a in acts:
        o_f, s, r_f, d_f, _ = step(s, jnp.float32(a))
        o_g, r_g, term, _, info = env.step(np.array([a]))
        np.testing.assert_allclose(info["position"], [float(s.x), float(s.y), float(s.z)], atol=1e-4)
        np.testing.assert_allclose(o_g, np.asarray(o_f), atol=1e-5)
        assert r_g == pytest.approx(float(r_f), abs=1e-4)
        assert term == bool(d_f)
        if term:
            break
    assert term


def test_nan_and_inf_actions_raise(env):
    env.reset(seed=0)
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([bad], np.float32))
    with pytest.raises(ValueError, match="single number"):
        env.step(np.array([0.1, 0.2]))


def test_out_of_range_actions_are_clipped(env):
    start = {"start": (250.0, 250.0, 0.0)}
    env.reset(options=start)
    o1, r1, *_, i1 = env.step(np.array([5.0]))
    env.reset(options=start)
    o2, r2, *_, i2 = env.step(np.array([1.0]))
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2 and o1[functional_env.OBS_NAMES.index("previous_action")] == 1.0


def test_reset_start_option_and_bad_starts(env):
    obs, info = env.reset(options={"start": (123.0, 456.0, 3 * math.pi)})
    np.testing.assert_allclose(info["position"], [123.0, 456.0, 500.0], atol=1e-4)
    assert info["heading"] == pytest.approx(math.pi, abs=1e-5)
    with pytest.raises(ValueError, match="inside no-fly zone"):
        env.reset(options={"start": (100.0, 200.0, 0.0)})
    with pytest.raises(ValueError, match="outside the area"):
        env.reset(options={"start": (600.0, 200.0, 0.0)})
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"start": (float("nan"), 200.0, 0.0)})
    with pytest.raises(ValueError):
        env.reset(options={"start": (1.0, 2.0)})


def test_info_keys_and_final_outcome(env):
    obs, info = env.reset(options={"start": (396.25, 150.0, math.pi / 2)})
    assert set(info) == {"position", "heading"}
    term = False
    n = 0
    while not term:
        obs, r, term, trunc, info = env.step(np.array([0.0]))
        n += 1
        assert isinstance(info["position"], np.ndarray) and info["position"].shape == (3,)
        assert isinstance(info["heading"], float)
        if not term:
            assert "outcome" not in info
    # straight north for 135 s from y = 150 leaves the area at y = 500 after ~47 s
    assert info["outcome"] == "out_of_area" and "landing_error" not in info and n < 60
    with pytest.raises(RuntimeError):
        env.step(np.array([0.0]))
    # a circling flight in the open lands
    env.reset(options={"start": (400.0, 300.0, 0.0)})
    term = False
    while not term:
        obs, r, term, trunc, info = env.step(np.array([1.0]))
    assert info["outcome"] == "landed" and info["landing_error"] == pytest.approx(
        math.hypot(info["position"][0] - 400, info["position"][1] - 400), abs=1e-3
    )
    assert info["position"][2] == 0.0


def test_preview_reward_does_not_change_state(env):
    env.reset(options={"start": (200.0, 300.0, 1.0)})
    before = env.state
    pr = env.preview_reward(np.array([0.4]))
    after = env.state
    for a, b in zip(before, after):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    _, r, *_ = env.step(np.array([0.4]))
    assert pr == pytest.approx(r, abs=1e-6)
    with pytest.raises(ValueError):
        env.preview_reward(np.array([np.nan]))


def test_render_rgb_array():
    e = ParafoilEnv("env1", render_mode="rgb_array")
    e.reset(seed=1)
    e.step(np.array([0.0]))
    img = e.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    with pytest.raises(ValueError):
        ParafoilEnv("env1", render_mode="human")


def test_render_leaves_the_matplotlib_backend_alone():
    import matplotlib

    before = matplotlib.get_backend()
    e = ParafoilEnv("env1", render_mode="rgb_array")
    e.reset(seed=2)
    e.render()
    assert matplotlib.get_backend() == before
    assert ParafoilEnv.metadata["render_fps"] > 0


def test_spec_has_max_episode_steps_and_env_pickles():
    import pickle

    e = gym.make("parafoil_rl/Env1-v0")
    assert e.spec.max_episode_steps == functional_env.max_steps(functional_env.make_params("env1"))
    e.reset(seed=5)
    e.step(np.array([0.3]))
    clone = pickle.loads(pickle.dumps(e))
    for a in (0.1, -0.7, 0.5):
        o1, r1, *_ = e.step(np.array([a]))
        o2, r2, *_ = clone.step(np.array([a]))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def _vec(n):
    return gym.make_vec("parafoil_rl/Env1-v0", num_envs=n, vectorization_mode="vector_entry_point")


def test_vector_env_matches_single_and_functional_env(env):
    params = functional_env.make_params("env1")
    starts = np.array([[150.0, 150.0, 0.4], [396.25, 150.0, math.pi / 2], [400.0, 300.0, 0.0]])
    n_steps = functional_env.max_steps(params)
    acts = np.clip(np.cos(np.arange(n_steps)[:, None] * np.array([0.1, 0.0, 0.05])), -1, 1).astype(np.float32)
    acts[:, 2] = 1.0
    v = _vec(3)
    assert v.spec.max_episode_steps == n_steps and v.unwrapped.time_limit == n_steps
    obs_v, _ = v.reset(options={"start": starts})
    rows = []
    for t in range(n_steps):
        o, r, term, trunc, info = v.step(jnp.asarray(acts[t, :, None]))
        rows.append((np.asarray(o), np.asarray(r), np.asarray(term), np.asarray(info["outcome"])))
    step = jax.jit(lambda s, a: functional_env.step(None, s, a, params))
    for i, start in enumerate(starts):
        o_g, _ = env.reset(options={"start": tuple(start)})
        np.testing.assert_allclose(np.asarray(obs_v[i]), o_g, rtol=0, atol=1e-6)
        s = functional_env.state_at(*start, params)
        for t in range(n_steps):
            o_g, r_g, term, _, info = env.step(acts[t, i : i + 1])
            o_f, s, r_f, d_f, _ = step(s, jnp.float32(acts[t, i]))
            # batched and single compilations may differ in the last bit (XLA fuses them differently)
            np.testing.assert_allclose(rows[t][0][i], o_g, rtol=0, atol=1e-5)
            np.testing.assert_allclose(rows[t][0][i], np.asarray(o_f), rtol=0, atol=1e-5)
            assert rows[t][1][i] == pytest.approx(r_g, abs=1e-4) and r_g == pytest.approx(float(r_f), abs=1e-4)
            assert bool(rows[t][2][i]) == term == bool(d_f)
            if term:
                assert functional_env.OUTCOMES[rows[t][3][i]] == info["outcome"]
                break
    outcomes = [info_row[3] for info_row in rows]
    assert functional_env.OUTCOMES[outcomes[-1][2]] in ("landed", "flying")  # the circling flight lands at the end


def test_vector_env_autoresets_on_the_next_step():
    v = _vec(2)
    # env 0 leaves the area at step 14, env 1 at step 47: no reset (a random start) comes before
    # env 0's end, so env 1 cannot end with it (with the two swapped, env 1's random second flight did, at times)
    starts = np.array([[400.0, 300.0, 0.0], [396.25, 150.0, math.pi / 2]])
    v.reset(seed=0, options={"start": starts})
    a = jnp.zeros((2, 1))
    for _ in range(200):
        o, r, term, trunc, info = v.step(a)
        if bool(term[0]):
            break
    assert bool(term[0]) and not bool(term[1]) and not bool(trunc[0])
    o2, r2, term2, trunc2, _ = v.step(a)
    # env 0 restarts (reward 0, a fresh start at the scenario altitude), env 1 flies on
    assert float(r2[0]) == 0.0 and not bool(term2[0])
    state = np.asarray(v.unwrapped.state)
    assert state[0, 2] == pytest.approx(500.0) and state[1, 2] < 500.0
    assert float(r2[1]) != 0.0


@pytest.mark.slow
def test_vector_env_seeding_pickling_and_bad_input():
    import pickle

    v1, v2 = _vec(8), _vec(8)
    o1, _ = v1.reset(seed=3)
    o2, _ = v2.reset(seed=3)
    np.testing.assert_array_equal(np.asarray(o1), np.asarray(o2))
    a = jnp.full((8, 1), 0.2)
    v1.step(a)
    clone = pickle.loads(pickle.dumps(v1))
    np.testing.assert_array_equal(np.asarray(v1.step(a)[0]), np.asarray(clone.step(a)[0]))
    with pytest.raises(ValueError, match="shape"):
        v1.reset(options={"start": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="no-fly zone"):
        v1.reset(options={"start": np.tile([100.0, 200.0, 0.0], (8, 1))})
    with pytest.raises(ValueError, match="unknown reset option"):
        v1.reset(options={"bogus": 1})


@pytest.mark.parametrize("bad, words", [("x", "number"), ([0.1, 0.2], "single number"), (float("nan"), "finite")])
def test_the_single_env_refuses_a_bad_action_in_one_valueerror(bad, words):
    e = gym.make("parafoil_rl/Env1-v0")
    e.reset(seed=0)
    with pytest.raises(ValueError, match=words):
        e.step(bad)


@pytest.mark.parametrize(
    "bad, words",
    [(np.zeros((3, 1)), r"shape \(4, 1\) or \(4,\)"), (np.array([0.0, np.nan, 0.0, 0.0]), "finite"), ("x", "numbers")],
)
def test_the_vector_env_refuses_what_the_single_env_refuses(bad, words):
    v = gym.make_vec("parafoil_rl/Env1-v0", num_envs=4, vectorization_mode="vector_entry_point")
    v.reset(seed=0)
    with pytest.raises(ValueError, match=words):
        v.step(bad)
    obs, *_ = v.step(np.zeros((4, 1), np.float32))  # and it still steps
    assert np.isfinite(np.asarray(obs)).all()


@pytest.mark.parametrize("bad", [np.zeros(2), "abc", np.array([1 + 2j])])
def test_the_functional_step_refuses_a_wrong_shape_or_type_at_trace_time(bad):
    from parafoil_rl import env

    p = env.make_params("env1")
    _, s = env.reset(jax.random.PRNGKey(0), p)
    with pytest.raises(ValueError, match="action must be"):
        env.step(None, s, bad, p)


def test_the_6dof_plant_flies_through_the_gymnasium_faces_as_plant_env_does():
    """gymnasium.make(..., plant="6dof"): the single env steps plant_env.step (the same flight,
    observation and reward), the vector env flies it batched, both pickle, the shield refuses it."""
    import pickle

    from parafoil_rl.sim import plant_env
    from parafoil_rl.wrappers import Shield, VectorShield

    single = gym.make("parafoil_rl/Env1-v0", plant="6dof")
    obs, _ = single.reset(options={"start": (250.0, 250.0, 0.8)})
    pp = plant_env.make_params("env1")
    state = plant_env.state_at(250.0, 250.0, 0.8, pp)
    step = jax.jit(plant_env.step)
    np.testing.assert_allclose(obs, plant_env.observation(state, pp), atol=1e-6)
    actions = 0.5 * np.sin(np.arange(12) / 2.0).astype(np.float32)
    for a in actions:
        obs, reward, *_ = single.step(np.asarray([a]))
        ref_obs, state, ref_reward, _, _ = step(None, state, jnp.float32(a), pp)
        np.testing.assert_allclose(obs, ref_obs, atol=1e-4)  # float32 in two compiled programs
        assert reward == pytest.approx(float(ref_reward), abs=1e-3)
    face = single.unwrapped.state
    assert float(face.time) == pytest.approx(12.0) and abs(float(face.x) - float(state.flight.x)) < 1e-3
    back = pickle.loads(pickle.dumps(single.unwrapped))
    assert back.plant == "6dof" and back.func_env.state_size == single.unwrapped.func_env.state_size
    with pytest.raises(TypeError, match="6-DOF plant"):
        Shield(single)
    vec = gym.make_vec("parafoil_rl/Env1-v0", num_envs=3, vectorization_mode="vector_entry_point", plant="6dof")
    vobs, _ = vec.reset(seed=0)
    for _ in range(2):
        vobs, rewards, *_ = vec.step(np.zeros((3, 1), np.float32))
    assert vobs.shape == (3, functional_env.OBS_SIZE) and np.all(np.isfinite(rewards))
    assert float(vec.unwrapped.env_states.time[0]) == pytest.approx(2.0)
    with pytest.raises(TypeError, match="6-DOF plant"):
        VectorShield(vec)
    from parafoil_rl.sim.sb3_vec_env import SB3VecEnv

    sb3 = SB3VecEnv(2, "env1", plant="6dof")  # its own compiled step flies the plant too
    sb3.reset()
    sb3.step(np.zeros((2, 1), np.float32))
    assert sb3.venv.state.shape[-1] == vec.unwrapped.func_env.state_size
    with pytest.raises(ValueError, match="plant must be one of"):
        gym.make("parafoil_rl/Env1-v0", plant="9dof")
