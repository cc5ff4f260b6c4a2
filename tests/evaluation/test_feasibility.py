"""Unavoidable-start labels."""

import math

import jax
import numpy as np
import pytest

from parafoil_rl.evaluation import feasibility
from parafoil_rl.sim import env

P1 = env.make_params("env1")
P2 = env.make_params("env2")


def test_known_cases_env1():
    starts = np.array(
        [
            [499.0, 250.0, 0.0],  # 1 m from the east edge, heading out: unavoidable
            [250.0, 250.0, 0.0],  # in the open: avoidable
            [1.0, 250.0, math.pi],  # west edge, heading out
            [1.0, 250.0, math.pi / 2],  # west edge, heading along it: turn right (inward)
            [499.0, 250.0, math.pi / 2],  # east edge, heading along it: turn left (inward)
            [300.0, 152.0, -math.pi / 2],  # 2 m from zone (300, 100), heading at its centre
            [300.0, 250.0, -math.pi / 2],  # 100 m from that zone: room to turn
            [30.0, 250.0, math.pi],  # 30 m from the west edge heading out: a 20 m turn fits
        ],
        np.float32,
    )
    lab = feasibility.unavoidable(starts, P1)
    np.testing.assert_array_equal(lab, [True, False, True, False, False, True, False, False])


def test_escape_needs_the_family_not_just_circling():
    # heading west 30 m from the west edge, between the edge and... circling left at once
    # fits (20 m radius), so the cheap stage settles it; 15 m from the edge heading out at an
    # angle, a turn toward the inside escapes (only the inward direction works)
    starts = np.array([[15.0, 250.0, math.pi * 0.75], [15.0, 250.0, -math.pi * 0.75]], np.float32)
    lab = feasibility.unavoidable(starts, P1)
    assert not lab.any()


def test_wind_makes_edges_harder():
    # 12 m from the west edge heading north: in still air turning right escapes; the
    # (-2, -1) m/s wind drifts the vehicle toward that edge while it turns
    s = np.array([[12.0, 250.0, math.pi / 2]], np.float32)
    assert not feasibility.unavoidable(s, P1)[0]
    s_down = np.array([[2.0, 250.0, math.pi / 2 + 0.6]], np.float32)
    assert feasibility.unavoidable(s_down, P2)[0]


def test_labels_agree_with_random_search_on_a_few_starts():
    starts = np.array([[499.0, 250.0, 0.0], [300.0, 152.0, -math.pi / 2]], np.float32)
    esc = feasibility.random_search_escapes(starts, P1, jax.random.PRNGKey(0), n_seq=512, horizon=40)
    assert not esc.any()
    assert feasibility.random_search_escapes(
        np.array([[250.0, 250.0, 0.0]], np.float32), P1, jax.random.PRNGKey(0), n_seq=512, horizon=40
    ).all()


def test_share_on_random_starts_is_a_few_percent():
    from parafoil_rl.evaluation import rollout

    st = np.asarray(rollout.random_starts(jax.random.PRNGKey(0), 500, P1))
    share = feasibility.unavoidable(st, P1).mean()
    assert 0.01 < share < 0.12
    lo, hi = feasibility.wilson(25, 500)
    assert lo < 0.05 < hi and hi - lo == pytest.approx(2 * 1.96 * math.sqrt(0.05 * 0.95 / 500), rel=0.1)


def test_empty_input():
    assert feasibility.unavoidable(np.zeros((0, 3)), P1).shape == (0,)


def test_the_feasibility_command_reports_the_share_and_refuses_bad_input(capsys):
    from parafoil_rl.app.cli import main

    assert main(["feasibility", "--scenario", "env1", "--starts", "300", "--seed", "1"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("env1: ") and "/300 unavoidable" in line and "95% CI" in line
    assert main(["feasibility", "--starts", "0"]) == 2
    assert "--starts must be >= 1" in capsys.readouterr().err
