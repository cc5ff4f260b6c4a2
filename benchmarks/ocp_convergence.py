"""Does the OCP converge? The converged share of the avoidable held-out starts, old recipe
against new, side by side on the same starts (docs/generalist.md, "The OCP on the held-out starts").

    python benchmarks/ocp_convergence.py --scenarios 30 --starts 4 \
        --recipes old new old-cli guesses homotopy restart iter1000 taper

The starts are the generalist benchmark's (benchmarks/generalist.py): `--scenarios` scenarios
sampled from the shipped ranges with `--seed` (2027), scenario i (heldout-SEED-000i) starts from key
fold_in(seed, i), the first `--starts` of them, labelled unavoidable with
`evaluation/feasibility.unavoidable`. Each start is planned as `evaluate --model ocp` plans it
(one plan, open loop, `--margin` 5 m extra margin, `--max-iter` 300 IPOPT iterations) with each
`--recipes` entry: a list of `ocp.plan_robust` tries ("old": the geometric guess alone, as
before; "new": `ocp.ROBUST_TRIES`; the others: one lever each, after the old recipe's try, so
they are solved only where "old" failed and copy its row elsewhere: IPOPT is deterministic). A converged plan is flown in the
simulator for its outcome and landing error. Reported per recipe: converged / avoidable starts
(Wilson 95% interval), converged / all starts, solver CPU seconds per flight (process CPU time,
guess + IPOPT, all tries; symbolic builds apart), the tries each start needed, and the converged
flights' outcomes and landing errors. The JSON is rewritten after every scenario.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

import jax
import numpy as np
from _common import machine_line

from parafoil_rl.evaluation import rollout
from parafoil_rl.evaluation.feasibility import unavoidable, wilson
from parafoil_rl.files import json_clean
from parafoil_rl.planners import ocp
from parafoil_rl.sim import env, sampler

RECIPES = {
    "old": ("geometric",),  # evaluate --model ocp before: one try
    "old-cli": ("geometric", "geometric+", "geometric-", "straight"),  # plan --model ocp's fallback before
    "guesses": (
        "geometric",
        "geometric+",
        "geometric-",
        "turn+3",
        "turn-3",
        "turn+8",
        "turn-8",
        "guidance",
        "straight",
    ),
    "homotopy": ("geometric", "homotopy:geometric"),
    "restart": ("geometric", "restart", "restart"),
    "iter1000": ("geometric", "geometric@1000"),
    "taper": ("geometric", "taper:geometric"),
    "new": ocp.ROBUST_TRIES,
}
_random_starts = jax.jit(rollout.random_starts, static_argnums=1)


def fly_start(params, start, tries, margin: float, max_iter: int) -> dict:
    """One start with one recipe: converged or not, the tries, the CPU and the simulator flight."""
    try:
        res = ocp.plan_robust(
            params, start, tries=tries, extra_margin=margin, max_iter=max_iter, raise_on_failure=False
        )
    except ocp.OCPError as exc:  # infeasible start (inside a zone, outside the area)
        return {"converged": False, "status": str(exc), "tries": 0, "cpu_s": 0.0, "build_s": 0.0}
    row = {
        "converged": bool(res.success),
        "status": res.status,
        "tries": len(res.tries),
        "try_log": [f"{t['try']}: {t['status']} ({t['iterations']} it, {t['cpu_s']:.2f} s)" for t in res.tries],
        "cpu_s": round(res.cpu_time_s, 4),
        "build_s": round(res.build_time_s, 4),
    }
    if res.success:
        chk = ocp.check(res, params)
        row.update(outcome=chk.outcome, landing_error_m=chk.landing_error, winning_try=res.guess)
    return row


def summary(rows: list[dict]) -> dict:
    """Converged shares (Wilson 95%), CPU per flight, tries per start, the converged flights."""
    avoid = [r for r in rows if not r["unavoidable"]]
    k, n = sum(r["converged"] for r in avoid), len(avoid)
    conv = [r for r in rows if r["converged"]]
    errs = np.array([r["landing_error_m"] for r in conv if r.get("outcome") == "landed"], float)
    return {
        "starts": len(rows),
        "avoidable": n,
        "converged_avoidable": k,
        "converged_avoidable_share": k / max(n, 1),
        "converged_avoidable_wilson95": wilson(k, n) if n else None,
        "converged_all": len(conv),
        "converged_unavoidable": sum(r["converged"] for r in rows if r["unavoidable"]),
        "cpu_s_per_flight": float(np.mean([r["cpu_s"] for r in rows])),
        "cpu_s_per_flight_max": float(np.max([r["cpu_s"] for r in rows])),
        "build_s_per_flight": float(np.mean([r["build_s"] for r in rows])),
        "tries_needed": dict(
            sorted(Counter(r["tries"] if r["converged"] else "failed" for r in rows).items(), key=str)
        ),
        "winning_try": dict(Counter(r.get("winning_try", "none") for r in rows)),
        "converged_outcomes": dict(Counter(r["outcome"] for r in conv)),
        "converged_mean_landing_error_m": float(errs.mean()) if errs.size else None,
        "converged_max_landing_error_m": float(errs.max()) if errs.size else None,
    }


def dump(out: dict) -> str:
    """The JSON, small: one line per start row; a lever's rows only where "old" failed (elsewhere
    they copy its rows: see main)."""
    rows = dict(out.get("rows", {}))
    if "old" in rows:
        keep = [not r["converged"] for r in rows["old"]]
        rows = {r: v if r in ("old", "new") else [x for x, k in zip(v, keep) if k] for r, v in rows.items()}
        out = {**out, "lever_rows": "the levers' rows are listed only for the starts where 'old' failed"}
    head = json.dumps(json_clean({k: v for k, v in out.items() if k != "rows"}), indent=1)[:-2]
    body = ",\n".join(
        f'  "{r}": [\n' + ",\n".join("   " + json.dumps(json_clean(x)) for x in v) + "\n  ]" for r, v in rows.items()
    )
    return head + ',\n "rows": {\n' + body + "\n }\n}\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", type=int, default=30)
    p.add_argument("--starts", type=int, default=4)
    p.add_argument("--seed", type=int, default=2027)
    p.add_argument("--margin", type=float, default=5.0, help="extra margin, m (evaluate --model ocp: 5)")
    p.add_argument("--max-iter", type=int, default=300)
    p.add_argument("--recipes", nargs="+", default=["old", "new"], choices=sorted(RECIPES))
    p.add_argument("--json", default="results/ocp-convergence/ocp_convergence.json")
    args = p.parse_args(argv)
    scenarios = sampler.sample_scenarios(args.scenarios, args.seed, sampler.load_ranges(), prefix="heldout")
    out = {
        "command": "python benchmarks/ocp_convergence.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": machine_line(),
        "affinity_cores": len(os.sched_getaffinity(0)),
        "load_average_before": os.getloadavg(),
        "seed": args.seed,
        "scenarios": args.scenarios,
        "starts_per_scenario": args.starts,
        "margin_m": args.margin,
        "max_iter": args.max_iter,
        "recipes": {r: list(RECIPES[r]) for r in args.recipes},
    }
    rows: dict[str, list] = {r: [] for r in args.recipes}
    t0 = time.time()
    for i, s in enumerate(scenarios):
        params = env.make_params(s)
        st = np.asarray(_random_starts(jax.random.fold_in(jax.random.PRNGKey(args.seed), i), args.starts, params))
        labels = unavoidable(st, params)
        for j in range(args.starts):
            start = tuple(float(v) for v in st[j])
            for r in args.recipes:  # the recipes alternate start by start: the same load for each
                if r not in ("old", "new") and "old" in rows and rows["old"][-1]["converged"]:
                    row = {k: v for k, v in rows["old"][-1].items() if k not in ("scenario", "i", "j", "unavoidable")}
                else:  # a lever's first try is the old recipe's one: it matters only where that failed
                    row = fly_start(params, start, RECIPES[r], args.margin, args.max_iter)
                rows[r].append({"i": i, "j": j, "unavoidable": bool(labels[j]), **row})
        out.update(
            summary={r: summary(v) for r, v in rows.items()},
            rows=rows,
            wall_s=time.time() - t0,
            load_average_after=os.getloadavg(),
        )
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(dump(out))
        print(f"scenario {i + 1}/{args.scenarios}", file=sys.stderr, flush=True)
    print(
        out["machine"],
        f"load average {out['load_average_before'][0]:.1f} before, {out['load_average_after'][0]:.1f} after",
    )
    print(
        "| recipe | converged / avoidable | Wilson 95% | converged / all | CPU s per flight | mean error (converged) |"
    )
    print("|---|---|---|---|---|---|")
    for r, sm in out["summary"].items():
        lo, hi = sm["converged_avoidable_wilson95"] or (float("nan"), float("nan"))
        err = sm["converged_mean_landing_error_m"]
        print(
            f"| {r} | {sm['converged_avoidable']} / {sm['avoidable']} | [{lo:.1%}, {hi:.1%}] | "
            f"{sm['converged_all']} / {sm['starts']} | {sm['cpu_s_per_flight']:.2f} | "
            f"{'-' if err is None else f'{err:.2f} m'} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
