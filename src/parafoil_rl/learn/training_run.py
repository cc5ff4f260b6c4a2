"""Run one training seed: the Python driver around the compiled loop (`learn/loop.py`).

It logs the episodes each chunk ended (progress bar, `episodes.csv`, TensorBoard), writes
checkpoints (`checkpoint/state` for `--resume`, `policy` for evaluate / plan), and resumes a
run from its last checkpoint bit for bit.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import os
import subprocess
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl import __version__, files
from parafoil_rl.learn import agents
from parafoil_rl.learn.loop import CHUNK_STEPS, TrainState, make_train
from parafoil_rl.policy import checkpoint as ckpt
from parafoil_rl.sim import env, randomization
from parafoil_rl.sim.scenario import Scenario, scenario_sha256

LOG_FIELDS = (
    "episode",
    "step",  # global env step at the end of the episode
    "return",
    "length",
    "outcome",
    "landing_error",
    "sigma_mean",
    "start_x",
    "start_y",
    "start_heading",
    "wall_s",  # wall time at the episode's end, interpolated in its chunk (see _ChunkClock)
    "updates",  # gradient updates so far (critic updates; x updates_per_step)
    "critic_loss",  # mean over the episode's updates (empty during the warm-up)
    "actor_loss",  # mean over the episode's actor updates: -mean Q(s, mu(s))
    "q_mean",  # mean Q of the first critic on the sampled batches
    "chunk_steps_per_s",  # env steps per second of the chunk that ended the episode (a chunk's rate)
)
LEGACY_COLUMNS = {"steps_per_s": "chunk_steps_per_s"}  # episodes.csv of older runs: their name -> today's
EVAL_FIELDS = ("episode", "step", "tests", "lr10", "lr20", "lr50", "crash_rate", "mean_landing_error_m")
VALIDATION_SEED = 7  # fixed validation starts of the periodic evaluation (as reproduce's model selection)
MIN_UPDATES = 1000  # fewer expected gradient updates than this: `train` warns that it will barely learn
PROGRESS_CHUNKS, MIN_CHUNK = 16, 64  # a short run is cut into about this many chunks, of at least MIN_CHUNK steps
WALL_DIGITS = 4  # episodes.csv's wall_s, in seconds (0.1 ms: consecutive episode ends stay apart)


class TrainingDiverged(RuntimeError):
    """A non-finite loss, parameter or action: training stopped, the last finite checkpoint is kept."""


class RunFolderBusy(ValueError):
    """Another process holds the run folder's lock."""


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


def training_distribution(config: agents.AgentConfig) -> randomization.TrainingDistribution:
    """What the training flights of `config` draw at reset (exploring starts, disturbance, scenario)."""
    return randomization.TrainingDistribution(
        start_altitude_min=config.start_altitude_min,
        start_reachable=config.start_reachable,
        disturbance=config.disturbance,
        disturbance_levels=(config.disturbance_level_min, config.disturbance_level_max),
        scenario_ranges=config.scenario_ranges,
        zones_curriculum=config.zones_curriculum,
    )


def make_parafoil_train(
    config: agents.AgentConfig, params: env.EnvParams, chunk_steps: int = CHUNK_STEPS, demonstrations=None
):
    """`loop.make_train` on the parafoil env: the training flights of `config` around the scenario
    `params` (`sim.randomization.training_env`), through the safety shield with `config.shield`."""
    train_env, train_params = randomization.training_env(params, training_distribution(config))
    shield = _shield(config, train_params)
    return make_train(config, train_env, train_params, chunk_steps, demonstrations=demonstrations, action_filter=shield)


def _shield(config: agents.AgentConfig, params: env.EnvParams):
    """The action filter of shielded exploration (docs/shield.md), or None without `config.shield`."""
    if not config.shield:
        return None
    if config.disturbance:
        raise ValueError(
            "shield = true with a disturbance is not supported in training (the robust shield flies evaluations and flights)"
        )
    if config.scenario_ranges:
        raise ValueError("shield = true with a scenario distribution is not supported (its settings are per scenario)")
    from parafoil_rl.evaluation import shield as safety  # the shield flies env.step, like rollout

    cfg = safety.config_for(params)
    return lambda state, action, p: safety.shield_action(state, action, p, cfg)[0]


