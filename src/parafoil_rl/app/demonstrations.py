"""OCP demonstrations for the replay buffer: fly the optimal-control planner from a run's own
training starts and store every transition as training would (learning guided by the OCP).

    parafoil-rl demonstrations --scenario env1 --starts 400 --seed 0 --out demos/env1
    parafoil-rl train --scenario env1 --set demonstrations=demos/env1 --out runs/itd3-demos
    parafoil-rl demonstrations --ranges default --count 200 --starts 3 --seed 11 --out demos/general
    parafoil-rl train --set scenario_ranges=default --set demonstrations=demos/general --out runs/general

Writes OUT.npz and OUT.json (no pickle; the manifest records the scenario, the reward and the
start distribution, so a run on another scenario refuses the file). One OCP solve per flight,
about 0.2-1 s of CPU each. `python -m parafoil_rl.learn.demonstrations` runs this command too.
"""

from __future__ import annotations

import sys

from parafoil_rl.app import grammar


def configure_cli(p) -> None:
    p.add_argument("--scenario", default="env1", help="scenario name or TOML path (default env1)")
    p.add_argument("--algo", default="itd3", help="the config whose training starts are used (default itd3)")
    p.add_argument(
        "--starts",
        type=int,
        default=400,
        help="training starts flown by the OCP (default 400; per scenario with --ranges)",
    )
    p.add_argument(
        "--ranges",
        default="",
        help="a ranges TOML file, or 'default' (the shipped ranges): draw --count scenarios from it, for a "
        "run with scenario_ranges; --scenario then gives only the vehicle and the reward (default: off)",
    )
    p.add_argument("--count", type=int, default=100, help="how many scenarios --ranges draws (default 100)")
    grammar.deprecated(p, "--flights", "--starts", dest="starts", type=int)
    grammar.add_seed(p, "the starts")
    p.add_argument(
        "--margin", type=float, default=0.05, help="the OCP's extra clearance from zones and edges, m (default 0.05)"
    )
    p.add_argument("--out", required=True, help="output stem: writes OUT.npz and OUT.json")
    grammar.add_quiet(p)


def run_cli(args) -> int:
    from parafoil_rl.learn import agents
    from parafoil_rl.learn.demonstrations import make, save
    from parafoil_rl.sim.scenario import load_scenario

    if args.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {args.starts}")
    if not 0.0 <= args.margin <= 50.0:
        raise ValueError(f"--margin must lie in [0, 50] m, got {args.margin}")
    scenario = load_scenario(args.scenario)
    config = agents.load_config(args.algo)
    tty = grammar.show_progress(args.quiet)

    def progress(i, n):
        if tty:
            print(f"\r  OCP demonstrations {i}/{n}", end="" if i < n else "\n", file=sys.stderr, flush=True)

    if args.ranges:
        from parafoil_rl.learn.demonstrations import make_over_ranges
        from parafoil_rl.sim.sampler import load_ranges

        if args.count < 1:
            raise ValueError(f"--count must be >= 1, got {args.count}")
        ranges = load_ranges(args.ranges)
        demos, summary = make_over_ranges(
            scenario, config, ranges, args.count, args.starts, args.seed, progress, args.margin
        )
        path = save(args.out, demos, scenario, config, summary, ranges=ranges)
    else:
        demos, summary = make(scenario, config, args.starts, args.seed, progress, args.margin)
        path = save(args.out, demos, scenario, config, summary)
    print(f"wrote {path} and its .npz: {summary}")
    return 0
