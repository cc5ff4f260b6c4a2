"""Why a seed lands off: each policy's landing error split into a fixed offset and a spread.

    python benchmarks/landing_bias.py --groups itd3-env1 itd3-env2 td3-env1 td3-env2 --tests 1000

For every seed of each committed group (results/policies/GROUP/seed_N), flies the test starts
(seed 123, as `evaluate`) and, over the landed flights, reports:

- the mean landing error;
- the **bias**: the mean landing point relative to the target (a fixed offset that no start
  removes) and its length;
- the **spread**: the RMS distance of the landing points from their own mean;
- the share of the last 8 decisions of landed flights at full deflection (|a| > 0.98), a sign
  of a final approach that runs out of control authority.

mean error^2 <= |bias|^2 + spread^2, so the two say whether a policy misses by aiming wrong
(bias) or by landing at scattered points (spread). Writes results/bench/landing_bias.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from parafoil_rl.evaluation import rollout
from parafoil_rl.evaluation.evaluate import draw_test_starts
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario

ROOT = Path("results/policies")


def decompose(group: str, seed_dir: Path, tests: int, seed: int) -> dict:
    manifest = json.loads((seed_dir / "policy.json").read_text())
    scenario = load_scenario(manifest["scenario"]["name"])
    planner = load_planner(seed_dir, scenario)
    params = planner.params_for(scenario)
    r = rollout.to_numpy(rollout.fly(planner.apply, planner.params, params, draw_test_starts(params, tests, seed)))
    landed = r.outcome == env.LANDED
    offsets = r.landing_point[landed] - np.asarray(scenario.target)
    bias = offsets.mean(axis=0)
    ends = r.alive.sum(axis=0)
    last = [np.abs(r.actions[max(0, t - 8) : t, i]) > 0.98 for i, t in enumerate(ends) if landed[i]]
    return {
        "group": group,
        "seed": int(seed_dir.name.split("_")[1]),
        "scenario": scenario.name,
        "landed": int(landed.sum()),
        "tests": tests,
        "mean_error_m": float(np.linalg.norm(offsets, axis=1).mean()),
        "bias_m": [float(b) for b in bias],
        "bias_length_m": float(np.linalg.norm(bias)),
        "spread_m": float(np.sqrt(((offsets - bias) ** 2).sum(axis=1).mean())),
        "saturated_last8": float(np.mean(np.concatenate(last))) if last else float("nan"),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--groups", nargs="+", default=["itd3-env1", "itd3-env2", "td3-env1", "td3-env2"])
    p.add_argument("--tests", type=int, default=1000)
    p.add_argument("--seed", type=int, default=123)
    p.add_argument("--out", default="results/bench/landing_bias")
    args = p.parse_args(argv)
    rows = []
    for g in args.groups:
        seeds = sorted((ROOT / g).glob("seed_*"), key=lambda d: int(d.name.split("_")[1]))
        if not seeds:
            print(f"landing_bias: error: no committed seeds under {ROOT / g}", file=sys.stderr)
            return 2
        rows += [decompose(g, d, args.tests, args.seed) for d in seeds]
    lines = [
        f"Landing error split into bias and spread ({args.tests} test starts, seed {args.seed}; landed flights).",
        "",
        "| group | seed | landed | mean error | bias (east, north) | abs(bias) | spread | last 8 decisions saturated |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['group']} | {r['seed']} | {r['landed']} | {r['mean_error_m']:.2f} m | "
            f"({r['bias_m'][0]:+.2f}, {r['bias_m'][1]:+.2f}) m | {r['bias_length_m']:.2f} m | {r['spread_m']:.2f} m | "
            f"{r['saturated_last8']:.0%} |"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"command": " ".join(sys.argv), "rows": rows}, indent=1))
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
