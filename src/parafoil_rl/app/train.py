"""The `train` command: train one seed, several seeds in parallel processes, or resume a run.

    parafoil-rl train --algo itd3 --scenario env1 --episodes 3000 --seed 0 --out runs/itd3-env1
    parafoil-rl train --algo td3 --scenario env2 --seeds 0 1 2 3 4 --out runs/td3-env2
    parafoil-rl train --resume runs/itd3-env1

Several seeds run as one process each (`run_jobs`, also used by `reproduce`), with XLA pinned
to one thread per process: on a local pool by default, or as Ray tasks with `--ray [ADDRESS]`
(`pip install 'parafoil-rl[ray]'`).

A run folder (OUT, or OUT/seed_N with --seeds) holds:

    config.json          settings, the scenario by content, code version, fingerprint
    episodes.csv         one row per episode: return, outcome, landing error, global step,
                         gradient updates, critic/actor loss, mean Q, steps/s
    eval.csv             periodic deterministic evaluation on fixed validation starts
                         (every --eval-every episodes): LR10/20/50, crash rate, mean error
    tb/                  TensorBoard logs of the same (pip install 'parafoil-rl[tensorboard]')
    policy.npz/.json     the actor, for evaluate / plan / demo
    checkpoint/state.*   the full training state for --resume (the replay buffer up to its
                         fill level, compressed; dropped at the end unless --keep-buffer)
    train_summary.json   episodes, steps, gradient updates, wall time (written at the end)
    train.log            stdout/stderr of a --seeds or reproduce child process
    .lock                held while a process trains into the folder

A kill at any instant leaves a checkpoint that resumes bit for bit (docs/reliability.md).
`--resume RUN` takes every setting from the run; only --episodes (to extend it) may be given.
Training stops with exit 2 at the first non-finite loss, parameter or action.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any, NamedTuple

from parafoil_rl import __version__
from parafoil_rl.experiments.processes import children_die_with_me, start_child
from parafoil_rl.learn import agents
from parafoil_rl.learn.loop import CHUNK_STEPS
from parafoil_rl.learn.training_run import has_checkpoint, train
from parafoil_rl.sim.scenario import REWARD_KINDS, Scenario, load_scenario, same_scenario, scenario_from_dict

ONE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false"  # XLA CPU: run each op on one thread
SEED_MAX = 2**32 - 1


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
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint")
    p.add_argument("--checkpoint-every", type=int, default=500, help="episodes between checkpoints (default 500)")
    p.add_argument(
        "--eval-every",
        type=int,
        default=500,
        help="episodes between deterministic evaluations on fixed validation starts, logged to eval.csv "
        "and TensorBoard (default 500; 0: none)",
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
        help=f"env steps per compiled chunk; logs and checkpoints happen between chunks, results do not "
        f"depend on it (default {CHUNK_STEPS}; a resume keeps the run's)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar (it shows only on a terminal anyway)")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    import tomllib

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except (tomllib.TOMLDecodeError, RecursionError):
            parsed = value  # a bare string such as exploration=fixed
        if isinstance(parsed, float) and not math.isfinite(parsed):
            raise ValueError(f"--set {item}: the value must be finite")
        out[key.strip()] = parsed
    return out


def check_seed(seed: int, flag: str = "--seed") -> int:
    if not 0 <= seed <= SEED_MAX:
        raise ValueError(f"{flag} must lie in 0..{SEED_MAX}, got {seed}")
    return seed


def run_cli(args) -> int:
    if args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    if not 1 <= args.chunk_steps <= 1_000_000:
        raise ValueError(f"--chunk-steps must lie in 1..1000000, got {args.chunk_steps}")
    if args.eval_every < 0:
        raise ValueError(f"--eval-every must be >= 0, got {args.eval_every}")
    if args.eval_tests < 1:
        raise ValueError(f"--eval-tests must be >= 1, got {args.eval_tests}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.ray is not None and not args.seeds:
        raise ValueError("--ray runs the seeds of --seeds as Ray tasks; give --seeds")
    if args.ray is not None:
        _ray()  # fail now, with the install hint, rather than after the set-up
    if args.episodes is not None and args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed is not None:
        check_seed(args.seed)
    for s in args.seeds or []:
        check_seed(s, "--seeds")
    command = "parafoil-rl train " + " ".join(sys.argv[2:]) if len(sys.argv) > 1 else ""
    options = dict(
        checkpoint_every=args.checkpoint_every,
        progress=not args.no_progress,
        command=command,
        keep_buffer=args.keep_buffer,
        eval_every=args.eval_every,
        eval_tests=args.eval_tests,
        chunk_steps=args.chunk_steps,
    )
    if args.resume:
        config, scenario, saved_chunk = resume_settings(args)
        if args.chunk_steps == CHUNK_STEPS:  # not given: the run's own
            options["chunk_steps"] = saved_chunk or CHUNK_STEPS
        summary = train(config, scenario, Path(args.resume), resume=True, **options)
        print(json.dumps(summary))
        return _report_updates(summary)

    overrides = parse_overrides(args.overrides)
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    if args.disturbance is not None:
        overrides["disturbance"] = args.disturbance
    if args.disturbance_levels is not None:
        overrides["disturbance_level_min"], overrides["disturbance_level_max"] = args.disturbance_levels
    scenario = with_reward_kind(load_scenario(args.scenario or "env1"), args.reward)
    algo = args.algo or "itd3"
    base = agents.load_config(algo, overrides, path=args.config)
    if args.config is None and base.algo != algo:
        raise ValueError(f"--algo {algo} conflicts with --set algo={base.algo}")
    if args.seeds and args.seed is not None:
        raise ValueError("give --seed or --seeds, not both")

    if args.seeds:
        out = Path(args.out or f"runs/{base.algo}-{scenario.name}")
        return train_seeds(args, base, scenario, out)
    config = agents.config_from_dict({**base.to_dict(), "seed": args.seed or 0})
    out = Path(args.out or f"runs/{config.algo}-{scenario.name}-seed{config.seed}")
    summary = train(config, scenario, out, **options)
    print(
        f"trained {config.algo} on {scenario.name}, seed {config.seed}: {summary['episodes']} episodes, "
        f"{summary['steps']} steps, {summary['gradient_updates']} gradient updates in {summary['wall_s']:.0f} s "
        f"({summary['steps_per_s']:,.0f} steps/s) -> {out}"
    )
    return _report_updates(summary)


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


def resume_settings(args) -> tuple[agents.AgentConfig, Scenario, int | None]:
    """The config and scenario of the run in `args.resume`, with --episodes applied; refuses
    flags that would change the run (they are not silently ignored)."""
    run_dir = Path(args.resume)
    cfg_file = run_dir / "config.json"
    if not cfg_file.is_file():
        raise ValueError(f"--resume {run_dir}: no config.json there (is it a run folder?)")
    try:
        saved = json.loads(cfg_file.read_text(encoding="utf-8"))
        config = agents.config_from_dict(saved["config"], str(cfg_file))
        stored = saved["scenario"]
        if not isinstance(stored, dict):
            raise TypeError("'scenario' is not a table")
        source, name = stored.get("source", ""), stored["name"]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"--resume {run_dir}: {cfg_file} is not a run config ({exc})") from None
    if "area" in stored:  # the run keeps its scenario by content: resume works from any directory
        scenario = scenario_from_dict(stored, f"{cfg_file}:scenario")
        if source and Path(source).is_file():
            try:
                on_disk = load_scenario(source)
            except ValueError:
                on_disk = None
            if on_disk is None or not same_scenario(on_disk, scenario, with_reward=True):
                warnings.warn(
                    f"scenario file {source} changed since the run started; resuming with the run's own copy",
                    stacklevel=2,
                )
    else:  # a run folder from before scenarios were stored by content
        scenario = load_scenario(source) if Path(source).is_file() else load_scenario(name)
        scenario = with_reward_kind(scenario, stored.get("reward", {}).get("kind", "paper"))
    conflicts = []
    if args.algo is not None and args.algo != config.algo:
        conflicts.append(f"--algo {args.algo} (the run is {config.algo})")
    if args.seed is not None and args.seed != config.seed:
        conflicts.append(f"--seed {args.seed} (the run's is {config.seed})")
    for flag, value in (("--seeds", args.seeds), ("--config", args.config), ("--out", args.out)):
        if value:
            conflicts.append(flag)
    if args.overrides:
        conflicts.append("--set " + " ".join(args.overrides))
    if args.reward is not None and args.reward != scenario.reward.kind:
        conflicts.append(f"--reward {args.reward} (the run's is {scenario.reward.kind})")
    if args.scenario is not None:
        try:
            wanted = load_scenario(args.scenario)
        except ValueError:
            wanted = None
        if wanted is None or not same_scenario(wanted, scenario):
            conflicts.append(f"--scenario {args.scenario} (the run's is its own copy of '{scenario.name}')")
    if conflicts:
        raise ValueError(
            f"--resume {run_dir} continues the run with its own settings; refusing {', '.join(conflicts)} "
            "(only --episodes N, to extend it, may be given)"
        )
    fp = saved.get("fingerprint") or {}
    for key, now in (("package_version", __version__),):
        if fp.get(key) and fp[key] != now:
            warnings.warn(
                f"{run_dir} was started with parafoil-rl {fp[key]}, this is {now}: the resumed run may not match "
                "an unbroken one bit for bit",
                stacklevel=2,
            )
    if args.episodes is not None:
        config = agents.config_from_dict({**config.to_dict(), "episodes": args.episodes}, str(cfg_file))
    chunk = saved.get("chunk_steps")
    return config, scenario, chunk if isinstance(chunk, int) and 1 <= chunk <= 1_000_000 else None


def with_reward_kind(scenario: Scenario, kind: str | None) -> Scenario:
    """`scenario` with its [reward] kind set to `kind` (None: unchanged), and the kind's default
    `wind_aware` (True for precision, False for paper)."""
    if kind is None or kind == scenario.reward.kind:
        return scenario
    table = {k: v for k, v in dataclasses.asdict(scenario.reward).items() if k != "wind_aware"}
    return scenario.replace(reward={**table, "kind": kind})


class Job(NamedTuple):
    """One training process: a label for the progress line, its command, its run folder."""

    label: str
    cmd: list[str]
    run_dir: Path
    episodes: int


def seed_job(
    algo: str,
    scenario: Scenario,
    seed: int,
    run_dir: Path,
    episodes: int,
    overrides: list[str],
    config: str | None = None,
    checkpoint_every: int = 500,
    reward: str | None = None,
) -> Job:
    """The job that trains (or, if `run_dir` holds a checkpoint, resumes) one seed."""
    base = [
        sys.executable,
        "-m",
        "parafoil_rl.app.cli",
        "train",
        "--no-progress",
        "--checkpoint-every",
        str(checkpoint_every),
    ]
    if has_checkpoint(run_dir):
        return Job(f"{run_dir} (resume)", base + ["--resume", str(run_dir)], run_dir, episodes)
    cmd = base + [
        "--algo",
        algo,
        "--scenario",
        scenario.source if Path(scenario.source).is_file() else scenario.name,
        "--seed",
        str(seed),
        "--out",
        str(run_dir),
        "--episodes",
        str(episodes),
    ]
    if config:
        cmd += ["--config", config]
    if reward:
        cmd += ["--reward", reward]
    for item in overrides:
        cmd += ["--set", item]
    return Job(str(run_dir), cmd, run_dir, episodes)


def run_job(cmd: list[str], run_dir: str, xla_flags: str = ONE_THREAD_XLA_FLAGS) -> int:
    """Run one training process to the end and return its exit status: the one task function that
    both the local pool and Ray run. Its output is appended to RUN_DIR/train.log. `cmd[0]` (the
    interpreter) is replaced by this machine's, so the same job runs on any Ray worker that has
    parafoil-rl installed; RUN_DIR must be on storage that the worker and the driver share."""
    run_dir_path = Path(run_dir)
    run_dir_path.mkdir(parents=True, exist_ok=True)
    child_env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + xla_flags).strip())
    with open(run_dir_path / "train.log", "a") as log:
        # its own process group, so that children_die_with_me() can end it and what it started
        return start_child([sys.executable, *cmd[1:]], stdout=log, stderr=subprocess.STDOUT, env=child_env).wait()


def run_jobs(
    jobs: list[Job], workers: int, progress: bool = True, desc: str = "training", ray_address: str | None = None
) -> list[Job]:
    """Run training processes, each with XLA pinned to one thread, with one progress bar over
    all their episodes. Returns the jobs that failed (see their train.log).

    Locally (`ray_address` None, the default) `workers` run at a time, from a
    `concurrent.futures` thread pool that waits on the processes. With `ray_address` each job
    is a Ray task (one CPU each; Ray decides how many run at once, `workers` is not used):
    "" starts or joins a local Ray instance (or the cluster in RAY_ADDRESS), anything else is
    passed to `ray.init(address=...)` (e.g. "auto" or "ray://head:10001"). Either way the
    run folders, logs and resumability are the same."""
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor
    from concurrent.futures import wait as wait_futures

    from tqdm import tqdm

    bar = tqdm(
        total=sum(j.episodes for j in jobs),
        unit="ep",
        desc=desc,
        disable=None if progress else True,
        dynamic_ncols=True,
    )
    failed: list[Job] = []

    def episodes_logged(job: Job) -> int:
        try:
            with (job.run_dir / "episodes.csv").open() as f:
                return max(sum(1 for _ in f) - 1, 0)
        except OSError:
            return 0

    def finished(job: Job, returncode: int) -> None:
        if returncode != 0:
            failed.append(job)
        status = "done" if returncode == 0 else f"FAILED (exit {returncode}, see {job.run_dir}/train.log)"
        bar.write(f"  {job.label}: {status}")

    def tick(running: int, waiting: int) -> None:
        bar.update(sum(episodes_logged(j) for j in jobs) - bar.n)
        bar.set_postfix(running=running, left=waiting)

    if ray_address is None:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            pending = {pool.submit(run_job, job.cmd, str(job.run_dir)): job for job in jobs}
            while pending:
                ready, _ = wait_futures(list(pending), timeout=2, return_when=FIRST_COMPLETED)
                for fut in ready:
                    finished(pending.pop(fut), fut.result())
                running = min(len(pending), workers)
                tick(running, len(pending) - running)
    else:
        ray = _ray()
        if not ray.is_initialized():
            ray.init(address=ray_address or None, log_to_driver=False)
        task = ray.remote(num_cpus=1)(run_job)
        pending = {task.remote(job.cmd, str(job.run_dir)): job for job in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=2)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    rc = int(ray.get(ref))
                except Exception as exc:  # a lost worker or node: the run stays resumable
                    bar.write(f"  {job.label}: Ray task failed ({exc.__class__.__name__}: {exc})")
                    rc = -1
                finished(job, rc)
            tick(len(pending), 0)  # Ray queues what its cluster cannot run yet
    bar.update(sum(episodes_logged(j) for j in jobs) - bar.n)
    bar.close()
    return failed


def _ray():
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs Ray; install the extra: pip install 'parafoil-rl[ray]'") from None
    return ray


def train_seeds(args, base: agents.AgentConfig, scenario: Scenario, out: Path) -> int:
    """`train --seeds`: one process per seed, `--workers` at a time (default: the cores)."""
    workers = args.workers or os.cpu_count() or 1
    where = f"as Ray tasks ({args.ray or 'local Ray'})" if args.ray is not None else f"{workers} at a time"
    print(f"training {base.algo} on {scenario.name}, seeds {list(args.seeds)}, {where} -> {out}/seed_N")
    jobs = [
        seed_job(
            base.algo,
            scenario,
            seed,
            out / f"seed_{seed}",
            base.episodes,
            args.overrides,
            args.config,
            args.checkpoint_every,
            args.reward,
        )
        for seed in args.seeds
    ]
    with children_die_with_me():
        failed = run_jobs(
            jobs,
            workers,
            progress=not args.no_progress,
            desc=f"{base.algo} {scenario.name} {len(jobs)} seeds",
            ray_address=args.ray,
        )
    return 1 if failed else 0
