"""Measure the unavoidable share of uniform random starts: the starts from which no steering can
avoid a crash (the crash floor every planner's rate is read against; docs/design.md).

    parafoil-rl feasibility                          # env1 and env2, 20000 starts each
    parafoil-rl feasibility --scenario env2 --starts 5000 --validate 100

With --validate N, N starts labelled unavoidable are also searched at random for an escape (4096
control sequences of 60 s each), and the labels are recomputed with three final circles instead
of one. `python -m parafoil_rl.evaluation.feasibility` runs this command too.
"""

from __future__ import annotations

from parafoil_rl.app import grammar


def configure_cli(p) -> None:
    p.add_argument(
        "--scenario",
        action="append",
        default=None,
        help="scenario name or TOML path; repeat for several (default: env1 and env2)",
    )
    p.add_argument("--starts", type=int, default=20_000, help="uniform random starts per scenario (default 20000)")
    grammar.add_seed(p, "the starts")
    p.add_argument(
        "--validate", type=int, default=0, help="random-search check of this many labelled starts per class (default 0)"
    )


def run_cli(args) -> int:
    from parafoil_rl.evaluation.feasibility import report

    if args.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {args.starts}")
    if args.validate < 0:
        raise ValueError(f"--validate must be >= 0, got {args.validate}")
    for line in report(args.scenario or ["env1", "env2"], args.starts, args.seed, args.validate):
        print(line, flush=True)
    return 0
