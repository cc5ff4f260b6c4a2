"""`parafoil-rl reproduce --quick` end to end: train, evaluate, tables, figures, ship."""

from __future__ import annotations

import json

from parafoil_rl.app import reproduce
from parafoil_rl.app.cli import main as cli_main


def test_quick_plan_covers_the_paper_comparison_and_ablation():
    names = {g.name for g in reproduce.plan_groups(quick=True)}
    for sc in ("env1", "env2"):
        assert {f"ddpg-{sc}", f"td3-{sc}", f"itd3-{sc}"} <= names
    full = reproduce.plan_groups(quick=False)
    seeds = {g.name: len(g.seeds) for g in full}
    assert seeds["itd3-env1"] >= 5 and seeds["td3-env2"] >= 5 and seeds["ddpg-env1"] >= 3
    stds = {g.overrides.get("exploration_std") for g in full if g.name.startswith("td3-std")}
    assert stds == {0.4, 1.0, 2.0} and all(len(g.seeds) >= 3 for g in full if g.name.startswith("td3-std"))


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
        ]
    )
    assert rc == 0
    text = (out / "results.md").read_text()
    assert "## Table 3: env1" in text and "| ITD3 | 2 |" in text and "## Table 5" in text
    result = json.loads((out / "eval" / "itd3-env1.json").read_text())
    assert result["tests"] == 30 and len(result["per_model"]) == 2
    assert 0.0 <= result["crash_rate"] <= 1.0
    assert (out / "logs" / "itd3-env1" / "seed_1" / "episodes.csv").is_file()
    figures = {p.name for p in (out / "figures").glob("*.png")}
    assert {"fig08-training-starts-env1.png", "fig09-reward-env1.png", "fig10-itd3-env1.png"} <= figures
    assert (ship / "itd3-env1" / "policy.npz").is_file()
    manifest = json.loads((ship / "itd3-env1" / "policy.json").read_text())
    assert manifest["trained_by"].startswith("parafoil-rl train --algo itd3 --scenario env1")
