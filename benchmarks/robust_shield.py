"""The shield under a disturbance: every planner, with and without it, on the same test flights.

For each scenario and disturbance level (the shipped `moderate` and `strong`, and
benchmarks/data/gusty.toml, which the shield's confidence was not picked on), every planner
flies the same `--tests` starts and disturbance draws (seed `--seed`) unshielded and shielded.
A row gives the crash rate with its 95% CI beside two floors: the calm unavoidable share (the
labels of the nominal model, what the goal is stated against) and the share of starts from
which no manoeuvre of the family survives in that flight's own draw (the disturbed floor: the
truth a shield cannot know, feasibility.unavoidable with the disturbance keys). Also the
precision (CEP50/90, mean error), the override rate, the wall time of each evaluation, the
single decision's CPU time, and how often the true track leaves the tube.

    python benchmarks/robust_shield.py --tests 1000 --seed 2026 --out results/robust-shield
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import parafoil_rl
from parafoil_rl.evaluation import belief, feasibility, rollout
from parafoil_rl.evaluation.trials import draw_disturbance_keys, draw_test_starts
from parafoil_rl.files import write_json
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario

HERE = Path(__file__).parent
LEVELS = ("moderate", "strong", str(HERE / "data" / "gusty.toml"))


def planners_for(scenario: str) -> dict:
    return {
        f"itd3-{scenario}": f"itd3-{scenario}",
        f"itd3-robust-{scenario}": f"itd3-robust-{scenario}",
        "itd3-general": "itd3-general",
        "guidance": "guidance",
    }


def _random(obs):
    """A uniform random policy, seeded by the observation (host side: reproducible per state)."""
    seed = np.abs(np.asarray(obs)[:, :2]).sum(axis=1) * 1e4
    return (np.modf(np.sin(seed) * 43758.5453)[0]).reshape(-1, 1).astype(np.float32)


def floors(scenario: str, disturbance: str, tests: int, seed: int) -> dict:
    sc = load_scenario(scenario)
    p0 = env.make_params(sc)
    p = env.with_disturbance(p0, disturbance)
    starts = draw_test_starts(p0, tests, seed)
    keys = draw_disturbance_keys(p, tests, seed)
    return {
        "calm_floor": float(feasibility.unavoidable(starts, p0).mean()),
        "disturbed_floor": float(feasibility.unavoidable(starts, p, disturbance_keys=keys).mean()),
    }


def tube_exit_rate(scenario: str, disturbance: str, tests: int, seed: int) -> dict:
    """The share of decisions (of the shipped specialist's unshielded flights) whose true track
    leaves the tube within one circle (17 s), at the default confidence."""
    sc = load_scenario(scenario)
    pl = load_planner(f"itd3-{scenario}", sc)
    p = env.with_disturbance(pl.params_for(sc), disturbance)
    starts = draw_test_starts(p, tests, seed)
    r = rollout.to_numpy(
        rollout.fly(pl.apply, pl.params, p, starts, disturbance_keys=draw_disturbance_keys(p, tests, seed))
    )
    share, per_step, n = belief.tube_exits(r, p, samples=2000, seed=seed)
    return {"tube_exit_share": share, "tube_exit_per_step": per_step.tolist(), "tube_decisions": n}


def cell(scenario: str, disturbance: str, tests: int, seed: int, random: bool, only=None) -> list[dict]:
    """Every planner (or those named in `only`), unshielded and shielded, on the same flights."""
    entries = {k: v for k, v in planners_for(scenario).items() if only is None or k in only}
    rows = []
    for shield in (False, True):
        t0 = time.time()
        got = parafoil_rl.compare(entries, scenario, tests=tests, seed=seed, shield=shield, disturbance=disturbance)
        wall = time.time() - t0
        rows += [dict(r.to_dict(), wall_s_all_planners=wall) for r in got]
        if random and disturbance == "moderate":
            t0 = time.time()
            r = parafoil_rl.evaluate(
                _random, scenario, tests, seed, shield=shield, disturbance=disturbance, name="random"
            )
            rows.append(dict(r.to_dict(), wall_s_all_planners=time.time() - t0))
    return rows


def _m(value) -> str:
    return "-" if value is None else f"{value:.2f} m"


def _pct(row: dict, key: str) -> str:
    lo, hi = row["ci95"][key]
    return f"{100 * row[key]:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"


def table(record: dict) -> str:
    """The markdown table of a record (what docs/shield.md quotes)."""
    head = "| scenario | disturbance | floors: calm, disturbed | planner | shield | crashes [95% CI] | avoidable | LR10 | mean error | CEP50 | CEP90 | overridden |"
    lines = [head, "|" + "---|" * 12]
    for c in record["cells"]:
        floors = f"{100 * c['calm_floor']:.1f}%, {100 * c['disturbed_floor']:.1f}%"
        for r in c["rows"]:
            lines.append(
                f"| {c['scenario']} | {c['disturbance']} | {floors} | {r['name']} | {'on' if r['shield'] else 'off'} | "
                f"{_pct(r, 'crash_rate')} | {100 * r['avoidable_crash_rate']:.1f}% | {100 * r['lr10']:.1f}% | "
                f"{_m(r['mean_landing_error_m'])} | {_m(r['cep50_m'])} | {_m(r['cep90_m'])} | "
                f"{100 * r['shield_override_rate']:.2f}% |"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", nargs="+", metavar="JSON", help="print the table of finished records and stop")
    ap.add_argument("--tests", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--scenarios", nargs="+", default=["env1", "env2"])
    ap.add_argument("--levels", nargs="+", default=list(LEVELS))
    ap.add_argument("--out", default="results/robust-shield")
    ap.add_argument(
        "--planners",
        nargs="+",
        metavar="NAME",
        help="only these planners of the cell (e.g. itd3-general), without the random policy and the tube measure",
    )
    args = ap.parse_args()
    if args.table:
        cells = [c for path in args.table for c in json.loads(Path(path).read_text())["cells"]]
        print(table({"cells": cells}))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {"tests": args.tests, "seed": args.seed, "load_before": os.getloadavg()[0], "cells": []}
    record["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    for scenario in args.scenarios:
        for level in args.levels:
            c = {"scenario": scenario, "disturbance": Path(level).stem}
            c.update(floors(scenario, level, args.tests, args.seed))
            if args.planners is None:
                c.update(tube_exit_rate(scenario, level, min(args.tests, 500), args.seed))
            c["rows"] = cell(scenario, level, args.tests, args.seed, random=args.planners is None, only=args.planners)
            record["cells"].append(c)
            write_json(out / "robust_shield.json", record)  # after every cell: a stopped run keeps what it did
            print(json.dumps({k: v for k, v in c.items() if k != "rows" and k != "tube_exit_per_step"}), flush=True)
    record["load_after"] = os.getloadavg()[0]
    write_json(out / "robust_shield.json", record)


if __name__ == "__main__":
    main()
