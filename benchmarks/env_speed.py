"""Speed of the parafoil environment: vectorised steps/s and the cost of one Gymnasium step.

Run pinned to one core, so the number means "per core":

    taskset -c 0 .venv/bin/python benchmarks/env_speed.py            # print
    taskset -c 0 .venv/bin/python benchmarks/env_speed.py --write    # also update docs/benchmarks.md

XLA is pinned to one thread below (XLA_FLAGS is set before jax is imported); `taskset -c 0`
additionally keeps the Python thread and XLA's helper threads on the same core.

What is timed: `lax.scan` over T steps of `vmap(env.step)` for N parallel envs, with the
observation of every next state computed and consumed (summed into the carry, so XLA cannot
drop it), and a fixed pseudo-random action sequence (T, N) generated before timing. Finished
envs are not reset (a done state is frozen by env.step, at the same cost), so every env-step
does the full work. Steps/s = N * T / wall time, best of several repeats after compiling.
The Gymnasium step cost is the mean wall time of `ParafoilEnv.step` over full episodes.
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import machine  # noqa: E402

from parafoil_rl.evaluation import rollout  # noqa: E402
from parafoil_rl.sim import env  # noqa: E402


def make_runner(params, n_steps):
    @jax.jit
    def run(states, actions):
        def body(carry, a):
            s, acc = carry
            obs, s2, r, _, _ = jax.vmap(env.step, in_axes=(None, 0, 0, None))(None, s, a, params)
            return (s2, acc + jnp.sum(obs, axis=0) + r.sum()), None

        (s, acc), _ = jax.lax.scan(body, (states, jnp.zeros(env.OBS_SIZE)), actions, length=n_steps)
        return s.x, acc

    return run


def vector_speed(params, n_envs, n_steps, repeats=3):
    key = jax.random.PRNGKey(0)
    starts = rollout.random_starts(key, n_envs, params)
    states = rollout.starts_to_states(starts, params)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (n_steps, n_envs), minval=-1.0, maxval=1.0)
    run = make_runner(params, n_steps)
    jax.block_until_ready(run(states, actions))  # compile
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(run(states, actions))
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return n_envs * n_steps / best, n_envs * n_steps / best_cpu


def gym_step_cost(scenario="env1", episodes=20):
    from parafoil_rl.sim.gym_env import ParafoilEnv

    env = ParafoilEnv(scenario)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))  # compile
    total, total_cpu, n = 0.0, 0.0, 0
    for ep in range(episodes):
        env.reset(seed=ep)
        done = False
        while not done:
            a = rng.uniform(-0.3, 0.3, size=1).astype(np.float32)
            t0, c0 = time.perf_counter(), time.process_time()
            _, _, done, _, _ = env.step(a)
            total += time.perf_counter() - t0
            total_cpu += time.process_time() - c0
            n += 1
    return total / n * 1e6, total_cpu / n * 1e6, n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="env1")
    ap.add_argument("--steps", type=int, default=136, help="scan length T (136 = one full flight)")
    ap.add_argument("--write", action="store_true", help="rewrite the '## Environment' section of docs/benchmarks.md")
    args = ap.parse_args(argv)
    params = env.make_params(args.scenario)
    rows = []
    for n in (1, 1_000, 100_000):
        sps, sps_cpu = vector_speed(params, n, args.steps)
        rows.append((n, sps, sps_cpu))
        print(f"{n:>7} envs: {sps:,.0f} steps/s wall, {sps_cpu:,.0f} steps per CPU-second", flush=True)
    # the goal for env2 (its wind and its zones) is a rate of its own, at 1000 envs
    other = "env2" if args.scenario != "env2" else "env1"
    _, other_cpu = vector_speed(env.make_params(other), 1_000, args.steps)
    print(f"   1000 envs of {other}: {other_cpu:,.0f} steps per CPU-second", flush=True)
    us, us_cpu, n_gym = gym_step_cost(args.scenario)
    print(f"Gymnasium step: {us:.1f} us wall, {us_cpu:.1f} us CPU (mean over {n_gym} steps)")
    model, cores, affinity = machine()
    print(f"machine: {model}, {cores} cores ({affinity} usable by this process), jax {jax.__version__}")
    if args.write:
        write_doc(rows, (other, other_cpu), us, us_cpu, n_gym, model, cores, affinity, args)


def write_doc(rows, other, us, us_cpu, n_gym, model, cores, affinity, args):
    path = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
    table = "\n".join(f"| {n:,} | {sps:,.0f} | {cpu:,.0f} |" for n, sps, cpu in rows)
    load = os.getloadavg()[0]
    at_1000 = next(cpu for n, _, cpu in rows if n == 1_000)
    env2_rate = other[1] if other[0] == "env2" else at_1000
    section = f"""## Environment

