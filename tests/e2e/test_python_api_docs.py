"""docs/python-api.md's examples run as shown: its Python blocks in order, in one namespace,
in a scratch folder where its `parafoil-rl export` command has run first."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "python-api.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC.read_text(), flags=re.S)


def _examples() -> list[str]:
    """The runnable Python blocks (the first one is the signatures, not an example)."""
    return [b for b in _blocks("python") if "-> Evaluation" not in b]


def _run_commands(tmp_path, monkeypatch) -> None:
    from parafoil_rl.app.cli import main

    monkeypatch.chdir(tmp_path)
    for block in _blocks("bash"):
        for line in block.splitlines():
            if line.startswith("parafoil-rl "):
                assert main(line.split()[1:]) == 0, line


@pytest.mark.slow
def test_the_python_api_examples_run(tmp_path, monkeypatch, capsys):
    _run_commands(tmp_path, monkeypatch)
    blocks = [b for b in _examples() if "stable_baselines3" not in b]
    assert len(blocks) >= 4, "docs/python-api.md lost its examples"
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), namespace)
    printed = capsys.readouterr().out
    assert "| planner | LR10 |" in printed and "pursuit" in printed and "guidance" in printed


@pytest.mark.slow
@pytest.mark.parametrize("env", ["gym.make", "SB3VecEnv"])
def test_the_sb3_examples_run(env, capsys):
    """The SB3 blocks: TD3 on the single Gymnasium env, and on the vector env through SB3VecEnv."""
    pytest.importorskip("stable_baselines3")
    (code,) = [b for b in _examples() if "stable_baselines3" in b and env in b]
    exec(compile(code, str(DOC), "exec"), {})
    assert "| planner | LR10 |" in capsys.readouterr().out
