"""Case starts on a scenario the paper gives none for: drawn from the test distribution."""

from __future__ import annotations

import math

from parafoil_rl.experiments import paper_cases
from parafoil_rl.sim.scenario import load_scenario


def test_drawn_cases_are_flyable_starts_toward_the_target(open_scenario):
    sc = load_scenario("env2")
    for scenario in (open_scenario, sc):
        cases = paper_cases.drawn_cases(scenario, n=6, seed=3)
        assert len(cases) == 6 and len({(c.x, c.y) for c in cases}) == 6
        for c in cases:
            assert scenario.start_problem(c.x, c.y) is None  # inside the area, outside every zone
            bearing = math.degrees(math.atan2(scenario.target[1] - c.y, scenario.target[0] - c.x))
            assert abs((c.heading_deg - bearing + 180) % 360 - 180) <= 0.5
    assert paper_cases.drawn_cases(sc, n=3, seed=3) == paper_cases.drawn_cases(sc, n=3, seed=3)
    assert paper_cases.drawn_cases(sc, n=3, seed=3) != paper_cases.drawn_cases(sc, n=3, seed=4)
    assert paper_cases.paper_cases(open_scenario) == []  # the reason they are drawn
