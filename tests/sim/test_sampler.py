"""The scenario distribution (sim/sampler.py) and the `scenarios` command."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.sim import env, sampler
from parafoil_rl.sim.scenario import ScenarioError, load_scenario


def _draw(n, seed, ranges):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return jax.jit(jax.vmap(lambda k: sampler.sample_params(k, ranges)))(keys)


@pytest.mark.slow
def test_10000_draws_respect_every_range_and_constraint():
    r = sampler.load_ranges()
    p = _draw(10_000, 0, r)
    area, target, zones = np.asarray(p.area), np.asarray(p.target), np.asarray(p.zones)
    sides = np.stack([area[:, 1] - area[:, 0], area[:, 3] - area[:, 2]], 1)
    assert np.all(area[:, [0, 2]] == 0) and np.all((sides >= 400) & (sides <= 800))
    inset = np.minimum(target, sides - target).min(1)
    assert inset.min() >= 40 - 1e-3
    active = zones[:, :, 2] > 0
    counts = active.sum(1)
    assert counts.min() == 0 and counts.max() == 6 and set(np.unique(counts)) == set(range(7))
    radii = zones[:, :, 2][active]
    assert radii.min() >= 20 and radii.max() <= 80
    gap = np.linalg.norm(zones[:, :, :2] - target[:, None], axis=-1) - zones[:, :, 2]
    assert gap[active].min() >= 20 - 1e-3
    inside = (
        (zones[:, :, 0] >= 0)
        & (zones[:, :, 0] <= sides[:, :1])
        & (zones[:, :, 1] >= 0)
        & (zones[:, :, 1] <= sides[:, 1:])
    )
    assert inside[active].all()
    alt, wind = np.asarray(p.altitude), np.linalg.norm(np.asarray(p.wind), axis=1)
    assert alt.min() >= 300 and alt.max() <= 700 and wind.min() >= 0 and wind.max() <= 3 + 1e-5
    # the zone count is uniform over 0..6 (chi-square against 10000 / 7 per count, 6 dof, p ~ 1e-4 at 27)
    expected = 10_000 / 7
    assert sum((np.sum(counts == c) - expected) ** 2 / expected for c in range(7)) < 27
    # the same seed gives the same scenarios, another seed others
    np.testing.assert_array_equal(np.asarray(_draw(50, 0, r).zones), zones[:50])
    assert not np.array_equal(np.asarray(_draw(50, 1, r).zones), zones[:50])


@pytest.mark.slow
def test_a_sampled_scenario_written_and_read_back_gives_identical_params(tmp_path):
    r = sampler.load_ranges()
    for s in sampler.sample_scenarios(20, 3, r):
        path = sampler.write_scenario(s, tmp_path / f"{s.name}.toml")
        back = env.make_params(load_scenario(path))
        direct = env.make_params(s)
        for a, b in zip(jax.tree_util.tree_leaves(direct), jax.tree_util.tree_leaves(back)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert not sampler.load_ranges().problems(load_scenario(path))


@pytest.mark.slow
def test_a_draw_flies_like_its_file(tmp_path):
    """The sampled EnvParams (6 zone slots) and the file's (its own zones) fly the same flight."""
    r = sampler.load_ranges()
    p = jax.tree_util.tree_map(lambda a: a[7], _draw(8, 11, r))
    s = sampler.to_scenario(p, "draw7")
    q = env.make_params(load_scenario(sampler.write_scenario(s, tmp_path / "draw7.toml")))
    st_p = env.state_at(*env.sample_start(jax.random.PRNGKey(0), p), p)
    st_q = env.state_at(float(st_p.x), float(st_p.y), float(st_p.heading), q)
    step = jax.jit(env.step)
    for t in range(40):
        a = jnp.float32(math.sin(t / 3))
        op, st_p, rp, _, _ = step(None, st_p, a, p)
        oq, st_q, rq, _, _ = step(None, st_q, a, q)
        np.testing.assert_allclose(np.asarray(op), np.asarray(oq), atol=1e-6)
    assert float(st_p.x) == float(st_q.x)


