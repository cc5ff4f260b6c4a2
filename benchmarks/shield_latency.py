"""Latency of one shielded decision: batch of one, compiled, CPU microseconds (docs/benchmarks.md).

    PYTHONPATH=src taskset -c 0 python benchmarks/shield_latency.py [--decisions 1000] [--seed 2024]

For each scenario and planner (the shipped ITD3 planner, and a uniform random policy, which
the shield overrides far more often): fly 200 flights from random starts (seed `--seed`)
with the shield, draw `--decisions` of the decisions they took, and time each one alone
(observation + policy + shield, `shield.make_decision`), then the same decisions without the
shield. Reports the median, 99th percentile and maximum CPU time (process time: every
thread of the process), and how many of the timed decisions the shield overrode.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from parafoil_rl.evaluation import rollout, shield
from parafoil_rl.planners.adversarial import random_policy
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="+", default=["env1", "env2"])
    ap.add_argument("--decisions", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args(argv)
    print("| scenario | planner | shield | median µs | p99 µs | max µs | timed decisions (overridden) |")
    print("|---|---|---|---|---|---|---|")
    for sc in args.scenario:
        params = env.make_params(sc)
        itd3 = load_planner(f"itd3-{sc}")
        starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(args.seed), 200, params))
        for name, pol, pp in (
            (f"itd3-{sc}", itd3.apply, itd3.params),
            ("random", random_policy, jax.random.PRNGKey(0)),
        ):
            r = rollout.to_numpy(rollout.fly(pol, pp, params, starts, shield=True))
            states = shield.sample_decisions(r, args.decisions, seed=args.seed)
            decide = shield.make_decision(pol, params, True)
            over = int(
                np.sum(
                    [
                        bool(decide(pp, jax.tree_util.tree_map(lambda a, i=i: a[i], states))[1])
                        for i in range(states.x.shape[0])
                    ]
                )
            )
            for on in (True, False):
                t = shield.decision_times_us(pol, pp, params, states, on)
                print(
                    f"| {sc} | {name} | {'on' if on else 'off'} | {np.median(t):.0f} | {np.percentile(t, 99):.0f} | "
                    f"{t.max():.0f} | {t.size} ({over if on else '-'}) |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