Measured {time.strftime("%Y-%m-%d")} by `taskset -c 0 .venv/bin/python benchmarks/env_speed.py --write` (scenario
{args.scenario}, `lax.scan` over {args.steps} steps of `vmap(env.step)` with the next
observation computed, fixed random actions, XLA pinned to one thread; best of 3 after
compiling).

Machine: {model}, {cores} cores ({affinity} usable by the process; the run is pinned to one),
jax {jax.__version__}, Python {platform.python_version()}; load average {load:.1f} on {cores} cores
when it started (`benchmarks/run_all.sh` runs it with nothing else on the machine; a load above
1 there is the job before it winding down). Where another job shares the core, the wall rates
are a lower bound; the per-CPU-second rates (`time.process_time`, one XLA thread) estimate what
the single core delivers when it is not time-sliced.

| parallel envs | env steps/s (wall) | env steps per CPU-second |
|---:|---:|---:|
{table}

At 1000 envs of {other[0]}: {other[1]:,.0f} env steps per CPU-second.

One Gymnasium `ParafoilEnv.step`: **{us:.0f} µs wall, {us_cpu:.0f} µs CPU** (mean over {n_gym}
steps of full episodes: one jitted dispatch with the state packed in one float32 vector,
plus the host copy).

Target: > 10^7 vectorised steps/s on one core: **{"reached" if at_1000 >= 1e7 else "not reached"}** ({at_1000 / 1e6:.1f} x 10^6
per CPU-second at 1000 envs on this machine; 2.8 x 10^6 on the AMD EPYC VM of 2026-12-20, 4.5 x
10^6 on the Intel Xeon VM of 2026-12-15, the same step); for env2, >= 6 x 10^6:
**{"reached" if env2_rate >= 6e6 else "not reached"}** ({env2_rate / 1e6:.1f} x 10^6). Where the time goes (`vmap` over 10^5 states, measured on the same busy
machine): the first version ran at ~0.7 x 10^6 steps/s. XLA's loop fusion recomputed every
shared sin/cos/sqrt in each consumer (the crash check's 9 sub-points, each of the
observation's outputs), and the observation's batched `argsort` is slow on CPU. Generating
the sub-points by rotation recurrences in a `fori_loop` (which makes XLA materialise the
shared terms) and replacing the sort by an insertion into sorted slots gave ~2.5-4x, with
bit-identical results (tests pin both against the reference formulation). What remains:
the crash check (8 chords x 4 zones with an exact point-to-segment distance, ~1.2 x 10^7/s
alone) and the observation (34 outputs written batch-major, ~6 x 10^6/s alone; merely
stacking 32 trivial (N,) arrays into (N, 32) runs at ~2.5 x 10^7/s). Next steps if it
matters: a cheaper exact zone test (under `vmap` every env pays for every chord and zone,
so skipping far zones needs a different formulation, e.g. the arc's closest approach in
closed form when there is no wind), and a feature-major observation layout.

"""
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n\n"
    if "## Environment" in text:
        start = text.index("## Environment")
        nxt = text.find("\n## ", start + 1)
        text = text[:start] + section + (text[nxt + 1 :] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
