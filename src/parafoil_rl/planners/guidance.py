"""Fly a simple geometric guidance law from a few random starts, print the outcomes and plot them.

    parafoil-rl simulate --scenario env1 --starts 4 --seed 0 --out out/simulate

The law (`guidance_policy`) reads only the observation (env.OBS_NAMES), in priority order:

1. **Edge ahead**: if an area edge is closer than 45 m and the heading points at it, turn
   at full rate away from it (the way that increases the angle to the edge's outward normal).
2. **Zone ahead**: if the nearest no-fly zone is ahead, within 25 m of the straight-ahead line
   and its clearance is under 60 m, turn at full rate away from it.
3. **Loiter**: within 80 m of the target and with more than 30 m of spare glide distance
   (glide_mismatch), circle at full rate to burn altitude.
4. **Home**: otherwise turn toward the target, proportionally to the bearing (saturating at
   45 degrees).

It is a baseline and a smoke test of the simulator, not a planner: it takes no account of the
turn radius when choosing the loiter point and ignores the wind except through the geometry.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import env as E
from parafoil_rl.evaluation import rollout as R

_I = {name: i for i, name in enumerate(E.OBS_NAMES)}
EDGE_MARGIN = 45.0  # m
ZONE_MARGIN = 25.0  # m lateral, beyond the radius
ZONE_LOOKAHEAD = 60.0  # m of clearance
LOITER_RADIUS = 80.0  # m from the target
LOITER_SPARE = 30.0  # m of spare glide distance


def guidance_policy(params_unused, obs):
    """Action in [-1, 1] for one observation (jit/vmap-friendly; `params_unused` is ignored)."""
    del params_unused
    L = E.OBS_SCALE
    fwd, left = obs[_I["target_forward"]] * L, obs[_I["target_left"]] * L
    dist = obs[_I["target_distance"]] * L
    spare = obs[_I["glide_mismatch"]] * L
    c, s = obs[_I["heading_cos"]], obs[_I["heading_sin"]]
    heading = jnp.arctan2(s, c)

    bearing = jnp.arctan2(left, fwd)
    a = jnp.clip(bearing / (jnp.pi / 4), -1.0, 1.0)
    a = jnp.where((dist < LOITER_RADIUS) & (spare > LOITER_SPARE), 1.0, a)

    # nearest zone (slot 0): centre ahead, close to the straight-ahead line, and near
    zf, zl, zc = (obs[_I[f"zone0_{k}"]] * L for k in ("forward", "left", "clearance"))
    zr = jnp.sqrt(zf**2 + zl**2) - zc
    zone_ahead = (zf > 0) & (jnp.abs(zl) < zr + ZONE_MARGIN) & (zc < ZONE_LOOKAHEAD) & (zr > 0)
    a = jnp.where(zone_ahead, jnp.where(zl > 0, -1.0, 1.0), a)

    # area edges: west, east, south, north, with outward normals pi, 0, -pi/2, pi/2
    for name, normal in (("edge_west", math.pi), ("edge_east", 0.0), ("edge_south", -math.pi / 2), ("edge_north", math.pi / 2)):
        d = obs[_I[name]] * L
        off = jnp.sin(heading - normal)
        toward = jnp.cos(heading - normal) > -0.2
        a = jnp.where((d < EDGE_MARGIN) & toward, jnp.where(off >= 0, 1.0, -1.0), a)
    return a


# ---------------------------------------------------------------------------------------------
# CLI


def configure_cli(parser) -> None:
    parser.add_argument("--scenario", default="env1", help="env1, env2 or a path to a scenario TOML file (default env1)")
    parser.add_argument("--starts", type=int, default=4, help="number of random starts (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    parser.add_argument("--out", default="out/simulate", help="folder for the plot (default out/simulate)")


def simulate(scenario, starts: int = 4, seed: int = 0):
    """Fly `guidance_policy` from `starts` random starts. Returns (scenario, starts array, rollout as numpy, unavoidable labels)."""
    from parafoil_rl.evaluation.feasibility import unavoidable
    from parafoil_rl.sim.scenario import Scenario, load_scenario

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if isinstance(starts, bool) or int(starts) != starts or starts < 1:
        raise ValueError(f"--starts must be a positive integer, got {starts}")
    params = E.make_params(scenario)
    st = R.random_starts(jax.random.PRNGKey(seed), int(starts), params)
    roll = R.to_numpy(R.fly(guidance_policy, None, params, st))
    labels = unavoidable(np.asarray(st), params)
    return scenario, np.asarray(st), roll, labels


def plot(scenario, starts, roll, path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from parafoil_rl.app.plots import draw_scenario

    fig, ax = plt.subplots(figsize=(6, 6))
    draw_scenario(ax, scenario)
    xs, ys = roll.states.x, roll.states.y  # (T + 1, N)
    n_alive = roll.alive.sum(axis=0)
    for i in range(starts.shape[0]):
        k = int(n_alive[i]) + 1
        line, = ax.plot(xs[:k, i], ys[:k, i], lw=1.2)
        ax.plot(starts[i, 0], starts[i, 1], "o", color=line.get_color(), ms=4)
        marker = "x" if roll.outcome[i] != E.LANDED else "s"
        ax.plot(xs[k - 1, i], ys[k - 1, i], marker, color=line.get_color(), ms=6)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scenario.name}: geometric guidance (o start, s landing, x crash)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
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
        print(f"{i:>3} {starts[i, 0]:7.1f} {starts[i, 1]:7.1f} {math.degrees(starts[i, 2]):7.1f}°  "
              f"{E.OUTCOMES[int(roll.outcome[i])]:<12} {('%.1f' % err) if np.isfinite(err) else '-':>9}  "
              f"{'unavoidable' if labels[i] else 'avoidable'}")
    path = plot(scenario, starts, roll, out / f"simulate_{scenario.name}_seed{args.seed}.png")
    print(f"plot: {path}")
    return 0
