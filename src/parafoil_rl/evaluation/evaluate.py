"""Score planners on random starts: the paper's table row, with 95% bootstrap CIs.

The library behind the `evaluate` command (app/evaluate.py, whose help describes the procedure).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jax
import numpy as np

from parafoil_rl.evaluation import metrics, rollout, shield
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.policy.store import TrainedPlanner, load_planner, resolve
from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario

TIMED_DECISIONS = 200  # decisions timed per evaluation (batch of one each)
BASELINES = ("guidance", "ocp", "mpc")  # planners that are not trained models (evaluated alone)

MAX_TESTS = 1_000_000
_random_starts = jax.jit(rollout.random_starts, static_argnums=1)  # one compile, not one per op


def draw_test_starts(params: env.EnvParams, tests: int, seed: int) -> np.ndarray:
    """The (tests, 3) starts of an evaluation: the same for every model given the seed."""
    return np.asarray(_random_starts(jax.random.PRNGKey(seed), tests, params))


def draw_disturbance_keys(params: env.EnvParams, tests: int, seed: int):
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
    keys = draw_disturbance_keys(params, len(starts), seed)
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
    """A run folder holding seed_N sub-folders stands for all its seeds. The same policy given
    twice (by any spelling of its path) counts once, with a warning: a repeat is not a new seed
    and would narrow the confidence intervals."""
    import warnings

    out, seen = [], {}
    for m in models:
        p = Path(m)
        seeds = sorted(p.glob("seed_*/policy.json")) if p.is_dir() and not (p / "policy.json").exists() else []
        for one in [str(s.parent) for s in seeds] or [m]:
            key = _identity(one)
            if key in seen:
                warnings.warn(f"--model {one}: the same policy as {seen[key]}; counted once", stacklevel=2)
                continue
            seen[key] = one
            out.append(one)
    return out


def _identity(model: str) -> str:
    """One key per policy file, whatever the spelling (name, folder, stem, .json or .npz path)."""
    try:
        return str(resolve(model).resolve())
    except ValueError:  # not found: load_planner says so in its own words later
        return model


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
    rollout.check_batch(env.with_disturbance(params, dist), tests)
    starts = draw_test_starts(params, tests, seed)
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
    keys = draw_disturbance_keys(flown, tests, seed)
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
