"""SB3VecEnv: SB3's VecEnv API (same-step autoreset) over the fast vector env (next-step autoreset).

The protocol tests run without stable-baselines3 and check the adapter against the vector env
and the single env it is built from; the last ones need stable-baselines3 and are skipped without.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from parafoil_rl.sim import env as functional_env
from parafoil_rl.sim.gym_env import ParafoilEnv, make_vec_env
from parafoil_rl.sim.sb3_vec_env import SB3VecEnv

N = 6
K = functional_env.OBS_SIZE


@pytest.fixture(scope="module")
def adapter(open_toml):
    """One adapter for the tests that re-seed it (building one compiles its reset: seconds)."""
    return SB3VecEnv(N, open_toml)


def _actions(steps: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, N, 1)).astype(np.float32)


def _starts(venv) -> np.ndarray:
    """(x, y, heading) of every env's current state."""
    s = venv.env_states
    return np.stack([np.asarray(s.x), np.asarray(s.y), np.asarray(s.heading)], axis=1)


def test_spaces_shapes_and_dtypes(adapter):
    e = adapter
    assert e.num_envs == N
    assert e.observation_space.shape == (K,) and e.observation_space.dtype == np.float32
    assert e.action_space.shape == (1,) and e.action_space.dtype == np.float32
    obs = e.reset()
    assert obs.shape == (N, K) and obs.dtype == np.float32
    obs, rewards, dones, infos = e.step(np.zeros((N, 1), np.float32))
    assert obs.shape == (N, K) and obs.dtype == np.float32
    assert rewards.shape == (N,) and rewards.dtype == np.float32
    assert dones.shape == (N,) and dones.dtype == np.bool_
    assert isinstance(infos, list) and len(infos) == N and all(isinstance(i, dict) for i in infos)
    with pytest.raises(ValueError, match="finite"):
        e.step(np.full((N, 1), np.nan, np.float32))
    with pytest.raises(RuntimeError, match="step_async"):
        e.step_wait()


def test_every_flight_matches_the_single_env_flown_with_the_same_actions(adapter, open_toml):
    """Terminal observations, rewards and dones are the single env's; each reset observation is
    the single env's first observation from the start the adapter restarted at."""
    e = adapter
    e.seed(1)
    obs = e.reset()
    replicas = [ParafoilEnv(open_toml) for _ in range(N)]
    for i, (r, start) in enumerate(zip(replicas, _starts(e.venv))):
        np.testing.assert_allclose(obs[i], r.reset(options={"start": start})[0], rtol=1e-5, atol=1e-5)
    ends = 0
    for a in _actions(80):
        obs, rewards, dones, infos = e.step(a)
        starts = _starts(e.venv)
        for i, r in enumerate(replicas):
            o, reward, terminated, _, info = r.step(a[i])
            assert dones[i] == terminated and infos[i]["TimeLimit.truncated"] is False
            np.testing.assert_allclose(rewards[i], reward, rtol=1e-5, atol=1e-5)
            if not terminated:
                assert "terminal_observation" not in infos[i]
                np.testing.assert_allclose(obs[i], o, rtol=1e-5, atol=1e-5)
                continue
            ends += 1
            np.testing.assert_allclose(infos[i]["terminal_observation"], o, rtol=1e-5, atol=1e-5)
            assert infos[i]["outcome"] == info["outcome"]
            assert ("landing_error" in infos[i]) == ("landing_error" in info)
            if "landing_error" in info:
                assert infos[i]["landing_error"] == pytest.approx(info["landing_error"], abs=1e-3)
            first, _ = r.reset(options={"start": starts[i]})
            np.testing.assert_allclose(obs[i], first, rtol=1e-5, atol=1e-5)
            assert not np.allclose(obs[i], o)
    assert ends >= 2 * N  # every env ended (and restarted) at least twice in 80 steps of 33-step flights


