"""The Python API of scoring (parafoil_rl.evaluate / compare): any policy, scored the same way,
one row per entry on the same starts."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import numpy as np
import pytest

import parafoil_rl
from parafoil_rl.app.cli import build_parser, main
from parafoil_rl.evaluation import metrics, plant_rollout
from parafoil_rl.evaluation.result import METRIC_NAMES, Evaluation
from parafoil_rl.policy.store import load_planner

PLANNER = load_planner("itd3-env1")
_batched = jax.jit(jax.vmap(PLANNER.apply, in_axes=(None, 0)))


def as_numpy(obs: np.ndarray) -> np.ndarray:
    """The shipped planner as a plain numpy callable: (N, 34) -> (N, 1)."""
    return np.asarray(_batched(PLANNER.params, obs)).reshape(-1, 1)


@pytest.fixture(scope="module")
def rows() -> list[Evaluation]:
    """Two planners, the guidance law, the same planner as a callable, and the two planners pooled."""
    entries = ["itd3-env1", "ddpg-paper-env1", "guidance", as_numpy, ["itd3-env1", "ddpg-paper-env1"]]
    return parafoil_rl.compare(entries, "env1", tests=48, seed=3, shield=False, points=True)


@pytest.mark.slow  # the rows fixture: five policies flown and timed (about 45 s)
def test_n_policies_give_n_rows_with_their_own_numbers(rows):
    assert [r.name for r in rows] == ["itd3-env1", "ddpg-paper-env1", "guidance", "as_numpy", "2 models"]
    assert all(r.tests == 48 and r.seed == 3 and r.scenario == "env1" and not r.shield for r in rows)
    assert len({(r.lr10, r.lr50, r.mean_landing_error_m) for r in rows[:3]}) == 3
    assert [len(r.per_model) for r in rows] == [1, 1, 1, 1, 2]


@pytest.mark.slow  # the rows fixture: five policies flown and timed (about 45 s)
def test_a_group_pools_the_same_flights_its_members_fly_alone(rows):
    itd3, ddpg, group = rows[0], rows[1], rows[4]
    for k in ("lr10", "crash_rate", "avoidable_crash_rate", "mean_landing_error_m"):
        assert group.per_model[0][k] == getattr(itd3, k) and group.per_model[1][k] == getattr(ddpg, k), k
        assert getattr(group, k) == pytest.approx((getattr(itd3, k) + getattr(ddpg, k)) / 2), k
    assert group.models == itd3.models + ddpg.models


@pytest.mark.slow  # the rows fixture: five policies flown and timed (about 45 s)
def test_a_callable_scores_as_the_same_planner_flown_by_jax(rows):
    jax_row, host_row = rows[0], rows[3]
    # the same flights, up to float rounding (the policy's matmul outside the compiled step)
    host, flown = (np.asarray(r.details["landing_points"][0]) for r in (host_row, jax_row))
    np.testing.assert_array_equal(np.isnan(host), np.isnan(flown))
    np.testing.assert_allclose(host, flown, atol=0.05, equal_nan=True)
    for k in METRIC_NAMES:
        assert getattr(host_row, k) == pytest.approx(getattr(jax_row, k), abs=0.01, nan_ok=True), k
    assert host_row.timed_decisions == jax_row.timed_decisions == 200


@pytest.mark.slow  # the rows fixture: five policies flown and timed (about 45 s)
def test_the_row_has_every_metric_and_the_json_fields(rows):
    row = rows[0]
    d = row.to_dict()
    for k in metrics.ALL_METRICS:
        assert k in d and hasattr(row, k), k
    assert d["ci95"]["lr10"] == list(row.ci95["lr10"]) and row.ci95["lr10"][0] <= row.lr10 <= row.ci95["lr10"][1]
    assert d["aggregate"]["crash_rate"]["mean"] == row.crash_rate and d["name"] == "itd3-env1"
    assert "| itd3-env1 |" in str(row)
    json.dumps(d, allow_nan=True)  # plain data


def test_a_wrong_shaped_action_is_refused_with_its_shape():
    with pytest.raises(ValueError, match=r"policy wide: returned actions of shape \(5, 2\)"):
        parafoil_rl.evaluate(lambda obs: np.zeros((len(obs), 2)), "env1", tests=5, shield=False, name="wide")


def test_an_sb3_style_model_flies_through_its_deterministic_predict(open_scenario):
    class Model:
        def predict(self, obs, deterministic=False):
            assert deterministic and obs.shape[1:] == (parafoil_rl.env.OBS_SIZE,) and obs.dtype == np.float32
            return np.full((len(obs), 1), 0.3, np.float32), None

    sb3, fn = parafoil_rl.compare(
        [Model(), lambda obs: np.full((len(obs),), 0.3)], open_scenario, tests=8, shield=False
    )
    assert sb3.name == "Model" and fn.name == "callable"
    assert [getattr(sb3, k) for k in ("lr50", "crash_rate")] == [getattr(fn, k) for k in ("lr50", "crash_rate")]


def test_a_host_policy_flies_a_disturbance_with_and_without_the_shield(open_scenario):
    free = parafoil_rl.evaluate(
        lambda obs: np.zeros((len(obs), 1)), open_scenario, 8, shield=False, disturbance="moderate"
    )
    assert free.disturbance["name"] == "moderate" and free.tests == 8
    shielded = parafoil_rl.evaluate(lambda obs: np.zeros((len(obs), 1)), open_scenario, 8, disturbance="moderate")
    assert shielded.shield and shielded.tests == 8


def test_not_a_policy_is_refused_by_type():
    with pytest.raises(TypeError, match="cannot fly a int"):
        parafoil_rl.evaluate(3, "env1", tests=2)


def test_the_package_imports_the_api_on_first_use():
    code = (
        "import sys, parafoil_rl; assert 'parafoil_rl.evaluation.evaluate' not in sys.modules; "
        "from parafoil_rl import Evaluation, compare, evaluate; print(evaluate.__module__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "parafoil_rl.evaluation.evaluate"


def test_the_shield_is_on_by_default_in_evaluate():
    args = build_parser(["evaluate"]).parse_args(["evaluate"])
    assert args.shield is None and plant_rollout.shield_for(args.plant, args.shield) is True  # None: not given
    assert build_parser(["evaluate"]).parse_args(["evaluate", "--no-shield"]).shield is False


def test_the_command_prints_and_writes_a_row_per_model(tmp_path, capsys):
    out = tmp_path / "e.json"
    argv = ["evaluate", "--model", "itd3-env1", "guidance", "--tests", "16", "--seed", "3", "--no-shield"]
    assert main([*argv, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| itd3-env1 |" in printed and "| guidance |" in printed and "2 models" in printed
    record = json.loads(out.read_text())
    assert [r["name"] for r in record["rows"]] == ["itd3-env1", "guidance"] and "lr10" not in record
    assert record["rows"][0]["lr10"] != record["rows"][1]["lr10"]


def test_group_pools_every_model_into_one_row(tmp_path, capsys):
    out = tmp_path / "e.json"
    argv = ["evaluate", "--model", "itd3-env1", "ddpg-paper-env1", "--group", "--tests", "16", "--no-shield"]
    assert main([*argv, "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert len(record["rows"]) == 1 and len(record["per_model"]) == 2 and record["name"] == "2 models"
    assert record["lr10"] == pytest.approx(np.mean([m["lr10"] for m in record["per_model"]]))


def test_a_module_function_is_a_model_on_the_command_line(tmp_path, monkeypatch, capsys, open_toml):
    (tmp_path / "my_policy.py").write_text("import numpy as np\n\ndef act(obs):\n    return np.zeros((len(obs), 1))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "e.json"
    argv = ["evaluate", "--model", "my_policy:act", "--scenario", str(open_toml), "--tests", "8", "--no-shield"]
    assert main([*argv, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["name"] == "my_policy:act"
    assert main(["evaluate", "--model", "my_policy:nothing", "--tests", "8"]) == 2
    assert "my_policy:nothing" in capsys.readouterr().err


@pytest.mark.slow
def test_shielded_a_callable_scores_as_the_same_planner_shielded():
    jax_row, host_row = parafoil_rl.compare([PLANNER, as_numpy], "env1", tests=32, seed=8)
    assert jax_row.shield and host_row.shield and host_row.avoidable_crash_rate == 0.0
    for k in ("lr10", "crash_rate", "avoidable_crash_rate"):  # a flight may differ by float rounding
        assert getattr(host_row, k) == pytest.approx(getattr(jax_row, k), abs=1 / 32 + 1e-9), k
    assert host_row.shield_override_rate == pytest.approx(jax_row.shield_override_rate, abs=0.01)


@pytest.mark.slow
def test_an_onnx_file_scores_as_the_planner(tmp_path):
    pytest.importorskip("onnxruntime")
    from parafoil_rl.policy.onnx import export_checked

    path = tmp_path / "p.onnx"
    export_checked(PLANNER, path, "env1", samples=200)
    jax_row, onnx_row = parafoil_rl.compare([PLANNER, str(path)], "env1", tests=48, seed=3, shield=False)
    assert onnx_row.name == str(path)
    for k in ("lr10", "lr50", "crash_rate", "avoidable_crash_rate"):
        assert getattr(onnx_row, k) == pytest.approx(getattr(jax_row, k), abs=1 / 48 + 1e-9), k


@pytest.mark.slow
def test_a_solver_baseline_is_a_row_beside_a_shielded_planner_and_flies_unshielded():
    ocp, itd3 = parafoil_rl.compare(["ocp", "itd3-env1"], "env1", tests=2, seed=3)
    assert (ocp.name, ocp.shield, ocp.details["planner"]) == ("ocp", False, "ocp") and itd3.shield
    assert "not shielded" in ocp.details["shield_note"] and ocp.tests == itd3.tests == 2


@pytest.mark.slow
def test_compare_shield_gives_each_model_both_settings_side_by_side(tmp_path, capsys):
    out = tmp_path / "e.json"
    argv = ["evaluate", "--model", "itd3-env1", "guidance", "--compare-shield", "--tests", "8"]
    assert main([*argv, "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["name"], r["shield"]) for r in rows] == [
        ("itd3-env1", True),
        ("itd3-env1", False),
        ("guidance", True),
        ("guidance", False),
    ]
    assert "| guidance + shield |" in capsys.readouterr().out
    assert (
        main(["evaluate", "--model", "guidance", "--no-shield", "--compare-shield", "--tests", "8", "--json", str(out)])
        == 0
    )
    one = json.loads(out.read_text())
    assert one["shield"] is False and one["with_shield"]["shield"] is True and len(one["rows"]) == 2


def test_an_sb3_zip_loads_with_the_first_algorithm_that_reads_it(tmp_path, monkeypatch, open_scenario):
    import importlib.util
    import types

    from parafoil_rl.evaluation import policies

    class Model:
        def predict(self, obs, deterministic=False):
            return np.zeros((len(obs), 1)), None

    class Wrong:
        @staticmethod
        def load(path, device="cpu"):
            raise ValueError("not a TD3 file")

    class Right:
        @staticmethod
        def load(path, device="cpu"):
            return Model()

    path = tmp_path / "model.zip"
    if importlib.util.find_spec("stable_baselines3") is None:  # without SB3: its missing install is named
        with pytest.raises(RuntimeError, match="pip install stable-baselines3"):
            policies.as_policy(str(path))
    fake = types.SimpleNamespace(TD3=Wrong, DDPG=Right, SAC=Wrong, PPO=Wrong, A2C=Wrong)
    monkeypatch.setitem(sys.modules, "stable_baselines3", fake)
    with pytest.raises(ValueError, match="no such SB3 model file"):
        policies.as_policy(str(path))
    path.write_bytes(b"zip")
    policy = policies.as_policy(str(path))
    assert policy.name == str(path) and policy.actions(np.zeros((3, 34), np.float32)).shape == (3,)
