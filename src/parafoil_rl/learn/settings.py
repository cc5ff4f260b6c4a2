"""Training settings as the `train` command resolves them, for a Python user too.

A `TrainRequest` holds what a `train` command line asks for (its flags, as values); the
functions here turn it into the `AgentConfig`, `Scenario` and run folder of a new run
(`new_run_settings`, `seed_config`, `run_dir`) or read them back from a run to resume
(`resume_settings`), with the command's checks and messages. `learn.training_run.train` then
trains, as the command does:

    from parafoil_rl.learn import settings, training_run

    request = settings.TrainRequest(algo="td3", scenario="env2", episodes=3000, overrides=("gamma=0.98",))
    base, scenario = settings.new_run_settings(request)
    config = settings.seed_config(base, 1)
    training_run.train(config, scenario, settings.run_dir(request, config, scenario))
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from parafoil_rl import __version__
from parafoil_rl.learn import agents
from parafoil_rl.learn.loop import CHUNK_STEPS
from parafoil_rl.learn.training_run import RunOptions, has_checkpoint, run_fingerprint
from parafoil_rl.sim.scenario import Scenario, load_scenario, same_scenario, scenario_from_dict, scenario_sha256
from parafoil_rl.sim.validate import check_seed


@dataclass(frozen=True)
class TrainRequest:
    """What a `train` command line asks for, flag by flag (None or empty: not given)."""

    algo: str | None = None
    """Learner configuration: ddpg, td3 or itd3 (default itd3)."""
    scenario: str | None = None
    """Scenario name (env1, env2) or TOML path (default env1)."""
    reward: str | None = None
    """Reward to train on (precision or paper); default: the scenario's [reward] kind."""
    episodes: int | None = None
    """Training episodes (default: the config's); on a resume, extends the run to this many."""
    disturbance: str | None = None
    """Train under this disturbance (a shipped name or a TOML path); sets the config's disturbance."""
    disturbance_levels: tuple[float, float] | None = None
    """Scale each flight's disturbance by a level drawn in [low, high] (domain randomization)."""
    seed: int | None = None
    """Training seed, 0..2^32-1 (default 0)."""
    seeds: tuple[int, ...] = ()
    """Several seeds, one process each (experiments.sweeps), each into OUT/seed_N."""
    config: str | None = None
    """A training config TOML to start from instead of configs/ALGO.toml."""
    overrides: tuple[str, ...] = ()
    """Config values as KEY=VALUE strings, values in TOML (the command's --set)."""
    out: str | None = None
    """Run folder (default runs/ALGO-SCENARIO-seedN, or runs/ALGO-SCENARIO with seeds)."""
    resume: str | None = None
    """Continue the run in this folder from its last checkpoint, with its own settings (a run
    stopped before its first checkpoint starts again from its stored settings)."""
    restart: str | None = None
    """Start the run in this folder again from scratch, with the settings in its config.json
    (a run with a checkpoint is refused: resume it instead)."""


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """The `--set KEY=VALUE` items as config values: each VALUE is TOML (a bare word such as
    exploration=fixed is a string), typed by the config field KEY sets (`agents.typed_value`),
    its errors naming `--set KEY`."""
    import tomllib

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except (tomllib.TOMLDecodeError, RecursionError):
            parsed = value  # a bare string such as exploration=fixed
        if isinstance(parsed, float) and not math.isfinite(parsed):
            raise ValueError(f"--set {item}: the value must be finite")
        out[key] = agents.typed_value(key, parsed, f"--set {key}")
    return out


def check_run_options(options: RunOptions) -> RunOptions:
    """`options` itself, once its counts are in range (the command's messages, by flag)."""
    if options.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1, got {options.checkpoint_every}")
    if not 1 <= options.chunk_steps <= 1_000_000:
        raise ValueError(f"--chunk-steps must lie in 1..1000000, got {options.chunk_steps}")
    if options.eval_every < 0:
        raise ValueError(f"--eval-every must be >= 0, got {options.eval_every}")
    if options.eval_tests < 1:
        raise ValueError(f"--eval-tests must be >= 1, got {options.eval_tests}")
    return options


