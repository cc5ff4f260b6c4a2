"""The constants and definitions that README.md and docs/*.md state, read out of the docs' own
sentences and compared with the code: a scenario file, a training config, a CLI default, a
module constant, or a number the code computes in a moment (a margin, a flight's step count).

Each check names the doc's words around its numbers, so it fails when the doc's sentence or
the code's value changes. Measured results (rates, errors, timings) carry the command and the
date that produced them, beside them in the doc; the last tests compare some of them with the
committed results files they cite (nothing is measured here). No training, no rollout: the
whole file takes seconds."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest

from parafoil_rl.learn.agents import AgentConfig, load_config
from parafoil_rl.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
NUM = r"([-+]?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?)"


@functools.cache
def _text(doc: str) -> str:
    """The doc with every run of whitespace as one space (a rewrapped line reads the same)."""
    return " ".join((ROOT / doc).read_text().split())


def numbers(doc: str, line: str, text: str | None = None) -> list[float]:
    """The numbers at the `{}` places of `line`, which must occur exactly once in `doc`."""
    parts = [re.escape(" ".join(p.split(" "))) for p in " ".join(line.split()).split("{}")]
    hits = re.findall(NUM.join(parts), _text(doc) if text is None else text)
    assert len(hits) == 1, f"{doc}: {len(hits)} places read {line!r} (the doc's sentence changed?)"
    found = hits[0] if isinstance(hits[0], tuple) else (hits[0],)
    return [float(s.replace(",", "")) for s in found]


def number(doc: str, line: str) -> float:
    (value,) = numbers(doc, line)
    return value


def says(doc: str, line: str) -> None:
    """`line` (no number to read: a value spelled out) occurs in `doc`."""
    assert " ".join(line.split()) in _text(doc), f"{doc} no longer says {line!r}"


def cli_defaults(command: str, sub: str | None = None) -> dict[str, object]:
    """`parafoil-rl COMMAND [SUB]`'s flags and their defaults, from its argparse parser."""
    from parafoil_rl.app import cli

    def subparser(parser, name):
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return action.choices[name]

    p = subparser(cli.build_parser([command]), command)
    p = subparser(p, sub) if sub else p
    return {a.option_strings[0]: a.default for a in p._actions if a.option_strings}


@functools.cache
def _params(name: str):
    from parafoil_rl.sim import env

    return env.make_params(name)


# ---------------------------------------------------------------------------------------------
# The helpers can fail


def test_a_changed_sentence_or_value_fails():
    text = "the airspeed `v_xy` | 7.5 m/s | and more"
    assert numbers("README.md", "airspeed `v_xy` | {} m/s |", text) == [7.5]
    with pytest.raises(AssertionError, match="0 places"):
        numbers("README.md", "airspeed `v_xy` | {} km/h |", text)
    with pytest.raises(AssertionError, match="2 places"):
        numbers("README.md", "v {}", "v 1 and v 2")
    with pytest.raises(AssertionError, match="no longer says"):
        says("README.md", "a sentence the README does not have")


# ---------------------------------------------------------------------------------------------
# README.md


def test_readme_defaults():
    from parafoil_rl.sim import env

    doc = "README.md"
    demo_tests = number(doc, "shipped planners on the paper's cases, {} tests per scenario")
    assert demo_tests == cli_defaults("demo")["--tests"]
    assert number(doc, "on the batch of observations ((N, {}) in, (N, 1) out)") == env.OBS_SIZE
    assert numbers(doc, "# ({}, {}) jax array") == [64, env.OBS_SIZE]
    eval_tests = number(doc, "the deterministic policy on {} fixed validation starts every `--eval-every`")
    assert eval_tests == cli_defaults("train")["--eval-tests"]


# ---------------------------------------------------------------------------------------------
# docs/model.md


def test_model_vehicle_table():
    from parafoil_rl.sim import env

    sc = load_scenario("env1")
    v = sc.vehicle
    doc = "docs/model.md"
    assert number(doc, "| airspeed `v_xy` | {} m/s |") == v.airspeed
    sink, seconds, altitude, _ = numbers(
        doc, "| sink rate `v_z` | {} m/s ({} s from {} m; the paper's case figures suggest {})"
    )
    assert sink == v.sink_rate and altitude == sc.altitude and seconds == round(sc.flight_time)
    radius, omega = numbers(doc, "| minimum turn radius `R_min` | {} m, so `omega_max = {} rad/s` |")
    assert radius == v.min_turn_radius and omega == v.airspeed / v.min_turn_radius
    assert number(doc, "| yaw-rate bias `omega` | {} rad/s |") == v.yaw_rate_bias
    assert number(doc, "| actuator lag `tau` | {} s (none);") == v.actuator_lag
    assert number(doc, "| decision period `dt` | {} s |") == v.dt == number(doc, "decision step has `dt = {} s`")
    assert number(doc, "which is {} m of change per step, two") == 2 * v.airspeed * v.dt
    steps, altitude = numbers(doc, "A full flight lasts `ceil(z0 / (v_z dt))` steps ({} from {} m)")
    assert steps == env.max_steps(_params("env1")) == math.ceil(altitude / (v.sink_rate * v.dt))


def test_model_shipped_scenarios():
    doc = "docs/model.md"
    x0, x1, y0, y1, z0, tx, ty, radius = numbers(
        doc, "area [{}, {}] x [{}, {}] m, `z0 = {} m`, target ({}, {}), three zones of radius {} m"
    )
    for name in ("env1", "env2"):
        sc = load_scenario(name)
        assert sc.area == (x0, x1, y0, y1) and sc.altitude == z0 and sc.target == (tx, ty)
        assert len(sc.zones) == 3 and {z.radius for z in sc.zones} == {radius}
        row = numbers(doc, f"| {name} | ({{}}, {{}}), ({{}}, {{}}), ({{}}, {{}}) | ({{}}, {{}}) |")
        assert row[:6] == [c for z in sc.zones for c in (z.x, z.y)] and row[6:] == list(sc.wind)


def test_model_reward_defaults():
    from parafoil_rl.sim.scenario import RewardConfig

    doc, r = "docs/model.md", RewardConfig()
    assert numbers(doc, "`W = precision_weight` ({}) and `s_p = precision_scale` ({} m)") == [
        r.precision_weight,
        r.precision_scale,
    ]
    assert number(doc, "(`clearance_weight` `w_c`, default {} = off;") == r.clearance_weight
    assert numbers(doc, "`clearance_margin` `m`, {} m; `shaping_gamma`, {})") == [r.clearance_margin, r.shaping_gamma]
    assert numbers(doc, "Defaults are `K = {}` and `M = {}`; loading enforces `K > {}` and `M < {}`") == [
        r.K,
        r.M,
        50,
        0,
    ]
    assert load_scenario("env1").reward == r
    says(doc, '- `kind = "precision"` (the default)')
    assert r.kind == "precision"


def test_model_observation_constants():
    from parafoil_rl.policy import observation_numpy
    from parafoil_rl.sim import env

    doc = "docs/model.md"
    assert number(doc, "returns `env.OBS_SIZE = {}` float32 values") == env.OBS_SIZE == len(env.OBS_NAMES)
    assert numbers(doc, "Definitions: `L = {} m` and `F = {} m`.") == [env.OBS_SCALE, env.FINE_SCALE]
    assert numbers(doc, "`fwd / max(D, {})`, `left / max(D, {})`") == [observation_numpy.MIN_BEARING_DISTANCE] * 2
    n, pad = (
        number(doc, "i = 0..{} | for the four zones of least clearance"),
        numbers(doc, "Slots without a zone (fewer than four zones): `{}, {}, {}` |"),
    )
    assert n + 1 == env.N_ZONE_OBS == 4
    open_params = env.make_params(ROOT / "tests" / "data" / "open.toml")  # no zones: four empty slots
    obs = np.asarray(env.observation(env.state_at(200.0, 200.0, 0.0, open_params), open_params))
    assert obs[18:30].reshape(4, 3).tolist() == [pad] * 4
    assert tuple(env.OBS_NAMES[18:30:3]) == tuple(f"zone{i}_forward" for i in range(4))
    # the table's slot numbers are the names' places in env.OBS_NAMES
    for first, sep, shown, name, last_name in [
        (16, ", ", "wind_x", "wind_x", "wind_y"),
        (18, "-", "zone{i}_forward", "zone0_forward", "zone3_clearance"),
        (30, "-", "edge_west", "edge_west", "edge_north"),
    ]:
        last = int(number(doc, f"| {first}{sep}{{}} | `{shown}`"))
        assert env.OBS_NAMES[first] == name and env.OBS_NAMES[last] == last_name
    assert number(doc, "| 30-{} | `edge_west`") == env.OBS_SIZE - 1


