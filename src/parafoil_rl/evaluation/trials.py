"""The tests of an evaluation and one policy flown on them.

`draw_trials` draws the random starts (from the seed), labels each avoidable or unavoidable
(feasibility.py) and fixes the disturbance; every policy scored on the same `Trials` meets the
same starts and, under a disturbance, the same wind and vehicle draws (keys derived from the
seed). `fly` flies one policy of any kind (policies.py) on them and returns its per-test arrays.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np

from parafoil_rl.evaluation import host_rollout, plant_rollout, rollout, shield
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.evaluation.policies import HostPolicy, JaxPolicy, Policy, SolverPolicy
from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario

TIMED_DECISIONS = 200  # decisions timed per evaluation (batch of one each)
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


@dataclass(frozen=True)
class Trials:
    """The tests every policy of a comparison flies: starts, their labels, the disturbance."""

    scenario: Scenario
    tests: int
    seed: int
    disturbance: disturbance_model.Disturbance
    starts: np.ndarray  # (tests, 3) x, y, heading_rad
    labels: np.ndarray  # (tests,) bool: no escape from the start (feasibility.unavoidable)

    def params_for(self, policy: Policy) -> env.EnvParams:
        """The EnvParams `policy` flies: its own observation settings, under the disturbance."""
        return env.with_disturbance(policy.flight_params(self.scenario), self.disturbance)

    def disturbance_record(self) -> dict[str, Any]:
        """The disturbance's name, source and resolved parameters ({} beyond the name for calm)."""
        dp = env.with_disturbance(env.make_params(self.scenario), self.disturbance).disturbance
        d = self.disturbance
        return {"name": d.name, "source": d.source, **disturbance_model.resolved(dp)}


def draw_trials(scenario: Scenario, tests: int, seed: int, disturbance=None) -> Trials:
    """`tests` starts drawn from `seed`, labelled, under `disturbance` (a Disturbance, a shipped
    name, a TOML path or None); refused before any work when the batch would not fit in memory."""
    if not 1 <= tests <= MAX_TESTS:
        raise ValueError(f"--tests must lie in 1..{MAX_TESTS}, got {tests}")
    dist = disturbance_model.load_disturbance(disturbance)
    params = env.make_params(scenario)
    rollout.check_batch(env.with_disturbance(params, dist), tests)
    starts = draw_test_starts(params, tests, seed)
    return Trials(scenario, tests, seed, dist, starts, np.asarray(unavoidable(starts, params)))


def scored(result: rollout.Rollout, labels) -> dict[str, Any]:
    """The per-test arrays of a numpy rollout for metrics.summarize / aggregate, the shield's
    `overrides` and `decisions` counts and the `landing_point`s (NaN where not landed)."""
    return {
        "outcome": result.outcome,
        "landing_error": result.landing_error,
        "unavoidable": labels,
        "overrides": int(result.overridden.sum()),
        "decisions": int(result.alive.sum()),
        "landing_point": np.where((result.outcome == env.LANDED)[:, None], result.landing_point, np.nan),
    }


def run_tests(planner, params, starts, labels, use_shield=False, timed=0, seed=123, plant="4dof") -> dict[str, Any]:
    """Fly a JAX `planner` (`.apply`, `.params`) from every start (`scored`'s arrays) on `plant`
    (plant_rollout.fly_on) and, with `timed` > 0, `decision_us`: CPU µs of that many single
    decisions drawn from these flights (the policy's decision: the plant's cost is not in it)."""
    keys = draw_disturbance_keys(params, len(starts), seed)
    compiled = None
    if timed and plant == "4dof" and len(starts):  # the timed program compiles beside the flights'
        one = env.state_at(*np.asarray(starts[0]), params, None if keys is None else keys[0])
        compiled = shield.compile_decision_in_background(planner.apply, planner.params, params, one, use_shield)
    result = rollout.to_numpy(
        plant_rollout.fly_on(plant, planner.apply, planner.params, params, starts, use_shield, keys)
    )
    out = scored(result, labels)
    if compiled is not None:
        compiled()
    if timed:
        states = shield.sample_decisions(result, timed, seed=0)
        out["decision_us"] = shield.decision_times_us(planner.apply, planner.params, params, states, use_shield)
    return out