def check_request(request: TrainRequest) -> TrainRequest:
    """`request` itself, once its episodes and seeds are in range."""
    if request.episodes is not None and request.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {request.episodes}")
    if request.seed is not None:
        check_seed(request.seed)
    for s in request.seeds:
        check_seed(s, "--seeds")
    repeated = sorted({s for s in request.seeds if request.seeds.count(s) > 1})
    if repeated:
        raise ValueError(
            f"--seeds {' '.join(map(str, request.seeds))}: seed {repeated[0]} is given more than once "
            "(each seed trains into its own folder OUT/seed_N)"
        )
    if request.resume and request.restart:
        raise ValueError("give --resume or --restart, not both")
    return request


def new_run_settings(request: TrainRequest) -> tuple[agents.AgentConfig, Scenario]:
    """The config and scenario of a new run: configs/ALGO.toml (or `request.config`) with the
    overrides, then episodes and the disturbance on top. With seeds, the base of every seed's
    config; else give it its seed with `seed_config`."""
    overrides = parse_overrides(list(request.overrides))
    given = list(overrides)
    if request.episodes is not None:
        overrides["episodes"] = request.episodes
    if request.disturbance is not None:
        overrides["disturbance"] = request.disturbance
    if request.disturbance_levels is not None:
        overrides["disturbance_level_min"], overrides["disturbance_level_max"] = request.disturbance_levels
    scenario = with_reward_kind(load_scenario(request.scenario or "env1"), request.reward)
    algo = request.algo or "itd3"
    try:
        base = agents.load_config(algo, overrides, path=request.config, overrides_from="--set")
    except ValueError as exc:
        raise _naming_set(exc, given) from None
    if request.config is None and base.algo != algo:
        raise ValueError(f"--algo {algo} conflicts with --set algo={base.algo}")
    if request.seeds and request.seed is not None:
        raise ValueError("give --seed or --seeds, not both")
    return base, scenario


def _naming_set(exc: ValueError, keys: list[str]) -> ValueError:
    """A config-validation error that names a key given with --set, as `--set KEY: ...`."""
    text = str(exc)
    named = [k for k in keys if text.startswith("invalid training config") and re.search(rf"\b{re.escape(k)}\b", text)]
    return ValueError(f"--set {', '.join(named)}: {text}") if named else exc


def seed_config(base: agents.AgentConfig, seed: int | None) -> agents.AgentConfig:
    """`base` with its seed set (None: 0, as `train` without --seed)."""
    return agents.config_from_dict({**base.to_dict(), "seed": seed or 0})


def run_dir(request: TrainRequest, config: agents.AgentConfig, scenario: Scenario) -> Path:
    """`request.out`, or the default run folder: runs/ALGO-SCENARIO-seedN (runs/ALGO-SCENARIO with seeds)."""
    if request.seeds:
        return Path(request.out or f"runs/{config.algo}-{scenario.name}")
    return Path(request.out or f"runs/{config.algo}-{scenario.name}-seed{config.seed}")


def resume_settings(request: TrainRequest) -> tuple[agents.AgentConfig, Scenario, int | None]:
    """The config and scenario of the run in `request.resume` (or `request.restart`), with
    `request.episodes` applied, and the run's chunk_steps (None if it has none); refuses settings
    that would change the run (they are not silently ignored)."""
    _, config, scenario, chunk = _stored_run(request)
    return config, scenario, chunk


