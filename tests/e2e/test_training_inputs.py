"""Hostile inputs to `train`, refused before any work in one line naming the flag or the file (exit
2, no run folder): `--set` values typed by the config's schema, repeated `--seeds`, a replay buffer
beyond the memory bound, config files that are not regular, too large, binary or nested too deeply;
and the advice `train --seeds` prints when it is stopped (docs/reliability.md, "Bounds on inputs")."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.experiments import sweeps
from parafoil_rl.learn import agents, settings
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SHIPPED = str(agents.config_path("itd3").parent)


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _refused(argv: list[str], capsys, out: Path) -> str:
    """Run `train ARGV --out OUT`: exit 2, one error line (returned), no run folder. One episode
    unless ARGV says otherwise: what would get past the check is then refused by the budget (and
    leaves a folder), so a missed check fails here in seconds, not after a training run."""
    budget = [] if "--episodes" in argv else ["--episodes", "1"]
    assert cli_main(["train", *argv, *budget, "--out", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("parafoil-rl train: error: ")
    assert not out.exists(), "a refused run left a folder"
    return line


# --- --set values are typed by the config's schema (AgentConfig's field types) ----------------


@pytest.mark.parametrize(
    "item, key, expected",
    [
        ('start_reachable="false"', "start_reachable", "as bool"),  # stored `true` before
        ("start_reachable=0", "start_reachable", "as bool"),
        ("shield=False", "shield", "as bool"),  # not TOML: the bare string 'False'
        ("batch_size=true", "batch_size", "as int"),
        ('batch_size="64"', "batch_size", "as int"),
        ("episodes=1.5", "episodes", "as int"),
        ('gamma="0.5"', "gamma", "as float"),
        ("exploration=5", "exploration", "as str"),
        ('hidden=[16,"8"]', "hidden", "list of integers"),
        ("hidden=16", "hidden", "list of integers"),
        ("hidden=[16,true]", "hidden", "list of integers"),
    ],
)
def test_a_set_value_of_the_wrong_type_is_refused_naming_the_key_and_type(tmp_path, capsys, item, key, expected):
    line = _refused(["--set", item], capsys, tmp_path / "r")
    assert f"--set {key}:" in line and expected in line
    assert SHIPPED not in line  # the shipped config file is not blamed for a --set value


def test_set_values_of_the_right_type_are_stored_as_given():
    request = settings.TrainRequest(
        overrides=("start_reachable=false", "gamma=1", "hidden=[8, 8]", "exploration=fixed")
    )
    base, _ = settings.new_run_settings(request)
    assert base.start_reachable is False and base.gamma == 1.0 and isinstance(base.gamma, float)
    assert base.hidden == (8, 8) and base.exploration == "fixed"


@pytest.mark.parametrize(
    "item, words",
    [
        ("lr=0.1", "--set lr: unknown config key 'lr'"),
        ("gamma=1.5", "--set gamma: "),
        ("critic_lr=-1", "--set critic_lr"),
    ],
)
def test_set_errors_name_set_key_not_the_shipped_file(tmp_path, capsys, item, words):
    line = _refused(["--set", item], capsys, tmp_path / "r")
    assert words in line and SHIPPED not in line


def test_a_config_file_value_of_the_wrong_type_names_the_file_and_key(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('algo = "td3"\nstart_reachable = "false"\n')
    line = _refused(["--config", str(cfg)], capsys, tmp_path / "r")
    assert str(cfg) in line and "'start_reachable'" in line and "as bool" in line


# --- --seeds: each seed once ------------------------------------------------------------------


def test_repeated_seeds_are_refused(tmp_path, capsys):
    line = _refused(["--seeds", "0", "1", "0", "--episodes", "30"], capsys, tmp_path / "r")
    assert "--seeds 0 1 0" in line and "seed 0 is given more than once" in line


# --- the replay buffer's memory, before anything is allocated ----------------------------------


def test_a_replay_buffer_beyond_the_memory_bound_is_refused_at_once(tmp_path, capsys):
    line = _refused(["--set", "buffer_size=2147483647"], capsys, tmp_path / "r")  # sat for minutes before
    assert "--set buffer_size" in line and "8 GiB" in line
    most = agents.MAX_BUFFER_BYTES // agents.replay_buffer_bytes(1, env.OBS_SIZE)
    agents.load_config("td3", {"buffer_size": most})  # the bound itself is allowed
    with pytest.raises(ValueError, match="buffer_size"):
        agents.load_config("td3", {"buffer_size": most + 1})
    # the shipped 500,000-transition buffer takes about 0.27 GiB with its checkpoint copy
    assert agents.replay_buffer_bytes(500_000, env.OBS_SIZE) < 0.3 * 2**30


def test_train_from_python_checks_the_buffer_before_the_folder(tmp_path, open_toml):
    import dataclasses

    config = dataclasses.replace(agents.load_config("td3", {"episodes": 1}), buffer_size=2**31 - 1)  # no validate()
    with pytest.raises(ValueError, match="buffer_size"):
        trainer.train(config, load_scenario(open_toml), tmp_path / "r", progress=False)
    assert not (tmp_path / "r").exists()


# --- config files: regular, at most 1 MB, UTF-8 TOML, not nested too deeply ---------------------


def _cli_limited(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    """The command in a subprocess with 6 GiB of address space (a runaway read fails, not the machine)."""

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (6 * 2**30, 6 * 2**30))

    return subprocess.run(
        [sys.executable, "-m", "parafoil_rl.app.cli", *args],
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=limit,
    )


@pytest.mark.parametrize("kind", ["fifo", "/dev/zero"])
def test_a_config_that_is_not_a_regular_file_is_refused_without_reading(tmp_path, kind):
    path = tmp_path / "cfg.fifo"
    if kind == "fifo":
        os.mkfifo(path)  # reading it blocked forever
    else:
        path = Path(kind)  # reading it gave an empty `error: ` (a MemoryError)
    r = _cli_limited(["train", "--config", str(path), "--episodes", "1", "--out", str(tmp_path / "r")])
    assert r.returncode == 2, r.stderr
    assert f"config {path}: is not a regular file" in _one_line(r.stderr)
    assert not (tmp_path / "r").exists()


def test_a_config_that_is_not_a_regular_file_is_refused_in_process(tmp_path, capsys):
    line = _refused(["--config", "/dev/null"], capsys, tmp_path / "r")  # was read as an empty config
    assert "/dev/null: is not a regular file" in line
    line = _refused(["--config", str(tmp_path)], capsys, tmp_path / "r")
    assert f"{tmp_path}: is a folder" in line


@pytest.mark.parametrize(
    "content, words",
    [
        (b"# comment\n" * 150_000, "larger than 1,000,000 bytes"),
        (b"\xff\xfe\x00algo", "not a UTF-8 text file"),
        (b"hidden = " + b"[" * 500 + b"]" * 500 + b"\n", "nested too deeply"),
        (b"hidden = " + b"[" * 20_000 + b"]" * 20_000 + b"\n", "nested too deeply"),
        (b"disturbance = " + b"[" * 300 + b"]" * 300 + b"\n", "'disturbance'"),
    ],
    ids=["large", "binary", "nested-500", "nested-20000", "nested-string-field"],
)
def test_a_bad_config_file_is_named_in_one_line(tmp_path, capsys, content, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(content)
    line = _refused(["--config", str(cfg)], capsys, tmp_path / "r")
    assert str(cfg) in line and words in line and len(line) < 400


def test_a_deeply_nested_set_value_names_set_key(tmp_path, capsys):
    line = _refused(["--set", "hidden=" + "[" * 2000 + "]" * 2000], capsys, tmp_path / "r")
    assert "--set hidden:" in line and len(line) < 400


# --- train --seeds stopped: the advice keeps each seed's stored settings ---------------------------


def _config_only_run(run: Path) -> None:
    """A run folder as a kill before its first checkpoint leaves it: config.json, no checkpoint."""
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")


def test_a_stopped_sweep_advises_resume_or_restart_never_out(tmp_path, capsys, monkeypatch, open_toml):
    out = tmp_path / "sweep"
    (out / "seed_0" / "checkpoint").mkdir(parents=True)
    (out / "seed_0" / "checkpoint" / "state.json").write_text("{}")
    _config_only_run(out / "seed_1")

    def stopped(jobs, *args, **kwargs):
        raise SystemExit(128 + signal.SIGTERM)  # as children_die_with_me() on SIGTERM

    monkeypatch.setattr(sweeps, "run_jobs", stopped)
    request = settings.TrainRequest(algo="td3", seeds=(0, 1, 2), out=str(out))
    base, scenario = settings.new_run_settings(request)
    with pytest.raises(SystemExit):
        sweeps.train_seeds(base, scenario, out, request, trainer.RunOptions(progress=False))
    err = capsys.readouterr().err
    assert f"train --resume {out / 'seed_0'}" in err
    assert f"train --restart {out / 'seed_1'}" in err
    assert f"{out / 'seed_2'}: not started" in err
    assert "--out" not in err


def test_a_sweep_goes_on_with_a_seed_stopped_before_its_first_checkpoint_by_its_stored_settings(tmp_path):
    run = tmp_path / "seed_4"
    _config_only_run(run)
    job = sweeps.seed_job("itd3", load_scenario("env1"), 4, run, 30, ["gamma=0.5"])
    assert "--resume" in job.cmd and "--set" not in job.cmd  # not the defaults or new flags over its own


def test_resume_from_python_without_a_checkpoint_advises_restart(tmp_path, open_toml):
    run = tmp_path / "r"
    _config_only_run(run)
    config = agents.load_config("td3", {"warmup_steps": 200, "batch_size": 32, "episodes": 24})
    with pytest.raises(ValueError, match=r"train --restart") as info:
        trainer.train(config, load_scenario(open_toml), run, resume=True, progress=False)
    assert "--out" not in str(info.value)


def test_a_sweep_trains_every_seed_under_the_requested_disturbance(tmp_path, monkeypatch):
    """`train --seeds ... --disturbance D --disturbance-levels LO HI`: each seed's own `train`
    resolves to a config with that disturbance and those levels (the sweep once dropped them)."""
    from parafoil_rl.app import cli
    from parafoil_rl.app import train as train_cmd

    jobs = []
    monkeypatch.setattr(sweeps, "run_jobs", lambda js, *a, **k: jobs.extend(js) or [])
    request = settings.TrainRequest(
        algo="itd3", scenario="env1", seeds=(0, 1), disturbance="moderate", disturbance_levels=(0.0, 2.0)
    )
    base, scenario = settings.new_run_settings(request)
    assert (base.disturbance, base.disturbance_level_min, base.disturbance_level_max) == ("moderate", 0.0, 2.0)
    assert sweeps.train_seeds(base, scenario, tmp_path, request, trainer.RunOptions(progress=False)) == 0
    assert len(jobs) == 2
    for job in jobs:
        argv = job.cmd[job.cmd.index("train") :]
        seed_config, _ = settings.new_run_settings(train_cmd._request(cli.build_parser(argv).parse_args(argv)))
        assert (seed_config.disturbance, seed_config.disturbance_level_min, seed_config.disturbance_level_max) == (
            "moderate",
            0.0,
            2.0,
        )
