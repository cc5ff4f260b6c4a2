"""One grammar across the CLI: every subcommand's parser walked against a table of concepts
(app/grammar.py), the old spellings kept as warning aliases, and every example in the commands'
--help and in the README parsed, with the planners and scenarios it names resolved.

Only parsers are built here: no command runs, so the whole file takes a few seconds."""

from __future__ import annotations

import argparse
import re
import shlex
import warnings
from pathlib import Path

import pytest

from parafoil_rl.app import cli, grammar
from parafoil_rl.evaluation.policies import BASELINES
from parafoil_rl.policy.store import shipped_names
from parafoil_rl.sim.scenario import SHIPPED

ROOT = Path(__file__).resolve().parents[2]

# Flags that belong to one command's own job (not a concept two commands share). A flag that is
# in neither this table nor grammar.CONCEPTS fails the walk: a new flag must be placed in one.
OWN_FLAGS = {
    "demo": {"--ocp"},
    "plan": {"--start", "--heading", "--ocp-guess", "--animate", "--html"},
    "train": {
        "--algo",
        "--reward",
        "--episodes",
        "--disturbance-levels",
        "--ray",
        "--config",
        "--resume",
        "--restart",
        "--checkpoint-every",
        "--eval-every",
        "--eval-tests",
        "--keep-buffer",
        "--chunk-steps",
    },  # fmt: skip
    "evaluate": {"--group", "--compare-shield", "--plot"},
    "reproduce": {
        "--quick",
        "--runs",
        "--episodes",
        "--ray",
        "--only",
        "--skip-train",
        "--ship",
        "--ship-as",
        "--eval-every",
    },  # fmt: skip
    "export": {"--check-samples", "--tolerance", "--state-input"},
    "simulate": set(),
    "demonstrations": {"--algo", "--margin", "--ranges"},
    "feasibility": {"--validate"},
    "scenarios sample": {"--ranges", "--png"},
    "scenarios show": set(),
    "scenarios check": {"--ranges"},
}
# The spellings the grammar replaced: hidden aliases for one release, never shown.
OLD = {
    ("plan", "--planner"): ("planner", ["ocp"], "ocp"),
    ("evaluate", "--json"): ("json", ["x.json"], "x.json"),
    ("demo", "--planners"): ("zoo", ["DIR"], "DIR"),
    ("train", "--no-progress"): ("quiet", [], True),
    ("reproduce", "--no-progress"): ("quiet", [], True),
    ("demonstrations", "--flights"): ("starts", ["7"], 7),
    ("scenarios sample", "--n"): ("count", ["3"], 3),
}
REQUIRED = {"plan": ["--start", "1", "2"], "demonstrations": ["--out", "x"], "scenarios sample": ["--out", "x"]}


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def commands() -> dict[str, argparse.ArgumentParser]:
    """Every leaf command's parser: 'plan', ..., and the nested 'scenarios sample' and the like."""
    out = {}
    for name in cli.COMMANDS:
        p = _subparser(cli.build_parser([name]), name)
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if subs:
            out.update({f"{name} {k}": v for k, v in subs[0].choices.items()})
        else:
            out[name] = p
    return out


