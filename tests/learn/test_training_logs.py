"""What a run folder's logs say about time and steps (learn/training_run.py): per-episode wall
times within a chunk, TensorBoard against the global env step, a final evaluation, and a resume
that writes no row twice. The compiled chunk is replaced by a fake one (episodes of FLIGHT steps,
a few ms of wall time), so the driver's logging runs without compiling a training program."""

from __future__ import annotations

import csv
import struct
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.learn import agents
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.learn.loop import CHUNK_STEPS, StepLog
from parafoil_rl.sim import env

CHUNK, FLIGHT, EPISODES = 64, 20, 7  # chunks end at steps 64, 128, 192: 3 + 3 + 1 episodes (the last at 140)


def _config(**kw) -> agents.AgentConfig:
    base = {"episodes": EPISODES, "warmup_steps": 64, "buffer_size": 1000, "batch_size": 32, "hidden": [8, 8]}
    return agents.load_config("td3", {**base, **kw})


def _fake_chunk(config: agents.AgentConfig):
    """run_chunk of a run whose episodes last FLIGHT steps, as the compiled loop logs them."""

    def run_chunk(ts):
        time.sleep(0.01)
        steps, episodes = int(ts.steps), int(ts.episodes)
        live = min(CHUNK, config.episodes * FLIGHT - steps)
        step = steps + np.arange(CHUNK) + 1
        length = np.where(np.arange(CHUNK) < live, (step - 1) % FLIGHT + 1, 0).astype(np.int32)
        done = (length == FLIGHT) & (np.arange(CHUNK) < live)
        f = np.where(length > 0, -1.0 * length, np.nan).astype(np.float32)
        log = StepLog(
            done=done,
            ret=f,
            length=length,
            outcome=np.full(CHUNK, env.LANDED, np.int32),
            landing_error=np.full(CHUNK, 5.0, np.float32),
            sigma_mean=np.full(CHUNK, 0.1, np.float32),
            start=np.zeros((CHUNK, 3), np.float32),
            updated=np.zeros(CHUNK, bool),
            critic_loss=f,
            q_mean=f,
            actor_loss=f,
            actor_updated=np.zeros(CHUNK, bool),
            nonfinite=np.zeros(CHUNK, bool),
        )
        ts = ts._replace(steps=jnp.int32(steps + live), episodes=jnp.int32(episodes + int(done.sum())))
        return ts, log

    return run_chunk


@pytest.fixture()
def fake_training(monkeypatch):
    """`make_parafoil_train` with a zero initial state (no compile) and the fake chunk; the
    periodic evaluation returns fixed numbers. Yields the chunk sizes the runs asked for."""
    asked = []
    real = trainer.make_parafoil_train

    def make(config, params, chunk_steps=CHUNK_STEPS, demonstrations=None):
        asked.append(chunk_steps)
        template = jax.eval_shape(real(config, params, 1)[0], jax.random.PRNGKey(0))
        zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), template)
        return (lambda key: zeros), _fake_chunk(config)

    monkeypatch.setattr(trainer, "make_parafoil_train", make)
    monkeypatch.setattr(
        trainer, "periodic_eval", lambda actor, params, tests: dict.fromkeys(trainer.EVAL_FIELDS[2:], 0.5)
    )
    return asked


