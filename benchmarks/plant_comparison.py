"""Every shipped planner and the guidance law on the 4-DOF model and on the 6-DOF plant, from
the same starts (docs/plant.md, "Comparison").

    taskset -c 1 .venv/bin/python benchmarks/plant_comparison.py --tests 1000            # print
    taskset -c 1 .venv/bin/python benchmarks/plant_comparison.py --tests 1000 --write    # and docs/plant.md
    taskset -c 1 .venv/bin/python benchmarks/plant_comparison.py --tests 1000 --disturbance moderate --write

Three models per planner, calm (no disturbance; env2 keeps its steady scenario wind):

- `4-DOF`: the shipped scenario (airspeed 7.5 m/s, sink 3.7 m/s, 20 m minimum radius);
- `4-DOF @ plant trim`: the same with the plant's trimmed sink rate (3.95 m/s): the glide the
  plant flies, without its dynamics, to separate the two effects;
- `6-DOF`: the plant behind the yaw-rate tracker (sim/plant_env.py), the planner's observation
  built with the plant's trimmed sink rate.

With `--disturbance` (e.g. moderate) the 4-DOF model and the plant fly the same draws (the same
keys, evaluate.draw_disturbance_keys; sim/plant_env.py says how a draw maps onto the plant), and
the `@ plant trim` rows are left out. The crash labels (unavoidable, evaluation/feasibility.py)
are the calm 4-DOF model's, for the starts.

With `--mpc N` it flies only the MPC (planners/mpc.py, replanning every 2 s from the measured
state and the estimate) on the first N of those starts and draws, on the 4-DOF model and on the
plant, beside the scenario's ITD3 specialist on the same N flights, and writes that table
(`--write`: the `plant_comparison_mpc` block, or `plant_comparison_mpc_moderate`).
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import time
from pathlib import Path

import numpy as np
from _common import machine_line

from parafoil_rl.evaluation import metrics, plant_rollout, rollout
from parafoil_rl.evaluation.evaluate import draw_disturbance_keys, draw_test_starts
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.policy.store import load_planner, shipped_names
from parafoil_rl.sim import env, plant_env
from parafoil_rl.sim.scenario import load_scenario

DOC = Path(__file__).resolve().parents[1] / "docs" / "plant.md"


def planners_for(name: str):
    """(label, apply, params, EnvParams) for the shipped planners of scenario `name`, then guidance."""
    sc = load_scenario(name)
    out = []
    for shipped in shipped_names():
        if shipped.endswith(name) or shipped == "itd3-general":
            p = load_planner(shipped)
            out.append((shipped, p.apply, p.params, p.params_for(sc)))
    out.append(("guidance", guidance_policy, None, env.make_params(sc)))
    return out


def cells(apply, pparams, ep: env.EnvParams, starts, labels, disturbance=None, seed=0, keys=None):
    """The models' summaries for one planner (calm: three; under a disturbance: 4-DOF and 6-DOF);
    under a disturbance `keys` (default: evaluate's for these starts and `seed`) draw it."""
    plant = plant_env.make_params(ep, disturbance)
    if disturbance is None:
        at_trim = ep._replace(vehicle=plant.env.vehicle)
        keys = None
        models = [
            ("4-DOF", lambda: rollout.fly(apply, pparams, ep, starts)),
            ("4-DOF @ plant trim", lambda: rollout.fly(apply, pparams, at_trim, starts)),
        ]
    else:
        disturbed = env.with_disturbance(ep, disturbance)
        keys = draw_disturbance_keys(disturbed, len(starts), seed) if keys is None else keys
        models = [("4-DOF", lambda: rollout.fly(apply, pparams, disturbed, starts, disturbance_keys=keys))]
    models.append(("6-DOF", lambda: plant_rollout.fly_plant(apply, pparams, plant, starts, disturbance_keys=keys)))
    out = {}
    for model, flight in models:
        r = rollout.to_numpy(flight())
        out[model] = metrics.summarize(r.outcome, r.landing_error, labels)
    return out


def row(scenario, label, model, m) -> str:
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    num = lambda v: "–" if not np.isfinite(v) else f"{v:.2f}"  # noqa: E731
    return (
        f"| {scenario} | {label} | {model} | {pct(m['lr10'])} | {num(m['mean_landing_error_m'])} | "
        f"{num(m['cep50_m'])} | {num(m['cep90_m'])} | {pct(m['crash_rate'])} | {pct(m['avoidable_crash_rate'])} |"
    )


def table(tests: int, seed: int, disturbance=None) -> str:
    lines = [
        "| scenario | planner | model | LR10 % | mean error m | CEP50 m | CEP90 m | crashes % | avoidable crashes % |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in ("env1", "env2"):
        starts = draw_test_starts(env.make_params(name), tests, seed)
        labels = unavoidable(starts, env.make_params(name))
        for label, apply, pparams, ep in planners_for(name):
            t = time.perf_counter()
            for model, m in cells(apply, pparams, ep, starts, labels, disturbance, seed).items():
                lines.append(row(name, label, model, m))
            print(f"{name} {label}: {time.perf_counter() - t:.1f} s", flush=True)
    return "\n".join(lines)


def mpc_cells(ep: env.EnvParams, starts, labels, disturbance=None, keys=None):
    """The MPC's summaries on the 4-DOF model and on the plant, from `starts` (and their `keys`)."""
    from parafoil_rl.planners import mpc

    flown = ep if disturbance is None else env.with_disturbance(ep, disturbance)
    out, cpu, decisions = {}, 0.0, 0
    for model, plant in (("4-DOF", "4dof"), ("6-DOF", "6dof")):
        flights = [
            mpc.fly(flown, starts[i], None if keys is None else keys[i], plant=plant) for i in range(len(starts))
        ]
        cpu += sum(f.cpu_s for f in flights)
        decisions += sum(f.decisions for f in flights)
        err = np.array([f.landing_error for f in flights])
        out[model] = metrics.summarize(np.array([f.outcome for f in flights]), err, labels)
    return out, cpu / max(decisions, 1)


def mpc_table(n: int, tests: int, seed: int, disturbance=None) -> str:
    """The MPC and the ITD3 specialist on the first `n` of the table's `tests` starts per scenario."""
    lines = [
        "| scenario | planner | model | LR10 % | mean error m | CEP50 m | CEP90 m | crashes % | avoidable crashes % |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    notes = []
    for name in ("env1", "env2"):
        ep = env.make_params(name)
        starts = draw_test_starts(ep, tests, seed)[:n]  # the big table's first n starts and draws
        keys = (
            None if disturbance is None else draw_disturbance_keys(env.with_disturbance(ep, disturbance), tests, seed)
        )
        keys = None if keys is None else keys[:n]
        labels = unavoidable(starts, ep)
        t = time.perf_counter()
        spec = load_planner(f"itd3-{name}")
        for model, m in cells(
            spec.apply, spec.params, spec.params_for(load_scenario(name)), starts, labels, disturbance, seed
        ).items():
            if model != "4-DOF @ plant trim":
                lines.append(row(name, f"itd3-{name}", model, m))
        cells_mpc, per_decision = mpc_cells(ep, starts, labels, disturbance, keys)
        for model, m in cells_mpc.items():
            lines.append(row(name, "mpc", model, m))
        notes.append(f"{name}: MPC solver CPU {1e3 * per_decision:.1f} ms per decision")
        print(f"{name} mpc: {time.perf_counter() - t:.1f} s", flush=True)
    return "\n".join(lines) + "\n\n" + "; ".join(notes) + "."


def write(text: str, disturbance=None, mpc: bool = False) -> None:
    tag = "plant_comparison" + ("_mpc" if mpc else "") + ("" if disturbance is None else f"_{disturbance}")
    begin, end = f"<!-- {tag}:begin -->", f"<!-- {tag}:end -->"
    doc = DOC.read_text()
    if begin not in doc or end not in doc:
        raise SystemExit(f"{DOC}: no {begin} ... {end} block to write the table into")
    block = f"{begin}\n{text}\n{end}"
    DOC.write_text(re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, doc, flags=re.S))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", type=int, default=1000, help="starts per scenario (the same for every cell)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--disturbance", default=None, help="a shipped disturbance (moderate, strong) or a path")
    ap.add_argument("--write", action="store_true", help=f"replace the table in {DOC.name}")
    ap.add_argument("--mpc", type=int, metavar="N", help="only the MPC (and itd3-SCENARIO) on the first N starts")
    args = ap.parse_args()
    if args.mpc is not None and not 1 <= args.mpc <= args.tests:
        ap.error(f"--mpc must lie in 1..--tests ({args.tests}), got {args.mpc}")
    flights = f"the first {args.mpc} of {args.tests}" if args.mpc else f"{args.tests}"
    head = (
        f"{flights} starts per scenario (seed {args.seed}), disturbance {args.disturbance or 'calm'}, "
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {machine_line()}; "
        f"pinned to core(s) {','.join(map(str, sorted(os.sched_getaffinity(0))))} of {os.cpu_count()}, "
        f"load average {os.getloadavg()[0]:.1f} at the start (another job on the other core when it is above 1).\n"
    )
    if args.mpc:
        text = head + "\n" + mpc_table(args.mpc, args.tests, args.seed, args.disturbance)
    else:
        text = head + "\n" + table(args.tests, args.seed, args.disturbance)
    print(text)
    if args.write:
        write(text, args.disturbance, mpc=bool(args.mpc))


if __name__ == "__main__":
    main()
