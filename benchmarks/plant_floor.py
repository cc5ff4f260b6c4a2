"""The crash floor on the 6-DOF plant: which starts no escape manoeuvre saves when the family is
flown on the plant itself (evaluation/feasibility.py, `unavoidable` with plant params), beside
the 4-DOF model's floor, and the shipped ITD3's crashes measured against each
(docs/plant.md, "The floor on the plant").

    taskset -c 0 .venv/bin/python benchmarks/plant_floor.py --tests 1000

Calm air; the starts of benchmarks/plant_comparison.py (the same seed). Writes
results/bench/plant_floor.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _common import machine_line

from parafoil_rl.evaluation import plant_rollout, rollout
from parafoil_rl.evaluation.evaluate import draw_test_starts
from parafoil_rl.evaluation.feasibility import unavoidable, wilson
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env, plant_env

OUT = Path("results/bench/plant_floor.json")


def share(mask) -> dict:
    lo, hi = wilson(int(np.sum(mask)), int(np.size(mask)))
    return {"count": int(np.sum(mask)), "share": float(np.mean(mask)), "ci95": [lo, hi]}


def one_scenario(name: str, tests: int, seed: int) -> dict:
    params = env.make_params(name)
    starts = np.asarray(draw_test_starts(params, tests, seed))
    t0 = time.process_time()
    floor4 = unavoidable(starts, params)
    t1 = time.process_time()
    floor6 = unavoidable(starts, plant_env.make_params(params))
    t2 = time.process_time()
    planner = load_planner(f"itd3-{name}")
    r = rollout.to_numpy(plant_rollout.fly_plant(planner.apply, planner.params, params, starts))
    crashed = r.outcome != env.LANDED
    return {
        "scenario": name,
        "tests": tests,
        "unavoidable_4dof": share(floor4),
        "unavoidable_plant": share(floor6),
        "unavoidable_plant_only": int(np.sum(floor6 & ~floor4)),
        "unavoidable_4dof_only": int(np.sum(floor4 & ~floor6)),
        "planner": f"itd3-{name}",
        "plant_crashes": share(crashed),
        "plant_crashes_avoidable_on_plant": share(crashed & ~floor6),
        "plant_crashes_avoidable_on_4dof": share(crashed & ~floor4),
        "cpu_s": {"floor_4dof": t1 - t0, "floor_plant": t2 - t1},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args()
    rows = [one_scenario(s, args.tests, args.seed) for s in ("env1", "env2")]
    pct = lambda d: f"{100 * d['share']:.1f}% [{100 * d['ci95'][0]:.1f}, {100 * d['ci95'][1]:.1f}]"  # noqa: E731
    print(machine_line())
    print(
        "| scenario | unavoidable, 4-DOF | unavoidable, plant | ITD3 crashes on the plant | of them avoidable on the plant |"
    )
    print("|---|---:|---:|---:|---:|")
    for d in rows:
        print(
            f"| {d['scenario']} | {pct(d['unavoidable_4dof'])} | {pct(d['unavoidable_plant'])} | "
            f"{pct(d['plant_crashes'])} | {pct(d['plant_crashes_avoidable_on_plant'])} |"
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"machine": machine_line(), "seed": args.seed, "rows": rows}, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
