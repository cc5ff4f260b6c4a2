"""The safety shield's table in docs/shield.md: every planner with and without the shield.

    PYTHONPATH=src python benchmarks/shield_table.py                  # 1000 starts, seed 2024, both scenarios
    PYTHONPATH=src python benchmarks/shield_table.py --tests 200 --scenario env1 --json out.json

For each scenario: the same `--tests` random starts (seed `--seed`; not 123 or 7, the
evaluation and training seeds), labelled by feasibility.unavoidable; then each planner (the
shipped ITD3, TD3 and DDPG planners of the scenario, the guidance law, a uniform random
policy) flown from them without and with the shield (evaluate.run_tests, the same code as
`parafoil-rl evaluate --shield`). Prints a Markdown table: avoidable crashes, all crashes,
LR10, mean landing error, override rate. Rerun it when the shipped planners change.
"""

from __future__ import annotations

import argparse
import json
import time
from types import SimpleNamespace

import jax

from parafoil_rl.evaluation import metrics
from parafoil_rl.evaluation.evaluate import draw_test_starts, run_tests
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.planners.adversarial import random_policy
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env


def planners(scenario: str):
    out = [(f"{algo}-{scenario}", load_planner(f"{algo}-{scenario}")) for algo in ("itd3", "td3", "ddpg")]
    out.append(("guidance", SimpleNamespace(apply=guidance_policy, params=None)))
    out.append(("random", SimpleNamespace(apply=random_policy, params=jax.random.PRNGKey(0))))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="+", default=["env1", "env2"])
    ap.add_argument("--tests", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    print(
        "| scenario | planner | shield | avoidable crashes | all crashes | LR10 | mean error (m) | overridden decisions |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for sc in args.scenario:
        params = env.make_params(sc)
        starts = draw_test_starts(params, args.tests, args.seed)
        labels = unavoidable(starts, params)
        for name, pl in planners(sc):
            for on in (False, True):
                t0 = time.perf_counter()
                r = run_tests(pl, params, starts, labels, use_shield=on)
                m = metrics.summarize(r["outcome"], r["landing_error"], labels)
                n = args.tests
                row = {
                    "scenario": sc,
                    "planner": name,
                    "shield": on,
                    "tests": n,
                    "seed": args.seed,
                    "avoidable_crashes": round(m["avoidable_crash_rate"] * n),
                    "crashes": round(m["crash_rate"] * n),
                    "unavoidable_starts": int(labels.sum()),
                    "lr10": m["lr10"],
                    "mean_landing_error_m": m["mean_landing_error_m"],
                    "override_rate": r["overrides"] / max(r["decisions"], 1),
                    "seconds": time.perf_counter() - t0,
                }
                rows.append(row)
                print(
                    f"| {sc} | {name} | {'on' if on else 'off'} | {row['avoidable_crashes']} / {n} | "
                    f"{row['crashes']} / {n} | {100 * row['lr10']:.1f}% | {row['mean_landing_error_m']:.2f} | "
                    f"{100 * row['override_rate']:.2f}% |",
                    flush=True,
                )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
