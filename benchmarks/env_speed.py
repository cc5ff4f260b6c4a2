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
The same loop with `env._reference_step` (the step as one function that JAX batches op by
op: env.step before its batched rule) is timed in the same run, the two alternating, so the
ratio is measured under the same load. The Gymnasium step cost is the mean wall time of
`ParafoilEnv.step` over full episodes (one state: the same code as before).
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


def make_runner(params, n_steps, step=None):
    step = env.step if step is None else step

    @jax.jit
    def run(states, actions):
        def body(carry, a):
            s, acc = carry
            obs, s2, r, _, _ = jax.vmap(step, in_axes=(None, 0, 0, None))(None, s, a, params)
            return (s2, acc + jnp.sum(obs, axis=0) + r.sum()), None

        (s, acc), _ = jax.lax.scan(body, (states, jnp.zeros(env.OBS_SIZE)), actions, length=n_steps)
        return s.x, acc

    return run


def vector_speed(params, n_envs, n_steps, repeats=3):
    """{"new": (steps/s wall, steps per CPU-second), "reference": (...)}: env.step and
    env._reference_step, each best of `repeats`, timed alternately."""
    key = jax.random.PRNGKey(0)
    starts = rollout.random_starts(key, n_envs, params)
    states = rollout.starts_to_states(starts, params)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (n_steps, n_envs), minval=-1.0, maxval=1.0)
    runs = {"new": make_runner(params, n_steps), "reference": make_runner(params, n_steps, env._reference_step)}
    for run in runs.values():
        jax.block_until_ready(run(states, actions))  # compile
    best = {k: [float("inf"), float("inf")] for k in runs}
    for _ in range(repeats):
        for k, run in runs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(run(states, actions))
            best[k][0] = min(best[k][0], time.perf_counter() - t0)
            best[k][1] = min(best[k][1], time.process_time() - c0)
    return {k: (n_envs * n_steps / w, n_envs * n_steps / c) for k, (w, c) in best.items()}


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


def single_state_cost(scenario="env1", calls=2000, rounds=3):
    """us of CPU per call of a jitted step on one state: env.step and env._reference_step."""
    params = env.make_params(scenario)
    state = env.state_at(120.0, 260.0, 0.3, params)
    fns = {
        "new": jax.jit(lambda s, a: env.step(None, s, a, params)),
        "reference": jax.jit(lambda s, a: env._reference_step(None, s, a, params)),
    }
    action = jnp.float32(0.1)
    for f in fns.values():
        jax.block_until_ready(f(state, action))
    total = dict.fromkeys(fns, 0.0)
    for _ in range(rounds):
        for k, f in fns.items():
            c0 = time.process_time()
            for _ in range(calls):
                out = f(state, action)
            jax.block_until_ready(out)
            total[k] += time.process_time() - c0
    return {k: v / (calls * rounds) * 1e6 for k, v in total.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="env1,env2", help="comma-separated; the first also gets 1 and 100,000 envs")
    ap.add_argument("--steps", type=int, default=136, help="scan length T (136 = one full flight)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of each step (best is kept)")
    ap.add_argument("--write", action="store_true", help="rewrite the '## Environment' section of docs/benchmarks.md")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    rows = []
    names = args.scenarios.split(",")
    for i, name in enumerate(names):
        params = env.make_params(name)
        for n in (1, 1_000, 100_000) if i == 0 else (1_000,):
            speeds = vector_speed(params, n, args.steps, args.repeats if n < 100_000 else 2)
            rows.append((name, n, speeds))
            new, ref = speeds["new"], speeds["reference"]
            print(
                f"{name} {n:>7} envs: {new[1]:,.0f} steps per CPU-second ({new[0]:,.0f} wall); reference "
                f"{ref[1]:,.0f} ({ref[0]:,.0f} wall); ratio {new[1] / ref[1]:.2f}x per CPU-second",
                flush=True,
            )
    us, us_cpu, n_gym = gym_step_cost(names[0])
    print(f"Gymnasium step: {us:.1f} us wall, {us_cpu:.1f} us CPU (mean over {n_gym} steps)")
    single = single_state_cost(names[0])
    print(
        f"one state, jitted: env.step {single['new']:.1f} us CPU, reference {single['reference']:.1f} us CPU per call"
    )
    load = (load_before[0], os.getloadavg()[0])
    model, cores, affinity = machine()
    print(f"machine: {model}, {cores} cores ({affinity} usable by this process), jax {jax.__version__}")
    print(f"load average (1 min) before / after: {load[0]:.1f} / {load[1]:.1f}")
    if args.write:
        write_doc(rows, us, us_cpu, n_gym, single, model, cores, affinity, args, load)


