"""Nothing lost, nothing silent: crash-safe run folders, locks, loud numerics, resume checks,
budgets, bounds on inputs, and one-line errors for malformed files."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import OPEN_TOML

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.evaluation import rollout
from parafoil_rl.learn import agents
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.policy import checkpoint as ckpt
from parafoil_rl.policy import networks as nets
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import ScenarioError, load_scenario

REPO = Path(__file__).resolve().parents[2]
OPEN = OPEN_TOML.read_text()  # tests/data/open.toml, shared with tests/conftest.py
TINY = {"warmup_steps": 200, "buffer_size": 4000, "batch_size": 32, "hidden": [16, 16]}
TRAIN_ARGS = [
    "--algo", "td3", "--episodes", "24", "--seed", "3", "--set", "warmup_steps=200", "--set", "buffer_size=4000",
    "--set", "batch_size=32", "--set", "hidden=[16,16]", "--checkpoint-every", "4", "--chunk-steps", "64",
    "--eval-every", "0", "--quiet",
]  # fmt: skip


def tiny(algo="td3", **kw) -> agents.AgentConfig:
    return agents.load_config(algo, {**TINY, "episodes": 24, "seed": 3, **kw})


def _last_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --- checkpoints: a kill at any instant leaves one whole checkpoint ----------------------------


def _tree(v: float):
    return {"a": np.full((3, 2), v, np.float32), "b": np.arange(4, dtype=np.int32) + int(v)}


@pytest.mark.parametrize("point", ["before-rename:c.npz", "after-rename:c.npz", "before-rename:c.json"])
def test_a_save_cut_between_renames_leaves_the_old_or_the_new_checkpoint(tmp_path, monkeypatch, point):
    ckpt.save(tmp_path / "c", _tree(1.0), {"kind": "test", "episode": 1})

    class Killed(Exception):
        pass

    def fault(p):
        if p == point:
            raise Killed(p)

    monkeypatch.setattr(ckpt, "_fault", fault)
    with pytest.raises(Killed):
        ckpt.save(tmp_path / "c", _tree(2.0), {"kind": "test", "episode": 2})
    tree, manifest = ckpt.load(tmp_path / "c", _tree(0.0))
    expect = 1 if point.startswith("before-rename:c.npz") else 2  # the npz rename is the commit point
    assert manifest["episode"] == expect
    np.testing.assert_array_equal(tree["a"], _tree(float(expect))["a"])
    assert not list(tmp_path.glob("*.tmp*"))  # no temporary file left behind


def test_a_torn_or_altered_npz_is_still_refused_as_corrupt(tmp_path):
    ckpt.save(tmp_path / "c", _tree(1.0), {"kind": "test"})
    data = bytearray((tmp_path / "c.npz").read_bytes())
    data[len(data) // 3] ^= 0xFF
    (tmp_path / "c.npz").write_bytes(bytes(data))
    with pytest.raises(ckpt.CheckpointError, match="corrupt"):
        ckpt.load(tmp_path / "c", _tree(0.0))


def _cli(args, env_extra=None, timeout=300, cache=None):
    environ = {**os.environ, "PYTHONPATH": str(REPO / "src"), **(env_extra or {})}
    if cache:
        environ.update(JAX_COMPILATION_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    return subprocess.run(
        [sys.executable, "-m", "parafoil_rl.app.cli", *args],
        env=environ,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _arrays(stem: Path) -> dict:
    with np.load(stem.with_suffix(".npz"), allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k != ckpt.EMBEDDED}


def _same_run(a: Path, b: Path) -> None:
    for stem in ("policy", "checkpoint/state"):
        x, y = _arrays(a / stem), _arrays(b / stem)
        assert x.keys() == y.keys()
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=f"{stem}: {k}")

    def strip(path: Path) -> list[list[str]]:  # the log less its wall-clock columns
        rows = list(csv.reader(path.read_text().splitlines()))
        keep = [i for i, h in enumerate(rows[0]) if h not in ("wall_s", "chunk_steps_per_s")]
        return [[r[i] for i in keep] for r in rows]

    assert strip(a / "episodes.csv") == strip(b / "episodes.csv")


@pytest.mark.slow
def test_a_kill_between_the_renames_of_a_checkpoint_resumes_bit_identically(finished_run, tmp_path, monkeypatch):
    """The fault hook stops the run between the two renames of its 3rd state checkpoint (a kill
    there); the resumed run ends exactly where the unbroken one did."""
    seen = []

    class Killed(BaseException):
        pass

    def fault(point):
        seen.append(point)
        if point == "after-rename:state.npz" and seen.count(point) == 3:
            raise Killed(point)

    monkeypatch.setattr(ckpt, "_fault", fault)
    run = tmp_path / "fault"
    scenario = load_scenario(finished_run / "open.toml")
    with pytest.raises(Killed):
        trainer.train(tiny(), scenario, run, progress=False, chunk_steps=64, checkpoint_every=4, keep_buffer=True)
    assert ckpt.read_manifest(run / "checkpoint" / "state")["episode"] > ckpt.read_manifest(run / "policy")["episode"]
    monkeypatch.setattr(ckpt, "_fault", lambda point: None)
    trainer.train(tiny(), scenario, run, resume=True, progress=False, chunk_steps=64, keep_buffer=True)
    _same_run(finished_run / "run", run)


def test_a_kill_between_the_last_state_and_policy_saves_still_gives_the_final_policy(
    finished_run, tmp_path, monkeypatch
):
    """The state checkpoint is saved before the policy: a kill between them at the end of the run
    leaves the policy one checkpoint behind, and the resume (with nothing left to train) catches up."""
    import shutil

    run = tmp_path / "lagging"
    shutil.copytree(finished_run / "run", run)
    stale = nets.init_actor(jax.random.PRNGKey(9), env.OBS_SIZE, tiny().hidden)
    ckpt.save(run / "policy", stale, trainer.policy_manifest(tiny(), load_scenario(finished_run / "open.toml"), 20))
    trainer.train(tiny(), load_scenario(finished_run / "open.toml"), run, resume=True, progress=False, chunk_steps=64)
    _same_run(finished_run / "run", run)


@pytest.mark.slow
def test_sigkill_at_a_random_instant_then_resume_is_bit_identical(finished_run, tmp_path):
    cache = tmp_path / "jaxcache"
    run = tmp_path / "random"
    environ = {**os.environ, "PYTHONPATH": str(REPO / "src"), "JAX_COMPILATION_CACHE_DIR": str(cache)}
    environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    args = ["--scenario", str(finished_run / "open.toml"), "--out", str(run), "--keep-buffer", *TRAIN_ARGS]
    proc = subprocess.Popen(
        [sys.executable, "-m", "parafoil_rl.app.cli", "train", *args],
        env=environ,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    while not (run / "checkpoint" / "state.json").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(float(np.random.default_rng().uniform(0.0, 0.3)))  # a random instant after the first checkpoint
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    again = ["--resume", str(run), "--quiet"] if trainer.has_checkpoint(run) else args
    r = _cli(["train", *again], cache=cache)
    assert r.returncode == 0, r.stderr
    _same_run(finished_run / "run", run)


# --- one writer per run folder -------------------------------------------------------------


def test_a_second_writer_is_refused_naming_the_pid(tmp_path, open_toml):
    with trainer.run_lock(tmp_path / "run"):
        with pytest.raises(trainer.RunFolderBusy, match=f"PID {os.getpid()}"):
            trainer.train(tiny(), load_scenario(open_toml), tmp_path / "run", progress=False)
    with trainer.run_lock(tmp_path / "run"):  # released on exit
        pass


# --- loud numerics ---------------------------------------------------------------------------


@pytest.mark.slow
def test_divergence_stops_training_and_keeps_the_last_finite_checkpoint(tmp_path, open_toml):
    import dataclasses

    cfg = dataclasses.replace(tiny(episodes=40), actor_lr=float("inf"), critic_lr=float("inf"))
    with pytest.raises(trainer.TrainingDiverged, match="non-finite"):
        trainer.train(
            cfg, load_scenario(open_toml), tmp_path / "run", progress=False, chunk_steps=64, checkpoint_every=2
        )
    if (tmp_path / "run" / "policy.json").exists():  # a checkpoint from before the first update
        planner = load_planner(tmp_path / "run")
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(planner.params))
    assert not (tmp_path / "run" / "train_summary.json").exists()


def test_infinite_set_values_are_refused(tmp_path, capsys):
    assert cli_main(["train", "--set", "actor_lr=inf", "--out", str(tmp_path / "r")]) == 2
    assert "finite" in _last_line(capsys.readouterr().err)
    assert cli_main(["train", "--set", "critic_lr=1e400", "--out", str(tmp_path / "r")]) == 2
    assert "finite" in _last_line(capsys.readouterr().err)


def test_non_finite_action_or_state_is_invalid_never_landed():
    params = env.make_params("env1")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    _, nxt, reward, done, info = env.step(None, state, jnp.float32(jnp.nan), params)
    assert bool(done) and int(info["outcome"]) == env.INVALID and np.isfinite(float(reward))
    bad = env.state_at(jnp.nan, 100.0, 0.0, params)
    _, nxt, _, done, info = env.step(None, bad, jnp.float32(0.0), params)
    assert int(info["outcome"]) == env.INVALID


@pytest.mark.slow
def test_nan_weights_are_reported_as_invalid_crashes(tmp_path, capsys):
    cfg = tiny("itd3")
    actor = nets.init_actor(jax.random.PRNGKey(1), env.OBS_SIZE, cfg.hidden)
    actor = jax.tree_util.tree_map(lambda x: jnp.full_like(x, jnp.nan), actor)
    ckpt.save(tmp_path / "policy", actor, trainer.policy_manifest(cfg, load_scenario("env1"), 0))
    planner = load_planner(tmp_path / "policy")
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(2), 16, env.make_params("env1")))
    flown = rollout.fly(planner.apply, planner.params, env.make_params("env1"), starts)
    assert np.all(np.asarray(flown.outcome) == env.INVALID)
    out = tmp_path / "e.json"
    argv = ["evaluate", "--model", str(tmp_path / "policy"), "--tests", "20", "--no-shield", "--json", str(out)]
    assert cli_main(argv) == 0
    result = json.loads(out.read_text())
    assert result["crash_rate"] == 1.0 and result["lr50"] == 0.0


# --- resume that checks ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, open_toml):
    """A finished 24-episode run (buffer kept), trained through the CLI from its own cwd."""
    root = tmp_path_factory.mktemp("runs")
    cwd = os.getcwd()
    os.chdir(root)
    try:
        sc = Path("open.toml")
        sc.write_text(OPEN)
        rc = cli_main(["train", "--scenario", "open.toml", "--out", "run", "--keep-buffer", *TRAIN_ARGS])
    finally:
        os.chdir(cwd)
    assert rc == 0
    return root


def test_resume_refuses_conflicting_flags_and_works_from_anywhere(finished_run, tmp_path, capsys, monkeypatch):
    run = finished_run / "run"
    for flags, word in (
        (["--algo", "itd3"], "--algo itd3"),
        (["--set", "gamma=0.5"], "--set gamma=0.5"),
        (["--seed", "9"], "--seed 9"),
        (["--scenario", "env1"], "--scenario env1"),
    ):
        assert cli_main(["train", "--resume", str(run), *flags]) == 2
        assert word in _last_line(capsys.readouterr().err)
    # from another working directory, the relative scenario path is not needed: the run has its copy
    monkeypatch.chdir(tmp_path)
    assert cli_main(["train", "--resume", str(run), "--quiet"]) == 0
    capsys.readouterr()


def test_resume_refuses_a_checkpoint_of_another_algorithm(finished_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "mixed"
    shutil.copytree(finished_run / "run", run)
    saved = json.loads((run / "config.json").read_text())
    saved["config"] = agents.load_config("itd3", {**TINY, "episodes": 24, "seed": 3}).to_dict()
    (run / "config.json").write_text(json.dumps(saved))
    assert cli_main(["train", "--resume", str(run)]) == 2
    assert "was written with" in _last_line(capsys.readouterr().err)


@pytest.mark.slow
def test_resume_takes_an_option_the_checkpoint_predates_as_its_default(finished_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "older"
    shutil.copytree(finished_run / "run", run)
    added = ("disturbance", "disturbance_level_min", "disturbance_level_max", "scenario_ranges")
    for path in (run / "config.json", run / "checkpoint" / "state.json"):  # as written before these options
        saved = json.loads(path.read_text())
        saved["config"] = {k: v for k, v in saved["config"].items() if k not in added}
        path.write_text(json.dumps(saved))
    assert cli_main(["train", "--resume", str(run), "--episodes", "28", "--quiet"]) == 0
    assert json.loads((run / "train_summary.json").read_text())["episodes"] == 28
    # a changed value is still refused
    state = run / "checkpoint" / "state.json"
    saved = json.loads(state.read_text())
    saved["config"]["tau"] = 0.5
    state.write_text(json.dumps(saved))
    capsys.readouterr()
    assert cli_main(["train", "--resume", str(run), "--episodes", "32"]) == 2
    assert "was written with tau=0.5" in _last_line(capsys.readouterr().err)


def test_resume_warns_when_the_scenario_file_was_edited(finished_run, tmp_path, capsys):
    import shutil

    root = tmp_path / "edited"
    shutil.copytree(finished_run, root)
    saved = json.loads((root / "run" / "config.json").read_text())
    source = root / "open.toml"
    source.write_text(OPEN.replace("x = 200.0", "x = 150.0"))
    saved["scenario"]["source"] = str(source)
    (root / "run" / "config.json").write_text(json.dumps(saved))
    assert cli_main(["train", "--resume", str(root / "run"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "changed since the run started" in err


def test_an_edited_copy_of_the_scenario_in_the_run_folder_is_refused(finished_run, tmp_path, capsys):
    """config.json's own scenario is checked against the run's fingerprint: an edit is refused,
    naming the run's stored scenario (not a scenario file), for --resume and --restart alike."""
    import shutil

    run = tmp_path / "edited-copy"
    shutil.copytree(finished_run / "run", run)
    saved = json.loads((run / "config.json").read_text())
    saved["scenario"]["target"] = [150.0, 200.0]
    (run / "config.json").write_text(json.dumps(saved))
    before = (run / "checkpoint" / "state.npz").read_bytes()
    assert cli_main(["train", "--resume", str(run), "--episodes", "28", "--quiet"]) == 2
    line = _last_line(capsys.readouterr().err)
    assert f"the run's own scenario 'open' in {run / 'config.json'}" in line and "fingerprint" in line
    assert (run / "checkpoint" / "state.npz").read_bytes() == before
    shutil.rmtree(run / "checkpoint")
    assert cli_main(["train", "--restart", str(run), "--quiet"]) == 2
    assert "fingerprint" in _last_line(capsys.readouterr().err)


