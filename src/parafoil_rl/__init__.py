"""parafoil-rl: real-time parafoil trajectory planning with deep reinforcement learning.

The layers, in the order data flows (each a subpackage):

    sim/          the simulated world
        dynamics.py   4-DOF vehicle dynamics: exact arc integration, segment crash checks
        scenario.py   scenarios as validated TOML data (scenarios/env1.toml, env2.toml)
        reward.py     the paper's reward
        env.py        the functional environment (gymnax style): reset, step, preview_reward
        contract.py   what the learner and rollout need from an env (FunctionalEnv)
        gym_env.py    the Gymnasium face of the same environment (ids parafoil_rl/Env1-v0, ...)
        sb3_vec_env.py  Stable-Baselines3's VecEnv over the vector env (SB3VecEnv)
    learn/        learning
        networks.py   actor and critic MLPs as plain pytrees
        agents.py     one learner; DDPG, TD3 and ITD3 as configurations (configs/*.toml)
        replay.py     the replay buffer, inside jit
        loop.py       the compiled training loop (make_train)
        trainer.py    one training seed: logs, checkpoints, resume
        checkpoint.py checkpoints without pickle (npz + JSON manifest)
    evaluation/   scoring
        rollout.py    batch rollout of a policy under jit/vmap
        feasibility.py  which starts cannot avoid a crash
        shield.py     the runtime safety shield (no avoidable crash, for any planner)
        metrics.py    LR10/20/50, crash rates, bootstrap CIs
        evaluate.py   the evaluate command
    planners/     planners
        trained.py    trained policies (TrainedPlanner; the shipped ones live in zoo/)
        ocp.py        optimal control (CasADi + IPOPT)
        guidance.py   a geometric guidance law
        adversarial.py  a random and a zone-seeking policy (the shield's adversaries)
    app/          the command line and what it shows
        cli.py, train.py, plan.py, simulate.py, demo.py, reproduce.py   the commands
        paper_cases.py, plots.py, report.py   the paper's cases, figures, reports

    wrappers.py   Gymnasium wrappers (Shield)

`parafoil_rl.env` is the functional environment (`parafoil_rl.sim.env`). `parafoil_rl.evaluate`
and `parafoil_rl.compare` score any policy (`parafoil_rl.evaluation.evaluate`, docs/python-api.md);
they are imported on first use, so `import parafoil_rl` stays cheap.
"""

__version__ = "0.1.0"

from parafoil_rl.sim import env  # noqa: E402,F401  (public: `from parafoil_rl import env`)
from parafoil_rl.sim import gym_env as _gym_env  # noqa: E402,F401  (registers the Gymnasium ids)
from parafoil_rl.sim.scenario import Scenario, ScenarioError, load_scenario  # noqa: E402,F401

__all__ = ["Evaluation", "Scenario", "ScenarioError", "compare", "env", "evaluate", "load_scenario", "__version__"]

_LAZY = {"evaluate", "compare", "Evaluation"}  # parafoil_rl.evaluation.evaluate, imported on first use


def __getattr__(name: str):
    if name in _LAZY:
        from parafoil_rl.evaluation import evaluate as scoring

        return getattr(scoring, name)
    raise AttributeError(f"module 'parafoil_rl' has no attribute {name!r}")
