"""The trained planners shipped inside the package: they load safely, match their manifest,
fit their scenario, and fly a recorded case start to the recorded landing error."""

from __future__ import annotations

import hashlib
import json
import math
from importlib import resources

import numpy as np
import pytest

from parafoil_rl.evaluation import metrics
from parafoil_rl.experiments import paper_cases
from parafoil_rl.policy.store import default_planner_name, generalist_ranges, load_planner, shipped_names
from parafoil_rl.sim.scenario import load_scenario

REQUIRED = ("itd3-env1", "itd3-env2")


def test_required_planners_are_shipped():
    names = shipped_names()
    for name in REQUIRED:
        assert name in names, f"{name} missing from src/parafoil_rl/planners"
    assert default_planner_name(load_scenario("env1")) == "itd3-env1"


def test_a_scenario_no_specialist_was_trained_on_gets_the_generalist(open_scenario):
    """By content, not by name: env1 with another target is no longer env1's specialist's."""
    from parafoil_rl.policy.store import GENERALIST, default_planner_note

    assert default_planner_name(load_scenario("env2")) == "itd3-env2"
    assert default_planner_name(open_scenario) == GENERALIST
    moved = load_scenario("env1").replace(target=(210.0, 190.0))
    assert moved.name == "env1" and default_planner_name(moved) == GENERALIST
    assert "generalist" in default_planner_note(moved, GENERALIST)
    assert default_planner_note(load_scenario("env1"), "itd3-env1") is None


@pytest.mark.parametrize("name", shipped_names())
def test_shipped_planner_matches_manifest_and_lands_its_case(name):
    root = resources.files("parafoil_rl") / "zoo" / name
    manifest = json.loads((root / "policy.json").read_text())
    data = (root / "policy.npz").read_bytes()
    assert hashlib.sha256(data).hexdigest() == manifest["sha256"]
    for key in ("command", "commit", "seed", "trained_by", "metrics", "package_version", "episode"):
        assert key in manifest, key
    assert manifest["episode"] == manifest["config"]["episodes"]  # the final policy of its run
    if generalist_ranges(manifest):  # ALGO-general: trained on a scenario distribution, checked on its base scenario
        assert name.endswith("-general") or "-general-v" in name  # an earlier generalist is kept as -general-vN
        scenario_name = manifest["scenario"]["name"]
    else:
        scenario_name = name.split("-")[-1]
    assert manifest["scenario"]["name"] == scenario_name
    assert set(metrics.METRICS) <= set(manifest["metrics"])

    scenario = load_scenario(scenario_name)
    planner = load_planner(name, scenario)
    assert planner.manifest["algo"] == name.split("-")[0]
    case = manifest["check_case"]
    start = (case["start"][0], case["start"][1], math.radians(case["heading_deg"]))
    flight = paper_cases.fly_starts(planner.apply, planner.params, planner.params_for(scenario), np.asarray([start]))[0]
    assert flight.outcome == "landed"
    assert flight.landing_error == pytest.approx(case["landing_error_m"], abs=0.01)