def test_model_paper_rows_and_case_starts():
    from parafoil_rl.experiments import paper_cases

    doc = "docs/model.md"
    for sc, rows in paper_cases.PAPER_TABLES.items():
        for algo, (lr10, lr20, lr50, crash, err) in rows.items():
            got = numbers(doc, f"| {sc} | {algo.upper()} | {{}}% | {{}}% | {{}}% | {{}}% | {{}} m |")
            assert got == [round(100 * lr10), round(100 * lr20), round(100 * lr50), round(100 * crash), err]
    table5 = numbers(doc, "Table 5 (env1: ({}, {}), ({}, {}), ({}, {}); env2: ({}, {}), ({}, {}))")
    assert table5 == [c for sc in ("env1", "env2") for xy in paper_cases.TABLE5[sc] for c in xy]
    figures = numbers(
        doc,
        "Figures 10-17 (env1: ({}, {}), ({}, {}), ({}, {}), ({}, {}); env2: ({}, {}), ({}, {}), ({}, {}), ({}, {}))",
    )
    assert figures == [c for sc in ("env1", "env2") for _, xy in paper_cases.FIGURES[sc] for c in xy]


def test_model_agents_table_2():
    from parafoil_rl.experiments.reproduce import PAPER_RECIPE
    from parafoil_rl.learn.agents import preview_sigma

    doc = "docs/model.md"
    episodes, ours = numbers(doc, "They share the paper's Table 2: {} episodes (the paper's recipe; ours runs {}")
    gamma, tau, critic_lr, actor_lr, buffer, batch, delay, noise, clip = numbers(
        doc,
        "`gamma = {}`, `tau = {}`, learning rates {} (critic) and {} (actor), a replay buffer of {} transitions, "
        "batches of {}, and for TD3 and ITD3 a policy delay of {} and target smoothing noise with std {}, "
        "clipped at {}.",
    )
    assert episodes == PAPER_RECIPE["episodes"] and ours == AgentConfig().episodes
    for algo in ("ddpg", "td3", "itd3"):
        c = load_config(algo)
        assert (c.gamma, c.tau, c.critic_lr, c.actor_lr, c.buffer_size, c.batch_size) == (
            gamma,
            tau,
            critic_lr,
            actor_lr,
            buffer,
            batch,
        )
        assert c.episodes == AgentConfig().episodes
        if algo != "ddpg":
            assert (c.policy_delay, c.target_noise, c.target_noise_clip) == (delay, noise, clip)
    a, b, otherwise = numbers(doc, "`sigma = 1 / ({} r_predict + {})` if `r_predict > 0`, else {}.")
    for r in (0.3, 1.0, 2.5):
        assert float(preview_sigma(r)) == pytest.approx(1 / (a * r + b))
    assert float(preview_sigma(-1.0)) == float(preview_sigma(0.0)) == otherwise


# ---------------------------------------------------------------------------------------------
# docs/design.md


def test_design_vehicle_and_crash_check():
    from parafoil_rl.sim import env

    doc, sc = "docs/design.md", load_scenario("env1")
    v, p = sc.vehicle, _params("env1")
    omega, airspeed, radius = numbers(doc, "`omega_max = v_xy / R_min = {} rad/s` ({} m/s, {} m)")
    assert (airspeed, radius, omega) == (v.airspeed, v.min_turn_radius, v.airspeed / v.min_turn_radius)
    assert number(doc, "The radius at `|a| = 1` is {} m to float precision") == v.min_turn_radius
    seconds, altitude, full, last, steps = numbers(
        doc, "`z0 / v_z` ({} s from {} m: {} full steps and one of {} s, `env.max_steps = {}`)"
    )
    assert seconds == round(sc.flight_time, 1) and altitude == sc.altitude
    assert full == math.floor(sc.flight_time) and last == round(sc.flight_time - full, 3)
    assert steps == env.max_steps(p) == full + 1
    sub, each = numbers(doc, "The path is split into {} sub-arcs ({} m each)")
    assert sub == env.N_SUBSTEPS and each == round(v.airspeed * v.dt / sub, 2)
    sag = number(doc, "`s^2 / (8 R) = {} mm` at the 20 m radius")
    assert sag == round(1000 * (v.airspeed * v.dt / env.N_SUBSTEPS) ** 2 / (8 * v.min_turn_radius), 1)


def test_design_reward_scale():
    import jax.numpy as jnp

    from parafoil_rl.sim.reward import terminal_reward

    doc, sc = "docs/design.md", load_scenario("env1")
    v, r, steps = sc.vehicle, sc.reward, math.ceil(sc.flight_time)
    assert number(doc, "`|d_t - d_{t+1}|` is at most {} m per step") == 2 * v.airspeed * v.dt
    assert number(doc, "a step earns at most {} (and at least -2.5)") == 2 + 0.5
    gamma, n, discounted, plain = numbers(
        doc,
        "Over the ~136-step flight with `gamma = {}` the discounted shaping is at most "
        "`2.5 (1 - 0.99^{}) / 0.01 = {}`; undiscounted, at most {}.",
    )
    assert gamma == load_config("itd3").gamma and n == steps
    assert discounted == round(2.5 * (1 - gamma**n) / (1 - gamma)) and plain == 2.5 * n
    tiers = numbers(doc, "the tiers pay {}-{} (within 5 m), {}-{} (5-20 m), {}-{} (20-50 m)")

    def pays(d):
        return float(terminal_reward(jnp.float32(d), r.K, r.M))

    assert tiers == [pays(5), pays(0), pays(20), round(pays(5.001), 2), round(pays(50), 1), round(pays(20.001), 1)]
    assert number(doc, "each tier boundary is a step of {}x or more") == round(
        min(pays(5) / pays(5.001), pays(20) / pays(20.001)), 1
    )
    assert number(doc, "which is {} below the worst landing inside 50 m") == round(pays(50) - r.M)


def test_design_escape_family():
    from parafoil_rl.evaluation import feasibility

    doc, p = "docs/design.md", _params("env1")
    tc = feasibility.circle_steps(p)
    t1, step, t2max, circle = numbers(
        doc,
        "full-rate turn s1 (left/right) for T1 = 0..{} s, straight for T2 = 0, {}, .., {} s, then full-rate turn s2 "
        "(left/right) for one full circle (T_circle = ceil(2 pi R / v) = {} s)",
    )
    assert t1 == circle == tc and feasibility.T2_CHOICES == tuple(range(0, int(t2max) + 1, int(step)))
    assert number(doc, "({} manoeuvres). It survives") == len(feasibility.manoeuvres(p))
    lo, hi = numbers(doc, "T1 + T2 + one full circle ({}-{} s)")
    assert (lo, hi) == (tc, tc + max(feasibility.T2_CHOICES) + tc)
    assert number(doc, "the final phase to three circles ({} s)") == 3 * tc
    w = math.hypot(*load_scenario("env2").wind)
    speed, drift = numbers(doc, "With wind the circle drifts ({} m/s in env2, {} m per circle)")
    assert speed == round(w, 1) and drift == round(w * tc)


def test_design_unavoidable_share_intervals():
    """The Wilson intervals of the measured counts are what `feasibility.wilson` gives."""
    from parafoil_rl.evaluation.feasibility import wilson

    for sc in ("env1", "env2"):
        k, n, share, lo, hi = numbers("docs/design.md", f"| {sc} | {{}} / {{}} | **{{}}% [{{}}, {{}}]** |")
        assert share == round(100 * k / n, 2)
        assert [round(100 * x, 2) for x in wilson(int(k), int(n))] == [lo, hi]
    assert cli_defaults("feasibility")["--starts"] == number(
        "docs/design.md", "python -m parafoil_rl.evaluation.feasibility --starts {} --seed 0 --validate 100"
    )


def test_design_random_search_and_precision_reward():
    import inspect

    from parafoil_rl.evaluation import feasibility
    from parafoil_rl.learn.agents import preview_sigma

    doc = "docs/design.md"
    n_seq, a, b, c, d, e, h1, h2, horizon = numbers(
        doc,
        "({} random piecewise-constant action sequences with levels {{}, {}, {}, {}, {}} held {}-{} s, {} s horizon)",
    )
    sig = inspect.signature(feasibility.random_search_escapes).parameters
    assert n_seq == sig["n_seq"].default and horizon == sig["horizon"].default
    assert (a, b, c, d, e) == sig["levels"].default and (h1, h2) == (1, sig["hold_max"].default)
    r = load_scenario("env1").reward
    assert numbers(doc, "(`K = {}`, `W = {}`, `s = {} m`) has no tiers") == [r.K, r.precision_weight, r.precision_scale]
    assert number(doc, "by `W/s + K/100 = {}` per metre at the target") == r.precision_weight / r.precision_scale + (
        r.K / 100
    )
    assert number(doc, "(the line reaches `M` at {} m)") == (r.K / 2 - r.M) / (r.K / 100)
    assert number(doc, "gives `sigma <= {}` before the decay") == round(float(preview_sigma(r.K / 2)), 3)
    c = load_config("itd3")
    assert number(doc, "**Exploring starts** (`start_altitude_min = {}`)") == c.start_altitude_min
    assert numbers(doc, "drawn uniformly in [{}, {}] x 500 m") == [c.start_altitude_min, 1]
    assert c.start_reachable and number(doc, "The budget: {} exploring-start episodes") == c.episodes


