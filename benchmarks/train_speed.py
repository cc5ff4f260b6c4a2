"""Training speed: steps/s of our compiled learner per algorithm, against Stable-Baselines3 TD3.

    taskset -c 0 python benchmarks/train_speed.py [--steps 20000] [--sb3-steps 5000] [--json out.json]

Pinned to one XLA thread (the flags below are set before JAX is imported); run it under
`taskset -c 0` so that torch (SB3) and XLA both get exactly one core. What is measured:

- ours: env steps/s of `loop.make_train`'s compiled chunk (acting, ITD3 preview, buffer,
  one update per step), after compilation, for ddpg / td3 / itd3 with the shipped configs;
- the cost of one TD3 update alone (the same update function, batch 256), and its arithmetic
  bound: flops per update over the core's measured float32 matmul throughput;
- SB3: `stable_baselines3.TD3` on our Gymnasium env (`parafoil_rl/Env1-v0`) with the same
  widths, batch, learning rates, gamma, tau, delay and noise, train_freq 1, gradient_steps 1,
  torch.set_num_threads(1); steps/s after its warm-up. Needs the `[sb3]` extra.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import cpu_name  # noqa: E402

from parafoil_rl.learn import agents, training_run  # noqa: E402
from parafoil_rl.learn import buffer as replay  # noqa: E402
from parafoil_rl.sim import env  # noqa: E402


def _clocks():
    return time.perf_counter(), time.process_time()


def _rates(n: int, t0) -> tuple[float, float]:
    """(per wall second, per CPU second of this process). The second is what one core delivers
    when the machine is shared: the process runs on one thread, so its CPU time is its core time."""
    wall, cpu = time.perf_counter() - t0[0], time.process_time() - t0[1]
    return n / wall, n / cpu


def ours(algo: str, steps: int, chunk: int = 4096) -> tuple[float, float]:
    params = env.make_params("env1")
    cfg = agents.load_config(algo, {"warmup_steps": 1000, "episodes": 10**6})
    init, run = training_run.make_parafoil_train(cfg, params, chunk)
    state = init(jax.random.PRNGKey(0))
    state, _ = run(state)  # compile, and fill past the warm-up
    jax.block_until_ready(state)
    n = max(1, steps // chunk)
    t = _clocks()
    for _ in range(n):
        state, _ = run(state)
    jax.block_until_ready(state)
    return _rates(n * chunk, t)


def update_cost(reps: int = 2000) -> tuple[float, float]:
    """Seconds per TD3 update (critic every call, actor every 3rd), and flops per update."""
    cfg = agents.load_config("td3")
    learner = agents.init_learner(jax.random.PRNGKey(0), cfg, env.OBS_SIZE)
    buf = replay.init_buffer(10_000, env.OBS_SIZE)
    buf = buf._replace(
        size=jnp.int32(10_000),
        obs=jax.random.normal(jax.random.PRNGKey(1), buf.obs.shape),
        next_obs=jax.random.normal(jax.random.PRNGKey(2), buf.obs.shape),
    )

    @jax.jit
    def many(learner, key):
        def body(learner_i, k):
            ks, ku = jax.random.split(k)
            return agents.update(ku, learner_i, replay.sample(ks, buf, cfg.batch_size), cfg)[0], None

        return jax.lax.scan(body, learner, jax.random.split(key, reps))[0]

    jax.block_until_ready(many(learner, jax.random.PRNGKey(3)))
    t = _clocks()
    jax.block_until_ready(many(learner, jax.random.PRNGKey(4)))
    per = 1.0 / _rates(reps, t)[1]  # CPU seconds per update
    # Flops: a dense layer (B x i) @ (i x o) is 2 B i o forward; backward costs 2x forward.
    o, h, b = env.OBS_SIZE, cfg.hidden, cfg.batch_size

    def net(i):
        dims = (i, *h, 1)
        return sum(2 * b * x * y for x, y in zip(dims[:-1], dims[1:]))

    actor_f, critic_f = net(o), net(o + 1)
    critic_update = 2 * critic_f * 3 + actor_f + 2 * critic_f  # 2 critics fwd+bwd, target actor, 2 target critics
    actor_update = (actor_f + critic_f) * 3  # actor through critic 1, fwd+bwd
    flops = critic_update + actor_update / cfg.policy_delay
    return per, flops


def matmul_throughput(n: int = 256, reps: int = 200) -> float:
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n))
    f = jax.jit(lambda a: jax.lax.fori_loop(0, reps, lambda i, x: jnp.tanh(x @ a), a))
    jax.block_until_ready(f(a))
    t = _clocks()
    jax.block_until_ready(f(a))
    return _rates(2 * n**3 * reps, t)[1]  # flop per CPU second


def sb3(steps: int) -> tuple[float, float] | None:
    try:
        import torch
        from stable_baselines3 import TD3
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        return None
    import gymnasium as gym

    import parafoil_rl  # noqa: F401  (registers the env ids)

    torch.set_num_threads(1)
    cfg = agents.load_config("td3")
    env = gym.make("parafoil_rl/Env1-v0")
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=cfg.actor_lr,
        buffer_size=cfg.buffer_size,
        learning_starts=1000,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(1), cfg.exploration_std * np.ones(1)),
        policy_delay=cfg.policy_delay,
        target_policy_noise=cfg.target_noise,
        target_noise_clip=cfg.target_noise_clip,
        policy_kwargs={"net_arch": list(cfg.hidden)},
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=1500)  # warm-up and first updates
    t = _clocks()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return _rates(steps, t)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=40_000)
    ap.add_argument("--sb3-steps", type=int, default=5_000)
    ap.add_argument("--json")
    args = ap.parse_args()
    res: dict = {"cpu": cpu_name(), "jax": jax.__version__, "affinity": sorted(os.sched_getaffinity(0))}
    for algo in ("ddpg", "td3", "itd3"):
        wall, cpu = ours(algo, args.steps)
        res[f"{algo}_steps_per_s"], res[f"{algo}_steps_per_cpu_s"] = wall, cpu
        print(f"ours {algo}: {wall:,.0f} env steps/s wall, {cpu:,.0f} per CPU-second (1 update per step)", flush=True)
    per, flops = update_cost()
    thr = matmul_throughput()  # both per CPU second
    res.update(
        td3_update_ms=per * 1e3,
        td3_update_mflop=flops / 1e6,
        matmul_gflops=thr / 1e9,
        update_bound_ms=flops / thr * 1e3,
    )
    print(
        f"TD3 update alone: {per * 1e3:.3f} ms; {flops / 1e6:.1f} MFLOP at {thr / 1e9:.1f} GFLOP/s "
        f"-> bound {flops / thr * 1e3:.3f} ms ({flops / thr / per:.0%} of the bound reached)",
        flush=True,
    )
    s = sb3(args.sb3_steps)
    if s:
        res["sb3_td3_steps_per_s"], res["sb3_td3_steps_per_cpu_s"] = s
        print(
            f"SB3 TD3: {s[0]:,.0f} env steps/s wall, {s[1]:,.0f} per CPU-second; ours TD3 / SB3 = "
            f"{res['td3_steps_per_s'] / s[0]:.1f}x (wall), {res['td3_steps_per_cpu_s'] / s[1]:.1f}x (CPU)"
        )
    else:
        print("SB3 not installed (pip install -e '.[sb3]'): comparison skipped")
    eps = 3000 * 136 / res["itd3_steps_per_cpu_s"]
    print(f"a 3000-episode ITD3 run (at most 408k steps) takes at most {eps / 60:.1f} min of one core at this rate")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