def write_doc(rows, us, us_cpu, n_gym, single, model, cores, affinity, args, load):
    path = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
    table = "\n".join(
        f"| {name} | {n:,} | **{sp['new'][1]:,.0f}** | {sp['new'][0]:,.0f} | {sp['reference'][1]:,.0f} | "
        f"{sp['reference'][0]:,.0f} | **{sp['new'][1] / sp['reference'][1]:.2f}x** |"
        for name, n, sp in rows
    )
    at_1000 = {name: sp["new"][1] for name, n, sp in rows if n == 1_000}
    goals = {"env1": 1e7, "env2": 6e6}
    verdict = "; ".join(
        f"{name} {rate / 1e6:.1f} x 10^6: {'reached' if rate >= goals[name] else 'not reached'} "
        f"(goal {goals[name] / 1e6:.0f} x 10^6)"
        for name, rate in at_1000.items()
        if name in goals
    )
    section = f"""## Environment

Measured by `taskset -c 0 .venv/bin/python benchmarks/env_speed.py --write`: `lax.scan` over
{args.steps} steps of `vmap(env.step)` with the next observation computed and consumed, fixed
random actions, XLA pinned to one thread; best of {args.repeats} after compiling (2 at 100,000
envs). The reference is the same loop over `env._reference_step`, the step as one function
that JAX batches op by op (what `env.step` was before its batched rule); the two are timed
alternately in the same process, so the ratio is measured under the same load.

Machine: {model}, {cores} cores ({affinity} usable by the process; the run is pinned to one),
jax {jax.__version__}, Python {platform.python_version()}. The machine was shared with other
jobs while measuring (load average {load[0]:.1f} before, {load[1]:.1f} after, on {cores} cores),
so the absolute rates are under load; the per-CPU-second rates (`time.process_time`, one XLA
thread) estimate what the core delivers when it is not time-sliced, and the ratio is the
number to compare.

| scenario | parallel envs | env.step, steps per CPU-second | (wall) | reference, steps per CPU-second | (wall) | ratio |
|---|---:|---:|---:|---:|---:|---:|
{table}

One Gymnasium `ParafoilEnv.step`: **{us:.0f} µs wall, {us_cpu:.0f} µs CPU** (mean over {n_gym}
steps of full episodes: one jitted dispatch with the state packed in one float32 vector, plus
the host copy). One state is not batched, so it runs the code of before (`_step_one`): a jitted
`env.step` on one `EnvState` took {single["new"]:.0f} µs CPU per call and `env._reference_step`
{single["reference"]:.0f} µs (mean of 2000 calls each, alternating).

Goals, per CPU-second at 1000 envs: {verdict}.

**What changed.** `env.step` has a batched rule (`jax.custom_batching.custom_vmap`): one state
runs `_step_one`, the code of before, and under `vmap` the batch runs `_step_batched`, the
same expressions staged for XLA's CPU backend. That backend fuses every output with all it
depends on and recomputes a shared value in each consumer: the old batched step had 17 sine
and 16 cosine ops where 6 and 4 are needed (the observation's 34 features each recomputed the
step's arc; the reward's (batch, 8) clearances and (2, batch) glide vectors recomputed it per
element), and its crash check ran 8 sub-steps of about 13 kernels each against every zone.
The batched rule makes each stage's values once (a conditional XLA cannot fold or batch away),
tests the chords against the first zone the step can reach only (`dynamics.zones_in_reach`:
a rigorous bound, the path stays within (v + |w_x| + |w_y|) h of its start; a second loop
takes any further zone in reach and runs only while some state has one, never in env1 or
env2), carries the sub-step recurrence in one (6, batch) array (3 kernels per 4 sub-steps),
skips the clearance potentials when their weight is 0 (a real branch: the weight is not
batched), gives the observation the reward's glide mismatch, and writes the observation
feature-major with one transpose. What is left is mostly glibc's `sinf`/`cosf`, which XLA calls
per element (about 9 ns for an angle in [0, 2 pi), 2 ns below pi/4): the six large-angle calls
(heading, mid-arc, next heading, each sin and cos) are about a quarter of a step (replacing
them by a polynomial made the step 25% faster); they are kept, as any rewrite of them would
change the numbers.

**The same numbers.** Before the change, 2000 random starts in each of seven cases (env1,
env2, a windy custom scenario with seven zones, two of them 3 m apart and two overlapping,
yaw bias and clearance shaping, actuator lag with wind and the paper reward, env1 and env2
under the `moderate` disturbance, the windy scenario under `strong`) were flown twice, with the
guidance law through `rollout.fly` and with a fixed random action sequence (half jumps beyond
+-1, half a smooth walk, a few NaN) recording the observation `env.step` returns: 28,000
flights, 2.1 million env-steps, stored and compared after the change with
`np.array_equal`. Every outcome (landed, zone, area, invalid), landing error, position,
altitude, heading, turn rate, time, reward and observation is bit for bit the same in all of
them, with one exception: under a disturbance the estimator's wind estimate, which XLA fuses
differently, differs in its last bits (random actions: 40 to 51 of about 640,000 values, by at
most 1.8e-7 m/s; closed loop, where the difference is carried from step to step: about 15% of
the values, by at most 2.2e-5 m/s), and so do the observation features computed from it (at
most 4.8e-5); positions and outcomes stay bit for bit the same there too. With 300 starts
instead of 2000 the clearance-shaped reward of the windy scenario also differed in 13 of 34,200
closed-loop steps, by 1 to 4 ulps. `tests/sim/test_step_equivalence.py` pins this: open-loop
flights bit for bit (the estimator within 1e-6), closed-loop outcomes, positions, headings and
landing errors bit for bit and rewards within 1e-6, the crash check in pieces against
`path_crash_check` on 40,000 grazing and clipping steps, nested vmap and batched params. Why
not bit for bit everywhere: XLA contracts a*b + c into an FMA only where the product has one
use inside a fused kernel, and sums short axes in YNNPACK kernels without FMA, so the rounding
of an expression depends on what it is fused with. The old batched step was not consistent
with itself either: the observation it returned differed from `env.observation` of the state
it returned in up to 40% of the values of four features (glide distance and mismatch, turn
rate), in their last bits, and its rewards changed with the batch size (windy scenario: 253 of
18,000 step rewards differ between 300 flights flown alone and the same flights in a batch of
2000).
"""
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n\n"
    if "## Environment" in text:
        start = text.index("## Environment")
        nxt = text.find("\n## ", start + 1)
        text = text[:start] + section + (text[nxt:] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
