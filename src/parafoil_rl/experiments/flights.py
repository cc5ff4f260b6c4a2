"""One flight from one start, planned by a trained policy, the OCP or the MPC: the library behind `parafoil-rl plan`
(and the demo's OCP case flights), with its outputs (trajectory CSV/JSON, figure)."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import shutil
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from parafoil_rl import files
from parafoil_rl.evaluation import plant_rollout
from parafoil_rl.experiments.paper_cases import Flight, flights_from_rollout, heading_toward
from parafoil_rl.policy.store import (
    default_planner_name,
    default_planner_note,
    flight_params,
    load_planner,
    mismatch_allowed,
)
from parafoil_rl.sim import env
from parafoil_rl.sim.disturbance import load_disturbance
from parafoil_rl.sim.scenario import Scenario, load_scenario

BASELINES = ("ocp", "mpc")  # the solver planners `plan` flies besides a trained policy
COLUMNS = ("t", "x", "y", "z", "heading", "action", "overridden")


UNITS = {
    "t": "s",
    "x": "m",
    "y": "m",
    "z": "m",
    "heading": "deg, counter-clockwise from +x, [0, 360)",
    "action": "normalised turn command in [-1, 1], flown from this row's state (null on the landing row)",
    "overridden": "1 where the safety shield replaced the planner's action at this row, else 0 (null on the landing row)",
}


def check_start(scenario: Scenario, x: float, y: float, heading_deg: float) -> None:
    """Raise ValueError (one line) unless (x, y, heading) is a start the simulator can fly."""
    for name, v in (("x", x), ("y", y), ("heading", heading_deg)):
        if not math.isfinite(v):
            raise ValueError(f"start {name} must be a finite number, got {v}")
    problem = scenario.start_problem(x, y)
    if problem:
        raise ValueError(problem)


def load_for(model: str, scenario: Scenario, any_scenario: bool = False):
    """load_planner: a policy trained on a scenario of other content flies with a warning, which
    `any_scenario` silences (a generalist off its training ranges always warns)."""
    with mismatch_allowed(any_scenario):
        return load_planner(model, scenario)


def plan_policy(
    planner, scenario: Scenario, start, use_shield: bool = False, disturbance=None, seed: int = 0, plant: str = "4dof"
) -> tuple[Flight, dict[str, Any]]:
    """Fly `planner` from `start` = (x, y, heading_rad) on `plant` ("4dof" or "6dof"), through
    the safety shield with `use_shield` (4dof only), under `disturbance` (drawn from `seed`);
    returns the flight and its timings."""
    params = env.with_disturbance(flight_params(planner, scenario), disturbance)
    keys = None if params.disturbance is None else env.disturbance_keys(jax.random.PRNGKey(seed), 1)
    starts = np.asarray([start], np.float32)

    def fly():
        return plant_rollout.fly_on(plant, planner.apply, planner.params, params, starts, use_shield, keys)

    t0 = time.perf_counter()
    jax.block_until_ready(fly())  # compile
    compile_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    result = jax.block_until_ready(fly())
    plan_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    flight = flights_from_rollout(result)[0]
    n = len(flight.t) - 1
    timing = {
        "plan_time_s": plan_s,
        "cpu_time_s": cpu_s,
        "compile_time_s": compile_s,
        "timed": f"one full-trajectory rollout of the policy{' with the safety shield' if use_shield else ''}"
        f"{' on the 6-DOF plant' if plant == '6dof' else ''} "
        f"({n} decisions until the end of the flight, batch of 1, jitted), after a JIT warm-up call; "
        "compile time reported separately",
        "shield": bool(use_shield),
        "shield_overrides": int(np.asarray(result.overridden).sum()),
    }
    return flight, timing


def plan_ocp(scenario: Scenario, start, guess: str = "geometric", planner=None) -> tuple[Flight, dict[str, Any]]:
    """Plan with the optimal-control planner (parafoil_rl.planners.ocp) and fly the plan in the simulator."""
    try:
        from parafoil_rl.planners import ocp
    except ImportError as exc:
        raise ValueError(f"OCP planner not available ({exc})") from None
    if not hasattr(ocp, "plan_cli_result"):
        raise ValueError("OCP planner not available (parafoil_rl.planners.ocp has no plan_cli_result)")
    policy_actions = None
    if guess == "policy":
        if planner is None:
            raise ValueError("--ocp-guess policy needs a policy (--model)")
        f, _ = plan_policy(planner, scenario, start)
        policy_actions = f.action[:-1]
    res = ocp.plan_cli_result(scenario, tuple(float(s) for s in start), guess=guess, policy_actions=policy_actions)
    flight = Flight.from_rows(
        res["trajectory"], res["outcome"], res["landing_point"], res["landing_error_m"], label="ocp", heading_unit="rad"
    )
    timing = {
        "plan_time_s": float(res["plan_time_s"]),
        "cpu_time_s": res.get("cpu_time_s"),
        "solve_time_s": res.get("solve_time_s"),
        "build_time_s": res.get("build_time_s"),
        "solver_status": res.get("solver_status"),
        "iterations": res.get("iterations"),
        "guess": res.get("guess"),
        "predicted_landing_error_m": res.get("predicted_landing_error_m"),
        "timed": "OCP initial guess + IPOPT solve (symbolic build included on the first plan of a scenario: "
        "build_time_s); the plan is then flown in the simulator (not timed)",
    }
    return flight, timing


def plan_mpc(
    scenario: Scenario, start, disturbance=None, seed: int = 0, replan_every: int | None = None, plant: str = "4dof"
) -> tuple[Flight, dict[str, Any]]:
    """Fly the OCP replanned every `replan_every` s (None: one plan, open loop) under `disturbance`
    on `plant` (mpc.fly)."""
    from parafoil_rl.planners import mpc

    params = env.make_params(scenario, disturbance)
    key = None if params.disturbance is None else env.disturbance_keys(jax.random.PRNGKey(seed), 1)[0]
    t0 = time.perf_counter()
    f = mpc.fly(params, start, key, replan_every, plant=plant)
    wall = time.perf_counter() - t0
    outcome = env.OUTCOMES[f.outcome]
    err = f.landing_error if outcome == "landed" else float("nan")
    label = "mpc" if replan_every else "ocp"
    flight = Flight.from_rows(f.trajectory, outcome, list(f.landing_point), err, label=label, heading_unit="rad")
    timing = {
        "plan_time_s": wall,
        "cpu_time_s": f.cpu_s,
        "build_time_s": f.build_s,
        "solves": f.solves,
        "failed_solves": f.failed_solves,
        "replan_every_s": replan_every,
        "timed": f"the whole flight: {f.solves} OCP solve(s) and the simulator steps between them; cpu_time_s counts "
        "the solves only",
    }
    return flight, timing


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def result_dict(
    flight: Flight,
    scenario: Scenario,
    model: str,
    planner_kind: str,
    heading_deg: float,
    timing: dict[str, Any],
    source: str = "",
) -> dict[str, Any]:
    rows = _rows(flight)
    return {
        "scenario": scenario.name,
        "planner": planner_kind,
        "model": model,
        "model_source": source,
        "start": [float(flight.x[0]), float(flight.y[0])],
        "heading_deg": float(heading_deg),
        "landing_point": [float(flight.landing_point[0]), float(flight.landing_point[1])],
        "landing_error_m": _num(flight.landing_error),
        "outcome": flight.outcome,
        "flight_time_s": float(flight.t[-1]),
        **{k: (_num(v) if isinstance(v, float) else v) for k, v in timing.items()},
        "columns": list(COLUMNS),
        "units": UNITS,
        "trajectory": [[_num(v) for v in r] for r in rows],
    }


def _rows(flight: Flight) -> list[list[float]]:
    """flight.rows() with the `overridden` column (1.0 / 0.0; NaN on the landing row)."""
    over = np.asarray(flight.extra.get("overridden", ()), bool)
    rows = flight.rows()
    for i, r in enumerate(rows):
        r.append(float("nan") if i == len(rows) - 1 else float(i < over.size and over[i]))
    return rows


def trajectory_csv(flight: Flight) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in _rows(flight):
        w.writerow(["" if not math.isfinite(v) else repr(round(v, 6)) for v in r])
    return buf.getvalue()


def check_output_folder(out_dir: str | Path) -> Path:
    """`out_dir` once it is (or can be made) a writable folder; refused before any flight, not
    after. Nothing is created here."""
    out = Path(out_dir)
    existing = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    if not existing.is_dir():
        where = "exists and is not a folder" if existing == out else f"cannot be created ({existing} is not a folder)"
        raise files.OutputError(f"--out {out}: {where}")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise files.OutputError(f"--out {out}: {existing} is not writable")
    return out


def write_outputs(out_dir: str | Path, flight: Flight, result: dict, scenario: Scenario, title: str) -> list[Path]:
    """Write trajectory.csv, trajectory.json and plan.png into out_dir; all three or none."""
    from parafoil_rl.experiments.plots import plot_case

    out = check_output_folder(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = files.temporary_folder(out, "plan")  # removes what a killed plan left
    names = ("trajectory.csv", "trajectory.json", "plan.png")
    try:
        (tmp / names[0]).write_text(trajectory_csv(flight))
        (tmp / names[1]).write_text(files.to_json(result, indent=1))
        plot_case(flight, scenario, tmp / names[2], title=title, labels=[short_model_name(result["model"])])
        for n in names:
            files.check_output_file(out / n, "--out")  # never replace a folder or device of that name
        for n in names:
            os.replace(tmp / n, out / n)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in names]


def short_model_name(model: str) -> str:
    """A shipped name as it is; a path as its last two parts (for titles and legends)."""
    parts = Path(model).parts
    return model if len(parts) <= 2 else str(Path(*parts[-2:]))


@dataclasses.dataclass
class PlannedFlight:
    """One planned flight: the flight, its JSON-ready result, a title and what flew it."""

    flight: Flight
    scenario: Scenario
    result: dict[str, Any]
    title: str
    label: str
    shield: bool
    timing: dict[str, Any]


def _checked_planner(planner: str, model: str | None, plant: str, shield: bool | None, replan_every):
    """(planner, model) of plan_flight's arguments (`model` ocp / mpc is that planner), refused
    in one line where they do not go together."""
    if model in BASELINES:  # --model ocp / mpc: the solver planners
        planner, model = model, None
    if planner not in ("policy", *BASELINES):
        raise ValueError(f"planner {planner!r}: expected policy, {' or '.join(BASELINES)}")
    plant_rollout.check_plant(plant)
    if shield and planner != "policy":
        raise ValueError(
            f"--shield works with a trained policy only (--model {planner} flies a solver's plan); drop --shield"
        )
    if replan_every is not None and not 1 <= replan_every <= 1000:
        raise ValueError(f"--replan-every must lie in 1..1000 seconds, got {replan_every}")
    return planner, model


def _start_heading(scenario: Scenario, x: float, y: float, heading_deg: float | None) -> float:
    """The start's heading in [0, 360) degrees (None: toward the target), the start checked."""
    check_start(scenario, x, y, 0.0 if heading_deg is None else heading_deg)
    heading = heading_toward(x, y, scenario.target) if heading_deg is None else heading_deg
    check_start(scenario, x, y, heading)
    return heading % 360.0