class SavedState(NamedTuple):
    """A `TrainState` as checkpoints hold it (the layout of every checkpoint so far): with a
    scenario distribution, the episode's scenario is saved beside the env state, as `env_params`."""

    learner: Any
    buffer: Any
    env_state: Any
    obs: Any
    key: Any
    steps: Any
    episodes: Any
    ep_return: Any
    ep_length: Any
    ep_sigma: Any
    ep_start: Any
    env_params: Any = None


def to_saved(state: TrainState) -> SavedState:
    es = state.env_state
    if isinstance(es, randomization.EpisodeScenario):
        return SavedState(*state._replace(env_state=es.state), env_params=es.params)
    return SavedState(*state)


def from_saved(saved: SavedState) -> TrainState:
    es = saved.env_state
    if saved.env_params is not None:
        es = randomization.EpisodeScenario(es, saved.env_params)
    return TrainState(*saved[:-1])._replace(env_state=es)


def _state_template(config: agents.AgentConfig, params: env.EnvParams):
    init, _ = make_parafoil_train(config, params, chunk_steps=1)
    return to_saved(jax.eval_shape(init, jax.random.PRNGKey(0)))


def _template_arrays(template):
    return jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), template)


def has_checkpoint(run_dir: str | Path) -> bool:
    """Whether `run_dir` holds a training-state checkpoint (so `--resume` applies)."""
    d = Path(run_dir) / "checkpoint"
    return (d / "state.json").exists() or (d / "state.npz").exists()


def load_train_state(run_dir: Path, config: agents.AgentConfig, params: env.EnvParams):
    template = _template_arrays(_state_template(config, params))
    # the replay buffer is saved up to its fill level (docs/reliability.md); padded back here
    state, manifest = ckpt.load(Path(run_dir) / "checkpoint" / "state", template, pad=(".buffer.",))
    if manifest.get("kind") != "train_state":
        raise ckpt.CheckpointError(f"{run_dir}/checkpoint/state is not a training-state checkpoint")
    return from_saved(jax.tree_util.tree_map(jnp.asarray, state)), manifest


