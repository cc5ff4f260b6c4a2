"""Training is pinned to numbers: short runs must reproduce `tests/data/train_reference.npz`
(same seed, same numbers), through every reset-time transform the loop meets.

Counters, flags, outcomes and RNG keys must match exactly; each floating-point array to 0.2%
of its largest magnitude, NaN where NaN. XLA compiles for the host's CPU, so another CPU (AVX2
against AVX-512) trains the same runs with numbers that differ in the last bits and drift a
little: after 1200 steps, at most 4.3e-4 of an array's largest magnitude (a first-layer weight,
measured with `XLA_FLAGS=--xla_cpu_max_isa=AVX2`), 1e-5 for the returns. A change to the order
of random draws moves them by the array's whole scale, and a 1% change of `tau` by 0.9% of it
(measured). Bit-for-bit sameness on one machine is tested where it holds: a resumed run against
an unbroken one (tests/learn/test_agents.py), local against Ray sweeps
(tests/experiments/test_sweep.py).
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
SCALE_TOL = 2e-3  # of an array's largest magnitude: another CPU's drift, not another computation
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
        _assert_reproduced(got[k], v, k)


def _assert_reproduced(got: np.ndarray, expected: np.ndarray, name: str) -> None:
    """Exact for integers, booleans, keys and non-finite floats; finite floats within `SCALE_TOL`
    of the array's scale (its largest finite magnitude)."""
    assert got.dtype == expected.dtype and got.shape == expected.shape, (name, got.dtype, got.shape)
    if not np.issubdtype(expected.dtype, np.floating):
        np.testing.assert_array_equal(got, expected, err_msg=name)
        return
    finite = np.isfinite(expected)  # NaN and inf where the recording has them, exactly
    np.testing.assert_array_equal(got[~finite], expected[~finite], err_msg=f"{name}: non-finite entries")
    assert np.isfinite(got[finite]).all(), f"{name}: a non-finite value where the recording has a number"
    if finite.any():
        scale = float(np.max(np.abs(expected[finite])))
        np.testing.assert_allclose(got[finite], expected[finite], rtol=0, atol=SCALE_TOL * scale, err_msg=name)


if __name__ == "__main__":
    arrays = {}
    for n in RUNS:
        arrays.update(run(n))
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes)")
