"""Run one training seed: the Python driver around the compiled loop (`learn/loop.py`).

It logs the episodes each chunk ended (progress bar, `episodes.csv`, TensorBoard), writes
checkpoints (`checkpoint/state` for `--resume`, `policy` for evaluate / plan), and resumes a
run from its last checkpoint bit for bit.
"""

from __future__ import annotations

import csv
import json
import subprocess
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl import __version__
from parafoil_rl.learn import agents
from parafoil_rl.learn import checkpoint as ckpt
from parafoil_rl.learn.loop import CHUNK_STEPS, TrainState, make_train
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario

LOG_FIELDS = (
    "episode",
    "step",
    "return",
    "length",
    "outcome",
    "landing_error",
    "sigma_mean",
    "start_x",
    "start_y",
    "start_heading",
    "wall_s",
)


def policy_manifest(config: agents.AgentConfig, scenario: Scenario, episode: int, extra: dict | None = None) -> dict:
    return {
        "kind": "policy",
        "format": 1,
        "package_version": __version__,
        "algo": config.algo,
        "seed": config.seed,
        "episode": int(episode),
        "obs_size": env.OBS_SIZE,
        "hidden": list(config.hidden),
        "config": config.to_dict(),
        "scenario": scenario.to_dict(),
        **(extra or {}),
    }


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=5,
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=5,
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def _state_template(config: agents.AgentConfig, params: env.EnvParams):
    init, _ = make_train(config, params, chunk_steps=1)
    return jax.eval_shape(init, jax.random.PRNGKey(0))


def _template_arrays(template):
    return jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), template)


def load_train_state(run_dir: Path, config: agents.AgentConfig, params: env.EnvParams):
    template = _template_arrays(_state_template(config, params))
    state, manifest = ckpt.load(run_dir / "checkpoint" / "state", template)
    if manifest.get("kind") != "train_state":
        raise ckpt.CheckpointError(f"{run_dir}/checkpoint/state is not a training-state checkpoint")
    return jax.tree_util.tree_map(jnp.asarray, state), manifest


def train(
    config: agents.AgentConfig,
    scenario: Scenario,
    out_dir: str | Path,
    *,
    resume: bool = False,
    checkpoint_every: int = 500,
    progress: bool = True,
    command: str = "",
    chunk_steps: int = CHUNK_STEPS,
) -> dict[str, Any]:
    """Train one seed; writes logs, checkpoints and the final policy into `out_dir`. Returns a summary."""
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = env.make_params(scenario)
    init, run_chunk = make_train(config, params, chunk_steps)

    if resume:
        state, manifest = load_train_state(out, config, params)
        wall_offset = float(manifest.get("wall_s", 0.0))
    else:
        state, wall_offset = init(jax.random.PRNGKey(config.seed)), 0.0
        (out / "config.json").write_text(
            json.dumps(
                {
                    "config": config.to_dict(),
                    "scenario": scenario.to_dict(),
                    "package_version": __version__,
                    "commit": git_commit(),
                    "command": command,
                    "chunk_steps": chunk_steps,
                },
                indent=2,
            )
        )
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
    bar = tqdm(
        total=config.episodes,
        initial=episodes_done,
        disable=not progress,
        unit="ep",
        desc=f"{config.algo} {scenario.name} seed {config.seed}",
        dynamic_ncols=True,
    )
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
                    "episode": episodes_done,
                    "step": step0 + i + 1,
                    "return": float(log.ret[i]),
                    "length": int(log.length[i]),
                    "outcome": env.OUTCOMES[int(log.outcome[i])],
                    "landing_error": float(log.landing_error[i]),
                    "sigma_mean": float(log.sigma_mean[i]),
                    "start_x": float(log.start[i, 0]),
                    "start_y": float(log.start[i, 1]),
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
                errs = [e for _, o, e in recent if o == env.LANDED]
                sps = (int(state.steps) - steps_before) / max(time.perf_counter() - t0, 1e-9)
                bar.set_postfix(
                    ret=f"{np.mean([r for r, _, _ in recent]):.1f}",
                    err=f"{np.mean(errs):.1f}m" if errs else "-",
                    crash=f"{np.mean([o != env.LANDED for _, o, _ in recent]):.0%}",
                    sps=f"{sps:,.0f}",
                )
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
    summary = {
        "episodes": episodes_done,
        "steps": int(state.steps),
        "wall_s": wall_offset + elapsed,
        "steps_per_s": (int(state.steps) - steps_before) / max(elapsed, 1e-9),
    }
    (out / "train_summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def save_checkpoints(out: Path, state: TrainState, config, scenario, episode: int, wall: float) -> None:
    """Full training state (for --resume) and the actor alone (for evaluate / plan)."""
    manifest = policy_manifest(config, scenario, episode, {"commit": git_commit()})
    ckpt.save(
        out / "checkpoint" / "state", state, dict(manifest, kind="train_state", wall_s=wall, steps=int(state.steps))
    )
    ckpt.save(out / "policy", state.learner.actor, manifest)