def test_design_agents():
    from parafoil_rl.experiments.reproduce import PAPER_RECIPE
    from parafoil_rl.learn.training_run import MIN_CHUNK, PROGRESS_CHUNKS
    from parafoil_rl.sim import env

    doc = "docs/design.md"
    configs = {algo: load_config(algo) for algo in ("ddpg", "td3", "itd3")}
    d = numbers(doc, "| DDPG | {} | {} (every step) | none | Gaussian, fixed std {} |")
    assert d == [configs["ddpg"].n_critics, configs["ddpg"].policy_delay, configs["ddpg"].exploration_std]
    t = numbers(doc, "| TD3 | {} (min of targets) | {} | N(0, {}) clipped to {} | Gaussian, fixed std {} |")
    c = configs["td3"]
    assert t == [c.n_critics, c.policy_delay, c.target_noise, c.target_noise_clip, c.exploration_std]
    i = numbers(doc, "| ITD3 | {} | {} | N(0, {}) clipped to {} | eq. 12 std")
    c = configs["itd3"]
    assert i == [c.n_critics, c.policy_delay, c.target_noise, c.target_noise_clip] and c.exploration == "reward_preview"
    assert configs["ddpg"].target_noise == 0 and configs["ddpg"].exploration == configs["td3"].exploration == "fixed"
    table2 = numbers(
        doc,
        "(paper Table 2: gamma {}, tau {}, critic/actor lr {}/{}, buffer {}, batch {}, {} episodes; our recipe runs {}",
    )
    assert table2[:6] == [c.gamma, c.tau, c.critic_lr, c.actor_lr, c.buffer_size, c.batch_size]
    assert table2[6:] == [PAPER_RECIPE["episodes"], c.episodes]
    wide, high = numbers(doc, "**Widths {} x {} (ReLU, tanh actor output).**")
    assert all(tuple(cfg.hidden) == (wide, high) for cfg in configs.values())
    assert number(doc, "**DDPG/TD3 exploration std {}**") == configs["td3"].exploration_std
    final, frac, low, top = numbers(
        doc, "to `noise_final_scale = {}` at the last (`noise_decay_fraction = {}`), ending at {}-{}, around"
    )
    assert (final, frac) == (c.noise_final_scale, c.noise_decay_fraction)
    assert number(doc, "Eq. 12 never goes below {}, a fifth") == 1 / (0.8 * 2.5 + 0.5)
    assert (low, top) == (round(final * 0.4, 2), final * 2)
    assert number(doc, "**Warm-up {} steps** of uniform random actions") == c.warmup_steps
    assert number(doc, "(`updates_per_step = {}`), as Algorithm 1") == c.updates_per_step
    assert number(doc, "A chunk is a `lax.scan` over {} steps of") == cli_defaults("train")["--chunk-steps"]
    mb = number(doc, "donated to each chunk so the {} MB buffer is updated in place")
    assert mb == round(c.buffer_size * (2 * env.OBS_SIZE + 3) * 4 / 1e6)
    assert numbers(doc, "a power of two near a {}th of its upper bound of steps, at least {}") == [
        PROGRESS_CHUNKS,
        MIN_CHUNK,
    ]


def test_design_code_sizes():
    """The sizes of hand-written pieces the design states ("about N lines") are still about right."""
    doc, src = "docs/design.md", ROOT / "src" / "parafoil_rl"

    def lines(path):
        return len(path.read_text().splitlines())

    assert number(doc, "Why the checkpoints stay hand-written (about {} lines)") == pytest.approx(
        lines(src / "policy" / "checkpoint.py"), rel=0.25
    )
    assert number(doc, "the training loop (~{} lines, with the draw by priority") == pytest.approx(
        lines(src / "learn" / "buffer.py"), rel=0.25
    )
    assert number(doc, "`learn/priorities.py`, is another ~{}, see") == pytest.approx(
        lines(src / "learn" / "priorities.py"), rel=0.25
    )
    says(doc, "It is about a tenth of the source.")
    app = sum(lines(p) for p in (src / "app").rglob("*.py"))
    assert 0.07 <= app / sum(lines(p) for p in src.rglob("*.py")) <= 0.13
    architecture = (ROOT / "tests" / "test_architecture.py").read_text()
    assert f"MAX_FUNCTION_LINES = {number(doc, 'or a function over {} lines'):.0f}" in architecture


def test_design_onnx_export():
    from parafoil_rl.policy import onnx
    from parafoil_rl.sim import env

    doc, export = "docs/design.md", cli_defaults("export")
    b = numbers(doc, "The graph takes `observation`, float32 (B, {}) with a dynamic batch")
    assert b == [env.OBS_SIZE]
    assert number(doc, "runs it in onnxruntime on {} observations of states") == export["--check-samples"]
    assert export["--tolerance"] is None  # resolved by --state-input
    assert number(doc, "max |a_onnx - a_jax| exceeds `--tolerance` ({})") == onnx.TOLERANCE
    assert number(doc, "same 10,000 states; the default `--tolerance` is then {}, since") == onnx.STATE_INPUT_TOLERANCE
    assert onnx.MAX_CHECK_SAMPLES >= export["--check-samples"]
    assert numbers(doc, "| `obs_scale`, `fine_scale`, `n_zone_obs` | L = {} m, F = {} m, {} zone slots |") == [
        env.OBS_SCALE,
        env.FINE_SCALE,
        env.N_ZONE_OBS,
    ]
    assert number(doc, "`env.OBS_NAMES` comma-joined, {} |") == env.OBS_SIZE
    ratio = number(doc, "magnify the float32 rounding of a glide mismatch of hundreds of metres by L / F = {})")
    assert ratio == env.OBS_SCALE / env.FINE_SCALE


# ---------------------------------------------------------------------------------------------
# docs/cli.md


def test_cli_defaults_table():
    import inspect

    from parafoil_rl.app import cli, grammar
    from parafoil_rl.experiments import reproduce
    from parafoil_rl.planners import mpc

    doc = "docs/cli.md"
    tests = number(doc, "| random starts flown and scored | `--tests` | evaluate, demo, reproduce | {} |")
    assert cli_defaults("evaluate")["--tests"] == cli_defaults("demo")["--tests"] == tests
    assert cli_defaults("reproduce")["--tests"] is None  # resolved by experiments/reproduce.py, as its help says
    assert f"(default {tests:.0f}; quick 200)" in inspect.getsource(reproduce.ReproduceOptions)
    assert f"else (200 if o.quick else {tests:.0f})" in inspect.getsource(reproduce.reproduce)
    count = number(doc, "| how many scenarios | `--count` | scenarios sample | {} |")
    assert count == cli_defaults("scenarios", "sample")["--count"]
    seed = number(doc, "| the seed of the command's random draws | `--seed` | every command but train | {} |")
    assert seed == grammar.SEED_DEFAULT
    for command in cli.COMMANDS:
        flags = cli_defaults(command, "sample" if command == "scenarios" else None)
        if command != "train" and "--seed" in flags:
            assert flags["--seed"] == seed, command
    assert number(doc, "| the training seed(s) | `--seed`, `--seeds` | train | {} |") == AgentConfig().seed
    assert number(doc, "| seconds between MPC replans | `--replan-every` | plan, evaluate | {} |") == mpc.REPLAN_EVERY
    says(doc, "| the model flown | `--plant` | plan, evaluate, demo | `4dof` |")
    says(doc, "| every command that flies | `env1` (demo, feasibility: both) |")
    for command in ("plan", "evaluate", "demo"):
        assert cli_defaults(command)["--plant"] == "4dof"
    for command in ("plan", "evaluate", "simulate", "demonstrations"):
        assert cli_defaults(command)["--scenario"] == "env1"
    assert cli_defaults("demo")["--scenario"] is None and cli_defaults("feasibility")["--scenario"] is None


# ---------------------------------------------------------------------------------------------
# docs/ocp.md


