"""Score policies on random starts: the paper's table row, with 95% bootstrap CIs, one row per model.

A test is one flight from a random start (the start distribution of docs/model.md) with the
deterministic policy. Every model is flown from the same starts (drawn from `--seed`), and each
start is labelled avoidable or unavoidable (feasibility.py). Each `--model` is one row of the
table; the seeds of one planner are pooled into one row (a hierarchical bootstrap over models
and tests, metrics.aggregate) only when grouped: a run folder holding seed_N folders, or
`--group`, which pools every `--model` given.

    parafoil-rl evaluate --model itd3-env1 --scenario env1 --tests 1000 --seed 123
    parafoil-rl evaluate --model itd3-env1 ddpg-paper-env1 guidance   # three rows, the same starts
    parafoil-rl evaluate --model runs/itd3-env1 --out eval/          # a run folder: its seeds pooled
    parafoil-rl evaluate --model runs/a/seed_0 runs/a/seed_1 --group  # the same, named one by one
    parafoil-rl evaluate --model td3-paper-env1 --no-shield           # the planner alone (the paper's tables)
    parafoil-rl evaluate --model td3-paper-env1 --compare-shield      # with the safety shield, and without
    parafoil-rl evaluate --model planner.onnx --disturbance moderate   # wind it does not know (the shield on the estimate)
    parafoil-rl evaluate --model mpc --disturbance moderate --tests 200   # a baseline: guidance, ocp or mpc
    parafoil-rl evaluate --model itd3-env1 --plant 6dof --no-shield   # on the 6-DOF plant (docs/plant.md)

`--model` takes a shipped name (itd3-env1), a run folder, a policy.npz/json, a baseline
(`guidance`, planners/guidance.py; `ocp`, one optimal-control plan flown open loop; `mpc`, the
OCP replanned every `--replan-every` s from the estimated state and wind, planners/mpc.py), an
ONNX file (`parafoil-rl export`; needs onnxruntime; flown with its metadata's `wind_aware`, and a
warning on a scenario of other content than the one it was exported for), an SB3 model file (.zip; needs
stable-baselines3) or `package.module:function`, a Python callable mapping an (N, 34) array of
observations to an (N, 1) array of actions (docs/python-api.md).

Every decision flies through the safety shield by default (evaluation/shield.py), as in `plan`
and `demo`; `--no-shield` flies the planner alone, which is what the paper's tables measure.
`ocp` and `mpc` fly their solver's plan, never shielded. Each row has `shield`,
`shield_override_rate` (share of decisions the shield overrode) and `decision_time_us` /
`decision_time_p99_us` (median and 99th percentile CPU microseconds of one decision for one
vehicle, shield included when on, over `TIMED_DECISIONS` decisions drawn from the evaluated
flights; for `ocp` and `mpc` the solver CPU time per decision, amortized over the flight,
symbolic solver builds excluded, and `build_time_s` the builds). `--compare-shield` adds, for
each model, a row of the other setting on the same starts.

With `--disturbance` every flight draws its own wind and vehicle error from a key derived from
`--seed`, so every planner evaluated with the same seed meets the same starts AND the same
disturbances. The planners see only the estimator's wind (sim/estimator.py). Each row adds
`disturbance` (the resolved parameters; {} for calm) and `cep50_m` / `cep90_m`. The crash
labels (avoidable / unavoidable) are those of the nominal model.

`--plant 6dof` flies the 6-DOF parafoil-payload plant (docs/plant.md: a rigid body with the
Snowflake's aerodynamics, an inner loop turning the planner's command into brake) instead of
the 4-DOF model, from the same starts and disturbance draws; the estimator and the disturbances
work on it. Every policy flies it (trained planners, `guidance`, ONNX, SB3, callables) except
`ocp` / `mpc`, refused. The shield is not supported there (it predicts with the 4-DOF model):
`--plant 6dof --shield` is refused (exit 2), and without `--shield` / `--no-shield` the shield is
turned off with a warning. Each row records `plant` ("4dof" or "6dof").

`--out DIR` writes DIR/evaluation.json, {"scenario", "tests", "seed", "plant", "rows": [one object per row]}; each row has the
metrics as flat keys (lr10, crash_rate, avoidable_crash_rate, mean_landing_error_m, ...), `ci95`
({metric: [lo, hi]}), `aggregate`, `per_model` (one summary per pooled model), `models` and
`name`. With one `--model` the file also has that row's keys at the top level (and, with
`--compare-shield`, the other setting under `with_shield` or `without_shield`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from parafoil_rl.app import grammar
from parafoil_rl.evaluation import metrics, plant_rollout
from parafoil_rl.evaluation.evaluate import MAX_TESTS, Evaluation, compare
from parafoil_rl.experiments.plots import plot_landings
from parafoil_rl.files import check_output_file, write_json
from parafoil_rl.policy.store import default_planner_name, default_planner_note
from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim.scenario import load_scenario


def configure_cli(p) -> None:
    p.add_argument(
        "--model",
        nargs="+",
        help="policies, one row each: a shipped name (itd3-env1), a run folder (its seed_N pooled), a "
        "policy.npz/json, guidance, ocp, mpc, an .onnx file, an SB3 .zip, or package.module:function "
        "(default: shipped itd3-SCENARIO)",
    )
    p.add_argument(
        "--group", action="store_true", help="pool every --model into one row (seeds of one planner, hierarchical CIs)"
    )
    p.add_argument("--scenario", default="env1", help="scenario name or TOML path (default env1)")
    p.add_argument("--tests", type=int, default=1000, help="random starts per model (default 1000)")
    p.add_argument("--seed", type=int, default=123, help="seed of the test starts (default 123)")
    p.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="fly through the safety shield (default on the 4-DOF model; ocp and mpc are never shielded); "
        "--no-shield: the planner alone, as the paper's tables. Not with --plant 6dof: refused there, and "
        "off by default with a warning (it predicts with the 4-DOF model)",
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
        "--plant",
        choices=plant_rollout.PLANTS,
        default="4dof",
        help="the model flown: 4dof, the kinematic model the planners train on (default), or 6dof, the "
        "6-DOF parafoil-payload plant (docs/plant.md; no shield)",
    )
    p.add_argument(
        "--replan-every",
        type=int,
        default=None,
        metavar="S",
        help="with --model mpc: replan every S seconds (default: planners/mpc.REPLAN_EVERY)",
    )
    grammar.add_any_scenario(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        help='also write DIR/evaluation.json: {"scenario", "tests", "seed", "rows": [...]}, and with one '
        "--model that row's keys at the top level (default: print only; with --plot, ./evaluate-out)",
    )
    p.add_argument(
        "--plot",
        action="store_true",
        help="also draw DIR/landings.png: each row's landing points about the target, CEP50/CEP90 circles and "
        "the 2-sigma dispersion ellipse",
    )
    grammar.add_quiet(p)
    grammar.deprecated(p, "--json", "--out DIR (it writes DIR/evaluation.json)", dest="json", metavar="FILE")


DEFAULT_PLOT_DIR = "evaluate-out"


def run_cli(args) -> int:
    if not 1 <= args.tests <= MAX_TESTS:
        raise ValueError(f"--tests must lie in 1..{MAX_TESTS}, got {args.tests}")
    json_path, png_path = output_paths(args)
    for path, flag in ((json_path, "--json" if getattr(args, "json", None) else "--out"), (png_path, "--out")):
        if path is not None:
            check_output_file(path, flag)
    if args.replan_every is not None and not 1 <= args.replan_every <= 1000:
        raise ValueError(f"--replan-every must lie in 1..1000 seconds, got {args.replan_every}")
    scenario = load_scenario(args.scenario)
    dist = disturbance_model.load_disturbance(args.disturbance)  # a bad file fails before any flight
    models = args.model or [default_planner_name(scenario)]
    note = None if args.model else default_planner_note(scenario, models[0])
    if note:
        print(note)
    entries = [models] if args.group else models
    if args.compare_shield and args.plant == "6dof":
        raise ValueError("--compare-shield: --plant 6dof flies without the shield (it predicts with the 4-DOF model)")
    args.shield = plant_rollout.shield_for(args.plant, args.shield)  # warns once when it turns the shield off
    settings = [args.shield, not args.shield] if args.compare_shield else [args.shield]
    tables = [
        compare(
            entries,
            scenario,
            args.tests,
            args.seed,
            on,
            dist,
            replan_every=args.replan_every,
            points=args.plot,
            plant=args.plant,
            any_scenario=args.any_scenario,
            progress=not args.quiet,
        )
        for on in settings
    ]
    rows = [r for same_model in zip(*tables) for r in same_model]  # each model's settings side by side
    where = ("" if args.disturbance is None else f", disturbance {dist.name}") + (
        ", on the 6-DOF plant" if args.plant == "6dof" else ""
    )
    n = len(tables[0])
    print(
        f"{scenario.name}: {n} model{'s' * (n != 1)}, {args.tests} tests (seed {args.seed}{where}), 95% bootstrap CIs"
    )
    print(metrics.format_table([(label(r), r.aggregate) for r in rows]))
    for r in rows:
        print(describe(r))
    if json_path is not None:
        print(f"wrote {write_json(json_path, json_record(tables, args))}")  # NaN (no landing) -> null
    if png_path is not None:
        landings = [(label(r), landing_points(r), r.cep50_m, r.cep90_m) for r in rows]
        print(f"wrote {plot_landings(landings, scenario, png_path)}")
    return 0


def landing_points(row: Evaluation) -> np.ndarray:
    """Every landing point of a row, (N, 2): a pooled row's members together (NaN where a flight did not land)."""
    per_member = [np.asarray(p, np.float64).reshape(-1, 2) for p in row.details.get("landing_points", [])]
    return np.concatenate(per_member) if per_member else np.zeros((0, 2))


