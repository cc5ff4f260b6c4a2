"""The optimal-control baseline: every plan is checked by flying it in the simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from parafoil_rl.planners import ocp
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario

BASE = """
name = "{name}"
[area]
x_min = 0.0
x_max = 1000.0
y_min = 0.0
y_max = 1000.0
[start]
altitude = 200.0
[target]
x = 500.0
y = 500.0
[wind]
x = {wx}
y = {wy}
"""
ZONE = """
[[no_fly_zones]]
x = {x}
y = {y}
radius = {r}
"""


def _scenario(tmp_path, name, zones=(), wind=(0.0, 0.0)):
    text = BASE.format(name=name, wx=wind[0], wy=wind[1]) + "".join(ZONE.format(x=x, y=y, r=r) for x, y, r in zones)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_scenario(path)


def test_obstacle_free_lands_within_1m(tmp_path):
    sc = _scenario(tmp_path, "free")
    params = env.make_params(sc)
    start = (300.0, 420.0, 2.5)  # 215 m from the target, 405 m of glide: spare altitude to burn
    res = ocp.plan(sc, start)
    assert res.success, res.status
    assert len(res.actions) == env.max_steps(params)
    assert np.all(np.abs(res.actions) <= 1.0)
    chk = ocp.check(res, params, start)
    assert chk.outcome == "landed"
    assert chk.landing_error < 1.0, chk.landing_error
    # the predicted path is the flown one (float64 OCP model vs float32 simulator)
    fl = chk.flight
    assert np.allclose(res.path[: len(fl["x"]), 0], fl["x"], atol=0.05)
    assert np.allclose(res.path[: len(fl["y"]), 1], fl["y"], atol=0.05)


def test_wind_and_policy_guess(tmp_path):
    sc = _scenario(tmp_path, "windy", wind=(-2.0, 1.0))
    params = env.make_params(sc)
    start = (700.0, 350.0, 0.0)
    straight = np.zeros(env.max_steps(params))  # any rollout's actions serve as a "policy" guess
    res = ocp.plan(sc, start, guess="policy", policy_actions=straight[:30])
    assert res.guess == "policy" and res.success
    chk = ocp.check(res, params, start)
    assert chk.outcome == "landed" and chk.landing_error < 1.0, (chk.outcome, chk.landing_error)


def test_zone_across_the_straight_line_is_avoided(tmp_path):
    zx, zy, zr = 375.0, 500.0, 40.0
    sc = _scenario(tmp_path, "zone", zones=[(zx, zy, zr)])
    params = env.make_params(sc)
    start = (250.0, 500.0, 0.0)  # heading straight at the zone and the target behind it
    assert ocp.fly_actions(params, start, np.zeros(60))["outcome"] == "no_fly_zone"  # the test has teeth
    res = ocp.plan(sc, start)
    assert res.success, res.status
    chk = ocp.check(res, params, start)
    assert chk.outcome == "landed", chk.outcome
    assert chk.landing_error < 1.0
    fl = chk.flight
    assert np.all(np.hypot(fl["x"] - zx, fl["y"] - zy) > zr)
    # and between the states: dense points along each flown step (exact arcs, as the simulator flies them)
    prob, _ = ocp.problem_for(sc)
    for k in range(len(fl["x"]) - 1):
        dense = ocp._predict(
            prob,
            float(fl["x"][k]),
            float(fl["y"][k]),
            float(res.path[k, 3]),
            0.0,
            np.full(20, res.actions[k]),
            np.full(20, res.durations[k] / 20),
        )
        assert np.all(np.hypot(dense[:, 0] - zx, dense[:, 1] - zy) > zr)
    # the plan hugs the zone (it is an optimum, not a wide detour), but within the stated margin
    gap = np.min(np.hypot(fl["x"] - zx, fl["y"] - zy)) - zr
    assert gap < 40.0


def test_bad_starts_raise_clear_errors(tmp_path):
    sc = _scenario(tmp_path, "bad", zones=[(375.0, 500.0, 40.0)])
    with pytest.raises(ocp.OCPError, match="inside no-fly zone 0"):
        ocp.plan(sc, (380.0, 510.0, 0.0))
    with pytest.raises(ocp.OCPError, match="outside the area"):
        ocp.plan(sc, (-5.0, 500.0, 0.0))
    # 0.5 m from the zone edge, flying straight into it: no plan can avoid it
    with pytest.raises(ocp.OCPError, match="IPOPT did not converge"):
        ocp.plan(sc, (334.5, 500.0, 0.0), max_iter=100)
    assert issubclass(ocp.OCPError, ValueError)


def test_plan_cli_result(tmp_path):
    sc = _scenario(tmp_path, "cli")
    out = ocp.plan_cli_result(sc, (600.0, 650.0, math.pi))
    assert out["outcome"] == "landed" and out["landing_error_m"] < 1.0
    rows = np.asarray(out["trajectory"])
    assert rows.shape[1] == 6 and rows[0, 3] == pytest.approx(200.0) and rows[-1, 3] == pytest.approx(0.0)
    assert np.hypot(rows[-1, 1] - 500, rows[-1, 2] - 500) == pytest.approx(out["landing_error_m"], abs=1e-3)
    assert out["plan_time_s"] > 0


def test_warm_started_replan_is_cheap_and_consistent(tmp_path):
    sc = _scenario(tmp_path, "replan")
    params = env.make_params(sc)
    start = (380.0, 600.0, -1.0)
    res = ocp.plan(sc, start)
    fl = ocp.check(res, params, start).flight
    guess, warm = ocp.shifted(res, 1)
    nxt = ocp.plan(
        sc,
        (float(fl["x"][1]), float(fl["y"][1]), float(fl["heading"][1])),
        altitude=float(fl["z"][1]),
        prev_action=float(res.actions[0]),
        turn_rate=float(res.actions[0]) * float(params.vehicle.max_turn_rate),
        guess=guess,
        warm=warm,
    )
    assert nxt.success and nxt.iterations <= 10, (nxt.status, nxt.iterations)
    assert len(nxt.actions) == len(res.actions) - 1
    assert np.allclose(nxt.actions, res.actions[1:], atol=2e-2)  # Bellman: the tail of an optimum is optimal


HELDOUT = Path(__file__).resolve().parents[1] / "data" / "heldout-2027-0010.toml"


def test_robust_recipe_converges_where_one_try_failed():
    """Held-out start (benchmarks/ocp_convergence.py, scenario 10, start 1): 0.49 m from the west
    edge, inside the 5 m margin, so the one-try OCP is infeasible from its first step; the margin
    taper of ROBUST_TRIES plans it, and the plan lands in the simulator."""
    sc = load_scenario(HELDOUT)
    start = (0.48515022, 476.25964, 0.41511109)
    res = ocp.plan_robust(sc, start, extra_margin=5.0)
    assert res.tries[0]["try"] == "geometric" and res.tries[0]["status"] == "Infeasible_Problem_Detected"
    assert res.success and res.guess.startswith("taper:"), (res.status, res.tries)
    assert [t["ok"] for t in res.tries] == [False] * (len(res.tries) - 1) + [True]
    chk = ocp.check(res, env.make_params(sc))
    assert chk.outcome == "landed" and chk.landing_error < 1.0


def test_a_start_that_cannot_converge_fails_clearly(tmp_path):
    """Every try fails: the status says so (never a silently unconverged plan), and plan_robust
    (here through the CLI's plan_cli_result) raises unless told not to."""
    sc = _scenario(tmp_path, "doomed", zones=[(375.0, 500.0, 40.0)])
    start = (334.5, 500.0, 0.0)  # 0.5 m from the zone edge, flying straight into it
    res = ocp.plan_robust(sc, start, max_iter=30, raise_on_failure=False)
    assert not res.success and res.status == ocp.FAILED_STATUS
    assert [t["try"] for t in res.tries] == list(ocp.ROBUST_TRIES) and not any(t["ok"] for t in res.tries)
    with pytest.raises(ocp.OCPError, match=f"IPOPT did not converge: {ocp.FAILED_STATUS} after 6 tries"):
        ocp.plan_cli_result(sc, start, max_iter=30)


def test_the_solver_cache_keeps_the_most_recently_used_up_to_its_bound(tmp_path, monkeypatch):
    """An MPC study over many scenarios builds a solver per horizon and scenario: the cache drops
    the least recently used beyond MAX_SOLVERS instead of growing without end."""
    monkeypatch.setattr(ocp, "_SOLVERS", type(ocp._SOLVERS)())
    monkeypatch.setattr(ocp, "MAX_SOLVERS", 2)
    sc = _scenario(tmp_path, "cache")
    start = (380.0, 600.0, -1.0)
    lengths = []
    for altitude in (100.0, 60.0, 100.0, 40.0):  # three horizons; the first is used again before the third
        ocp.plan(sc, start, altitude=altitude)
        lengths.append(len(ocp._SOLVERS))
    assert lengths == [1, 2, 2, 2]
    horizons = [key[1] for key in ocp._SOLVERS]
    prob = ocp.problem_for(sc)[0]
    first, second, third = (prob.n_steps(a) for a in (100.0, 60.0, 40.0))
    assert horizons == [first, third] and second not in horizons