def test_ocp_method():
    import inspect

    from parafoil_rl.planners import mpc, ocp

    doc = "docs/ocp.md"
    prob, _ = ocp.problem_for("env1")
    steps, last = numbers(doc, "(env1/env2: {} steps, the last {} s)")
    assert steps == prob.n_steps(prob.altitude) and last == round(float(prob.durations(prob.altitude)[-1]), 3)
    degree, exact = numbers(doc, "`sinc` is its degree-{} Taylor polynomial: exact to {} for turns up to 2 pi per step")
    assert degree == 2 * (len(ocp._SINC_COEF) - 1)
    t = np.linspace(1e-6, math.pi, 2001)  # theta / 2 for turns up to 2 pi per step
    poly = sum(c * t ** (2 * n) for n, c in enumerate(ocp._SINC_COEF))
    assert np.max(np.abs(poly - np.sin(t) / t)) < exact
    plan = inspect.signature(ocp.plan).parameters
    w_u = numbers(doc, "`w_u = {}`, `a_{-1}` = the previous action")
    assert w_u == [plan["effort_weight"].default] == numbers(doc, "with `w_u = {}` the effort moves")
    assert number(doc, "(`n_sub = {}` exact arc points per step)") == plan["n_sub"].default
    tol, cap = numbers(doc, "`mu_strategy adaptive`, `tol {}`, `max_iter {}` (benchmark cap)")
    assert (tol, cap) == (plan["tol"].default, plan["max_iter"].default) and cap == mpc.MAX_ITER
    zone1, zone2, area1, area2 = numbers(doc, "**{} m in env1, {} m in env2** (zone), {} / {} m (area)")
    nodes1, nodes2 = numbers(doc, "(nodes only: {} m / {} m)")
    extra = plan["extra_margin"].default
    assert number(doc, "plus {} cm for the simulator's float32 rounding") == 100 * extra
    p2, _ = ocp.problem_for("env2")
    assert [round(x, 2) for x in (*prob.margins(2, extra), *p2.margins(2, extra))] == [zone1, area1, zone2, area2]
    assert [round(prob.margins(1, extra)[0], 2), round(p2.margins(1, extra)[0], 2)] == [nodes1, nodes2]
    r_g, calm = numbers(doc, "radius of curvature of the *ground* path in wind ({} m in env2, {} m without wind)")
    v, w = p2.airspeed, math.hypot(*p2.wind)
    assert r_g == round((v - w) ** 2 / (v * p2.max_turn_rate), 1) and calm == prob.airspeed / prob.max_turn_rate
    guess = inspect.signature(ocp.geometric_guess).parameters
    radii, circles, clearance, ahead, options = numbers(
        doc,
        "once within {} turn radii with more than {} circles of spare glide distance, burn it in full-rate "
        "circles; if a zone or the area edge comes within {} m in a {}-step look-ahead, pick the action (of {} candidates)",
    )
    source = inspect.getsource(ocp.geometric_guess)
    assert f"spare > {circles} * circle and dist < {radii:.0f} * radius" in source
    assert (clearance, ahead) == (guess["clearance"].default, guess["lookahead"].default)
    assert source.count("direction, 0.0, 0.5 * direction, -0.5 * direction]") == 1 and options == 6
    says(doc, "The default recipe, `" + ", ".join(ocp.ROBUST_TRIES) + "`,")
    taper_cm, taper_steps = numbers(doc, "rises linearly from {} cm at the first step to the full margin at step {}")
    assert (taper_cm, taper_steps) == (100 * ocp.HOMOTOPY_MARGIN, ocp.TAPER_STEPS)
    n, variables = numbers(doc, "(median ~180) because the flight is long ({} steps, {} variables")
    assert n == steps and variables == 4 * steps  # an action and a node (x, y, phi) per step


# ---------------------------------------------------------------------------------------------
# docs/reliability.md


def test_reliability_bounds_table():
    from parafoil_rl.evaluation.trials import MAX_TESTS
    from parafoil_rl.learn import agents, training_run
    from parafoil_rl.planners.ocp import MAX_OCP_ZONES
    from parafoil_rl.sim import scenario, validate
    from parafoil_rl.sim.env import OBS_SIZE

    doc = "docs/reliability.md"
    coord, side_lo, side_hi = numbers(doc, "| area coordinates | within ±{} m; each side {} m to {} m |")
    assert (coord, side_hi) == (scenario.MAX_COORD, scenario.MAX_AREA_SIDE) and side_lo == 1
    assert numbers(doc, "| start altitude | ({}, {}] m |") == [0, scenario.MAX_ALTITUDE]
    assert tuple(numbers(doc, "| `vehicle.dt` | [{}, {}] s |")) == scenario.DT_RANGE
    assert number(doc, "| steps per flight (altitude / (sink rate x dt)) | at most {} |") == scenario.MAX_FLIGHT_STEPS
    vehicle = numbers(
        doc, "| `vehicle.airspeed` / `sink_rate` / `min_turn_radius` | [{}, {}] m/s / [{}, {}] m/s / [{}, {}] m |"
    )
    assert vehicle == [1e-3, 200, 1e-3, 100, 0.01, scenario.MAX_AREA_SIDE]
    assert numbers(doc, "| `vehicle.yaw_rate_bias` / `actuator_lag` | [{}, {}] rad/s / [{}, {}] s |") == [
        -10,
        10,
        0,
        1000,
    ]
    source = Path(scenario.__file__).read_text()
    for key, lo, hi in [
        ("airspeed", "1e-3", "200.0"),
        ("sink_rate", "1e-3", "100.0"),
        ("min_turn_radius", "1e-2", "MAX_AREA_SIDE"),
        ("yaw_rate_bias", "-10.0", "10.0"),
        ("actuator_lag", "0.0", "1e3"),
    ]:
        assert f'"vehicle.{key}", vehicle.{key}, {lo}, {hi},' in source, key
    assert number(doc, "| `reward.*` constants | within ±{} |") == 1e6 and "getattr(reward, key), -1e6, 1e6)" in source
    zones, ocp_zones = numbers(doc, "| no-fly zones | at most {} per scenario; at most {} for the OCP planner |")
    assert (zones, ocp_zones) == (scenario.MAX_ZONES, MAX_OCP_ZONES)
    grid, share = numbers(doc, "| free area (outside every zone, {} x 200 grid) | at least {}% of the area |")
    assert grid == 200 and share / 100 == scenario.MIN_FREE_SHARE
    assert "def free_share(area, zones, grid: int = 200)" in source
    assert number(doc, "| scenario file | at most {} MB (refused before parsing) |") * 1e6 == validate.MAX_FILE_BYTES
    says(doc, "| seeds (every command) | 0 .. 2^32 - 1 |")
    assert validate.SEED_MAX == 2**32 - 1
    agents_source = Path(agents.__file__).read_text()
    says(doc, "| config integers | at most 2^31 - 1;")
    layers, units = numbers(doc, "`hidden` at most {} layers of {} |")
    assert "value > 2**31 - 1:" in agents_source
    assert f"if any(int(h) > {units:.0f} for h in self.hidden) or len(self.hidden) > {layers:.0f}:" in agents_source
    gib, most = numbers(
        doc, "| `buffer_size` | replay buffer and its checkpoint copy at most {} GiB: at most {} transitions |"
    )
    assert gib * 2**30 == agents.MAX_BUFFER_BYTES
    per = agents.replay_buffer_bytes(1, OBS_SIZE)
    assert most == agents.MAX_BUFFER_BYTES // per
    assert numbers(doc, "with {} observations, {} transitions; the shipped {} take {} GiB") == [
        OBS_SIZE,
        most,
        load_config("itd3").buffer_size,
        round(agents.replay_buffer_bytes(load_config("itd3").buffer_size, OBS_SIZE) / 2**30, 2),
    ]
    assert number(doc, "| config file (`--config`) | a regular file of at most {} MB") * 1e6 == agents.CONFIG_MAX_BYTES
    assert number(doc, "so is a file over {} MB (`agents.CONFIG_MAX_BYTES`)") * 1e6 == agents.CONFIG_MAX_BYTES
    assert numbers(doc, "| `evaluate --tests` | {} .. {} |") == [1, MAX_TESTS]
    assert number(doc, "one expected to take fewer than {} updates gets a warning") == training_run.MIN_UPDATES


def test_reliability_fuzz_settings():
    doc = "docs/reliability.md"
    fuzz = (ROOT / "tests" / "e2e" / "test_fuzz.py").read_text()
    examples = number(doc, "{} generated examples each for the scenario loader")
    zones = number(doc, "extreme fields, up to {} zones, trailing junk bytes)")
    deadline = number(doc, "with a {} s deadline per example")
    assert f"max_examples={examples:.0f}, deadline={1000 * deadline:.0f}," in fuzz
    assert f"max_size={zones:.0f})," in fuzz


# ---------------------------------------------------------------------------------------------
# docs/robustness.md


