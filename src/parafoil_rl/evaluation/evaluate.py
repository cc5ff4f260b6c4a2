"""Score trained planners on random starts: the paper's table row, with 95% bootstrap CIs.

A test is one flight from a random start (the start distribution of docs/model.md) with the deterministic policy.
Every model is flown from the same starts (drawn from `--seed`), each start is labelled
avoidable or unavoidable (feasibility.py), and several models (seeds) are aggregated with a
hierarchical bootstrap (metrics.aggregate).

    parafoil-rl evaluate --model itd3-env1 --scenario env1 --tests 1000 --seed 123
    parafoil-rl evaluate --model runs/itd3-env1/seed_0 runs/itd3-env1/seed_1 --json out.json
    parafoil-rl evaluate --model td3-env1 --shield --compare-shield   # with the safety shield, and without

By default the planner flies unshielded (what the paper's tables measure); `--shield` flies
every decision through the safety shield (evaluation/shield.py). The result always has
`shield`, `shield_override_rate` (share of decisions the shield overrode) and
`decision_time_us` / `decision_time_p99_us` (median and 99th percentile CPU microseconds of
one compiled decision for one vehicle, shield included when on, over `TIMED_DECISIONS`
decisions drawn from the evaluated flights). `--compare-shield` also evaluates the other
setting on the same starts, under `with_shield` or `without_shield`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any

import jax
import numpy as np

from parafoil_rl.evaluation import metrics, rollout, shield
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.learn import checkpoint as ckpt
from parafoil_rl.planners.trained import TrainedPlanner, default_planner_name, load_planner
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, load_scenario

TIMED_DECISIONS = 200  # decisions timed per evaluation (batch of one each)

MAX_TESTS = 1_000_000
_random_starts = jax.jit(rollout.random_starts, static_argnums=1)  # one compile, not one per op


def test_starts(params: env.EnvParams, tests: int, seed: int) -> np.ndarray:
    """The (tests, 3) starts of an evaluation: the same for every model given the seed."""
    return np.asarray(_random_starts(jax.random.PRNGKey(seed), tests, params))


def run_tests(
    planner: TrainedPlanner,
    params: env.EnvParams,
    starts: np.ndarray,
    labels: np.ndarray,
    use_shield: bool = False,
    timed: int = 0,
) -> dict[str, np.ndarray]:
    """Fly `planner` from every start; per-test arrays for metrics.summarize / aggregate, and
    `overrides` / `decisions` (counts) and, with `timed` > 0, `decision_us` (CPU µs of that many
    single decisions drawn from these flights)."""
    result = rollout.to_numpy(rollout.fly(planner.apply, planner.params, params, starts, shield=use_shield))
    out = {
        "outcome": result.outcome,
        "landing_error": result.landing_error,
        "unavoidable": labels,
        "overrides": int(result.overridden.sum()),
        "decisions": int(result.alive.sum()),
    }
    if timed:
        states = shield.sample_decisions(result, timed, seed=0)
        out["decision_us"] = shield.decision_times_us(planner.apply, planner.params, params, states, use_shield)
    return out


def expand_models(models: list[str]) -> list[str]:
    """A run folder holding seed_N sub-folders stands for all its seeds."""
    out = []
    for m in models:
        p = Path(m)
        seeds = sorted(p.glob("seed_*/policy.json")) if p.is_dir() and not (p / "policy.json").exists() else []
        out += [str(s.parent) for s in seeds] or [m]
    return out


def evaluate(
    models: list[str],
    scenario: Scenario,
    tests: int = 1000,
    seed: int = 123,
    use_shield: bool = False,
    compare_shield: bool = False,
) -> dict[str, Any]:
    """Evaluate one or more models on the same starts; returns the JSON-ready result.

    `use_shield` flies them through the safety shield; `compare_shield` adds the other setting
    (same starts, same labels) under `with_shield` / `without_shield`."""
    if tests < 1:
        raise ValueError(f"--tests must be >= 1, got {tests}")
    planners = [load_planner(m, scenario) for m in expand_models(models)]
    params = env.make_params(scenario)
    starts = test_starts(params, tests, seed)
    labels = unavoidable(starts, params)
    result = _evaluate_on(planners, scenario, params, starts, labels, tests, seed, use_shield)
    if compare_shield:
        other = _evaluate_on(planners, scenario, params, starts, labels, tests, seed, not use_shield)
        result["with_shield" if not use_shield else "without_shield"] = other
    return result


def _evaluate_on(planners, scenario, params, starts, labels, tests, seed, use_shield) -> dict[str, Any]:
    per_model = [
        run_tests(p, p.params_for(scenario), starts, labels, use_shield, timed=TIMED_DECISIONS if i == 0 else 0)
        for i, p in enumerate(planners)
    ]
    keys = ("outcome", "landing_error", "unavoidable")
    summaries = [metrics.summarize(**{k: r[k] for k in keys}) for r in per_model]
    for s, r in zip(summaries, per_model):
        s["shield_override_rate"] = r["overrides"] / max(r["decisions"], 1)
    times = per_model[0]["decision_us"]
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "tests": tests,
        "seed": seed,
        "models": [p.source for p in planners],
        "per_model": summaries,
        "shield": bool(use_shield),
        "shield_override_rate": float(np.mean([s["shield_override_rate"] for s in summaries])),
        "decision_time_us": float(np.median(times)),
        "decision_time_p99_us": float(np.percentile(times, 99)),
        "timed_decisions": int(times.size),
    }
    agg = metrics.aggregate([{k: r[k] for k in keys} for r in per_model])
    # Flat keys are the point estimates: the single model's value, or the mean over models.
    result.update({k: agg[k]["mean"] for k in metrics.METRICS if k != "tests"})
    result["ci95"] = {k: [agg[k]["lo"], agg[k]["hi"]] for k in metrics.METRICS if k != "tests"}
    result["aggregate"] = {
        k: {"mean": agg[k]["mean"], "lo": agg[k]["lo"], "hi": agg[k]["hi"]} for k in metrics.METRICS if k != "tests"
    }
    return result


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if math.isnan(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def configure_cli(p) -> None:
    p.add_argument(
        "--model",
        nargs="+",
        help="policy: a shipped name (itd3-env1), a run folder (all its "
        "seed_N), or a policy.npz/json; several are aggregated (default: shipped itd3-SCENARIO)",
    )
    p.add_argument("--scenario", default="env1", help="scenario name or TOML path (default env1)")
    p.add_argument("--tests", type=int, default=1000, help="random starts per model (default 1000)")
    p.add_argument("--seed", type=int, default=123, help="seed of the test starts (default 123)")
    p.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="fly through the safety shield (default: --no-shield, the planner alone, as the paper's tables)",
    )
    p.add_argument(
        "--compare-shield", action="store_true", help="also evaluate the other shield setting on the same starts"
    )
    p.add_argument("--json", help="also write the result to this JSON file")


def check_output_file(path: str | Path, flag: str) -> Path:
    """Refuse an output file path that cannot be written, before any work is done."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a folder; give a file name")
    parent = path.parent
    existing = next((p for p in (parent, *parent.parents) if p.exists()), Path("."))
    if not existing.is_dir():
        raise ValueError(f"{flag} {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"{flag} {path}: not writable")
    return path


def run_cli(args) -> int:
    if not 0 <= args.seed <= 2**32 - 1:
        raise ValueError(f"--seed must lie in 0..{2**32 - 1}, got {args.seed}")
    if not 1 <= args.tests <= MAX_TESTS:
        raise ValueError(f"--tests must lie in 1..{MAX_TESTS}, got {args.tests}")
    if args.json:
        check_output_file(args.json, "--json")
    scenario = load_scenario(args.scenario)
    models = args.model or [default_planner_name(scenario)]
    result = evaluate(models, scenario, args.tests, args.seed, args.shield, args.compare_shield)
    label = models[0] if len(models) == 1 else f"{len(result['models'])} models"
    print(f"{scenario.name}: {label}, {args.tests} tests (seed {args.seed}), 95% bootstrap CIs")
    rows = [(label + (" + shield" if result["shield"] else ""), result["aggregate"])]
    for key in ("with_shield", "without_shield"):
        if key in result:
            rows.append((label + (" + shield" if key == "with_shield" else ""), result[key]["aggregate"]))
    print(metrics.format_table(rows))
    for r in [result] + [result[k] for k in ("with_shield", "without_shield") if k in result]:
        print(
            f"shield {'on ' if r['shield'] else 'off'}: overrode {100 * r['shield_override_rate']:.2f}% of decisions; "
            f"one decision {r['decision_time_us']:.0f} µs CPU median, {r['decision_time_p99_us']:.0f} µs p99 "
            f"(batch of one, {r['timed_decisions']} decisions)"
        )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        ckpt.atomic_write(path, json.dumps(_clean(result), indent=2))  # NaN (no landing) -> null
        print(f"wrote {path}")
    return 0
