"""Every committed policy (results/policies/GROUP/seed_N) loads, flies its recorded check case,
and `evaluate` on a group folder scores all of its seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from parafoil_rl.experiments.reproduce import check_case, fly_check_case

ROOT = Path(__file__).resolve().parents[2] / "results" / "policies"
POLICIES = sorted(ROOT.glob("*/seed_*/policy.json")) if ROOT.is_dir() else []


def test_policies_are_committed():
    assert POLICIES, f"no committed policies under {ROOT}"


@pytest.mark.parametrize("path", POLICIES, ids=lambda p: f"{p.parent.parent.name}/{p.parent.name}")
def test_committed_policy_flies_its_check_case(path):
    case = json.loads(path.read_text())["check_case"]
    assert case, f"{path}: no check case recorded"
    flight = fly_check_case(path, case)
    assert flight.outcome == case["outcome"]
    assert flight.landing_error == pytest.approx(case["landing_error_m"], abs=0.01)


def test_a_check_case_is_recorded_as_the_test_flies_it():
    """`check_case` picks the case from a batch of every paper case, then records the flight of
    that case alone: the batch's program rounds differently, and this policy's case flew 0.016 m
    apart in the two."""
    path = ROOT / "itd3-general-curriculum" / "seed_0" / "policy.json"
    record = check_case(path.with_suffix(""), "env1")
    flight = fly_check_case(path, record)
    assert (flight.outcome, flight.landing_error) == (record["outcome"], record["landing_error_m"])
    assert record["landing_error_m"] == json.loads(path.read_text())["check_case"]["landing_error_m"]


@pytest.mark.slow
def test_evaluate_on_a_group_folder_aggregates_every_seed(tmp_path):
    from parafoil_rl.app.cli import main

    groups = sorted({p.parent.parent for p in POLICIES})
    assert groups
    group = groups[0]
    seeds = sorted(group.glob("seed_*/policy.json"))
    scenario = json.loads(seeds[0].read_text())["scenario"]["name"]
    out = tmp_path / "eval"
    argv = ["evaluate", "--scenario", scenario, "--model", str(group), "--tests", "20", "--no-shield"]
    assert main([*argv, "--out", str(out), "--plot"]) == 0
    result = json.loads((out / "evaluation.json").read_text())
    assert (out / "landings.png").stat().st_size > 10_000  # the landing points drawn (--plot)
    assert len(result["per_model"]) == len(seeds) >= 2
    assert result["aggregate"]["lr10"]["mean"] == pytest.approx(np.mean([m["lr10"] for m in result["per_model"]]))
