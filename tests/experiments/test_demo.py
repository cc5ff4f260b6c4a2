"""`parafoil-rl demo` end to end on a temporary planners folder (random actors), and its errors."""

from __future__ import annotations

import json
import re

import jax
import pytest

from parafoil_rl.app import cli
from parafoil_rl.learn import agents
from parafoil_rl.learn import training_run as trainer
from parafoil_rl.policy import checkpoint, networks
from parafoil_rl.policy import store as trained
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario


def make_policy(stem, scenario_name, seed=0, algo="itd3", **config_overrides):
    scenario = load_scenario(scenario_name)
    config = agents.load_config(algo, {"episodes": 20, "warmup_steps": 1000, "buffer_size": 5000, **config_overrides})
    actor = networks.init_actor(jax.random.PRNGKey(seed), env.OBS_SIZE, tuple(config.hidden))
    checkpoint.save(stem, actor, trainer.policy_manifest(config, scenario, 0))


@pytest.mark.slow
def test_demo_end_to_end(tmp_path, capsys, monkeypatch):
    import numpy as np

    from parafoil_rl.evaluation import feasibility
    from parafoil_rl.experiments import demo

    # Keep the test fast on a busy 2-core machine: stand-in feasibility labels (every 5th start
    # "unavoidable") and no guidance baseline; both are other modules' work with their own tests.
    monkeypatch.setattr(feasibility, "unavoidable", lambda starts, params: np.arange(len(starts)) % 5 == 0)
    monkeypatch.setattr(demo, "_guidance_baseline", lambda: None)
    monkeypatch.setenv("PARAFOIL_NO_JAX_CACHE", "1")  # no global JAX config change inside pytest
    planners = tmp_path / "planners"
    make_policy(planners / "itd3-env1" / "policy", "env1", 0)
    make_policy(planners / "td3-env1" / "policy", "env1", 1, "td3")
    make_policy(planners / "itd3-general" / "policy", "env1", 2, scenario_ranges="default")  # flies any scenario
    make_policy(planners / "td3-env2" / "policy", "env2", 3, "td3")  # another scenario's: not flown here
    out = tmp_path / "report"
    rc = cli.main(
        ["demo", "--zoo", str(planners), "--tests", "50", "--seed", "7", "--scenario", "env1", "--out", str(out)]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert f"report: {out / 'report.md'}" in cap.out  # names the folder at the end
    assert "| itd3-env1 |" in cap.out and "| td3-env1 |" in cap.out  # the table was printed
    assert "| itd3-general |" in cap.out and "td3-env2" not in cap.out
    assert "[" in cap.out and "s]" in cap.out  # progress lines
    md = (out / "report.md").read_text()
    for word in (
        "itd3-env1",
        "td3-env1",
        "LR10",
        "Fig. 10",
        "Table 5",
        "(434, 299)",
        "heading toward the target",
        "Failure case",
        "The paper's numbers",
    ):
        assert word in md, word
    rep = json.loads((out / "report.json").read_text())
    sec = rep["scenarios"][0]
    assert sec["tests"] == 50 and len(sec["evaluation"]) == 3
    assert {c["planner"] for c in sec["cases"]} >= {"itd3-env1", "td3-env1"}
    assert len([c for c in sec["cases"] if c["planner"] == "itd3-env1"]) == 9  # Figs 10-13, Table 5, Figs 23-24
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 8 and all(p.stat().st_size > 10_000 for p in pngs)
    for fig in sec["figures"]:  # every figure the report links exists
        assert (out / fig["path"]).is_file()
        assert f"]({fig['path']})" in md
    page = (out / "report.html").read_text()
    assert page.count("<img") == len(sec["figures"])
    # a table of contents whose every link has its target, and the embedded interactive replay
    links = set(re.findall(r"href='#([^']+)'", page))
    assert {"planners", "s-env1", "s-env1-replay"} <= links
    assert all(f"id='{a}'" in page for a in links)
    assert (
        "id='replay-env1'" in page
        and page.count("class='replay-data'") == 1
        and "replay_html" not in rep["scenarios"][0]
    )
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # temporary folder gone


def test_demo_missing_planners_clear_error(tmp_path, capsys, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    make_policy(empty / "itd3-env1" / "policy", "env1")
    rc = cli.main(["demo", "--zoo", str(empty), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "itd3-env2" in err and "missing" in err and "itd3-env1," not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()
    monkeypatch.setattr(trained, "shipped_names", lambda: [])
    rc = cli.main(["demo", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "itd3-env1, itd3-env2" in err


@pytest.mark.slow
@pytest.mark.skipif(not {"itd3-env1", "itd3-env2"} <= set(trained.shipped_names()), reason="no shipped planners yet")
def test_demo_on_shipped_planners(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PARAFOIL_NO_JAX_CACHE", "1")
    # env2 (wind, three zones) with the default safety shield; env1 flies in test_demo_end_to_end
    rc = cli.main(["demo", "--tests", "50", "--scenario", "env2", "--out", str(tmp_path / "r"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert (tmp_path / "r" / "report.md").is_file()


@pytest.mark.slow
@pytest.mark.skipif(not {"itd3-env1", "itd3-env2"} <= set(trained.shipped_names()), reason="no shipped planners yet")
def test_scenarios_in_child_processes_give_the_numbers_of_one_process(tmp_path, capsys, monkeypatch):
    import json

    monkeypatch.setenv("PARAFOIL_NO_JAX_CACHE", "1")
    reports = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        argv = ["demo", "--tests", "20", "--no-shield", "--quiet", "--workers", workers, "--out", str(out)]
        assert cli.main(argv) == 0, capsys.readouterr().err
        rep = json.loads((out / "report.json").read_text())
        reports.append({k: v for k, v in rep.items() if k not in ("created", "wall_s", "process_wall_s", "cpu_s")})
    assert reports[0]["scenarios"] and reports[0] == {**reports[1], "command": reports[0]["command"]}
