"""Score trained planners on random starts: the paper's table row, with 95% bootstrap CIs.

A test is one flight from a random start (the start distribution of docs/model.md) with the deterministic policy.
Every model is flown from the same starts (drawn from `--seed`), each start is labelled
avoidable or unavoidable (feasibility.py), and several models (seeds) are aggregated with a
hierarchical bootstrap (metrics.aggregate).

    parafoil-rl evaluate --model itd3-env1 --scenario env1 --tests 1000 --seed 123
    parafoil-rl evaluate --model runs/itd3-env1/seed_0 runs/itd3-env1/seed_1 --json out.json
    parafoil-rl evaluate --model td3-env1 --shield --compare-shield   # with the safety shield, and without
    parafoil-rl evaluate --model itd3-env1 --disturbance moderate     # wind it does not know (docs/robustness.md)
    parafoil-rl evaluate --model mpc --disturbance moderate --tests 200   # a baseline: guidance, ocp or mpc

By default the planner flies unshielded (what the paper's tables measure); `--shield` flies
every decision through the safety shield (evaluation/shield.py). The result always has
`shield`, `shield_override_rate` (share of decisions the shield overrode) and
`decision_time_us` / `decision_time_p99_us` (median and 99th percentile CPU microseconds of
one compiled decision for one vehicle, shield included when on, over `TIMED_DECISIONS`
decisions drawn from the evaluated flights). `--compare-shield` also evaluates the other
setting on the same starts, under `with_shield` or `without_shield`.

With `--disturbance` every flight draws its own wind and vehicle error from a key derived from
`--seed`, so every planner evaluated with the same seed meets the same starts AND the same
disturbances. The planners see only the estimator's wind (sim/estimator.py). The result adds
`disturbance` (the resolved parameters; {} for calm) and `cep50_m` / `cep90_m`. The crash
labels (avoidable / unavoidable) are those of the nominal model.

Besides trained planners, `--model` takes three baselines, each evaluated alone:
`guidance` (planners/guidance.py), `ocp` (one optimal-control plan, flown open loop) and `mpc`
(the OCP replanned every `--replan-every` s from the estimated state and wind,
planners/mpc.py). For `ocp` and `mpc`, `decision_time_us` is the solver CPU time per decision
(amortized over the flight, symbolic solver builds excluded) and `build_time_s` the builds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jax
import numpy as np

from parafoil_rl.evaluation import metrics, rollout, shield
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.policy import checkpoint as ckpt
from parafoil_rl.policy.store import TrainedPlanner, default_planner_name, load_planner
from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, load_scenario

TIMED_DECISIONS = 200  # decisions timed per evaluation (batch of one each)
BASELINES = ("guidance", "ocp", "mpc")  # planners that are not trained models (evaluated alone)

MAX_TESTS = 1_000_000
_random_starts = jax.jit(rollout.random_starts, static_argnums=1)  # one compile, not one per op


def test_starts(params: env.EnvParams, tests: int, seed: int) -> np.ndarray:
    """The (tests, 3) starts of an evaluation: the same for every model given the seed."""
    return np.asarray(_random_starts(jax.random.PRNGKey(seed), tests, params))


def test_disturbance_keys(params: env.EnvParams, tests: int, seed: int):
    """The (tests, 2) disturbance keys of an evaluation (None without a disturbance): the same
    for every planner given the seed, and independent of the starts' draw."""
    if params.disturbance is None:
        return None
    return env.disturbance_keys(jax.random.PRNGKey(seed), tests)


