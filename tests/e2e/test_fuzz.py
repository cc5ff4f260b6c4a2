"""Fuzzing the loaders with hypothesis: scenario files, training configs, policy manifests.

Each generated file must give a valid object or one `ValueError`-class error with a one-line
message, never another exception and never a hang (a deadline per example)."""

from __future__ import annotations

import json
import math
import tomllib

import jax
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from parafoil_rl.learn import agents  # noqa: E402
from parafoil_rl.learn import training_run as trainer  # noqa: E402
from parafoil_rl.policy import checkpoint as ckpt  # noqa: E402
from parafoil_rl.policy import networks as nets  # noqa: E402
from parafoil_rl.policy.store import load_planner  # noqa: E402
from parafoil_rl.sim import env  # noqa: E402
from parafoil_rl.sim.scenario import Scenario, load_scenario  # noqa: E402

SETTINGS = settings(
    max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)

# values a file may hold: extreme numbers (huge ints beyond float range, nan, inf, subnormals), wrong types
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([0, -1, 1e-9, 1e308, -1e308, 5e-324, 10**30, 1e12]),
)
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8), st.none())
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=6,
)


def _toml_value(v) -> str:
    if v is None:
        return '"none"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


BASE = {
    "area": {"x_min": 0.0, "x_max": 400.0, "y_min": 0.0, "y_max": 400.0},
    "start": {"altitude": 120.0},
    "target": {"x": 200.0, "y": 200.0},
    "wind": {"x": 1.0, "y": 0.0},
    "vehicle": {"dt": 1.0},
    "reward": {"K": 100.0},
}
FIELDS = [(t, k) for t, d in BASE.items() for k in d] + [("vehicle", "airspeed"), ("vehicle", "sink_rate")]


def _scenario_text(table: dict, zones: list) -> str:
    lines = []
    for name, d in table.items():
        if isinstance(d, dict):
            lines.append(f"[{name}]")
            lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in d.items()]
        else:
            lines.insert(0, f"{name} = {_toml_value(d)}")
    for z in zones:
        lines.append("[[no_fly_zones]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in z.items()]
    return "\n".join(lines) + "\n"


def _one_line(exc: BaseException) -> None:
    msg = str(exc)
    assert msg and "\n" not in msg.strip() and len(msg) < 2000, msg


@SETTINGS
@given(
    changes=st.lists(st.tuples(st.sampled_from(FIELDS), values), max_size=4),
    drop=st.lists(st.sampled_from(list(BASE)), max_size=2),
    zones=st.lists(st.fixed_dictionaries({"x": numbers, "y": numbers, "radius": numbers}), max_size=4),
    junk=st.one_of(st.none(), st.binary(max_size=30), st.text(max_size=30)),
)
def test_scenario_loader_never_crashes(tmp_path_factory, changes, drop, zones, junk):
    table = {k: dict(v) for k, v in BASE.items()}
    for (t, k), v in changes:
        table[t][k] = v
    for t in drop:
        table.pop(t, None)
    path = tmp_path_factory.mktemp("s") / "s.toml"
    text = _scenario_text(table, zones)
    if isinstance(junk, bytes):
        path.write_bytes(text.encode() + junk)
    else:
        path.write_text(text + (junk or ""))
    try:
        sc = load_scenario(path)
    except ValueError as exc:
        _one_line(exc)
        return
    assert isinstance(sc, Scenario)
    assert all(math.isfinite(v) for v in (*sc.area, *sc.target, sc.altitude, *sc.wind))
    json.dumps(sc.to_dict(), allow_nan=False)  # a loaded scenario is always JSON-clean
    env.make_params(sc)


CONFIG_KEYS = list(agents.AgentConfig.__dataclass_fields__) + ["unknown"]


@SETTINGS
@given(items=st.dictionaries(st.sampled_from(CONFIG_KEYS), values, max_size=5), raw=st.binary(max_size=40))
def test_config_loader_never_crashes(tmp_path_factory, items, raw):
    d = tmp_path_factory.mktemp("c")
    path = d / "c.toml"
    text = "\n".join(f"{k} = {_toml_value(v)}" for k, v in items.items()) + "\n"
    path.write_text(text)
    for p in (path, d / "raw.toml"):
        if p.name == "raw.toml":
            p.write_bytes(raw)
        try:
            cfg = agents.load_config("td3", path=str(p))
        except ValueError as exc:
            _one_line(exc)
            if p.name == "raw.toml":
                assert str(p) in str(exc)
            continue
        assert isinstance(cfg, agents.AgentConfig)
        json.dumps(cfg.to_dict(), allow_nan=False)


@pytest.fixture(scope="module")
def good_policy(tmp_path_factory):
    cfg = agents.load_config("itd3", {"hidden": [8, 8]})
    actor = nets.init_actor(jax.random.PRNGKey(0), env.OBS_SIZE, cfg.hidden)
    stem = tmp_path_factory.mktemp("p") / "policy"
    ckpt.save(stem, actor, trainer.policy_manifest(cfg, load_scenario("env1"), 0))
    return stem, json.loads(stem.with_suffix(".json").read_text()), stem.with_suffix(".npz").read_bytes()


MANIFEST_KEYS = ["kind", "obs_size", "hidden", "scenario", "sha256", "arrays", "config", "algo"]


@SETTINGS
@given(
    edits=st.lists(st.tuples(st.sampled_from(MANIFEST_KEYS), values), max_size=3),
    scenario_edit=st.one_of(st.none(), st.tuples(st.sampled_from(["area", "zones", "target", "vehicle"]), values)),
    cut=st.one_of(st.none(), st.integers(min_value=0, max_value=5000)),
    raw=st.one_of(st.none(), st.text(max_size=30)),
)
def test_manifest_loader_never_crashes(tmp_path_factory, good_policy, edits, scenario_edit, cut, raw):
    _, manifest, data = good_policy
    stem = tmp_path_factory.mktemp("m") / "policy"
    m = json.loads(json.dumps(manifest))
    for k, v in edits:
        m[k] = v
    if scenario_edit and isinstance(m.get("scenario"), dict):
        m["scenario"][scenario_edit[0]] = scenario_edit[1]
    text = raw if raw is not None else json.dumps(m, default=str)
    stem.with_suffix(".json").write_text(text)
    stem.with_suffix(".npz").write_bytes(data if cut is None else data[:cut])
    try:
        planner = load_planner(stem, load_scenario("env1"))
    except ValueError as exc:
        _one_line(exc)
        return
    except UserWarning:
        return
    leaves = jax.tree_util.tree_leaves(planner.params)
    assert leaves and all(np.asarray(x).dtype == np.float32 for x in leaves)


def test_the_fuzzed_toml_writer_round_trips():
    """The generator writes valid TOML for ordinary values (so the fuzzing reaches the validator)."""
    text = _scenario_text({k: dict(v) for k, v in BASE.items()}, [{"x": 50.0, "y": 50.0, "radius": 10.0}])
    assert tomllib.loads(text)["area"]["x_max"] == 400.0
