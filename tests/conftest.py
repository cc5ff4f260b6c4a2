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


def pytest_collection_modifyitems(config, items):
    """Everything under tests/e2e carries the e2e marker (the command line and the whole stack)."""
    e2e = Path(__file__).parent / "e2e"
    for item in items:
        if e2e in Path(item.fspath).parents:
            item.add_marker(pytest.mark.e2e)


@pytest.fixture(scope="session")
def open_toml(tmp_path_factory) -> Path:
    """A copy of tests/data/open.toml: 400 x 400 m, no zones, no wind, 120 m (33-step flights)."""
    path = tmp_path_factory.mktemp("sc") / "open.toml"
    shutil.copy(OPEN_TOML, path)
    return path


@pytest.fixture(scope="session")
def open_scenario(open_toml):
    return load_scenario(open_toml)