def visible_flags(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """The long flags a user sees in --help, each under its first spelling (--shield for
    --shield/--no-shield)."""
    return {
        a.option_strings[0]: a
        for a in p._actions
        if a.option_strings and a.help != argparse.SUPPRESS and a.option_strings[0] != "-h"
    }


def hidden_flags(p: argparse.ArgumentParser) -> set[str]:
    return {s for a in p._actions if a.help == argparse.SUPPRESS for s in a.option_strings}


COMMANDS = commands()


def test_every_command_is_walked():
    assert set(COMMANDS) == set(OWN_FLAGS), "OWN_FLAGS must list every command (and only those)"


@pytest.mark.parametrize("command", sorted(OWN_FLAGS))
def test_every_flag_is_a_concept_or_the_commands_own(command):
    shared = set(grammar.CONCEPTS.values())
    unknown = set(visible_flags(COMMANDS[command])) - shared - OWN_FLAGS[command]
    assert not unknown, f"{command}: {sorted(unknown)} spell no concept of app/grammar.py and are not its own"
    stale = OWN_FLAGS[command] - set(visible_flags(COMMANDS[command]))
    assert not stale, f"{command}: OWN_FLAGS lists {sorted(stale)}, which the command does not have"


def test_one_flag_per_concept_and_no_flag_is_two_concepts():
    flags = list(grammar.CONCEPTS.values())
    assert len(flags) == len(set(flags)), "two concepts share a flag"
    own = {f for fs in OWN_FLAGS.values() for f in fs}
    assert not own & set(flags), f"{sorted(own & set(flags))}: both a shared concept and a command's own"


def test_a_flag_owned_by_two_commands_means_one_thing():
    """A flag two commands own (--episodes, --algo, --ray, --ranges) has a help text naming the
    same thing in both: the first three words agree."""
    seen: dict[str, tuple[str, str]] = {}
    for command, flags in OWN_FLAGS.items():
        for flag in flags:
            words = " ".join(str(visible_flags(COMMANDS[command])[flag].help).split()[:3]).lower()
            if flag in seen and flag not in ("--episodes", "--ray", "--algo"):  # the same words by construction
                assert words == seen[flag][1], f"{flag}: '{words}' in {command}, '{seen[flag][1]}' in {seen[flag][0]}"
            seen.setdefault(flag, (command, words))


def test_old_spellings_are_hidden_and_shown_nowhere():
    for (command, old), _ in OLD.items():
        assert old in hidden_flags(COMMANDS[command]), f"{command} {old}: the old spelling must still parse"
    for command, p in COMMANDS.items():
        shown = set(visible_flags(p))
        assert not shown & {old for (_, old) in OLD}, f"{command} shows an old spelling: {shown & {o for _, o in OLD}}"


@pytest.mark.parametrize(("command", "old"), sorted(OLD))
def test_an_old_spelling_still_works_and_warns(command, old):
    dest, values, expected = OLD[(command, old)]
    argv = [*command.split(), *REQUIRED.get(command, []), old, *values]
    with pytest.warns(FutureWarning, match=f"{old} is deprecated"):
        args = cli.build_parser(argv).parse_args(argv)
    assert getattr(args, dest) == expected


@pytest.mark.parametrize("command", sorted(c for c in OWN_FLAGS if "--seed" in visible_flags(COMMANDS[c])))
def test_the_same_defaults(command):
    """--seed is 123 wherever it seeds the command's draws (train's seeds the learner: 0);
    --plant 4dof; --shield on (None: the command's default, on wherever it applies)."""
    flags = visible_flags(COMMANDS[command])
    if command == "train":  # None: the config's seed, 0
        assert flags["--seed"].default in (None, 0) and "(default 0)" in flags["--seed"].help
    else:
        assert flags["--seed"].default == grammar.SEED_DEFAULT, f"{command} --seed"
    if "--plant" in flags:
        assert flags["--plant"].default == "4dof"
    if "--shield" in flags:
        assert flags["--shield"].default is None


def _examples(text: str) -> list[list[str]]:
    """The `parafoil-rl ...` command lines in `text` (comments and continuation lines joined)."""
    text = text.replace("\\\n", " ")
    out = []
    for line in text.splitlines():
        m = re.search(r"(?:^|\s)parafoil-rl (\w.*)", line)
        if m and not line.lstrip().startswith(("#", "`")):
            out.append(shlex.split(m.group(1).split(" #")[0]))
    return out


def _resolvable(argv: list[str], where: str) -> None:
    """Parse `argv`; a bare planner or scenario name it gives (no folder, no suffix) must exist."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)  # an example must not use an old spelling
        try:
            args = cli.build_parser(argv).parse_args(argv)
        except SystemExit as exc:
            raise AssertionError(f"{where}: `parafoil-rl {shlex.join(argv)}` does not parse") from exc
    models = getattr(args, "model", None) or []
    for m in [models] if isinstance(models, str) else models:
        if "/" not in m and "." not in m and ":" not in m:
            assert m in shipped_names() or m in BASELINES, f"{where}: --model {m} is no shipped planner"
    scenarios = getattr(args, "scenario", None) or []
    for s in [scenarios] if isinstance(scenarios, str) else scenarios:
        if "/" not in s and "." not in s:
            assert s in SHIPPED, f"{where}: --scenario {s} is no shipped scenario"


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_help_examples_parse_and_name_what_exists(command):
    import importlib

    doc = importlib.import_module(cli.COMMANDS[command][0]).__doc__ or ""
    examples = _examples(doc)
    for argv in examples:
        _resolvable(argv, f"{command} --help")


def test_readme_examples_parse_and_name_what_exists():
    readme = (ROOT / "README.md").read_text()
    examples = _examples(readme)
    assert len(examples) >= 20, "the README's command block was not found"
    for argv in examples:
        _resolvable(argv, "README.md")


def test_a_stale_example_fails():
    """The check can fail: an unknown planner name and an unknown flag are both caught."""
    with pytest.raises(AssertionError, match="no shipped planner"):
        _resolvable(["evaluate", "--model", "td3-env1"], "here")
    with pytest.raises(AssertionError, match="does not parse"):
        _resolvable(["evaluate", "--no-such-flag"], "here")
    with pytest.raises(FutureWarning):
        _resolvable(["evaluate", "--json", "x.json"], "here")


def test_docs_list_every_concept_and_old_spelling():
    text = (ROOT / "docs" / "cli.md").read_text()
    for flag in grammar.CONCEPTS.values():
        assert f"`{flag}`" in text, f"docs/cli.md does not list {flag}"
    for command, old in OLD:
        assert old in text, f"docs/cli.md does not list the old spelling {command} {old}"


def test_stages_name_each_step_on_a_terminal_and_nothing_in_a_pipe(monkeypatch, capsys):
    from parafoil_rl.app import grammar

    grammar.Stages(False, "plan")("loading")  # pytest's stderr is no terminal: nothing
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(grammar, "show_progress", lambda quiet: not quiet)
    stages = grammar.Stages(False, "plan")
    stages("loading itd3-env1")
    stages("flying")
    stages.done()
    err = capsys.readouterr().err
    assert "plan: loading itd3-env1..." in err and "plan: flying..." in err
    assert err.endswith("\r") and err.split("\r")[-2].strip() == ""  # the line is cleared for the output
    grammar.Stages(True, "plan")("loading")  # --quiet
    assert capsys.readouterr().err == ""