def _killed_before_the_first_checkpoint(run: Path, monkeypatch, args=TRAIN_ARGS) -> None:
    """Train `args` into `run` in this process and stop it as a kill would at its first checkpoint
    (before the state's rename): a config.json and a partial log, no checkpoint."""

    class Killed(BaseException):
        pass

    def fault(point):
        if point == "before-rename:state.npz":
            raise Killed(point)

    monkeypatch.setattr(ckpt, "_fault", fault)
    with pytest.raises(Killed):
        cli_main(["train", *args])
    monkeypatch.setattr(ckpt, "_fault", lambda point: None)
    assert (run / "config.json").is_file() and not trainer.has_checkpoint(run)


def test_a_run_killed_before_its_first_checkpoint_resumes_from_its_stored_settings(
    finished_run, tmp_path, capsys, monkeypatch
):
    """`--resume` of such a run starts it again with config.json's settings (a one-line note), and
    ends bit for bit where the unbroken run did; the defaults never replace them."""
    run = tmp_path / "early"
    args = ["--scenario", str(finished_run / "open.toml"), "--out", str(run), "--keep-buffer", *TRAIN_ARGS]
    _killed_before_the_first_checkpoint(run, monkeypatch, args)
    stored = json.loads((run / "config.json").read_text())
    capsys.readouterr()
    assert cli_main(["train", "--resume", str(run), "--quiet"]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "no checkpoint" in line]
    assert len(notes) == 1 and "from scratch with its stored settings" in notes[0]
    assert json.loads((run / "config.json").read_text())["config"] == stored["config"]
    _same_run(finished_run / "run", run)