def test_the_nearest_four_of_six_zones_fill_the_observation():
    """Six zones at clearances 90, 10, 50, 30, 70, 20 m east of the vehicle: the observation holds
    the four nearest (10, 20, 30, 50) in order, the two farthest are left out."""
    p = env.make_params("env1")
    gaps = [90.0, 10.0, 50.0, 30.0, 70.0, 20.0]
    zones = np.array([[100.0 + 20.0 + g, 100.0 + 60.0 * i, 20.0] for i, g in enumerate(gaps)], np.float32)
    # clearances are from the vehicle at (100, 100): recompute the exact ones
    clear = np.hypot(zones[:, 0] - 100, zones[:, 1] - 100) - 20
    p = p._replace(zones=jnp.asarray(zones))
    s = env.state_at(100.0, 100.0, 0.0, p)
    obs = np.asarray(env.observation(s, p))
    got = [obs[env.OBS_NAMES.index(f"zone{i}_clearance")] * env.OBS_SCALE for i in range(4)]
    np.testing.assert_allclose(got, np.sort(clear)[:4], rtol=1e-5)
    fwd = [obs[env.OBS_NAMES.index(f"zone{i}_forward")] * env.OBS_SCALE for i in range(4)]
    order = np.argsort(clear)[:4]
    np.testing.assert_allclose(fwd, zones[order, 0] - 100, rtol=1e-5)


