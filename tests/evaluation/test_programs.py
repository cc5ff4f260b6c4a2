"""Traced programs on disk (evaluation/programs.py): the same numbers as tracing, loaded by a
later call, a corrupt file traced again, a lambda never keyed by its name."""

from __future__ import annotations

import subprocess
import sys

import jax
import numpy as np
import pytest

from parafoil_rl.evaluation import programs, rollout
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.sim import env

STARTS = np.array([[150.0, 150.0, 0.785], [300.0, 250.0, 2.0]], np.float32)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "_LOADED", {})
    programs.enable(tmp_path)
    yield tmp_path
    programs.enable(None)


def _fly(params, shield=False):
    return rollout.to_numpy(rollout.fly(guidance_policy, None, params, STARTS, shield=shield))


def test_a_stored_program_gives_the_numbers_of_tracing_and_is_loaded_by_a_later_call(cache, monkeypatch):
    params = env.make_params("env1")
    programs.enable(None)
    traced = _fly(params)
    programs.enable(cache)
    first = _fly(params)
    stored = list(cache.glob("*.stablehlo"))
    assert len(stored) == 1
    monkeypatch.setattr(programs, "_LOADED", {})  # a new process: only the file is left
    monkeypatch.setattr(programs.jax.export, "export", lambda *a, **k: pytest.fail("traced again"))
    again = _fly(params)
    leaves = [jax.tree_util.tree_leaves(r) for r in (traced, first, again)]
    assert len(leaves[0]) == len(leaves[1]) == len(leaves[2]) > 9
    for a, b, c in zip(*leaves):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(b, c)


def test_a_corrupt_program_is_traced_again(cache, monkeypatch):
    params = env.make_params("env1")
    expected = _fly(params).landing_error
    (path,) = cache.glob("*.stablehlo")
    path.write_bytes(b"not a program")
    monkeypatch.setattr(programs, "_LOADED", {})
    np.testing.assert_array_equal(_fly(params).landing_error, expected)
    assert path.read_bytes() != b"not a program"


def test_a_lambda_policy_is_never_stored(cache):
    params = env.make_params("env1")
    rollout.fly(lambda p, obs: guidance_policy(p, obs), None, params, STARTS)
    assert not list(cache.glob("*.stablehlo"))


def test_a_wrong_declared_structure_is_an_error_not_a_mix_up(cache):
    with pytest.raises(TypeError, match="not the declared"):
        programs.call("t", lambda a: (a, a), (np.zeros(2, np.float32),), jax.tree_util.tree_structure(0))


def test_a_stored_decision_is_loaded_and_decides_as_the_traced_one(cache, monkeypatch):
    from parafoil_rl.evaluation import shield

    params = env.make_params("env1")
    states = rollout.starts_to_states(STARTS, params)
    one = jax.tree_util.tree_map(lambda a: a[1], states)
    programs.enable(None)
    traced = shield._stored_decision(guidance_policy, None, params, one, True)(None, params, one)
    programs.enable(cache)
    first = shield._stored_decision(guidance_policy, None, params, one, True)(None, params, one)
    assert len(list(cache.glob("*.stablehlo"))) == 1
    monkeypatch.setattr(programs, "_LOADED", {})
    monkeypatch.setattr(programs.jax.export, "export", lambda *a, **k: pytest.fail("traced again"))
    again = shield._stored_decision(guidance_policy, None, params, one, True)(None, params, one)
    for a, b, c in zip(traced, first, again):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(b, c)


def test_an_unstored_decision_is_compiled_once_per_policy_and_settings():
    from parafoil_rl.evaluation import shield

    params = env.make_params("env1")
    one = jax.tree_util.tree_map(lambda a: a[0], rollout.starts_to_states(STARTS, params))
    programs.enable(None)  # the program store off: what a stored decision falls back to

    def policy(p, obs):
        return guidance_policy(p, obs)

    first = shield._stored_decision(policy, None, params, one, True)
    first(None, params, one)
    again = shield._stored_decision(policy, None, params, one, True)
    assert again is first and first._cache_size() == 1  # the same jitted function, compiled once
    assert shield._stored_decision(policy, None, params, one, False) is not first  # other settings


def test_loading_a_planner_and_its_params_compiles_no_program():
    # each eager jnp call is a program lowered and looked up once per process, a cost paid at every
    # command's start; a fresh process, as a program compiled earlier in this one would not show
    code = """
import logging, jax, numpy as np
from parafoil_rl.sim import env
from parafoil_rl.evaluation import rollout
from parafoil_rl.policy.store import load_planner
seen = []
class Seen(logging.Handler):
    def emit(self, record):
        if record.getMessage().startswith("Compiling"):
            seen.append(record.getMessage().split(" ")[1])
logging.getLogger("jax").addHandler(Seen())
with jax.log_compiles(True):
    planner = load_planner("itd3-env2")
    params = env.make_params("env2")
    rollout.states_for(np.zeros((2, 3), np.float32) + 150.0, params)
assert isinstance(planner.params[0]["w"], jax.Array) and isinstance(params.zones, jax.Array)
print(seen)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "['jit(starts_to_states)']", out.stdout
