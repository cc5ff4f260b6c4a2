"""A trained planner as an ONNX model, for flight computers that do not run JAX.

The graph is the actor network: input `observation`, float32 (B, env.OBS_SIZE) with a dynamic
batch B, output `action`, float32 (B,), the normalised asymmetric brake in [-1, 1] (turn-rate
command = action * v_xy / R_min; onnxruntime's tanh can overshoot 1 by one ulp, so clip to
[-1, 1] as the simulator does). The observation is computed outside the graph, exactly as
`env.observation` computes it: docs/model.md, "Observation", gives every component and its
scaling for a reimplementation. (Putting the observation in the graph fails in the exporter:
its nearest-zone selection is a `fori_loop` over the zones that closes over the position,
which jax2onnx 0.17 cannot convert.)

Exported with jax2onnx, checked with onnxruntime against the JAX policy on observations of
states drawn over the scenario. Needs the `onnx` extra: `pip install "parafoil-rl[onnx]"`.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl import files
from parafoil_rl.policy import networks as nets
from parafoil_rl.sim import env

INPUT, OUTPUT = "observation", "action"


def _need(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise RuntimeError(f"ONNX export needs {module}; install the extra: pip install 'parafoil-rl[onnx]'") from None


def to_onnx(actor_params, path: str | Path) -> Path:
    """Write the actor (`nets.actor` with `actor_params`) as ONNX to `path`, atomically."""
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
    onnx.checker.check_model(model)
    with files.atomic_output(path) as tmp:
        onnx.save(model, str(tmp))
    return path


def sample_observations(params: env.EnvParams, n: int, seed: int = 0) -> np.ndarray:
    """(n, OBS_SIZE) observations of states spread over the scenario: positions uniform outside
    the zones, heading uniform, altitude uniform in [0, z0], previous action uniform in [-1, 1]
    (the flown turn rate equal to it, as without actuator lag)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), 4)
    x, y, heading = jax.vmap(lambda k: env.sample_start(k, params))(jax.random.split(keys[0], n))
    z = jax.random.uniform(keys[1], (n,), minval=0.0, maxval=params.altitude)
    a = jax.random.uniform(keys[2], (n,), minval=-1.0, maxval=1.0)

    def obs(x, y, z, h, a):
        s = env.state_at(x, y, h, params)._replace(z=z, prev_action=a, turn_rate=a * params.vehicle.max_turn_rate)
        return env.observation(s, params)

    return np.asarray(jax.jit(jax.vmap(obs))(x, y, z, heading, a))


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
    planner, out: str | Path, params: env.EnvParams, samples: int = 10_000, tolerance: float = 1e-5, seed: int = 0
) -> dict:
    """Write `planner` as ONNX to `out` only once onnxruntime agrees with JAX within `tolerance` on
    `samples` observations of `params`' scenario; the check's report (errors, latency). On a failed
    check nothing is written (RuntimeError)."""
    out = Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"--out must end in .onnx, got {out}")
    if not 1 <= samples <= MAX_CHECK_SAMPLES:
        raise ValueError(f"--check-samples must lie in 1..{MAX_CHECK_SAMPLES:,}, got {samples}")
    if not tolerance > 0:
        raise ValueError(f"--tolerance must be > 0, got {tolerance}")
    files.check_output_file(out, "--out")
    with files.atomic_output(out) as tmp:  # a unique temporary: two exports to one path never collide
        to_onnx(planner.params, tmp)
        report = verify(tmp, planner.params, sample_observations(params, samples, seed))
        if report["max_abs_error"] > tolerance:
            raise RuntimeError(
                f"ONNX check failed: max |a_onnx - a_jax| = {report['max_abs_error']:.3g} over {report['n']} observations "
                f"> --tolerance {tolerance:g}; nothing written"
            )
    return report
