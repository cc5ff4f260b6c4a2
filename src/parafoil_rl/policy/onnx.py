"""A trained planner as an ONNX model, for flight computers that do not run JAX.

The graph is the actor network: input `observation`, float32 (B, env.OBS_SIZE) with a dynamic
batch B, output `action`, float32 (B,), the normalised asymmetric brake in [-1, 1] (turn-rate
command = action * v_xy / R_min; onnxruntime's tanh can overshoot 1 by one ulp, so clip to
[-1, 1] as the simulator does). The observation is computed outside the graph, exactly as
`env.observation` computes it: `policy/observation_numpy.py` does it in numpy alone (a single
file to copy to a flight computer), from the state and the file's metadata.

With `state_input` (`parafoil-rl export --state-input`) the observation is inside the graph
instead (`policy/observation_graph.py`, the numpy file's computation in JAX, which jax2onnx
converts; `env.observation` itself it cannot): inputs `state`, float32 (B, 6) = x, y, z,
heading, previous action, turn rate, and `estimate`, float32 (B, 3) = wind x, wind y, sink rate
(the scenario's wind and nominal sink rate without an estimator); the same output.

The file carries what the observation needs in its `metadata_props`, every key prefixed
`parafoil_rl.` (`metadata` writes them, `read_metadata` reads them back typed):

    version              the parafoil-rl version that exported it
    observation_version  env.OBS_VERSION; observation_names: env.OBS_NAMES, comma-joined; obs_size
    input, output        the graph's input and output names ("state,estimate" with the observation inside)
    state_names, estimate_names   with the observation inside: the columns of its two inputs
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
from parafoil_rl.policy import observation_graph, observation_numpy
from parafoil_rl.policy.store import TrainedPlanner
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, load_scenario, scenario_sha256

INPUT, OUTPUT = "observation", "action"
# the largest |a_onnx - a_jax| export accepts by default: with the observation as input, and with
# it inside the graph (whose float32 observation differs from the simulator's by a few 1e-6)
TOLERANCE, STATE_INPUT_TOLERANCE = 1e-5, 5e-5
STATE_INPUTS = ("state", "estimate")  # the inputs of a graph with the observation inside (--state-input)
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


def to_onnx(actor_params, path: str | Path, scenario: Scenario | None = None, state_input: bool = False) -> Path:
    """Write the actor (`nets.actor` with `actor_params`) as ONNX to `path`, atomically; with
    `scenario`, its `metadata` in the file's metadata_props. With `state_input` (needs the
    scenario) the graph computes the observation itself (`observation_graph`): its inputs are
    `state` (B, 6) and `estimate` (B, 3) instead of `observation` (B, 34)."""
    for m in ("onnx", "jax2onnx"):
        _need(m)
    import onnx
    from jax2onnx import to_onnx as convert

    params = jax.tree_util.tree_map(jnp.asarray, actor_params)
    props = {} if scenario is None else metadata(scenario)
    if state_input:
        if scenario is None:
            raise ValueError("an ONNX graph with the observation inside needs the scenario")
        meta = observation_numpy.parse_metadata(props)
        props[PREFIX + "input"] = ",".join(STATE_INPUTS)
        props[PREFIX + "state_names"] = ",".join(observation_graph.STATE_NAMES)
        props[PREFIX + "estimate_names"] = ",".join(observation_graph.ESTIMATE_NAMES)
        fn = lambda state, estimate: nets.actor(params, observation_graph.observation(state, estimate, meta))  # noqa: E731
        shapes = [("B", len(observation_graph.STATE_NAMES)), ("B", len(observation_graph.ESTIMATE_NAMES))]
    else:
        fn, shapes = (lambda obs: nets.actor(params, obs)), [("B", env.OBS_SIZE)]
    names = list(STATE_INPUTS) if state_input else [INPUT]
    model = convert(fn, shapes, model_name="parafoil_planner", input_names=names, output_names=[OUTPUT])
    if props:  # set_model_props replaces the list: keep what the converter wrote
        kept = {p.key: p.value for p in model.metadata_props}
        onnx.helper.set_model_props(model, {**kept, **props})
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


def state_inputs(states: dict[str, np.ndarray], params: env.EnvParams) -> dict[str, np.ndarray]:
    """The `state` and `estimate` inputs of a graph with the observation inside, for
    `sample_states`' states (the scenario's wind, the nominal sink rate)."""
    state = np.stack([states[k] for k in observation_graph.STATE_NAMES], axis=1).astype(np.float32)
    n = state.shape[0]
    wind = np.broadcast_to(np.asarray(params.wind, np.float32), (n, 2))
    sink = np.full((n, 1), float(params.vehicle.sink_rate), np.float32)
    return {"state": state, "estimate": np.concatenate([wind, sink], axis=1)}


def verify(path: str | Path, actor_params, observations: np.ndarray, latency_calls: int = 2000, inputs=None) -> dict:
    """Compare the ONNX model at `path` with the JAX policy on `observations`; time one decision.
    `inputs`: the graph's own inputs when they are not the observations (`state_inputs`).

    Returns max_abs_error (max |a_onnx - a_jax|), n, and the onnxruntime latency of one decision
    (batch 1, one intra-op thread): median and 99th percentile in microseconds over
    `latency_calls` calls after warm-up."""
    ort = _need("onnxruntime")
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    obs = np.asarray(observations, np.float32)
    feed = {INPUT: obs} if inputs is None else inputs
    a_onnx = sess.run([OUTPUT], feed)[0]
    a_jax = np.asarray(jax.jit(nets.actor)(actor_params, jnp.asarray(obs)))
    err = float(np.max(np.abs(a_onnx.astype(np.float64) - a_jax.astype(np.float64))))
    row_of = lambda i: {k: v[i % len(obs)][None] for k, v in feed.items()}  # noqa: E731
    for _ in range(50):
        sess.run([OUTPUT], row_of(0))
    times = np.empty(latency_calls)
    for i in range(latency_calls):
        row = row_of(i)
        t0 = time.perf_counter()
        sess.run([OUTPUT], row)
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
    planner,
    out: str | Path,
    scenario: Scenario | str,
    samples: int = 10_000,
    tolerance: float | None = None,
    seed: int = 0,
    state_input: bool = False,
    progress=None,
) -> dict:
    """Write `planner` as ONNX to `out`, with the metadata of `scenario` as the planner flies it,
    only once onnxruntime agrees with JAX within `tolerance` on `samples` observations of the
    scenario and the numpy observation built from the written metadata alone matches
    `env.observation` within OBS_TOLERANCE; the check's report (errors, latency). On a failed
    check nothing is written (RuntimeError). With `state_input` the graph takes the state and
    the estimate (`to_onnx`), and its actions are compared with the JAX policy flying
    `env.observation` of the same states: the observation inside the graph is checked too.
    `tolerance` None: TOLERANCE, or STATE_INPUT_TOLERANCE with `state_input`. `progress(stage)`
    is told each stage as it begins."""
    say = progress or (lambda stage: None)
    if tolerance is None:
        tolerance = STATE_INPUT_TOLERANCE if state_input else TOLERANCE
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
        say("converting with jax2onnx")
        to_onnx(planner.params, tmp, scenario, state_input=state_input)
        say(f"checking it in onnxruntime on {samples:,} states")
        states = sample_states(params, samples, seed)
        obs = observations_of(states, params)
        report = verify(tmp, planner.params, obs, inputs=state_inputs(states, params) if state_input else None)
        report["input"] = ",".join(STATE_INPUTS) if state_input else INPUT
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