def test_restart_starts_a_run_again_from_its_stored_settings(finished_run, tmp_path, capsys):
    import shutil

    # a run with a checkpoint is not thrown away: --restart points to --resume
    assert cli_main(["train", "--restart", str(finished_run / "run")]) == 2
    assert f"continue it with --resume {finished_run / 'run'}" in _last_line(capsys.readouterr().err)
    # a folder that holds only its config.json (killed before its first checkpoint)
    run = tmp_path / "again"
    run.mkdir()
    shutil.copy(finished_run / "run" / "config.json", run / "config.json")
    (run / "episodes.csv").write_text("episode,step\n1,3")  # a partial log: replaced
    for flags, word in ((["--set", "gamma=0.5"], "--set gamma=0.5"), (["--algo", "itd3"], "--algo itd3")):
        assert cli_main(["train", "--restart", str(run), *flags]) == 2
        assert word in _last_line(capsys.readouterr().err)
    assert cli_main(["train", "--restart", str(run), "--quiet"]) == 0
    capsys.readouterr()
    _same_run(finished_run / "run", run)


def test_a_resume_sweeps_the_temporaries_of_killed_writers(finished_run, tmp_path, capsys):
    """Temporary files a kill left in the run folder and its checkpoint folder are removed at the
    start of the next run or resume (under the run lock); a live writer's stay."""
    import shutil

    run = tmp_path / "leftovers"
    shutil.copytree(finished_run / "run", run)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a PID no process holds now
    left = [
        run / "checkpoint" / f"state.npz.tmp{dead.pid}",  # the older naming: a 420 KB one stayed for good
        run / "checkpoint" / f".state.{dead.pid}.abcd1234.tmp.npz",
        run / f".config.{dead.pid}.abcd1234.tmp.json",
        run / f"episodes.csv.tmp{dead.pid}",
    ]
    for path in left:
        path.write_bytes(b"\0" * 420_000)
    live = run / f".eval.{os.getpid()}.abcd1234.tmp.json"
    live.write_text("{}")
    assert cli_main(["train", "--resume", str(run), "--quiet"]) == 0
    capsys.readouterr()
    assert not [p.name for p in left if p.exists()]
    assert live.exists()


