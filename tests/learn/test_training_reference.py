"""Training is pinned to numbers: short runs must reproduce `tests/data/train_reference.npz`
exactly (same seed, same numbers), through every reset-time transform the loop meets.

The reference was written by the training loop before its reset-time transforms (exploring
starts, disturbance levels, scenario ranges) moved to the env side (`sim/randomization.py`),
so a change to the order of random draws, or to what a reset or an update computes, fails
here. Regenerate it only for a deliberate change of the numbers:

    python tests/learn/test_training_reference.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # pendulum_env lives in tests/
import pendulum_env  # noqa: E402

from parafoil_rl.learn import agents, loop, training_run  # noqa: E402
from parafoil_rl.sim import env  # noqa: E402

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "train_reference.npz"
STEPS, CHUNK = 1200, 400
LOGGED = ("done", "ret", "length", "outcome", "landing_error", "start", "critic_loss", "actor_loss", "q_mean")
RUNS = {
    # name: (algo, scenario (None: Pendulum), config overrides)
    "env1_starts": ("itd3", "env1", {}),
    "env2_disturbance_levels": (
        "itd3",
        "env2",
        {"disturbance": "moderate", "disturbance_level_min": 0.0, "disturbance_level_max": 2.0},
    ),
    "scenario_ranges": ("td3", "env1", {"scenario_ranges": "default"}),
    "pendulum": ("td3", None, {}),
}


def _make(cfg, scenario):
    if scenario is None:  # the same loop, on another functional env
        return loop.make_train(cfg, pendulum_env, pendulum_env.PendulumParams(), CHUNK)
    return training_run.make_parafoil_train(cfg, env.make_params(scenario), CHUNK)


def run(name: str) -> dict[str, np.ndarray]:
    algo, scenario, overrides = RUNS[name]
    small = {"hidden": [16, 16], "buffer_size": 2000, "batch_size": 32, "warmup_steps": 200, "seed": 5}
    cfg = agents.load_config(algo, {"episodes": 10**6, **small, **overrides})
    init, run_chunk = _make(cfg, scenario)
    state = init(jax.random.PRNGKey(cfg.seed))
    logs = []
    for _ in range(STEPS // CHUNK):
        state, log = run_chunk(state)
        logs.append(log)
    out = {f"{name}/log.{k}": np.concatenate([np.asarray(getattr(lg, k)) for lg in logs]) for k in LOGGED}
    for path, leaf in jax.tree_util.tree_flatten_with_path(state.learner.actor)[0]:
        out[f"{name}/actor{jax.tree_util.keystr(path)}"] = np.asarray(leaf)
    for field in ("obs", "key", "steps", "episodes"):
        out[f"{name}/{field}"] = np.asarray(getattr(state, field))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RUNS))
def test_training_reproduces_the_reference_numbers(name):
    with np.load(REFERENCE) as ref:
        expected = {k: ref[k] for k in ref.files if k.startswith(f"{name}/")}
    got = run(name)
    assert sorted(got) == sorted(expected)
    assert int(got[f"{name}/episodes"]) > 3  # several resets (and scenario draws) were taken
    for k, v in expected.items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)


if __name__ == "__main__":
    arrays = {}
    for n in RUNS:
        arrays.update(run(n))
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes)")
