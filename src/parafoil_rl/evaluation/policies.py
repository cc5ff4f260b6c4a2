"""Any policy as one thing that flies a batch: a trained planner, a baseline, an ONNX file, an
SB3 model or a Python callable.

`as_policy(obj)` turns what a user has into one of three kinds, which `evaluate` scores the
same way (same starts, labels and disturbance draws):

    JaxPolicy     `apply(params, obs) -> action` for one observation, flown under `jit`/`vmap`
                  (rollout.fly): a trained planner (a shipped name, a run folder, a policy
                  file, a `TrainedPlanner`) or the `guidance` law
    HostPolicy    `act(obs) -> actions` on the whole batch, an (N, OBS_SIZE) float32 numpy array
                  in and (N, 1) (or (N,)) out, called once per step from Python
                  (host_rollout.fly_host): a callable, an ONNX file or session, an SB3 model
    SolverPolicy  `ocp` or `mpc`, one optimal-control solve per flight or per replan (planners/mpc.py)

A callable is taken as batched `obs -> action`; a JAX function of `(params, obs)` is a
`JaxPolicy(name, apply, params)`. onnxruntime and stable-baselines3 are optional: imported
only for an ONNX file or an SB3 model file, with an error saying what to install.
"""

from __future__ import annotations

import dataclasses
import importlib
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from parafoil_rl.policy import observation_numpy
from parafoil_rl.policy.store import MISMATCH_HINT, TrainedPlanner, load_planner, with_wind_aware
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, world_difference

BASELINES = ("guidance", "ocp", "mpc")  # planners that are not trained models
SOLVERS = ("ocp", "mpc")  # baselines that solve an optimal-control problem (not shielded)
SB3_ALGOS = ("TD3", "DDPG", "SAC", "PPO", "A2C")  # tried in this order for an SB3 .zip


@dataclass(frozen=True)
class JaxPolicy:
    """A policy JAX can trace: `apply(params, obs)` maps one observation to one action."""

    name: str
    apply: Callable
    params: Any = None
    planner: TrainedPlanner | None = None  # a trained planner keeps its own observation settings

    def flight_params(self, scenario: Scenario) -> env.EnvParams:
        """`scenario` as this policy must fly it (`TrainedPlanner.params_for` for a trained one)."""
        return self.planner.params_for(scenario) if self.planner is not None else env.make_params(scenario)


@dataclass(frozen=True)
class HostPolicy:
    """A policy called from Python on the whole batch: `act((N, OBS_SIZE) float32) -> (N, 1)`."""

    name: str
    act: Callable[[np.ndarray], Any]
    wind_aware: bool | None = None  # an exported planner's own setting (its file's metadata); None: the scenario's

    def flight_params(self, scenario: Scenario) -> env.EnvParams:
        """`scenario` as this policy flies it: with an exported planner's `wind_aware`, as trained."""
        return env.make_params(scenario if self.wind_aware is None else with_wind_aware(scenario, self.wind_aware))

    def actions(self, obs: np.ndarray) -> np.ndarray:
        """The policy's (N,) float32 actions for the (N, OBS_SIZE) observations; a ValueError
        naming the shape when the policy returns anything else than N actions."""
        out = np.asarray(self.act(obs), dtype=np.float32)
        n = obs.shape[0]
        if out.shape not in ((n, 1), (n,)):
            raise ValueError(
                f"policy {self.name}: returned actions of shape {out.shape} for observations of shape "
                f"{obs.shape}; a policy maps an (N, {env.OBS_SIZE}) array to an (N, 1) array of actions in [-1, 1]"
            )
        return out.reshape(n)


@dataclass(frozen=True)
class SolverPolicy:
    """`ocp` (one plan per flight, flown open loop) or `mpc` (replanned every `replan_every` s)."""

    name: str
    replan_every: int | None = None

    def flight_params(self, scenario: Scenario) -> env.EnvParams:
        return env.make_params(scenario)


Policy = JaxPolicy | HostPolicy | SolverPolicy


def as_policy(obj: Any, scenario: Scenario | None = None, name: str | None = None, replan_every=None) -> Policy:
    """`obj` as a policy that `evaluate` can fly (module docstring for what it takes).

    A string or path is a baseline (`guidance`, `ocp`, `mpc`), an `.onnx` file, an SB3 `.zip`,
    `module:function` (a callable to import), or a trained planner (a shipped name, a run folder,
    a policy.npz/json; checked against `scenario` when given). `name` labels the result."""
    if isinstance(obj, JaxPolicy | HostPolicy | SolverPolicy):
        return obj
    if isinstance(obj, TrainedPlanner):
        return JaxPolicy(name or obj.source, obj.apply, obj.params, obj)
    if isinstance(obj, str | Path):
        return _from_text(str(obj), scenario, name, replan_every)
    if hasattr(obj, "predict"):  # an SB3 model (or anything with SB3's predict)
        return sb3_policy(obj, name or type(obj).__name__)
    if hasattr(obj, "run") and hasattr(obj, "get_inputs"):  # an onnxruntime.InferenceSession
        return session_policy(obj, name or "onnx")
    if callable(obj):
        label = getattr(obj, "__name__", "") or type(obj).__name__
        return HostPolicy(name or ("callable" if label == "<lambda>" else label), obj)
    raise TypeError(
        f"policy: cannot fly a {type(obj).__name__}; give a planner name or path, an ONNX file, "
        "an SB3 model or a callable (N, 34) -> (N, 1)"
    )