def _vector_events(venv, actions):
    """Per env, (obs, reward, done) of each step up to its first reset step, then the reset's obs."""
    events, dropped = [[] for _ in range(N)], np.zeros(N, bool)
    prev_done = np.zeros(N, bool)
    for a in actions:
        obs, reward, terminated, truncated = (np.asarray(x) for x in venv.step(a)[:4])
        for i in np.flatnonzero(~dropped):
            if prev_done[i]:  # the idle reset step of next-step autoreset: the new flight's first obs
                events[i].append(("reset", obs[i]))
                dropped[i] = True
            else:
                events[i].append(("step", obs[i], reward[i], terminated[i] | truncated[i]))
        prev_done = terminated | truncated
    return events


def _adapter_events(e, actions):
    events, ended = [[] for _ in range(N)], np.zeros(N, bool)
    for a in actions:
        obs, rewards, dones, infos = e.step(a)
        for i in np.flatnonzero(~ended):
            final = infos[i]["terminal_observation"] if dones[i] else obs[i]
            events[i].append(("step", final, rewards[i], dones[i]))
            if dones[i]:
                events[i].append(("reset", obs[i]))
                ended[i] = True
    return events


def test_same_numbers_as_the_vector_env_less_its_idle_reset_steps(adapter, open_toml):
    """Same seed, same actions: every env's first flight, its end and the next flight's first
    observation (the same start drawn, one step earlier) are exactly the vector env's."""
    const = np.linspace(-1.0, 1.0, N, dtype=np.float32)[:, None]  # per env, so a shift of one step changes nothing
    actions = np.repeat(const[None], 45, axis=0)
    venv = make_vec_env(N, open_toml)
    obs_v, _ = venv.reset(seed=4)
    e = adapter
    e.seed(4)
    np.testing.assert_array_equal(e.reset(), np.asarray(obs_v))
    ours, theirs = _adapter_events(e, actions), _vector_events(venv, actions)
    for i in range(N):
        assert ours[i][-1][0] == "reset", f"env {i} did not end in 45 steps"
        assert len(ours[i]) == len(theirs[i]), f"env {i}"
        for a, b in zip(ours[i], theirs[i]):
            assert a[0] == b[0]
            for x, y in zip(a[1:], b[1:]):
                np.testing.assert_array_equal(x, y)


def test_truncation_sets_the_time_limit_flag_and_restarts(open_toml):
    """A limit of 5 steps (flights of 33): every flight still flying at 5 steps is truncated, the
    final observation is the single env's after 5 steps, and the restarted flights count anew."""
    e = SB3VecEnv(N, open_toml, max_episode_steps=5)
    starts = [(200.0, 150.0 + 20 * i, 0.3 * i) for i in range(N)]  # mid-area: no crash in 5 steps
    e.set_options([{"start": s} for s in starts])
    e.reset()
    replicas = [ParafoilEnv(open_toml) for _ in range(N)]
    for r, s in zip(replicas, starts):
        r.reset(options={"start": s})
    a, age, truncations = np.zeros((N, 1), np.float32), np.zeros(N, int), 0
    for t in range(1, 21):
        obs, _, dones, infos = e.step(a)
        age += 1
        if t <= 5:
            single = np.stack([r.step(a[i])[0] for i, r in enumerate(replicas)])
        if t == 5:
            assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
            np.testing.assert_allclose(np.stack([i["terminal_observation"] for i in infos]), single, atol=1e-5)
        for i, info in enumerate(infos):  # a restarted flight may start near the edge and crash
            ended = info.get("outcome", "flying")
            assert dones[i] == (age[i] == 5 or ended != "flying")
            assert info["TimeLimit.truncated"] == (dones[i] and ended == "flying")
            if dones[i]:
                assert not np.allclose(obs[i], info["terminal_observation"])
        truncations += sum(i["TimeLimit.truncated"] for i in infos)
        age[dones] = 0
        assert (np.asarray(e.venv.steps) == age).all()
    assert truncations >= N + 2


def test_a_landing_at_the_time_limit_is_not_a_truncation(adapter):
    """The default limit is the flight's length: a flight that lands on its last step terminated."""
    e = adapter
    e.seed(3)
    e.reset()
    landed = 0
    for a in _actions(40, seed=3):
        _, _, dones, infos = e.step(a)
        for i in np.flatnonzero(dones):
            assert infos[i]["TimeLimit.truncated"] is False
            landed += infos[i]["outcome"] == "landed"
    assert landed >= 1


