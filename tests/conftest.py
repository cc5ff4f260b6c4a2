"""Fixtures shared by the test modules."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from parafoil_rl.sim.scenario import load_scenario

# Tests monkeypatch functions that a stored program would bypass: traced programs stay off in the
# suite, except where tests/evaluation/test_programs.py turns them on.
os.environ["PARAFOIL_NO_PROGRAM_CACHE"] = "1"

OPEN_TOML = Path(__file__).parent / "data" / "open.toml"  # also read by benchmarks/reliability.py


# The heavy tier: the slow tests of these files, each compiling shielded or 6-DOF rollouts of
# its own (20-50 s a program on this 2-core machine); together they would take the suite past its
# 10-minute budget. `make test` leaves them out, `make test-heavy` runs them (and `make test-all`).
HEAVY_FILES = {
    "test_robust_shield.py",
    "test_api.py",
    "test_python_api_docs.py",
    "test_plant_cli.py",
    "test_plant_rollout.py",
    "test_plant6dof.py",
}
HEAVY_EVEN_IF_FAST = ("test_the_truth_is_never_read", "test_single_decision_matches_batch_under_a_disturbance")
# Single tests of other files that join the heavy tier, each 20-200 s on one core (measured
# 2026-12-19 with --durations): with them `make test` ran 12 minutes idle. Each has a lighter
# sibling that stays in `make test` (named after it).
HEAVY_TESTS = (
    "test_scenarios_in_child_processes_give_the_numbers_of_one_process",  # test_demo_end_to_end
    "test_reproduce_quick_runs",  # test_reproduce's plan and --skip-train tests
    "test_shielded_adversary_never_crashes_from_avoidable_starts[zone_seeking_policy",  # [random_policy-*]
    "test_sigkill_at_a_random_instant_then_resume_is_bit_identical",  # the other kill-and-resume tests
    "test_demo_on_shipped_planners",  # test_demo_end_to_end
    "test_training_reproduces_the_reference_numbers[env2_disturbance_levels]",  # [env1_starts], [pendulum]
    "test_training_reproduces_the_reference_numbers[scenario_ranges]",
    "test_short_training_beats_random_policy",  # test_same_seed_same_numbers_and_resume_is_exact
    "test_plan_and_evaluate_with_shield_end_to_end",  # test_plan_shield_refused_with_ocp, test_api's rows
    "test_a_scenario_distribution_checkpoint_keeps_its_layout_and_resumes_exactly",  # test_sampler
    "test_a_host_policy_flies_a_disturbance_with_and_without_the_shield",  # test_api's host policies
    "test_a_generalist_trains_on_new_scenarios_and_plans_any_valid_one",  # test_sampler's other tests
    "test_shielded_adversary_never_crashes_from_avoidable_starts[random_policy",  # test_inductive_step_holds...
    "test_sigterm_on_train_seeds_advises_commands_that_keep_each_seeds_settings",  # test_sigterm_terminates...
    "test_no_disturbance_decides_as_the_shield_before_the_robust_one[env2]",  # its [env1]
    "test_the_escape_family_flown_on_the_plant_labels_its_own_floor",  # test_shipped_itd3_lands_on_the_plant...
    "test_an_export_with_the_observation_inside_flies_as_the_jax_policy",  # test_the_graph_observation_is_env...
    "test_the_6dof_plant_flies_through_the_gymnasium_faces_as_plant_env_does",  # test_shipped_itd3_lands_on_the...
)


def pytest_collection_modifyitems(config, items):
    """Everything under tests/e2e carries the e2e marker (the command line and the whole stack);
    the heavy tier carries `heavy` (above)."""
    e2e = Path(__file__).parent / "e2e"
    for item in items:
        if e2e in Path(item.fspath).parents:
            item.add_marker(pytest.mark.e2e)
        slow = item.get_closest_marker("slow") is not None
        if Path(item.fspath).name in HEAVY_FILES and (slow or item.name.startswith(HEAVY_EVEN_IF_FAST)):
            item.add_marker(pytest.mark.heavy)
        elif item.name.startswith(HEAVY_TESTS):
            item.add_marker(pytest.mark.heavy)


@pytest.fixture(scope="session")
def open_toml(tmp_path_factory) -> Path:
    """A copy of tests/data/open.toml: 400 x 400 m, no zones, no wind, 120 m (33-step flights)."""
    path = tmp_path_factory.mktemp("sc") / "open.toml"
    shutil.copy(OPEN_TOML, path)
    return path


@pytest.fixture(scope="session")
def open_scenario(open_toml):
    return load_scenario(open_toml)
