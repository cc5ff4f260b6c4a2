"""policy/observation_numpy.py, the numpy observation a flight computer runs beside an exported
ONNX planner, against `env.observation` (needs no onnx)."""

import ast
import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.policy import observation_numpy as obsnp
from parafoil_rl.policy.onnx import metadata, observation_meta
from parafoil_rl.sim import env, estimator, sampler
from parafoil_rl.sim.scenario import Scenario, load_scenario

N = 400  # random states per case
# Tolerances. JAX computes in float32, the reference in float64: the features scaled by
# L = OBS_SCALE = 500 m agree within 1e-6 (measured <= 5e-7), i.e. 0.5 mm. The three
# tanh(. / F) features, F = FINE_SCALE = 25 m, magnify the float32 rounding of their argument
# (the glide mismatch m = z / v_z * speed - D sums terms of hundreds of metres, a few ulp of
# which are ~1e-4 m) by L / F = 20: the same 0.5 mm on the argument is 2e-5 there (measured
# <= 3e-6 over 120,000 states of 12 scenarios).
ATOL = 1e-6
FINE = [env.OBS_NAMES.index(k) for k in ("target_forward_fine", "target_left_fine", "glide_mismatch_fine")]
ATOL_FINE = ATOL * env.OBS_SCALE / env.FINE_SCALE

# The names of observation version 1: a change to env.OBS_NAMES must bump env.OBS_VERSION (and
# observation_numpy.OBS_VERSION) and update this pin.
PINNED = {
    1: (
        "target_dx target_dy target_forward target_left target_distance target_forward_fine target_left_fine "
        "target_bearing_cos target_bearing_sin glide_distance glide_mismatch glide_mismatch_fine heading_cos "
        "heading_sin previous_action turn_rate wind_x wind_y "
        "zone0_forward zone0_left zone0_clearance zone1_forward zone1_left zone1_clearance "
        "zone2_forward zone2_left zone2_clearance zone3_forward zone3_left zone3_clearance "
        "edge_west edge_east edge_south edge_north"
    ).split()
}


def with_wind_aware(scenario: Scenario, wind_aware: bool) -> Scenario:
    return scenario.replace(reward={**dataclasses.asdict(scenario.reward), "wind_aware": wind_aware})


def six_zones() -> Scenario:
    """A sampled scenario with 6 zones (more than N_ZONE_OBS = 4; they may overlap), with wind."""
    ranges = dataclasses.replace(sampler.load_ranges(), zones_min=6, zones_max=6, wind_min=1.0)
    (scenario,) = sampler.sample_scenarios(1, 3, ranges)
    assert len(scenario.zones) == 6 > env.N_ZONE_OBS and np.hypot(*scenario.wind) >= 1.0
    return scenario