def test_robustness_disturbance_table():
    from parafoil_rl.sim import disturbance

    doc = "docs/robustness.md"
    moderate, strong = disturbance.load_disturbance("moderate"), disturbance.load_disturbance("strong")
    for field in (
        "wind_bias_std",
        "gust_std",
        "gust_time_constant",
        "shear",
        "airspeed_rel_std",
        "sink_rate_rel_std",
        "yaw_rate_bias_std",
        "actuator_lag",
    ):
        (m, s), *_ = re.findall(rf"\| `{field}` \|[^|]*\|[^|]*\| {NUM} \| {NUM} \|", _text(doc))
        assert (float(m), float(s)) == (getattr(moderate, field), getattr(strong, field)), field
    calm = disturbance.load_disturbance("calm")
    assert all(getattr(calm, f) == 0 for f in disturbance.BOUNDS)
    wind, rel, shear, yaw, lag = numbers(
        doc,
        "stds of the winds and gusts ≤ {} m/s, relative stds ≤ {}, shear ≤ {}, yaw bias std ≤ {} rad/s, lag ≤ {} s.",
    )
    b = {k: v for k, (v, _) in disturbance.BOUNDS.items()}
    assert (wind, wind, rel, rel, shear, yaw, lag) == (
        b["wind_bias_std"],
        b["gust_std"],
        b["airspeed_rel_std"],
        b["sink_rate_rel_std"],
        b["shear"],
        b["yaw_rate_bias_std"],
        b["actuator_lag"],
    )
    assert number(doc, "Relative speed errors are clipped at {} std") == disturbance.TRUNCATE


def test_robustness_estimator_mpc_and_training():
    from parafoil_rl.experiments.reproduce import ROBUST, VALIDATION_SEED, VALIDATION_TESTS
    from parafoil_rl.planners import mpc
    from parafoil_rl.sim import estimator

    doc = "docs/robustness.md"
    t_f = number(doc, "Both are low-pass filtered with the exact factor 1 - exp(-h / {} s)")
    assert t_f == estimator.TIME_CONSTANT == number(doc, "so the error decays as exp(-t / {} s)")
    share, after = numbers(doc, "to {}% of the initial error after {} s")
    assert share == round(100 * math.exp(-after / t_f))
    lo, hi = numbers(doc, "training uses ({}, {}) x `moderate`: calm to strong")
    assert (lo, hi) == (ROBUST["disturbance_level_min"], ROBUST["disturbance_level_max"])
    assert ROBUST["disturbance"] == "moderate"
    assert number(doc, "The MPC keeps {} m of extra clearance to zones and edges") == mpc.MARGIN
    assert number(doc, "We ship {} s (`mpc.REPLAN_EVERY`)") == mpc.REPLAN_EVERY
    assert numbers(doc, "The shipped seed was picked on {} validation flights (seed {}) under `moderate`") == [
        VALIDATION_TESTS,
        VALIDATION_SEED,
    ]


# ---------------------------------------------------------------------------------------------
# docs/shield.md


def test_shield_escape_family_and_stages():
    from parafoil_rl.evaluation import feasibility, shield

    doc, p = "docs/shield.md", _params("env1")
    tc = feasibility.circle_steps(p)
    says(doc, "try the nine candidates -1, -0.75, .., 1, nearest to a first")
    assert shield.CANDIDATES.tolist() == [-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0]
    t1, t2, circle = numbers(
        doc,
        "full-rate turn s1 in {left, right} for T1 = 0 .. {} steps, straight for T2 = 0 .. {} steps, full-rate "
        "turn s2 in {left, right} for one full circle (T_circle = {} steps)",
    )
    assert (t1, t2, circle) == (tc, shield.STRAIGHT_MAX, tc)
    first_legs = 1 + 2 * tc  # no first turn, or a left or right one of 1 .. T_circle steps
    assert number(doc, "{} manoeuvres. They are flown as a tree") == first_legs * (t2 + 1) * 2
    turns, straights = numbers(doc, "(the turns and straight legs share their prefixes: {} + {} steps of `env.step`)")
    assert (turns, straights) == (2 * tc, first_legs * t2)
    assert number(doc, "its disk (radius v / omega_max = {} m)") == float(p.vehicle.airspeed / p.vehicle.max_turn_rate)
    assert number(doc, "(circle after 0 .. {} straight steps;") == shield.CHEAP_STRAIGHT
    assert number(doc, "by `env.step`: after 0 or {})") == shield.CHEAP_STRAIGHT
    assert number(doc, "on the vehicles that need it, gathered {} at a time") == shield.CHUNK
    assert number(doc, "per state, {} circles x 34 chords x 4 zone slots") == first_legs * (t2 + 1) * 2


def test_shield_trochoid_margins():
    from parafoil_rl.evaluation import shield
    from parafoil_rl.sim import env

    doc = "docs/shield.md"
    v = load_scenario("env1").vehicle
    v_omega = v.airspeed * v.airspeed / v.min_turn_radius  # v |Omega| at the full turn rate

    def sag(samples_per_step):
        return v_omega * (v.dt / samples_per_step) ** 2 / 8

    float_cm = 100 * shield.FLOAT_MARGIN
    ours, chords, one, total = numbers(doc, "(dt/8)^2 / 8 + 1 cm ({} + {} + {} cm = {} cm for the paper's vehicle)")
    assert ours == round(100 * sag(shield.TROCHOID_SUBSTEPS), 1) and chords == round(100 * sag(env.N_SUBSTEPS), 2)
    assert one == float_cm and total == round(100 * (sag(shield.TROCHOID_SUBSTEPS) + sag(env.N_SUBSTEPS)) + float_cm, 1)
    assert number(doc, "The path is sampled every dt / {} (`ShieldConfig.substeps`") == shield.TROCHOID_SUBSTEPS
    assert number(doc, "Its margin is {} cm and it doubts") == round(100 * (sag(1) + sag(env.N_SUBSTEPS)) + float_cm)
    assert number(doc, "(its {} cm sag bound is small beside the tube)") == round(100 * sag(1))
    assert number(doc, "with T = min(17 dt, (z + {} cm) / v_z)") == 100 * shield.Z_MARGIN
    assert number(doc, "The circle passes when these extremes lie {} cm inside the area.") == float_cm
    assert number(doc, "40,000 circles except 29, all of them within its {} cm margin") == total


def test_shield_confidence():
    from parafoil_rl.evaluation import belief
    from parafoil_rl.sim import estimator

    doc = "docs/shield.md"
    p, k = numbers(doc, "**The confidence p = {} (k = {})** was picked on validation starts")
    assert p == belief.CONFIDENCE and k == round(math.sqrt(-2 * math.log(p)), 2)
    assert number(doc, "(per axis Gaussian, p = {}), not a bound") == belief.CONFIDENCE
    assert number(doc, "at the default p = {}.") == belief.CONFIDENCE
    for p in (0.7, 0.5, 0.3, 0.1, 0.01):
        assert number(doc, f"| {p} ({{}}) |") == round(math.sqrt(-2 * math.log(p)), 2)
    assert number(doc, "learned at the filter's rate T_f = {} s (`estimator.TIME_CONSTANT`)") == estimator.TIME_CONSTANT


# ---------------------------------------------------------------------------------------------
# docs/benchmarks.md (the definitions its measurements rest on)


def test_benchmark_definitions():
    from parafoil_rl.evaluation import feasibility, shield
    from parafoil_rl.evaluation.trials import TIMED_DECISIONS
    from parafoil_rl.sim import env

    doc, p, c = "docs/benchmarks.md", _params("env1"), load_config("itd3")
    assert number(doc, "env1, `lax.scan` over {} steps of `vmap(env.step)`") == env.max_steps(p)
    episodes, most, per = numbers(doc, "{} episodes are at most {}k steps ({} per flight)")
    assert per == env.max_steps(p) and most == round(episodes * per / 1000)
    assert number(doc, "One ITD3 run of our recipe ({} exploring-start episodes)") == c.episodes
    assert number(doc, "(seed 2024, {} timed decisions), with the overridden share") == TIMED_DECISIONS
    assert number(doc, "The observation itself ({} values, docs/model.md)") == env.OBS_SIZE
    family = (1 + 2 * feasibility.circle_steps(p)) * (shield.STRAIGHT_MAX + 1) * 2
    assert number(doc, "the full {}-manoeuvre check included") == family


# ---------------------------------------------------------------------------------------------
# Measured numbers against the committed results files the docs cite (no measurement here)


def _json(path: str) -> dict:
    """A committed JSON file, or its gzipped copy when only that is there (`files.open_text`)."""
    import json

    from parafoil_rl.files import open_text

    with open_text(ROOT / path) as f:
        return json.load(f)


def test_shipped_defaults_as_their_evaluation_files_say():
    doc = "README.md"
    env1, env2 = numbers(doc, "they land {} m (env1) and {} m (env2) from the target on average")
    says(doc, "no avoidable crash on 1000 fresh test starts")
    for n, shown in ((1, env1), (2, env2)):
        off = _json(f"results/eval/shipped-itd3-env{n}-seed999.json")
        on = off["with_shield"]
        assert (off["tests"], off["seed"]) == (1000, 999)
        assert round(on["mean_landing_error_m"], 1) == shown and on["avoidable_crash_rate"] == 0
        for row, shield, bold in ((off, "off", ""), (on, "on", "**")):
            seed, lr10, lo, hi = numbers(
                "docs/results.md",
                f"| itd3-env{n} (demonstrations, seed {{}}) | {shield} | {bold}{{}}%{bold} [{{}}, {{}}]",
            )
            assert [round(100 * x, 1) for x in (row["lr10"], *row["ci95"]["lr10"])] == [lr10, lo, hi], (n, shield)
            assert _json(f"src/parafoil_rl/zoo/itd3-env{n}/policy.json")["seed"] == seed


