"""The `train` command: train one seed, several seeds in parallel processes, or resume a run.

    parafoil-rl train --algo itd3 --scenario env1 --episodes 3000 --seed 0 --out runs/itd3-env1
    parafoil-rl train --algo td3 --scenario env2 --seeds 0 1 2 3 4 --out runs/td3-env2
    parafoil-rl train --resume runs/itd3-env1

Several seeds run as one process each (`run_jobs`, also used by `reproduce`), with XLA pinned
to one thread per process: on a local pool by default, or as Ray tasks with `--ray [ADDRESS]`
(`pip install 'parafoil-rl[ray]'`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, NamedTuple

from parafoil_rl.learn import agents
from parafoil_rl.learn.trainer import train
from parafoil_rl.sim.scenario import REWARD_KINDS, Scenario, load_scenario

ONE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false"  # XLA CPU: run each op on one thread


def configure_cli(p) -> None:
    p.add_argument("--algo", choices=agents.ALGOS, default="itd3", help="learner configuration (default itd3)")
    p.add_argument("--scenario", default="env1", help="scenario name (env1, env2) or TOML path (default env1)")
    p.add_argument(
        "--reward",
        choices=REWARD_KINDS,
        help="reward to train on: precision (ours) or paper (eq. 21's tiers); default: the scenario's "
        "[reward] kind, which is precision unless the file says otherwise",
    )
    p.add_argument("--episodes", type=int, help="training episodes (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument(
        "--seeds", type=int, nargs="+", help="train several seeds, in parallel processes; each goes to OUT/seed_N"
    )
    p.add_argument("--workers", type=int, default=None, help="parallel processes for --seeds (default: cores)")
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="with --seeds: run each seed as a Ray task; without ADDRESS on a local Ray instance (or RAY_ADDRESS), "
        "else on the cluster at ADDRESS (e.g. auto, ray://head:10001). Run folders must be on storage shared with "
        "the workers. Needs the ray extra",
    )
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
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    import tomllib

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = value  # a bare string such as exploration=fixed
    return out


def run_cli(args) -> int:
    if args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.ray is not None and not args.seeds:
        raise ValueError("--ray runs the seeds of --seeds as Ray tasks; give --seeds")
    if args.ray is not None:
        _ray()  # fail now, with the install hint, rather than after the set-up
    command = "parafoil-rl train " + " ".join(sys.argv[2:]) if len(sys.argv) > 1 else ""
    if args.resume:
        run_dir = Path(args.resume)
        cfg_file = run_dir / "config.json"
        if not cfg_file.is_file():
            raise ValueError(f"--resume {run_dir}: no config.json there (is it a run folder?)")
        try:
            saved = json.loads(cfg_file.read_text())
            config = agents.config_from_dict(saved["config"], str(cfg_file))
            source, name = saved["scenario"]["source"], saved["scenario"]["name"]
            reward_kind = saved["scenario"].get("reward", {}).get("kind", "paper")  # runs before it existed: paper
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"--resume {run_dir}: {cfg_file} is not a run config ({exc!r})") from None
        scenario = load_scenario(source) if Path(source).is_file() else load_scenario(name)
        scenario = with_reward_kind(scenario, reward_kind)
        summary = train(
            config,
            scenario,
            run_dir,
            resume=True,
            checkpoint_every=args.checkpoint_every,
            progress=not args.no_progress,
            command=command,
        )
        print(json.dumps(summary))
        return 0

    overrides = parse_overrides(args.overrides)
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    scenario = with_reward_kind(load_scenario(args.scenario), args.reward)
    base = agents.load_config(args.algo, overrides, path=args.config)
    if args.config is None and base.algo != args.algo:
        raise ValueError(f"--algo {args.algo} conflicts with --set algo={base.algo}")

    if args.seeds:
        out = Path(args.out or f"runs/{base.algo}-{scenario.name}")
        return train_seeds(args, base, scenario, out)
    config = agents.config_from_dict({**base.to_dict(), "seed": args.seed})
    out = Path(args.out or f"runs/{config.algo}-{scenario.name}-seed{config.seed}")
    if (out / "checkpoint" / "state.json").exists():
        raise ValueError(f"{out} already holds a run; use --resume {out} or another --out")
    summary = train(
        config, scenario, out, checkpoint_every=args.checkpoint_every, progress=not args.no_progress, command=command
    )
    print(
        f"trained {config.algo} on {scenario.name}, seed {config.seed}: {summary['episodes']} episodes, "
        f"{summary['steps']} steps in {summary['wall_s']:.0f} s ({summary['steps_per_s']:,.0f} steps/s) -> {out}"
    )
    return 0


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
    if (run_dir / "checkpoint" / "state.json").exists():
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
        return subprocess.run(
            [sys.executable, *cmd[1:]], stdout=log, stderr=subprocess.STDOUT, env=child_env
        ).returncode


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

    bar = tqdm(total=sum(j.episodes for j in jobs), unit="ep", desc=desc, disable=not progress, dynamic_ncols=True)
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
    failed = run_jobs(
        jobs,
        workers,
        progress=not args.no_progress,
        desc=f"{base.algo} {scenario.name} {len(jobs)} seeds",
        ray_address=args.ray,
    )
    return 1 if failed else 0
