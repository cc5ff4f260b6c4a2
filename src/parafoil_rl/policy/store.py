"""Trained planners: load a policy checkpoint (a path or a shipped name such as `itd3-env1`).

A planner is the actor network plus its manifest. Loading reads `.npz` arrays without pickle,
checks the checksum, and checks the policy against the scenario it will fly (observation size,
and a warning-free match of the scenario it was trained on when asked).
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.policy import checkpoint as ckpt
from parafoil_rl.policy import networks as nets
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, ScenarioError, scenario_from_dict, world_difference, world_of
from parafoil_rl.sim.validate import shadowed_warning

SHIPPED_DIR = "zoo"


class TrainedPlanner(NamedTuple):
    apply: Any  # (params, obs) -> action, jittable; pass to rollout.fly
    params: Any
    manifest: dict
    source: str

    def act(self, obs) -> float:
        """One decision: the action for one observation (jitted)."""
        return float(_act(self.params, jnp.asarray(obs, jnp.float32)))

    def scenario_for(self, scenario: Scenario) -> Scenario:
        """`scenario` as this planner must fly it: the observation's glide mismatch is wind-aware
        or not (`reward.wind_aware`) as it was in training, whatever the scenario file says.
        Manifests written before the option was recorded were trained without it."""
        trained = (self.manifest.get("scenario") or {}).get("reward") or {}
        return with_wind_aware(scenario, bool(trained.get("wind_aware", False)))

    def params_for(self, scenario: Scenario) -> env.EnvParams:
        """`scenario_for(scenario)` as EnvParams: the parameters this planner flies `scenario` with."""
        return env.make_params(self.scenario_for(scenario))


def with_wind_aware(scenario: Scenario, wind_aware: bool) -> Scenario:
    """`scenario` with its observation's glide mismatch wind-aware or not (`reward.wind_aware`)."""
    if wind_aware == scenario.reward.wind_aware:
        return scenario
    return scenario.replace(reward={**dataclasses.asdict(scenario.reward), "wind_aware": wind_aware})


@jax.jit
def _act(params, obs):
    return nets.actor(params, obs)


def flight_params(planner: Any, scenario: Scenario) -> env.EnvParams:
    """The EnvParams to fly `planner` on `scenario`: a trained planner's own observation settings
    (`TrainedPlanner.params_for`), or the scenario as it is for any other planner."""
    return planner.params_for(scenario) if isinstance(planner, TrainedPlanner) else env.make_params(scenario)


def actor_apply(params, obs):
    """The deterministic policy mu(s); module-level so `rollout` compiles it once."""
    return nets.actor(params, obs)


def shipped_names() -> list[str]:
    root = resources.files("parafoil_rl") / SHIPPED_DIR
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "policy.json").is_file())


GENERALIST = "itd3-general"  # the shipped planner trained over the scenario distribution


def default_planner_name(scenario: Scenario | str) -> str:
    """The planner a command flies when none is named: the shipped specialist trained on this
    scenario's content (itd3-NAME), else the generalist (`GENERALIST`) where it is shipped.
    A bare name (no Scenario to compare) gives itd3-NAME."""
    if not isinstance(scenario, Scenario):
        return f"itd3-{scenario}"
    specialist = f"itd3-{scenario.name}"
    shipped = shipped_names()
    if specialist in shipped and scenario_mismatch(ckpt.read_manifest(resolve(specialist)), scenario, "") is None:
        return specialist
    return GENERALIST if GENERALIST in shipped else specialist


def default_planner_note(scenario: Scenario, name: str) -> str | None:
    """The line a command prints when it picked the generalist by default, or None."""
    if name != GENERALIST:
        return None
    return f"no shipped specialist was trained on scenario '{scenario.name}': flying the generalist {GENERALIST}"


def resolve(name_or_path: str | Path) -> Path:
    """A shipped name -> its policy stem; a run folder or a policy file -> its stem."""
    text = str(name_or_path)
    if text in shipped_names():
        shadowed_warning(text, "planner")
        return Path(str(resources.files("parafoil_rl") / SHIPPED_DIR / text / "policy"))
    path = Path(text)
    if path.is_dir():
        for stem in (path / "policy", path / "seed_0" / "policy"):
            if stem.with_suffix(".json").is_file():
                return stem
        raise ckpt.CheckpointError(f"model {text}: no policy.json in that folder")
    if path.suffix in (".json", ".npz"):
        path = path.with_suffix("")
    if path.with_suffix(".json").is_file():
        return path
    shipped = ", ".join(shipped_names()) or "none installed"
    raise ckpt.CheckpointError(
        f"model {text}: not found (a run folder, a policy.npz/.json, or a shipped name: {shipped})"
    )


