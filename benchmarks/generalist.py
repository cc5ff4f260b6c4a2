"""A generalist planner on scenarios it has never seen (docs/generalist.md).

    python benchmarks/generalist.py --model results/policies/itd3-general --ship src/parafoil_rl/zoo

`--model` is one policy or a folder of `seed_N` policies (every seed is scored). For each seed:

- **held-out**: `--scenarios` scenarios sampled from the shipped ranges with `--seed` (2027:
  never a training seed; training draws its scenarios from the training key stream), each
  flown from `--starts` random starts (scenario i's starts from key fold_in(seed, i)), with
  the unavoidable starts labelled; aggregated with the hierarchical bootstrap (scenarios, then
  starts);
- **zero-shot**: env1 and env2, 1000 starts (seed 123), against the specialists `itd3-env1`,
  `itd3-env2`;
- **validation**: `--val-scenarios` other scenarios (seed 7) x `--val-starts` starts, flown under
  each of `--val-conditions` (default calm; `moderate` flies each start in its own draw, keys from
  seed 8), on which the seed to ship is picked (the mean over the conditions of LR10 minus twice
  the avoidable crash rate, then the error, as `reproduce` picks), never on the held-out
  scenarios. `--baseline MODEL` scores the planner shipped now on the same flights; `--ship`
  then ships only a seed that scores higher.

For the picked seed it also flies **the OCP** (one plan, open loop, as `evaluate --model ocp`)
on the first `--ocp-starts` starts of the first `--ocp-scenarios` held-out scenarios, beside
the generalist on the same starts; times `--timed` single decisions of the generalist (batch
of one, compiled, CPU time; pin the process with `taskset -c 0` for the number to quote);
draws the worst 10 held-out scenarios; and, with `--ship DIR`, ships it as DIR/itd3-general.
Writes results/generalist/ (or `--out`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np
from _common import machine_line

from parafoil_rl.evaluation import metrics, rollout, shield
from parafoil_rl.evaluation.evaluate import evaluate, expand_models
from parafoil_rl.evaluation.feasibility import unavoidable
from parafoil_rl.files import json_clean
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env, sampler
from parafoil_rl.sim.scenario import load_scenario

OUT = Path("results/generalist")
_random_starts = jax.jit(rollout.random_starts, static_argnums=1)
_LABELS: dict[tuple, np.ndarray] = {}  # unavoidable-start labels of a sampled set's starts
CONDITIONS = {  # name: (shielded, disturbance)
    "calm": (False, None),
    "calm_shielded": (True, None),
    "moderate": (False, "moderate"),
    "moderate_shielded": (True, "moderate"),
    "strong": (False, "strong"),
    "strong_shielded": (True, "strong"),
}


def compact(obj):
    """`obj` without the bootstrap's per-scenario copies (`per_model`: the rows hold them) and with
    floats to 6 significant digits: the results files stay small (results/ has a size budget)."""
    if isinstance(obj, dict):
        return {k: compact(v) for k, v in obj.items() if k != "per_model"}
    if isinstance(obj, (list, tuple)):
        return [compact(v) for v in obj]
    if isinstance(obj, float):
        return float(f"{obj:.6g}")
    return obj


def scenario_starts(params: env.EnvParams, n: int, seed: int, index: int) -> np.ndarray:
    """The (n, 3) starts of scenario `index` of a sampled set: independent across scenarios."""
    return np.asarray(_random_starts(jax.random.fold_in(jax.random.PRNGKey(seed), index), n, params))


_shielded = jax.jit(rollout.rollout, static_argnums=(0, 4, 5))  # the shield config is static; params traced


def _padded(params: env.EnvParams) -> env.EnvParams:
    """`params` with MAX_ZONES zone rows (padding: radius -1), so that every scenario shares one compile."""
    z = np.asarray(params.zones)
    pad = np.tile(np.asarray([[0.0, 0.0, -1.0]], np.float32), (max(0, sampler.MAX_ZONES - len(z)), 1))
    return params._replace(zones=jax.device_put(np.concatenate([z, pad]).astype(np.float32)))


def _in_wind(calm: env.EnvParams, disturbance: str | None, seed: int, index: int, n: int):
    """(params, keys) of scenario `index`'s first `n` flights under `disturbance` (None: calm, no
    keys): the same draws for every planner and every condition of a benchmark run."""
    if disturbance is None:
        return calm, None
    keys = env.disturbance_keys(jax.random.fold_in(jax.random.PRNGKey(seed + 1), index), n)
    return env.with_disturbance(calm, disturbance), keys


def _fly_one_program(planner, params: env.EnvParams, starts, keys, shielded: bool, n_steps: int):
    """`planner` from `starts` over six zone slots (`_padded`), through the shield with `shielded`:
    one compiled program for every scenario of the ranges. A numpy Rollout."""
    params = _padded(params)
    states = rollout.starts_to_states(starts, params, keys)
    cfg = shield.config_for(params) if shielded else None
    return rollout.to_numpy(_shielded(planner.apply, planner.params, params, states, n_steps, cfg))


def held_out(
    model: str,
    n: int,
    starts: int,
    seed: int,
    prefix: str = "heldout",
    shielded: bool = False,
    disturbance: str | None = None,
    padded: bool = False,
) -> dict:
    """Fly `model` on `n` sampled scenarios x `starts` starts; per-scenario arrays and summaries.

    `shielded` flies every action through the shield (the robust one under a disturbance);
    `disturbance` (a shipped name) flies each start in its own draw of it (keys from seed + 1,
    scenario i), the same draws for every model. The starts and labels are the calm ones. Either,
    or `padded`, flies one compiled program over six zone slots (`_padded`)."""
    planner = load_planner(model)
    ranges = sampler.load_ranges()
    scenarios = sampler.sample_scenarios(n, seed, ranges, prefix=prefix)
    per, flights = [], []
    padded = padded or shielded or disturbance is not None
    for i, s in enumerate(scenarios):
        params = planner.params_for(s)
        st = scenario_starts(params, starts, seed, i)
        key = (prefix, seed, i, starts)  # the same starts for every model: label them once
        if key not in _LABELS:
            _LABELS[key] = unavoidable(st, params)
        params, keys = _in_wind(params, disturbance, seed, i, starts)
        # one rollout length for every scenario (the longest flight of the ranges), so one compile
        n_steps = sampler.max_steps(ranges, params if disturbance is not None else None)
        if padded:
            r = _fly_one_program(planner, params, st, keys, shielded, n_steps)
        else:
            states = rollout.starts_to_states(st, params)
            r = rollout.to_numpy(rollout.rollout(planner.apply, planner.params, params, states, n_steps))
        per.append({"outcome": r.outcome, "landing_error": r.landing_error, "unavoidable": _LABELS[key]})
        flights.append({"starts": st, "landing_point": r.landing_point, "overridden": int(r.overridden.sum())})
        if padded:
            print(f"  scenario {i + 1}/{n}", file=sys.stderr, flush=True)
    return {"scenarios": scenarios, "per": per, "flights": flights}


def _lr10_of_avoidable(per: list[dict]) -> float:
    avoidable = np.concatenate([~p["unavoidable"] for p in per])
    lr10 = np.concatenate(
        [(p["outcome"] == env.LANDED) & (np.nan_to_num(p["landing_error"], nan=1e9) < 10) for p in per]
    )
    return float(lr10[avoidable].mean())


def pooled(per: list[dict]) -> dict:
    """`metrics.summarize` of every flight of `per` together (CEP50/90 as one distribution of misses)."""
    return metrics.summarize(
        *(np.concatenate([p[k] for p in per]) for k in ("outcome", "landing_error", "unavoidable"))
    )


def summary(run: dict) -> dict:
    """JSON-ready: the aggregate over scenarios, LR10 of the avoidable starts, per-scenario rows."""
    agg = metrics.aggregate(run["per"])
    rows = [
        {"scenario": s.name, "zones": len(s.zones), **metrics.summarize(**p)}
        for s, p in zip(run["scenarios"], run["per"])
    ]
    return {
        "aggregate": {k: v for k, v in agg.items() if isinstance(v, dict)},
        "lr10_of_avoidable_starts": _lr10_of_avoidable(run["per"]),
        "pooled": pooled(run["per"]),
        "per_scenario": rows,
    }


def validation_score(runs: list[dict]) -> tuple[float, float]:
    """One model's validation score over its conditions' runs: the mean over the conditions of LR10
    minus twice the avoidable crash rate, then the lower mean error (reproduce's rule, per condition)."""
    lr, err = [], []
    for v in runs:
        m = metrics.summarize(
            np.concatenate([p["outcome"] for p in v["per"]]),
            np.concatenate([p["landing_error"] for p in v["per"]]),
            np.concatenate([p["unavoidable"] for p in v["per"]]),
        )
        lr.append(m["lr10"] - 2.0 * m["avoidable_crash_rate"])
        err.append(np.nan_to_num(m["mean_landing_error_m"], nan=1e9))
    return float(np.mean(lr)), -float(np.mean(err))


def pick(validation: list[list[dict]]) -> int:
    """Index of the seed to ship: the best `validation_score` over each seed's condition runs."""
    scores = [validation_score(v) for v in validation]
    return max(range(len(validation)), key=lambda i: scores[i])


def validate(model: str, names: list[str], n: int, starts: int) -> list[dict]:
    """`model` on the validation scenarios (seed 7) under each of `names` (CONDITIONS), in order."""
    return [
        held_out(model, n, starts, 7, prefix="validation", shielded=CONDITIONS[c][0], disturbance=CONDITIONS[c][1])
        for c in names
    ]


def ocp_on(run: dict, n_scenarios: int, n_starts: int, seed: int) -> dict:
    """The OCP (open loop, as `evaluate --model ocp`) on the first starts of the first scenarios,
    and the generalist's own flights from exactly those starts."""
    from parafoil_rl.planners import mpc

    ocp_per, gen_per, cpu, build, failed = [], [], 0.0, 0.0, 0
    for i, s in enumerate(run["scenarios"][:n_scenarios]):
        params = env.make_params(s)
        st = scenario_starts(params, n_starts, seed, i)  # the first n_starts of the generalist's starts
        flights = [mpc.fly(params, st[j], None, None) for j in range(n_starts)]
        cpu += sum(f.cpu_s for f in flights)
        build += sum(f.build_s for f in flights)
        failed += sum(f.failed_solves for f in flights)
        labels = run["per"][i]["unavoidable"][:n_starts]
        ocp_per.append(
            {
                "outcome": np.array([f.outcome for f in flights]),
                "landing_error": np.array([f.landing_error for f in flights]),
                "unavoidable": labels,
            }
        )
        g = run["per"][i]
        gen_per.append({k: g[k][:n_starts] for k in ("outcome", "landing_error", "unavoidable")})
        print(f"  OCP scenario {i + 1}/{n_scenarios}", file=sys.stderr, flush=True)
    flights = n_scenarios * n_starts
    return {
        "scenarios": n_scenarios,
        "starts": n_starts,
        "ocp": {k: v for k, v in metrics.aggregate(ocp_per).items() if isinstance(v, dict)},
        "generalist": {k: v for k, v in metrics.aggregate(gen_per).items() if isinstance(v, dict)},
        "ocp_lr10_of_avoidable_starts": _lr10_of_avoidable(ocp_per),
        "generalist_lr10_of_avoidable_starts": _lr10_of_avoidable(gen_per),
        "ocp_solver_cpu_s_per_flight": cpu / flights,
        "ocp_build_s_per_flight": build / flights,
        "ocp_failed_solves": failed,
    }


def conditions(model: str, names: list[str], n: int, starts: int, seed: int) -> dict:
    """`model` on the held-out scenarios under each of `names` (CONDITIONS): summaries, the
    per-scenario rows and the shield's override count, one JSON-ready dict per condition."""
    out = {}
    for name in names:
        shielded, disturbance = CONDITIONS[name]
        t0 = time.process_time()
        run = held_out(model, n, starts, seed, shielded=shielded, disturbance=disturbance, padded=True)
        out[name] = {
            **summary(run),
            "overridden_steps": sum(f["overridden"] for f in run["flights"]),
            "cpu_s": time.process_time() - t0,
        }
        print(_condition_row(name, out[name], n * starts), flush=True)  # as conditions.md will show it
    return out


def mpc_on(
    model: str, n_scenarios: int, n_starts: int, seed: int, starts: int, disturbance: str, reuse: dict | None = None
) -> dict:
    """The MPC (replanning every 2 s, on the estimate) and `model` unshielded and shielded, on the
    same flights: the first `n_starts` of each of the first `n_scenarios` held-out scenarios'
    `starts` starts and disturbance draws (those of `conditions`). `reuse`, an earlier result of
    this function on the same flights, gives the MPC's rows without flying it again (it does not
    depend on `model`, and IPOPT is deterministic): only `model` is flown."""
    from parafoil_rl.planners import mpc

    if reuse is not None:
        same = {"disturbance": disturbance, "scenarios": n_scenarios, "starts": n_starts, "seed": seed}
        if any(reuse.get(k) != v for k, v in same.items()) or reuse.get("start_pool", starts) != starts:
            raise SystemExit(f"--mpc-from: its flights are not these ({same}, {starts} starts per scenario)")
    planner = load_planner(model)
    ranges = sampler.load_ranges()
    scenarios = sampler.sample_scenarios(n_scenarios, seed, ranges, prefix="heldout")
    per = {"mpc": [], "generalist": [], "generalist_shielded": []}
    cpu, decisions, failed = 0.0, 0, 0
    for i, s in enumerate(scenarios):
        calm = planner.params_for(s)
        every = scenario_starts(calm, starts, seed, i)
        key = ("heldout", seed, i, starts)
        if key not in _LABELS:
            _LABELS[key] = unavoidable(every, calm)
        labels, st = _LABELS[key][:n_starts], every[:n_starts]
        params, keys = _in_wind(calm, disturbance, seed, i, starts)
        keys = keys[:n_starts]
        n_steps = sampler.max_steps(ranges, params)
        for name, shielded in (("generalist", False), ("generalist_shielded", True)):
            r = _fly_one_program(planner, params, st, keys, shielded, n_steps)
            per[name].append({"outcome": r.outcome, "landing_error": r.landing_error, "unavoidable": labels})
        if reuse is not None:
            continue
        solver_params = env.with_disturbance(env.make_params(s), disturbance)
        flights = [mpc.fly(solver_params, st[j], keys[j]) for j in range(n_starts)]
        cpu += sum(f.cpu_s for f in flights)
        decisions += sum(f.decisions for f in flights)
        failed += sum(f.failed_solves for f in flights)
        per["mpc"].append(
            {
                "outcome": np.array([f.outcome for f in flights]),
                "landing_error": np.array([f.landing_error for f in flights]),
                "unavoidable": labels,
            }
        )
        print(f"  MPC scenario {i + 1}/{n_scenarios}", file=sys.stderr, flush=True)
    out = {
        k: {"aggregate": {m: v for m, v in metrics.aggregate(rows).items() if isinstance(v, dict)}}
        for k, rows in per.items()
        if rows
    }
    for k, rows in per.items():
        if rows:
            out[k]["lr10_of_avoidable_starts"] = _lr10_of_avoidable(rows)
            out[k]["pooled"] = pooled(rows)
    if reuse is None:
        out["mpc"]["solver_cpu_s_per_decision"] = cpu / max(decisions, 1)
        out["mpc"]["failed_solves"] = failed
    else:
        out["mpc"] = {**reuse["mpc"], "reused_from": reuse.get("model", "")}
    run = {"disturbance": disturbance, "scenarios": n_scenarios, "starts": n_starts, "start_pool": starts}
    return {**run, **out}


def _condition_row(label: str, c: dict, flights: int) -> str:
    a, q = c["aggregate"], c["pooled"]
    crash = a["avoidable_crash_rate"]
    m = lambda v: "-" if v != v else f"{v:.1f} m"  # noqa: E731 (NaN: nothing landed)
    return (
        f"| {label} | {flights} | {100 * c['lr10_of_avoidable_starts']:.1f}% | {100 * crash['mean']:.1f}% "
        f"[{100 * crash['lo']:.1f}, {100 * crash['hi']:.1f}] | {m(q['mean_landing_error_m'])} | "
        f"{m(q['cep50_m'])} | {m(q['cep90_m'])} |"
    )


def conditions_table(saved: dict) -> str:
    """The markdown table of OUT/conditions.json (what docs/generalist.md quotes): one row per
    condition, then the MPC comparison's rows; CEPs over all landed flights pooled."""
    lines = [
        "| condition | flights | LR10 of the avoidable starts | avoidable crashes [95% CI] | mean error | CEP50 | CEP90 |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in CONDITIONS:
        if "scenarios" in saved.get(name, {}):  # a condition only timed (--timing-only) has no flights
            c = saved[name]
            lines.append(_condition_row(name.replace("_", ", "), c, c["scenarios"] * c["starts"]))
    if "moderate_mpc" in saved:
        c = saved["moderate_mpc"]
        n = c["scenarios"] * c["starts"]
        for key, label in (
            ("mpc", "MPC"),
            ("generalist", "generalist"),
            ("generalist_shielded", "generalist, shielded"),
        ):
            lines.append(_condition_row(f"moderate, same flights: {label}", c[key], n))
    return "\n".join(lines)


def decision_times(
    model: str, run: dict, n_scenarios: int, per_scenario: int, seed: int, condition: str = "calm"
) -> dict:
    """CPU µs of single decisions (observation + policy, and the shield where `condition` has it;
    compiled, batch of one), drawn from the generalist's flights in the first held-out scenarios
    under `condition` (CONDITIONS; its disturbance draws as `held_out`'s)."""
    shielded, disturbance = CONDITIONS[condition]
    planner = load_planner(model)
    times = []
    for i, s in enumerate(run["scenarios"][:n_scenarios]):
        params = planner.params_for(s)
        st = scenario_starts(params, 20, seed, i)
        params, keys = _in_wind(params, disturbance, seed, i, 20)
        if condition == "calm":  # as the calm timing was first measured
            r = rollout.to_numpy(rollout.fly(planner.apply, planner.params, params, st))
        else:  # one compiled flight for every scenario
            r = _fly_one_program(planner, params, st, keys, shielded, sampler.max_steps(sampler.load_ranges(), params))
            params = _padded(params)  # the decisions see the zones the flight saw
        states = shield.sample_decisions(r, per_scenario, seed=i)
        times.append(shield.decision_times_us(planner.apply, planner.params, params, states, shielded))
    t = np.concatenate(times)
    return {"decisions": int(t.size), "median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99))}


def draw_worst(run: dict, rows: list[dict]) -> list[Path]:
    """Each scenario with its starts coloured by outcome and the landing points: where it fails."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from parafoil_rl.sim.render import draw_scenario

    index = {s.name: i for i, s in enumerate(run["scenarios"])}
    (OUT / "worst").mkdir(parents=True, exist_ok=True)
    for old in (OUT / "worst").glob("*"):
        old.unlink()
    paths = []
    for r in rows:
        i = index[r["scenario"]]
        s, p, f = run["scenarios"][i], run["per"][i], run["flights"][i]
        sampler.write_scenario(s, OUT / "worst" / f"{s.name}.toml")
        fig = Figure(figsize=(5.5, 5.5), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(111)
        draw_scenario(ax, s)
        landed = p["outcome"] == env.LANDED
        hit = landed & (np.nan_to_num(p["landing_error"], nan=1e9) < 10)
        kinds = (
            (hit, "tab:green", "start: LR10"),
            (landed & ~hit, "tab:orange", "start: landed > 10 m"),
            (~landed & ~p["unavoidable"], "tab:red", "start: avoidable crash"),
            (~landed & p["unavoidable"], "0.5", "start: unavoidable"),
        )
        for mask, colour, label in kinds:
            if mask.any():
                ax.scatter(f["starts"][mask, 0], f["starts"][mask, 1], s=9, c=colour, label=label, zorder=3)
        if landed.any():
            lp = f["landing_point"][landed]
            ax.scatter(lp[:, 0], lp[:, 1], s=14, marker="x", c="k", lw=0.8, label="landing point", zorder=4)
        w = s.wind
        ax.set_title(
            f"{s.name}: {len(s.zones)} zones, {s.altitude:.0f} m, wind ({w[0]:.1f}, {w[1]:.1f}) m/s\n"
            f"LR10 {r['lr10']:.0%}, avoidable crashes {r['avoidable_crash_rate']:.0%}",
            fontsize=8,
        )
        ax.legend(fontsize=6, loc="upper right")
        path = OUT / "worst" / f"{s.name}.png"
        fig.savefig(path)
        small_png(path)
        paths.append(path)
    return paths


def small_png(path: Path, colours: int = 64) -> None:
    """Rewrite the figure at `path` with a palette of `colours` (a third of the bytes; results/ has
    a size budget). Pillow comes with matplotlib."""
    from PIL import Image

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colours, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def trained_by(config: dict, seed: int) -> str:
    """The `train` command line of a generalist's config (its scenario ranges, network and length)."""
    hidden = "" if list(config.get("hidden", [64, 64])) == [64, 64] else f' --set "hidden={list(config["hidden"])}"'
    wind = ""
    if config.get("disturbance"):
        lo, hi = config["disturbance_level_min"], config["disturbance_level_max"]
        wind = f" --disturbance {config['disturbance']} --disturbance-levels {lo:g} {hi:g}"
    return (
        f"parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges={config['scenario_ranges']}{hidden}"
        f"{wind} --episodes {config['episodes']} --seeds {seed}"
    )


def ship(model: str, seed: int, result: dict, dest_root: Path) -> Path:
    """Copy the picked seed to DEST/itd3-general with reproduce's manifest fields."""
    from parafoil_rl.experiments.reproduce import check_case
    from parafoil_rl.learn.training_run import git_commit
    from parafoil_rl.policy import checkpoint as ckpt

    planner = load_planner(model)
    manifest = {k: v for k, v in planner.manifest.items() if k not in ("arrays", "sha256")}
    agg = result["held_out"][str(seed)]["aggregate"]
    manifest.update(
        {
            "shipped_name": "itd3-general",
            "command": result["command"],
            "commit": git_commit(),
            "trained_by": trained_by(manifest["config"], seed),
            "reward_kind": (manifest.get("scenario") or {}).get("reward", {}).get("kind", "precision"),
            "selected_on": f"validation scenarios seed {result['validation']['seed']}, "
            f"{result['validation']['scenarios']} x {result['validation']['starts']} starts, "
            + " and ".join(result["validation"]["conditions"]),
            "metrics": {
                **{k: agg[k]["mean"] for k in metrics.METRICS if k in agg},
                "tests": result["scenarios"] * result["starts"],
            },
            "metrics_tests": result["scenarios"] * result["starts"],
            "metrics_seed": result["seed"],
            "metrics_note": f"held-out sampled scenarios: {result['scenarios']} x {result['starts']} starts",
        }
    )
    manifest["check_case"] = check_case(Path(model) / "policy", "env1")
    dest = dest_root / "itd3-general"
    dest.mkdir(parents=True, exist_ok=True)
    return ckpt.save(dest / "policy", planner.params, manifest)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True, help="a policy, or a folder of seed_N policies")
    p.add_argument("--scenarios", type=int, default=200)
    p.add_argument("--starts", type=int, default=100)
    p.add_argument("--seed", type=int, default=2027)
    p.add_argument("--tests", type=int, default=1000, help="starts for the env1 / env2 zero-shot comparison")
    p.add_argument("--val-scenarios", type=int, default=50)
    p.add_argument("--val-starts", type=int, default=20)
    p.add_argument(
        "--val-conditions",
        nargs="+",
        choices=sorted(CONDITIONS),
        default=["calm"],
        help="the conditions the seed to ship is picked under (the mean of their scores; default calm)",
    )
    p.add_argument(
        "--baseline",
        metavar="MODEL",
        help="the planner shipped now: scored on the same validation flights, and --ship ships only a seed that "
        "scores higher",
    )
    p.add_argument("--ocp-scenarios", type=int, default=50)
    p.add_argument("--ocp-starts", type=int, default=4)
    p.add_argument("--timed", type=int, default=300, help="single decisions to time (10 scenarios)")
    p.add_argument("--ship", metavar="DIR", help="ship the picked seed as DIR/itd3-general")
    p.add_argument("--out", default="results/generalist", help="where the results go (default results/generalist)")
    p.add_argument(
        "--timing-only",
        action="store_true",
        help="only time --timed decisions of --model (one policy) on the first 10 held-out scenarios, and add "
        "them to OUT/generalist.json as decision_time_quiet (run it pinned, on a quiet machine); with "
        "--conditions, the decisions (shield included) under each, into OUT/conditions.json",
    )
    p.add_argument(
        "--conditions",
        nargs="+",
        choices=sorted(CONDITIONS),
        help="only fly --model (one policy) on the held-out scenarios under these conditions, and write "
        "OUT/conditions.json (calm: as the held-out table, one compile; calm_shielded: through the shield; moderate, strong: in that shipped disturbance; "
        "_shielded: through the robust shield)",
    )
    p.add_argument(
        "--mpc",
        nargs=2,
        type=int,
        metavar=("SCENARIOS", "STARTS"),
        help="only fly the MPC and --model (one policy, unshielded and shielded) in the moderate disturbance on "
        "the first STARTS starts of the first SCENARIOS held-out scenarios, and add them to OUT/conditions.json",
    )
    p.add_argument(
        "--mpc-from",
        metavar="FILE",
        help="with --mpc: take the MPC's rows from FILE (an earlier conditions.json's moderate_mpc on the same "
        "flights) instead of flying it again",
    )
    args = p.parse_args(argv)
    global OUT
    OUT = Path(args.out)
    OUT.mkdir(parents=True, exist_ok=True)
    if args.timing_only:
        run = held_out(args.model, 10, 20, args.seed)
        for name in args.conditions or ["calm"]:
            timing = decision_times(args.model, run, 10, max(1, args.timed // 10), args.seed, name)
            timing.update(model=args.model, machine=machine_line(), load_before=os.getloadavg()[0])
            file = OUT / ("generalist.json" if args.conditions is None else "conditions.json")
            saved = json.loads(file.read_text()) if file.exists() else {}
            if args.conditions is None:
                saved["decision_time_quiet"] = timing
            else:
                saved.setdefault(name, {})["decision_time"] = timing
            file.write_text(json.dumps(compact(json_clean(saved)), indent=1))
            print(
                f"{name} decision: median {timing['median_us']:.1f} µs, p99 {timing['p99_us']:.1f} µs ({timing['decisions']})"
            )
        return 0
    if args.conditions or args.mpc:
        t0 = time.time()
        if args.mpc:
            reuse = json.loads(Path(args.mpc_from).read_text())["moderate_mpc"] if args.mpc_from else None
            res = {"moderate_mpc": mpc_on(args.model, *args.mpc, args.seed, args.starts, "moderate", reuse)}
        else:
            res = conditions(args.model, args.conditions, args.scenarios, args.starts, args.seed)
        path = OUT / "conditions.json"
        saved = json.loads(path.read_text()) if path.exists() else {}
        meta = {"model": args.model, "seed": args.seed, "scenarios": args.scenarios, "starts": args.starts}
        saved.update({k: {**meta, **v, "wall_s": time.time() - t0, "machine": machine_line()} for k, v in res.items()})
        path.write_text(json.dumps(compact(json_clean(saved)), indent=1))
        (OUT / "conditions.md").write_text(conditions_table(saved) + "\n")
        print(conditions_table(saved))
        return 0
    models = expand_models([args.model])
    seeds = [int(Path(m).name.split("_")[1]) if Path(m).name.startswith("seed_") else 0 for m in models]
    t0 = time.time()
    runs = {s: held_out(m, args.scenarios, args.starts, args.seed) for s, m in zip(seeds, models)}
    val = [validate(m, args.val_conditions, args.val_scenarios, args.val_starts) for m in models]
    best = pick(val)
    best_seed, best_model = seeds[best], models[best]
    result: dict = {
        "models": models,
        "seed": args.seed,
        "scenarios": args.scenarios,
        "starts": args.starts,
        "held_out": {str(s): summary(r) for s, r in runs.items()},
        "validation": {
            "seed": 7,
            "scenarios": args.val_scenarios,
            "starts": args.val_starts,
            "per_seed": {str(s): summary(v[0])["aggregate"] for s, v in zip(seeds, val)},
            "conditions": args.val_conditions,
            "per_seed_conditions": {
                str(s): {c: summary(r)["aggregate"] for c, r in zip(args.val_conditions, v)} for s, v in zip(seeds, val)
            },
            "score": {str(s): validation_score(v)[0] for s, v in zip(seeds, val)},
        },
        "best_seed": best_seed,
        "command": "python benchmarks/generalist.py " + " ".join(sys.argv[1:] if argv is None else argv),
    }
    if args.baseline:
        base = validate(args.baseline, args.val_conditions, args.val_scenarios, args.val_starts)
        result["validation"]["baseline"] = {
            "model": args.baseline,
            "per_condition": {c: summary(r)["aggregate"] for c, r in zip(args.val_conditions, base)},
            "score": validation_score(base)[0],
        }
    # over seeds: every seed's per-scenario results pooled, the bootstrap over (seed, scenario)
    pooled = [p for r in runs.values() for p in r["per"]]
    result["over_seeds"] = {k: v for k, v in metrics.aggregate(pooled).items() if isinstance(v, dict)}
    result["over_seeds_lr10_of_avoidable_starts"] = _lr10_of_avoidable(pooled)
    zero_shot = {}
    for sc in ("env1", "env2"):
        scenario = load_scenario(sc)
        zero_shot[sc] = {
            "generalist": evaluate(models, scenario, args.tests, 123, shield=False).to_dict(),
            "shipped_generalist": evaluate([best_model], scenario, args.tests, 123, shield=False).to_dict(),
            "specialist": evaluate([f"itd3-{sc}"], scenario, args.tests, 123, shield=False).to_dict(),
        }
    result["zero_shot"] = zero_shot
    worst = sorted(result["held_out"][str(best_seed)]["per_scenario"], key=lambda r: r["lr10"])[:10]
    result["worst"] = worst
    draw_worst(runs[best_seed], worst)
    if args.ocp_scenarios > 0:
        result["ocp"] = ocp_on(runs[best_seed], args.ocp_scenarios, args.ocp_starts, args.seed)
    if args.timed > 0:
        result["decision_time"] = decision_times(best_model, runs[best_seed], 10, max(1, args.timed // 10), args.seed)
    result["wall_s"] = time.time() - t0
    (OUT / "generalist.json").write_text(json.dumps(compact(json_clean(result)), indent=1))
    rows = [(f"held-out, seed {s}", result["held_out"][str(s)]["aggregate"]) for s in seeds]
    rows.append((f"held-out, {len(seeds)} seeds pooled", result["over_seeds"]))
    for sc, z in zero_shot.items():
        rows += [
            (f"{sc}: generalist, {len(seeds)} seeds", z["generalist"]["aggregate"]),
            (f"{sc}: generalist seed {best_seed} (picked on validation)", z["shipped_generalist"]["aggregate"]),
            (f"{sc}: itd3-{sc}", z["specialist"]["aggregate"]),
        ]
    if "ocp" in result:
        o = result["ocp"]
        rows += [
            (f"OCP, {o['scenarios']} held-out x {o['starts']} starts", o["ocp"]),
            (f"generalist seed {best_seed}, same starts", o["generalist"]),
        ]
    lines = [metrics.format_table(rows), ""]
    for s in seeds:
        lines.append(
            f"LR10 of the avoidable held-out starts, seed {s}: {result['held_out'][str(s)]['lr10_of_avoidable_starts']:.1%}"
        )
    v = result["validation"]
    scores = ", ".join(f"seed {s} {100 * x:.1f}" for s, x in v["score"].items())
    lines.append(f"Picked on validation (seed 7; {' + '.join(args.val_conditions)}): seed {best_seed} ({scores})")
    if "baseline" in v:
        lines.append(f"Baseline {args.baseline} on the same validation flights: {100 * v['baseline']['score']:.1f}")
    if "ocp" in result:
        o = result["ocp"]
        lines.append(
            f"OCP: LR10 of the avoidable starts {o['ocp_lr10_of_avoidable_starts']:.1%} (generalist "
            f"{o['generalist_lr10_of_avoidable_starts']:.1%}); {o['ocp_solver_cpu_s_per_flight']:.2f} s solver CPU "
            f"+ {o['ocp_build_s_per_flight']:.2f} s build per flight; {o['ocp_failed_solves']} failed solves"
        )
    if "decision_time" in result:
        d = result["decision_time"]
        lines.append(
            f"Generalist decision: median {d['median_us']:.0f} µs, p99 {d['p99_us']:.0f} µs ({d['decisions']} decisions)"
        )
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if args.ship and "baseline" in v and v["baseline"]["score"] >= v["score"][str(best_seed)]:
        print(f"not shipped: the baseline {args.baseline} scores at least as high on validation", file=sys.stderr)
    elif args.ship:
        print(f"shipped {ship(best_model, best_seed, result, Path(args.ship))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
