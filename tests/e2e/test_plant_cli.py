"""`--plant 6dof` on evaluate, plan and demo: the 6-DOF plant flown from the commands, the
`plant` recorded, and the refusals (the shield, the solvers, host policies) in one clear line."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from parafoil_rl.app import cli
from parafoil_rl.evaluation import plant_rollout
from parafoil_rl.evaluation.evaluate import evaluate
from parafoil_rl.planners.guidance import guidance_policy


def _run(argv, capsys):
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.slow  # about 30 s: two evaluations, the plant's batch flight compiled
def test_evaluate_plant_6dof_records_the_plant_and_differs_from_4dof(tmp_path, capsys):
    records = {}
    for plant in ("4dof", "6dof"):
        out = tmp_path / f"{plant}.json"
        argv = ["evaluate", "--model", "itd3-env1", "--tests", "12", "--seed", "5", "--plant", plant]
        rc, stdout, err = _run([*argv, "--json", str(out)], capsys)
        assert rc == 0, err
        records[plant] = json.loads(out.read_text())
        if plant == "6dof":  # no --shield / --no-shield: the shield is turned off, loudly
            assert "the safety shield is OFF" in err and "6-DOF plant" in stdout
    four, six = records["4dof"], records["6dof"]
    assert four["plant"] == "4dof" and four["rows"][0]["plant"] == "4dof" and four["shield"] is True
    assert six["plant"] == "6dof" and six["rows"][0]["plant"] == "6dof" and six["shield"] is False
    assert six["tests"] == 12 and np.isfinite(six["mean_landing_error_m"])
    assert six["mean_landing_error_m"] != four["mean_landing_error_m"]


@pytest.mark.slow  # about 15 s: one disturbed batch flight on the plant compiled
def test_library_evaluate_flies_the_plant_under_a_disturbance_with_the_estimator():
    calm = evaluate("guidance", "env1", tests=6, seed=3, shield=False, plant="6dof")
    windy = evaluate("guidance", "env1", tests=6, seed=3, shield=False, disturbance="moderate", plant="6dof")
    assert calm.plant == windy.plant == "6dof" and windy.to_dict()["plant"] == "6dof"
    assert windy.disturbance["name"] == "moderate"
    assert (calm.mean_landing_error_m, calm.crash_rate) != (windy.mean_landing_error_m, windy.crash_rate)


@pytest.mark.slow  # about 15 s: a planner loaded, one plant flight compiled
def test_plan_plant_6dof_writes_its_outputs_and_records_the_plant(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["plan", "--start", "150", "150", "--heading", "45", "--plant", "6dof", "--no-shield", "--out", str(out)]
    rc, stdout, err = _run(argv, capsys)
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["plan.png", "trajectory.csv", "trajectory.json"]
    data = json.loads((out / "trajectory.json").read_text())
    assert data["plant"] == "6dof" and data["shield"] is False and data["outcome"] in ("landed", "no_fly_zone")
    assert "6-DOF plant" in stdout and "warning" not in err  # --no-shield given: nothing to warn about


@pytest.mark.parametrize("command", ["evaluate", "plan", "demo"])
def test_a_bad_plant_value_is_one_clear_error_with_exit_2(command, capsys):
    extra = ["--start", "150", "150"] if command == "plan" else []
    with pytest.raises(SystemExit) as exc:
        cli.main([command, *extra, "--plant", "7dof"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--plant" in err and "'4dof'" in err and "'6dof'" in err


@pytest.mark.slow  # about 20 s: one MPC flight, an IPOPT solve every 2 s
def test_evaluate_flies_the_mpc_on_the_plant(tmp_path, capsys):
    argv = ["evaluate", "--model", "mpc", "--tests", "1", "--seed", "5", "--plant", "6dof", "--no-shield"]
    rc, _, err = _run([*argv, "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err
    record = json.loads((tmp_path / "o" / "evaluation.json").read_text())
    assert record["plant"] == "6dof" and record["rows"][0]["plant"] == "6dof" and record["solves"] > 10
    assert record["crash_rate"] == 0.0 and record["mean_landing_error_m"] < 5.0  # measured: 0.12 m


def test_check_plant_names_the_option_and_the_choices():
    with pytest.raises(ValueError, match=r"--plant must be one of 4dof, 6dof, got '7dof'"):
        plant_rollout.check_plant("7dof")
    assert plant_rollout.shield_for("4dof", None) is True and plant_rollout.shield_for("4dof", False) is False


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--model", "itd3-env1", "--tests", "3", "--plant", "6dof", "--shield"],
        ["evaluate", "--model", "itd3-env1", "--tests", "3", "--plant", "6dof", "--compare-shield"],
        ["plan", "--start", "150", "150", "--plant", "6dof", "--shield"],
        ["demo", "--tests", "3", "--plant", "6dof", "--shield"],
    ],
)
def test_what_the_plant_does_not_support_is_refused_before_any_flight(argv, tmp_path, capsys):
    argv = [*argv, "--out", str(tmp_path / "o")] if argv[0] in ("plan", "demo") else argv
    rc, _, err = _run(argv, capsys)
    assert rc == 2
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "--plant 6dof" in lines[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # about 15 s: a host loop on the plant and the guidance law's batch compiled
def test_a_host_policy_flies_the_plant_as_its_jax_twin():
    act = jax.jit(jax.vmap(lambda o: guidance_policy(None, o)))
    host = evaluate(lambda obs: np.asarray(act(obs)), tests=5, seed=2, shield=False, plant="6dof", name="host")
    twin = evaluate("guidance", tests=5, seed=2, shield=False, plant="6dof")
    assert host.plant == "6dof" and host.crash_rate == twin.crash_rate
    assert host.mean_landing_error_m == pytest.approx(twin.mean_landing_error_m, abs=1e-3)


def test_the_shield_asked_for_on_the_plant_is_refused_in_python():
    with pytest.raises(ValueError, match="pass --no-shield"):
        evaluate("guidance", tests=3, shield=True, plant="6dof")
    with pytest.raises(ValueError, match="pass --no-shield"):
        evaluate(lambda obs: np.zeros((len(obs), 1), np.float32), tests=3, shield=True, plant="6dof")


@pytest.mark.slow  # about 35 s: env1's planners and the guidance law compiled on the plant
def test_demo_plant_6dof_writes_a_report_that_records_the_plant(tmp_path, capsys):
    out = tmp_path / "report"
    argv = ["demo", "--plant", "6dof", "--tests", "3", "--scenario", "env1", "--workers", "1", "--quiet"]
    rc, _, err = _run([*argv, "--out", str(out)], capsys)
    assert rc == 0, err
    assert "the safety shield is OFF" in err
    rep = json.loads((out / "report.json").read_text())
    assert rep["plant"] == "6dof" and [s["plant"] for s in rep["scenarios"]] == ["6dof"]
    assert rep["scenarios"][0]["shield"] is False and "6-DOF plant" in (out / "report.md").read_text()
