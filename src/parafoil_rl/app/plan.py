"""Plan one flight from a start, with a trained policy (default) or the optimal-control planner.

    parafoil-rl plan --scenario env1 --start 150 150 --heading 45
    parafoil-rl plan --scenario env2 --start 198 432 --heading 0 --model runs/itd3-env2/seed_0 --out out/
    parafoil-rl plan --scenario env1 --start 150 150 --heading 45 --planner ocp

The heading is in degrees, counter-clockwise from the +x axis (0 = east, 90 = north); without
--heading the flight starts heading toward the target (the rule the paper's case figures use
here). The default model is the shipped ITD3 planner of the scenario (itd3-SCENARIO).

It prints the landing point, the landing error, the outcome and the time taken, and writes
into --out (default ./plan-out): trajectory.csv and trajectory.json (rows t, x, y, z, heading,
action: t in s, positions in m, heading in degrees CCW from +x in [0, 360), action the
normalised turn command in [-1, 1] flown from that row's state, empty/null on the landing row),
and plan.png (path, 3-D path, control input, yaw). The JSON also holds landing_point,
landing_error_m, outcome, plan_time_s (wall), cpu_time_s and what was timed. Files are replaced only once all three
are written; on any error nothing is written. --animate FILE.gif (or .mp4 with ffmpeg) and
--html FILE.html also write a replay of the flight (app/replay.py).

Time taken (plan_time_s): for a policy, the wall time of one full-trajectory rollout (every
decision until landing) after a JIT warm-up call, the compile time reported separately; for the
OCP, the solver's guess + IPOPT solve (plus its one-off symbolic build on the first plan).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import shutil
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np

from parafoil_rl.evaluation import rollout
from parafoil_rl.experiments.paper_cases import Flight, flights_from_rollout, heading_toward
from parafoil_rl.policy.store import (
    default_planner_name,
    flight_params,
    load_planner,
    outside_ranges,
    scenario_mismatch,
)
from parafoil_rl.sim import env
from parafoil_rl.sim.disturbance import load_disturbance
from parafoil_rl.sim.scenario import Scenario, load_scenario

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
    """load_planner, refusing (unless any_scenario) a policy trained on a scenario of other content."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner = load_planner(model, scenario)
    problem = scenario_mismatch(planner.manifest, scenario, model)
    if problem and not any_scenario:
        raise ValueError(f"{problem} (pass --any-scenario to fly it anyway)")
    for line in outside_ranges(planner.manifest, scenario):  # a generalist off its training ranges
        warnings.warn(line, stacklevel=2)
    return planner


def plan_policy(
    planner, scenario: Scenario, start, use_shield: bool = False, disturbance=None, seed: int = 0
) -> tuple[Flight, dict[str, Any]]:
    """Fly `planner` from `start` = (x, y, heading_rad), through the safety shield with
    `use_shield`, under `disturbance` (drawn from `seed`); returns the flight and its timings."""
    params = env.with_disturbance(flight_params(planner, scenario), disturbance)
    keys = None if params.disturbance is None else env.disturbance_keys(jax.random.PRNGKey(seed), 1)
    starts = np.asarray([start], np.float32)

    def fly():
        return rollout.fly(planner.apply, planner.params, params, starts, shield=use_shield, disturbance_keys=keys)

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
        "timed": f"one full-trajectory rollout of the policy{' with the safety shield' if use_shield else ''} "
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
    scenario: Scenario, start, disturbance=None, seed: int = 0, replan_every: int | None = None
) -> tuple[Flight, dict[str, Any]]:
    """Fly the OCP replanned every `replan_every` s (None: one plan, open loop) under `disturbance`."""
    from parafoil_rl.planners import mpc

    params = env.make_params(scenario, disturbance)
    key = None if params.disturbance is None else env.disturbance_keys(jax.random.PRNGKey(seed), 1)[0]
    t0 = time.perf_counter()
    f = mpc.fly(params, start, key, replan_every)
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


