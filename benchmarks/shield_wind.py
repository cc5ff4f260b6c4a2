"""The shield in wind: final circles in closed form (trochoid) against the circles flown with env.step.

    PYTHONPATH=src taskset -c 1 python benchmarks/shield_wind.py [--states 1000] [--circles 20000]
        [--seed 5] [--repeats 3] [--flights 0]

Side by side, in one process, on the same states (docs/shield.md, "Wind circles in closed form"):

1. Circles: the full-rate circles left and right from `--circles` random flying states per wind
   (env2, and env2 with wind (3, -2.5) and a yaw-rate bias), altitude uniform in [0.5, 80] m so
   that many land within the circle: how many the reference (`shield.stepped_circles`) flies
   without a crash, how many the closed form (`shield.trochoid_circles`) passes although they
   crash (unsound: must be 0), how many it doubts although they are flown fine, for 1, 2, 4 and
   8 samples per step; and the time of the batch.
2. Decisions: `shield.shield_batch` on `--states` random env2 states (the start distribution's
   positions, altitude uniform in [5, 500] m) with a uniform random action each: the time of one
   call (median of `--repeats`, wall and process time, after a compiling call), the overridden
   count, and how many shielded actions differ from the reference's.
3. With `--flights N`: whole flights of a uniform random policy on env2, shielded, both ways
   (`rollout.fly(..., shield=True)` flies the closed form; both through `rollout.rollout` here):
   wall time of a second run, crashes, overridden decisions, flights whose actions differ.

The machine, its load (before and after) and the CPU affinity are printed first; pin it with
taskset: the times are CPU-bound and XLA uses every core it is given.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.evaluation import rollout, shield
from parafoil_rl.planners.adversarial import random_policy
from parafoil_rl.sim import env


def _machine() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{cpu}; {os.cpu_count()} cores, {cores} given to this process; load average {load}; jax {jax.__version__}"


def _states(params, n, seed, z_lo, z_hi):
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(seed), n, params))
    z = np.random.default_rng(seed).uniform(z_lo, z_hi, n).astype(np.float32)
    return rollout.starts_to_states(starts, params)._replace(z=jnp.asarray(z))


def _timed(f, *args, repeats=3):
    """(compile + first call s, median wall s, median process s, result) of f(*args)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(f(*args))
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return first, float(np.median(wall)), float(np.median(cpu)), out


def circles(n: int, seed: int, repeats: int) -> None:
    p2 = env.make_params("env2")
    winds = {
        "env2": p2,
        "wind (3, -2.5), yaw bias 0.02": p2._replace(
            wind=jnp.asarray([3.0, -2.5], jnp.float32), vehicle=p2.vehicle._replace(yaw_rate_bias=jnp.float32(0.02))
        ),
    }
    print(
        "\n| wind | circles | flown without crash (env.step) | samples per step | unsound | doubtful | time closed form / env.step (ms) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, params in winds.items():
        cfg = shield.config_for(params)
        st = _states(params, n, seed, 0.5, 80.0)
        ref_f = jax.jit(lambda s, params=params: shield.stepped_circles(s, params, cfg.circle_steps))
        _, ref_ms, _, (ref, _) = _timed(ref_f, st, repeats=repeats)
        ref = np.asarray(ref)
        for sub in (1, 2, 4, 8):
            f = jax.jit(
                lambda s, params=params, sub=sub: shield.trochoid_circles(
                    s, params, cfg.circle_steps, sub, cfg.revolutions
                )
            )
            _, ms, _, (ok, _) = _timed(f, st, repeats=repeats)
            ok = np.asarray(ok)
            print(
                f"| {name} | {ref.size} | {int(ref.sum())} | {sub} | {int((ok & ~ref).sum())} | "
                f"{int((~ok & ref).sum())} | {1e3 * ms:.1f} / {1e3 * ref_ms:.1f} |",
                flush=True,
            )


def decisions(n: int, seed: int, repeats: int) -> None:
    params = env.make_params("env2")
    st = _states(params, n, seed, 5.0, float(params.altitude))
    actions = jax.random.uniform(jax.random.PRNGKey(seed + 1), (n,), minval=-1.0, maxval=1.0)
    ref_cfg = shield.config_for(params, stepped=True)
    cfg = shield.config_for(params)
    runs = [("env.step circles (reference, before)", ref_cfg)]
    runs += [(f"closed form, {s} samples per step", cfg._replace(substeps=s)) for s in (1, 2, 4)]
    print(f"\nshield_batch on {n} env2 states (random actions), median of {repeats} calls after a compiling one")
    print(
        "\n| circles | first call incl. compile (s) | wall (s) | process (s) | overridden | actions unlike the reference |"
    )
    print("|---|---|---|---|---|---|")
    ref_actions = None
    for name, c in runs:
        f = jax.jit(lambda s, a, c=c: shield.shield_batch(s, a, params, c))
        first, wall, cpu, (flown, over) = _timed(f, st, actions, repeats=repeats)
        flown = np.asarray(flown)
        ref_actions = flown if ref_actions is None else ref_actions
        print(
            f"| {name} | {first:.1f} | {wall:.3f} | {cpu:.3f} | {int(np.asarray(over).sum())} | "
            f"{int((flown != ref_actions).sum())} |",
            flush=True,
        )


def flights(n: int, seed: int) -> None:
    params = env.make_params("env2")
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(seed), n, params))
    states = rollout.starts_to_states(starts, params)
    steps = env.max_steps(params)
    print(f"\n{n} shielded flights of a uniform random policy on env2 ({steps} decisions each)\n")
    print(
        "| circles | first run incl. compile (s) | second run (s) | crashes | overridden decisions | flights unlike the reference |"
    )
    print("|---|---|---|---|---|---|")
    ref_actions = None
    for name, c in (("env.step (reference)", shield.config_for(params, stepped=True)), ("closed form", None)):
        c = shield.config_for(params) if c is None else c
        key = jax.random.PRNGKey(5)
        f = lambda c=c: rollout.rollout(random_policy, key, params, states, steps, c)  # noqa: E731
        first, wall, _, r = _timed(f, repeats=1)
        out = np.asarray(r.outcome)
        crashed = int(np.sum((out == env.NO_FLY_ZONE) | (out == env.OUT_OF_AREA)))
        acts = np.asarray(r.actions)
        ref_actions = acts if ref_actions is None else ref_actions
        differ = int(np.any(acts != ref_actions, axis=0).sum())
        print(
            f"| {name} | {first:.1f} | {wall:.1f} | {crashed} | {int(np.asarray(r.overridden).sum())} | {differ} |",
            flush=True,
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1000, help="states for shield_batch")
    ap.add_argument("--circles", type=int, default=20000, help="states whose two circles are checked, per wind")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--flights", type=int, default=0, help="also fly this many shielded flights both ways")
    args = ap.parse_args(argv)
    print("machine:", _machine())
    circles(args.circles, args.seed, args.repeats)
    decisions(args.states, args.seed, args.repeats)
    if args.flights:
        flights(args.flights, args.seed)
    print("\nafter:", _machine())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
