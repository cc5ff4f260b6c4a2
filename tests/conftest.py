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
# Single tests of other files that join the heavy tier: the demo's scenarios flown in child
# processes against one process (each compiles every planner's programs again: 99 s on one core).
HEAVY_TESTS = ("test_scenarios_in_child_processes_give_the_numbers_of_one_process",)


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
