"""OCP baseline vs learned planner: accuracy and time per plan on the same random starts.

    python benchmarks/planner_comparison.py --scenario env1 --starts 200 [--policy NAME_OR_PATH]
        [--max-iter 300] [--replan-flights 4] [--json out.json]

For each scenario: the same `--starts` random starts (rollout.random_starts, PRNGKey(--seed)).
OCP rows: one plan per start and initial guess (geometric; policy rollout), each flown in the
simulator (the simulator's landing error is the one reported), plus "best of the two guesses".
Without --policy the "policy rollout" guess comes from a stand-in pursuit policy flown with
rollout.fly (a learned policy's rollout replaces it when --policy is given); the ITD3 rows
need --policy (`parafoil_rl.policy.store.load_planner`), and are reported as pending otherwise.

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
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import machine_line

from parafoil_rl.evaluation import rollout
from parafoil_rl.planners import ocp
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario


def pursuit_policy(_, obs):
    """Stand-in for a learned policy (no zone avoidance): home on the target, circle when there is spare height."""
    i = {n: env.OBS_NAMES.index(n) for n in ("target_forward", "target_left", "target_distance", "glide_mismatch")}
    err = jnp.arctan2(obs[i["target_left"]], obs[i["target_forward"]])
    spare, dist = obs[i["glide_mismatch"]] * env.OBS_SCALE, obs[i["target_distance"]] * env.OBS_SCALE
    return jnp.where((spare > 140.0) & (dist < 60.0), 1.0, jnp.clip(1.5 * err / 0.375, -1.0, 1.0))


def stats(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if len(v) == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p95": float("nan")}
    return {
        "n": int(len(v)),
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
    }


def time_calls(fn, repeats: int) -> dict:
    fn()  # compile / warm
    ts, cs = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return {**stats(ts), "cpu": stats(cs)}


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
            out[name].append(
                {
                    "success": res.success,
                    "status": res.status,
                    "iterations": res.iterations,
                    "solve_time_s": res.solve_time_s,
                    "cpu_time_s": res.cpu_time_s,
                    "outcome": chk.outcome,
                    "error": chk.landing_error,
                    "predicted_error": res.predicted_landing_error,
                }
            )
        if (i + 1) % 25 == 0:
            print(f"  {i + 1}/{len(starts)} starts", file=sys.stderr, flush=True)
    best = []
    for i in range(len(starts)):
        cands = [out[n][i] for n in guesses]
        good = [c for c in cands if c["success"] and c["outcome"] == "landed"]
        pick = (
            min(good, key=lambda c: c["error"])
            if good
            else min(cands, key=lambda c: (c["outcome"] != "landed", np.nan_to_num(c["error"], nan=1e9)))
        )
        best.append(
            {
                **pick,
                "solve_time_s": sum(c["solve_time_s"] for c in cands),
                "cpu_time_s": sum(c["cpu_time_s"] for c in cands),
            }
        )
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
        "cpu_time": stats([r.get("cpu_time_s", float("nan")) for r in rows]),
        "iterations": stats([r["iterations"] for r in rows]),
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
    }


def replanning(
    params, starts, base_plans, n_flights: int, kick_time: int, kick_deg: float, cold_every: int, max_iter: int
) -> dict:
    """Kick the heading at t = kick_time, then replan every second: warm (previous plan and its
    multipliers shifted by one step, IPOPT warm_start_init_point), and every `cold_every`
    replans also primal-only warm (shifted actions) and cold (geometric guess) on the same state."""
    step = jax.jit(env.step)
    keys = ("first", "warm", "primal", "cold")
    t = {k: [] for k in keys}
    c = {k: [] for k in keys}
    it = {k: [] for k in keys}
    errors, outcomes, fails, builds = [], [], [], []
    flights = flipped = 0
    for s, base in zip(starts, base_plans):
        if flights >= n_flights:
            break
        if base is None:
            continue
        flights += 1
        st0 = env.state_at(s[0], s[1], s[2], params)
        for a in base.actions[:kick_time]:
            _, st0, _, _, _ = step(None, st0, jnp.float32(a), params)
        for sign in (1.0, -1.0):  # an optimal plan rides its constraints: a kick toward one can be unrecoverable
            st = st0._replace(heading=jnp.mod(st0.heading + sign * math.radians(kick_deg), 2 * math.pi))
            probe = ocp.plan(
                params,
                (float(st.x), float(st.y), float(st.heading)),
                altitude=float(st.z),
                prev_action=float(st.prev_action),
                turn_rate=float(st.turn_rate),
                guess="geometric",
                max_iter=max_iter,
                raise_on_failure=False,
            )
            if probe.success:
                break
        flipped += sign < 0
        guess, warm = ocp.shifted(base, kick_time)
        k = 0
        while not bool(st.done):
            x, y, z, hd = float(st.x), float(st.y), float(st.z), float(st.heading)
            common = dict(
                altitude=z,
                prev_action=float(st.prev_action),
                turn_rate=float(st.turn_rate),
                max_iter=max_iter,
                raise_on_failure=False,
            )

            def solve(**kw):
                r = ocp.plan(params, (x, y, hd), **common, **kw)
                if r.build_time_s > 0:  # one-off symbolic build: report apart, time the cached solver
                    builds.append(r.build_time_s)
                    r = ocp.plan(params, (x, y, hd), **common, **kw)
                return r

            res = solve(guess=guess, warm=warm)
            name = "first" if k == 0 else "warm"
            t[name].append(res.solve_time_s)
            c[name].append(res.cpu_time_s)
            it[name].append(res.iterations)
            if not res.success:
                fails.append(res.status)
            if cold_every and k % cold_every == 0:
                for nm, kw in (("primal", {"guess": guess}), ("cold", {"guess": "geometric"})):
                    r2 = solve(**kw)
                    t[nm].append(r2.solve_time_s)
                    c[nm].append(r2.cpu_time_s)
                    it[nm].append(r2.iterations)
            _, st, _, _, _ = step(None, st, jnp.float32(res.actions[0]), params)
            guess, warm = ocp.shifted(res, 1)
            k += 1
        outcomes.append(env.OUTCOMES[int(st.outcome)])
        errors.append(float(st.landing_error))
    out = {
        "flights": flights,
        "kick": f"heading +{kick_deg:g} deg at t = {kick_time} s (-{kick_deg:g} where + is unrecoverable)",
        "kicks_flipped": int(flipped),
        "replans": len(t["first"]) + len(t["warm"]),
        "failed_replans": len(fails),
        "failed_statuses": sorted(set(fails)),
        "landing_error": stats(errors),
        "outcomes": outcomes,
        "solver_builds": stats(builds),
    }
    for k in keys:
        out[f"{k}_replan_time"] = stats(t[k])
        out[f"{k}_replan_cpu_time"] = stats(c[k])
        out[f"{k}_replan_iterations"] = stats(it[k])
    return out


def feasibility_check(params, n: int, seed: int, max_iter: int, extra=()) -> dict:
    """Survive-objective OCP (any crash-free flight) on `n` near-boundary starts plus `extra`
    starts (e.g. those where no landing plan converged), against
    `parafoil_rl.evaluation.feasibility.unavoidable` when that module exists."""
    prob, _ = ocp.problem_for(params)
    rng = np.random.default_rng(seed)
    starts = []
    while len(starts) < n:  # within 0..15 m of a zone edge or the area edge, random heading
        if rng.random() < 0.7 and prob.zones:
            zx, zy, zr = prob.zones[rng.integers(len(prob.zones))]
            ang, d = rng.uniform(0, 2 * np.pi), zr + rng.uniform(0.0, 15.0)
            x, y = zx + d * np.cos(ang), zy + d * np.sin(ang)
        else:
            a = prob.area
            side = rng.integers(4)
            d = rng.uniform(0.0, 15.0)
            x = [a[0] + d, a[1] - d][side] if side < 2 else rng.uniform(a[0], a[1])
            y = [a[2] + d, a[3] - d][side - 2] if side >= 2 else rng.uniform(a[2], a[3])
        try:
            ocp._check_start(prob, x, y)
        except ocp.OCPError:
            continue
        starts.append((x, y, rng.uniform(0, 2 * np.pi)))
    kinds = ["near-boundary"] * len(starts) + ["no landing plan"] * len(extra)
    starts = np.asarray(list(starts) + [tuple(e) for e in extra], float).reshape(-1, 3)
    try:
        from parafoil_rl.evaluation.feasibility import unavoidable

        labels = np.asarray(unavoidable(jnp.asarray(starts, jnp.float32), params), bool)
        source = "parafoil_rl.evaluation.feasibility.unavoidable"
    except ImportError:
        labels, source = None, "not available (parafoil_rl.evaluation.feasibility missing)"
    rows = []
    for i, s in enumerate(starts):
        res = ocp.plan(params, s, objective="survive", max_iter=max_iter, raise_on_failure=False)
        chk = ocp.check(res, params, s)
        verdict = (
            "feasible"
            if res.success and chk.outcome == "landed"
            else "infeasible"
            if res.status == "Infeasible_Problem_Detected"
            else "unknown"
        )
        rows.append(
            {
                "start": s.tolist(),
                "kind": kinds[i],
                "status": res.status,
                "sim_outcome": chk.outcome,
                "ocp": verdict,
                "label_unavoidable": None if labels is None else bool(labels[i]),
                "time_s": res.solve_time_s,
                "cpu_time_s": res.cpu_time_s,
            }
        )
    out = {
        "n": len(rows),
        "label_source": source,
        "ocp_verdicts": {v: sum(r["ocp"] == v for r in rows) for v in ("feasible", "infeasible", "unknown")},
        "survive_time": stats([r["time_s"] for r in rows]),
        "survive_cpu_time": stats([r["cpu_time_s"] for r in rows]),
    }
    if labels is not None:
        out["agreement"] = {
            kind: {
                f"label {'unavoidable' if lab else 'avoidable'} / ocp {v}": sum(
                    r["kind"] == kind and r["label_unavoidable"] == lab and r["ocp"] == v for r in rows
                )
                for lab in (True, False)
                for v in ("feasible", "infeasible", "unknown")
            }
            for kind in sorted(set(kinds))
        }
    out["rows"] = rows
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["env1", "env2"])
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-iter", type=int, default=300)
    ap.add_argument("--policy", default=None, help="learned planner (parafoil_rl.policy.store.load_planner)")
    ap.add_argument("--replan-flights", type=int, default=4)
    ap.add_argument("--kick-time", type=int, default=20)
    ap.add_argument("--kick-deg", type=float, default=30.0)
    ap.add_argument("--cold-every", type=int, default=10)
    ap.add_argument("--timing-repeats", type=int, default=50)
    ap.add_argument("--feasibility", type=int, default=0, help="near-boundary starts for the survive cross-check")
    ap.add_argument(
        "--feasibility-extra",
        default=None,
        help="earlier --json results: add their no_guess_converged starts to the cross-check",
    )
    ap.add_argument("--skip-comparison", action="store_true", help="only the feasibility cross-check")
    ap.add_argument("--replan-only", action="store_true", help="only the closed-loop replanning experiment")
    ap.add_argument("--json", default=None, help="write all results here")
    args = ap.parse_args(argv)

    report = {"machine": machine_line(), "args": vars(args), "scenarios": {}, "loadavg_start": os.getloadavg()}
    for name in args.scenario:
        print(f"== {name}", file=sys.stderr, flush=True)
        sc = load_scenario(name)
        params = env.make_params(sc)
        starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(args.seed), args.starts, params), np.float64)
        res: dict = {"starts": len(starts), "seed": args.seed}
        if args.feasibility:
            extra = []
            if args.feasibility_extra:
                with open(args.feasibility_extra) as f:
                    extra = json.load(f)["scenarios"].get(name, {}).get("no_guess_converged", [])
            res["feasibility"] = feasibility_check(params, args.feasibility, args.seed, args.max_iter, extra)
            print(json.dumps({k: v for k, v in res["feasibility"].items() if k != "rows"}, indent=1), flush=True)
        if args.skip_comparison:
            report["scenarios"][name] = res
            continue
        if args.replan_only:
            base = []
            for s in starts:
                try:
                    r = ocp.plan(params, s, max_iter=args.max_iter)
                    base.append(r if ocp.check(r, params, s).landed else None)
                except ocp.OCPError:
                    base.append(None)
                if sum(b is not None for b in base) >= args.replan_flights:
                    break
            res["replanning"] = replanning(
                params, starts, base, args.replan_flights, args.kick_time, args.kick_deg, args.cold_every, args.max_iter
            )
            report["scenarios"][name] = res
            print(json.dumps(res, indent=1, default=str), flush=True)
            continue

        planner = None
        if args.policy:
            from parafoil_rl.policy.store import load_planner

            planner = load_planner(args.policy, sc)
            roll = rollout.to_numpy(rollout.fly(planner.apply, planner.params, params, starts))
            pol_rows = [
                {
                    "success": True,
                    "status": "-",
                    "iterations": 0,
                    "solve_time_s": 0.0,
                    "outcome": env.OUTCOMES[int(roll.outcome[i])],
                    "error": float(roll.landing_error[i]),
                }
                for i in range(len(starts))
            ]
            res["itd3"] = summarize(pol_rows)
            one = jnp.asarray(starts[:1], jnp.float32)
            res["itd3"]["rollout_time"] = time_calls(
                lambda: jax.block_until_ready(rollout.fly(planner.apply, planner.params, params, one).landing_point),
                args.timing_repeats,
            )
            obs = env.observation(env.state_at(starts[0, 0], starts[0, 1], starts[0, 2], params), params)
            fwd = jax.jit(planner.apply)
            res["itd3"]["decision_time"] = time_calls(
                lambda: jax.block_until_ready(fwd(planner.params, obs)), args.timing_repeats * 10
            )
            guess_source = f"learned policy '{args.policy}'"
        else:
            roll = rollout.to_numpy(rollout.fly(pursuit_policy, None, params, starts))
            guess_source = "stand-in pursuit policy (benchmarks/planner_comparison.py: pursuit_policy)"
        res["policy_guess_source"] = guess_source
        res["policy_guess_rollout_crash_share"] = float(np.mean(roll.outcome != env.LANDED))
        pol_actions = [rollout_actions(roll, i) for i in range(len(starts))]

        t0 = time.perf_counter()
        ocp.plan(params, starts[0], max_iter=args.max_iter, raise_on_failure=False)
        res["ocp_first_call_s"] = time.perf_counter() - t0  # includes the one-off symbolic build
        t0 = time.perf_counter()
        runs = ocp_runs(params, starts, {"geometric": None, "policy rollout": pol_actions}, args.max_iter)
        res["ocp_wall_s"] = time.perf_counter() - t0
        res["ocp"] = {k: summarize(v) for k, v in runs.items()}
        # unavoidable-looking starts: no guess converged
        res["no_guess_converged"] = [
            starts[i].tolist()
            for i in range(len(starts))
            if not any(runs[g][i]["success"] for g in ("geometric", "policy rollout"))
        ]
        if planner is not None:
            both = [
                i
                for i in range(len(starts))
                if runs["best of guesses"][i]["outcome"] == "landed" and pol_rows[i]["outcome"] == "landed"
            ]
            res["gap_on_common_landed"] = {
                "n": len(both),
                "itd3_mean": float(np.mean([pol_rows[i]["error"] for i in both])) if both else float("nan"),
                "ocp_mean": float(np.mean([runs["best of guesses"][i]["error"] for i in both]))
                if both
                else float("nan"),
            }

        base = []
        for i, s in enumerate(starts):
            r = runs["geometric"][i]
            base.append(
                ocp.plan(params, s, max_iter=args.max_iter) if (r["success"] and r["outcome"] == "landed") else None
            )
            if sum(b is not None for b in base) >= args.replan_flights:
                break
        res["replanning"] = replanning(
            params, starts, base, args.replan_flights, args.kick_time, args.kick_deg, args.cold_every, args.max_iter
        )
        report["scenarios"][name] = res
        print(
            json.dumps({k: v for k, v in res.items() if k != "no_guess_converged"}, indent=1, default=str), flush=True
        )
    report["loadavg_end"] = os.getloadavg()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
