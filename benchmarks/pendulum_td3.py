"""Check our TD3 against a number nobody here wrote: the SB3 zoo's TD3 return on Pendulum-v1.

    python benchmarks/pendulum_td3.py [--seeds 0 1 2] [--steps 20000]

The environment is `tests/pendulum_env.py`, a port of Gymnasium's Pendulum-v1 that the test
suite checks step by step against Gymnasium's own. The learner is ours, unchanged
(`loop.make_train` with the TD3 configuration); only the hyperparameters are the zoo's for
Pendulum-v1 (gamma 0.98, lr 1e-3, tau 0.005, policy delay 2, exploration std 0.1, 20,000
steps; widths 64x64 instead of the zoo's 400x300, a harder test). Each seed's deterministic
policy is scored on 50 fresh episodes.

Pass: every seed's mean return >= -200 (the rl-baselines3-zoo benchmark lists TD3 on
Pendulum-v1 at about -150 to -200). Exits 1 on failure, so it can gate a release.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

from parafoil_rl.learn import agents, loop
from parafoil_rl.policy import networks as nets

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import pendulum_env  # noqa: E402  (the port lives beside its test)

THRESHOLD = -200.0


def evaluate(actor, key, episodes: int = 50) -> np.ndarray:
    def one(k):
        obs, state = pendulum_env.reset(k)

        def body(carry, _):
            obs, state = carry
            obs, state, r, _, _ = pendulum_env.step(None, state, nets.actor(actor, obs))
            return (obs, state), r

        return jax.lax.scan(body, (obs, state), None, length=pendulum_env.MAX_EPISODE_STEPS)[1].sum()

    return np.asarray(jax.vmap(one)(jax.random.split(key, episodes)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=20_000)
    args = ap.parse_args()
    chunk = 2_000
    ok = True
    for seed in args.seeds:
        cfg = agents.load_config(
            "td3",
            {
                "gamma": 0.98,
                "critic_lr": 1e-3,
                "actor_lr": 1e-3,
                "tau": 0.005,
                "policy_delay": 2,
                "exploration_std": 0.1,
                "buffer_size": 200_000,
                "warmup_steps": 1_000,
                "episodes": args.steps // pendulum_env.MAX_EPISODE_STEPS,
                "seed": seed,
            },
        )
        init, run = loop.make_train(cfg, pendulum_env, pendulum_env.PendulumParams(), chunk)
        t = time.perf_counter()
        state = init(jax.random.PRNGKey(seed))
        for _ in range(args.steps // chunk):
            state, _ = run(state)
        jax.block_until_ready(state)
        returns = evaluate(state.learner.actor, jax.random.PRNGKey(1000 + seed))
        passed = returns.mean() >= THRESHOLD
        ok &= bool(passed)
        print(
            f"seed {seed}: mean return {returns.mean():.1f} +- {returns.std():.1f} over {returns.size} episodes "
            f"after {int(state.steps)} steps ({time.perf_counter() - t:.0f} s) -> {'PASS' if passed else 'FAIL'}"
        )
    print(f"TD3 on Pendulum-v1, threshold {THRESHOLD}: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
