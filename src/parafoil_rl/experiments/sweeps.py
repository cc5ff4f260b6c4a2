"""Seed sweeps: several training runs, one process each, on a local pool or as Ray tasks.

`train --seeds` and `reproduce` run their seeds through `run_jobs`, with XLA pinned to one
thread per process; each job trains (or resumes) one run folder and appends its output to
RUN_DIR/train.log.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

from parafoil_rl.experiments.processes import children_die_with_me, start_child
from parafoil_rl.learn import agents
from parafoil_rl.learn.settings import TrainRequest
from parafoil_rl.learn.training_run import RunOptions, has_checkpoint
from parafoil_rl.sim.scenario import Scenario

ONE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false"  # XLA CPU: run each op on one thread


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
    eval_every: int | None = None,
    flags: tuple[str, ...] = (),
) -> Job:
    """The job that trains one seed, or goes on with the run `run_dir` holds: from its checkpoint,
    or, when it was stopped before its first one, again from its stored settings (`--resume`).
    `eval_every` (None: train's default) sets the episodes between its evaluations (0: none);
    `flags` are more `train` flags of a new run (`disturbance_flags`)."""
    base = [
        sys.executable,
        "-m",
        "parafoil_rl.app.cli",
        "train",
        "--quiet",
        "--checkpoint-every",
        str(checkpoint_every),
        *(["--eval-every", str(eval_every)] if eval_every is not None else []),
    ]
    if has_checkpoint(run_dir) or (run_dir / "config.json").is_file():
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
    return Job(str(run_dir), cmd + list(flags), run_dir, episodes)


def disturbance_flags(request: TrainRequest) -> tuple[str, ...]:
    """`--disturbance` and `--disturbance-levels` of `request`, for each seed's own `train`."""
    flags: list[str] = []
    if request.disturbance is not None:
        flags += ["--disturbance", request.disturbance]
    if request.disturbance_levels is not None:
        flags += ["--disturbance-levels", *(repr(float(v)) for v in request.disturbance_levels)]
    return tuple(flags)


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
    board = _JobBoard(jobs, progress, desc)
    if ray_address is None:
        _run_local(jobs, workers, board)
    else:
        _run_on_ray(jobs, ray_address, board)
    board.close()
    return board.failed


class _JobBoard:
    """The progress bar over the jobs' logged episodes, and the jobs that failed."""

    def __init__(self, jobs: list[Job], progress: bool, desc: str):
        from tqdm import tqdm

        self.jobs = jobs
        self.bar = tqdm(
            total=sum(j.episodes for j in jobs),
            unit="ep",
            desc=desc,
            disable=None if progress else True,
            dynamic_ncols=True,
        )
        self.failed: list[Job] = []

    def finished(self, job: Job, returncode: int) -> None:
        if returncode != 0:
            self.failed.append(job)
        status = "done" if returncode == 0 else f"FAILED (exit {returncode}, see {job.run_dir}/train.log)"
        self.bar.write(f"  {job.label}: {status}")

    def tick(self, running: int, waiting: int) -> None:
        self.bar.update(sum(_episodes_logged(j) for j in self.jobs) - self.bar.n)
        self.bar.set_postfix(running=running, left=waiting)

    def close(self) -> None:
        self.bar.update(sum(_episodes_logged(j) for j in self.jobs) - self.bar.n)
        self.bar.close()


def _episodes_logged(job: Job) -> int:
    try:
        with (job.run_dir / "episodes.csv").open() as f:
            return max(sum(1 for _ in f) - 1, 0)
    except OSError:
        return 0


def _run_local(jobs: list[Job], workers: int, board: _JobBoard) -> None:
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor
    from concurrent.futures import wait as wait_futures

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        pending = {pool.submit(run_job, job.cmd, str(job.run_dir)): job for job in jobs}
        while pending:
            ready, _ = wait_futures(list(pending), timeout=2, return_when=FIRST_COMPLETED)
            for fut in ready:
                board.finished(pending.pop(fut), fut.result())
            running = min(len(pending), workers)
            board.tick(running, len(pending) - running)


def _run_on_ray(jobs: list[Job], ray_address: str, board: _JobBoard) -> None:
    ray = import_ray()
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
                board.bar.write(f"  {job.label}: Ray task failed ({exc.__class__.__name__}: {exc})")
                rc = -1
            board.finished(job, rc)
        board.tick(len(pending), 0)  # Ray queues what its cluster cannot run yet


def import_ray():
    """The `ray` module, or a RuntimeError with the install hint."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs Ray; install the extra: pip install 'parafoil-rl[ray]'") from None
    return ray


def check_sweep(workers: int | None, seeds, ray: str | None) -> None:
    """Refuse a worker count below 1, and Ray without seeds or without Ray installed (now, with
    the install hint, rather than after the set-up)."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if ray is not None and not seeds:
        raise ValueError("--ray runs the seeds of --seeds as Ray tasks; give --seeds")
    if ray is not None:
        import_ray()


def train_seeds(
    base: agents.AgentConfig,
    scenario: Scenario,
    out: Path,
    request: TrainRequest,
    options: RunOptions,
    *,
    workers: int | None = None,
    ray: str | None = None,
) -> int:
    """`train --seeds`: one process per seed of `request.seeds` into OUT/seed_N, `workers` at a
    time (default: the cores), or as Ray tasks with `ray` (an address; "" for a local Ray).
    Returns the exit status: 1 if any seed failed (see its train.log), else 0."""
    workers = workers or os.cpu_count() or 1
    where = f"as Ray tasks ({ray or 'local Ray'})" if ray is not None else f"{workers} at a time"
    print(f"training {base.algo} on {scenario.name}, seeds {list(request.seeds)}, {where} -> {out}/seed_N")
    jobs = [
        seed_job(
            base.algo,
            scenario,
            seed,
            out / f"seed_{seed}",
            base.episodes,
            list(request.overrides),
            request.config,
            options.checkpoint_every,
            request.reward,
            flags=disturbance_flags(request),
        )
        for seed in request.seeds
    ]
    try:
        with children_die_with_me():
            failed = run_jobs(
                jobs,
                workers,
                progress=options.progress,
                desc=f"{base.algo} {scenario.name} {len(jobs)} seeds",
                ray_address=ray,
            )
    except SystemExit:  # SIGTERM or SIGINT: the children were ended; say how each seed goes on
        print(
            "\n".join(["stopped; to go on, run the same command again, or for each seed:", *next_steps(jobs)]),
            file=sys.stderr,
            flush=True,
        )
        raise
    return 1 if failed else 0


def next_steps(jobs: list[Job]) -> list[str]:
    """For each job's run folder that did not finish, the command that goes on with it with its
    own settings: `train --resume RUN` from its checkpoint, `train --restart RUN` (its stored
    config.json, from scratch) when it stopped before its first one, or the sweep again when it
    never started."""
    lines = []
    for job in jobs:
        d = job.run_dir
        if (d / "train_summary.json").is_file():
            continue
        if has_checkpoint(d):
            lines.append(f"  parafoil-rl train --resume {d}")
        elif (d / "config.json").is_file():
            lines.append(f"  parafoil-rl train --restart {d}   (stopped before its first checkpoint)")
        else:
            lines.append(f"  {d}: not started (run the same command again)")
    return lines
