"""A trained planner as an ONNX model, for flight computers that do not run JAX.

The graph is the actor network: input `observation`, float32 (B, env.OBS_SIZE) with a dynamic
batch B, output `action`, float32 (B,), the normalised asymmetric brake in [-1, 1] (turn-rate
command = action * v_xy / R_min; onnxruntime's tanh can overshoot 1 by one ulp, so clip to
[-1, 1] as the simulator does). The observation is computed outside the graph, exactly as
`env.observation` computes it: `policy/observation_numpy.py` does it in numpy alone (a single
file to copy to a flight computer), from the state and the file's metadata. (Putting the
observation in the graph fails in the exporter: its nearest-zone selection is a `fori_loop` over
the zones that closes over the position, which jax2onnx 0.17 cannot convert.)

The file carries what the observation needs in its `metadata_props`, every key prefixed
`parafoil_rl.` (`metadata` writes them, `read_metadata` reads them back typed):

    version              the parafoil-rl version that exported it
    observation_version  env.OBS_VERSION; observation_names: env.OBS_NAMES, comma-joined; obs_size
    input, output        the graph's input and output names
    scenario             the scenario's name; scenario_sha256: its content hash (scenario.scenario_sha256)
    scenario_json        the whole scenario as JSON, as the planner flies it (`wind_aware` its own)
    wind_aware           "true"/"false": the glide mismatch with the ground speed or the airspeed
    obs_scale, fine_scale, n_zone_obs   env.OBS_SCALE, env.FINE_SCALE, env.N_ZONE_OBS
    airspeed, sink_rate, max_turn_rate  the nominal vehicle (m/s, m/s, rad/s = v_xy / R_min)
    target, area, wind, zones           JSON lists: [x, y], [x_min, x_max, y_min, y_max], [wx, wy],
                                        [[x, y, radius], ...]

Exported with jax2onnx, checked with onnxruntime against the JAX policy on observations of
states drawn over the scenario, and the numpy observation built from the written metadata alone
checked against `env.observation` on the same states. Needs the `onnx` extra:
`pip install "parafoil-rl[onnx]"`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl import __version__, files
from parafoil_rl.policy import networks as nets
from parafoil_rl.policy import observation_numpy
from parafoil_rl.policy.store import TrainedPlanner
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, load_scenario, scenario_sha256

INPUT, OUTPUT = "observation", "action"
PREFIX = observation_numpy.PREFIX
# largest |numpy reference - env.observation| export_checked accepts. The float32 rounding of the
# simulator's arithmetic comes to <= 3e-6 (the tanh(. / 25) features; docs/design.md); a wrong
# constant or wind_aware in the metadata moves features by 1e-2 and more.
OBS_TOLERANCE = 1e-4


def _need(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise RuntimeError(f"ONNX export needs {module}; install the extra: pip install 'parafoil-rl[onnx]'") from None


def metadata(scenario: Scenario) -> dict[str, str]:
    """The `metadata_props` of a planner exported for `scenario`, as the planner flies it (a
    trained planner's own `wind_aware`: `TrainedPlanner.scenario_for`); module docstring."""
    v = scenario.vehicle
    data = {k: val for k, val in scenario.to_dict().items() if k != "source"}  # source: a local path
    fields = {
        "version": __version__,
        "observation_version": str(env.OBS_VERSION),
        "observation_names": ",".join(env.OBS_NAMES),
        "obs_size": str(env.OBS_SIZE),
        "input": INPUT,
        "output": OUTPUT,
        "scenario": scenario.name,
        "scenario_sha256": scenario_sha256(data),
        "scenario_json": json.dumps(data, sort_keys=True),
        "wind_aware": "true" if scenario.reward.wind_aware else "false",
        "obs_scale": repr(float(env.OBS_SCALE)),
        "fine_scale": repr(float(env.FINE_SCALE)),
        "n_zone_obs": str(env.N_ZONE_OBS),
        "airspeed": repr(float(v.airspeed)),
        "sink_rate": repr(float(v.sink_rate)),
        "max_turn_rate": repr(float(v.airspeed) / float(v.min_turn_radius)),
        "target": json.dumps([float(c) for c in scenario.target]),
        "area": json.dumps([float(c) for c in scenario.area]),
        "wind": json.dumps([float(c) for c in scenario.wind]),
        "zones": json.dumps([[float(z.x), float(z.y), float(z.radius)] for z in scenario.zones]),
    }
    return {PREFIX + k: text for k, text in fields.items()}


def observation_meta(scenario: Scenario | str) -> dict:
    """`read_metadata`'s dict for `scenario` (a name or path loads), without a file: what
    `observation_numpy.observation` takes."""
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    return observation_numpy.parse_metadata(metadata(scenario))


def read_metadata(path: str | Path) -> dict:
    """The `parafoil_rl.` metadata of the ONNX file at `path`, prefix dropped and values typed
    (`observation_numpy.parse_metadata`); a ValueError for a file without them."""
    onnx = _need("onnx")
    model = onnx.load(str(path), load_external_data=False)
    return observation_numpy.parse_metadata({p.key: p.value for p in model.metadata_props})


def to_onnx(actor_params, path: str | Path, scenario: Scenario | None = None) -> Path:
    """Write the actor (`nets.actor` with `actor_params`) as ONNX to `path`, atomically; with
    `scenario`, its `metadata` in the file's metadata_props."""
    for m in ("onnx", "jax2onnx"):
        _need(m)
    import onnx
    from jax2onnx import to_onnx as convert

    params = jax.tree_util.tree_map(jnp.asarray, actor_params)
    model = convert(
        lambda obs: nets.actor(params, obs),
        [("B", env.OBS_SIZE)],
        model_name="parafoil_planner",
        input_names=[INPUT],
        output_names=[OUTPUT],
    )
    if scenario is not None:  # set_model_props replaces the list: keep what the converter wrote
        props = {p.key: p.value for p in model.metadata_props}
        onnx.helper.set_model_props(model, {**props, **metadata(scenario)})
    onnx.checker.check_model(model)
    with files.atomic_output(path) as tmp:
        onnx.save(model, str(tmp))
    return path


def sample_states(params: env.EnvParams, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """n states spread over the scenario, as float32 arrays x, y, z, heading, prev_action,
    turn_rate: positions uniform outside the zones, heading uniform, altitude uniform in [0, z0],
    previous action uniform in [-1, 1] (the flown turn rate equal to it, as without actuator lag)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), 4)
    x, y, heading = jax.vmap(lambda k: env.sample_start(k, params))(jax.random.split(keys[0], n))
    z = jax.random.uniform(keys[1], (n,), minval=0.0, maxval=params.altitude)
    a = jax.random.uniform(keys[2], (n,), minval=-1.0, maxval=1.0)
    heading = jnp.mod(heading, 2 * jnp.pi)  # as env.state_at stores it
    out = dict(x=x, y=y, z=z, heading=heading, prev_action=a, turn_rate=a * params.vehicle.max_turn_rate)
    return {k: np.asarray(v, np.float32) for k, v in out.items()}


def observations_of(states: dict[str, np.ndarray], params: env.EnvParams) -> np.ndarray:
    """(n, OBS_SIZE) `env.observation`s of `sample_states`' states (no estimator)."""

    def obs(x, y, z, heading, prev_action, turn_rate):
        s = env.state_at(x, y, heading, params)._replace(z=z, prev_action=prev_action, turn_rate=turn_rate)
        return env.observation(s, params)

    return np.asarray(jax.jit(jax.vmap(obs))(**states))


def sample_observations(params: env.EnvParams, n: int, seed: int = 0) -> np.ndarray:
    """(n, OBS_SIZE) observations of `sample_states(params, n, seed)`."""
    return observations_of(sample_states(params, n, seed), params)


def verify(path: str | Path, actor_params, observations: np.ndarray, latency_calls: int = 2000) -> dict:
    """Compare the ONNX model at `path` with the JAX policy on `observations`; time one decision.

    Returns max_abs_error (max |a_onnx - a_jax|), n, and the onnxruntime latency of one decision
    (batch 1, one intra-op thread): median and 99th percentile in microseconds over
    `latency_calls` calls after warm-up."""
    ort = _need("onnxruntime")
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    obs = np.asarray(observations, np.float32)
    a_onnx = sess.run([OUTPUT], {INPUT: obs})[0]
    a_jax = np.asarray(jax.jit(nets.actor)(actor_params, jnp.asarray(obs)))
    err = float(np.max(np.abs(a_onnx.astype(np.float64) - a_jax.astype(np.float64))))
    one = obs[:1]
    for _ in range(50):
        sess.run([OUTPUT], {INPUT: one})
    times = np.empty(latency_calls)
    for i in range(latency_calls):
        row = obs[i % len(obs)][None]
        t0 = time.perf_counter()
        sess.run([OUTPUT], {INPUT: row})
        times[i] = time.perf_counter() - t0
    return {
        "n": int(len(obs)),
        "max_abs_error": err,
        "latency_us_median": float(np.median(times) * 1e6),
        "latency_us_p99": float(np.quantile(times, 0.99) * 1e6),
        "latency_calls": int(latency_calls),
        "onnxruntime": ort.__version__,
    }


MAX_CHECK_SAMPLES = 1_000_000  # observations compared by export_checked (34 float32 each: 136 MB at most)


def export_checked(
    planner, out: str | Path, scenario: Scenario | str, samples: int = 10_000, tolerance: float = 1e-5, seed: int = 0
) -> dict:
    """Write `planner` as ONNX to `out`, with the metadata of `scenario` as the planner flies it,
    only once onnxruntime agrees with JAX within `tolerance` on `samples` observations of the
    scenario and the numpy observation built from the written metadata alone matches
    `env.observation` within OBS_TOLERANCE; the check's report (errors, latency). On a failed
    check nothing is written (RuntimeError)."""
    out = Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"--out must end in .onnx, got {out}")
    if not 1 <= samples <= MAX_CHECK_SAMPLES:
        raise ValueError(f"--check-samples must lie in 1..{MAX_CHECK_SAMPLES:,}, got {samples}")
    if not tolerance > 0:
        raise ValueError(f"--tolerance must be > 0, got {tolerance}")
    files.check_output_file(out, "--out")
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if isinstance(planner, TrainedPlanner):
        scenario = planner.scenario_for(scenario)
    params = env.make_params(scenario)
    with files.atomic_output(out) as tmp:  # a unique temporary: two exports to one path never collide
        to_onnx(planner.params, tmp, scenario)
        states = sample_states(params, samples, seed)
        obs = observations_of(states, params)
        report = verify(tmp, planner.params, obs)
        if report["max_abs_error"] > tolerance:
            raise RuntimeError(
                f"ONNX check failed: max |a_onnx - a_jax| = {report['max_abs_error']:.3g} over {report['n']} observations "
                f"> --tolerance {tolerance:g}; nothing written"
            )
        reference = observation_numpy.observation(**states, meta=read_metadata(tmp))
        report["observation_max_abs_error"] = float(np.max(np.abs(reference.astype(np.float64) - obs)))
        if not report["observation_max_abs_error"] <= OBS_TOLERANCE:
            raise RuntimeError(
                f"ONNX check failed: the numpy observation from the file's metadata differs from env.observation "
                f"by {report['observation_max_abs_error']:.3g} > {OBS_TOLERANCE:g}; nothing written"
            )
    return report
