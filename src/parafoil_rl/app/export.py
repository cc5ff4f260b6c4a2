"""Export a trained planner as ONNX (input `observation` float32 (B, 34), output `action` (B,)).

The model is checked with onnxruntime against the JAX policy on 10,000 observations of
states spread over the scenario (max |a_onnx - a_jax| must be <= --tolerance) and the latency
of one decision is reported. The observation is computed outside the graph: the file's metadata
(`parafoil_rl.*` metadata_props: the scenario, `wind_aware`, the observation's constants) is all
that policy/observation_numpy.py needs to build it on a flight computer (docs/design.md, "ONNX
export"). With --state-input the observation is inside the graph instead: inputs `state` (B, 6:
x, y, z, heading, previous action, turn rate) and `estimate` (B, 3: wind x, wind y, sink rate),
checked the same way against the JAX policy flying env.observation of the same states.
A planner trained on another scenario than --scenario is refused unless --any-scenario.
Needs the onnx extra: pip install 'parafoil-rl[onnx]'.
"""

from __future__ import annotations

import json
from pathlib import Path

from parafoil_rl.app import grammar


def configure_cli(p) -> None:
    p.add_argument(
        "--model", required=True, help="a shipped planner name (e.g. itd3-env1), a run folder or a policy file"
    )
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument(
        "--scenario", default=None, help="scenario whose states the check samples (default: the model's own scenario)"
    )
    p.add_argument(
        "--any-scenario",
        action="store_true",
        help="a planner trained on another scenario is refused; this flag exports it (its metadata then "
        "describes --scenario)",
    )
    p.add_argument(
        "--state-input",
        action="store_true",
        help="put the observation inside the graph: it takes the state (x, y, z, heading, previous action, turn "
        "rate) and the estimate (wind x, wind y, sink rate) instead of the 34 observation features",
    )
    p.add_argument("--check-samples", type=int, default=10_000, help="observations compared (default 10000)")
    p.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="largest allowed |a_onnx - a_jax| (default 1e-5; 5e-5 with --state-input, whose float32 observation "
        "in the graph differs from the simulator's by a few 1e-6 per feature)",
    )
    grammar.add_seed(p, "the sampled observations")
    grammar.add_quiet(p)


def run_cli(args) -> int:
    from parafoil_rl.policy import onnx as export
    from parafoil_rl.policy.store import load_for_scenario, load_planner, trained_scenario
    from parafoil_rl.sim.scenario import load_scenario

    if args.scenario:  # the file records the scenario: a planner trained on another world is refused
        scenario = load_scenario(args.scenario)
        planner = load_for_scenario(args.model, scenario, args.any_scenario, verb="export")
    else:
        planner = load_planner(args.model)
        scenario = trained_scenario(planner.manifest)
    if scenario is None:
        raise ValueError(
            f"--model {args.model}: its manifest names no scenario; give --scenario for the check's states"
        )
    out = Path(args.out)
    stages = grammar.Stages(args.quiet, "export")
    try:
        report = export.export_checked(
            planner,
            out,
            scenario,
            args.check_samples,
            args.tolerance,
            args.seed,
            state_input=args.state_input,
            progress=stages,
        )
    finally:  # an error's one line starts on a clean line
        stages.done()
    report.update(model=planner.source, scenario=scenario.name, out=str(out), seed=args.seed)
    print(
        f"wrote {out}: max |a_onnx - a_jax| = {report['max_abs_error']:.2e} over {report['n']} observations "
        f"(scenario {scenario.name}, seed {args.seed}); one decision in onnxruntime {report['onnxruntime']}: "
        f"{report['latency_us_median']:.1f} us median, {report['latency_us_p99']:.1f} us p99 (1 thread); "
        f"observation metadata checked (numpy reference within {report['observation_max_abs_error']:.1e})"
    )
    print(json.dumps(report))
    return 0
