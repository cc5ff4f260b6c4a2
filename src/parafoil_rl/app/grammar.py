"""One flag for one thing: the options every command spells the same way.

Each concept below has one spelling in every command that has it (tests/e2e/test_grammar.py
walks every subcommand's parser against this table). Old spellings stay for one release as
hidden aliases that still work and print a one-line deprecation warning.
"""

from __future__ import annotations

import argparse
import sys
import warnings

# concept -> the one flag that spells it (docs/cli.md lists them with their defaults)
CONCEPTS = {
    "the planner(s) flown: a shipped name, a run folder, a policy file or a baseline": "--model",
    "a folder of planners, DIR/NAME/policy.{npz,json}": "--zoo",
    "the scenario: a name or a TOML path": "--scenario",
    "random starts flown and scored": "--tests",
    "random starts drawn to label, to draw or to make data": "--starts",
    "how many scenarios": "--count",
    "the seed of the command's random draws": "--seed",
    "the training seeds": "--seeds",
    "where the output goes": "--out",
    "no progress on the terminal": "--quiet",
    "the safety shield": "--shield",
    "the disturbance flown": "--disturbance",
    "the model flown (4-DOF or 6-DOF)": "--plant",
    "processes side by side": "--workers",
    "fly a planner trained on another layout without the warning": "--any-scenario",
    "seconds between MPC replans": "--replan-every",
    "a training config override": "--set",
}

SEED_DEFAULT = 123  # every command's --seed, except train's, which seeds the learner (default 0)


class _Deprecated(argparse.Action):
    """A hidden old spelling: stores into the new flag's dest and warns once that it is going."""

    def __init__(self, option_strings, dest, new: str, const_value=None, **kwargs):
        self.new, self.const_value = new, const_value
        if const_value is not None:
            kwargs["nargs"] = 0
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        warnings.warn(f"{option_string} is deprecated and will be removed: use {self.new}", FutureWarning, stacklevel=2)
        setattr(namespace, self.dest, self.const_value if self.const_value is not None else values)


def deprecated(parser, old: str, new: str, dest: str, *, const=None, **kwargs) -> None:
    """Accept `old` as a hidden alias of `new` (stored in `dest`); with `const`, a switch that
    stores `const`. Other keyword arguments (type, nargs, metavar) are those of `new`."""
    parser.add_argument(
        old, action=_Deprecated, dest=dest, new=new, const_value=const, default=argparse.SUPPRESS, **kwargs
    )


def add_quiet(parser, what: str = "progress") -> None:
    """--quiet (old spelling --no-progress): no progress lines. Progress shows only on a terminal anyway."""
    parser.add_argument("--quiet", action="store_true", help=f"no {what} (it shows only on a terminal anyway)")
    deprecated(parser, "--no-progress", "--quiet", dest="quiet", const=True)


def add_seed(parser, what: str, default: int = SEED_DEFAULT) -> None:
    """--seed: the seed of `what`, 0..2^32-1."""
    parser.add_argument("--seed", type=int, default=default, help=f"seed of {what}, 0..2^32-1 (default {default})")


def add_any_scenario(parser) -> None:
    """--any-scenario: fly a specialist on a layout it was not trained on without the warning."""
    parser.add_argument(
        "--any-scenario",
        action="store_true",
        help="a planner trained on another scenario flies with a warning; this flag silences it",
    )


def show_progress(quiet: bool) -> bool:
    """Whether to draw progress: on a terminal (standard error), unless --quiet."""
    return not quiet and sys.stderr.isatty()


class Stages:
    """One status line on a terminal (standard error) naming what a command is doing now, for
    the steps that take seconds without a count to show (loading, compiling, solving); nothing
    in a pipe or with --quiet. `done()` clears the line before the command's own output."""

    def __init__(self, quiet: bool, command: str):
        self.on, self.command, self.width = show_progress(quiet), command, 0

    def __call__(self, stage: str) -> None:
        if self.on:
            text = f"  {self.command}: {stage}..."
            print("\r" + text.ljust(self.width), end="", file=sys.stderr, flush=True)
            self.width = len(text)

    def done(self) -> None:
        if self.on and self.width:
            print("\r" + " " * self.width + "\r", end="", file=sys.stderr, flush=True)
            self.width = 0
