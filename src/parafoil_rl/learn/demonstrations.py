"""Optimal-control demonstrations in the replay buffer: learning guided by the OCP.

    parafoil-rl demonstrations --scenario env1 --starts 400 --seed 0 --out demos/env1
    parafoil-rl train --scenario env1 --set demonstrations=demos/env1

Why: a learned planner's last metres are where it is weakest (docs/results.md), and the OCP
lands within millimetres on the same model. `make` flies the OCP from training starts (the
run's own exploring-start distribution, so the flights cover the final approach as training
does) and replays each plan through `env.step`, so every transition carries exactly the
reward, the termination and the observation that training would have stored. A run with
`demonstrations` set starts with these transitions in its replay buffer, beside its own
experience; they are never privileged otherwise (uniform sampling; first in, first out once
the buffer is full).

What it costs: one OCP solve per flight (about 0.2-1 s of CPU on env1 and env2; the symbolic
build is paid once per horizon length, then cached). The file is an ordinary checkpoint pair
(`.npz` arrays + `.json` manifest, no pickle) that records the scenario it was flown on; a run
on another scenario, or with another start distribution, refuses it.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.files import read_limited
from parafoil_rl.policy import checkpoint as ckpt
from parafoil_rl.sim.scenario import ScenarioError, same_scenario, scenario_from_dict
from parafoil_rl.sim.validate import is_regular_file

KIND = "ocp_demonstrations"


MAX_MANIFEST_BYTES = 10_000_000  # a manifest is a few kB; a larger one is not ours
MAX_BYTES = 4 * 2**30  # demonstrations loaded at most (about 14 M transitions of 34 features)


class NoDemonstrations(ValueError):
    """Not one start of a scenario could be solved and flown."""


class Demonstrations(NamedTuple):
    """(N,) transitions, in replay-buffer order (flight after flight)."""

    obs: np.ndarray  # (N, obs_size)
    action: np.ndarray
    reward: np.ndarray
    done: np.ndarray  # true terminal (landed or crashed)
    next_obs: np.ndarray


def _scenario_record(scenario) -> dict:
    return {k: v for k, v in scenario.to_dict().items() if k not in ("source", "description")}


def _starts_record(config) -> dict:
    return {"start_altitude_min": config.start_altitude_min, "start_reachable": config.start_reachable}


def make(
    scenario, config, flights: int, seed: int = 0, progress=None, margin: float = 0.05
) -> tuple[Demonstrations, dict]:
    """Fly the OCP from `flights` starts drawn from `config`'s training-start distribution on
    `scenario`; returns the transitions and a summary (flights flown, solver failures, landings,
    mean landing error, CPU). A low exploring start may not reach the target at all: its
    demonstration is then the OCP's closest landing. `margin` (m) is the OCP's extra clearance
    from zones and edges (its default 0.05 m grazes them; a larger one demonstrates keeping clear)."""
    from parafoil_rl.planners import ocp
    from parafoil_rl.sim import env

    params = env.with_exploring_starts(env.make_params(scenario), config.start_altitude_min, config.start_reachable)
    reset = jax.jit(env.reset)
    step = jax.jit(env.step)
    rows: list[tuple] = []
    failed, errors, gaps, crashes, cpu = 0, [], [], 0, 0.0
    for i in range(flights):
        _, state = reset(jax.random.fold_in(jax.random.PRNGKey(seed), i), params)
        start = (float(state.x), float(state.y), float(state.heading))
        try:  # the robust recipe (docs/ocp.md): several guesses, restarts and a taper, or a clear failure
            result = ocp.plan_robust(
                params, start, altitude=float(state.z), extra_margin=margin, raise_on_failure=False
            )
            cpu += result.cpu_time_s
        except ocp.OCPError:
            result = None
        if result is None or not result.success:
            failed += 1
            continue
        obs = env.observation(state, params)
        for k in range(env.max_steps(params)):
            a = float(result.actions[k]) if k < len(result.actions) else 0.0
            next_obs, state, reward, done, _ = step(None, state, jnp.float32(a), params)
            rows.append((np.asarray(obs), a, float(reward), bool(done), np.asarray(next_obs)))
            obs = next_obs
            if bool(done):
                break
        if int(state.outcome) == env.LANDED:
            errors.append(float(state.landing_error))
            gaps.append(abs(float(state.landing_error) - float(result.predicted_landing_error)))
        else:
            crashes += 1
        if progress is not None:
            progress(i + 1, flights)
    if not rows:
        raise NoDemonstrations(f"no OCP demonstration could be flown on '{scenario.name}' ({failed} failed solves)")
    demos = Demonstrations(
        obs=np.stack([r[0] for r in rows]).astype(np.float32),
        action=np.array([r[1] for r in rows], np.float32),
        reward=np.array([r[2] for r in rows], np.float32),
        done=np.array([r[3] for r in rows], np.float32),
        next_obs=np.stack([r[4] for r in rows]).astype(np.float32),
    )
    summary = {
        "flights": flights,
        "ocp_extra_margin_m": margin,
        "failed_solves": failed,
        "landed": len(errors),
        "crashed": crashes,
        "mean_landing_error_m": float(np.mean(errors)) if errors else None,
        # the simulator against the OCP's own float64 prediction: the plan is replayed exactly
        "max_replay_gap_m": float(np.max(gaps)) if gaps else None,
        "transitions": int(demos.action.size),
        "solver_cpu_s": cpu,
    }
    return demos, summary


def _ranges_record(ranges) -> dict:
    """The ranges as a manifest records them (JSON lists; no `zones_weights` when uniform, as
    manifests written before the field have it)."""
    record = {k: v for k, v in dataclasses.asdict(ranges).items() if k != "source"}
    weights = record.pop("zones_weights")
    return {**record, "zones_weights": list(weights)} if weights else record


def make_over_ranges(
    base, config, ranges, scenarios: int, starts: int, seed: int = 0, progress=None, margin: float = 0.05
) -> tuple[Demonstrations, dict]:
    """OCP demonstrations for a run over a scenario distribution (`scenario_ranges`): `scenarios`
    scenarios drawn from `ranges` with `seed` (`sampler.sample_scenarios`), each flown by `make`
    from `starts` of its own training starts. Every drawn scenario keeps `base`'s vehicle and
    reward, as the training draws do (`randomization.ScenarioDraws`). The observation is relative
    to the vehicle, so the transitions of all scenarios share one replay buffer. A scenario on
    which no start can be solved is counted in the summary and skipped."""
    from parafoil_rl.sim import sampler

    drawn = sampler.sample_scenarios(scenarios, seed, ranges, prefix="demonstration")
    parts, totals = [], {"scenarios": scenarios, "scenarios_without_any": 0}
    for i, s in enumerate(drawn):
        s = s.replace(vehicle=base.vehicle, reward=base.reward)
        try:
            demos, summary = make(s, config, starts, seed=seed + i, margin=margin)
        except NoDemonstrations:  # not one start solved: nothing to learn from this scenario
            totals["scenarios_without_any"] += 1
            summary = {"flights": starts, "failed_solves": starts}
        else:
            parts.append(demos)
        for k in ("flights", "failed_solves", "landed", "crashed", "transitions", "solver_cpu_s"):
            totals[k] = totals.get(k, 0) + summary.get(k, 0)
        totals["landing_error_sum_m"] = totals.get("landing_error_sum_m", 0.0) + (
            (summary.get("mean_landing_error_m") or 0.0) * summary.get("landed", 0)
        )
        gap = summary.get("max_replay_gap_m")
        if gap is not None:
            totals["max_replay_gap_m"] = max(totals.get("max_replay_gap_m", 0.0), gap)
        if progress is not None:
            progress(i + 1, scenarios)
    if not parts:
        raise ValueError(f"no OCP demonstration could be flown on any of the {scenarios} drawn scenarios")
    demos = Demonstrations(*(np.concatenate(a) for a in zip(*parts)))
    landed = totals.pop("landing_error_sum_m")
    totals["mean_landing_error_m"] = landed / totals["landed"] if totals["landed"] else None
    totals["ocp_extra_margin_m"], totals["starts_per_scenario"], totals["seed"] = margin, starts, seed
    return demos, totals


def save(path: str | Path, demos: Demonstrations, scenario, config, summary: dict, ranges=None) -> Path:
    """Write `demos` as a checkpoint pair. With `ranges` (demonstrations over a distribution) the
    manifest records the ranges beside `scenario`, the base whose vehicle and reward they carry."""
    manifest = {
        "kind": KIND,
        "scenario": _scenario_record(scenario),
        "starts": _starts_record(config),
        "obs_size": int(demos.obs.shape[1]),
        "summary": summary,
    }
    if ranges is not None:
        manifest["scenario_ranges"] = _ranges_record(ranges)
    return ckpt.save(Path(path), demos, manifest, compress=True)


def load(path: str | Path, scenario, config, obs_size: int) -> Demonstrations:
    """The demonstrations at `path` (a checkpoint stem, or its .npz/.json), checked against the
    run: the same scenario, the same start distribution, the observation size, finite values."""
    stem = Path(path)
    if stem.suffix in (".npz", ".json"):
        stem = stem.with_suffix("")
    try:  # the array shapes the manifest states; the load below checks them and the checksums
        head = json.loads(read_limited(stem.with_suffix(".json"), MAX_MANIFEST_BYTES, "manifest").decode("utf-8"))
        n, size = int(head["summary"]["transitions"]), int(head["obs_size"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        hint = ""
        if not is_regular_file(stem.with_suffix(".json")):
            hint = f" (make it: parafoil-rl demonstrations --scenario {scenario.name} --out {stem})"
        raise ValueError(f"demonstrations {path}: no readable manifest {stem.with_suffix('.json')}{hint}") from None
    if size != obs_size:
        raise ValueError(f"demonstrations {path}: observations of size {size}, the run's are {obs_size}")
    need = n * (2 * size + 3) * 4  # bytes of the arrays about to be allocated
    if not 1 <= n or need > MAX_BYTES:
        raise ValueError(
            f"demonstrations {path}: the manifest claims {n:,} transitions ({need / 2**30:.1f} GiB); "
            f"at least 1 and at most {MAX_BYTES / 2**30:.0f} GiB are loaded"
        )
    vec = np.zeros((n,), np.float32)
    template = Demonstrations(np.zeros((n, size), np.float32), vec, vec, vec, np.zeros((n, size), np.float32))
    try:
        arrays, manifest = ckpt.load(stem, template)
    except ckpt.CheckpointError as exc:
        raise ValueError(f"demonstrations {path}: {exc}") from None
    if manifest.get("kind") != KIND:
        raise ValueError(f"demonstrations {path}: not an OCP demonstrations file (kind {manifest.get('kind')!r})")
    try:
        flown = scenario_from_dict(manifest.get("scenario"), f"demonstrations {path}")
    except ScenarioError as exc:
        raise ValueError(str(exc)) from None
    _check_ranges(path, manifest.get("scenario_ranges"), config)
    if manifest.get("scenario_ranges") is not None:  # a distribution's: the base's vehicle and reward
        if flown.reward != scenario.reward or flown.vehicle != scenario.vehicle:
            raise ValueError(
                f"demonstrations {path} carry the reward and vehicle of '{flown.name}', not this run's '{scenario.name}'"
            )
    elif not same_scenario(flown, scenario, with_reward=True):  # the rewards they carry are the run's
        raise ValueError(
            f"demonstrations {path} were flown on another scenario "
            f"('{flown.name}'; world or reward differ), not this run's '{scenario.name}'"
        )
    if manifest.get("starts") != _starts_record(config):
        raise ValueError(
            f"demonstrations {path} were flown from other starts ({manifest.get('starts')}); "
            f"this run trains from {_starts_record(config)}"
        )
    demos = Demonstrations(*(np.asarray(a, np.float32) for a in arrays))
    if not all(np.all(np.isfinite(a)) for a in demos):
        raise ValueError(f"demonstrations {path}: non-finite values")
    return demos


def _check_ranges(path, recorded, config) -> None:
    """Demonstrations over a distribution go with a run over the same distribution, and only those."""
    if not config.scenario_ranges:
        if recorded is not None:
            raise ValueError(
                f"demonstrations {path} were flown over a scenario distribution; this run flies one scenario "
                "(set scenario_ranges, or make them with --scenario alone)"
            )
        return
    from parafoil_rl.sim.sampler import load_ranges

    if recorded is None:
        raise ValueError(
            f"demonstrations {path} were flown on one scenario; this run draws from scenario_ranges="
            f"{config.scenario_ranges} (make them with --ranges)"
        )
    if recorded != _ranges_record(load_ranges(config.scenario_ranges)):
        raise ValueError(
            f"demonstrations {path} were flown over other scenario ranges than this run's "
            f"scenario_ranges={config.scenario_ranges}"
        )


def prefill(buffer, demos: Demonstrations):
    """`buffer` with `demos` written from its start (they must fit in it)."""
    n = demos.action.shape[0]
    capacity = buffer.action.shape[0]
    if n > capacity:
        raise ValueError(f"{n} demonstration transitions do not fit a replay buffer of {capacity}")
    put = lambda full, part: full.at[:n].set(jnp.asarray(part))  # noqa: E731
    return buffer._replace(
        obs=put(buffer.obs, demos.obs),
        action=put(buffer.action, demos.action),
        reward=put(buffer.reward, demos.reward),
        done=put(buffer.done, demos.done),
        next_obs=put(buffer.next_obs, demos.next_obs),
        size=jnp.int32(n),
        ptr=jnp.int32(n % capacity),
    )


if __name__ == "__main__":  # `python -m parafoil_rl.learn.demonstrations`: the `demonstrations` command
    import sys

    from parafoil_rl.app.cli import main

    raise SystemExit(main(["demonstrations", *sys.argv[1:]]))