def check_manifest(manifest: dict, label: str) -> None:
    """Schema of a policy manifest: one-line `CheckpointError`s instead of tracebacks later."""
    if manifest.get("kind") != "policy":
        raise ckpt.CheckpointError(f"model {label}: it is a {manifest.get('kind')!r} checkpoint, not a policy")
    obs_size = manifest.get("obs_size")
    if obs_size != env.OBS_SIZE:
        raise ckpt.CheckpointError(
            f"model {label}: observation size {obs_size!r} does not match this version's {env.OBS_SIZE}"
        )
    hidden = manifest.get("hidden")
    if (
        not isinstance(hidden, list)
        or not hidden
        or not all(isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= 4096 for h in hidden)
    ):
        raise ckpt.CheckpointError(
            f"model {label}: manifest field 'hidden' must be a list of layer widths, got {hidden!r}"
        )
    scenario = manifest.get("scenario")
    if scenario is not None:
        if not isinstance(scenario, dict):
            raise ckpt.CheckpointError(
                f"model {label}: manifest field 'scenario' must be a table, got {type(scenario).__name__}"
            )
        try:
            world_of(scenario)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise ckpt.CheckpointError(f"model {label}: manifest field 'scenario' is malformed ({exc!r})") from None
        try:  # the whole table (reward, vehicle, ...) by the scenario files' own rules
            scenario_from_dict({k: v for k, v in scenario.items() if k != "source"}, f"model {label} manifest")
        except ScenarioError as exc:
            raise ckpt.CheckpointError(f"model {label}: manifest field 'scenario' is invalid: {exc}") from None


def load_planner(name_or_path: str | Path, scenario: Scenario | None = None) -> TrainedPlanner:
    """Load a trained policy; with `scenario`, check that it can fly it."""
    stem = resolve(name_or_path)
    manifest = ckpt.read_manifest(stem)
    check_manifest(manifest, str(name_or_path))
    hidden = tuple(manifest["hidden"])
    params, manifest = ckpt.load(stem, nets.actor_template(env.OBS_SIZE, hidden))
    params = jax.device_put(params)  # one transfer (jnp.asarray per leaf compiles a program each)
    if scenario is not None:
        check_scenario(manifest, scenario, str(name_or_path))
    return TrainedPlanner(apply=actor_apply, params=params, manifest=manifest, source=str(stem))


def trained_scenario(manifest: dict) -> Scenario | None:
    """The scenario a policy was trained on, rebuilt from its manifest (None when it names none)."""
    data = manifest.get("scenario")
    if not isinstance(data, dict):
        return None
    return scenario_from_dict({k: v for k, v in data.items() if k != "source"}, "the policy's manifest")


def scenario_mismatch(manifest: dict, scenario: Scenario, label: str) -> str | None:
    """Why the policy's training scenario differs from `scenario` by content (area, target,
    altitude, wind, zones, vehicle; never the [reward] table or the name alone), or None.

    A manifest without a scenario is compared by nothing and passes, and so does a generalist
    (trained on a scenario distribution): `outside_ranges` says where a scenario leaves its ranges."""
    if generalist_ranges(manifest):
        return None
    trained = manifest.get("scenario")
    if not isinstance(trained, dict) or "area" not in trained:
        return None
    diff = world_difference(trained, scenario.to_dict())
    if diff is None:
        return None
    name = trained.get("name", "?")
    if name == scenario.name:
        return f"model {label} was trained on a different scenario named '{name}' ({diff} differ)"
    return f"model {label} was trained on scenario '{name}', not '{scenario.name}' ({diff} differ)"


def generalist_ranges(manifest: dict) -> str:
    """The scenario ranges a generalist planner was trained on ("" for a one-scenario planner)."""
    config = manifest.get("config") if isinstance(manifest, dict) else None
    ranges = config.get("scenario_ranges") if isinstance(config, dict) else None
    return ranges if isinstance(ranges, str) else ""


def outside_ranges(manifest: dict, scenario: Scenario) -> list[str]:
    """Where `scenario` lies outside a generalist planner's training ranges (one line per field)."""
    ranges = generalist_ranges(manifest)
    if not ranges:
        return []
    from parafoil_rl.sim import sampler

    try:
        r = sampler.load_ranges(ranges)
    except ValueError:  # a user's ranges file that is not here any more: the shipped ones
        r = sampler.load_ranges()
    return [f"scenario '{scenario.name}' is outside the planner's training ranges: {p}" for p in r.problems(scenario)]


MISMATCH_HINT = " (--any-scenario: no warning)"


@contextlib.contextmanager
def mismatch_allowed(allowed: bool = True):
    """Inside, with `allowed`, a policy trained on another scenario loads without `check_scenario`'s
    warning (what --any-scenario asks); a generalist off its training ranges still warns."""
    with warnings.catch_warnings():
        if allowed:
            warnings.filterwarnings("ignore", message=r"model .* was trained on ")
        yield


def load_for_scenario(model: str | Path, scenario: Scenario, any_scenario: bool, verb: str) -> TrainedPlanner:
    """load_planner for a command that writes the scenario into what it makes (export): a planner
    trained on a scenario of other content is refused (ValueError) unless `any_scenario`, where
    flying one only warns (`check_scenario`)."""
    with mismatch_allowed():
        planner = load_planner(model, scenario)
    problem = scenario_mismatch(planner.manifest, scenario, str(model))
    if problem and not any_scenario:
        raise ValueError(f"{problem} (pass --any-scenario to {verb} it anyway)")
    return planner


def check_scenario(manifest: dict, scenario: Scenario, label: str) -> None:
    """A policy flies any scenario with its observation size (checked by `load_planner`); warn
    when it was trained on a scenario of other content, whatever the names say, or (a generalist)
    when the scenario lies outside its training ranges."""
    problem = scenario_mismatch(manifest, scenario, label)
    if problem:
        warnings.warn(f"{problem}; it may crash where a specialist would not{MISMATCH_HINT}", stacklevel=3)
    for line in outside_ranges(manifest, scenario):
        warnings.warn(line, stacklevel=3)