def test_training_benchmark_as_its_file_says():
    doc, bench = "docs/benchmarks.md", _json("results/bench/train_speed.json")
    for algo in ("ddpg", "td3", "itd3"):
        label = {"ddpg": "DDPG", "td3": "TD3", "itd3": "ITD3 (with the reward preview)"}[algo]
        cpu, wall = numbers(doc, f"| ours, {label} | {{}} | {{}} |")
        assert (cpu, wall) == (round(bench[f"{algo}_steps_per_cpu_s"]), round(bench[f"{algo}_steps_per_s"]))
    sb3 = numbers(doc, "delay 3, noise 0.1, train_freq 1 | {} | {} |")
    assert sb3 == [round(bench["sb3_td3_steps_per_cpu_s"]), round(bench["sb3_td3_steps_per_s"])]
    ratio = number(doc, "| **ratio ours TD3 / SB3 TD3** | **{}x** |")
    assert ratio == round(bench["td3_steps_per_cpu_s"] / bench["sb3_td3_steps_per_cpu_s"], 1)
    mflop, gflops, bound, ours = numbers(
        doc,
        "is {} MFLOP; the core's float32 matmul throughput measured in the same script is {} GFLOP/s, so the "
        "update cannot take less than {} ms. Ours takes {} ms of CPU",
    )
    assert [mflop, gflops, bound, ours] == [
        round(bench["td3_update_mflop"], 1),
        round(bench["matmul_gflops"], 1),
        round(bench["update_bound_ms"], 3),
        round(bench["td3_update_ms"], 3),
    ]
    assert number("docs/design.md", "costs ~0.2-0.6 ms on one core ({} ms,") == round(bench["td3_update_ms"], 2)


def test_command_latency_as_its_file_says():
    doc, bench = "docs/benchmarks.md", _json("results/bench/command_latency.json")
    rows = {
        "plan": "| `plan --scenario env1 --start 150 150 --heading 45` (shield on, figure written) |",
        "evaluate --tests 100": "| `evaluate --tests 100` |",
        "export": "| `export --model itd3-env1` |",
        "scenarios show": "| `scenarios show env1` |",
        "evaluate env2 --tests 1000 --shield": "| `evaluate --model itd3-env2 --scenario env2 --tests 1000 --shield` |",
        "demo": "| `demo --quiet` (every shipped planner, 1000 tests per scenario, shield on) |",
    }
    base = bench["baseline"]
    says(doc, f"benchmarks/command_latency.py --baseline {base} --write")
    cells = " {} s ({}) | {} s ({}), {} s ({}) |"
    for name, row in rows.items():
        shown = numbers(doc, row + cells + cells)
        runs = [*bench["commands"][name]["this"], *bench["commands"][name][base]]
        assert shown == [round(v, 1) for r in runs for v in (r["wall_s"], r["cpu_s"])], name


def test_mpc_replanning_table_as_its_file_says():
    doc, data = "docs/robustness.md", _json("results/robustness/mpc_replan.json")
    assert data["command"] == "python benchmarks/mpc_replan.py --flights 50" and data["flights"] == 50
    says(doc, "`python benchmarks/mpc_replan.py --flights 50`")
    for r in data["rows"]:
        shown = numbers(
            doc, f"| {r['replan_every_s']} s | {{}}% | {{}}% ({{}}%) | {{}} m | {{}} m | {{}} m | {{}} ms |"
        )
        assert shown == [
            round(100 * r["lr10"]),
            round(100 * r["crash_rate"]),
            round(100 * r["avoidable_crash_rate"]),
            round(r["mean_landing_error_m"], 1),
            round(r["cep50_m"], 1),
            round(r["cep90_m"], 1),
            round(r["decision_time_us"] / 1000, 1),
        ]


def test_run_lengths_as_the_run_summaries_say():
    import csv
    import gzip

    def steps(pattern):
        found = [_json(str(p.relative_to(ROOT))) for p in sorted(ROOT.glob(pattern))]
        assert found, pattern
        return found

    ours = [s["steps"] for s in steps("results/logs/itd3-env[12]/seed_*/train_summary.json")]
    paper = [s["steps"] for s in steps("results/paper/logs/itd3-env[12]/seed_*/train_summary.json")]
    every = [s["steps"] for s in steps("results/logs/*/seed_*/train_summary.json") if s["episodes"] == 6000]
    k = 1000
    assert numbers("docs/benchmarks.md", "took {}k-{}k environment steps on env1 and env2") == [
        round(min(ours) / k),
        round(max(ours) / k),
    ]
    assert numbers("docs/design.md", "took ITD3 {}k-{}k environment steps") == [
        round(min(ours) / k),
        round(max(ours) / k),
    ]
    assert numbers("docs/design.md", "full-height episodes took it ({}k-{}k,") == [
        round(min(paper) / k),
        round(max(paper) / k),
    ]
    assert numbers("docs/results.md", "(6000 exploring-start episodes: {}k-{}k steps") == [
        round(min(every) / k),
        round(max(every) / k),
    ]
    rate = number("docs/benchmarks.md", "At the training benchmark's {} ITD3 steps per CPU-second")
    lo, hi = numbers("docs/benchmarks.md", "that is {}-{} CPU-minutes of one core")
    assert (lo, hi) == (round(min(ours) / rate / 60, 2), round(max(ours) / rate / 60, 2))
    first = _json("results/paper/logs/itd3-env1/seed_0/train_summary.json")["steps"]
    assert number("docs/benchmarks.md", "env1 ITD3 seed 0 took {} steps") == first
    warmup = load_config("itd3").warmup_steps
    episodes = []
    for log in [
        *ROOT.glob("results/logs/*/seed_*/episodes.csv.gz"),
        *ROOT.glob("results/paper/logs/*/seed_*/episodes.csv.gz"),
    ]:
        with gzip.open(log, "rt") as f:
            episodes.append(next(int(r["episode"]) for r in csv.DictReader(f) if int(r["step"]) >= warmup))
    assert numbers("docs/design.md", "budget; {}-{} episodes in the committed runs") == [min(episodes), max(episodes)]


def test_the_shipped_generalist_as_its_benchmark_measured_it():
    doc, bench = "docs/generalist.md", _json("results/generalist-robust/generalist.json")
    for row in (ROOT / "results/generalist-robust/table.md").read_text().splitlines()[2:12]:
        says(doc, row)  # the benchmark's own table, row by row
    val = bench["validation"]
    assert val["conditions"] == ["calm", "moderate"]
    score = {s: round(100 * v, 1) for s, v in val["score"].items()}
    assert max(score, key=score.get) == str(bench["best_seed"]) == "2"
    shown = numbers(doc, "Seed 2 scored {} (seeds 0 and 1: {} and {}); `itd3-general-v2`")
    assert shown == [score["2"], score["0"], score["1"]]
    base = val["baseline"]
    assert base["model"] == "results/policies/itd3-general-h128/seed_0"
    assert number(doc, "the planner shipped until then, scored {} on the same flights") == round(100 * base["score"], 1)
    assert base["score"] < val["score"]["2"]  # what let the benchmark ship it
    per = [round(100 * bench["held_out"][s]["lr10_of_avoidable_starts"], 1) for s in ("0", "1", "2")]
    line = "avoidable held-out starts for the seeds trained under the disturbances: {}% (seed 0), {}% (seed 1), {}% (seed 2)."
    assert numbers(doc, line) == per
    from parafoil_rl.policy.store import load_planner

    kept = load_planner("itd3-general-v3").manifest  # shipped as itd3-general until the fourth
    assert kept["hidden"] == [128, 128] and kept["seed"] == bench["best_seed"]
    assert kept["config"]["disturbance"] == "moderate" and kept["config"]["disturbance_level_max"] == 2.0
    assert kept["config"]["episodes"] == 20000 and kept["shipped_name"] == "itd3-general-v3"
    v2 = load_planner("itd3-general-v2").manifest
    assert v2["seed"] == 0 and v2["config"]["disturbance"] == ""


