"""An exported ONNX file carries what its observation needs (metadata_props), and the numpy
reference built from that metadata alone flies as the JAX policy (skipped without the onnx extra)."""

import jax
import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
pytest.importorskip("jax2onnx")

from parafoil_rl import __version__  # noqa: E402
from parafoil_rl.policy import observation_numpy as obsnp  # noqa: E402
from parafoil_rl.policy import onnx as export  # noqa: E402
from parafoil_rl.policy.store import load_planner  # noqa: E402
from parafoil_rl.sim import env  # noqa: E402
from parafoil_rl.sim.scenario import load_scenario, same_scenario, scenario_from_dict, scenario_sha256  # noqa: E402

MODEL, SCENARIO = "itd3-env2", "env2"  # env2 has wind: wind_aware moves the glide features


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(path, planner, report): MODEL exported once for SCENARIO (the slow part: ~20 s)."""
    planner = load_planner(MODEL)
    path = tmp_path_factory.mktemp("onnx") / "planner.onnx"
    report = export.export_checked(planner, path, SCENARIO, samples=300, seed=1)
    return path, planner, report


def session(path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


@pytest.mark.slow
def test_the_file_carries_the_observation_metadata(exported):
    path, planner, report = exported
    assert report["observation_max_abs_error"] <= export.OBS_TOLERANCE
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    for key in ("version", "observation_version", "observation_names", "scenario", "scenario_sha256", "wind_aware"):
        assert export.PREFIX + key in props, key
    meta = export.read_metadata(path)
    flown = planner.scenario_for(load_scenario(SCENARIO))
    assert meta == export.observation_meta(flown)
    assert meta["version"] == __version__ and meta["observation_version"] == env.OBS_VERSION
    assert meta["observation_names"] == list(env.OBS_NAMES) and meta["obs_size"] == env.OBS_SIZE
    assert meta["scenario"] == SCENARIO and meta["wind_aware"] is True
    assert (meta["obs_scale"], meta["fine_scale"], meta["n_zone_obs"]) == (
        env.OBS_SCALE,
        env.FINE_SCALE,
        env.N_ZONE_OBS,
    )
    assert meta["max_turn_rate"] == pytest.approx(float(env.make_params(flown).vehicle.max_turn_rate))
    assert meta["wind"] == [-2.0, -1.0] and len(meta["zones"]) == 3
    # the whole scenario, and its content hash as a training run records it
    rebuilt = scenario_from_dict(meta["scenario_json"], "the file's metadata")
    assert same_scenario(rebuilt, flown, with_reward=True) and rebuilt.name == SCENARIO
    assert meta["scenario_sha256"] == scenario_sha256(flown.to_dict()) == scenario_sha256(meta["scenario_json"])
    # onnxruntime alone reads the same (what a flight computer without onnx has)
    assert obsnp.parse_metadata(session(path).get_modelmeta().custom_metadata_map) == meta


@pytest.mark.slow
def test_the_numpy_observation_from_the_file_alone_gives_the_jax_action(exported):
    path, planner, _ = exported
    sess = session(path)
    meta = obsnp.parse_metadata(sess.get_modelmeta().custom_metadata_map)
    params = planner.params_for(load_scenario(SCENARIO))
    states = export.sample_states(params, 500, seed=11)
    obs = obsnp.observation(**states, meta=meta)
    a_onnx = sess.run([meta["output"]], {meta["input"]: obs})[0]
    a_jax = np.asarray(jax.jit(planner.apply)(planner.params, export.observations_of(states, params)), np.float64)
    assert np.abs(a_onnx.astype(np.float64) - a_jax).max() <= 1e-5
    assert np.std(a_jax) > 0.01  # the states exercise the policy


@pytest.mark.slow
def test_a_flipped_wind_aware_in_the_file_is_read_and_moves_the_observation(exported, tmp_path):
    path, planner, _ = exported
    model = onnx.load(str(path))
    for p in model.metadata_props:
        if p.key == export.PREFIX + "wind_aware":
            p.value = "false"
    corrupt = tmp_path / "corrupt.onnx"
    onnx.save(model, str(corrupt))
    meta = export.read_metadata(corrupt)
    assert meta["wind_aware"] is False
    params = planner.params_for(load_scenario(SCENARIO))
    states = export.sample_states(params, 300, seed=2)
    expected = export.observations_of(states, params)
    err = np.abs(obsnp.observation(**states, meta=meta) - expected)
    assert err[:, env.OBS_NAMES.index("glide_mismatch")].max() > 0.05
    # evaluate flies a file with its own wind_aware, whatever the scenario file says
    from parafoil_rl.evaluation.policies import onnx_policy

    scenario = load_scenario(SCENARIO)
    assert onnx_policy(path, scenario=scenario).flight_params(scenario).wind_aware
    assert not onnx_policy(corrupt, scenario=scenario).flight_params(scenario).wind_aware


@pytest.mark.slow
def test_an_exported_file_flown_on_another_scenario_warns(exported):
    from parafoil_rl.evaluation.policies import onnx_policy

    path, _, _ = exported
    with pytest.warns(UserWarning, match="exported for scenario 'env2', not 'env1'"):
        onnx_policy(path, scenario=load_scenario("env1"))


def test_a_planner_trained_without_wind_aware_records_false():
    """The metadata describes the scenario as the planner flies it, not as the file says."""
    scenario = load_scenario(SCENARIO)
    assert scenario.reward.wind_aware
    flown = load_planner("itd3-paper-env2").scenario_for(scenario)
    assert export.metadata(flown)[export.PREFIX + "wind_aware"] == "false"
    assert export.observation_meta(flown)["wind_aware"] is False


def test_a_file_without_the_metadata_is_refused(tmp_path):
    path = tmp_path / "bare.onnx"
    graph = onnx.helper.make_graph(
        [onnx.helper.make_node("Identity", ["x"], ["y"])],
        "g",
        [onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])],
        [onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])],
    )
    onnx.save(onnx.helper.make_model(graph), str(path))
    with pytest.raises(ValueError, match="not a parafoil-rl planner's metadata"):
        export.read_metadata(path)


@pytest.mark.slow
def test_the_flight_computer_example_of_the_docs_runs_with_the_copied_file(exported, tmp_path, monkeypatch):
    """docs/design.md's example, with observation_numpy.py copied alone beside the file (no
    parafoil_rl on the import path it needs), gives the JAX planner's action."""
    import re
    import shutil
    import sys
    from pathlib import Path

    path, planner, _ = exported
    doc = Path(__file__).resolve().parents[2] / "docs" / "design.md"
    (example,) = [b for b in re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S) if "obsnp" in b]
    assert len(example.strip().splitlines()) <= 10
    shutil.copy(path, tmp_path / "planner.onnx")
    shutil.copy(obsnp.__file__, tmp_path / "observation_numpy.py")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "observation_numpy", raising=False)
    state = dict(x=120.0, y=300.0, z=250.0, heading=1.0, prev_action=0.2, turn_rate=0.2 * 0.375)
    namespace = dict(state)
    exec(compile(example, str(doc), "exec"), namespace)
    assert namespace["obsnp"].__file__ == str(tmp_path / "observation_numpy.py")
    params = planner.params_for(load_scenario(SCENARIO))
    s = env.state_at(state["x"], state["y"], state["heading"], params)
    s = s._replace(z=np.float32(state["z"]), prev_action=np.float32(0.2), turn_rate=np.float32(state["turn_rate"]))
    expected = planner.act(env.observation(s, params))
    assert abs(namespace["action"] - expected) <= 1e-5
    assert namespace["turn_rate_command"] == pytest.approx(namespace["action"] * 0.375)
