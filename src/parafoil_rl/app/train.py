"""The `train` command: train one seed, several seeds in parallel processes, or resume a run.

    parafoil-rl train --algo itd3 --scenario env1 --episodes 3000 --seed 0 --out runs/itd3-env1
    parafoil-rl train --algo td3 --scenario env2 --seeds 0 1 2 3 4 --out runs/td3-env2
    parafoil-rl train --resume runs/itd3-env1
    parafoil-rl train --restart runs/td3-env2/seed_1

Several seeds run as one process each (`run_jobs`, also used by `reproduce`), with XLA pinned
to one thread per process: on a local pool by default, or as Ray tasks with `--ray [ADDRESS]`
(`pip install 'parafoil-rl[ray]'`).

A run folder (OUT, or OUT/seed_N with --seeds) holds:

    config.json          settings, the scenario by content, code version, fingerprint
    episodes.csv         one row per episode: return, outcome, landing error, global step,
                         gradient updates, critic/actor loss, mean Q, wall time at its end
                         (interpolated within its chunk), its chunk's steps/s
    eval.csv             deterministic evaluation on fixed validation starts every
                         --eval-every episodes and at the last one: LR10/20/50, crash rate,
                         mean error
    tb/                  TensorBoard logs of the same, against the global env step
                         (pip install 'parafoil-rl[tensorboard]')
    policy.npz/.json     the actor, for evaluate / plan / demo
    checkpoint/state.*   the full training state for --resume (the replay buffer up to its
                         fill level, compressed; dropped at the end unless --keep-buffer)
    train_summary.json   episodes, steps, gradient updates, wall time (written at the end)
    train.log            stdout/stderr of a --seeds or reproduce child process
    .lock                held while a process trains into the folder

A kill at any instant leaves a checkpoint that resumes bit for bit (docs/reliability.md).
`--resume RUN` takes every setting from the run; only --episodes (to extend it) may be given.
A run stopped before its first checkpoint has nothing to resume: `--resume RUN` (or
`--restart RUN`) starts it again from scratch with the settings stored in RUN/config.json.
Training stops with exit 2 at the first non-finite loss, parameter or action.
"""

from __future__ import annotations

import json
import sys

from parafoil_rl.app import grammar
from parafoil_rl.experiments import sweeps
from parafoil_rl.learn import agents, settings
from parafoil_rl.learn.loop import CHUNK_STEPS
from parafoil_rl.learn.training_run import RunOptions, train
from parafoil_rl.sim.scenario import REWARD_KINDS


def add_ray_argument(p, what: str, folders: str) -> None:
    """The --ray [ADDRESS] option of `train` and `reproduce` (one definition, one help text)."""
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help=f"{what}; without ADDRESS on a local Ray instance (or RAY_ADDRESS), else on the cluster at ADDRESS "
        f"(e.g. auto, ray://head:10001). {folders} must be on storage shared with the workers. Needs the ray extra",
    )


def configure_cli(p) -> None:
    p.add_argument("--algo", choices=agents.ALGOS, default=None, help="learner configuration (default itd3)")
    p.add_argument("--scenario", default=None, help="scenario name (env1, env2) or TOML path (default env1)")
    p.add_argument(
        "--reward",
        choices=REWARD_KINDS,
        help="reward to train on: precision (ours) or paper (eq. 21's tiers); default: the scenario's "
        "[reward] kind, which is precision unless the file says otherwise",
    )
    p.add_argument(
        "--episodes", type=int, help="training episodes (default: the config's); with --resume, extends the run to N"
    )
    p.add_argument(
        "--disturbance",
        metavar="NAME_OR_PATH",
        help="train under a disturbance (calm, moderate, strong or a TOML file; docs/robustness.md): every "
        "training flight draws its own unknown wind and vehicle error (sets the config's disturbance)",
    )
    p.add_argument(
        "--disturbance-levels",
        nargs=2,
        type=float,
        metavar=("LOW", "HIGH"),
        help="domain randomization: scale each flight's disturbance by a level drawn in [LOW, HIGH] "
        "(e.g. 0 2: calm to twice the file; default 1 1)",
    )
    p.add_argument("--seed", type=int, default=None, help="training seed, 0..2^32-1 (default 0)")
    p.add_argument(
        "--seeds", type=int, nargs="+", help="train several seeds, in parallel processes; each goes to OUT/seed_N"
    )
    p.add_argument("--workers", type=int, default=None, help="parallel processes for --seeds (default: cores)")
    add_ray_argument(p, "with --seeds: run each seed as a Ray task", "Run folders")
    p.add_argument("--config", help="a training config TOML to start from instead of configs/ALGO.toml")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set noise_final_scale=0.05 --set hidden=[128,128] "
        "(repeatable; values are TOML)",
    )
    p.add_argument("--out", help="run folder (default runs/ALGO-SCENARIO-seedN)")
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its last checkpoint (one stopped before its first checkpoint "
        "starts again from its stored settings)",
    )
    p.add_argument(
        "--restart",
        metavar="RUN_DIR",
        help="start the run in RUN_DIR again from scratch with the settings stored in its config.json "
        "(for a run stopped before its first checkpoint; one with a checkpoint is resumed with --resume)",
    )
    _add_run_arguments(p)