def test_the_fourth_generalist_ships_as_measured():
    from parafoil_rl.policy.store import load_planner

    doc, bench = "docs/generalist.md", _json("results/generalist-long/generalist.json")
    val = bench["validation"]
    best = str(bench["best_seed"])
    assert best == "1" and val["score"][best] > val["baseline"]["score"]  # what lets it ship
    assert numbers(
        doc, "seed 1 of two, picked on validation over calm and `moderate` starts ({} against {} for the third"
    ) == [
        round(100 * val["score"][best], 1),
        round(100 * val["baseline"]["score"], 1),
    ]
    shipped = load_planner("itd3-general").manifest
    assert shipped["seed"] == 1 and shipped["config"]["episodes"] == 40000 and shipped["hidden"] == [128, 128]
    assert shipped["config"]["disturbance"] == "moderate" and shipped["shipped_name"] == "itd3-general"
    saved, avoidable = _conditions_in_doc(doc, "results/generalist-long/picked")
    assert all(saved[k]["model"] == "results/policies/itd3-general-long/seed_1" for k in saved)
    assert number(doc, "(0 of the {} avoidable starts this generalist flew;") == avoidable
    assert number(doc, "it overrode {} decisions); the shield lifts") == saved["calm_shielded"]["overridden_steps"]
    mpc = saved["moderate_mpc"]
    assert mpc["mpc"]["reused_from"] == "itd3-general"  # the MPC's rows of the earlier run, same flights
    cep = [round(mpc[k]["pooled"]["cep50_m"], 2) for k in ("generalist", "generalist_shielded", "mpc")]
    ratios = [
        round(mpc[k]["pooled"]["cep50_m"] / mpc["mpc"]["pooled"]["cep50_m"], 2)
        for k in ("generalist", "generalist_shielded")
    ]
    assert numbers(doc, "its CEP50 is {} m unshielded and {} m shielded, the MPC's {} m ({}x and {}x;") == cep + ratios
    summary = _json("results/logs/itd3-general-long/seed_1/train_summary.json")
    assert number(doc, "{} s of wall time for seed 1") == round(summary["wall_s"])
    assert number(doc, "so about {} CPU-minutes.") == round(summary["wall_s"] / 60)


def test_the_second_generalist_as_its_benchmark_measured_it():
    doc, bench = "docs/generalist.md", _json("results/generalist-h128/generalist.json")
    for row in (ROOT / "results/generalist-h128/table.md").read_text().splitlines()[2:12]:
        says(doc, row)  # the benchmark's own table, row by row
    val = bench["validation"]["per_seed"]
    score = {s: round(100 * (v["lr10"]["mean"] - 2 * v["avoidable_crash_rate"]["mean"]), 1) for s, v in val.items()}
    assert max(score, key=score.get) == str(bench["best_seed"]) == "0"
    shown = numbers(doc, "seed 0 ({} - 2 x {} = {}; seeds 1 and 2: {} and {};")
    lr0, crash0 = 100 * val["0"]["lr10"]["mean"], 100 * val["0"]["avoidable_crash_rate"]["mean"]
    assert shown == [round(lr0, 1), round(crash0, 1), score["0"], score["1"], score["2"]]
    per = [round(100 * bench["held_out"][s]["lr10_of_avoidable_starts"], 1) for s in ("0", "1", "2")]
    assert numbers(doc, "LR10 of the avoidable held-out starts: {}% (seed 0), {}% (seed 1), {}% (seed 2).") == per
    t = bench["decision_time"]
    assert numbers(doc, "| one decision | median {} µs, p99 {} µs ({} decisions") == [
        round(t["median_us"]),
        round(t["p99_us"]),
        t["decisions"],
    ]
    from parafoil_rl.policy.store import load_planner

    kept = load_planner("itd3-general-v2").manifest
    assert kept["hidden"] == [128, 128] and kept["seed"] == bench["best_seed"]


def _conditions_in_doc(doc: str, folder: str) -> tuple[dict, int]:
    """`folder`'s conditions.json, after checking that its conditions.md is the benchmark's own
    table of it and that `doc` shows every row; and the avoidable starts of its shielded calm run,
    which must have no avoidable crash."""
    import sys

    saved = _json(f"{folder}/conditions.json")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from generalist import conditions_table
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    table = conditions_table(saved)
    assert table == (ROOT / folder / "conditions.md").read_text().strip()
    for row in table.splitlines()[2:]:
        says(doc, row)  # every row as the benchmark's own table writes it, from its results file
    calm = saved["calm_shielded"]
    assert calm["pooled"]["avoidable_crash_rate"] == 0.0
    return saved, round(calm["scenarios"] * calm["starts"] * (1 - calm["pooled"]["unavoidable_share"]))


def test_the_generalist_shielded_and_in_wind_as_its_benchmark_measured_it():
    doc = "docs/generalist.md"
    saved, avoidable = _conditions_in_doc(doc, "results/generalist-h128")
    calm = saved["calm_shielded"]
    assert number(doc, "(0 of the {} avoidable starts;") == avoidable
    assert number(doc, "It overrode {} decisions.") == calm["overridden_steps"]
    mpc = saved["moderate_mpc"]
    assert number(doc, "IPOPT solves took {} ms of CPU per decision") == round(
        1e3 * mpc["mpc"]["solver_cpu_s_per_decision"], 1
    )


def test_the_shipped_generalist_shielded_and_in_wind_as_measured():
    doc = "docs/generalist.md"
    saved, avoidable = _conditions_in_doc(doc, "results/generalist-robust/shipped")
    assert all(saved[k]["model"] == "results/policies/itd3-general-robust/seed_2" for k in saved)
    calm = saved["calm_shielded"]
    assert number(doc, "(0 of the {} avoidable starts it flew;") == avoidable
    assert number(doc, "The shield overrode {} decisions here") == calm["overridden_steps"]
    mpc = saved["moderate_mpc"]
    old = _json("results/generalist-h128/conditions.json")["moderate_mpc"]["mpc"]
    assert mpc["mpc"]["reused_from"] == "itd3-general" and mpc["mpc"]["pooled"] == old["pooled"]
    ratios = [
        round(mpc[k]["pooled"]["cep50_m"] / mpc["mpc"]["pooled"]["cep50_m"], 2)
        for k in ("generalist", "generalist_shielded")
    ]
    assert numbers(doc, "against the MPC's 3.5 m ({}x and {}x; goal 1.25x)") == ratios
    t, per = saved["moderate_shielded"]["decision_time"], mpc["mpc"]["solver_cpu_s_per_decision"]
    shown = numbers(
        doc, "| {} µs median, through the robust shield, against {} ms of MPC solves: {}x ({}x at the p99) |"
    )
    assert shown == [
        round(t["median_us"], 1),
        round(1e3 * per, 1),
        round(1e6 * per / t["median_us"]),
        round(1e6 * per / t["p99_us"]),
    ]


def test_the_shielded_generalist_decision_as_measured():
    doc, saved = "docs/generalist.md", _json("results/generalist-h128/conditions.json")
    t, mpc = saved["moderate_shielded"]["decision_time"], saved["moderate_mpc"]["mpc"]["solver_cpu_s_per_decision"]
    shown = numbers(doc, "took a median of {} µs and a p99 of {} µs of CPU: {}x")
    assert shown == [round(t["median_us"], 1), round(t["p99_us"], 1), round(1e6 * mpc / t["median_us"])]
    assert t["decisions"] == number(doc, "compiled, batch of one, {} decisions from its flights")


@pytest.mark.parametrize("folder", ["general-h128", "general-robust", "general-long"])
def test_the_later_generalists_under_the_robust_shield_as_measured(folder):
    import subprocess
    import sys

    path = f"results/robust-shield/{folder}/robust_shield.json"
    table = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks/robust_shield.py"), "--table", str(ROOT / path)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = table.strip().splitlines()[2:]
    assert len(rows) == 12 and all("| itd3-general |" in r for r in rows)
    for row in rows:
        says("docs/shield.md", row)


def test_the_disturbance_trained_generalist_as_measured():
    doc, c = "docs/generalist.md", _json("results/generalist-robust/conditions.json")
    for key, label in (("moderate", "unshielded"), ("moderate_shielded", "robust shield")):
        row, crash = c[key], c[key]["aggregate"]["avoidable_crash_rate"]
        shown = numbers(
            doc, f"| trained under the disturbances, {label} | {{}}% | {{}}% [{{}}, {{}}] | {{}} m | {{}} m | {{}} m |"
        )
        q = row["pooled"]
        assert shown == [
            round(100 * row["lr10_of_avoidable_starts"], 1),
            *(round(100 * crash[k], 1) for k in ("mean", "lo", "hi")),
            *(round(q[k], 1) for k in ("mean_landing_error_m", "cep50_m", "cep90_m")),
        ], key
    g = _json("results/generalist-robust/generalist.json")
    v = g["validation"]["per_seed"]["0"]
    shown = numbers(doc, "on validation ({} - 2 x {} = {} against 71.9)")
    lr, cr = round(100 * v["lr10"]["mean"], 1), round(100 * v["avoidable_crash_rate"]["mean"], 1)
    assert shown == [lr, cr, round(100 * (v["lr10"]["mean"] - 2 * v["avoidable_crash_rate"]["mean"]), 1)]
    steps = _json("results/logs/itd3-general-robust/seed_0/train_summary.json")
    assert number(doc, "{} s of wall\ntime pinned to core 1") == round(steps["wall_s"])


