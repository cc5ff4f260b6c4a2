"""Settings resolved from Python as the `train` command resolves them (learn/settings.py)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.learn import settings, training_run
from parafoil_rl.learn.loop import CHUNK_STEPS

TINY = ("warmup_steps=64", "batch_size=32", "buffer_size=1000", "hidden=[8,8]")


def _episodes(run):
    with open(run / "episodes.csv") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "chunk_steps_per_s")} for r in csv.DictReader(f)]


@pytest.mark.slow
def test_a_python_user_trains_the_run_the_command_trains(open_toml, tmp_path):
    argv = ["train", "--algo", "td3", "--scenario", str(open_toml), "--episodes", "3", "--seed", "2"]
    # no evaluation: its compile would triple the test's time (test_training_logs.py checks the final one)
    argv += ["--out", str(tmp_path / "cli"), "--quiet", "--chunk-steps", "64", "--eval-every", "0"]
    assert cli_main(argv + [a for item in TINY for a in ("--set", item)]) == 1  # too short to take an update
    request = settings.TrainRequest(algo="td3", scenario=str(open_toml), episodes=3, seed=2, overrides=TINY)
    base, scenario = settings.new_run_settings(request)
    config = settings.seed_config(base, request.seed)
    options = training_run.RunOptions(progress=False, chunk_steps=64, eval_every=0)
    training_run.train(config, scenario, tmp_path / "py", options=options)
    assert _episodes(tmp_path / "cli") == _episodes(tmp_path / "py")
    with np.load(tmp_path / "cli" / "policy.npz") as a, np.load(tmp_path / "py" / "policy.npz") as b:
        for k in a.files:
            if k != "__manifest__":
                np.testing.assert_array_equal(a[k], b[k])

    again = settings.TrainRequest(resume=str(tmp_path / "py"), episodes=4)
    config, scenario, chunk = settings.resume_settings(again)
    assert (config.episodes, config.seed, chunk) == (4, 2, 64)
    resumed = settings.resume_options(training_run.RunOptions(), chunk)
    assert resumed.resume and resumed.chunk_steps == 64
    with pytest.raises(ValueError, match=r"refusing --seed 3 \(the run's is 2\), --set gamma=0.5"):
        settings.resume_settings(settings.TrainRequest(resume=str(tmp_path / "py"), seed=3, overrides=("gamma=0.5",)))


def test_settings_checks_name_the_flags():
    with pytest.raises(ValueError, match="--checkpoint-every must be >= 1, got 0"):
        settings.check_run_options(training_run.RunOptions(checkpoint_every=0))
    with pytest.raises(ValueError, match="--seeds must lie in 0..4294967295"):
        settings.check_request(settings.TrainRequest(seeds=(0, 2**32)))
    with pytest.raises(ValueError, match="give --seed or --seeds, not both"):
        settings.new_run_settings(settings.TrainRequest(seed=1, seeds=(2,)))
    assert settings.resume_options(training_run.RunOptions(chunk_steps=99), 64).chunk_steps == 99
    assert settings.resume_options(training_run.RunOptions(), None).chunk_steps == CHUNK_STEPS


def test_train_takes_run_options_or_their_fields_as_keywords(tmp_path):
    with pytest.raises(TypeError):
        training_run.train(None, None, tmp_path, no_such_option=1)


def test_a_run_without_a_checkpoint_goes_on_from_scratch_with_its_stored_settings(tmp_path):
    import dataclasses
    import json

    from parafoil_rl.learn import agents
    from parafoil_rl.sim.scenario import load_scenario

    run = tmp_path / "r"
    run.mkdir()
    config = agents.load_config("td3", {"warmup_steps": 64, "batch_size": 32, "episodes": 30, "seed": 4})
    scenario = load_scenario("env1")
    stored = {
        "config": config.to_dict(),
        "scenario": scenario.to_dict(),
        "chunk_steps": 64,
        "keep_buffer": True,
        "fingerprint": training_run.run_fingerprint(config, scenario),
    }
    (run / "config.json").write_text(json.dumps(stored))
    for request in (settings.TrainRequest(resume=str(run)), settings.TrainRequest(restart=str(run), episodes=40)):
        got, sc, folder, options = settings.continued_run(request, training_run.RunOptions())
        assert dataclasses.replace(got, episodes=30) == config and folder == run
        assert (options.resume, options.chunk_steps, options.keep_buffer) == (False, 64, True)
    assert got.episodes == 40
    with pytest.raises(ValueError, match="give --resume or --restart, not both"):
        settings.check_request(settings.TrainRequest(resume=str(run), restart=str(run)))
