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
per CPU-second at 1000 envs on this machine); for env2, >= 6 x 10^6:
**{"reached" if env2_rate >= 6e6 else "not reached"}** ({env2_rate / 1e6:.1f} x 10^6). Before the rewrite
below, the same step ran at 4.9 x 10^6 (env1) and 5.1 x 10^6 (env2) per CPU-second on the same VM
(2026-12-24), 2.8 x 10^6 (env1) on the AMD EPYC VM of 2026-12-20 and 4.5 x 10^6 on the Intel
Xeon VM of 2026-12-15.

Where the time went, and what changed (measured with `jax.profiler` on this step: at 1000
envs a compiled kernel costs more to launch than its arithmetic, so the step's cost was the
number of kernels XLA splits it into, about 760 per step):
- the crash check's loop over its 8 sub-points carried 8 arrays, and XLA emitted about 40
  kernels per iteration, one per carried value; carrying them packed in one array (flags as
  0/1) makes it 12;
- the observation's insertion of the zones into 4 sorted slots, the same change: 50 kernels
  per iteration down to about 40;
- the reward's sum of the clearance terms was a reduction that XLA hands to a library call
  (XNNPACK) costing ~50 ns per env-step alone; it is now summed term by term;
- the wind-aware glide speed stacked (x, y) pairs, and XLA recomputed the step's sin and cos
  in that stack's own kernel; it is now written per component.
About 430 kernels per step remain. Shared terms still have to be materialised (a fully unrolled
crash check is 2x slower: XLA's fusion recomputes the sub-points in every consumer).

Results: env1 (no wind) steps bit for bit as before in this benchmark's program. XLA contracts
multiply-adds into fused ones depending on how it groups the operations, so in other compiled
programs, and on env2 (wind: the glide speed's terms), the values agree to float32 rounding,
not bit for bit: an observation within 1.7e-6 and a reward within 2.5e-5 over 140 steps of 1000
envs (`tests/sim/test_env.py` and `tests/sim/test_reward.py` hold them to float64 references).
Closed-loop flights can amplify a last-bit difference: of the committed policies' check cases,
3 landed 0.02-0.07 m away from where they had (re-recorded by
`benchmarks/recheck_cases.py --write`), and `evaluate --model itd3-env2 --scenario env2
--tests 1000 --shield` changed one flight of 1000 (LR10 95.7% -> 95.6%, the same crashes).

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
