"""Metrics on hand-made arrays, and the hierarchical bootstrap."""

import math

import numpy as np
import pytest

from parafoil_rl.evaluation import metrics
from parafoil_rl.sim.env import FLYING, LANDED, NO_FLY_ZONE, OUT_OF_AREA

NAN = float("nan")
OUT = np.array([LANDED, LANDED, LANDED, LANDED, NO_FLY_ZONE, OUT_OF_AREA, LANDED, LANDED, NO_FLY_ZONE, LANDED])
ERR = np.array([4.0, 12.0, 19.9, 60.0, NAN, NAN, 9.99, 30.0, NAN, 10.0])
UNAV = np.array([False, False, False, False, True, False, False, False, False, True])


def test_summarize_by_hand():
    m = metrics.summarize(OUT, ERR, UNAV)
    assert m["tests"] == 10
    assert m["lr10"] == pytest.approx(0.2)  # 4.0, 9.99 (10.0 is not below 10)
    assert m["lr20"] == pytest.approx(0.5)  # + 12, 19.9, 10
    assert m["lr50"] == pytest.approx(0.6)  # + 30
    assert m["crash_rate"] == pytest.approx(0.3)
    assert m["unavoidable_crash_rate"] == pytest.approx(0.1)
    assert m["avoidable_crash_rate"] == pytest.approx(0.2)
    assert m["unavoidable_share"] == pytest.approx(0.2)
    landed = [4.0, 12.0, 19.9, 60.0, 9.99, 30.0, 10.0]
    assert m["mean_landing_error_m"] == pytest.approx(np.mean(landed))
    assert m["median_landing_error_m"] == pytest.approx(12.0)
    assert m["p95_landing_error_m"] == pytest.approx(np.percentile(landed, 95))


def test_summarize_without_labels_and_without_landings():
    m = metrics.summarize(OUT, ERR)
    assert math.isnan(m["avoidable_crash_rate"]) and math.isnan(m["unavoidable_share"])
    m = metrics.summarize([NO_FLY_ZONE, OUT_OF_AREA], [NAN, NAN], [False, False])
    assert m["crash_rate"] == 1.0 and m["lr50"] == 0.0 and math.isnan(m["mean_landing_error_m"])
    # a flight still flying is neither landed nor crashed
    m = metrics.summarize([FLYING, LANDED], [NAN, 3.0])
    assert m["crash_rate"] == 0.0 and m["lr10"] == 0.5
    with pytest.raises(ValueError):
        metrics.summarize([LANDED], [1.0, 2.0])


def test_aggregate_single_model_is_a_test_bootstrap():
    rng = np.random.default_rng(0)
    n = 400
    out = np.where(rng.random(n) < 0.1, NO_FLY_ZONE, LANDED)
    err = np.where(out == LANDED, rng.exponential(10.0, n), np.nan)
    agg = metrics.aggregate([{"outcome": out, "landing_error": err, "unavoidable": np.zeros(n, bool)}], n_boot=1000)
    s = metrics.summarize(out, err)
    assert agg["models"] == 1 and agg["tests"] == n
    c = agg["crash_rate"]
    assert c["mean"] == pytest.approx(s["crash_rate"])
    assert c["lo"] < c["mean"] < c["hi"]
    se = math.sqrt(s["crash_rate"] * (1 - s["crash_rate"]) / n)  # binomial standard error
    assert (c["hi"] - c["lo"]) == pytest.approx(2 * 1.96 * se, rel=0.25)
    e = agg["mean_landing_error_m"]
    assert e["lo"] < s["mean_landing_error_m"] < e["hi"]
    assert agg["unavoidable_share"]["mean"] == 0.0


