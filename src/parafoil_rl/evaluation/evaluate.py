"""Score policies on random starts: the paper's table row, with 95% bootstrap CIs.

The Python API behind the `evaluate` command (app/evaluate.py, whose help describes the
procedure; docs/python-api.md shows it in use):

    evaluate(policy, scenario="env1", tests=1000, seed=123, shield=None, disturbance=None, plant="4dof") -> Evaluation
    compare([policy, ...], ...) -> list[Evaluation]      one row per entry, on the same tests

A policy is anything `policies.as_policy` takes: a trained planner (a shipped name, a run
folder, a policy file, a `TrainedPlanner`), a baseline (`guidance`, `ocp`, `mpc`), an ONNX
file, an SB3 model or a Python callable `obs -> action` on the batch ((N, 34) in, (N, 1) out).
Seeds of one planner are pooled into one row (a hierarchical bootstrap over models and tests,
metrics.aggregate) only when grouped: a run folder holding seed_N folders, or a list of them
given as one entry.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from parafoil_rl.evaluation import plant_rollout
from parafoil_rl.evaluation import trials as trials_module
from parafoil_rl.evaluation.policies import BASELINES, JaxPolicy, Policy, SolverPolicy, as_policy
from parafoil_rl.evaluation.result import Evaluation, from_tests
from parafoil_rl.evaluation.trials import (  # noqa: F401  (re-exported: the evaluation's draws)
    MAX_TESTS,
    TIMED_DECISIONS,
    Trials,
    draw_disturbance_keys,
    draw_test_starts,
    draw_trials,
    run_tests,
)
from parafoil_rl.policy.store import mismatch_allowed, resolve
from parafoil_rl.sim.scenario import Scenario, load_scenario

__all__ = ["BASELINES", "Evaluation", "compare", "evaluate"]


def evaluate(
    policy: Any,
    scenario: Scenario | str = "env1",
    tests: int = 1000,
    seed: int = 123,
    shield: bool | None = None,
    disturbance: Any = None,
    *,
    name: str | None = None,
    replan_every: int | None = None,
    points: bool = False,
    plant: str = "4dof",
) -> Evaluation:
    """Score one policy (or one group of seeds: a run folder, a list) on `tests` random starts.

    `scenario` is a Scenario, a shipped name or a TOML path; the starts are drawn from `seed`.
    `shield` (None: on) flies every decision through the safety shield (not `ocp` / `mpc`, which
    fly their solver's plan); `shield=False` flies the planner alone, as the paper's tables do.
    `plant` "6dof" flies the 6-DOF plant (docs/plant.md) instead of the 4-DOF model: every
    policy but `ocp` / `mpc`, without the shield (an explicit `shield=True` is refused, the
    default turned off with a warning: plant_rollout.shield_for).
    `disturbance` (a shipped name, a TOML path or a `Disturbance`) flies under wind and vehicle
    errors the policy does not know. `replan_every` sets the MPC's replanning period (s);
    `points` adds the landing points to `details["landing_points"]`. See `compare`."""
    entries = {name: policy} if name is not None else [policy]
    return compare(
        entries, scenario, tests, seed, shield, disturbance, replan_every=replan_every, points=points, plant=plant
    )[0]


def compare(
    policies: Sequence[Any] | Mapping[str, Any],
    scenario: Scenario | str = "env1",
    tests: int = 1000,
    seed: int = 123,
    shield: bool | None = None,
    disturbance: Any = None,
    *,
    replan_every: int | None = None,
    points: bool = False,
    plant: str = "4dof",
    any_scenario: bool = False,
    progress: bool = False,
) -> list[Evaluation]:
    """Score several policies on the same starts, labels and disturbance draws: one row each.

    `policies` is a list (each entry one row) or a mapping {row name: entry}. An entry is a
    policy, or a group of seeds of one planner pooled into one row: a list or tuple of them, or a
    run folder holding seed_N folders. Every policy is loaded before any flight, so a bad path
    fails at once. A specialist trained on another layout flies with a warning, which
    `any_scenario` silences. `progress` draws a bar over the rows on a terminal (stderr).
    The other arguments are `evaluate`'s."""
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if isinstance(policies, Mapping):
        entries = list(policies.items())
    elif not is_group(policies):
        entries = [(None, policies)]  # one policy given alone
    else:
        entries = [(None, p) for p in policies]
    if not entries:
        raise ValueError("policies: give at least one policy")
    use_shield = plant_rollout.shield_for(plant, shield)  # a bad --plant, or the shield on 6dof, fails first
    with mismatch_allowed(any_scenario):
        groups = [group_of(entry, scenario, name, replan_every) for name, entry in entries]
    trials = draw_trials(scenario, tests, seed, disturbance)
    bar = trials_module.progress(groups, "evaluate", enabled=progress)
    rows = []
    for label, members in bar:
        bar.set_postfix_str(f"flying {label}, {trials.tests} tests")  # a row can take a minute: say which
        rows.append(score(label, members, trials, use_shield, points, plant))
    return rows


def group_of(entry: Any, scenario: Scenario, name: str | None, replan_every=None) -> tuple[str, list[Policy]]:
    """(row name, the policies pooled into that row) for one entry of `compare`."""
    if is_group(entry):
        items = list(entry)
        if not items:
            raise ValueError("policies: an empty group")
    else:
        items = [entry]
    texts = [str(x) for x in items if isinstance(x, str | Path)]
    expanded = expand_models(texts) if len(texts) == len(items) else items
    alone = name if len(expanded) == 1 else None  # the name of the row is that of its one policy
    members = [as_policy(m, scenario, name=alone, replan_every=replan_every) for m in expanded]
    solvers = [m for m in members if isinstance(m, SolverPolicy)]
    if solvers and len(members) > 1:
        raise ValueError(f"--model {solvers[0].name}: a baseline is scored alone, not pooled with other models")
    if name is None:
        if len(members) == 1:
            name = members[0].name
        else:
            name = texts[0] if len(items) == 1 else f"{len(members)} models"  # a run folder, or a list
    return name, members


def is_group(x: Any) -> bool:
    """A list or a plain tuple of policies (a `TrainedPlanner` is a named tuple, and one policy)."""
    return isinstance(x, list) or type(x) is tuple


def score(
    label: str, members: list[Policy], trials: Trials, shield: bool, points: bool = False, plant: str = "4dof"
) -> Evaluation:
    """One row: every member flown on `trials` on `plant` (the first one's decisions timed), pooled."""
    flown = [
        trials_module.fly(p, trials, shield, trials_module.TIMED_DECISIONS if i == 0 else 0, plant)
        for i, p in enumerate(members)
    ]
    details = dict(flown[0]["details"])
    if points:
        details["landing_points"] = [f["landing_point"].tolist() for f in flown]
    head = {
        "name": label,
        "scenario": trials.scenario.name,
        "tests": trials.tests,
        "seed": trials.seed,
        "shield": bool(shield) and not isinstance(members[0], SolverPolicy),
        "disturbance": trials.disturbance_record(),
        "plant": plant,
        "models": tuple(source_of(p) for p in members),
    }
    return from_tests(head, flown, flown[0]["timing"], details)


def source_of(policy: Policy) -> str:
    """What a row's `models` names: a trained planner's policy file (its stem), else its name."""
    if isinstance(policy, JaxPolicy) and policy.planner is not None:
        return policy.planner.source
    return policy.name


def expand_models(models: list[str]) -> list[str]:
    """A run folder holding seed_N sub-folders stands for all its seeds. The same policy given
    twice (by any spelling of its path) counts once, with a warning: a repeat is not a new seed
    and would narrow the confidence intervals."""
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
    if model in BASELINES or model.endswith((".onnx", ".zip")):
        return model
    try:
        return str(resolve(model).resolve())
    except ValueError:  # not found: load_planner says so in its own words later
        return model
