"""Steps/s of the Gymnasium vector env built by `gym.make_vec(..., vectorization_mode="vector_entry_point")`.

Run pinned to one core, so the number means "per core":

    taskset -c 0 .venv/bin/python benchmarks/gym_vector_speed.py            # print
    taskset -c 0 .venv/bin/python benchmarks/gym_vector_speed.py --write    # also update docs/benchmarks.md

What is timed: `env.step(actions)` called from Python `--steps` times on `--envs` envs, with a
fixed random (N, 1) action array already on the device, autoresets included (next-step mode);
the clock stops when the last observation is ready. Steps/s = N * steps / wall time, best of 3
after compiling. For comparison, the same loop with the stock `FunctionalJaxVectorEnv.step`
over the same `ParafoilFuncEnv` (its methods jitted, as Gymnasium's own JAX envs do), and the
loop with numpy actions in and `np.asarray(obs)` out every step (a numpy-based learner's view).
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

import parafoil_rl  # noqa: E402,F401  (registers the ids)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine  # noqa: E402


def timed(venv, actions, steps, to_numpy=False, repeats=3):
    venv.reset(seed=0)
    for _ in range(3):
        out = venv.step(actions)
    jax.block_until_ready(out[0])
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        venv.reset(seed=0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            out = venv.step(actions)
            if to_numpy:
                np.asarray(out[0])
        jax.block_until_ready(out[0])
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    n = venv.num_envs * steps
    return n / best, n / best_cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="Env1")
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument(
        "--write", action="store_true", help="rewrite the '## Gymnasium vector env' section of docs/benchmarks.md"
    )
    args = ap.parse_args(argv)
    env_id = f"parafoil_rl/{args.scenario}-v0"
    venv = gym.make_vec(env_id, num_envs=args.envs, vectorization_mode="vector_entry_point")
    actions = jax.random.uniform(jax.random.PRNGKey(1), (args.envs, 1), minval=-1.0, maxval=1.0)
    ours = timed(venv, actions, args.steps)
    print(f"make_vec, {args.envs} envs: {ours[0]:,.0f} steps/s wall, {ours[1]:,.0f} per CPU-second", flush=True)
    host = timed(venv, np.asarray(actions), args.steps, to_numpy=True)
    print(f"  numpy in / out: {host[0]:,.0f} steps/s wall, {host[1]:,.0f} per CPU-second", flush=True)

    from gymnasium.envs.functional_jax_env import FunctionalJaxVectorEnv

    from parafoil_rl.sim.gym_env import ParafoilFuncEnv

    fe = ParafoilFuncEnv(venv.unwrapped.scenario)
    fe.transform(jax.jit)
    stock_env = FunctionalJaxVectorEnv(fe, args.envs, max_episode_steps=fe.max_episode_steps)
    stock_steps = max(args.steps // 25, 5)
    stock = timed(stock_env, actions, stock_steps, repeats=1)
    print(f"  stock FunctionalJaxVectorEnv.step: {stock[0]:,.0f} steps/s wall ({stock_steps} steps)", flush=True)
    model, cores, affinity = machine()
    print(f"machine: {model}, {cores} cores ({affinity} usable), jax {jax.__version__}")
    if args.write:
        write_doc(args, env_id, ours, host, stock, stock_steps, model, cores, affinity)


def write_doc(args, env_id, ours, host, stock, stock_steps, model, cores, affinity):
    path = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
    load = os.getloadavg()[0]
    section = f"""## Gymnasium vector env

Measured {time.strftime("%Y-%m-%d")} by `taskset -c 0 .venv/bin/python benchmarks/gym_vector_speed.py --write`:
`gym.make_vec("{env_id}", num_envs={args.envs}, vectorization_mode="vector_entry_point")`,
`env.step(actions)` called {args.steps} times from Python with a fixed random action array on
the device, autoresets included, best of 3 after compiling; XLA pinned to one thread.
Machine: {model}, {cores} cores, run pinned to one; jax {jax.__version__}, gymnasium
{gym.__version__}, Python {platform.python_version()}; load average {load:.1f} on {cores} cores
when it started (`benchmarks/run_all.sh` runs it with nothing else on the machine).

| step loop | env steps/s (wall) | env steps per CPU-second |
|---|---:|---:|
| `ParafoilVectorEnv.step` (jax arrays in and out) | {ours[0]:,.0f} | {ours[1]:,.0f} |
| same, numpy actions in, `np.asarray(obs)` out | {host[0]:,.0f} | {host[1]:,.0f} |
| stock `FunctionalJaxVectorEnv.step` ({stock_steps} steps) | {stock[0]:,.0f} | {stock[1]:,.0f} |

Goal: >= 10^6 steps/s on one core with 1024 envs: **{"reached" if ours[1] >= 1e6 else "not reached"} per CPU-second**
({ours[1]:,.0f}); the wall rate ({ours[0]:,.0f}) {"also reaches it" if ours[0] >= 1e6 else "is below it on this time-sliced machine"}.
The stock step calls six separately `vmap`ped functions per step (so `vmap` re-traces each of
them on every call), syncs to the host to test for autoresets, indexes the resets with a
data-dependent shape (a recompilation for each new count of resets), and on an autoreset
builds the next state from the previous one; `ParafoilVectorEnv.step` is one compiled
function of (state, action) instead (docs/design.md, "Gymnasium face").
"""
    text = path.read_text(encoding="utf-8")
    if "## Gymnasium vector env" in text:
        start = text.index("## Gymnasium vector env")
        nxt = text.find("\n## ", start + 1)
        text = text[:start] + section + ("\n" + text[nxt + 1 :] if nxt >= 0 else "")
    else:
        start = text.find("\n## ", text.index("## Environment") + 1)
        text = (
            (text[: start + 1] + section + "\n" + text[start + 1 :]) if start >= 0 else text.rstrip() + "\n\n" + section
        )
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