def test_scenarios_cli_samples_shows_and_warns_outside_the_ranges(tmp_path, capsys):
    out = tmp_path / "s"
    assert cli_main(["scenarios", "sample", "--count", "3", "--seed", "9", "--out", str(out)]) == 0
    files = sorted(out.glob("*.toml"))
    assert len(files) == 3 and all(load_scenario(f) for f in files)
    assert cli_main(["scenarios", "show", str(files[0]), "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 1000
    wide = tmp_path / "wide.toml"
    wide.write_text(
        "[area]\nx_min = 0.0\nx_max = 2000.0\ny_min = 0.0\ny_max = 500.0\n[start]\naltitude = 500.0\n"
        "[target]\nx = 400.0\ny = 400.0\n"
    )
    capsys.readouterr()
    assert cli_main(["scenarios", "check", str(wide)]) == 0
    err = capsys.readouterr().err
    assert (
        "warning: scenario 'wide' is outside the generalist's training ranges: area x extent 2000 m outside [400, 800] m"
        in err
    )


def test_zone_count_weights_set_how_often_each_count_is_drawn(tmp_path):
    """zones_weights (one per count from zones_min up) draws the counts in those proportions; a
    count of weight 0 never, and a scenario with it is outside the ranges."""
    path = tmp_path / "dense.toml"
    path.write_text("zones_min = 2\nzones_max = 6\nzones_weights = [0, 1, 2, 3, 4]\n")
    r = sampler.load_ranges(path)
    assert r.zones_weights == (0.0, 1.0, 2.0, 3.0, 4.0)
    counts = (np.asarray(_draw(5000, 3, r).zones)[:, :, 2] > 0).sum(1)
    assert counts.min() >= 3  # weight 0 for 2 zones (an empty slot after 64 vain redraws: p < 1e-40)
    expected = 5000 * np.array([1, 2, 3, 4]) / 10
    observed = np.array([np.sum(counts == c) for c in (3, 4, 5, 6)])
    assert np.sum((observed - expected) ** 2 / expected) < 16.3  # chi-square, 3 dof, p ~ 1e-3
    two = dataclasses.replace(load_scenario("env1"), zones=load_scenario("env1").zones[:2])
    assert any("weight 0" in p for p in r.problems(two))


def test_uniform_or_equal_weights_draw_the_held_out_scenarios_as_recorded(tmp_path):
    """The shipped ranges, and the same ranges with equal zones_weights, still draw the held-out
    scenario the OCP tests fly (tests/data/heldout-2027-0010.toml): the uniform stream is unchanged."""
    recorded = load_scenario(str(Path(__file__).resolve().parents[1] / "data" / "heldout-2027-0010.toml"))
    path = tmp_path / "equal.toml"
    path.write_text("zones_weights = [2, 2, 2, 2, 2, 2, 2]\n")
    for ranges in (sampler.load_ranges(), sampler.load_ranges(path)):
        assert ranges.zones_weights == ()
        drawn = sampler.sample_scenarios(11, 2027, ranges, prefix="heldout")[10]
        assert (drawn.area, drawn.target, drawn.zones, drawn.wind, drawn.altitude) == (
            recorded.area,
            recorded.target,
            recorded.zones,
            recorded.wind,
            recorded.altitude,
        )


def test_tiny_weights_are_normalised_before_float32(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text("zones_min = 5\nzones_weights = [0, 1e-50]\n")
    counts = (np.asarray(_draw(200, 0, sampler.load_ranges(path)).zones)[:, :, 2] > 0).sum(1)
    assert (counts == 6).all()  # the weight-0 count never, though 1e-50 underflows in float32


def test_bad_ranges_files_are_refused(tmp_path):
    for text, field in (
        ("side_min = 900.0\n", "side_min"),
        ("zones_max = 9\n", "zones_max"),
        ("sides = 1\n", "sides"),
        ("zones_weights = [1, 2]\n", "zones_weights"),  # 7 counts (0..6) need 7 weights
        ("zones_min = 5\nzones_weights = [1, -1]\n", "zones_weights"),
        ("zones_min = 5\nzones_weights = [0, 0]\n", "zones_weights"),
        ("zones_min = 5\nzones_weights = [1, 'a']\n", "zones_weights[1]"),
        ("zones_weights = 3\n", "zones_weights"),
        ("zones_weights = []\n", "zones_weights"),
    ):
        path = tmp_path / "r.toml"
        path.write_text(text)
        with pytest.raises(ScenarioError, match=re.escape(f"field '{field}'")):
            sampler.load_ranges(path)


@pytest.mark.slow
def test_a_generalist_trains_on_new_scenarios_and_plans_any_valid_one(tmp_path, capsys):
    """Training with scenario_ranges draws a new scenario per episode; the policy it writes flies a
    scenario file the suite writes without --any-scenario, and warns for one outside the ranges."""
    run = tmp_path / "gen"
    argv = ["train", "--scenario", "env1", "--episodes", "12", "--out", str(run), "--quiet", "--eval-every", "0"]
    argv += ["--set", "scenario_ranges=default", "--set", "warmup_steps=64", "--set", "batch_size=64"]
    assert cli_main(argv) == 0
    import csv

    rows = list(csv.DictReader(open(run / "episodes.csv")))
    starts = np.array([[float(r["start_x"]), float(r["start_y"])] for r in rows])
    assert len(rows) == 12 and (starts.max(0) > 500).any()  # env1 is 500 x 500: these came from other areas
    s = sampler.sample_scenarios(1, 77, sampler.load_ranges())[0]
    path = sampler.write_scenario(s, tmp_path / "new.toml")
    x, y = (s.area[1] * 0.5, s.area[3] * 0.9)
    if s.start_problem(x, y):
        x, y = s.target[0], s.target[1]
    capsys.readouterr()
    assert (
        cli_main(
            [
                "plan",
                "--model",
                str(run),
                "--scenario",
                str(path),
                "--start",
                f"{x}",
                f"{y}",
                "--out",
                str(tmp_path / "p"),
                "--no-shield",
            ]
        )
        == 0
    )
    assert "warning" not in capsys.readouterr().err
    wide = tmp_path / "wide.toml"
    wide.write_text(
        "[area]\nx_min = 0.0\nx_max = 2000.0\ny_min = 0.0\ny_max = 500.0\n[start]\naltitude = 500.0\n"
        "[target]\nx = 400.0\ny = 400.0\n"
    )
    assert (
        cli_main(
            [
                "plan",
                "--model",
                str(run),
                "--scenario",
                str(wide),
                "--start",
                "300",
                "100",
                "--out",
                str(tmp_path / "q"),
                "--no-shield",
            ]
        )
        == 0
    )
    assert "outside the planner's training ranges: area x extent 2000 m" in capsys.readouterr().err


@pytest.mark.slow
def test_default_params_first_built_under_jit_stay_concrete():
    """env.default_params built lazily inside a jit trace (the sampler's template) must not leak
    tracers: a fresh process samples first, then needs concrete params."""
    import subprocess
    import sys

    code = (
        "from parafoil_rl.sim import env, sampler\n"
        "sampler.sample_scenarios(2, 0, sampler.load_ranges())\n"
        "print(env.max_steps(env.default_params), sampler.max_steps(sampler.load_ranges()))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-500:]
    assert r.stdout.split() == ["136", "190"]