def output_paths(args) -> tuple[Path | None, Path | None]:
    """Where the JSON and the landing plot go: --out DIR (evaluation.json, landings.png), or the
    old --json FILE; --plot without either writes into ./evaluate-out."""
    json_file = getattr(args, "json", None)
    out = args.out or (DEFAULT_PLOT_DIR if args.plot and not json_file else None)
    if json_file and args.out:
        raise ValueError("give --out DIR (it writes DIR/evaluation.json) or the old --json FILE, not both")
    if json_file:
        return Path(json_file), (Path(json_file).with_name("landings.png") if args.plot else None)
    if out is None:
        return None, None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: not a folder")
    return out / "evaluation.json", (out / "landings.png" if args.plot else None)


def label(row: Evaluation) -> str:
    """A row's name in the table: the model, and whether it flew shielded."""
    return row.name + (" + shield" if row.shield else "")


def describe(row: Evaluation) -> str:
    """The line under the table for one row: CEP, the shield's overrides, the decision time."""
    agg = row.aggregate
    cep = f"CEP50 {metrics.format_cell(agg['cep50_m'], False)}, CEP90 {metrics.format_cell(agg['cep90_m'], False)}"
    if "planner" in row.details:  # a solver baseline
        note = f"{row.details['shield_note']}; one decision {row.decision_time_us:.0f} µs CPU ({row.details['decision_time_note']})"
    else:
        note = (
            f"shield {'on' if row.shield else 'off'}: overrode {100 * row.shield_override_rate:.2f}% of decisions; "
            f"one decision {row.decision_time_us:.0f} µs CPU median, {row.decision_time_p99_us:.0f} µs p99 "
            f"(batch of one, {row.timed_decisions} decisions)"
        )
    return f"{label(row)}: {cep} (landed flights); {note}"


def json_record(tables: list[list[Evaluation]], args) -> dict:
    """The --json file: every row; with one model, its row's keys at the top level too (and the
    other shield setting under with_shield / without_shield)."""
    rows = [r for same_model in zip(*tables) for r in same_model]
    out = {
        "scenario": rows[0].scenario,
        "tests": args.tests,
        "seed": args.seed,
        "plant": args.plant,
        "rows": [r.to_dict() for r in rows],
    }
    if len(tables[0]) == 1:
        out = {**tables[0][0].to_dict(), **out}
        if len(tables) == 2:
            out["with_shield" if not args.shield else "without_shield"] = tables[1][0].to_dict()
    return out
