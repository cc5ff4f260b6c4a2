"""OCP demonstrations for the replay buffer: they replay the OCP's plan exactly, round-trip
through their file, are refused for another scenario or start distribution, and fill the
fresh buffer of a run that asks for them."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.learn import agents, demonstrations, training_run
from parafoil_rl.sim import env

FULL_HEIGHT = {"start_altitude_min": 1.0, "start_reachable": False}  # every flight from 120 m: all reachable


@pytest.fixture(scope="module")
def demos(open_scenario, tmp_path_factory):
    config = agents.load_config("itd3", FULL_HEIGHT)
    d, summary = demonstrations.make(open_scenario, config, 3, seed=1)
    path = demonstrations.save(tmp_path_factory.mktemp("demo") / "open", d, open_scenario, config, summary)
    return d, summary, path.with_suffix(""), config


def test_ocp_demonstrations_land_on_the_target_and_end_each_flight(demos):
    d, summary, _, _ = demos
    assert summary["failed_solves"] == 0 and summary["landed"] == 3
    assert summary["max_replay_gap_m"] < 0.01  # the OCP's plan, replayed in env.step, lands where it predicts
    assert int(d.done.sum()) == 3 and d.done[-1] == 1.0  # one terminal per flight, the last one last
    ends = np.flatnonzero(d.done)[:-1]
    # each flight's next observation is the following transition's observation, within a flight
    inside = np.setdiff1d(np.arange(d.action.size - 1), ends)
    np.testing.assert_array_equal(d.next_obs[inside], d.obs[inside + 1])
    assert np.all(np.abs(d.action) <= 1.0) and d.obs.shape[1] == env.OBS_SIZE


def test_demonstrations_round_trip_and_are_refused_elsewhere(demos, open_scenario, tmp_path):
    d, _, stem, config = demos
    back = demonstrations.load(stem, open_scenario, config, env.OBS_SIZE)
    for a, b in zip(d, back):
        np.testing.assert_array_equal(a, b)
    moved = open_scenario.replace(target=(150.0, 200.0))
    with pytest.raises(ValueError, match="another scenario"):
        demonstrations.load(stem, moved, config, env.OBS_SIZE)
    with pytest.raises(ValueError, match="other starts"):
        demonstrations.load(stem, open_scenario, agents.load_config("itd3"), env.OBS_SIZE)
    torn = tmp_path / "torn"
    for suffix in (".json", ".npz"):
        torn.with_suffix(suffix).write_bytes(stem.with_suffix(suffix).read_bytes())
    torn.with_suffix(".npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt"):
        demonstrations.load(torn, open_scenario, config, env.OBS_SIZE)
    with pytest.raises(ValueError, match="no readable manifest"):
        demonstrations.load(tmp_path / "missing", open_scenario, config, env.OBS_SIZE)


def test_a_run_with_demonstrations_starts_with_them_in_its_buffer(demos, open_scenario):
    d, _, _, config = demos
    tiny = agents.load_config("itd3", {**FULL_HEIGHT, "buffer_size": 2000, "warmup_steps": 256, "hidden": [8]})
    init, _ = training_run.make_parafoil_train(tiny, env.make_params(open_scenario), 16, demonstrations=d)
    ts = init(jax.random.PRNGKey(0))
    n = d.action.size
    assert int(ts.buffer.size) == n and int(ts.buffer.ptr) == n
    np.testing.assert_array_equal(np.asarray(ts.buffer.obs[:n]), d.obs)
    np.testing.assert_array_equal(np.asarray(ts.buffer.reward[:n]), d.reward)
    assert not np.any(np.asarray(ts.buffer.obs[n:]))
    plain, _ = training_run.make_parafoil_train(tiny, env.make_params(open_scenario), 16)
    assert int(plain(jax.random.PRNGKey(0)).buffer.size) == 0


def test_train_refuses_demonstrations_of_another_run_in_one_line(demos, open_toml, tmp_path, capsys):
    _, _, stem, _ = demos
    args = [
        "train",
        "--scenario",
        str(open_toml),
        "--episodes",
        "4",
        "--out",
        str(tmp_path / "run"),
        "--quiet",
        "--eval-every",
        "0",
    ]
    assert cli_main([*args, "--set", f"demonstrations={stem}"]) == 2  # the default starts, not full height
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other starts" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "run" / "checkpoint").exists()
    assert cli_main([*args, "--set", f"demonstrations={stem}", "--set", "scenario_ranges=default"]) == 2
    assert "flown on one scenario" in capsys.readouterr().err  # a distribution's run needs --ranges ones
    assert cli_main([*args, "--set", f"demonstrations={stem}", "--set", "disturbance=moderate"]) == 2
    assert "not with a disturbance" in capsys.readouterr().err


def test_the_demonstrations_command_writes_a_file_and_refuses_bad_input(open_toml, tmp_path, capsys):
    out = tmp_path / "d"
    assert cli_main(["demonstrations", "--scenario", str(open_toml), "--starts", "1", "--out", str(out)]) == 0
    manifest = json.loads(out.with_suffix(".json").read_text())
    assert manifest["kind"] == "ocp_demonstrations" and manifest["summary"]["flights"] == 1
    capsys.readouterr()
    assert cli_main(["demonstrations", "--scenario", str(open_toml), "--starts", "0", "--out", str(out)]) == 2
    assert "--starts must be >= 1" in capsys.readouterr().err


def test_a_manifest_claiming_too_many_transitions_is_refused_before_allocating(demos, open_scenario, tmp_path):
    _, _, stem, config = demos
    huge = tmp_path / "huge"
    huge.with_suffix(".npz").write_bytes(stem.with_suffix(".npz").read_bytes())
    manifest = json.loads(stem.with_suffix(".json").read_text())
    manifest["summary"]["transitions"] = 10**12
    huge.with_suffix(".json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"claims 1,000,000,000,000 transitions .* at most 4 GiB"):
        demonstrations.load(huge, open_scenario, config, env.OBS_SIZE)


def test_demonstrations_over_a_distribution_go_with_runs_over_it_only(demos, open_scenario, tmp_path):
    from parafoil_rl.sim import sampler

    _, _, single, config = demos
    ranges = sampler.load_ranges()
    base = agents.load_config("itd3", FULL_HEIGHT)
    d, summary = demonstrations.make_over_ranges(open_scenario, base, ranges, 2, 1, seed=5)
    assert summary["scenarios"] == 2 and summary["flights"] == 2 - summary["scenarios_without_any"] >= 1
    assert int(d.done.sum()) == summary["landed"] + summary["crashed"]  # one terminal per flown flight
    stem = demonstrations.save(tmp_path / "general", d, open_scenario, base, summary, ranges=ranges).with_suffix("")
    over = agents.load_config("itd3", {**FULL_HEIGHT, "scenario_ranges": "default"})
    back = demonstrations.load(stem, open_scenario, over, env.OBS_SIZE)
    np.testing.assert_array_equal(back.obs, d.obs)
    with pytest.raises(ValueError, match="over a scenario distribution"):
        demonstrations.load(stem, open_scenario, config, env.OBS_SIZE)
    with pytest.raises(ValueError, match="flown on one scenario"):
        demonstrations.load(single, open_scenario, over, env.OBS_SIZE)
    narrow = tmp_path / "narrow.toml"
    narrow.write_text((sampler.ranges_path("default")).read_text().replace("zones_max = 6", "zones_max = 3"))
    other = agents.load_config("itd3", {**FULL_HEIGHT, "scenario_ranges": str(narrow)})
    with pytest.raises(ValueError, match="other scenario ranges"):
        demonstrations.load(stem, open_scenario, other, env.OBS_SIZE)


def test_the_ranges_record_names_zone_weights_only_when_set(tmp_path):
    """A manifest records the ranges as JSON; uniform ranges without `zones_weights`, as manifests
    written before the field, so those still match; weighted ones with them, and a JSON round trip
    compares equal."""
    import json

    from parafoil_rl.sim import sampler

    assert "zones_weights" not in demonstrations._ranges_record(sampler.load_ranges())
    path = tmp_path / "dense.toml"
    path.write_text("zones_weights = [1, 2, 3, 4, 5, 6, 7]\n")
    record = demonstrations._ranges_record(sampler.load_ranges(path))
    assert record["zones_weights"] == [1, 2, 3, 4, 5, 6, 7]
    assert json.loads(json.dumps(record)) == record
    assert record != demonstrations._ranges_record(sampler.load_ranges())
