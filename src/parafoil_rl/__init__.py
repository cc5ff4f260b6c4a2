"""parafoil-rl: real-time parafoil trajectory planning with deep reinforcement learning.

The layers, lowest first; each imports only those above it in this list
(tests/test_architecture.py holds it):

    files.py      output files: one atomic writer, one JSON encoder, one output-path check
    sim/          the simulated world
        dynamics.py, env.py   the 4-DOF model and the functional environment (gymnax style)
        scenario.py, sampler.py   scenarios as TOML data; a distribution of them for the generalist
        reward.py, randomization.py, disturbance.py, estimator.py   rewards, training draws, wind
        plant6dof.py, plant_env.py, inner_loop.py   the 6-DOF plant and its yaw-rate tracker
        gym_env.py, sb3_vec_env.py, contract.py   the Gymnasium and SB3 faces; what learners need
    policy/       networks.py (MLPs as pytrees), checkpoint.py (no pickle), store.py (load a
                  planner), onnx.py and the observation outside JAX (observation_numpy.py)
    planners/     guidance.py, ocp.py (CasADi + IPOPT), mpc.py, adversarial.py
    evaluation/   rollout.py, shield.py, belief.py, feasibility.py, metrics.py, evaluate.py
    learn/        agents.py (DDPG, TD3, ITD3 as configurations), buffer.py, loop.py (the jitted
                  training loop), training_run.py, settings.py, demonstrations.py
    experiments/  the library behind the commands: flights.py (plan), demo.py, reproduce.py,
                  plots.py, report.py, flight_view.py
    app/          the command line: it parses arguments and calls the layers above

    wrappers.py   Gymnasium wrappers (Shield): with this module, the public face on top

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