def run_tests(
    planner: TrainedPlanner,
    params: env.EnvParams,
    starts: np.ndarray,
    labels: np.ndarray,
    use_shield: bool = False,
    timed: int = 0,
    seed: int = 123,
) -> dict[str, np.ndarray]:
    """Fly `planner` from every start; per-test arrays for metrics.summarize / aggregate, and
    `overrides` / `decisions` (counts) and, with `timed` > 0, `decision_us` (CPU µs of that many
    single decisions drawn from these flights)."""
    keys = test_disturbance_keys(params, len(starts), seed)
    result = rollout.to_numpy(
        rollout.fly(planner.apply, planner.params, params, starts, shield=use_shield, disturbance_keys=keys)
    )
    out = {
        "outcome": result.outcome,
        "landing_error": result.landing_error,
        "unavoidable": labels,
        "overrides": int(result.overridden.sum()),
        "decisions": int(result.alive.sum()),
        "landing_point": np.where((result.outcome == env.LANDED)[:, None], result.landing_point, np.nan),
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
    disturbance=None,
    replan_every: int | None = None,
    points: bool = False,
) -> dict[str, Any]:
    """Evaluate one or more models on the same starts; returns the JSON-ready result.

    `use_shield` flies them through the safety shield; `compare_shield` adds the other setting
    (same starts, same labels) under `with_shield` / `without_shield`. `disturbance` (a
    `Disturbance`, a shipped name or a path) flies every model under it (module docstring).
    A model named in BASELINES is a baseline planner, evaluated alone; `replan_every` sets the
    MPC's replanning period (s). `points=True` adds `landing_points`: per model, the (tests, 2)
    landing points (NaN where the flight did not land), for scatter plots."""
    if tests < 1:
        raise ValueError(f"--tests must be >= 1, got {tests}")
    dist = disturbance_model.load_disturbance(disturbance)
    params = env.make_params(scenario)
    starts = test_starts(params, tests, seed)
    labels = unavoidable(starts, params)
    baselines = [m for m in models if m in BASELINES]
    if baselines:
        if len(models) > 1:
            raise ValueError(
                f"--model {baselines[0]}: a baseline planner is evaluated alone, not with {len(models) - 1} more"
            )
        if use_shield or compare_shield:
            raise ValueError(f"--model {baselines[0]}: the shield applies to learned planners only")
        result = _evaluate_baseline(
            baselines[0], scenario, params, dist, starts, labels, tests, seed, replan_every, points
        )
    else:
        planners = [load_planner(m, scenario) for m in expand_models(models)]
        result = _evaluate_on(planners, scenario, dist, starts, labels, tests, seed, use_shield, points)
        if compare_shield:
            other = _evaluate_on(planners, scenario, dist, starts, labels, tests, seed, not use_shield)
            result["with_shield" if not use_shield else "without_shield"] = other
    return result


def _evaluate_baseline(
    name, scenario, params, dist, starts, labels, tests, seed, replan_every, points=False
) -> dict[str, Any]:
    """A baseline planner flown from every start, under the same disturbance draws as any model."""
    from parafoil_rl.planners import mpc
    from parafoil_rl.planners.guidance import guidance_policy

    flown = env.with_disturbance(params, dist)
    keys = test_disturbance_keys(flown, tests, seed)
    extra: dict[str, Any] = {}
    if name == "guidance":
        law = SimpleNamespace(apply=guidance_policy, params=None)  # flown like a trained planner
        r = run_tests(law, flown, starts, labels, timed=TIMED_DECISIONS, seed=seed)
        outcome, error, landing, times = r["outcome"], r["landing_error"], r["landing_point"], r["decision_us"]
        decision_us, p99 = float(np.median(times)), float(np.percentile(times, 99))
        extra = {"decision_time_note": f"median of {times.size} single decisions, batch of one"}
    else:
        every = None if name == "ocp" else (replan_every or mpc.REPLAN_EVERY)
        flights = []
        for i in _progress(range(tests), f"{name} flights"):
            flights.append(mpc.fly(flown, starts[i], None if keys is None else keys[i], every))
        outcome = np.array([f.outcome for f in flights])
        error = np.array([f.landing_error for f in flights])
        landing = np.array([f.landing_point if f.outcome == env.LANDED else (np.nan, np.nan) for f in flights])
        decisions = sum(f.decisions for f in flights)
        per_flight_us = np.array([1e6 * f.cpu_s / max(f.decisions, 1) for f in flights])
        decision_us = 1e6 * sum(f.cpu_s for f in flights) / max(decisions, 1)
        p99 = float(np.percentile(per_flight_us, 99))
        extra = {
            "replan_every_s": every,
            "solves": int(sum(f.solves for f in flights)),
            "failed_solves": int(sum(f.failed_solves for f in flights)),
            "build_time_s": float(sum(f.build_s for f in flights)),
            "decision_time_note": "solver CPU per decision, amortized over each flight; p99 over flights",
        }
    per = {"outcome": outcome, "landing_error": error, "unavoidable": labels}
    summary = metrics.summarize(**per)
    agg = metrics.aggregate([per])
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "tests": tests,
        "seed": seed,
        "models": [name],
        "planner": name,
        "per_model": [summary],
        "shield": False,
        "shield_override_rate": 0.0,
        "decision_time_us": decision_us,
        "decision_time_p99_us": p99,
        "disturbance": _disturbance_record(dist, flown),
        **extra,
    }
    if points:
        result["landing_points"] = [landing.tolist()]
    _add_aggregate(result, agg)
    return result