def run_host_tests(policy: HostPolicy, params, starts, labels, use_shield=False, timed=0, seed=123, plant="4dof"):
    """`run_tests` for a host policy (host_rollout.fly_host): called from Python once per step."""
    keys = draw_disturbance_keys(params, len(starts), seed)
    result = host_rollout.fly_host(policy.actions, params, starts, use_shield, keys, plant)
    out = scored(result, labels)
    if timed:
        states = shield.sample_decisions(result, timed, seed=0)
        out["decision_us"] = host_rollout.decision_times_us(policy.act, params, states, use_shield)
    return out


def fly(policy: Policy, trials: Trials, use_shield: bool, timed: int = 0, plant: str = "4dof") -> dict[str, Any]:
    """`policy` flown on `trials` (a solver baseline never shielded) on `plant` ("4dof" or "6dof"):
    `scored`'s arrays, with `timed`, `timing` (decision_time_us, decision_time_p99_us,
    timed_decisions), and `details`."""
    plant_rollout.check_plant(plant)
    params = trials.params_for(policy)
    if isinstance(policy, SolverPolicy):
        return fly_solver(policy, trials, params, plant)
    if isinstance(policy, JaxPolicy):
        out = run_tests(policy, params, trials.starts, trials.labels, use_shield, timed, trials.seed, plant)
    else:
        out = run_host_tests(policy, params, trials.starts, trials.labels, use_shield, timed, trials.seed, plant)
    if timed:
        times = out.pop("decision_us")
        out["timing"] = {
            "decision_time_us": float(np.median(times)),
            "decision_time_p99_us": float(np.percentile(times, 99)),
            "timed_decisions": int(times.size),
        }
    out["details"] = {}
    return out


def fly_solver(policy: SolverPolicy, trials: Trials, params: env.EnvParams, plant: str = "4dof") -> dict[str, Any]:
    """`ocp` or `mpc` from every start, one flight at a time, under the trials' disturbance draws,
    on `plant` (mpc.fly)."""
    from parafoil_rl.planners import mpc

    every = None if policy.name == "ocp" else (policy.replan_every or mpc.REPLAN_EVERY)
    keys = draw_disturbance_keys(params, trials.tests, trials.seed)
    flights = [
        mpc.fly(params, trials.starts[i], None if keys is None else keys[i], every, plant=plant)
        for i in progress(range(trials.tests), f"{policy.name} flights")
    ]
    outcome = np.array([f.outcome for f in flights])
    landed = [f.landing_point if f.outcome == env.LANDED else (np.nan, np.nan) for f in flights]
    decisions = sum(f.decisions for f in flights)
    per_flight_us = np.array([1e6 * f.cpu_s / max(f.decisions, 1) for f in flights])
    timing = {
        "decision_time_us": 1e6 * sum(f.cpu_s for f in flights) / max(decisions, 1),
        "decision_time_p99_us": float(np.percentile(per_flight_us, 99)),
        "timed_decisions": int(decisions),
    }
    details = {
        "planner": policy.name,
        "replan_every_s": every,
        "solves": int(sum(f.solves for f in flights)),
        "failed_solves": int(sum(f.failed_solves for f in flights)),
        "build_time_s": float(sum(f.build_s for f in flights)),
        "decision_time_note": "solver CPU per decision, amortized over each flight; p99 over flights",
        "shield_note": "ocp and mpc fly their solver's plan: not shielded",
    }
    return {
        "outcome": outcome,
        "landing_error": np.array([f.landing_error for f in flights]),
        "unavoidable": trials.labels,
        "overrides": 0,
        "decisions": int(decisions),
        "landing_point": np.array(landed, dtype=np.float64).reshape(-1, 2),
        "timing": timing,
        "details": details,
    }


def progress(it, desc: str, enabled: bool = True):
    """A progress bar on a terminal (stderr) when `enabled`, nothing in a pipe."""
    from tqdm import tqdm

    return tqdm(it, desc=desc, disable=not (enabled and sys.stderr.isatty()), leave=False)
