"""Everything the README shows users works: its Python snippets run, its commands exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.slow
def test_readme_python_snippets_run():
    blocks = _blocks("python")
    assert blocks, "the README shows no Python"
    for code in blocks:
        exec(compile(code, str(README), "exec"), {})


def test_readme_commands_exist():
    from parafoil_rl.app.cli import COMMANDS

    shown = {m.group(1) for block in _blocks("bash") for m in re.finditer(r"^parafoil-rl (\w+)", block, flags=re.M)}
    assert shown, "the README shows no parafoil-rl command"
    assert shown <= set(COMMANDS), f"README shows unknown commands: {shown - set(COMMANDS)}"


@pytest.mark.parametrize(
    "name",
    [
        "parafoil_rl.env",
        "parafoil_rl.Scenario",
        "parafoil_rl.load_scenario",
        "parafoil_rl.ScenarioError",
        "parafoil_rl.sim.contract.FunctionalEnv",
        "parafoil_rl.policy.store.load_planner",
        "parafoil_rl.evaluation.rollout.fly",
    ],
)
def test_public_names_import(name):
    import importlib

    module, _, attr = name.rpartition(".")
    assert hasattr(importlib.import_module(module), attr)


def test_env_module_satisfies_the_contract():
    from parafoil_rl import env
    from parafoil_rl.sim import contract

    assert isinstance(env, contract.FunctionalEnv)
    assert contract.obs_size(env, env.default_params) == len(env.OBS_NAMES)
    assert env.action_space(env.default_params).shape == (1,)
    with pytest.raises(TypeError, match="missing"):
        contract.check_env(object())


def test_manual_is_self_contained(capsys):
    """No reference to documents outside the repository (a spec, an issue tracker) in the code,
    the docs or any --help; docs/model.md exists and states the unit conventions."""
    root = README.parent
    pattern = re.compile(r"\bSPEC\b|\bissue \d+|\bissues? #\d+", re.I)
    files = [README, *(root / "docs").glob("*.md"), *(root / "src").rglob("*.py"), *(root / "src").rglob("*.toml")]
    hits = [f"{p.relative_to(root)}: {m.group(0)}" for p in files for m in pattern.finditer(p.read_text())]
    assert not hits, hits
    from parafoil_rl.app.cli import COMMANDS, main

    for name in COMMANDS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        text = capsys.readouterr().out
        assert "usage:" in text and not pattern.search(text), name
    model = (root / "docs" / "model.md").read_text()
    assert "degrees" in model and "radians" in model and "## Observation" in model