def _avoidable_crashes_by_zone_count(bench: dict) -> dict[str, list[float]]:
    """Per zone-count band, each seed's mean avoidable crash rate over its held-out scenarios (%)."""
    bands = {"0-2": (0, 2), "3-4": (3, 4), "5-6": (5, 6)}
    out = {}
    for band, (lo, hi) in bands.items():
        out[band] = []
        for seed in sorted(bench["held_out"]):
            rows = [r for r in bench["held_out"][seed]["per_scenario"] if lo <= r["zones"] <= hi]
            out[band].append(round(100 * float(np.mean([r["avoidable_crash_rate"] for r in rows])), 1))
    return out


def test_the_dense_layouts_lever_as_its_benchmark_measured_it():
    doc, bench = "docs/generalist.md", _json("results/generalist-dense/generalist.json")
    for row in (ROOT / "results/generalist-dense/table.md").read_text().splitlines()[2:12]:
        says(doc, row)  # the benchmark's own table, row by row
    per = [round(100 * bench["held_out"][s]["lr10_of_avoidable_starts"], 1) for s in ("0", "1", "2")]
    line = "The LR10 of the avoidable held-out starts: {}% (seed 0), {}% (seed 1), {}% (seed 2),"
    assert numbers(doc, line) == per
    val = bench["validation"]
    scores = [round(100 * val["score"][s], 1) for s in ("0", "1", "2")]
    assert numbers(doc, "the seeds scored {}, {} and {} against the shipped") == scores
    assert val["baseline"]["model"] == "results/policies/itd3-general-robust/seed_2"
    assert number(doc, "`itd3-general`'s {} on the same flights, so nothing was shipped") == round(
        100 * val["baseline"]["score"], 1
    )
    assert max(scores) < round(100 * val["baseline"]["score"], 1)
    recipe = _avoidable_crashes_by_zone_count(_json("results/generalist-robust/generalist.json"))
    dense = _avoidable_crashes_by_zone_count(bench)
    for label, got in (("shipped recipe", recipe), ("dense layouts more often", dense)):
        shown = numbers(doc, f"| {label}, avoidable crashes, seeds 0 / 1 / 2 |" + " {} / {} / {}% |" * 3)
        assert shown == [v for band in ("0-2", "3-4", "5-6") for v in got[band]], label
    from parafoil_rl.sim import sampler

    ranges = sampler.load_ranges(ROOT / "results/generalist-dense/ranges-dense.toml")
    assert ranges.zones_weights == (1, 2, 3, 4, 5, 6, 7)
    # every other range is the shipped one
    assert dataclasses.replace(ranges, zones_weights=(), source="") == dataclasses.replace(
        sampler.load_ranges(), source=""
    )
    share = round(100 * sum(ranges.zones_weights[5:]) / sum(ranges.zones_weights))
    assert numbers(doc, "so that 5-6 zones make {}% of the training layouts instead of {}%") == [share, round(200 / 7)]
    bands = [
        sum(lo <= r["zones"] <= hi for r in bench["held_out"]["0"]["per_scenario"])
        for lo, hi in ((0, 2), (3, 4), (5, 6))
    ]
    assert numbers(doc, "| 0-2 zones ({} scenarios) | 3-4 zones ({}) | 5-6 zones ({}) |") == bands


def _two_seed_lever(folder: str, table_rows: int, lr10_line: str, band_label: str) -> tuple[str, dict]:
    """(doc, benchmark results) of a lever scored on two seeds, after checking what docs/generalist.md
    shows of it: the benchmark's own table row by row, each seed's LR10 of the avoidable held-out
    starts in `lr10_line`, and each seed's avoidable crashes by zone count in the `band_label` row."""
    doc, bench = "docs/generalist.md", _json(f"results/{folder}/generalist.json")
    for row in (ROOT / f"results/{folder}/table.md").read_text().splitlines()[2:table_rows]:
        says(doc, row)  # the benchmark's own table, row by row
    per = [round(100 * bench["held_out"][s]["lr10_of_avoidable_starts"], 1) for s in ("0", "1")]
    assert numbers(doc, lr10_line) == per
    got = _avoidable_crashes_by_zone_count(bench)
    shown = numbers(doc, f"| {band_label} |" + " {} / {}% |" * 3)
    assert shown == [v for band in ("0-2", "3-4", "5-6") for v in got[band]]
    return doc, bench


def _lever_runs(group: str) -> tuple[list[dict], list[int]]:
    """Each of seeds 0 and 1's training config and wall seconds (rounded), from results/logs/GROUP/."""
    configs, walls = [], []
    for s in ("0", "1"):
        configs.append(_json(f"results/logs/{group}/seed_{s}/config.json")["config"])
        walls.append(round(_json(f"results/logs/{group}/seed_{s}/train_summary.json")["wall_s"]))
    return configs, walls


def _validation_scores(bench: dict) -> list[float]:
    """Seeds 0 and 1's validation scores, then the baseline's, in percent (unrounded)."""
    val = bench["validation"]
    return [100 * val["score"][s] for s in ("0", "1")] + [100 * val["baseline"]["score"]]


def test_the_forty_thousand_episodes_lever_as_its_benchmark_measured_it():
    doc, bench = _two_seed_lever(
        "generalist-long",
        11,
        "The LR10 of the avoidable held-out starts at 40000 episodes: {}% (seed 0), {}% (seed 1).",
        "40000 episodes",
    )
    assert bench["validation"]["baseline"]["model"] == "results/policies/itd3-general-robust/seed_2"
    shown = numbers(doc, "On validation the seeds scored {} and {}, against {} for the shipped `itd3-general` on the")
    assert shown == [round(v, 1) for v in _validation_scores(bench)]
    configs, walls = _lever_runs("itd3-general-long")
    for config in configs:
        assert config["episodes"] == 40000 and config["updates_per_step"] == 1
        assert config["scenario_ranges"] == "default" and config["hidden"] == [128, 128]
    assert numbers(doc, "{}\ns and {} s of wall time, the two seeds side by side") == walls


def test_the_two_updates_per_step_lever_as_its_benchmark_measured_it():
    doc, bench = _two_seed_lever(
        "generalist-ups2",
        10,
        "The LR10 of the avoidable held-out starts with two updates per step: {}% (seed 0), {}% (seed 1).",
        "two updates per step",
    )
    val = bench["validation"]
    assert numbers(doc, "Validation scores {} and {}, against the shipped `itd3-general`'s {}.") == [
        round(100 * val["score"]["0"], 1),
        round(100 * val["score"]["1"], 1),
        round(100 * val["baseline"]["score"], 1),
    ]
    for s in ("0", "1"):
        config = _json(f"results/logs/itd3-general-ups2/seed_{s}/config.json")["config"]
        assert config["updates_per_step"] == 2 and config["scenario_ranges"] == "default"


def test_the_prioritized_replay_lever_as_its_benchmark_measured_it():
    doc, bench = _two_seed_lever(
        "generalist-per",
        11,
        "The LR10 of the avoidable held-out starts with prioritized replay: {}% (seed 0), {}% (seed 1).",
        "prioritized replay, avoidable crashes, seeds 0 / 1",
    )
    assert bench["validation"]["baseline"]["model"] == "itd3-general"
    line = "On validation the two seeds scored {} and {}, against {} for the shipped `itd3-general` on the same flights, so"
    shown = numbers(doc, line)
    assert shown == [round(v, 1) for v in _validation_scores(bench)]
    assert max(shown[:2]) < shown[2]  # "so nothing was shipped"
    configs, walls = _lever_runs("itd3-general-per")
    for config in configs:
        assert config["prioritized_replay"] is True and config["episodes"] == 20000
        assert (config["priority_alpha"], config["priority_beta"], config["priority_eps"]) == (0.6, 0.4, 1e-3)
        assert config["scenario_ranges"] == "default" and config["hidden"] == [128, 128]
    assert numbers(doc, "{} s and {} s of wall time side by side, one per core, on the VM of 2026-12-25") == walls


def test_the_zone_curriculum_lever_as_its_benchmark_measured_it():
    doc, bench = _two_seed_lever(
        "generalist-curriculum",
        11,
        "The LR10 of the avoidable held-out starts with the zone curriculum: {}% (seed 0), {}% (seed 1).",
        "zone curriculum, avoidable crashes, seeds 0 / 1",
    )
    assert bench["validation"]["baseline"]["model"] == "itd3-general"
    line = "On validation the two seeds scored {} and {}, against {} for the shipped `itd3-general` on the same flights (validation"
    shown = numbers(doc, line)
    assert shown == pytest.approx(_validation_scores(bench), abs=0.051)  # 59.15 printed as the benchmark prints it
    assert max(shown[:2]) < shown[2]  # "so nothing was shipped"
    configs, walls = _lever_runs("itd3-general-curriculum")
    for config in configs:
        assert config["zones_curriculum"] == 0.5 and config["episodes"] == 20000
        assert config["prioritized_replay"] is False and config["scenario_ranges"] == "default"
    assert numbers(doc, "{} s and {} s of wall time, one per\ncore (seed 0 started") == walls
