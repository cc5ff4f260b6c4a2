"""The metrics of docs/model.md ("Metrics") over sets of tests, and hierarchical bootstrap CIs over models.

A *test* is one episode from a random start with a deterministic policy. Per test we keep
`outcome` (env.py codes), `landing_error` (m, NaN unless landed) and optionally
`unavoidable` (bool, from feasibility.unavoidable). All rates are fractions of ALL tests:

    lr10, lr20, lr50         landed with landing error < 10 / 20 / 50 m
    crash_rate               no-fly zone entered, area left, or invalid (non-finite action or state)
    avoidable_crash_rate     crashed from a start labelled avoidable
    unavoidable_crash_rate   crashed from a start labelled unavoidable
    unavoidable_share        starts labelled unavoidable (crashed or not)
    mean/median/p95_landing_error_m   over the tests that landed
    cep50_m, cep90_m         circular error probable: the radius around the target holding
                             50% / 90% of the landings (over the tests that landed; CEP50 is
                             the median landing error)

Without labels the avoidable/unavoidable entries are NaN.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence

import numpy as np

from parafoil_rl.sim.env import INVALID, LANDED, NO_FLY_ZONE, OUT_OF_AREA

METRICS = (
    "tests",
    "lr10",
    "lr20",
    "lr50",
    "crash_rate",
    "avoidable_crash_rate",
    "unavoidable_crash_rate",
    "unavoidable_share",
    "mean_landing_error_m",
    "median_landing_error_m",
    "p95_landing_error_m",
)
# the precision-airdrop radii, beside the paper's metrics (not in shipped manifests before them)
CEP_METRICS = ("cep50_m", "cep90_m")
ALL_METRICS = METRICS + CEP_METRICS
RATES = ("lr10", "lr20", "lr50", "crash_rate", "avoidable_crash_rate", "unavoidable_crash_rate", "unavoidable_share")


def _arrays(outcome, landing_error, unavoidable):
    outcome = np.asarray(outcome).astype(np.int64).reshape(-1)
    err = np.asarray(landing_error, dtype=np.float64).reshape(-1)
    if err.shape != outcome.shape:
        raise ValueError(f"outcome and landing_error must have the same length, got {outcome.shape} and {err.shape}")
    if unavoidable is not None:
        unavoidable = np.asarray(unavoidable, dtype=bool).reshape(-1)
        if unavoidable.shape != outcome.shape:
            raise ValueError(
                f"unavoidable must have the same length as outcome, got {unavoidable.shape} and {outcome.shape}"
            )
    return outcome, err, unavoidable


def summarize(outcome, landing_error, unavoidable=None) -> dict:
    """The metrics of one set of tests (see the module docstring)."""
    outcome, err, unav = _arrays(outcome, landing_error, unavoidable)
    n = outcome.size
    if n == 0:
        raise ValueError("summarize needs at least one test")
    landed = outcome == LANDED
    crashed = (outcome == NO_FLY_ZONE) | (outcome == OUT_OF_AREA) | (outcome == INVALID)
    e = np.where(landed, err, np.inf)
    out = {
        "tests": int(n),
        "lr10": float(np.mean(e < 10.0)),
        "lr20": float(np.mean(e < 20.0)),
        "lr50": float(np.mean(e < 50.0)),
        "crash_rate": float(np.mean(crashed)),
    }
    if unav is None:
        out.update(avoidable_crash_rate=math.nan, unavoidable_crash_rate=math.nan, unavoidable_share=math.nan)
    else:
        out.update(
            avoidable_crash_rate=float(np.mean(crashed & ~unav)),
            unavoidable_crash_rate=float(np.mean(crashed & unav)),
            unavoidable_share=float(np.mean(unav)),
        )
    le = err[landed]
    if le.size:
        out.update(
            mean_landing_error_m=float(np.mean(le)),
            median_landing_error_m=float(np.median(le)),
            p95_landing_error_m=float(np.percentile(le, 95)),
            cep50_m=float(np.median(le)),
            cep90_m=float(np.percentile(le, 90)),
        )
    else:
        nan = math.nan
        out.update(
            mean_landing_error_m=nan, median_landing_error_m=nan, p95_landing_error_m=nan, cep50_m=nan, cep90_m=nan
        )
    return out


def _resampled_metrics(outcome, err, unav, idx) -> dict[str, np.ndarray]:
    """Metrics of each row of test indices `idx` (B, n): arrays of shape (B,)."""
    o, e = outcome[idx], err[idx]
    landed = o == LANDED
    crashed = (o == NO_FLY_ZONE) | (o == OUT_OF_AREA) | (o == INVALID)
    el = np.where(landed, e, np.inf)
    res = {
        "lr10": np.mean(el < 10.0, axis=1),
        "lr20": np.mean(el < 20.0, axis=1),
        "lr50": np.mean(el < 50.0, axis=1),
        "crash_rate": np.mean(crashed, axis=1),
    }
    if unav is None:
        nan = np.full(idx.shape[0], np.nan)
        res.update(avoidable_crash_rate=nan, unavoidable_crash_rate=nan, unavoidable_share=nan)
    else:
        u = unav[idx]
        res.update(
            avoidable_crash_rate=np.mean(crashed & ~u, axis=1),
            unavoidable_crash_rate=np.mean(crashed & u, axis=1),
            unavoidable_share=np.mean(u, axis=1),
        )
    en = np.where(landed, e, np.nan)
    count = landed.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        res["mean_landing_error_m"] = np.where(count > 0, np.nansum(en, axis=1) / np.maximum(count, 1), np.nan)
    # the landed tests' order statistics, row by row (NaN: not landed; a row without landings gives NaN)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "All-NaN slice": no landing in that replicate
        median, p90, p95 = np.nanquantile(en, [0.5, 0.9, 0.95], axis=1)
    res["median_landing_error_m"], res["p95_landing_error_m"] = median, p95
    res["cep50_m"], res["cep90_m"] = median, p90
    return res


def aggregate(results: Sequence[dict], n_boot: int = 2000, seed: int = 0, ci: float = 0.95) -> dict:
    """Mean over models (training seeds) of each metric, with a hierarchical bootstrap CI.

    `results` is one dict per model with per-test arrays `outcome`, `landing_error` and
    optionally `unavoidable`. Each bootstrap replicate resamples the models with
    replacement, then the tests within each drawn model (independently for each draw), and
    averages the per-model metrics. With one model this is a plain test-level bootstrap.

    Returns {metric: {"mean", "lo", "hi", "per_model": [...]}} plus "models" and
    "tests" (total). NaN per-model values (e.g. no landing) are ignored in the means.
    """
    if not results:
        raise ValueError("aggregate needs at least one model's results")
    data = []
    for i, r in enumerate(results):
        missing = {"outcome", "landing_error"} - set(r)
        if missing:
            raise ValueError(f"results[{i}] lacks {sorted(missing)}")
        data.append(_arrays(r["outcome"], r["landing_error"], r.get("unavoidable")))
    if any(d[2] is None for d in data) and not all(d[2] is None for d in data):
        data = [(o, e, None) for o, e, _ in data]  # labels only count if every model has them
    per_model = [summarize(o, e, u) for o, e, u in data]
    m = len(data)
    rng = np.random.default_rng(seed)
    names = [k for k in ALL_METRICS if k != "tests"]
    draws = rng.integers(0, m, size=(n_boot, m))  # which model fills slot j of replicate b
    boot = {k: np.empty((n_boot, m)) for k in names}
    for model in range(m):
        b_idx, j_idx = np.nonzero(draws == model)
        if b_idx.size == 0:
            continue
        o, e, u = data[model]
        n = o.size
        for start in range(0, b_idx.size, 512):  # chunks keep memory bounded
            sl = slice(start, start + 512)
            idx = rng.integers(0, n, size=(b_idx[sl].size, n))
            res = _resampled_metrics(o, e, u, idx)
            for k in names:
                boot[k][b_idx[sl], j_idx[sl]] = res[k]
    alpha = (1.0 - ci) / 2.0
    out: dict = {"models": m, "tests": int(sum(d[0].size for d in data))}
    for k in names:
        vals = np.array([pm[k] for pm in per_model], dtype=np.float64)
        with np.errstate(all="ignore"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                reps = np.nanmean(boot[k], axis=1)
                mean = float(np.nanmean(vals)) if np.any(np.isfinite(vals)) else math.nan
                if np.any(np.isfinite(reps)):
                    lo, hi = np.nanpercentile(reps, [100 * alpha, 100 * (1 - alpha)])
                else:
                    lo = hi = math.nan
        out[k] = {"mean": mean, "lo": float(lo), "hi": float(hi), "per_model": vals.tolist()}
    return out


def format_cell(entry, percent: bool) -> str:
    """One table cell: a mean with its CI (`{mean, lo, hi}`) or a plain value, as a percentage or in metres."""
    if isinstance(entry, dict):
        mean, lo, hi = entry["mean"], entry.get("lo", math.nan), entry.get("hi", math.nan)
    else:
        mean, lo, hi = float(entry), math.nan, math.nan
    mean, lo, hi = (math.nan if v is None else float(v) for v in (mean, lo, hi))  # None: NaN read from JSON
    if not math.isfinite(mean):
        return "n/a"
    scale, unit, digits = (100.0, "%", 1) if percent else (1.0, " m", 1)
    s = f"{mean * scale:.{digits}f}{unit}"
    if math.isfinite(lo) and math.isfinite(hi):
        s += f" [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"
    return s


def format_table(rows: Iterable[tuple[str, dict]] | dict) -> str:
    """The paper's table rows in Markdown: LR10, LR20, LR50, crash (avoidable / unavoidable), mean error.

    `rows` is a list of (label, metrics) pairs, or {label: metrics}; `metrics` is the output of
    `aggregate` (shown as `mean [lo, hi]`) or of `summarize` (shown as the value alone).
    """
    items = list(rows.items()) if isinstance(rows, dict) else list(rows)
    lines = [
        "| planner | LR10 | LR20 | LR50 | crash (avoidable / unavoidable) | mean error |",
        "|---|---|---|---|---|---|",
    ]
    for label, m in items:
        crash = format_cell(m["crash_rate"], True)
        av, un = m.get("avoidable_crash_rate"), m.get("unavoidable_crash_rate")
        if av is not None and un is not None and format_cell(av, True) != "n/a":
            crash += f" ({format_cell(av, True)} / {format_cell(un, True)})"
        lines.append(
            f"| {label} | {format_cell(m['lr10'], True)} | {format_cell(m['lr20'], True)} | {format_cell(m['lr50'], True)} | "
            f"{crash} | {format_cell(m['mean_landing_error_m'], False)} |"
        )
    return "\n".join(lines)
