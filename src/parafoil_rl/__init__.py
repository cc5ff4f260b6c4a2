"""parafoil-rl: real-time parafoil trajectory planning with deep reinforcement learning.

Layout, in the order data flows:
    model.py      4-DOF vehicle model (pure JAX)
    scenario.py   scenarios as validated TOML data
    reward.py     the paper's reward
    env.py        functional environment (gymnax style)
    gym_env.py    Gymnasium face of the same environment
    rollout.py    batch rollout under jit/vmap
    metrics.py    LR10/20/50, crash rates, bootstrap CIs
    feasibility.py  which starts cannot avoid a crash
"""

__version__ = "0.1.0"

from parafoil_rl.sim.scenario import Scenario, ScenarioError, load_scenario  # noqa: E402,F401

try:  # register the Gymnasium ids on import
    from parafoil_rl.sim import gym_env as _gym_env  # noqa: F401
except ImportError:  # pragma: no cover - gym_env is written in a later step
    pass
