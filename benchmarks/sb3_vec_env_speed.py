"""Env steps/s that an SB3 algorithm sees: DummyVecEnv over N `gymnasium.make` envs vs SB3VecEnv.

Run pinned to one core (stable-baselines3 must be importable):

    PYTHONPATH=/tmp/sb3pkgs taskset -c 0 .venv/bin/python benchmarks/sb3_vec_env_speed.py

What is timed: `venv.step(actions)` called from Python `--steps` times, with random (N, 1)
numpy actions drawn beforehand, autoresets included: SB3's `DummyVecEnv` loops over N single
envs (`gymnasium.make("parafoil_rl/Env1-v0")`, one jitted step each), `SB3VecEnv(N)` steps
all N in one jitted call. Steps/s = N * steps / time, after a warm-up that compiles; wall time
and the process's CPU time (the second is what a busy machine does not steal).
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import argparse  # noqa: E402
import datetime  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import parafoil_rl  # noqa: E402,F401  (registers the ids)
from parafoil_rl.sim.sb3_vec_env import SB3VecEnv  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_line  # noqa: E402


def timed(venv, actions: np.ndarray) -> tuple[float, float]:
    """(steps/s wall, steps/s per CPU-second) of `venv.step` over `actions` (steps, N, 1)."""
    venv.seed(0)
    venv.reset()
    for a in actions[:5]:  # compile
        venv.step(a)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        venv.step(a)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = actions.shape[0] * actions.shape[1]
    return n / wall, n / cpu


def main(argv=None) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="Env1")
    ap.add_argument("--envs", type=int, nargs="+", default=[8, 64])
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args(argv)
    env_id = f"parafoil_rl/{args.scenario}-v0"
    rows = []
    for n in args.envs:
        actions = np.random.default_rng(0).uniform(-1.0, 1.0, (args.steps, n, 1)).astype(np.float32)
        dummy = timed(DummyVecEnv([lambda: gym.make(env_id) for _ in range(n)]), actions)
        ours = timed(SB3VecEnv(n, args.scenario.lower()), actions)
        rows.append((n, dummy, ours))
        print(f"N={n}: DummyVecEnv {dummy[0]:,.0f} steps/s, SB3VecEnv {ours[0]:,.0f} steps/s", flush=True)
    print()
    print(f"{env_id}, {args.steps} steps of random actions, pinned to one core, {datetime.date.today()}")
    print(f"machine: {machine_line()}; load average {os.getloadavg()[0]:.1f}")
    print()
    print("| N | DummyVecEnv steps/s (wall / per CPU-s) | SB3VecEnv steps/s (wall / per CPU-s) | speed-up (wall) |")
    print("|---:|---:|---:|---:|")
    for n, d, o in rows:
        print(f"| {n} | {d[0]:,.0f} / {d[1]:,.0f} | {o[0]:,.0f} / {o[1]:,.0f} | {o[0] / d[0]:.0f}x |")


if __name__ == "__main__":
    main()