def test_episodes_on_resume_extend_the_run(finished_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "ext"
    shutil.copytree(finished_run / "run", run)
    saved = json.loads((run / "config.json").read_text())
    assert saved["keep_buffer"] is True
    (run / "config.json").write_text(json.dumps({**saved, "keep_buffer": False}))  # as if started without
    assert cli_main(["train", "--resume", str(run), "--episodes", "28", "--quiet"]) == 0
    assert json.loads((run / "train_summary.json").read_text())["episodes"] == 28
    assert len((run / "episodes.csv").read_text().splitlines()) == 29
    capsys.readouterr()
    # now finished without its buffer: it cannot be extended again, and says so
    assert cli_main(["train", "--resume", str(run), "--episodes", "40"]) == 2
    assert "without its replay buffer" in _last_line(capsys.readouterr().err)
    assert cli_main(["train", "--resume", str(run), "--episodes", "10"]) == 2
    capsys.readouterr()


def test_torn_csv_row_is_dropped_and_a_headerless_csv_refused(finished_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "torn"
    shutil.copytree(finished_run / "run", run)
    csv_path = run / "episodes.csv"
    csv_path.write_text(csv_path.read_text() + "25,999,1.0,3,lan")  # torn by a kill
    assert cli_main(["train", "--resume", str(run), "--quiet"]) == 0
    capsys.readouterr()
    assert csv_path.read_text().splitlines()[-1].startswith("24,")
    csv_path.write_text("\n".join(csv_path.read_text().splitlines()[1:]) + "\n")  # no header
    assert cli_main(["train", "--resume", str(run)]) == 2
    assert "episodes.csv" in _last_line(capsys.readouterr().err)


def test_the_finished_run_folder_is_small(finished_run, tmp_path, open_toml):
    run = finished_run / "run"
    # kept buffer: the filled part only, compressed; far below the preallocated 4000 transitions
    kept = (run / "checkpoint" / "state.npz").stat().st_size
    assert kept < 4000 * (2 * env.OBS_SIZE + 3) * 4
    manifest = ckpt.read_manifest(run / "checkpoint" / "state")
    assert manifest["buffer"] == "kept"


# --- a budget that can train ----------------------------------------------------------------


def test_a_budget_below_the_warm_up_is_refused(tmp_path, open_toml, capsys):
    args = ["train", "--scenario", str(open_toml), "--episodes", "3", "--out", str(tmp_path / "r")]
    assert cli_main(args) == 2
    assert "not one gradient update" in _last_line(capsys.readouterr().err)
    assert not (tmp_path / "r" / "policy.json").exists()


# --- bounds and one-line errors ---------------------------------------------------------------


def _scenario(tmp_path, text: str, name="s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "change, words",
    [
        (("altitude = 120.0", "altitude = 1e12"), "start.altitude"),
        (("[target]", "[vehicle]\ndt = 1e-9\n[target]"), "vehicle.dt"),
        (("x_max = 400.0", "x_max = 1e308"), "area.x_max"),
        (("x_max = 400.0", "x_max = 1" + "0" * 400), "area.x_max"),
        (("altitude = 120.0", "altitude = 9000.0\n[vehicle]\ndt = 0.01"), "steps"),
    ],
)
def test_extreme_scenarios_are_refused_in_one_line(tmp_path, change, words):
    path = _scenario(tmp_path, OPEN.replace(*change))
    with pytest.raises(ScenarioError, match=words.replace(".", r"\.")):
        load_scenario(path)


def test_too_many_zones_and_no_free_area_are_refused(tmp_path):
    zones = "".join(f"[[no_fly_zones]]\nx = {10 + i % 300}.0\ny = 20.0\nradius = 1.0\n" for i in range(201))
    with pytest.raises(ScenarioError, match="at most 200"):
        load_scenario(_scenario(tmp_path, OPEN + zones))
    full = (
        OPEN.replace("x = 200.0\ny = 200.0", "x = 1.0\ny = 1.0")
        + "[[no_fly_zones]]\nx = 220.0\ny = 220.0\nradius = 309.0\n"
    )
    with pytest.raises(ScenarioError, match="must be free"):
        load_scenario(_scenario(tmp_path, full))


@pytest.mark.parametrize("argv", [["evaluate", "--seed", "99999999999999999999"], ["simulate", "--seed", "-1"]])
def test_seeds_outside_32_bits_are_refused(argv, capsys):
    assert cli_main(argv) == 2
    assert "0..4294967295" in _last_line(capsys.readouterr().err)


def test_reproduce_validates_zero_episodes(tmp_path, capsys):
    assert cli_main(["reproduce", "--quick", "--episodes", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--episodes must be >= 1" in _last_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_evaluate_json_to_a_folder_fails_before_the_work(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    t0 = time.perf_counter()
    assert cli_main(["evaluate", "--tests", "5", "--json", str(tmp_path / "d")]) == 2
    assert "is a folder" in _last_line(capsys.readouterr().err)
    assert time.perf_counter() - t0 < 5 and not list(tmp_path.glob("d.tmp*"))


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda m: m.update(hidden=None), "'hidden'"),
        (lambda m: m.update(scenario="env1"), "'scenario'"),
        (lambda m: m.update(hidden=[64, "x"]), "'hidden'"),
    ],
)
def test_malformed_policy_manifests_give_one_line(tmp_path, capsys, edit, words):
    cfg = tiny("itd3")
    actor = nets.init_actor(jax.random.PRNGKey(4), env.OBS_SIZE, cfg.hidden)
    ckpt.save(tmp_path / "policy", actor, trainer.policy_manifest(cfg, load_scenario("env1"), 0))
    m = json.loads((tmp_path / "policy.json").read_text())
    edit(m)
    (tmp_path / "policy.json").write_text(json.dumps(m))  # the checksum still matches the npz
    assert cli_main(["evaluate", "--model", str(tmp_path / "policy"), "--tests", "5"]) == 2
    assert words in _last_line(capsys.readouterr().err)


def test_a_binary_config_file_is_named_in_its_error(tmp_path, capsys):
    cfg = tmp_path / "bin.toml"
    cfg.write_bytes(b"\x00\xff\xfe\x80binary")
    assert cli_main(["train", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    assert str(cfg) in _last_line(capsys.readouterr().err)


def test_planners_are_matched_by_content_not_name(tmp_path, capsys):
    moved = OPEN.replace('name = "open"', 'name = "env1"')  # another layout that calls itself env1
    path = _scenario(tmp_path, moved, "env1.toml")
    # by default the generalist flies it, and says so; env1's specialist, named, flies with a warning
    rc = cli_main(["plan", "--scenario", str(path), "--start", "100", "100", "--out", str(tmp_path / "o")])
    assert rc == 0 and "flying the generalist itd3-general" in capsys.readouterr().err
    argv = ["plan", "--scenario", str(path), "--start", "100", "100", "--model", "itd3-env1"]
    assert cli_main([*argv, "--out", str(tmp_path / "o2")]) == 0
    assert "different scenario named 'env1'" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="different scenario named 'env1'"):
        load_planner("itd3-env1", load_scenario(path))
    # the [reward] table is a training choice: a different reward is the same world
    same = load_scenario("env1")
    reward = same.replace(reward={"kind": "paper"})
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_planner("itd3-env1", reward)


# --- SIGTERM to reproduce / train --seeds ends its children ------------------------------------


@pytest.mark.slow
def test_sigterm_terminates_the_children(tmp_path):
    script = (
        "import sys, time\n"
        "from parafoil_rl.experiments.processes import children_die_with_me, start_child\n"
        "with children_die_with_me():\n"
        "    p = start_child([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
        "    print(p.pid, flush=True)\n"
        "    time.sleep(120)\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", script],
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
        stdout=subprocess.PIPE,
        text=True,
    )
    child = int(parent.stdout.readline())
    parent.send_signal(signal.SIGTERM)
    assert parent.wait(timeout=30) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("the child outlived its parent's SIGTERM")


@pytest.mark.slow
def test_sigterm_starts_no_queued_child(tmp_path):
    """A pool of one worker with three queued jobs (as `reproduce` runs them): after SIGTERM the
    running child ends and the two queued ones never start."""
    log = tmp_path / "started.txt"
    script = (
        "import sys, time\n"
        "from concurrent.futures import ThreadPoolExecutor\n"
        "from parafoil_rl.experiments.processes import children_die_with_me, start_child\n"
        "def job(i):\n"
        "    p = start_child([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
        f"    open({str(log)!r}, 'a').write(f'{{p.pid}}\\n')\n"
        "    print('started', flush=True)\n"
        "    return p.wait()\n"
        "with children_die_with_me():\n"
        "    with ThreadPoolExecutor(max_workers=1) as pool:\n"
        "        futures = [pool.submit(job, i) for i in range(3)]\n"
        "        while True:\n"
        "            time.sleep(0.1)\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", script],
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout.readline().strip() == "started"
    parent.send_signal(signal.SIGTERM)
    assert parent.wait(timeout=60) == 128 + signal.SIGTERM
    pids = [int(x) for x in log.read_text().split()]
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert len(pids) == 1, f"{len(pids)} children started; the queued jobs ran after SIGTERM"


@pytest.mark.slow
def test_sigterm_on_train_seeds_advises_commands_that_keep_each_seeds_settings(tmp_path, open_toml):
    """SIGTERM to `train --seeds` prints, per unfinished seed, `train --resume` or `train --restart`
    (never `train --out`, which took the defaults); following it trains with the stored settings."""
    i = TRAIN_ARGS.index("--seed")
    args = TRAIN_ARGS[:i] + TRAIN_ARGS[i + 2 :]
    out = tmp_path / "sweep"
    environ = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "parafoil_rl.app.cli", "train", "--scenario", str(open_toml), "--out", str(out)]
    parent = subprocess.Popen(
        [*cmd, "--seeds", "5", "6", "--workers", "2", *args], env=environ, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and parent.poll() is None:
        if all((out / f"seed_{s}" / "config.json").exists() for s in (5, 6)):
            break
        time.sleep(0.05)
    parent.send_signal(signal.SIGTERM)
    err = parent.communicate(timeout=60)[1]
    assert parent.returncode == 128 + signal.SIGTERM, err
    advice = [
        line.split("parafoil-rl ", 1)[1].split()[:3] for line in err.splitlines() if "parafoil-rl train --" in line
    ]
    assert "--out" not in err and len(advice) == 2, err
    assert {a[1] for a in advice} <= {"--resume", "--restart"}
    stored = json.loads((out / "seed_6" / "config.json").read_text())["config"]
    flag, run = next((a[1], a[2]) for a in advice if a[2].endswith("seed_6"))
    r = _cli(["train", flag, run, "--quiet"])
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "seed_6" / "config.json").read_text())["config"] == stored
    assert stored["algo"] == "td3" and stored["warmup_steps"] == 200 and stored["seed"] == 6


def test_the_ocp_refuses_more_zones_than_it_can_solve_in_seconds():
    from parafoil_rl.planners import ocp

    zones = tuple({"x": 20.0 + 30 * i, "y": 30.0, "radius": 2.0} for i in range(ocp.MAX_OCP_ZONES + 1))
    many = load_scenario("env1").replace(zones=zones)
    with pytest.raises(ValueError, match=f"at most {ocp.MAX_OCP_ZONES} no-fly zones"):
        ocp.problem_for(many)
