"""ONNX export: the round trip through onnxruntime matches the JAX policy (skipped without the onnx extra)."""

import json

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("jax2onnx")

from parafoil_rl.app import cli  # noqa: E402


@pytest.mark.slow
def test_export_round_trip_within_tolerance(tmp_path, capsys):
    out = tmp_path / "planner.onnx"
    assert cli.main(["export", "--model", "itd3-env2", "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.is_file() and report["n"] == 10_000 and report["max_abs_error"] <= 1e-5
    assert report["scenario"] == "env2" and report["latency_us_median"] > 0

    # an independent check with onnxruntime alone, on observations the export did not sample
    import onnxruntime as ort

    from parafoil_rl.policy import onnx as export
    from parafoil_rl.policy.store import load_planner
    from parafoil_rl.sim import env

    planner = load_planner("itd3-env2")
    obs = export.sample_observations(env.make_params("env2"), 500, seed=11)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    a = sess.run(["action"], {"observation": obs})[0]
    expected = np.array([planner.act(o) for o in obs[:50]])
    np.testing.assert_allclose(a[:50], expected, atol=1e-5)
    # onnxruntime's tanh may overshoot 1 by an ulp; the env clips actions to [-1, 1]
    assert a.shape == (500,) and np.all(np.abs(a) <= 1 + 1e-6) and np.std(a) > 0.01


def test_export_refuses_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "planner.onnx"
    assert cli.main(["export", "--model", "itd3-env1", "--out", str(out), "--tolerance", "1e-12"]) == 2
    assert "ONNX check failed" in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert cli.main(["export", "--model", "itd3-env1", "--out", str(tmp_path / "x.txt")]) == 2
    assert cli.main(["export", "--model", "no-such-model", "--out", str(out)]) == 2


def test_export_refuses_a_planner_trained_on_another_scenario(tmp_path, capsys):
    out = tmp_path / "planner.onnx"
    assert cli.main(["export", "--model", "itd3-env1", "--scenario", "env2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "trained on scenario 'env1', not 'env2'" in err
    assert "pass --any-scenario to export it anyway" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_export_any_scenario_writes_the_other_scenario_metadata(tmp_path):
    from parafoil_rl.policy import onnx as export

    out = tmp_path / "planner.onnx"
    args = ["export", "--model", "itd3-env1", "--scenario", "env2", "--any-scenario", "--check-samples", "200"]
    assert cli.main([*args, "--out", str(out)]) == 0
    meta = export.read_metadata(out)
    assert meta["scenario"] == "env2" and meta["wind"] == [-2.0, -1.0]