@contextlib.contextmanager
def run_lock(run_dir: str | Path):
    """Hold an exclusive lock on `run_dir` (file `.lock`, released by the OS if the process dies)."""
    import fcntl

    d = Path(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    f = open(d / ".lock", "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        pid = f.read().strip() or "unknown"
        f.close()
        raise RunFolderBusy(
            f"run folder {d} is in use by another training process (PID {pid}); wait for it or use another --out"
        ) from None
    try:
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        yield
    finally:
        f.close()


def _config_key(config: dict) -> dict:
    """A config without the keys a resume may change (the budget)."""
    return {k: v for k, v in config.items() if k != "episodes"}


def run_fingerprint(config: agents.AgentConfig, scenario: Scenario) -> dict[str, str]:
    """What a resume must match: the algorithm, the config (except the budget), the scenario's
    content (with its reward: a training choice) and the code version."""
    cfg = _config_key(config.to_dict())
    return {
        "algo": config.algo,
        "config_sha256": _sha(cfg),
        "scenario_sha256": scenario_sha256(scenario.to_dict()),
        "package_version": __version__,
    }


def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def read_log(path: Path, fields: tuple[str, ...], upto_episode: int) -> list[dict]:
    """The rows of a log CSV up to `upto_episode`, schema-checked; a torn last line is dropped.

    An older log whose columns are a subset of `fields` is accepted (new columns empty); a column
    of `LEGACY_COLUMNS` (`steps_per_s` of older runs) is read under its new name."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file") from None
    lines = text.splitlines(keepends=True)
    if not lines:
        return []
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # torn by a kill mid-write
    reader = csv.reader(lines)
    header = next(reader, None)
    if header is None:
        return []
    header = [LEGACY_COLUMNS[h] if h in LEGACY_COLUMNS and h not in fields else h for h in header]
    unknown = [h for h in header if h not in fields]
    if "episode" not in header or unknown:
        raise ValueError(
            f"{path}: header {','.join(header)[:80]!r} is not a training log's "
            f"(expected columns {','.join(fields)}); move the file away to start the log afresh"
        )
    rows = []
    for n, values in enumerate(reader, start=2):
        if len(values) != len(header):
            raise ValueError(f"{path}: line {n} has {len(values)} values, the header {len(header)}")
        row = dict(zip(header, values))
        try:
            episode = int(row["episode"])
        except ValueError:
            raise ValueError(f"{path}: line {n}: episode {row['episode']!r} is not an integer") from None
        if episode <= upto_episode:
            rows.append({k: row.get(k, "") for k in fields})
    return rows


def _rewrite_log(path: Path, fields: tuple[str, ...], rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fields, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    ckpt.atomic_write(path, buf.getvalue())


def expected_steps(config: agents.AgentConfig, params: env.EnvParams) -> tuple[int, int]:
    """(upper bound, expectation without crashes) of the env steps of `config.episodes` episodes."""
    full = env.max_steps(params)
    mean_height = (1.0 + config.start_altitude_min) / 2.0
    return config.episodes * full, int(config.episodes * full * mean_height)


def chunk_for(config: agents.AgentConfig, params: env.EnvParams, requested: int) -> int:
    """The env steps per compiled chunk of a run: `requested`, but at most the power of two at
    about a 16th of the run's upper bound of env steps (never below MIN_CHUNK), so that a short
    run's progress and logs come in several chunks rather than one. Results do not depend on it."""
    upper, _ = expected_steps(config, params)
    return min(requested, max(MIN_CHUNK, 1 << max(upper // PROGRESS_CHUNKS - 1, 0).bit_length()))


def check_budget(config: agents.AgentConfig, params: env.EnvParams, steps_done: int = 0) -> str | None:
    """Refuse a budget that can take no gradient step; return a warning when it can take few."""
    upper, expect = expected_steps(config, params)
    if upper <= config.warmup_steps:
        raise ValueError(
            f"{config.episodes} episodes are at most {upper} env steps ({env.max_steps(params)} per flight), "
            f"not more than warmup_steps={config.warmup_steps}: not one gradient update would be taken. "
            f"Raise --episodes or lower warmup_steps (--set warmup_steps=N)"
        )
    updates = (expect - max(config.warmup_steps, steps_done)) * config.updates_per_step
    if updates < MIN_UPDATES:
        return (
            f"{config.episodes} episodes are about {expect} env steps (flights of up to {env.max_steps(params)} "
            f"steps, exploring starts): about {max(updates, 0)} gradient updates after the {config.warmup_steps}-step "
            f"warm-up, fewer than {MIN_UPDATES}; the policy will barely train"
        )
    return None


@jax.jit
def _all_finite(tree) -> jax.Array:
    leaves = [
        jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)
    ]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.bool_(True)


def _divergence(log, learner_ok: bool) -> tuple[int, str] | None:
    """(index of the first bad step in the chunk, what was non-finite), or None."""
    bad = np.flatnonzero(log.nonfinite)
    if bad.size:
        i = int(bad[0])
        if not np.isfinite(log.critic_loss[i]):
            return i, "critic loss"
        if not np.isfinite(log.actor_loss[i]):
            return i, "actor loss"
        return i, "action or observation"
    if not learner_ok:
        live = np.flatnonzero(log.length > 0)
        return (int(live[-1]) if live.size else 0), "network parameter"
    return None


class _ChunkClock(NamedTuple):
    """One chunk's span on the run's wall clock (seconds since the run started, earlier sessions of
    a resumed run included) over its `steps` live env steps. A compiled chunk has no per-step
    clock: the time at the end of its step i is interpolated, linear in steps."""

    start: float
    end: float
    steps: int

    def at(self, i: int) -> float:
        return self.start + (self.end - self.start) * (i + 1) / max(self.steps, 1)

    def rate(self) -> float:
        """The chunk's env steps per second."""
        return self.steps / max(self.end - self.start, 1e-9)


class _EpisodeStats:
    """Per-episode sums of the update diagnostics, carried across chunks (and checkpoints)."""

    def __init__(self, carry: dict | None = None):
        c = carry or {}
        self.n = int(c.get("n", 0))
        self.closs = float(c.get("closs", 0.0))
        self.q = float(c.get("q", 0.0))
        self.na = int(c.get("na", 0))
        self.aloss = float(c.get("aloss", 0.0))

    def add(self, log, lo: int, hi: int) -> None:
        upd = log.updated[lo:hi]
        self.n += int(np.sum(upd))
        self.closs += float(np.sum(log.critic_loss[lo:hi][upd], dtype=np.float64))
        self.q += float(np.sum(log.q_mean[lo:hi][upd], dtype=np.float64))
        act = log.actor_updated[lo:hi]
        self.na += int(np.sum(act))
        self.aloss += float(np.sum(log.actor_loss[lo:hi][act], dtype=np.float64))

    def row(self) -> dict:
        out = {
            "critic_loss": self.closs / self.n if self.n else "",
            "q_mean": self.q / self.n if self.n else "",
            "actor_loss": self.aloss / self.na if self.na else "",
        }
        self.__init__()
        return out

    def carry(self) -> dict:
        return {"n": self.n, "closs": self.closs, "q": self.q, "na": self.na, "aloss": self.aloss}


def periodic_eval(actor, params: env.EnvParams, tests: int) -> dict[str, float]:
    """The deterministic policy on `tests` fixed validation starts (seed VALIDATION_SEED)."""
    from parafoil_rl.evaluation import metrics, rollout
    from parafoil_rl.policy.store import actor_apply

    starts = rollout.random_starts(jax.random.PRNGKey(VALIDATION_SEED), tests, params)
    r = rollout.fly(actor_apply, actor, params, starts)
    m = metrics.summarize(np.asarray(r.outcome), np.asarray(r.landing_error))
    return {k: m[k] for k in EVAL_FIELDS[2:]}


@dataclass(frozen=True)
class RunOptions:
    """How one training run is driven: its folder, checkpoints, logs and evaluations (what it
    learns is the `AgentConfig`; where it flies is the `Scenario`). `train` takes these as
    keywords too, e.g. `train(config, scenario, out, resume=True)`."""

    resume: bool = False
    """Continue the run in the folder from `checkpoint/state` (bit for bit as if never interrupted),
    up to `config.episodes`, which may exceed the run's first budget (an extension)."""
    checkpoint_every: int = 500
    """Episodes between checkpoints (`checkpoint/state` and `policy`); the last episode always writes one."""
    progress: bool = True
    """Show a progress bar (only on a terminal, never in a pipe or a log)."""
    command: str = ""
    """The command line that started (or resumed) the run, recorded in config.json."""
    chunk_steps: int = CHUNK_STEPS
    """Env steps per compiled chunk: the progress bar, logs, evaluations and checkpoints happen
    between chunks (a compiled chunk reports nothing until it returns); results do not depend on
    it. A run shorter than 16 such chunks runs in smaller ones (`chunk_for`)."""
    keep_buffer: bool = False
    """Keep the replay buffer in the final checkpoint (a larger folder, but the run can be extended).
    A run started with it keeps it through its resumes."""
    eval_every: int = 0
    """Episodes between deterministic evaluations on fixed validation starts, logged to eval.csv (0: none)."""
    eval_tests: int = 100
    """Validation starts per periodic evaluation."""


def train(
    config: agents.AgentConfig,
    scenario: Scenario,
    out_dir: str | Path,
    *,
    options: RunOptions | None = None,
    **changes: Any,
) -> dict[str, Any]:
    """Train one seed; writes logs, checkpoints and the final policy into `out_dir`. Returns a summary.

    The run is driven by `options` (a `RunOptions`; default: its defaults), with any of its
    fields given as keywords (`resume=True`, `chunk_steps=256`, ...) taking precedence.
    The run folder is locked for the duration (a second writer is refused). With `resume`, the
    run continues from `checkpoint/state` (bit for bit as if never interrupted) up to
    `config.episodes`, which may be larger than the run's first budget (an extension).
    Raises `TrainingDiverged` at the first non-finite loss, parameter or action.
    """
    o = dataclasses.replace(options or RunOptions(), **changes)
    out = Path(out_dir)
    agents.check_buffer_memory(config, env.OBS_SIZE)  # before the folder, the lock or any allocation
    with run_lock(out):
        for folder in (out, out / "checkpoint"):  # what writers killed in this folder left behind
            files.sweep_temporaries(folder)
        return _train_locked(config, scenario, out, o)


def _train_locked(config: agents.AgentConfig, scenario: Scenario, out: Path, o: RunOptions) -> dict[str, Any]:
    params = env.make_params(scenario)
    _check_run_folder(out, o.resume)
    demos = _demonstrations(config, scenario, o.resume)
    # config.json keeps the chunk asked for: a resume recomputes this one for its budget
    init, run_chunk = make_parafoil_train(
        config, params, chunk_for(config, params, o.chunk_steps), demonstrations=demos
    )
    if o.resume:
        state, wall_offset, stats = _resume(out, config, scenario, params)
        # an extension must be able to train too; a finished run has nothing left to check
        warning = check_budget(config, params, int(state.steps)) if config.episodes > int(state.episodes) else None
    else:
        warning = check_budget(config, params)  # before any compile: refuse early
        state, wall_offset, stats = init(jax.random.PRNGKey(config.seed)), 0.0, _EpisodeStats()
    if warning:
        warnings.warn(warning, stacklevel=3)
    if o.resume:  # a run started with keep_buffer keeps it through its resumes
        o = dataclasses.replace(o, keep_buffer=o.keep_buffer or _started_with_keep_buffer(out))
    _write_config(out, config, scenario, o)
    driver = _Driver(out, config, scenario, o, state, stats, wall_offset)
    try:
        while driver.episodes_done < config.episodes:
            driver.run(run_chunk)
    finally:
        driver.close()
    return driver.summary()


def _check_run_folder(out: Path, resume: bool) -> None:
    if not resume and has_checkpoint(out):
        raise ValueError(f"{out} already holds a run; use --resume {out} or another --out")
    if resume and not has_checkpoint(out):
        raise ValueError(
            f"{out} has no checkpoint to resume from (stopped before its first one?); start it again from "
            f"its stored settings with train --restart {out}"
        )


def _demonstrations(config: agents.AgentConfig, scenario: Scenario, resume: bool):
    """The demonstrations to write into a fresh run's buffer (a resumed run has them in its checkpoint)."""
    if not config.demonstrations or resume:
        return None
    from parafoil_rl.learn import demonstrations

    demos = demonstrations.load(config.demonstrations, scenario, config, env.OBS_SIZE)
    if demos.action.shape[0] >= config.buffer_size:
        raise ValueError(
            f"demonstrations {config.demonstrations}: {demos.action.shape[0]} transitions fill the whole "
            f"replay buffer ({config.buffer_size}); use fewer flights or a larger buffer_size"
        )
    return demos


def _resume(out: Path, config: agents.AgentConfig, scenario: Scenario, params: env.EnvParams):
    """(state, wall time so far, episode stats) of the run in `out`, once it may go on with `config`."""
    state, manifest = load_train_state(out, config, params)
    wall_offset = float(manifest.get("wall_s", 0.0))
    _check_resumable(out, config, manifest)
    stats = _EpisodeStats(manifest.get("log_carry"))
    # a kill between the state and the policy save leaves the policy one checkpoint behind
    try:
        policy_episode = ckpt.read_manifest(out / "policy").get("episode")
    except ckpt.CheckpointError:
        policy_episode = None
    if policy_episode != int(state.episodes):
        policy = policy_manifest(config, scenario, int(state.episodes), {"commit": git_commit()})
        ckpt.save(out / "policy", state.learner.actor, policy)
    return state, wall_offset, stats


def _check_resumable(out: Path, config: agents.AgentConfig, manifest: dict) -> None:
    """Refuse a resume whose config differs from the checkpoint's (but for the budget), or that
    would extend a run whose buffer was dropped, or shorten one."""
    saved_cfg = manifest.get("config")
    if isinstance(saved_cfg, dict):
        # an option added after the checkpoint was written counts as its default (the run did not use it)
        saved_cfg = {**agents.AgentConfig().to_dict(), **saved_cfg}
    if isinstance(saved_cfg, dict) and _config_key(saved_cfg) != _config_key(config.to_dict()):
        diff = [k for k in _config_key(config.to_dict()) if saved_cfg.get(k) != getattr(config, k, None)]
        diff = [k for k in diff if not (k == "hidden" and list(saved_cfg.get(k, [])) == list(config.hidden))]
        if diff:
            k = diff[0]
            raise ValueError(
                f"{out}/checkpoint/state was written with {k}={saved_cfg.get(k)!r}, the run resumes with "
                f"{k}={getattr(config, k)!r}" + (f" (and {len(diff) - 1} more)" if len(diff) > 1 else "")
            )
    if manifest.get("buffer") == "dropped" and int(manifest.get("episode", 0)) < config.episodes:
        raise ValueError(
            f"{out} finished without its replay buffer, so it cannot be extended to {config.episodes} episodes "
            f"(train with --keep-buffer to keep it)"
        )
    if int(manifest.get("episode", 0)) > config.episodes:
        raise ValueError(
            f"--episodes {config.episodes} is fewer than the {manifest.get('episode')} episodes {out} has done"
        )


def _started_with_keep_buffer(out: Path) -> bool:
    try:
        return bool(json.loads((out / "config.json").read_text()).get("keep_buffer"))
    except (OSError, ValueError, AttributeError):
        return False


class _RunLogs:
    """The run folder's logs, open for appending: episodes.csv, eval.csv and TensorBoard (every
    scalar against the global env step). A resumed run's logs are cut back to its checkpoint first
    (`episodes_done` episodes, `steps_done` env steps); a fresh run never appends to old ones."""

    def __init__(self, out: Path, resume: bool, episodes_done: int, steps_done: int):
        self.csv_path, self.eval_path = out / "episodes.csv", out / "eval.csv"
        for path, fields in ((self.csv_path, LOG_FIELDS), (self.eval_path, EVAL_FIELDS)):
            rows = read_log(path, fields, episodes_done) if resume and path.exists() else []
            if resume or path.exists():
                _rewrite_log(path, fields, rows)
        self.csv_file = self.csv_path.open("a", newline="")
        self.writer = csv.DictWriter(self.csv_file, LOG_FIELDS, lineterminator="\n")
        if self.csv_path.stat().st_size == 0:
            self.writer.writeheader()
        try:
            from tensorboardX import SummaryWriter

            # TensorBoard drops the events of the earlier session from this step on
            self.tb = SummaryWriter(str(out / "tb"), purge_step=steps_done + 1 if resume else None)
        except ImportError:  # pragma: no cover - tensorboardX is a core dependency
            self.tb = None

    def episode(self, row: dict, code: int) -> None:
        self.writer.writerow(row)
        if self.tb is not None:
            _tb_episode(self.tb, row, code)

    def evaluation(self, row: dict, result: dict[str, float]) -> None:
        _append_eval(self.eval_path, row)
        if self.tb is not None:
            for k, v in result.items():
                self.tb.add_scalar(f"eval/{k}", v, row["step"])

    def flush(self) -> None:
        self.csv_file.flush()

    def close(self) -> None:
        self.csv_file.close()
        if self.tb is not None:
            self.tb.close()


class _Driver:
    """Runs one run's chunks and does what falls between them: the episode log and progress bar,
    the stop at a divergence, the periodic evaluations and the checkpoints."""

    def __init__(self, out: Path, config, scenario: Scenario, o: RunOptions, state: TrainState, stats, wall_offset):
        from tqdm import tqdm

        self.out, self.config, self.scenario, self.o = out, config, scenario, o
        self.state, self.stats, self.wall_offset = state, stats, wall_offset
        self.episodes_done = int(state.episodes)
        self.last_ckpt = self.episodes_done if o.resume else None
        self.logs = _RunLogs(out, o.resume, self.episodes_done, int(state.steps))
        self.recent: list[tuple[float, int, float]] = []  # (return, outcome, landing error) of the last 100
        self.bar = tqdm(
            total=config.episodes,
            initial=self.episodes_done,
            disable=None if o.progress else True,  # None: only on a terminal, never in a pipe or a log
            unit="ep",
            desc=f"{config.algo} {scenario.name} seed {config.seed}",
            dynamic_ncols=True,
        )
        self.t0 = time.perf_counter()
        self.steps_before = int(state.steps)
        self.next_ckpt = (self.episodes_done // o.checkpoint_every + 1) * o.checkpoint_every
        self.next_eval = (self.episodes_done // o.eval_every + 1) * o.eval_every if o.eval_every else None
        self.eval_params = env.make_params(scenario)

    def _wall(self) -> float:
        """Seconds since the run started (earlier sessions of a resumed run included)."""
        return self.wall_offset + time.perf_counter() - self.t0

    def run(self, run_chunk) -> None:
        """One chunk, then its episodes' log rows, the progress bar, an evaluation and a checkpoint when due."""
        steps0, updates0 = int(self.state.steps), int(self.state.learner.updates)
        start = self._wall()
        self.state, log = run_chunk(self.state)
        log = jax.tree_util.tree_map(np.asarray, log)  # waits for the chunk
        clock = _ChunkClock(start, self._wall(), int(np.sum(log.length > 0)))
        bad = _divergence(log, bool(_all_finite(self.state.learner)))
        self._log_episodes(log, bad[0] if bad else len(log.done), steps0, updates0, clock)
        if bad:
            self._stop(steps0 + bad[0] + 1, bad[1])
        self._show_progress(clock.rate())
        self._evaluate_if_due()
        self._checkpoint_if_due(self._wall())

    def _log_episodes(self, log, stop: int, steps0: int, updates0: int, clock: _ChunkClock) -> None:
        prev = 0
        for i in np.flatnonzero(log.done[:stop]):
            self.stats.add(log, prev, i + 1)
            prev = i + 1
            self.episodes_done += 1
            row = {
                "episode": self.episodes_done,
                "step": steps0 + i + 1,
                "return": float(log.ret[i]),
                "length": int(log.length[i]),
                "outcome": env.OUTCOMES[int(log.outcome[i])],
                "landing_error": float(log.landing_error[i]),
                "sigma_mean": float(log.sigma_mean[i]),
                "start_x": float(log.start[i, 0]),
                "start_y": float(log.start[i, 1]),
                "start_heading": float(log.start[i, 2]),
                "wall_s": round(clock.at(i), WALL_DIGITS),
                "updates": updates0 + int(np.sum(log.updated[: i + 1])) * self.config.updates_per_step,
                **self.stats.row(),
                "chunk_steps_per_s": round(clock.rate(), 1),
            }
            self.logs.episode(row, int(log.outcome[i]))
            self.recent = (self.recent + [(row["return"], int(log.outcome[i]), row["landing_error"])])[-100:]
        self.stats.add(log, prev, len(log.done))
        self.logs.flush()

    def _stop(self, step: int, what: str) -> None:
        kept = (
            f"the last finite checkpoint (episode {self.last_ckpt}) is kept"
            if self.last_ckpt is not None
            else "no checkpoint had been written"
        )
        raise TrainingDiverged(
            f"training diverged: non-finite {what} at step {step} (episode {self.episodes_done + 1}); "
            f"stopped, {kept}. Lower the learning rates or check the config"
        )

    def _show_progress(self, sps: float) -> None:
        """The bar in episodes: a compiled chunk reports only when it returns, so the bar moves by the
        episodes the chunk finished; the postfix has the latest return, means over the last 100
        episodes (return, landing error of the landed, crash rate) and the chunk's steps/s."""
        self.bar.update(self.episodes_done - self.bar.n)
        if self.recent:
            errs = [e for _, o, e in self.recent if o == env.LANDED]
            self.bar.set_postfix(
                last=f"{self.recent[-1][0]:.1f}",
                ret=f"{np.mean([r for r, _, _ in self.recent]):.1f}",
                err=f"{np.mean(errs):.1f}m" if errs else "-",
                crash=f"{np.mean([o != env.LANDED for _, o, _ in self.recent]):.0%}",
                sps=f"{sps:,.0f}",
            )

    def _evaluate_if_due(self) -> None:
        """Every `eval_every` episodes (at the first chunk boundary past each multiple), and at the
        run's last episode, so that every run with evaluations has one of its final policy. The
        last chunk runs once per session: a resume of a finished run evaluates nothing again."""
        if self.next_eval is None:
            return
        if self.episodes_done < self.next_eval and self.episodes_done < self.config.episodes:
            return
        result = periodic_eval(self.state.learner.actor, self.eval_params, self.o.eval_tests)
        row = {"episode": self.episodes_done, "step": int(self.state.steps), **result}
        self.logs.evaluation(row, result)
        self.next_eval = (self.episodes_done // self.o.eval_every + 1) * self.o.eval_every

    def _checkpoint_if_due(self, wall: float) -> None:
        if self.episodes_done < self.next_ckpt and self.episodes_done < self.config.episodes:
            return
        final = self.episodes_done >= self.config.episodes
        save_checkpoints(
            self.out,
            self.state,
            self.config,
            self.scenario,
            self.episodes_done,
            wall,
            keep_buffer=self.o.keep_buffer or not final,
            log_carry=self.stats.carry(),
        )
        self.last_ckpt = self.episodes_done
        self.next_ckpt = (self.episodes_done // self.o.checkpoint_every + 1) * self.o.checkpoint_every

    def close(self) -> None:
        self.bar.close()
        self.logs.close()

    def summary(self) -> dict[str, Any]:
        """The run's summary, also written to train_summary.json."""
        elapsed = time.perf_counter() - self.t0
        steps = int(self.state.steps)
        summary = {
            "episodes": self.episodes_done,
            "steps": steps,
            "gradient_updates": int(self.state.learner.updates),
            "wall_s": self.wall_offset + elapsed,
            "steps_per_s": (steps - self.steps_before) / max(elapsed, 1e-9),
            "replay_buffer": "kept" if self.o.keep_buffer else "dropped",
        }
        ckpt.atomic_write(self.out / "train_summary.json", json.dumps(summary, indent=2))
        return summary


def _tb_episode(tb, row: dict, code: int) -> None:
    """An episode's scalars, against the global env step at its end (as SB3 and CleanRL log)."""
    step = row["step"]
    tb.add_scalar("episode/return", row["return"], step)
    tb.add_scalar("episode/crashed", float(row["outcome"] != "landed"), step)
    tb.add_scalar("episode/outcome_code", code, step)  # env.OUTCOMES
    tb.add_scalar("episode/sigma_mean", row["sigma_mean"], step)
    if row["outcome"] == "landed":
        tb.add_scalar("episode/landing_error", row["landing_error"], step)
    tb.add_scalar("train/episode", row["episode"], step)
    tb.add_scalar("train/gradient_updates", row["updates"], step)
    tb.add_scalar("train/chunk_steps_per_s", row["chunk_steps_per_s"], step)
    for k in ("critic_loss", "actor_loss", "q_mean"):
        if row[k] != "":
            tb.add_scalar(f"train/{k}", row[k], step)


def _append_eval(path: Path, row: dict) -> None:
    new = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, EVAL_FIELDS, lineterminator="\n")
        if new:
            w.writeheader()
        w.writerow(row)


def _write_config(out: Path, config: agents.AgentConfig, scenario: Scenario, o: RunOptions) -> None:
    """config.json: the run's settings, its scenario by content and its fingerprint (atomically)."""
    path = out / "config.json"
    previous = {}
    if o.resume and path.exists():
        try:
            previous = json.loads(path.read_text())
        except (OSError, ValueError):
            previous = {}
    data = {
        "config": config.to_dict(),
        "scenario": scenario.to_dict(),
        "package_version": __version__,
        "commit": git_commit(),
        "command": previous.get("command", o.command),
        "chunk_steps": o.chunk_steps,
        "keep_buffer": o.keep_buffer,
        "fingerprint": run_fingerprint(config, scenario),
    }
    if o.resume:
        data["resumed_by"] = [*previous.get("resumed_by", []), {"command": o.command, "commit": data["commit"]}]
    ckpt.atomic_write(path, json.dumps(data, indent=2))


def _trimmed(state: SavedState, keep: bool) -> SavedState:
    """`state` with the replay buffer cut to its filled part (or emptied when not `keep`)."""
    n = int(state.buffer.size) if keep else 0
    b = state.buffer
    return state._replace(
        buffer=b._replace(
            obs=b.obs[:n],
            action=b.action[:n],
            reward=b.reward[:n],
            done=b.done[:n],
            next_obs=b.next_obs[:n],
            priority=b.priority if b.priority is None or keep else b.priority[:0],  # a dropped buffer: no tree
        )
    )


def save_checkpoints(
    out: Path,
    state: TrainState,
    config,
    scenario,
    episode: int,
    wall: float,
    *,
    keep_buffer: bool = True,
    log_carry: dict | None = None,
) -> None:
    """Full training state (for --resume) and the actor alone (for evaluate / plan).

    The replay buffer is saved compressed and only up to its fill level; without `keep_buffer`
    (the end of a run) it is dropped: the run can then be evaluated but not extended."""
    out = Path(out)
    manifest = policy_manifest(config, scenario, episode, {"commit": git_commit()})
    ckpt.save(
        out / "checkpoint" / "state",
        _trimmed(to_saved(state), keep_buffer),
        dict(
            manifest,
            kind="train_state",
            wall_s=wall,
            steps=int(state.steps),
            buffer="kept" if keep_buffer else "dropped",
            log_carry=log_carry or {},
        ),
        compress=True,
    )
    ckpt.save(out / "policy", state.learner.actor, manifest)
