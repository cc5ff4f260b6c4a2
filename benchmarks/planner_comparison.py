"""OCP baseline vs learned planner: accuracy and time per plan on the same random starts (issue 5).

    python benchmarks/planner_comparison.py --scenario env1 --starts 200 [--policy NAME_OR_PATH]
        [--max-iter 300] [--replan-flights 4] [--json out.json]

For each scenario: the same `--starts` random starts (rollout.random_starts, PRNGKey(--seed)).
OCP rows: one plan per start and initial guess (geometric; policy rollout), each flown in the
simulator (the simulator's landing error is the one reported), plus "best of the two guesses".
Without --policy the "policy rollout" guess comes from a stand-in pursuit policy flown with
rollout.fly (a learned policy's rollout replaces it when --policy is given); the ITD3 rows
need --policy (`parafoil_rl.policy.load_planner`), and are reported as pending otherwise.

Closed-loop replanning: fly the OCP plan to t = --kick-time, kick the heading by --kick-deg,
then replan every second warm-started from the previous plan shifted by one step (and, every
--cold-every replans, cold from the geometric guess on the same state, for comparison); fly the
first action of each plan in the simulator. Solver builds (one per remaining step count, cached)
are reported apart from the per-replan cost.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl import env as E
from parafoil_rl import ocp
from parafoil_rl import rollout as R
from parafoil_rl.scenario import load_scenario


def machine() -> str:
    cpu = platform.processor() or "cpu"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores visible, {platform.system()} {platform.release()}, jax {jax.__version__} on {jax.default_backend()}"


def pursuit_policy(_, obs):
    """Stand-in for a learned policy (no zone avoidance): home on the target, circle when there is spare height."""
    err = jnp.arctan2(obs[3], obs[2])
    spare, dist = obs[8] * E.OBS_SCALE, obs[4] * E.OBS_SCALE
    return jnp.where((spare > 140.0) & (dist < 60.0), 1.0, jnp.clip(1.5 * err / 0.375, -1.0, 1.0))


def stats(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if len(v) == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p95": float("nan")}
    return {"n": int(len(v)), "mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95))}


def time_calls(fn, repeats: int) -> dict:
    fn()  # compile / warm
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return stats(ts)


def rollout_actions(roll, i: int) -> np.ndarray:
    a = np.asarray(roll.actions[:, i])
    alive = np.asarray(roll.alive[:, i])
    return a[alive]


def ocp_runs(params, starts, guesses: dict, max_iter: int) -> dict:
    out = {name: [] for name in guesses}
    for i, s in enumerate(starts):
        for name, g in guesses.items():
            kw = {"guess": "policy", "policy_actions": g[i]} if g is not None else {"guess": "geometric"}
            res = ocp.plan(params, s, max_iter=max_iter, raise_on_failure=False, **kw)
            chk = ocp.check(res, params, s)
            out[name].append({
                "success": res.success, "status": res.status, "iterations": res.iterations,
                "solve_time_s": res.solve_time_s, "outcome": chk.outcome, "error": chk.landing_error,
                "predicted_error": res.predicted_landing_error,
            })
        if (i + 1) % 25 == 0:
            print(f"  {i + 1}/{len(starts)} starts", file=sys.stderr, flush=True)
    best = []
    for i in range(len(starts)):
        cands = [out[n][i] for n in guesses]
        good = [c for c in cands if c["success"] and c["outcome"] == "landed"]
        pick = min(good, key=lambda c: c["error"]) if good else min(
            cands, key=lambda c: (c["outcome"] != "landed", np.nan_to_num(c["error"], nan=1e9)))
        best.append({**pick, "solve_time_s": sum(c["solve_time_s"] for c in cands)})
    out["best of guesses"] = best
    return out


def summarize(rows) -> dict:
    n = len(rows)
    landed = [r["error"] for r in rows if r["outcome"] == "landed"]
    return {
        "starts": n,
        "converged": sum(r["success"] for r in rows) / n,
        "crash_share": sum(r["outcome"] != "landed" for r in rows) / n,
        "error": stats(landed),
        "error_converged": stats([r["error"] for r in rows if r["outcome"] == "landed" and r["success"]]),
        "time": stats([r["solve_time_s"] for r in rows]),
        "iterations": stats([r["iterations"] for r in rows]),
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
    }


def replanning(params, starts, base_plans, n_flights: int, kick_time: int, kick_deg: float,
               cold_every: int, max_iter: int) -> dict:
    import jax.numpy as jnp  # noqa: F811

    step = jax.jit(E.step)
    warm_t, warm_it, cold_t, cold_it, first_t, first_it, errors, outcomes, fails, builds = ([] for _ in range(10))
    flights = 0
    for s, base in zip(starts, base_plans):
        if flights >= n_flights:
            break
        if base is None:
            continue
        flights += 1
        fl = ocp.fly_actions(params, s, base.actions[:kick_time])
        st = E.state_at(s[0], s[1], s[2], params)
        for a in base.actions[:kick_time]:
            _, st, _, _, _ = step(None, st, jnp.float32(a), params)
        st = st._replace(heading=jnp.mod(st.heading + math.radians(kick_deg), 2 * math.pi))
        prev_actions = base.actions[kick_time:]
        k = 0
        while not bool(st.done):
            x, y, z, hd = float(st.x), float(st.y), float(st.z), float(st.heading)
            common = dict(altitude=z, prev_action=float(st.prev_action), turn_rate=float(st.turn_rate),
                          max_iter=max_iter, raise_on_failure=False)
            res = ocp.plan(params, (x, y, hd), guess=prev_actions, **common)
            if res.build_time_s > 0:
                builds.append(res.build_time_s)
                res = ocp.plan(params, (x, y, hd), guess=prev_actions, **common)  # time the cached solver
            (first_t if k == 0 else warm_t).append(res.solve_time_s)
            (first_it if k == 0 else warm_it).append(res.iterations)
            if not res.success:
                fails.append(res.status)
            if cold_every and k % cold_every == 0:
                cold = ocp.plan(params, (x, y, hd), guess="geometric", **common)
                cold_t.append(cold.solve_time_s)
                cold_it.append(cold.iterations)
            _, st, _, _, _ = step(None, st, jnp.float32(res.actions[0]), params)
            prev_actions = res.actions[1:] if len(res.actions) > 1 else res.actions
            k += 1
        outcomes.append(E.OUTCOMES[int(st.outcome)])
        errors.append(float(st.landing_error))
        del fl
    return {
        "flights": flights, "kick": f"heading +{kick_deg:g} deg at t = {kick_time} s",
        "first_replan_time": stats(first_t), "first_replan_iterations": stats(first_it),
        "warm_replan_time": stats(warm_t), "warm_replan_iterations": stats(warm_it),
        "cold_replan_time": stats(cold_t), "cold_replan_iterations": stats(cold_it),
        "replans": len(first_t) + len(warm_t), "failed_replans": len(fails),
        "landing_error": stats(errors), "outcomes": outcomes, "solver_builds": stats(builds),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["env1", "env2"])
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-iter", type=int, default=300)
    ap.add_argument("--policy", default=None, help="learned planner (parafoil_rl.policy.load_planner)")
    ap.add_argument("--replan-flights", type=int, default=4)
    ap.add_argument("--kick-time", type=int, default=20)
    ap.add_argument("--kick-deg", type=float, default=30.0)
    ap.add_argument("--cold-every", type=int, default=10)
    ap.add_argument("--timing-repeats", type=int, default=50)
    ap.add_argument("--json", default=None, help="write all results here")
    args = ap.parse_args(argv)

    report = {"machine": machine(), "args": vars(args), "scenarios": {}}
    for name in args.scenario:
        print(f"== {name}", file=sys.stderr, flush=True)
        sc = load_scenario(name)
        params = E.make_params(sc)
        starts = np.asarray(R.random_starts(jax.random.PRNGKey(args.seed), args.starts, params), np.float64)
        res: dict = {"starts": len(starts), "seed": args.seed}

        planner = None
        if args.policy:
            from parafoil_rl.policy import load_planner

            planner = load_planner(args.policy, sc)
            roll = R.to_numpy(R.fly(planner.apply, planner.params, params, starts))
            pol_rows = [{"success": True, "status": "-", "iterations": 0, "solve_time_s": 0.0,
                         "outcome": E.OUTCOMES[int(roll.outcome[i])], "error": float(roll.landing_error[i])}
                        for i in range(len(starts))]
            res["itd3"] = summarize(pol_rows)
            one = jnp.asarray(starts[:1], jnp.float32)
            res["itd3"]["rollout_time"] = time_calls(
                lambda: jax.block_until_ready(R.fly(planner.apply, planner.params, params, one).landing_point),
                args.timing_repeats)
            obs = E.observation(E.state_at(starts[0, 0], starts[0, 1], starts[0, 2], params), params)
            fwd = jax.jit(planner.apply)
            res["itd3"]["decision_time"] = time_calls(
                lambda: jax.block_until_ready(fwd(planner.params, obs)), args.timing_repeats * 10)
            guess_source = f"learned policy '{args.policy}'"
        else:
            roll = R.to_numpy(R.fly(pursuit_policy, None, params, starts))
            guess_source = "stand-in pursuit policy (benchmarks/planner_comparison.py: pursuit_policy)"
        res["policy_guess_source"] = guess_source
        res["policy_guess_rollout_crash_share"] = float(np.mean(roll.outcome != E.LANDED))
        pol_actions = [rollout_actions(roll, i) for i in range(len(starts))]

        t0 = time.perf_counter()
        ocp.plan(params, starts[0], max_iter=args.max_iter, raise_on_failure=False)
        res["ocp_first_call_s"] = time.perf_counter() - t0  # includes the one-off symbolic build
        t0 = time.perf_counter()
        runs = ocp_runs(params, starts, {"geometric": None, "policy rollout": pol_actions}, args.max_iter)
        res["ocp_wall_s"] = time.perf_counter() - t0
        res["ocp"] = {k: summarize(v) for k, v in runs.items()}
        # unavoidable-looking starts: no guess converged
        res["no_guess_converged"] = [starts[i].tolist() for i in range(len(starts))
                                     if not any(runs[g][i]["success"] for g in ("geometric", "policy rollout"))]
        if planner is not None:
            both = [i for i in range(len(starts)) if runs["best of guesses"][i]["outcome"] == "landed"
                    and pol_rows[i]["outcome"] == "landed"]
            res["gap_on_common_landed"] = {
                "n": len(both),
                "itd3_mean": float(np.mean([pol_rows[i]["error"] for i in both])) if both else float("nan"),
                "ocp_mean": float(np.mean([runs["best of guesses"][i]["error"] for i in both])) if both else float("nan"),
            }

        base = []
        for i, s in enumerate(starts):
            r = runs["geometric"][i]
            base.append(ocp.plan(params, s, max_iter=args.max_iter) if (r["success"] and r["outcome"] == "landed") else None)
            if sum(b is not None for b in base) >= args.replan_flights:
                break
        res["replanning"] = replanning(params, starts, base, args.replan_flights, args.kick_time,
                                       args.kick_deg, args.cold_every, args.max_iter)
        report["scenarios"][name] = res
        print(json.dumps({k: v for k, v in res.items() if k != "no_guess_converged"}, indent=1, default=str), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
