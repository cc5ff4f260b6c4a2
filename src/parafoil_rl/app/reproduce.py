"""Regenerate the paper comparison from scratch: training, evaluation, tables and figures.

    parafoil-rl reproduce            # full: ITD3/TD3/DDPG x 5 seeds x both scenarios under our recipe
                                     # and under the paper's, the ablations on env1; hours of CPU
    parafoil-rl reproduce --only itd3-env1 itd3-env2 --seeds 0 1 2   # a part of it
    parafoil-rl reproduce --quick    # the same pipeline on a small budget, minutes: checks the plumbing

Each training group runs its seeds as parallel processes (train.train_seeds). Finished seeds are
skipped and interrupted ones resumed, so the command can be rerun after a stop. Every model is
scored on the same `--tests` random starts (seed 123) WITHOUT the safety shield (the planners
alone, as the paper's tables measure; `evaluate` shields by default); the best seed of each group is picked on
a separate validation set (seed 7), never on the test starts. Outputs:

    OUT/eval/GROUP.json       per-group evaluation (per seed and aggregated, 95% CIs)
    OUT/logs/GROUP/seed_N/    episodes.csv.gz (compact_log), config.json, train_summary.json of every run
    OUT/policies/GROUP/seed_N/  every run's final policy (policy.npz + policy.json, for --model)
    OUT/results.md            Tables 3-5 and the ablation, beside the paper's numbers
    OUT/figures/*.png         Figs 8-24 (training starts, reward curves, cases, failure case)
"""

from __future__ import annotations

from parafoil_rl.app import grammar


def configure_cli(p) -> None:
    p.add_argument("--quick", action="store_true", help="small budget (60 episodes, fewer seeds, 200 tests)")
    p.add_argument("--out", default=None, help="output folder (default results/ or results-quick/)")
    p.add_argument("--runs", default=None, help="where training runs go (default runs/reproduce[-quick])")
    p.add_argument("--tests", type=int, default=None, help="test starts per model (default 1000; quick 200)")
    p.add_argument("--episodes", type=int, default=None, help="override the training budget of every group")
    p.add_argument("--workers", type=int, default=None, help="parallel training processes (default: cores)")
    p.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="only these seeds of each group (default: all)")
    from parafoil_rl.app.train import add_ray_argument

    add_ray_argument(p, "run the training runs as Ray tasks", "--runs")
    p.add_argument("--only", nargs="+", metavar="GROUP", help="only these groups (e.g. itd3-env1 td3-std0.4-env1)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override applied to every group (recorded in the results)",
    )
    p.add_argument("--skip-train", action="store_true", help="evaluate and plot existing runs only")
    grammar.add_quiet(p, "progress bar")
    p.add_argument(
        "--eval-every",
        type=int,
        default=None,
        metavar="N",
        help="episodes between deterministic evaluations of each training run, and one at its end (default: "
        "train's, 500; 0: none)",
    )
    p.add_argument("--ship", metavar="DIR", help="also copy the best seed of each group into DIR/NAME/policy.*")
    p.add_argument(
        "--ship-as",
        nargs="+",
        metavar="GROUP=NAME",
        help="with --ship: ship only these groups, each as NAME, the seed picked on the validation starts with the "
        "safety shield on (the lowest mean error within 1 point of the best LR10)",
    )


def run_cli(args) -> int:
    import sys

    from parafoil_rl.experiments.reproduce import ReproduceOptions, reproduce

    options = ReproduceOptions(
        quick=args.quick,
        out=args.out,
        runs=args.runs,
        tests=args.tests,
        episodes=args.episodes,
        workers=args.workers,
        seeds=tuple(args.seeds) if args.seeds else None,
        only=tuple(args.only) if args.only else None,
        overrides=tuple(args.overrides or ()),
        skip_train=args.skip_train,
        progress=not args.quiet,
        ship=args.ship,
        ship_as=tuple(args.ship_as or ()),
        ray=args.ray,
        eval_every=args.eval_every,
        command="parafoil-rl reproduce " + " ".join(sys.argv[2:]),
    )
    print(reproduce(options).read_text())
    return 0
