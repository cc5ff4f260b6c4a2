"""Score trained planners on random starts: the paper's table row, with 95% bootstrap CIs.

A test is one flight from a random start (the start distribution of docs/model.md) with the deterministic policy.
Every model is flown from the same starts (drawn from `--seed`), each start is labelled
avoidable or unavoidable (feasibility.py), and several models (seeds) are aggregated with a
hierarchical bootstrap (metrics.aggregate).

    parafoil-rl evaluate --model itd3-env1 --scenario env1 --tests 1000 --seed 123
    parafoil-rl evaluate --model runs/itd3-env1/seed_0 runs/itd3-env1/seed_1 --json out.json
    parafoil-rl evaluate --model td3-paper-env1 --shield --compare-shield   # with the safety shield, and without
    parafoil-rl evaluate --model itd3-env1 --disturbance moderate     # wind it does not know (docs/robustness.md)
    parafoil-rl evaluate --model mpc --disturbance moderate --tests 200   # a baseline: guidance, ocp or mpc

By default the planner flies unshielded (what the paper's tables measure); `--shield` flies
every decision through the safety shield (evaluation/shield.py). The result always has
`shield`, `shield_override_rate` (share of decisions the shield overrode) and
`decision_time_us` / `decision_time_p99_us` (median and 99th percentile CPU microseconds of
one compiled decision for one vehicle, shield included when on, over `TIMED_DECISIONS`
decisions drawn from the evaluated flights). `--compare-shield` also evaluates the other
setting on the same starts, under `with_shield` or `without_shield`.

With `--disturbance` every flight draws its own wind and vehicle error from a key derived from
`--seed`, so every planner evaluated with the same seed meets the same starts AND the same
disturbances. The planners see only the estimator's wind (sim/estimator.py). The result adds
`disturbance` (the resolved parameters; {} for calm) and `cep50_m` / `cep90_m`. The crash
labels (avoidable / unavoidable) are those of the nominal model.

Besides trained planners, `--model` takes three baselines, each evaluated alone:
`guidance` (planners/guidance.py), `ocp` (one optimal-control plan, flown open loop) and `mpc`
(the OCP replanned every `--replan-every` s from the estimated state and wind,
planners/mpc.py). For `ocp` and `mpc`, `decision_time_us` is the solver CPU time per decision
(amortized over the flight, symbolic solver builds excluded) and `build_time_s` the builds.
"""

from __future__ import annotations

import argparse

from parafoil_rl.evaluation import metrics
from parafoil_rl.evaluation.evaluate import MAX_TESTS, evaluate
from parafoil_rl.files import check_output_file, write_json
from parafoil_rl.policy.store import default_planner_name
from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim.scenario import load_scenario


def configure_cli(p) -> None:
    p.add_argument(
        "--model",
        nargs="+",
        help="policy: a shipped name (itd3-env1), a run folder (all its "
        "seed_N), or a policy.npz/json; several are aggregated (default: shipped itd3-SCENARIO)",
    )
    p.add_argument("--scenario", default="env1", help="scenario name or TOML path (default env1)")
    p.add_argument("--tests", type=int, default=1000, help="random starts per model (default 1000)")
    p.add_argument("--seed", type=int, default=123, help="seed of the test starts (default 123)")
    p.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="fly through the safety shield (default: --no-shield, the planner alone, as the paper's tables)",
    )
    p.add_argument(
        "--compare-shield", action="store_true", help="also evaluate the other shield setting on the same starts"
    )
    p.add_argument(
        "--disturbance",
        default=None,
        metavar="NAME_OR_PATH",
        help="fly under wind and vehicle errors the planner does not know: calm, moderate, strong, or a TOML file "
        "(docs/robustness.md); every planner with the same --seed meets the same draws (default: none)",
    )
    p.add_argument(
        "--replan-every",
        type=int,
        default=None,
        metavar="S",
        help="with --model mpc: replan every S seconds (default: planners/mpc.REPLAN_EVERY)",
    )
    p.add_argument("--json", help="also write the result to this JSON file")


def run_cli(args) -> int:
    if not 1 <= args.tests <= MAX_TESTS:
        raise ValueError(f"--tests must lie in 1..{MAX_TESTS}, got {args.tests}")
    if args.json:
        check_output_file(args.json, "--json")
    if args.replan_every is not None and not 1 <= args.replan_every <= 1000:
        raise ValueError(f"--replan-every must lie in 1..1000 seconds, got {args.replan_every}")
    scenario = load_scenario(args.scenario)
    dist = disturbance_model.load_disturbance(args.disturbance)  # a bad file fails before any flight
    models = args.model or [default_planner_name(scenario)]
    result = evaluate(
        models, scenario, args.tests, args.seed, args.shield, args.compare_shield, dist, args.replan_every
    )
    label = models[0] if len(models) == 1 else f"{len(result['models'])} models"
    where = "" if args.disturbance is None else f", disturbance {dist.name}"
    print(f"{scenario.name}: {label}, {args.tests} tests (seed {args.seed}{where}), 95% bootstrap CIs")
    rows = [(label + (" + shield" if result["shield"] else ""), result["aggregate"])]
    for key in ("with_shield", "without_shield"):
        if key in result:
            rows.append((label + (" + shield" if key == "with_shield" else ""), result[key]["aggregate"]))
    print(metrics.format_table(rows))
    agg = result["aggregate"]
    print(
        f"CEP50 {metrics.format_cell(agg['cep50_m'], False)}, CEP90 {metrics.format_cell(agg['cep90_m'], False)} (landed flights)"
    )
    if "planner" in result:  # a baseline
        print(f"one decision {result['decision_time_us']:.0f} µs CPU ({result['decision_time_note']})")
    for r in (
        [] if "planner" in result else [result] + [result[k] for k in ("with_shield", "without_shield") if k in result]
    ):
        print(
            f"shield {'on ' if r['shield'] else 'off'}: overrode {100 * r['shield_override_rate']:.2f}% of decisions; "
            f"one decision {r['decision_time_us']:.0f} µs CPU median, {r['decision_time_p99_us']:.0f} µs p99 "
            f"(batch of one, {r['timed_decisions']} decisions)"
        )
    if args.json:
        print(f"wrote {write_json(args.json, result)}")  # NaN (no landing) -> null
    return 0