def _rows(path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _events(tb_dir) -> list:
    """Every event of the TensorBoard files in `tb_dir` (TFRecords: length, its CRC, data, CRC)."""
    from tensorboardX.proto import event_pb2

    events = []
    for path in sorted(tb_dir.glob("events.out.tfevents.*")):
        data, pos = path.read_bytes(), 0
        while pos < len(data):
            (n,) = struct.unpack("<Q", data[pos : pos + 8])
            events.append(event_pb2.Event.FromString(data[pos + 12 : pos + 12 + n]))
            pos += 12 + n + 4
    return events


def _scalar_steps(events, tag: str) -> list[int]:
    return [e.step for e in events if any(v.tag == tag for v in e.summary.value)]


@pytest.mark.filterwarnings("ignore:.*barely train")
def test_each_episode_has_its_own_wall_time_and_tensorboard_counts_env_steps(fake_training, open_scenario, tmp_path):
    run = tmp_path / "run"
    trainer.train(_config(), open_scenario, run, progress=False, chunk_steps=CHUNK, eval_every=10)
    rows = _rows(run / "episodes.csv")
    steps = [int(r["step"]) for r in rows]
    assert steps == [FLIGHT * (i + 1) for i in range(EPISODES)]
    wall = [float(r["wall_s"]) for r in rows]
    assert wall[0] < wall[1] < wall[2] < wall[3] < wall[4] < wall[5] < wall[6]  # 3 episodes end in chunk 1
    first_chunk = [float(r["chunk_steps_per_s"]) for r in rows[:3]]
    assert len(set(first_chunk)) == 1 and "steps_per_s" not in rows[0]  # a chunk's rate, named so
    # the chunk's wall time spread over its steps: the 1st, 2nd and 3rd episode end at 20, 40, 60 of 64
    np.testing.assert_allclose(wall[1] - wall[0], wall[2] - wall[1], rtol=1e-2, atol=2e-4)

    events = _events(run / "tb")
    assert _scalar_steps(events, "episode/return") == steps  # the global env step, not the episode
    assert _scalar_steps(events, "train/episode") == steps
    # fewer episodes than --eval-every: one evaluation, of the final policy, at the step where it ran
    assert [(r["episode"], r["step"]) for r in _rows(run / "eval.csv")] == [(str(EPISODES), str(EPISODES * FLIGHT))]
    assert _scalar_steps(events, "eval/lr10") == [EPISODES * FLIGHT]
    assert fake_training == [CHUNK]


@pytest.mark.filterwarnings("ignore:.*barely train")
def test_a_resume_writes_no_log_row_twice(fake_training, open_scenario, tmp_path, monkeypatch):
    """A kill after the final evaluation but before the final checkpoint: the resume cuts the logs
    back to the checkpoint (episode 6, step 128), evaluates once more at the end, and TensorBoard
    purges the killed session's events from step 129 on. A resume of the finished run adds nothing."""
    run, saves = tmp_path / "run", trainer.save_checkpoints

    class Killed(Exception):
        pass

    def save_but_the_last(out, state, config, scenario, episode, *a, **kw):
        if episode == EPISODES:
            raise Killed
        saves(out, state, config, scenario, episode, *a, **kw)

    monkeypatch.setattr(trainer, "save_checkpoints", save_but_the_last)
    with pytest.raises(Killed):
        trainer.train(
            _config(), open_scenario, run, progress=False, chunk_steps=CHUNK, eval_every=10, checkpoint_every=4
        )
    assert [r["episode"] for r in _rows(run / "eval.csv")] == [str(EPISODES)]
    monkeypatch.setattr(trainer, "save_checkpoints", saves)
    for purge in (2 * CHUNK + 1, EPISODES * FLIGHT + 1):  # the resume, then a resume of the finished run
        trainer.train(_config(), open_scenario, run, resume=True, progress=False, chunk_steps=CHUNK, eval_every=10)
        assert [r["episode"] for r in _rows(run / "episodes.csv")] == [str(i + 1) for i in range(EPISODES)]
        assert [(r["episode"], r["step"]) for r in _rows(run / "eval.csv")] == [(str(EPISODES), str(EPISODES * FLIGHT))]
        # purge_step, the checkpoint's env step + 1 (an event file of the same second and process is reused)
        assert purge in [e.step for e in _events(run / "tb") if e.HasField("session_log")]


def test_a_short_run_runs_in_smaller_chunks_and_old_logs_still_read(open_scenario, tmp_path):
    params = env.make_params(open_scenario)
    assert trainer.chunk_for(_config(), params, CHUNK_STEPS) == trainer.MIN_CHUNK  # 7 flights of up to 33 steps
    assert trainer.chunk_for(_config(episodes=100), params, CHUNK_STEPS) == 256  # 3300 steps at most: ~16 chunks
    assert trainer.chunk_for(_config(episodes=100), params, 100) == 100  # never more than asked
    assert trainer.chunk_for(_config(episodes=3000), params, CHUNK_STEPS) == CHUNK_STEPS
    old = tmp_path / "episodes.csv"  # a log of an older run: its chunk rate was called steps_per_s
    old.write_text("episode,step,return,wall_s,steps_per_s\n1,20,-3.5,1.25,812.0\n")
    (row,) = trainer.read_log(old, trainer.LOG_FIELDS, 10)
    assert (row["chunk_steps_per_s"], row["wall_s"], row["critic_loss"]) == ("812.0", "1.25", "")
