"""`parafoil-rl plan` and the case data: files, columns, the heading convention, clear errors."""

from __future__ import annotations

import csv
import json
import math

import jax
import numpy as np
import pytest

from parafoil_rl.app import cli
from parafoil_rl.experiments import paper_cases
from parafoil_rl.learn import agents
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.policy import checkpoint, networks
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario


def make_policy(stem, scenario_name="env1", seed=0):
    """A random (untrained) actor saved as a policy checkpoint: enough to fly, instantly made."""
    scenario = load_scenario(scenario_name)
    config = agents.load_config("itd3", {"episodes": 20, "warmup_steps": 1000, "buffer_size": 5000})
    actor = networks.init_actor(jax.random.PRNGKey(seed), env.OBS_SIZE, tuple(config.hidden))
    checkpoint.save(stem, actor, trainer.policy_manifest(config, scenario, 0))
    return stem


@pytest.fixture(scope="module")
def policy_env1(tmp_path_factory):
    return make_policy(tmp_path_factory.mktemp("pol") / "policy")


def _plan(argv, capsys):
    rc = cli.main(["plan", *argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.slow
def test_plan_writes_csv_json_png_consistent(policy_env1, tmp_path, capsys):
    out = tmp_path / "out"
    rc, stdout, err = _plan(
        [
            "--scenario",
            "env1",
            "--start",
            "150",
            "150",
            "--heading",
            "45",
            "--model",
            str(policy_env1),
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0, err
    for word in ("landing point", "landing error", "outcome", "plan time", "after a JIT warm-up"):
        assert word in stdout
    rows = list(csv.reader((out / "trajectory.csv").open()))
    assert rows[0] == ["t", "x", "y", "z", "heading", "action", "overridden"]
    data = json.loads((out / "trajectory.json").read_text())
    for key in (
        "landing_point",
        "landing_error_m",
        "outcome",
        "plan_time_s",
        "scenario",
        "model",
        "start",
        "heading_deg",
        "trajectory",
    ):
        assert key in data
    assert data["columns"] == ["t", "x", "y", "z", "heading", "action", "overridden"]
    assert data["start"] == [150.0, 150.0] and data["heading_deg"] == 45.0
    assert data["outcome"] in env.OUTCOMES[1:]
    assert 0 < data["plan_time_s"] < 5
    traj = data["trajectory"]
    assert len(traj) == len(rows) - 1 >= 2
    # landing point = the last row, in both files; the landing row has no action
    last_csv = rows[-1]
    assert float(last_csv[1]) == pytest.approx(data["landing_point"][0], abs=1e-3)
    assert float(last_csv[2]) == pytest.approx(data["landing_point"][1], abs=1e-3)
    assert traj[-1][1:3] == pytest.approx(data["landing_point"], abs=1e-4)
    assert last_csv[5] == "" and traj[-1][5] is None
    assert all(r[5] is not None and -1 <= r[5] <= 1 for r in traj[:-1])
    # first row is the start; time goes up by the step; altitude goes down
    assert traj[0][:5] == pytest.approx([0.0, 150.0, 150.0, 500.0, 45.0], abs=1e-3)
    t = np.array([r[0] for r in traj])
    assert np.all(np.diff(t) > 0) and np.all(np.diff(t)[:-1] == pytest.approx(1.0))
    if data["outcome"] == "landed":
        assert traj[-1][3] == pytest.approx(0.0, abs=1e-6)
        tx, ty = 400.0, 400.0
        assert data["landing_error_m"] == pytest.approx(math.hypot(traj[-1][1] - tx, traj[-1][2] - ty), abs=1e-3)
    else:
        assert data["landing_error_m"] is None
    assert (out / "plan.png").stat().st_size > 10_000
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary leftovers


@pytest.mark.parametrize("heading, axis, sign", [(90, 1, 1), (180, 0, -1)])
def test_heading_degrees_counter_clockwise_from_x(policy_env1, tmp_path, capsys, heading, axis, sign):
    out = tmp_path / f"h{heading}"
    rc, _, err = _plan(
        [
            "--scenario",
            "env1",
            "--start",
            "250",
            "250",
            "--heading",
            str(heading),
            "--model",
            str(policy_env1),
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0, err
    traj = json.loads((out / "trajectory.json").read_text())["trajectory"]
    d = np.array(traj[1][1:3]) - np.array(traj[0][1:3])
    assert sign * d[axis] > 5.0  # 7.5 m/s for 1 s, barely bent by a turn
    assert abs(d[1 - axis]) < 4.0
    assert traj[0][4] == pytest.approx(heading % 360, abs=1e-3)


def test_default_heading_points_at_target(policy_env1, tmp_path, capsys):
    out = tmp_path / "o"
    rc, stdout, _ = _plan(
        ["--scenario", "env1", "--start", "100", "100", "--model", str(policy_env1), "--out", str(out)], capsys
    )
    assert rc == 0
    assert json.loads((out / "trajectory.json").read_text())["heading_deg"] == 45.0
    assert "toward the target" in stdout


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--start", "100", "200"], "inside no-fly zone"),
        (["--start", "600", "100"], "outside the area"),
        (["--start", "-1", "100"], "outside the area"),
        (["--start", "nan", "100"], "finite"),
        (["--start", "100", "100", "--heading", "nan"], "finite"),
        (["--start", "100", "100", "--model", "no-such-model"], "not found"),
        (["--start", "100", "100", "--scenario", "env9"], "env9"),
    ],
)
def test_bad_input_exit_2_one_line(policy_env1, tmp_path, capsys, argv, words):
    out = tmp_path / "o"
    base = ["--model", str(policy_env1)] if "--model" not in argv else []
    rc, stdout, err = _plan([*argv, *base, "--out", str(out)], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("parafoil-rl plan: error:"), err
    assert words in lines[0]
    assert not out.exists()  # nothing written on error


def test_corrupt_checkpoint_and_wrong_scenario(tmp_path, capsys):
    stem = make_policy(tmp_path / "bad" / "policy")
    npz = stem.with_suffix(".npz")
    npz.write_bytes(npz.read_bytes()[:-20] + b"x" * 20)
    out = tmp_path / "o"
    rc, _, err = _plan(["--start", "100", "100", "--model", str(stem), "--out", str(out)], capsys)
    assert rc == 2 and "corrupt" in err and len(err.strip().splitlines()) == 1
    env2 = make_policy(tmp_path / "e2" / "policy", "env2")
    # a specialist on another layout flies with one warning line (as in evaluate); --any-scenario: none
    rc, _, err = _plan(["--scenario", "env1", "--start", "100", "100", "--model", str(env2), "--out", str(out)], capsys)
    assert rc == 0 and "warning: " in err and "trained on scenario 'env2'" in err and "--any-scenario" in err
    rc, _, err = _plan(
        ["--scenario", "env1", "--start", "100", "100", "--model", str(env2), "--any-scenario", "--out", str(out)],
        capsys,
    )
    assert rc == 0 and "trained on" not in err, err


def test_output_replaced_only_when_complete(policy_env1, tmp_path, capsys, monkeypatch):
    from parafoil_rl.experiments import plots

    out = tmp_path / "o"
    rc, _, _ = _plan(["--start", "150", "150", "--model", str(policy_env1), "--out", str(out)], capsys)
    assert rc == 0
    before = (out / "trajectory.json").read_text()

    def broken(*a, **k):
        raise ValueError("plot failed")

    monkeypatch.setattr(plots, "plot_case", broken)
    rc, _, err = _plan(["--start", "250", "250", "--model", str(policy_env1), "--out", str(out)], capsys)
    assert rc == 2 and "plot failed" in err
    assert (out / "trajectory.json").read_text() == before  # the old result is intact
    assert sorted(p.name for p in out.iterdir()) == ["plan.png", "trajectory.csv", "trajectory.json"]


def test_paper_cases_and_heading_rule():
    env1, env2 = load_scenario("env1"), load_scenario("env2")
    c1, c2 = paper_cases.paper_cases(env1), paper_cases.paper_cases(env2)
    assert [(c.x, c.y) for c in c1] == [
        (150, 150),
        (100, 400),
        (250, 250),
        (400, 130),
        (434, 299),
        (72, 312),
        (339, 452),
        (20, 180),
        (120, 440),
    ]
    assert [(c.x, c.y) for c in c2] == [(198, 432), (115, 234), (232, 56), (338, 456), (432, 325), (165, 99)]
    assert [c.source for c in c1][:4] == ["Fig. 10", "Fig. 11", "Fig. 12", "Fig. 13"]
    assert [c.source for c in paper_cases.paper_cases(env1, "failures")] == ["Fig. 23", "Fig. 24"]
    assert [c.heading_deg for c in c1[:4]] == [45, 0, 45, 90]
    for c in c1 + c2:
        assert c.heading_deg == round(c.heading_deg) and 0 <= c.heading_deg < 360
        bearing = math.degrees(math.atan2(400 - c.y, 400 - c.x)) % 360
        assert abs((c.heading_deg - bearing + 180) % 360 - 180) <= 0.5
        assert f"heading {c.heading_deg:g}°" in c.label
    assert len(paper_cases.paper_cases(env1, "table5")) == 3 and len(paper_cases.paper_cases(env2, "figures")) == 4


def test_find_failure_prefers_avoidable_crash_then_worst_landing():
    L, Z, OUT = env.LANDED, env.NO_FLY_ZONE, env.OUT_OF_AREA
    starts = np.arange(15, dtype=float).reshape(5, 3)
    outcome = np.array([L, Z, L, OUT, L])
    err = np.array([3.0, np.nan, 30.0, np.nan, 7.0])
    f = paper_cases.find_failure(outcome, err, starts, unavoidable=np.array([0, 1, 0, 0, 0], bool))
    assert (f.kind, f.index, f.outcome) == ("avoidable crash", 3, "out_of_area")
    f = paper_cases.find_failure(outcome, err, starts, unavoidable=np.array([0, 1, 0, 1, 0], bool))
    assert (f.kind, f.index, f.landing_error) == ("worst landing", 2, 30.0)
    assert f.start == (6.0, 7.0, 8.0)
    f = paper_cases.find_failure(outcome, err, starts)
    assert (f.kind, f.index) == ("crash", 1)


@pytest.mark.slow
def test_plan_ocp_same_output(tmp_path, capsys):
    out = tmp_path / "ocp"
    rc, stdout, err = _plan(
        ["--scenario", "env1", "--start", "300", "300", "--heading", "45", "--model", "ocp", "--out", str(out)],
        capsys,
    )
    assert rc == 0, err
    data = json.loads((out / "trajectory.json").read_text())
    assert data["planner"] == "ocp" and data["columns"] == ["t", "x", "y", "z", "heading", "action", "overridden"]
    assert data["outcome"] == "landed" and data["landing_error_m"] < 1.0  # simulator-checked
    assert data["trajectory"][-1][1:3] == pytest.approx(data["landing_point"], abs=1e-4)
    assert data["trajectory"][0][4] == pytest.approx(45.0, abs=1e-3)  # degrees in the files for both planners
    assert "IPOPT" in stdout and (out / "plan.png").is_file()


def test_plan_ocp_unavailable_is_a_clear_error(tmp_path, capsys, monkeypatch):
    import sys

    import parafoil_rl.planners

    monkeypatch.setitem(sys.modules, "parafoil_rl.planners.ocp", None)  # import now raises ImportError
    monkeypatch.delattr(parafoil_rl.planners, "ocp", raising=False)
    rc, _, err = _plan(["--start", "300", "300", "--model", "ocp", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "OCP planner not available" in err and len(err.strip().splitlines()) == 1