def _from_text(text: str, scenario, name, replan_every) -> Policy:
    if text == "guidance":
        from parafoil_rl.planners.guidance import guidance_policy

        return JaxPolicy(name or text, guidance_policy, None)
    if text in SOLVERS:
        return SolverPolicy(name or text, replan_every if text == "mpc" else None)
    path = Path(text)
    if path.suffix == ".onnx":
        return onnx_policy(path, name, scenario)
    if path.suffix == ".zip":
        return sb3_policy(load_sb3(path), name or text)
    if ":" in text and not path.exists():
        return as_policy(import_callable(text), scenario, name or text)
    return as_policy(load_planner(text, scenario), name=name or text)


def import_callable(text: str) -> Callable:
    """`package.module:function` -> the function (a ValueError naming `text` otherwise)."""
    module, _, attr = text.partition(":")
    try:
        fn = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ValueError(f"model {text}: cannot import it as module:function ({exc})") from None
    if not callable(fn):
        raise ValueError(f"model {text}: {attr} is not callable")
    return fn


def _need(module: str, extra: str, what: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise RuntimeError(f"{what} needs {module}: pip install {extra}") from None


def onnx_policy(path: str | Path, name: str | None = None, scenario: Scenario | None = None) -> HostPolicy:
    """An ONNX model file (input (B, OBS_SIZE) float32, output (B,) or (B, 1); `parafoil-rl export`
    writes one) as a host policy, run by onnxruntime on the CPU. A file with `parafoil-rl export`'s
    metadata flies with its own `wind_aware`; flown on a scenario of other content than the one
    it was exported for, it warns (as a trained planner does)."""
    ort = _need("onnxruntime", "'parafoil-rl[onnx]'", f"model {path}: an ONNX file")
    if not Path(path).is_file():
        raise ValueError(f"model {path}: no such ONNX file")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    policy = session_policy(sess, name or str(path))
    props = sess.get_modelmeta().custom_metadata_map
    if not any(k.startswith(observation_numpy.PREFIX) for k in props):  # exported before the metadata
        return policy
    meta = observation_numpy.parse_metadata(props)
    if scenario is not None:
        problem = world_difference(meta["scenario_json"], scenario.to_dict())
        if problem:
            warnings.warn(
                f"model {path} was exported for scenario '{meta.get('scenario', '?')}', not '{scenario.name}' "
                f"({problem} differ); it may crash where a specialist would not{MISMATCH_HINT}",
                stacklevel=2,
            )
    return dataclasses.replace(policy, wind_aware=meta["wind_aware"])


def session_policy(sess, name: str) -> HostPolicy:
    """An onnxruntime `InferenceSession` as a host policy (its first input and first output).
    A graph of several inputs (`export --state-input`: the observation inside) is refused: a
    host policy maps the observation to the action."""
    if len(sess.get_inputs()) != 1:
        names = ", ".join(i.name for i in sess.get_inputs())
        raise ValueError(
            f"model {name}: the ONNX graph takes {names}, not one observation input (exported with --state-input?); "
            "score the file exported without --state-input"
        )
    inp, out = sess.get_inputs()[0].name, sess.get_outputs()[0].name
    return HostPolicy(name, lambda obs: sess.run([out], {inp: np.asarray(obs, np.float32)})[0])


def sb3_policy(model, name: str) -> HostPolicy:
    """An SB3 model (anything with `predict(obs, deterministic=True) -> (actions, state)`),
    deterministic, as a host policy."""
    return HostPolicy(name, lambda obs: model.predict(obs, deterministic=True)[0])


def load_sb3(path: str | Path):
    """An SB3 model saved with `model.save(path)`: the first of SB3_ALGOS that loads it."""
    sb3 = _need("stable_baselines3", "stable-baselines3", f"model {path}: an SB3 model file")
    if not Path(path).is_file():
        raise ValueError(f"model {path}: no such SB3 model file")
    for algo in SB3_ALGOS:
        try:
            return getattr(sb3, algo).load(str(path), device="cpu")
        except Exception:  # another algorithm's file: try the next
            continue
    raise ValueError(f"model {path}: not an SB3 model of {', '.join(SB3_ALGOS)}")