def write_outputs(out_dir: str | Path, flight: Flight, result: dict, scenario: Scenario, title: str) -> list[Path]:
    """Write trajectory.csv, trajectory.json and plan.png into out_dir; all three or none."""
    from parafoil_rl.experiments.plots import plot_case

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".plan-", dir=out))
    names = ("trajectory.csv", "trajectory.json", "plan.png")
    try:
        (tmp / names[0]).write_text(trajectory_csv(flight))
        (tmp / names[1]).write_text(json.dumps(result, indent=1, allow_nan=False))
        plot_case(flight, scenario, tmp / names[2], title=title, labels=[_short(result["model"])])
        for n in names:
            os.replace(tmp / n, out / n)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in names]


def _short(model: str) -> str:
    """A shipped name as it is; a path as its last two parts (for titles and legends)."""
    parts = Path(model).parts
    return model if len(parts) <= 2 else str(Path(*parts[-2:]))


def configure_cli(p) -> None:
    p.add_argument("--scenario", default="env1", help="scenario name or TOML path (default env1)")
    p.add_argument("--start", nargs=2, type=float, required=True, metavar=("X", "Y"), help="start position (m)")
    p.add_argument(
        "--heading",
        type=float,
        default=None,
        help="start heading in degrees, counter-clockwise from the +x axis (default: toward the target)",
    )
    p.add_argument(
        "--model",
        help="policy: a shipped name (itd3-env1), a run folder or a policy.npz/json "
        "(default: the shipped itd3-SCENARIO)",
    )
    p.add_argument(
        "--planner",
        choices=("policy", "ocp", "mpc"),
        default="policy",
        help="policy: the trained policy (default); ocp: optimal control (CasADi/IPOPT), one plan; mpc: the OCP "
        "replanned every --replan-every s from the estimated state and wind",
    )
    p.add_argument(
        "--disturbance",
        metavar="NAME_OR_PATH",
        help="fly under wind and vehicle errors the planner does not know: calm, moderate, strong or a TOML file "
        "(docs/robustness.md); the draw comes from --seed. The shield is off under a disturbance",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the disturbance draw (default 0)")
    p.add_argument("--replan-every", type=int, default=None, metavar="S", help="with --planner mpc (default 2 s)")
    p.add_argument(
        "--ocp-guess",
        choices=("geometric", "policy"),
        default="geometric",
        help="initial guess of the OCP (policy: the --model policy's rollout)",
    )
    p.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="fly the policy through the safety shield (default: on for --planner policy; not available with ocp)",
    )
    p.add_argument("--any-scenario", action="store_true", help="fly a policy trained on another scenario")
    p.add_argument("--out", default="plan-out", help="output folder (default ./plan-out)")
    p.add_argument(
        "--animate",
        metavar="FILE",
        help="also write an animation of the flight: .gif, or .mp4 where ffmpeg exists (path, heading arrow, "
        "altitude and time, control input)",
    )
    p.add_argument(
        "--html",
        metavar="FILE",
        help="also write a self-contained interactive view (.html, works offline): time slider, zones, wind, "
        "values per step on hover",
    )


