"""The `parafoil-rl` command line.

Each subcommand lives in the module that does its job; that module exposes
`configure_cli(parser)` (adds arguments) and `run_cli(args) -> int` (does the work).
This file only dispatches and turns user errors into one clear line and a non-zero exit (2).
Set PARAFOIL_DEBUG=1 to see the full traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# name -> (module, one-line help). Order is the order shown by --help.
COMMANDS = {
    "demo": (
        "parafoil_rl.app.demo",
        "the main job: shipped planners on the paper's cases, tables and a report",
    ),
    "plan": ("parafoil_rl.app.plan", "plan one flight from a start (learned policy or optimal control)"),
    "train": ("parafoil_rl.app.train", "train DDPG, TD3 or improved TD3 on a scenario"),
    "evaluate": ("parafoil_rl.app.evaluate", "score trained planners on random starts (the paper's table row)"),
    "reproduce": ("parafoil_rl.app.reproduce", "regenerate the paper comparison: training, tables, figures"),
    "export": ("parafoil_rl.app.export", "write a trained planner as ONNX, checked with onnxruntime"),
    "simulate": ("parafoil_rl.app.simulate", "fly a simple geometric guidance law from a few starts and plot it"),
    "demonstrations": (
        "parafoil_rl.app.demonstrations",
        "fly the OCP from training starts: demonstrations for the replay buffer",
    ),
    "feasibility": ("parafoil_rl.app.feasibility", "measure the share of starts from which a crash cannot be avoided"),
    "scenarios": ("parafoil_rl.app.scenarios", "sample scenarios from the generalist's distribution, or draw one"),
}


class UserError(Exception):
    """A problem with what the user asked for (bad value, missing file, ...): shown as one line."""


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser. Only the chosen subcommand's module is imported (JAX loads only when needed)."""
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = argparse.ArgumentParser(
        prog="parafoil-rl",
        description="Real-time parafoil trajectory planning with DDPG, TD3 and improved TD3 "
        "(Yu, Sun & Sun 2022). Scenarios are names (env1, env2) or paths to TOML files. "
        "Run 'parafoil-rl COMMAND --help' for a command's options. Errors are one line and exit 2; "
        "set PARAFOIL_DEBUG=1 for a traceback.",
    )
    from parafoil_rl import __version__

    parser.add_argument("--version", action="version", version=f"parafoil-rl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        if name != chosen:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or help_text).strip()
        p = sub.add_parser(name, help=help_text, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
        module.configure_cli(p)
        p.set_defaults(_run=module.run_cli)
    return parser


SEED_MAX = 2**32 - 1


def check_seeds(args) -> None:
    """Every command's --seed / --seeds must lie in 0..2^32-1 (what a JAX PRNG key holds)."""
    for flag, values in (("--seed", getattr(args, "seed", None)), ("--seeds", getattr(args, "seeds", None))):
        for v in values if isinstance(values, list) else [values]:
            if v is not None and not 0 <= v <= SEED_MAX:
                raise UserError(f"{flag} must lie in 0..{SEED_MAX}, got {v}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    import warnings

    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        print(f"parafoil-rl {args.command}: warning: {message}", file=file or sys.stderr)

    warnings.showwarning = one_line_warning  # the CLI's warnings are one line, like its errors
    try:
        check_seeds(args)
        from parafoil_rl.experiments.compile_cache import enable_compile_cache

        enable_compile_cache()  # every command: a second run loads its compiled programs from disk
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (UserError, ValueError, OSError, RuntimeError, MemoryError) as exc:
        if os.environ.get("PARAFOIL_DEBUG"):
            raise
        print(f"parafoil-rl {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
