"""Figures: each plot function writes a non-empty PNG; the reward bands are the right numbers."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from parafoil_rl.experiments import plots
from parafoil_rl.experiments.paper_cases import Flight
from parafoil_rl.sim.scenario import load_scenario


def _flight(x0, y0, turn, n=40, outcome="landed", label="a"):
    t = np.arange(n + 1, dtype=float)
    h = np.mod(np.radians(45) + turn * t, 2 * np.pi)
    x = x0 + np.cumsum(np.r_[0, 7.5 * np.cos(h[:-1])])
    y = y0 + np.cumsum(np.r_[0, 7.5 * np.sin(h[:-1])])
    z = 500 - 3.7 * t
    a = np.r_[np.full(n, turn / 0.375), np.nan]
    return Flight(t, x, y, z, h, a, outcome, (x[-1], y[-1]), 3.0 if outcome == "landed" else math.nan, label)


def _png_ok(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


@pytest.mark.parametrize("scen", ["env1", "env2"])
def test_case_and_comparison_figures(tmp_path, scen):
    s = load_scenario(scen)
    f1, f2 = _flight(150, 150, 0.1), _flight(150, 150, -0.2, outcome="no_fly_zone", label="b")
    _png_ok(plots.plot_case(f1, s, tmp_path / "one.png", title="case"))
    _png_ok(plots.plot_case([f1, f2], s, tmp_path / "cmp.png", labels=["itd3-env1", "td3-env1"]))
    _png_ok(plots.plot_paths([f1, f2], s, tmp_path / "paths.png", title="all"))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    with pytest.raises(ValueError):
        plots.plot_case([], s, tmp_path / "none.png")


@pytest.mark.parametrize("draw", ["case", "paths"])
def test_saved_figures_are_the_pixels_of_a_tight_bbox(tmp_path, monkeypatch, draw):
    """The one-draw saver crops exactly as bbox_inches="tight" (3-D panel; a legend outside the axes)."""
    from matplotlib.figure import Figure
    from PIL import Image

    s = load_scenario("env2")
    f1, f2 = _flight(150, 150, 0.1), _flight(300, 120, -0.2, outcome="no_fly_zone", label="a longer label")
    plot = {"case": plots.plot_case, "paths": plots.plot_paths}[draw]
    plot([f1, f2], s, tmp_path / "once.png", title="t", labels=["itd3-env2", "a longer label"])
    figures = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: figures.append(fig))  # keep the figure, draw nothing
    plot([f1, f2], s, tmp_path / "unused.png", title="t", labels=["itd3-env2", "a longer label"])
    monkeypatch.undo()
    figures[0].savefig(tmp_path / "tight.png", dpi=110, bbox_inches="tight")
    once, tight = (np.asarray(Image.open(tmp_path / n)) for n in ("once.png", "tight.png"))
    assert once.shape == tight.shape and np.array_equal(once, tight)


def test_yaw_breaks_at_wrap():
    from matplotlib.figure import Figure

    f = _flight(250, 250, 0.375, n=30)  # a full-rate circle crosses 360 -> 0
    ax = Figure().add_subplot(1, 1, 1)
    plots._draw_heading(ax, [f], ["a"])  # panel (d) of plot_case, through headings.heading_track
    t, yaw = ax.lines[0].get_xdata(), ax.lines[0].get_ydata()
    assert np.isnan(yaw).sum() >= 1 and len(yaw) == len(t) and np.all(np.diff(t) > 0)
    finite = yaw[np.isfinite(yaw)]
    assert finite.min() >= 0 and finite.max() < 360
    assert np.nanmax(np.abs(np.diff(yaw))) < 30  # no jump drawn across the wrap


def test_training_starts_scatter(tmp_path):
    xy = np.random.default_rng(0).uniform(0, 500, (300, 2))
    _png_ok(plots.plot_training_starts(xy, load_scenario("env1"), tmp_path / "starts.png"))


def _write_run(folder, returns):
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "step", "return", "length", "outcome", "landing_error", "sigma_mean", "wall_s"])
        for i, r in enumerate(returns):
            w.writerow([i + 1, 10 * (i + 1), r, 10, "landed", 3.0, 0.5, 0.1 * i])
    return folder


def test_reward_bands_and_curves(tmp_path):
    n = 120
    a = _write_run(tmp_path / "itd3" / "seed_0", np.full(n, 1.0))
    b = _write_run(tmp_path / "itd3" / "seed_1", np.full(n, 3.0))
    c = _write_run(tmp_path / "td3" / "seed_0", np.linspace(-50, 50, n + 30))
    ep, mean, lo, hi = plots.reward_bands([plots.read_returns(a), plots.read_returns(b)], window=10)
    assert len(ep) == n and np.allclose(mean, 2.0)
    half = 12.706 * np.std([1.0, 3.0], ddof=1) / math.sqrt(2)  # Student t, 1 dof
    assert np.allclose(hi - mean, half, rtol=1e-4) and np.allclose(mean - lo, half, rtol=1e-4)  # 12.706: rounded
    _, _, lo, hi = plots.reward_bands([plots.read_returns(a), plots.read_returns(b)], window=10, band="minmax")
    assert np.allclose(lo, 1.0) and np.allclose(hi, 3.0)
    assert np.allclose(plots.smooth(np.arange(5.0), 2), [0, 0.5, 1.5, 2.5, 3.5])
    _png_ok(plots.plot_reward_curves({"itd3": [a, b], "td3": [c]}, tmp_path / "fig9.png", window=20))
    _png_ok(plots.plot_reward_curves({"itd3": [a, b]}, tmp_path / "fig9mm.png", band="minmax"))
    with pytest.raises(ValueError):
        plots.reward_bands([plots.read_returns(a)], band="nope")
