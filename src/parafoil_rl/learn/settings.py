"""Training settings as the `train` command resolves them, for a Python user too: `--set`
overrides, a scenario's reward kind, the seed bound, and the settings of a run to resume.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path
from typing import Any

from parafoil_rl import __version__
from parafoil_rl.learn import agents
from parafoil_rl.sim.scenario import Scenario, load_scenario, same_scenario, scenario_from_dict

SEED_MAX = 2**32 - 1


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