def _add_run_arguments(p) -> None:
    """The options of how a run is driven (`learn.training_run.RunOptions`)."""
    p.add_argument("--checkpoint-every", type=int, default=500, help="episodes between checkpoints (default 500)")
    p.add_argument(
        "--eval-every",
        type=int,
        default=500,
        help="episodes between deterministic evaluations on fixed validation starts, logged to eval.csv "
        "and TensorBoard; the run's last episode is always evaluated too (default 500; 0: none)",
    )
    p.add_argument("--eval-tests", type=int, default=100, help="validation starts per evaluation (default 100)")
    p.add_argument(
        "--keep-buffer",
        action="store_true",
        help="keep the replay buffer in the final checkpoint (larger folder; lets --resume --episodes extend the run)",
    )
    p.add_argument(
        "--chunk-steps",
        type=int,
        default=CHUNK_STEPS,
        help=f"env steps per compiled chunk; the progress bar, logs, evaluations and checkpoints happen "
        f"between chunks (a compiled chunk reports nothing until it returns), results do not depend on it "
        f"(default {CHUNK_STEPS}; a run shorter than 16 chunks runs in smaller ones; a resume keeps the run's)",
    )
    grammar.add_quiet(p, "progress bar")


def run_cli(args) -> int:
    request, options = _request(args), _options(args)
    settings.check_run_options(options)
    sweeps.check_sweep(args.workers, request.seeds, args.ray)
    settings.check_request(request)
    if request.resume or request.restart:
        config, scenario, run, run_options = settings.continued_run(request, options)
        summary = train(config, scenario, run, options=run_options)
        print(json.dumps(summary))
        return _report_updates(summary)
    base, scenario = settings.new_run_settings(request)
    if request.seeds:
        out = settings.run_dir(request, base, scenario)
        return sweeps.train_seeds(base, scenario, out, request, options, workers=args.workers, ray=args.ray)
    config = settings.seed_config(base, request.seed)
    out = settings.run_dir(request, config, scenario)
    summary = train(config, scenario, out, options=options)
    print(
        f"trained {config.algo} on {scenario.name}, seed {config.seed}: {summary['episodes']} episodes, "
        f"{summary['steps']} steps, {summary['gradient_updates']} gradient updates in {summary['wall_s']:.0f} s "
        f"({summary['steps_per_s']:,.0f} steps/s) -> {out}"
    )
    return _report_updates(summary)


def _request(args) -> settings.TrainRequest:
    return settings.TrainRequest(
        algo=args.algo,
        scenario=args.scenario,
        reward=args.reward,
        episodes=args.episodes,
        disturbance=args.disturbance,
        disturbance_levels=None if args.disturbance_levels is None else tuple(args.disturbance_levels),
        seed=args.seed,
        seeds=tuple(args.seeds or ()),
        config=args.config,
        overrides=tuple(args.overrides),
        out=args.out,
        resume=args.resume,
        restart=args.restart,
    )


def _options(args) -> RunOptions:
    return RunOptions(
        checkpoint_every=args.checkpoint_every,
        progress=not args.quiet,
        command="parafoil-rl train " + " ".join(sys.argv[2:]) if len(sys.argv) > 1 else "",
        chunk_steps=args.chunk_steps,
        keep_buffer=args.keep_buffer,
        eval_every=args.eval_every,
        eval_tests=args.eval_tests,
    )


def _report_updates(summary: dict) -> int:
    """A run that took no gradient step saved its random initialisation: say so, exit 1."""
    if summary["gradient_updates"] == 0:
        print(
            "parafoil-rl train: warning: no gradient update was taken (the episodes never got past the warm-up); "
            "the saved policy is the random initialisation",
            file=sys.stderr,
        )
        return 1
    return 0
