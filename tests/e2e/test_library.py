"""A Python user trains, evaluates and plans through the library functions that the CLI calls,
without the CLI, and gets what the commands give."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from parafoil_rl.app.cli import main
from parafoil_rl.evaluation.evaluate import evaluate
from parafoil_rl.experiments.flights import plan_flight
from parafoil_rl.learn import settings
from parafoil_rl.learn.training_run import RunOptions, train
from parafoil_rl.sim.scenario import load_scenario

TINY = ("warmup_steps=100", "buffer_size=2000", "batch_size=32", "hidden=[16, 16]")


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:.*the policy will barely train")
def test_train_evaluate_and_plan_from_python_match_the_commands(open_toml, tmp_path, capsys):
    # Train: the settings the command resolves, then one run into a folder.
    request = settings.TrainRequest(algo="td3", scenario=str(open_toml), episodes=8, overrides=TINY)
    base, scenario = settings.new_run_settings(request)
    config = settings.seed_config(base, 3)
    summary = train(config, scenario, tmp_path / "run", options=RunOptions(progress=False, eval_every=0))
    assert summary["episodes"] == 8 and (tmp_path / "run" / "policy.json").is_file()

    # The command, the same request: the same policy, bit for bit.
    argv = ["train", "--algo", "td3", "--scenario", str(open_toml), "--episodes", "8", "--seed", "3"]
    argv += [x for item in TINY for x in ("--set", item)]
    assert main([*argv, "--out", str(tmp_path / "cli-run"), "--quiet", "--eval-every", "0"]) == 0
    a = np.load(tmp_path / "run" / "policy.npz")
    b = np.load(tmp_path / "cli-run" / "policy.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        if k != "__manifest__":
            np.testing.assert_array_equal(a[k], b[k])

    # Evaluate: the library's record is the command's JSON.
    record = evaluate(str(tmp_path / "run"), scenario, tests=25, seed=4, shield=False).to_dict()
    out = tmp_path / "eval.json"
    assert (
        main(
            ["evaluate", "--model", str(tmp_path / "run"), "--scenario", str(open_toml)]
            + ["--tests", "25"]
            + ["--seed", "4", "--no-shield", "--json", str(out)]
        )
        == 0
    )
    cli = json.loads(out.read_text())
    for key in ("lr10", "crash_rate", "avoidable_crash_rate", "tests", "seed"):
        assert record[key] == cli[key], key
    assert math.isclose(record["mean_landing_error_m"] or 0.0, cli["mean_landing_error_m"] or 0.0, abs_tol=0.0)

    # Plan: the library's flight is the command's trajectory.
    planned = plan_flight(scenario, 100.0, 120.0, 30.0, model=str(tmp_path / "run"), shield=False)
    assert (
        main(
            ["plan", "--scenario", str(open_toml), "--start", "100", "120", "--heading", "30"]
            + ["--model", str(tmp_path / "run"), "--no-shield", "--out", str(tmp_path / "plan")]
        )
        == 0
    )
    flown = json.loads((tmp_path / "plan" / "trajectory.json").read_text())
    assert flown["outcome"] == planned.flight.outcome
    assert flown["landing_point"] == pytest.approx(list(planned.flight.landing_point), abs=0.0)
    capsys.readouterr()


def test_a_scenario_object_and_its_name_plan_the_same_flight():
    by_name = plan_flight("env1", 150.0, 150.0, 45.0, shield=True)
    by_object = plan_flight(load_scenario("env1"), 150.0, 150.0, 45.0, shield=True)
    assert by_name.result["landing_point"] == by_object.result["landing_point"]
    assert by_name.shield and by_name.flight.outcome == "landed"
