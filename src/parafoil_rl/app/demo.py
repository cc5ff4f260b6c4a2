"""The main job on the shipped defaults: the shipped planners on the paper's cases and on random
tests, the tables, and a report folder with figures.

    parafoil-rl demo                      # -> ./parafoil-report/report.md (+ report.html, PNGs)
    parafoil-rl demo --tests 1000 --seed 123 --out my-report
    parafoil-rl demo --zoo runs/ship       # planners from a folder of NAME/policy.{npz,json}
    parafoil-rl demo --scenario my.toml --tests 200   # any scenario file: the generalist flies it
    parafoil-rl demo --plant 6dof --no-shield --tests 200   # every planner on the 6-DOF plant

It loads every shipped planner (itd3-env1 and itd3-env2 are required; td3-*, ddpg-* and others
are used when present), flies the paper's case starts (Figs 10-17 and Table 5; the start heading
points at the target, rounded to a whole degree, since the paper gives none), evaluates --tests
random starts per scenario with every planner (evaluate.py's procedure: the same starts for all,
feasibility labels, metrics.aggregate CIs: the numbers `parafoil-rl evaluate` gives), prints the
tables, finds a failure case among the tests (an avoidable crash, else the worst landing), and
writes report.md, report.html, report.json and the PNG figures into --out. The case figures
compare the planners with each other and with the geometric guidance law (guidance.py) when
present. The folder is replaced only when the report is complete.

--plant 6dof flies every planner (and the guidance law) on the 6-DOF parafoil-payload plant
(docs/plant.md) instead of the 4-DOF model; report.json records `plant` (top level and per
scenario). The shield is not supported there (it predicts with the 4-DOF model): --plant 6dof
--shield is refused, and without --shield / --no-shield the shield is turned off with a warning;
--ocp flies each case's one plan open loop on the plant.

Compiled JAX programs are kept in ~/.cache/parafoil-rl/jax, so a rerun compiles less
(PARAFOIL_NO_JAX_CACHE=1 turns that off). The report states the wall time, JIT compile included.
"""

from __future__ import annotations

import argparse
import sys

from parafoil_rl.app import grammar
from parafoil_rl.evaluation.plant_rollout import PLANTS
from parafoil_rl.experiments.compile_cache import enable_compile_cache
from parafoil_rl.experiments.demo import run_demo
from parafoil_rl.experiments.paper_cases import DRAWN_CASES


def configure_cli(p) -> None:
    p.add_argument("--out", default="parafoil-report", help="report folder (default ./parafoil-report)")
    p.add_argument("--tests", type=int, default=1000, help="random tests per scenario and planner (default 1000)")
    grammar.add_seed(p, "the random tests")
    p.add_argument(
        "--zoo",
        metavar="DIR",
        help="use the planners in DIR/NAME/policy.{npz,json} instead of the shipped ones (names like itd3-env1)",
    )
    grammar.deprecated(p, "--planners", "--zoo", dest="zoo", metavar="DIR")
    p.add_argument(
        "--scenario",
        nargs="+",
        metavar="NAME_OR_PATH",
        help="these scenarios: names or TOML files (default: env1 and env2). On a scenario the paper gives no "
        f"case starts for, {DRAWN_CASES} drawn starts are the cases, and the generalist flies where no specialist "
        "was trained",
    )
    p.add_argument("--ocp", action="store_true", help="also plan each case start with the OCP (slower)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--disturbance",
        metavar="NAME_OR_PATH",
        help="fly every planner under wind and vehicle errors it does not know: calm, moderate, strong or a TOML "
        "file (docs/robustness.md); the draws come from --seed, the shield plans on the estimate, and the robust planners "
        "(itd3-robust-SC) fly too (default: none)",
    )
    p.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="fly every planner through the safety shield (default: on; --no-shield: the planners alone); "
        "with --plant 6dof refused, and off by default with a warning (it predicts with the 4-DOF model)",
    )
    p.add_argument(
        "--plant",
        choices=PLANTS,
        default="4dof",
        help="the model flown: 4dof, the kinematic model the planners train on (default), or 6dof, the 6-DOF "
        "parafoil-payload plant (docs/plant.md; no shield)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes that fly the scenarios side by side (default: one per scenario, up to the cores; 1: one process)",
    )


def run_cli(args) -> int:
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    cache = enable_compile_cache()
    cmd = "parafoil-rl " + " ".join(sys.argv[1:]) if sys.argv and "demo" in sys.argv else "parafoil-rl demo"
    run_demo(
        args.out,
        args.tests,
        args.seed,
        args.zoo,
        args.scenario,
        args.ocp,
        args.quiet,
        cmd,
        cache,
        args.shield,
        args.disturbance,
        args.workers,
        args.plant,
    )
    return 0