def continued_run(request: TrainRequest, options: RunOptions) -> tuple[agents.AgentConfig, Scenario, Path, RunOptions]:
    """What `train --resume RUN` or `train --restart RUN` trains: (config, scenario, run folder,
    options), all from the run's config.json.

    With a checkpoint, `--resume` continues the run from it (`--restart` is refused: it would
    throw the checkpoint away). Without one (the run was stopped before its first checkpoint),
    either starts the run again from scratch with its stored settings; `--resume` says so in a
    warning. Nothing is taken from the shipped configs."""
    saved, config, scenario, chunk = _stored_run(request)
    run = Path(request.restart or request.resume)
    if has_checkpoint(run):
        if request.restart:
            raise ValueError(
                f"--restart {run}: the run has a checkpoint; continue it with --resume {run} (--restart starts "
                "again only a run stopped before its first checkpoint; move the folder away to start afresh)"
            )
        return config, scenario, run, resume_options(options, chunk)
    if not request.restart:
        warnings.warn(
            f"{run} has no checkpoint (stopped before its first one): starting it again from scratch with its "
            f"stored settings ({run / 'config.json'})",
            stacklevel=2,
        )
    return config, scenario, run, restart_options(options, chunk, saved.get("keep_buffer") is True)


def _stored_run(request: TrainRequest) -> tuple[dict, agents.AgentConfig, Scenario, int | None]:
    """(config.json's content, the run's config with `request.episodes`, its scenario, its chunk_steps)."""
    flag = "--restart" if request.restart else "--resume"
    run_dir = Path(request.restart or request.resume)
    cfg_file = run_dir / "config.json"
    saved, config, scenario = _read_run(run_dir, cfg_file, flag)
    conflicts = _resume_conflicts(request, config, scenario)
    if conflicts:
        raise ValueError(
            f"{flag} {run_dir} {'continues' if flag == '--resume' else 'starts again'} the run with its own "
            f"settings; refusing {', '.join(conflicts)} (only --episodes N, to extend it, may be given)"
        )
    fp = saved.get("fingerprint") or {}
    for key, now in (("package_version", __version__),):
        if fp.get(key) and fp[key] != now:
            warnings.warn(
                f"{run_dir} was started with parafoil-rl {fp[key]}, this is {now}: the resumed run may not match "
                "an unbroken one bit for bit",
                stacklevel=3,
            )
    if request.episodes is not None:
        config = agents.config_from_dict({**config.to_dict(), "episodes": request.episodes}, str(cfg_file))
    chunk = saved.get("chunk_steps")
    return saved, config, scenario, chunk if isinstance(chunk, int) and 1 <= chunk <= 1_000_000 else None


def resume_options(options: RunOptions, saved_chunk: int | None) -> RunOptions:
    """`options` for a resume: resume=True, and the run's own chunk_steps unless another was given."""
    if options.chunk_steps == CHUNK_STEPS:  # not given: the run's own
        options = dataclasses.replace(options, chunk_steps=saved_chunk or CHUNK_STEPS)
    return dataclasses.replace(options, resume=True)


def restart_options(options: RunOptions, saved_chunk: int | None, saved_keep_buffer: bool) -> RunOptions:
    """`options` for a run started again from scratch: the run's own chunk_steps unless another
    was given, and its --keep-buffer."""
    if options.chunk_steps == CHUNK_STEPS:
        options = dataclasses.replace(options, chunk_steps=saved_chunk or CHUNK_STEPS)
    return dataclasses.replace(options, resume=False, keep_buffer=options.keep_buffer or saved_keep_buffer)