def _run(e, seed, actions):
    e.seed(seed)
    out = [e.reset()]
    for a in actions:
        obs, rewards, dones, infos = e.step(a)
        out += [obs, rewards, dones] + [i["terminal_observation"] for i in infos if "terminal_observation" in i]
    return out


def test_the_same_seed_gives_the_same_numbers(adapter, open_toml):
    e, actions = adapter, _actions(50)
    a, b, c = _run(e, 7, actions), _run(SB3VecEnv(N, open_toml), 7, actions), _run(e, 8, actions)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])
    assert e.seed(7) == [7 + i for i in range(N)]  # SB3's convention; the batch's key is the first


def test_start_options_attributes_and_pickle(adapter):
    e = adapter
    starts = [(100.0 + 10 * i, 200.0, 0.5) for i in range(N)]
    e.set_options([{"start": s} for s in starts])
    e.reset()
    np.testing.assert_allclose(_starts(e.venv), starts, rtol=1e-6)
    e.set_options([{"start": starts[0]}] + [{}] * (N - 1))
    with pytest.raises(ValueError, match="every env"):
        e.reset()
    assert e.get_attr("num_envs") == [N] * N and e.get_attr("render_mode", indices=[1, 2]) == [None, None]
    assert e.env_is_wrapped(object) == [False] * N and e.has_attr("scenario")
    e.set_attr("my_flag", 3)
    assert e.get_attr("my_flag", indices=0) == [3]
    with pytest.raises(ValueError, match="all of them"):
        e.set_attr("my_flag", 4, indices=[0])
    e.reset()
    e.step(np.zeros((N, 1), np.float32))
    f = pickle.loads(pickle.dumps(e))
    a = _actions(3)[0]
    for x, y in zip(e.step(a)[:3], f.step(a)[:3]):
        np.testing.assert_array_equal(x, y)


def test_renders_one_view_of_every_flight(open_toml):
    e = SB3VecEnv(N, open_toml, render_mode="rgb_array")
    e.reset()
    image = e.render()
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    with pytest.warns(UserWarning, match="rgb_array"):
        assert SB3VecEnv.from_vector_env(make_vec_env(N, open_toml)).render() is None


# -- with stable-baselines3 -----------------------------------------------------------------------


def test_sb3_accepts_it_as_a_vec_env_and_its_wrappers_run(adapter, open_toml):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env
    from stable_baselines3.common.utils import check_for_correct_spaces
    from stable_baselines3.common.vec_env import VecCheckNan, VecEnv, VecMonitor

    e = adapter
    assert isinstance(e, VecEnv) and isinstance(e, SB3VecEnv)
    check_for_correct_spaces(e, ParafoilEnv(open_toml).observation_space, ParafoilEnv(open_toml).action_space)
    check_env(ParafoilEnv(open_toml), warn=False)  # SB3's checker takes single envs: the one whose spaces these are
    venv = VecCheckNan(VecMonitor(e), raise_exception=True)
    venv.seed(0)
    venv.reset()
    lengths = []
    for a in _actions(70):
        _, _, dones, infos = venv.step(a)
        lengths += [infos[i]["episode"]["l"] for i in np.flatnonzero(dones)]
    assert len(lengths) >= N and max(lengths) <= 33


@pytest.mark.slow
def test_td3_trains_on_it_and_stores_the_terminal_observations(adapter):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import TD3

    model = TD3("MlpPolicy", adapter, buffer_size=3000, learning_starts=100, seed=0).learn(500)
    buf = model.replay_buffer
    rows = buf.pos - 1  # transition t's next observation is row t + 1's observation, unless t ended
    done = buf.dones[:rows].astype(bool)
    same = np.all(buf.next_observations[:rows] == buf.observations[1 : rows + 1], axis=-1)
    assert done.sum() >= N and model.num_timesteps >= 500
    assert same[~done].all() and not same[done].any()
