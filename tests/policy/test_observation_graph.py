"""policy/observation_graph.py, the observation an ONNX file with `--state-input` computes in its
graph, against `env.observation` (JAX on both sides, no onnx needed), and the exported file with
the observation inside against the JAX policy (needs the onnx extra)."""

import jax
import numpy as np
import pytest

from parafoil_rl.policy import observation_graph
from parafoil_rl.policy.onnx import observation_meta, observations_of, sample_states, state_inputs
from parafoil_rl.sim import env, sampler
from parafoil_rl.sim.scenario import load_scenario

# float32 on both sides, the same formulas in another order: the features scaled by L = 500 m
# agree within a few 1e-7, the three tanh(. / 25 m) ones within a few 1e-6 (as the numpy
# reference's tolerances in test_observation_numpy.py).
ATOL, ATOL_FINE = 2e-6, 2e-5
FINE = [env.OBS_NAMES.index(k) for k in ("target_forward_fine", "target_left_fine", "glide_mismatch_fine")]


def scenario_of(case: str):
    """env1, env2 (wind), or a drawn scenario with 0 or 6 zones (more than the 4 slots)."""
    if case.startswith("env"):
        return load_scenario(case)
    count = int(case.split("-")[1])
    return next(s for s in sampler.sample_scenarios(40, 3, sampler.load_ranges()) if len(s.zones) == count)


@pytest.mark.parametrize("case", ["env2", "drawn-0", "drawn-6"])
def test_the_graph_observation_is_env_observation(case):
    scenario = scenario_of(case)
    params = env.make_params(scenario)
    states = sample_states(params, 500, seed=2)
    expected = observations_of(states, params)
    feed = state_inputs(states, params)
    meta = observation_meta(scenario)
    got = np.asarray(jax.jit(lambda state, estimate: observation_graph.observation(state, estimate, meta))(**feed))
    assert got.shape == expected.shape == (500, env.OBS_SIZE) and got.dtype == np.float32
    coarse = np.setdiff1d(np.arange(env.OBS_SIZE), FINE)
    np.testing.assert_allclose(got[:, coarse], expected[:, coarse], rtol=0, atol=ATOL)
    np.testing.assert_allclose(got[:, FINE], expected[:, FINE], rtol=0, atol=ATOL_FINE)


def test_a_wrong_estimate_moves_the_graph_observation():
    """The estimate input is used: another wind moves the wind and glide features, nothing else."""
    scenario = load_scenario("env2")
    params = env.make_params(scenario)
    feed = state_inputs(sample_states(params, 50, seed=4), params)
    meta = observation_meta(scenario)
    graph = jax.jit(lambda state, estimate: observation_graph.observation(state, estimate, meta))
    base = np.asarray(graph(feed["state"], feed["estimate"]))
    windy = feed["estimate"] + np.asarray([2.0, -1.0, 0.0], np.float32)
    moved = np.abs(np.asarray(graph(feed["state"], windy)) - base).max(axis=0) > 1e-4
    names = {env.OBS_NAMES[i] for i in np.flatnonzero(moved)}
    assert {"wind_x", "wind_y", "glide_distance", "glide_mismatch"} <= names
    assert not names & {"target_dx", "heading_cos", "zone0_clearance", "edge_west", "previous_action"}


@pytest.mark.slow
def test_an_export_with_the_observation_inside_flies_as_the_jax_policy(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("jax2onnx")
    from parafoil_rl.policy import onnx as export
    from parafoil_rl.policy.store import load_planner

    path = tmp_path / "full.onnx"
    report = export.export_checked(load_planner("itd3-env2"), path, "env2", samples=300, seed=1, state_input=True)
    assert report["input"] == "state,estimate" and report["max_abs_error"] <= export.STATE_INPUT_TOLERANCE
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["state", "estimate"]
    meta = export.read_metadata(path)
    assert meta["state_names"] == "x,y,z,heading,prev_action,turn_rate" and meta["input"] == "state,estimate"
    from parafoil_rl.evaluation.policies import as_policy

    with pytest.raises(ValueError, match="takes state, estimate"):  # a host policy maps observations
        as_policy(str(path))
    with pytest.raises(RuntimeError, match="nothing written"):  # the check is the tolerance's
        export.export_checked(load_planner("itd3-env2"), tmp_path / "tight.onnx", "env2", samples=300, seed=1,
                              tolerance=1e-9, state_input=True)  # fmt: skip
    assert not (tmp_path / "tight.onnx").exists()
