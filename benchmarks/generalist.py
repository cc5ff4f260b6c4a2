"""A generalist planner on scenarios it has never seen (docs/generalist.md).

    python benchmarks/generalist.py --model runs/general/seed_0 --scenarios 200 --starts 100

Samples `--scenarios` held-out scenarios from the shipped ranges with `--seed` (2027: never a
training seed; training draws its scenarios from the training key stream), flies the planner
from `--starts` random starts in each (the same starts `evaluate` would draw), labels the
unavoidable starts, and aggregates over scenarios with the hierarchical bootstrap (scenarios,
then starts). Also flies env1 and env2 zero-shot against their specialists on 1000 starts, and
draws the worst 10 scenarios. Writes results/generalist/.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from parafoil_rl.evaluation import metrics, rollout
from parafoil_rl.evaluation.evaluate import _clean, evaluate, test_starts
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.planners.trained import load_planner
from parafoil_rl.sim import env, sampler

OUT = Path("results/generalist")


def held_out(model: str, n: int, starts: int, seed: int) -> dict:
    planner = load_planner(model)
    ranges = sampler.load_ranges()
    scenarios = sampler.sample_scenarios(n, seed, ranges, prefix="heldout")
    n_steps = sampler.max_steps(ranges)
    per, names = [], []
    for s in scenarios:
        params = planner.params_for(s)
        st = test_starts(params, starts, seed)
        # one rollout length for every scenario (the longest flight of the ranges), so one compile
        states = rollout.starts_to_states(st, params)
        r = rollout.to_numpy(rollout.rollout(planner.apply, planner.params, params, states, n_steps))
        per.append({"outcome": r.outcome, "landing_error": r.landing_error, "unavoidable": unavoidable(st, params)})
        names.append(s.name)
    agg = metrics.aggregate(per)
    rows = [{"scenario": nm, **metrics.summarize(**p)} for nm, p in zip(names, per)]
    avoidable = np.concatenate([~p["unavoidable"] for p in per])
    lr10_all = np.concatenate(
        [(p["outcome"] == env.LANDED) & (np.nan_to_num(p["landing_error"], nan=1e9) < 10) for p in per]
    )
    return {
        "model": model,
        "seed": seed,
        "scenarios": n,
        "starts": starts,
        "aggregate": {k: v for k, v in agg.items() if isinstance(v, dict)},
        "lr10_of_avoidable_starts": float(lr10_all[avoidable].mean()),
        "per_scenario": rows,
        "worst": sorted(rows, key=lambda r: r["lr10"])[:10],
        "_scenarios": scenarios,
    }


def draw_worst(result: dict) -> list[Path]:
    from parafoil_rl.app.scenarios import _draw

    by_name = {s.name: s for s in result["_scenarios"]}
    paths = []
    for r in result["worst"]:
        s = by_name[r["scenario"]]
        sampler.write_scenario(s, OUT / "worst" / f"{s.name}.toml")
        paths.append(_draw(s, OUT / "worst" / f"{s.name}.png"))
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True)
    p.add_argument("--scenarios", type=int, default=200)
    p.add_argument("--starts", type=int, default=100)
    p.add_argument("--seed", type=int, default=2027)
    p.add_argument("--tests", type=int, default=1000, help="starts for the env1 / env2 zero-shot comparison")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    r = held_out(args.model, args.scenarios, args.starts, args.seed)
    draw_worst(r)
    zero_shot = {}
    for sc in ("env1", "env2"):
        from parafoil_rl.sim.scenario import load_scenario

        scenario = load_scenario(sc)
        zero_shot[sc] = {
            "generalist": evaluate([args.model], scenario, args.tests, 123),
            "specialist": evaluate([f"itd3-{sc}"], scenario, args.tests, 123),
        }
    r.pop("_scenarios")
    r["zero_shot"] = zero_shot
    r["command"] = "python benchmarks/generalist.py " + " ".join(sys.argv[1:])
    (OUT / "generalist.json").write_text(json.dumps(_clean(r), indent=1))
    rows = [(f"held-out ({args.scenarios} x {args.starts})", r["aggregate"])]
    for sc, z in zero_shot.items():
        rows += [
            (f"{sc}: generalist", z["generalist"]["aggregate"]),
            (f"{sc}: itd3-{sc}", z["specialist"]["aggregate"]),
        ]
    table = metrics.format_table(rows)
    (OUT / "table.md").write_text(
        table + f"\n\nLR10 of the avoidable held-out starts: {r['lr10_of_avoidable_starts']:.1%}\n"
    )
    print(table)
    print(f"LR10 of the avoidable held-out starts: {r['lr10_of_avoidable_starts']:.1%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