def run_cli(args) -> int:
    from parafoil_rl.experiments import flight_view as replay

    if args.animate:
        replay.check_animation_path(args.animate)
    if args.html and Path(args.html).suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--html {args.html}: the file must end in .html")
    if args.shield and args.planner != "policy":
        raise ValueError("--shield works with --planner policy only (the OCP flies an open-loop plan); drop --shield")
    if args.shield and args.disturbance:
        raise ValueError("--shield with --disturbance: not supported (the shield would read the hidden truth)")
    if not 0 <= args.seed <= 2**32 - 1:
        raise ValueError(f"--seed must lie in 0..{2**32 - 1}, got {args.seed}")
    if args.replan_every is not None and not 1 <= args.replan_every <= 1000:
        raise ValueError(f"--replan-every must lie in 1..1000 seconds, got {args.replan_every}")
    disturbance = load_disturbance(args.disturbance)  # a bad file fails before any flight
    use_shield = args.planner == "policy" and args.shield is not False and disturbance.is_calm
    scenario = load_scenario(args.scenario)
    x, y = args.start
    check_start(scenario, x, y, 0.0 if args.heading is None else args.heading)
    heading = heading_toward(x, y, scenario.target) if args.heading is None else args.heading
    check_start(scenario, x, y, heading)
    heading = heading % 360.0
    start = (x, y, math.radians(heading))
    planner = None
    model = args.model or default_planner_name(scenario)
    if args.planner == "policy" or args.ocp_guess == "policy":
        planner = load_for(model, scenario, args.any_scenario)
    if args.planner == "policy":
        flight, timing = plan_policy(planner, scenario, start, use_shield, disturbance, args.seed)
        label, source = _short(model) + (" + shield" if use_shield else ""), planner.source
    elif args.planner == "mpc" or not disturbance.is_calm:  # under a disturbance the OCP plan is flown in it
        from parafoil_rl.planners import mpc

        every = (args.replan_every or mpc.REPLAN_EVERY) if args.planner == "mpc" else None
        flight, timing = plan_mpc(scenario, start, disturbance, args.seed, every)
        label, source = (
            args.planner,
            f"parafoil_rl.planners.mpc (replan every {every} s)" if every else "ocp, open loop",
        )
    else:
        flight, timing = plan_ocp(scenario, start, args.ocp_guess, planner)
        label, source = "ocp", f"parafoil_rl.planners.ocp (guess: {timing.get('guess')})"
    result = result_dict(
        flight, scenario, model if args.planner == "policy" else args.planner, args.planner, heading, timing, source
    )
    result["disturbance"] = {"name": disturbance.name, "source": disturbance.source, "seed": args.seed}
    how = "" if args.heading is not None else " (toward the target)"
    where = "" if disturbance.is_calm else f", disturbance {disturbance.name} (seed {args.seed})"
    title = f"{scenario.name}: start ({x:g}, {y:g}), heading {heading:g}°{how}, planner {label}{where}"
    paths = write_outputs(args.out, flight, result, scenario, title)
    flight.label = label
    if args.animate:
        paths.append(replay.animate([flight], scenario, args.animate))
    if args.html:
        paths.append(replay.write_html([flight], scenario, args.html, title=title))

    lx, ly = flight.landing_point
    err = "-" if not math.isfinite(flight.landing_error) else f"{flight.landing_error:.2f} m"
    print(title)
    print(f"  outcome        {flight.outcome}")
    print(f"  landing point  ({lx:.2f}, {ly:.2f}) m   target ({scenario.target[0]:g}, {scenario.target[1]:g})")
    print(
        f"  landing error  {err}"
        + (
            ""
            if flight.landed
            else f" (did not land; {math.hypot(lx - scenario.target[0], ly - scenario.target[1]):.1f} m from the target where it ended)"
        )
    )
    print(f"  flight time    {flight.t[-1]:.1f} s, {len(flight.t) - 1} decisions")
    if use_shield:
        print(f"  shield         on, overrode {timing['shield_overrides']} of {len(flight.t) - 1} decisions")
    pt = timing["plan_time_s"]
    extra = ""
    if "compile_time_s" in timing:
        extra = f"; JIT compile {timing['compile_time_s']:.2f} s not counted"
    elif timing.get("build_time_s"):
        extra = f"; includes {timing['build_time_s']:.2f} s solver build"
    cpu = timing.get("cpu_time_s")
    cpu = f", {cpu * 1e3:.2f} ms CPU" if isinstance(cpu, float) else ""
    print(f"  plan time      {pt * 1e3:.2f} ms wall{cpu} ({timing['timed'].split(';')[0]}{extra})")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
