"""Fly the geometric guidance law (`planners/guidance.py`) from a few random starts, print the
outcomes and plot them: a quick look at a scenario and a smoke test of the simulator.

    parafoil-rl simulate --scenario env1 --starts 4 --seed 0 --out out/simulate
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np

from parafoil_rl.app import grammar
from parafoil_rl.evaluation import rollout
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.sim import env


def configure_cli(parser) -> None:
    parser.add_argument(
        "--scenario", default="env1", help="env1, env2 or a path to a scenario TOML file (default env1)"
    )
    parser.add_argument("--starts", type=int, default=4, help="number of random starts (default 4)")
    grammar.add_seed(parser, "the random starts")
    parser.add_argument("--out", default="out/simulate", help="folder for the plot (default out/simulate)")


def simulate(scenario, starts: int = 4, seed: int = 0):
    """Fly `guidance_policy` from `starts` random starts. Returns (scenario, starts array, rollout as numpy, unavoidable labels)."""
    from parafoil_rl.evaluation.feasibility import unavoidable
    from parafoil_rl.sim.scenario import Scenario, load_scenario

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if isinstance(starts, bool) or int(starts) != starts or starts < 1:
        raise ValueError(f"--starts must be a positive integer, got {starts}")
    params = env.make_params(scenario)
    st = rollout.random_starts(jax.random.PRNGKey(seed), int(starts), params)
    roll = rollout.to_numpy(rollout.fly(guidance_policy, None, params, st))
    labels = unavoidable(np.asarray(st), params)
    return scenario, np.asarray(st), roll, labels


def plot(scenario, starts, roll, path: Path, title: str = "") -> Path:
    from matplotlib.figure import Figure

    from parafoil_rl.sim.render import draw_scenario

    fig = Figure(figsize=(6, 6))  # object API: no pyplot state, the process's backend is untouched
    ax = fig.add_subplot(111)
    draw_scenario(ax, scenario)
    xs, ys = roll.states.x, roll.states.y  # (T + 1, N)
    n_alive = roll.alive.sum(axis=0)
    for i in range(starts.shape[0]):
        k = int(n_alive[i]) + 1
        (line,) = ax.plot(xs[:k, i], ys[:k, i], lw=1.2)
        ax.plot(starts[i, 0], starts[i, 1], "o", color=line.get_color(), ms=4)
        marker = "x" if roll.outcome[i] != env.LANDED else "s"
        ax.plot(xs[k - 1, i], ys[k - 1, i], marker, color=line.get_color(), ms=6)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scenario.name}: geometric guidance (o start, s landing, x crash)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def run_cli(args) -> int:
    if args.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {args.starts}")
    if args.starts > 1000:
        raise ValueError(f"--starts must be <= 1000 for a plot, got {args.starts}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    scenario, starts, roll, labels = simulate(args.scenario, args.starts, args.seed)
    print(f"scenario {scenario.name} ({scenario.source}), {args.starts} starts, seed {args.seed}")
    print(f"{'#':>3} {'x0':>7} {'y0':>7} {'heading':>8}  {'outcome':<12} {'error (m)':>9}  start")
    for i in range(starts.shape[0]):
        err = roll.landing_error[i]
        print(
            f"{i:>3} {starts[i, 0]:7.1f} {starts[i, 1]:7.1f} {math.degrees(starts[i, 2]):7.1f}°  "
            f"{env.OUTCOMES[int(roll.outcome[i])]:<12} {f'{err:.1f}' if np.isfinite(err) else '-':>9}  "
            f"{'unavoidable' if labels[i] else 'avoidable'}"
        )
    path = plot(scenario, starts, roll, out / f"simulate_{scenario.name}_seed{args.seed}.png")
    print(f"plot: {path}")
    return 0