def _progress(it, desc: str):
    """A progress bar on a terminal, nothing in a pipe."""
    import sys

    from tqdm import tqdm

    return tqdm(it, desc=desc, disable=not sys.stderr.isatty(), leave=False)


def _disturbance_record(dist, params: env.EnvParams) -> dict[str, Any]:
    return {"name": dist.name, "source": dist.source, **disturbance_model.resolved(params.disturbance)}


def _add_aggregate(result: dict[str, Any], agg: dict) -> None:
    # Flat keys are the point estimates: the single model's value, or the mean over models.
    names = [k for k in metrics.ALL_METRICS if k != "tests"]
    result.update({k: agg[k]["mean"] for k in names})
    result["ci95"] = {k: [agg[k]["lo"], agg[k]["hi"]] for k in names}
    result["aggregate"] = {k: {"mean": agg[k]["mean"], "lo": agg[k]["lo"], "hi": agg[k]["hi"]} for k in names}


def _evaluate_on(planners, scenario, dist, starts, labels, tests, seed, use_shield, points=False) -> dict[str, Any]:
    flown = [env.with_disturbance(p.params_for(scenario), dist) for p in planners]
    per_model = [
        run_tests(p, q, starts, labels, use_shield, timed=TIMED_DECISIONS if i == 0 else 0, seed=seed)
        for i, (p, q) in enumerate(zip(planners, flown))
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
        "disturbance": _disturbance_record(dist, flown[0]),
    }
    if points:
        result["landing_points"] = [r["landing_point"].tolist() for r in per_model]
    _add_aggregate(result, metrics.aggregate([{k: r[k] for k in keys} for r in per_model]))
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
    p.add_argument(
        "--disturbance",
        default=None,
        metavar="NAME_OR_PATH",
        help="fly under wind and vehicle errors the planner does not know: calm, moderate, strong, or a TOML file "
        "(docs/robustness.md); every planner with the same --seed meets the same draws (default: none)",
    )
    p.add_argument(
        "--replan-every",
        type=int,
        default=None,
        metavar="S",
        help="with --model mpc: replan every S seconds (default: planners/mpc.REPLAN_EVERY)",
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
    if args.replan_every is not None and not 1 <= args.replan_every <= 1000:
        raise ValueError(f"--replan-every must lie in 1..1000 seconds, got {args.replan_every}")
    scenario = load_scenario(args.scenario)
    dist = disturbance_model.load_disturbance(args.disturbance)  # a bad file fails before any flight
    models = args.model or [default_planner_name(scenario)]
    result = evaluate(
        models, scenario, args.tests, args.seed, args.shield, args.compare_shield, dist, args.replan_every
    )
    label = models[0] if len(models) == 1 else f"{len(result['models'])} models"
    where = "" if args.disturbance is None else f", disturbance {dist.name}"
    print(f"{scenario.name}: {label}, {args.tests} tests (seed {args.seed}{where}), 95% bootstrap CIs")
    rows = [(label + (" + shield" if result["shield"] else ""), result["aggregate"])]
    for key in ("with_shield", "without_shield"):
        if key in result:
            rows.append((label + (" + shield" if key == "with_shield" else ""), result[key]["aggregate"]))
    print(metrics.format_table(rows))
    agg = result["aggregate"]
    print(f"CEP50 {metrics._fmt(agg['cep50_m'], False)}, CEP90 {metrics._fmt(agg['cep90_m'], False)} (landed flights)")
    if "planner" in result:  # a baseline
        print(f"one decision {result['decision_time_us']:.0f} µs CPU ({result['decision_time_note']})")
    for r in (
        [] if "planner" in result else [result] + [result[k] for k in ("with_shield", "without_shield") if k in result]
    ):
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