def _read_run(run_dir: Path, cfg_file: Path, flag: str = "--resume") -> tuple[dict, agents.AgentConfig, Scenario]:
    """(config.json's content, the run's config, its scenario) of a run folder. The stored
    scenario must match the run's fingerprint (an edited copy is refused)."""
    if not cfg_file.is_file():
        raise ValueError(f"{flag} {run_dir}: no config.json there (is it a run folder?)")
    try:
        saved = json.loads(cfg_file.read_text(encoding="utf-8"))
        config = agents.config_from_dict(saved["config"], str(cfg_file))
        stored = saved["scenario"]
        if not isinstance(stored, dict):
            raise TypeError("'scenario' is not a table")
        source, name = stored.get("source", ""), stored["name"]
        fp = saved.get("fingerprint") or {}
        wanted = fp.get("scenario_sha256") if isinstance(fp, dict) else None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"{flag} {run_dir}: {cfg_file} is not a run config ({exc})") from None
    except RecursionError:
        raise ValueError(f"{flag} {run_dir}: {cfg_file} is not a run config (nested too deeply)") from None
    if "area" in stored:  # the run keeps its scenario by content: resume works from any directory
        if wanted and scenario_sha256(stored) != wanted:
            raise ValueError(
                f"{flag} {run_dir}: the run's own scenario '{name}' in {cfg_file} does not match the run's "
                "fingerprint (edited since the run started?); refusing to train on a scenario the run did not "
                "start with"
            )
        scenario = scenario_from_dict(stored, f"{cfg_file}:scenario")
        _warn_if_source_changed(source, scenario, cfg_file)
    else:  # a run folder from before scenarios were stored by content
        scenario = load_scenario(source) if Path(source).is_file() else load_scenario(name)
        scenario = with_reward_kind(scenario, stored.get("reward", {}).get("kind", "paper"))
        if wanted and run_fingerprint(config, scenario)["scenario_sha256"] != wanted:
            warnings.warn(
                f"scenario {source or name} differs from the one {run_dir} started with (its fingerprint in "
                f"{cfg_file}); the run does not hold its own copy, so it goes on with this one",
                stacklevel=4,
            )
    return saved, config, scenario


def _warn_if_source_changed(source: str, scenario: Scenario, cfg_file: Path) -> None:
    """Warn when the file the run's scenario came from no longer says the same (the run's copy is used)."""
    if not source or not Path(source).is_file():
        return
    try:
        on_disk = load_scenario(source)
    except ValueError:
        on_disk = None
    if on_disk is None or not same_scenario(on_disk, scenario, with_reward=True):
        warnings.warn(
            f"scenario file {source} changed since the run started; going on with the run's own copy "
            f"(the scenario stored in {cfg_file})",
            stacklevel=5,
        )


def _resume_conflicts(request: TrainRequest, config: agents.AgentConfig, scenario: Scenario) -> list[str]:
    """The settings of `request` that would change the run (by flag)."""
    conflicts = []
    if request.algo is not None and request.algo != config.algo:
        conflicts.append(f"--algo {request.algo} (the run is {config.algo})")
    if request.seed is not None and request.seed != config.seed:
        conflicts.append(f"--seed {request.seed} (the run's is {config.seed})")
    for flag, value in (("--seeds", request.seeds), ("--config", request.config), ("--out", request.out)):
        if value:
            conflicts.append(flag)
    if request.overrides:
        conflicts.append("--set " + " ".join(request.overrides))
    if request.disturbance is not None and request.disturbance != config.disturbance:
        conflicts.append(f"--disturbance {request.disturbance} (the run's is {config.disturbance or 'none'})")
    levels = (config.disturbance_level_min, config.disturbance_level_max)
    if request.disturbance_levels is not None and tuple(request.disturbance_levels) != levels:
        conflicts.append(
            "--disturbance-levels {:g} {:g} (the run's are {:g} {:g})".format(*request.disturbance_levels, *levels)
        )
    if request.reward is not None and request.reward != scenario.reward.kind:
        conflicts.append(f"--reward {request.reward} (the run's is {scenario.reward.kind})")
    if request.scenario is not None:
        try:
            wanted = load_scenario(request.scenario)
        except ValueError:
            wanted = None
        if wanted is None or not same_scenario(wanted, scenario):
            conflicts.append(f"--scenario {request.scenario} (the run's is its own copy of '{scenario.name}')")
    return conflicts


def with_reward_kind(scenario: Scenario, kind: str | None) -> Scenario:
    """`scenario` with its [reward] kind set to `kind` (None: unchanged), and the kind's default
    `wind_aware` (True for precision, False for paper)."""
    if kind is None or kind == scenario.reward.kind:
        return scenario
    table = {k: v for k, v in dataclasses.asdict(scenario.reward).items() if k != "wind_aware"}
    return scenario.replace(reward={**table, "kind": kind})
