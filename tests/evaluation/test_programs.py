"""Traced programs on disk (evaluation/programs.py): the same numbers as tracing, loaded by a
later call, a corrupt file traced again, a lambda never keyed by its name."""

from __future__ import annotations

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