def random_states(scenario: Scenario, n: int, seed: int) -> dict[str, np.ndarray]:
    """float32 states over the area and 50 m beyond (edges < 0), inside zones too, any altitude
    up to z0, with a few exact special points: at the target, at a zone centre."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = scenario.area
    max_rate = scenario.vehicle.airspeed / scenario.vehicle.min_turn_radius
    x, y = rng.uniform(x0 - 50, x1 + 50, n), rng.uniform(y0 - 50, y1 + 50, n)
    x[:2], y[:2] = scenario.target
    x[2], y[2] = scenario.zones[0].x, scenario.zones[0].y
    states = dict(
        x=x,
        y=y,
        z=rng.uniform(0, scenario.altitude, n),
        heading=rng.uniform(0, 2 * np.pi, n),
        prev_action=rng.uniform(-1, 1, n),
        turn_rate=rng.uniform(-1, 1, n) * max_rate,
    )
    return {k: v.astype(np.float32) for k, v in states.items()}


@jax.jit
def _jax_observations(states, params, wind, sink_rate):
    def one(st, w, s):
        state = env.state_at(st["x"], st["y"], st["heading"], params)
        state = state._replace(z=st["z"], prev_action=st["prev_action"], turn_rate=st["turn_rate"])
        if w is not None:  # what a disturbance's estimator believes (env.step sets it)
            state = state._replace(estimate=estimator.Estimate(w, s, jnp.float32(0.0)))
        return env.observation(state, params)

    return jax.vmap(one)(states, wind, sink_rate)


def max_errors(scenario: Scenario, seed: int, estimate: bool) -> tuple[float, float]:
    """(max error of the L-scaled features, max error of the tanh(. / F) ones) over N states."""
    states = random_states(scenario, N, seed)
    wind = sink = None
    if estimate:
        rng = np.random.default_rng(seed + 1)
        wind = rng.uniform(-4, 4, (N, 2)).astype(np.float32)
        sink = rng.uniform(2.5, 5.0, N).astype(np.float32)
    expected = np.asarray(_jax_observations(states, env.make_params(scenario), wind, sink), np.float64)
    got = obsnp.observation(**states, meta=observation_meta(scenario), wind=wind, sink_rate=sink)
    assert got.shape == (N, env.OBS_SIZE) and got.dtype == np.float32
    err = np.abs(got.astype(np.float64) - expected)
    return float(np.delete(err, FINE, axis=1).max()), float(err[:, FINE].max())


CASES = ["env1", "env2", "six_zones"]


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("wind_aware", [True, False])
@pytest.mark.parametrize("estimate", [False, True], ids=["no_estimate", "estimate"])
def test_reference_matches_env_observation(name, wind_aware, estimate):
    scenario = six_zones() if name == "six_zones" else load_scenario(name)
    coarse, fine = max_errors(with_wind_aware(scenario, wind_aware), 7, estimate)
    assert coarse <= ATOL and fine <= ATOL_FINE, (coarse, fine)


def test_reference_is_batched_and_takes_one_state():
    scenario = load_scenario("env2")
    meta = observation_meta(scenario)
    states = random_states(scenario, 6, 3)
    batch = obsnp.observation(**{k: v.reshape(2, 3) for k, v in states.items()}, meta=meta)
    assert batch.shape == (2, 3, env.OBS_SIZE)
    one = obsnp.observation(**{k: v[4] for k, v in states.items()}, meta=meta, wind=[1.0, -2.0], sink_rate=3.0)
    assert one.shape == (env.OBS_SIZE,)
    np.testing.assert_array_equal(
        batch.reshape(6, -1)[4], obsnp.observation(**{k: v[4] for k, v in states.items()}, meta=meta)
    )
    assert one[env.OBS_NAMES.index("wind_x")] == np.float32(1.0 / 7.5)


def test_padding_zones_and_ties_sort_as_env_does():
    """Zones of equal clearance keep their order; a scenario with fewer zones than slots pads
    them with clearance 2 L and zero forward / left."""
    base = load_scenario("env1")
    two = base.replace(zones=[{"x": 100.0, "y": 100.0, "radius": 30.0}, {"x": 300.0, "y": 100.0, "radius": 30.0}])
    meta = observation_meta(two)
    got = obsnp.observation(200.0, 300.0, 100.0, 0.3, 0.0, 0.0, meta)  # equidistant from both zones
    expected = np.asarray(
        env.observation(
            env.state_at(200.0, 300.0, 0.3, env.make_params(two))._replace(z=jnp.float32(100.0)), env.make_params(two)
        )
    )
    np.testing.assert_allclose(got, expected, atol=ATOL_FINE)
    i = env.OBS_NAMES.index("zone0_forward")
    assert got[i] < 0 < got[i + 3]  # zone 0 (behind-left at heading 0.3) first, as listed
    assert list(got[i + 6 : i + 12]) == [0.0, 0.0, 2.0, 0.0, 0.0, 2.0]


def test_a_corrupted_metadata_value_changes_the_observation():
    """The check can fail: wind_aware flipped (env2 has wind) moves the glide features."""
    scenario = load_scenario("env2")
    states = random_states(scenario, N, 5)
    expected = np.asarray(_jax_observations(states, env.make_params(scenario), None, None))
    meta = observation_meta(scenario)
    assert np.abs(obsnp.observation(**states, meta=meta) - expected).max() <= ATOL_FINE
    flipped = dict(meta, wind_aware=not meta["wind_aware"])
    err = np.abs(obsnp.observation(**states, meta=flipped) - expected)
    assert err[:, env.OBS_NAMES.index("glide_mismatch")].max() > 0.05
    moved = dict(meta, target=[meta["target"][0] + 1.0, meta["target"][1]])
    assert np.abs(obsnp.observation(**states, meta=moved) - expected).max() > 1e-3


def test_obs_names_are_pinned_to_the_observation_version():
    assert env.OBS_VERSION == obsnp.OBS_VERSION
    assert list(env.OBS_NAMES) == PINNED[env.OBS_VERSION], "OBS_NAMES changed: bump env.OBS_VERSION and the pin"
    assert obsnp.observation_names(env.N_ZONE_OBS) == list(env.OBS_NAMES) and len(env.OBS_NAMES) == env.OBS_SIZE


def test_metadata_of_another_observation_version_is_refused():
    props = metadata(load_scenario("env1"))
    meta = obsnp.parse_metadata(props)
    with pytest.raises(ValueError, match="observation version 2"):
        obsnp.observation(0.0, 0.0, 100.0, 0.0, 0.0, 0.0, dict(meta, observation_version=2))
    with pytest.raises(ValueError, match="observation_names"):
        obsnp.observation(0.0, 0.0, 100.0, 0.0, 0.0, 0.0, dict(meta, observation_names=meta["observation_names"][::-1]))
    with pytest.raises(ValueError, match="missing parafoil_rl.wind_aware"):
        obsnp.parse_metadata({k: v for k, v in props.items() if not k.endswith("wind_aware")})
    with pytest.raises(ValueError, match="'true' or 'false'"):
        obsnp.parse_metadata({**props, "parafoil_rl.wind_aware": "True"})


def test_the_reference_imports_only_numpy_and_the_standard_library():
    """A flight computer copies the one file: no jax, no parafoil_rl."""
    tree = ast.parse(Path(obsnp.__file__).read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
    assert names - {"__future__"} <= {"numpy"} | set(sys.stdlib_module_names), names
