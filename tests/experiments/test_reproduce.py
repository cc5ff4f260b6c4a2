"""`parafoil-rl reproduce --quick` end to end: train, evaluate, tables, figures, ship."""

from __future__ import annotations

import json

import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.experiments import reproduce


def test_quick_plan_covers_the_paper_comparison_and_ablation():
    names = {g.name for g in reproduce.plan_groups(quick=True)}
    for sc in ("env1", "env2"):
        assert {f"ddpg-{sc}", f"td3-{sc}", f"itd3-{sc}"} <= names
    full = reproduce.plan_groups(quick=False)
    seeds = {g.name: len(g.seeds) for g in full}
    assert seeds["itd3-env1"] >= 5 and seeds["td3-env2"] >= 5 and seeds["ddpg-env1"] >= 3
    stds = {g.overrides.get("exploration_std") for g in full if g.name.startswith("td3-std")}
    assert stds == {0.4, 1.0, 2.0} and all(len(g.seeds) >= 3 for g in full if g.name.startswith("td3-std"))


@pytest.mark.slow
def test_reproduce_quick_runs(tmp_path, capsys):
    out, runs, ship = tmp_path / "out", tmp_path / "runs", tmp_path / "ship"
    rc = cli_main(
        [
            "reproduce",
            "--quick",
            "--only",
            "itd3-env1",
            "td3-env1",
            "--episodes",
            "30",  # exploring-start episodes are short (200-800 steps for 30): enough for some updates
            "--set",
            "warmup_steps=256",
            "--tests",
            "30",
            "--runs",
            str(runs),
            "--out",
            str(out),
            "--ship",
            str(ship),
            "--eval-every",
            "0",  # the runs' own evaluations (eval.csv) are not what this test checks
        ]
    )
    assert rc == 0
    text = (out / "results.md").read_text()
    assert "## Table 3: env1" in text and "| ITD3 | 2 |" in text and "## Table 5" in text
    result = json.loads((out / "eval" / "itd3-env1.json").read_text())
    assert result["tests"] == 30 and len(result["per_model"]) == 2
    assert 0.0 <= result["crash_rate"] <= 1.0
    assert (out / "logs" / "itd3-env1" / "seed_1" / "episodes.csv.gz").is_file()  # compact_log
    figures = {p.name for p in (out / "figures").glob("*.png")}
    assert {"fig08-training-starts-env1.png", "fig09-reward-env1.png", "fig10-itd3-env1.png"} <= figures
    assert (ship / "itd3-env1" / "policy.npz").is_file()
    manifest = json.loads((ship / "itd3-env1" / "policy.json").read_text())
    assert manifest["trained_by"].startswith("parafoil-rl train --algo itd3 --scenario env1")
    # --ship-as: one group under another name, its seed picked on the validation starts with the shield
    rc = cli_main(
        ["reproduce", "--quick", "--skip-train", "--only", "td3-env1", "--tests", "30", "--runs", str(runs)]
        + ["--out", str(out), "--ship", str(tmp_path / "ship2"), "--ship-as", "td3-env1=my-planner"]
    )
    assert rc == 0
    assert [p.name for p in (tmp_path / "ship2").iterdir()] == ["my-planner"]  # only the group asked, renamed
    manifest = json.loads((tmp_path / "ship2" / "my-planner" / "policy.json").read_text())
    assert manifest["group"] == "td3-env1" and "shield on" in manifest["selected_on"]
    assert manifest["seed"] in (0, 1) and manifest["check_case"]
    capsys.readouterr()
    assert cli_main(["reproduce", "--quick", "--skip-train", "--only", "td3-env1", "--ship-as", "td3-env1=x"]) == 2
    assert "needs --ship DIR" in capsys.readouterr().err


def test_ship_as_picks_the_most_precise_seed_near_the_best_lr10():
    per = [
        {"lr10": 0.950, "mean_landing_error_m": 2.0},
        {"lr10": 0.945, "mean_landing_error_m": 0.5},  # within 1 point: the most precise wins
        {"lr10": 0.930, "mean_landing_error_m": 0.1},  # too far below the best LR10
    ]
    assert reproduce.precise_within(per) == 1
    assert reproduce.precise_within(per, window=0.0) == 0
    assert reproduce.precise_within(per, window=0.05) == 2
