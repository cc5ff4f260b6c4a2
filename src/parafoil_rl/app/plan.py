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
import math
from pathlib import Path

from parafoil_rl.experiments.flights import (
    _short,
    check_start,
    load_for,
    plan_mpc,
    plan_ocp,
    plan_policy,
    result_dict,
    write_outputs,
)
from parafoil_rl.experiments.paper_cases import heading_toward
from parafoil_rl.policy.store import (
    default_planner_name,
)
from parafoil_rl.sim.disturbance import load_disturbance
from parafoil_rl.sim.scenario import load_scenario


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
