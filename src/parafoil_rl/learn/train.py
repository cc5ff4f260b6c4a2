"""Train DDPG, TD3 or improved TD3 on a scenario, in one compiled loop.

Acting (with ITD3's reward preview), the environment, the replay buffer, sampling and the
updates all run inside one jitted `lax.scan` over a chunk of steps (`make_train`). Python
only sees chunks: it logs the episodes that ended, updates the progress bar and writes
checkpoints. The full training state is one pytree, so a checkpoint of it resumes exactly.

    parafoil-rl train --algo itd3 --scenario env1 --episodes 3000 --seed 0 --out runs/itd3-env1
    parafoil-rl train --algo td3 --scenario env2 --seeds 0 1 2 3 4 --out runs/td3-env2
    parafoil-rl train --resume runs/itd3-env1
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl import __version__
from parafoil_rl.learn import agents as A
from parafoil_rl.learn import checkpoint as ckpt
from parafoil_rl.sim import env as E
from parafoil_rl.learn import networks as nets
from parafoil_rl.learn import replay as RB
from parafoil_rl.sim.scenario import Scenario, load_scenario

CHUNK_STEPS = 4096
ONE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false"  # XLA CPU: run each op on one thread
LOG_FIELDS = ("episode", "step", "return", "length", "outcome", "landing_error", "sigma_mean", "start_x",
              "start_y", "start_heading", "wall_s")


class TrainState(NamedTuple):
    learner: A.LearnerState
    buffer: RB.ReplayBuffer
    env_state: E.EnvState
    obs: jax.Array
    key: jax.Array
    steps: jax.Array  # env steps taken
    episodes: jax.Array  # episodes finished
    ep_return: jax.Array
    ep_length: jax.Array
    ep_sigma: jax.Array  # sum of sigma over the episode, for the log
    ep_start: jax.Array  # (3,) x, y, heading at the episode's start, for the log (Fig. 8)


class StepLog(NamedTuple):
    done: jax.Array
    ret: jax.Array
    length: jax.Array
    outcome: jax.Array
    landing_error: jax.Array
    sigma_mean: jax.Array
    start: jax.Array


def _start_of(env_state):
    """(x, y, heading) of a state, or zeros for an env without positions (Pendulum)."""
    if all(hasattr(env_state, k) for k in ("x", "y", "heading")):
        return jnp.stack([env_state.x, env_state.y, env_state.heading]).astype(jnp.float32)
    return jnp.zeros((3,), jnp.float32)


def make_train(config: A.AgentConfig, params, chunk_steps: int = CHUNK_STEPS, env=E):
    """Returns (init(key) -> TrainState, run_chunk(TrainState) -> (TrainState, StepLog)); both jitted.

    `env` is a functional environment module with `reset`, `step`, `preview_reward` and
    `OBS_SIZE` (the parafoil env by default; `pendulum` for the sanity benchmark). Its `done`
    is a true terminal (no bootstrap); an `info["truncated"]` flag, if present, only resets.
    """
    preview = config.exploration == "reward_preview"

    def init(key):
        k_learner, k_env, k_run = jax.random.split(key, 3)
        obs, env_state = env.reset(k_env, params)
        f0 = jnp.float32(0.0)
        return TrainState(
            learner=A.init_learner(k_learner, config, env.OBS_SIZE),
            buffer=RB.init_buffer(config.buffer_size, env.OBS_SIZE),
            env_state=env_state, obs=obs, key=k_run, steps=jnp.int32(0), episodes=jnp.int32(0),
            ep_return=f0, ep_length=jnp.int32(0), ep_sigma=f0, ep_start=_start_of(env_state),
        )

    def live_step(ts: TrainState):
        key, k_act, k_rand, k_update, k_reset = jax.random.split(ts.key, 5)
        mean_action = nets.actor(ts.learner.actor, ts.obs)
        r_predict = env.preview_reward(ts.env_state, mean_action, params) if preview else jnp.float32(0.0)
        noisy, sigma = A.explore(k_act, config, mean_action, r_predict, ts.episodes)
        warm = ts.steps < config.warmup_steps
        action = jnp.where(warm, jax.random.uniform(k_rand, minval=-1.0, maxval=1.0), noisy)

        next_obs, env_state, reward, done, info = env.step(None, ts.env_state, action, params)
        buffer = RB.add(ts.buffer, ts.obs, action, reward, done, next_obs)
        done = done | info.get("truncated", False)  # ends the episode, but was stored as non-terminal
        def learn(learner):
            def one_update(i, l):
                ks, ku = jax.random.split(jax.random.fold_in(k_update, i))
                return A.update(ku, l, RB.sample(ks, buffer, config.batch_size), config)[0]

            return jax.lax.fori_loop(0, config.updates_per_step, one_update, learner)

        learner = jax.lax.cond(warm, lambda l: l, learn, ts.learner)

        ep_return, ep_length, ep_sigma = ts.ep_return + reward, ts.ep_length + 1, ts.ep_sigma + sigma
        log = StepLog(done=done, ret=ep_return, length=ep_length,
                      outcome=info.get("outcome", jnp.int32(0)).astype(jnp.int32),
                      landing_error=info.get("landing_error", jnp.float32(jnp.nan)).astype(jnp.float32),
                      sigma_mean=ep_sigma / ep_length, start=ts.ep_start)
        reset_obs, reset_state = env.reset(k_reset, params)
        pick = lambda fresh, cur: jnp.where(done, fresh, cur)  # noqa: E731
        zero = jnp.zeros_like
        ts = TrainState(
            learner=learner, buffer=buffer,
            env_state=jax.tree_util.tree_map(pick, reset_state, env_state),
            obs=pick(reset_obs, next_obs), key=key, steps=ts.steps + 1,
            episodes=ts.episodes + done.astype(jnp.int32),
            ep_return=pick(zero(ep_return), ep_return), ep_length=pick(zero(ep_length), ep_length),
            ep_sigma=pick(zero(ep_sigma), ep_sigma),
            ep_start=pick(_start_of(reset_state), ts.ep_start),
        )
        return ts, log

    def idle_step(ts: TrainState):
        f = jnp.float32(jnp.nan)
        return ts, StepLog(done=jnp.bool_(False), ret=f, length=jnp.int32(0), outcome=jnp.int32(0),
                           landing_error=f, sigma_mean=f, start=jnp.full((3,), jnp.nan))

    def scan_body(ts, _):
        return jax.lax.cond(ts.episodes < config.episodes, live_step, idle_step, ts)

    def run_chunk(ts):
        return jax.lax.scan(scan_body, ts, None, length=chunk_steps)

    return jax.jit(init), jax.jit(run_chunk, donate_argnums=0)


# ---------------------------------------------------------------------------------------------
# The Python driver: logs, progress, checkpoints


def policy_manifest(config: A.AgentConfig, scenario: Scenario, episode: int, extra: dict | None = None) -> dict:
    return {
        "kind": "policy",
        "format": 1,
        "package_version": __version__,
        "algo": config.algo,
        "seed": config.seed,
        "episode": int(episode),
        "obs_size": E.OBS_SIZE,
        "hidden": list(config.hidden),
        "config": config.to_dict(),
        "scenario": scenario.to_dict(),
        **(extra or {}),
    }


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=Path(__file__).parent, timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def _state_template(config: A.AgentConfig, params: E.EnvParams):
    init, _ = make_train(config, params, chunk_steps=1)
    return jax.eval_shape(init, jax.random.PRNGKey(0))


def _template_arrays(template):
    return jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), template)


def load_train_state(run_dir: Path, config: A.AgentConfig, params: E.EnvParams):
    template = _template_arrays(_state_template(config, params))
    state, manifest = ckpt.load(run_dir / "checkpoint" / "state", template)
    if manifest.get("kind") != "train_state":
        raise ckpt.CheckpointError(f"{run_dir}/checkpoint/state is not a training-state checkpoint")
    return jax.tree_util.tree_map(jnp.asarray, state), manifest


def train(config: A.AgentConfig, scenario: Scenario, out_dir: str | Path, *, resume: bool = False,
          checkpoint_every: int = 500, progress: bool = True, command: str = "",
          chunk_steps: int = CHUNK_STEPS) -> dict[str, Any]:
    """Train one seed; writes logs, checkpoints and the final policy into `out_dir`. Returns a summary."""
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = E.make_params(scenario)
    init, run_chunk = make_train(config, params, chunk_steps)

    if resume:
        state, manifest = load_train_state(out, config, params)
        wall_offset = float(manifest.get("wall_s", 0.0))
    else:
        state, wall_offset = init(jax.random.PRNGKey(config.seed)), 0.0
        (out / "config.json").write_text(json.dumps({
            "config": config.to_dict(), "scenario": scenario.to_dict(), "package_version": __version__,
            "commit": git_commit(), "command": command, "chunk_steps": chunk_steps,
        }, indent=2))
    episodes_done = int(state.episodes)

    csv_path = out / "episodes.csv"
    if resume and csv_path.exists():  # drop rows logged after the checkpoint we resume from
        rows = list(csv.DictReader(csv_path.open()))
        rows = [r for r in rows if int(r["episode"]) <= episodes_done]
        with csv_path.open("w", newline="") as f:
            w = csv.DictWriter(f, LOG_FIELDS)
            w.writeheader()
            w.writerows(rows)
    new_csv = not resume or not csv_path.exists()  # a fresh run never appends to an old log
    csv_file = csv_path.open("w" if new_csv else "a", newline="")
    writer = csv.DictWriter(csv_file, LOG_FIELDS)
    if new_csv:
        writer.writeheader()
    try:
        from tensorboardX import SummaryWriter

        tb = SummaryWriter(str(out / "tb"), purge_step=episodes_done + 1 if resume else None)
    except ImportError:  # pragma: no cover - tensorboardX is a core dependency
        tb = None

    recent: list[tuple[float, int, float]] = []  # (return, outcome, landing error) of the last 100
    bar = tqdm(total=config.episodes, initial=episodes_done, disable=not progress, unit="ep",
               desc=f"{config.algo} {scenario.name} seed {config.seed}", dynamic_ncols=True)
    t0 = time.perf_counter()
    steps_before = int(state.steps)
    next_ckpt = (episodes_done // checkpoint_every + 1) * checkpoint_every
    try:
        while episodes_done < config.episodes:
            state, log = run_chunk(state)
            log = jax.tree_util.tree_map(np.asarray, log)
            wall = wall_offset + time.perf_counter() - t0
            step0 = int(state.steps) - int(np.sum(~np.isnan(log.ret)))
            for i in np.flatnonzero(log.done):
                episodes_done += 1
                row = {
                    "episode": episodes_done, "step": step0 + i + 1, "return": float(log.ret[i]),
                    "length": int(log.length[i]), "outcome": E.OUTCOMES[int(log.outcome[i])],
                    "landing_error": float(log.landing_error[i]), "sigma_mean": float(log.sigma_mean[i]),
                    "start_x": float(log.start[i, 0]), "start_y": float(log.start[i, 1]),
                    "start_heading": float(log.start[i, 2]),
                    "wall_s": round(wall, 2),
                }
                writer.writerow(row)
                if tb is not None:
                    tb.add_scalar("episode/return", row["return"], episodes_done)
                    tb.add_scalar("episode/crashed", float(row["outcome"] != "landed"), episodes_done)
                    tb.add_scalar("episode/outcome_code", int(log.outcome[i]), episodes_done)  # env.OUTCOMES
                    tb.add_scalar("episode/sigma_mean", row["sigma_mean"], episodes_done)
                    if row["outcome"] == "landed":
                        tb.add_scalar("episode/landing_error", row["landing_error"], episodes_done)
                recent = (recent + [(row["return"], int(log.outcome[i]), row["landing_error"])])[-100:]
            bar.update(episodes_done - bar.n)
            if recent:
                errs = [e for _, o, e in recent if o == E.LANDED]
                sps = (int(state.steps) - steps_before) / max(time.perf_counter() - t0, 1e-9)
                bar.set_postfix(ret=f"{np.mean([r for r, _, _ in recent]):.1f}",
                                err=f"{np.mean(errs):.1f}m" if errs else "-",
                                crash=f"{np.mean([o != E.LANDED for _, o, _ in recent]):.0%}",
                                sps=f"{sps:,.0f}")
            csv_file.flush()
            if episodes_done >= next_ckpt or episodes_done >= config.episodes:
                save_checkpoints(out, state, config, scenario, episodes_done, wall)
                next_ckpt = (episodes_done // checkpoint_every + 1) * checkpoint_every
    finally:
        bar.close()
        csv_file.close()
        if tb is not None:
            tb.close()
    elapsed = time.perf_counter() - t0
    summary = {"episodes": episodes_done, "steps": int(state.steps), "wall_s": wall_offset + elapsed,
               "steps_per_s": (int(state.steps) - steps_before) / max(elapsed, 1e-9)}
    (out / "train_summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def save_checkpoints(out: Path, state: TrainState, config, scenario, episode: int, wall: float) -> None:
    """Full training state (for --resume) and the actor alone (for evaluate / plan)."""
    manifest = policy_manifest(config, scenario, episode, {"commit": git_commit()})
    ckpt.save(out / "checkpoint" / "state", state, dict(manifest, kind="train_state", wall_s=wall,
                                                         steps=int(state.steps)))
    ckpt.save(out / "policy", state.learner.actor, manifest)


# ---------------------------------------------------------------------------------------------
# CLI


def configure_cli(p) -> None:
    p.add_argument("--algo", choices=A.ALGOS, default="itd3", help="learner configuration (default itd3)")
    p.add_argument("--scenario", default="env1", help="scenario name (env1, env2) or TOML path (default env1)")
    p.add_argument("--episodes", type=int, help="training episodes (default: the config's, 3000 = paper)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument("--seeds", type=int, nargs="+", help="train several seeds, in parallel processes; "
                   "each goes to OUT/seed_N")
    p.add_argument("--workers", type=int, default=None, help="parallel processes for --seeds (default: cores)")
    p.add_argument("--config", help="a training config TOML to start from instead of configs/ALGO.toml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set noise_final_scale=0.05 --set hidden=[128,128] "
                        "(repeatable; values are TOML)")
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
    command = "parafoil-rl train " + " ".join(sys.argv[2:]) if len(sys.argv) > 1 else ""
    if args.resume:
        run_dir = Path(args.resume)
        cfg_file = run_dir / "config.json"
        if not cfg_file.is_file():
            raise ValueError(f"--resume {run_dir}: no config.json there (is it a run folder?)")
        try:
            saved = json.loads(cfg_file.read_text())
            config = A.config_from_dict(saved["config"], str(cfg_file))
            source, name = saved["scenario"]["source"], saved["scenario"]["name"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"--resume {run_dir}: {cfg_file} is not a run config ({exc!r})") from None
        scenario = load_scenario(source) if Path(source).is_file() else load_scenario(name)
        summary = train(config, scenario, run_dir, resume=True, checkpoint_every=args.checkpoint_every,
                        progress=not args.no_progress, command=command)
        print(json.dumps(summary))
        return 0

    overrides = parse_overrides(args.overrides)
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    scenario = load_scenario(args.scenario)
    base = A.load_config(args.algo, overrides, path=args.config)
    if args.config is None and base.algo != args.algo:
        raise ValueError(f"--algo {args.algo} conflicts with --set algo={base.algo}")

    if args.seeds:
        out = Path(args.out or f"runs/{base.algo}-{scenario.name}")
        return train_seeds(args, base, scenario, out)
    config = A.config_from_dict({**base.to_dict(), "seed": args.seed})
    out = Path(args.out or f"runs/{config.algo}-{scenario.name}-seed{config.seed}")
    if (out / "checkpoint" / "state.json").exists():
        raise ValueError(f"{out} already holds a run; use --resume {out} or another --out")
    summary = train(config, scenario, out, checkpoint_every=args.checkpoint_every,
                    progress=not args.no_progress, command=command)
    print(f"trained {config.algo} on {scenario.name}, seed {config.seed}: {summary['episodes']} episodes, "
          f"{summary['steps']} steps in {summary['wall_s']:.0f} s ({summary['steps_per_s']:,.0f} steps/s) -> {out}")
    return 0


class Job(NamedTuple):
    """One training process: a label for the progress line, its command, its run folder."""

    label: str
    cmd: list[str]
    run_dir: Path
    episodes: int


def seed_job(algo: str, scenario: Scenario, seed: int, run_dir: Path, episodes: int, overrides: list[str],
             config: str | None = None, checkpoint_every: int = 500) -> Job:
    """The job that trains (or, if `run_dir` holds a checkpoint, resumes) one seed."""
    base = [sys.executable, "-m", "parafoil_rl.app.cli", "train", "--no-progress",
            "--checkpoint-every", str(checkpoint_every)]
    if (run_dir / "checkpoint" / "state.json").exists():
        return Job(f"{run_dir} (resume)", base + ["--resume", str(run_dir)], run_dir, episodes)
    cmd = base + ["--algo", algo, "--scenario", scenario.source if Path(scenario.source).is_file() else scenario.name,
                  "--seed", str(seed), "--out", str(run_dir), "--episodes", str(episodes)]
    if config:
        cmd += ["--config", config]
    for item in overrides:
        cmd += ["--set", item]
    return Job(str(run_dir), cmd, run_dir, episodes)


def run_jobs(jobs: list[Job], workers: int, progress: bool = True, desc: str = "training") -> list[Job]:
    """Run training processes `workers` at a time, each with XLA pinned to one thread, with one
    progress bar over all their episodes. Returns the jobs that failed (see their train.log)."""
    from tqdm import tqdm

    pending, running, failed = list(jobs), {}, []
    child_env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + ONE_THREAD_XLA_FLAGS).strip())
    bar = tqdm(total=sum(j.episodes for j in jobs), unit="ep", desc=desc, disable=not progress, dynamic_ncols=True)

    def episodes_logged(job: Job) -> int:
        try:
            with (job.run_dir / "episodes.csv").open() as f:
                return max(sum(1 for _ in f) - 1, 0)
        except OSError:
            return 0

    while pending or running:
        while pending and len(running) < workers:
            job = pending.pop(0)
            job.run_dir.mkdir(parents=True, exist_ok=True)
            log = open(job.run_dir / "train.log", "a")
            running[id(job)] = (job, subprocess.Popen(job.cmd, stdout=log, stderr=subprocess.STDOUT, env=child_env))
        time.sleep(2)
        for key, (job, proc) in list(running.items()):
            if proc.poll() is not None:
                del running[key]
                if proc.returncode != 0:
                    failed.append(job)
                bar.write(f"  {job.label}: " + ("done" if proc.returncode == 0 else
                                                 f"FAILED (exit {proc.returncode}, see {job.run_dir}/train.log)"))
        bar.update(sum(episodes_logged(j) for j in jobs) - bar.n)
        bar.set_postfix(running=len(running), left=len(pending))
    bar.close()
    return failed


def train_seeds(args, base: A.AgentConfig, scenario: Scenario, out: Path) -> int:
    """`train --seeds`: one process per seed, `--workers` at a time (default: the cores)."""
    workers = args.workers or os.cpu_count() or 1
    print(f"training {base.algo} on {scenario.name}, seeds {list(args.seeds)}, {workers} at a time -> {out}/seed_N")
    jobs = [seed_job(base.algo, scenario, seed, out / f"seed_{seed}", base.episodes, args.overrides, args.config,
                     args.checkpoint_every) for seed in args.seeds]
    failed = run_jobs(jobs, workers, progress=not args.no_progress,
                      desc=f"{base.algo} {scenario.name} {len(jobs)} seeds")
    return 1 if failed else 0