def test_aggregate_over_models_includes_between_model_spread():
    rng = np.random.default_rng(1)
    res = []
    for rate in (0.05, 0.30):  # two very different seeds
        out = np.where(rng.random(500) < rate, OUT_OF_AREA, LANDED)
        res.append({"outcome": out, "landing_error": np.where(out == LANDED, 5.0, np.nan)})
    agg = metrics.aggregate(res, n_boot=1000, seed=3)
    c = agg["crash_rate"]
    assert c["mean"] == pytest.approx(np.mean(c["per_model"]))
    # resampling models makes the interval span most of the gap between them
    assert c["lo"] < 0.10 and c["hi"] > 0.25
    single = metrics.aggregate(res[:1], n_boot=1000, seed=3)["crash_rate"]
    assert (single["hi"] - single["lo"]) < (c["hi"] - c["lo"]) / 2
    again = metrics.aggregate(res, n_boot=1000, seed=3)["crash_rate"]
    assert again["lo"] == c["lo"] and again["hi"] == c["hi"]
    assert math.isnan(agg["avoidable_crash_rate"]["mean"])


def test_format_table():
    agg = metrics.aggregate([{"outcome": OUT, "landing_error": ERR, "unavoidable": UNAV}], n_boot=200)
    table = metrics.format_table([("ITD3", agg), ("guidance", metrics.summarize(OUT, ERR, UNAV))])
    lines = table.splitlines()
    assert lines[0].startswith("| planner | LR10 | LR20 | LR50 | crash (avoidable / unavoidable) | mean error |")
    assert lines[2].startswith("| ITD3 | 20.0% [")
    assert "30.0% [" in lines[2] and "(20.0% [" in lines[2]
    assert lines[3] == "| guidance | 20.0% | 50.0% | 60.0% | 30.0% (20.0% / 10.0%) | 20.8 m |"


def test_resampled_quantiles_are_those_of_the_landed_tests():
    from parafoil_rl.evaluation.metrics import _resampled_metrics

    rng = np.random.default_rng(4)
    outcome = rng.choice([LANDED, NO_FLY_ZONE], size=40, p=[0.7, 0.3])
    err = np.where(outcome == LANDED, rng.uniform(0, 80, 40), np.nan)
    idx = rng.integers(0, 40, size=(25, 40))
    idx[0] = np.flatnonzero(outcome != LANDED)[0]  # a replicate without a landing
    res = _resampled_metrics(outcome, err, None, idx)
    assert np.isnan(res["median_landing_error_m"][0]) and np.isnan(res["p95_landing_error_m"][0])
    for b in range(1, 25):
        landed = err[idx[b]][outcome[idx[b]] == LANDED]
        assert res["median_landing_error_m"][b] == pytest.approx(np.median(landed))
        assert res["p95_landing_error_m"][b] == pytest.approx(np.percentile(landed, 95))


def test_wilson_and_t_quantiles_match_the_textbook_values():
    import math

    from parafoil_rl.evaluation.feasibility import wilson
    from parafoil_rl.experiments.plots import t95

    for k, n in ((0, 20), (25, 500), (7, 9), (500, 500)):
        z, p = 1.959964, k / n
        den = 1 + z * z / n
        centre, half = (p + z * z / (2 * n)) / den, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
        assert wilson(k, n) == pytest.approx((centre - half, centre + half), abs=1e-6)
    assert t95(1) == pytest.approx(12.706, abs=1e-3) and t95(4) == pytest.approx(2.776, abs=1e-3)
    assert t95(30) == pytest.approx(2.042, abs=1e-3)


def test_cep_radii_are_the_landed_flights_quantiles():
    """CEP50 / CEP90: the radii holding 50% / 90% of the landings, over landed flights only."""
    m = metrics
    errors = np.arange(1.0, 11.0)  # ten landings at 1 .. 10 m
    outcome = np.r_[np.full(10, LANDED), np.full(5, NO_FLY_ZONE)]
    err = np.r_[errors, np.full(5, np.nan)]
    s = m.summarize(outcome, err)
    assert s["cep50_m"] == pytest.approx(5.5) and s["cep90_m"] == pytest.approx(9.1)
    agg = m.aggregate([{"outcome": outcome, "landing_error": err}], n_boot=200)
    assert agg["cep90_m"]["lo"] <= 9.1 <= agg["cep90_m"]["hi"]