def plan_flight(
    scenario: Scenario | str,
    x: float,
    y: float,
    heading_deg: float | None = None,
    *,
    planner: str = "policy",
    model: str | None = None,
    shield: bool | None = None,
    disturbance=None,
    seed: int = 123,
    replan_every: int | None = None,
    ocp_guess: str = "geometric",
    any_scenario: bool = False,
    plant: str = "4dof",
    progress: Callable[[str], None] | None = None,
) -> PlannedFlight:
    """Plan one flight from (x, y) at `heading_deg` (degrees CCW from +x; None: toward the target),
    with `planner` "policy" (the trained `model`, default the shipped itd3-SCENARIO), "ocp" or "mpc".
    `shield` (default: on for a policy) flies the policy through the safety shield (under a
    disturbance, the robust one: it plans on the estimate). `plant` "6dof" flies the 6-DOF plant
    (docs/plant.md) without the shield (plant_rollout.shield_for: `shield=True` is refused, the
    default turned off with a warning); there the OCP's plan is flown open loop (mpc.fly).
    What `parafoil-rl plan` prints and writes. `model` "ocp" or "mpc" is the same as that `planner`.
    `progress(stage)` is told each stage as it begins (loading, flying, solving)."""
    say = progress or (lambda stage: None)
    planner, model = _checked_planner(planner, model, plant, shield, replan_every)
    disturbance = load_disturbance(disturbance)  # a bad file fails before any flight
    use_shield = planner == "policy" and plant_rollout.shield_for(plant, shield)  # disturbed: on the estimate
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    heading = _start_heading(scenario, x, y, heading_deg)
    start = (x, y, math.radians(heading))
    policy = None
    if model is None:
        model = default_planner_name(scenario)
        note = default_planner_note(scenario, model) if planner == "policy" else None
        if note:
            warnings.warn(note, stacklevel=2)
    if planner == "policy" or ocp_guess == "policy":
        say(f"loading {short_model_name(model)}")
        policy = load_for(model, scenario, any_scenario)
    if planner == "policy":
        say("flying (the first flight compiles the planner" + (" and the shield)" if use_shield else ")"))
        flight, timing = plan_policy(policy, scenario, start, use_shield, disturbance, seed, plant)
        label, source = short_model_name(model) + (" + shield" if use_shield else ""), policy.source
    elif planner == "mpc" or not disturbance.is_calm or plant == "6dof":  # the OCP's plan flown in it
        from parafoil_rl.planners import mpc

        every = (replan_every or mpc.REPLAN_EVERY) if planner == "mpc" else None
        say("solving and flying the OCP" + (f", replanned every {every} s" if every else ", open loop"))
        flight, timing = plan_mpc(scenario, start, disturbance, seed, every, plant)
        label, source = planner, f"parafoil_rl.planners.mpc (replan every {every} s)" if every else "ocp, open loop"
    else:
        say("solving the OCP (CasADi/IPOPT)")
        flight, timing = plan_ocp(scenario, start, ocp_guess, policy)
        label, source = "ocp", f"parafoil_rl.planners.ocp (guess: {timing.get('guess')})"
    result = result_dict(flight, scenario, model if planner == "policy" else planner, planner, heading, timing, source)
    result["disturbance"] = {"name": disturbance.name, "source": disturbance.source, "seed": seed}
    result["plant"] = plant
    how = "" if heading_deg is not None else " (toward the target)"
    where = "" if disturbance.is_calm else f", disturbance {disturbance.name} (seed {seed})"
    where += ", 6-DOF plant" if plant == "6dof" else ""
    title = f"{scenario.name}: start ({x:g}, {y:g}), heading {heading:g}°{how}, planner {label}{where}"
    flight.label = label
    return PlannedFlight(flight, scenario, result, title, label, use_shield, timing)
