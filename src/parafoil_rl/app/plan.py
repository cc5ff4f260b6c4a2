"""Plan one flight from a start, with a trained policy (default) or the optimal-control planner.

    parafoil-rl plan --scenario env1 --start 150 150 --heading 45
    parafoil-rl plan --scenario env2 --start 198 432 --heading 0 --model runs/itd3-env2/seed_0 --out out/
    parafoil-rl plan --scenario env1 --start 150 150 --heading 45 --model ocp
    parafoil-rl plan --scenario env1 --start 150 150 --heading 45 --plant 6dof --no-shield

The heading is in degrees, counter-clockwise from the +x axis (0 = east, 90 = north); without
--heading the flight starts heading toward the target (the rule the paper's case figures use
here). The default model is the shipped ITD3 specialist of the scenario (itd3-SCENARIO) when
one was trained on the scenario's content, else the generalist itd3-general, with a note saying
so. A specialist flown on another layout flies with a warning (--any-scenario: none).

It prints the landing point, the landing error, the outcome and the time taken, and writes
into --out (default ./plan-out): trajectory.csv and trajectory.json (rows t, x, y, z, heading,
action: t in s, positions in m, heading in degrees CCW from +x in [0, 360), action the
normalised turn command in [-1, 1] flown from that row's state, empty/null on the landing row),
and plan.png (path, 3-D path, control input, yaw). The JSON also holds landing_point,
landing_error_m, outcome, plan_time_s (wall), cpu_time_s and what was timed. Files are replaced only once all three
are written; on any error nothing is written. --animate FILE.gif (or .mp4 with ffmpeg) and
--html FILE.html also write a replay of the flight (experiments/flight_view.py).

--plant 6dof flies the policy on the 6-DOF parafoil-payload plant (docs/plant.md) instead of the
4-DOF model; trajectory.json records `plant`. It flies without the shield (it predicts with
the 4-DOF model): --plant 6dof --shield is refused, and without --shield / --no-shield the shield
is turned off with a warning. --model ocp flies its one plan open loop there, --model mpc
replans from the plant's state.

Time taken (plan_time_s): for a policy, the wall time of one full-trajectory rollout (every
decision until landing) after a JIT warm-up call, the compile time reported separately; for the
OCP, the solver's guess + IPOPT solve (plus its one-off symbolic build on the first plan).
"""

from __future__ import annotations

import argparse
import importlib
import math
import threading
from pathlib import Path

from parafoil_rl.app import grammar
from parafoil_rl.evaluation.plant_rollout import PLANTS
from parafoil_rl.experiments.flights import check_output_folder, plan_flight, write_outputs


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
        help="the planner: a shipped name (itd3-env1), a run folder or a policy.npz/json; ocp: optimal control "
        "(CasADi/IPOPT), one plan; mpc: the OCP replanned every --replan-every s from the estimated state and wind "
        "(default: the shipped itd3-SCENARIO, or the generalist on a scenario no specialist was trained for)",
    )
    grammar.deprecated(p, "--planner", "--model ocp / --model mpc", dest="planner", choices=("policy", "ocp", "mpc"))
    p.add_argument(
        "--disturbance",
        metavar="NAME_OR_PATH",
        help="fly under wind and vehicle errors the planner does not know: calm, moderate, strong or a TOML file "
        "(docs/robustness.md); the draw comes from --seed. The shield then plans on the estimate (docs/shield.md)",
    )
    grammar.add_seed(p, "the disturbance draw")
    p.add_argument("--replan-every", type=int, default=None, metavar="S", help="with --model mpc (default 2 s)")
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
        help="fly the policy through the safety shield (default: on for a trained policy; not available with ocp or mpc; "
        "with --plant 6dof refused, and off by default with a warning: it predicts with the 4-DOF model)",
    )
    p.add_argument(
        "--plant",
        choices=PLANTS,
        default="4dof",
        help="the model flown: 4dof, the kinematic model the planners train on (default), or 6dof, the 6-DOF "
        "parafoil-payload plant (docs/plant.md; a trained policy only, no shield)",
    )
    grammar.add_any_scenario(p)
    p.add_argument("--out", default="plan-out", help="output folder (default ./plan-out)")
    grammar.add_quiet(p)
    p.add_argument(
        "--animate",
        metavar="FILE",
        help="also write an animation of the flight: .gif, or .mp4 where ffmpeg exists (path, heading arrow, "
        "altitude and time, control input)",
    )
    p.add_argument(
        "--html",
        metavar="FILE",
        help="also write a self-contained interactive view (.html, works offline): the map with axes in metres, "
        "zones and wind, a time slider, values per step on hover, heading, control and altitude against time",
    )


def run_cli(args) -> int:
    from parafoil_rl.experiments import flight_view as replay

    if args.animate:
        replay.check_animation_path(args.animate)
    if args.html and Path(args.html).suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--html {args.html}: the file must end in .html")
    check_output_folder(args.out)  # before the flight: a read-only --out fails at once
    x, y = args.start
    stages = grammar.Stages(args.quiet, "plan")
    # matplotlib's import (0.6 s) on the other core, while this one loads and compiles the planner
    threading.Thread(target=importlib.import_module, args=("parafoil_rl.experiments.plots",), daemon=True).start()
    try:
        planned = plan_flight(
            args.scenario,
            x,
            y,
            args.heading,
            planner=getattr(args, "planner", None) or "policy",
            model=args.model,
            shield=args.shield,
            disturbance=args.disturbance,
            seed=args.seed,
            replan_every=args.replan_every,
            ocp_guess=args.ocp_guess,
            any_scenario=args.any_scenario,
            plant=args.plant,
            progress=stages,
        )
        flight, scenario, title = planned.flight, planned.scenario, planned.title
        stages("drawing the figure")
        paths = write_outputs(args.out, flight, planned.result, scenario, title)
        if args.animate:
            stages("drawing the animation")
            paths.append(replay.animate([flight], scenario, args.animate))
        if args.html:
            paths.append(replay.write_html([flight], scenario, args.html, title=title))
    finally:  # an error's one line starts on a clean line
        stages.done()

    _print_summary(planned)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _print_summary(planned) -> None:
    """What `plan` prints of a planned flight: outcome, landing, flight, shield and plan time."""
    flight, scenario, title, timing = planned.flight, planned.scenario, planned.title, planned.timing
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
    if planned.shield:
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
