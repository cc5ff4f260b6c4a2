"""Figures of the paper, drawn by our code (matplotlib's object API: `Figure` objects saved directly, no pyplot state, no backend switch, no display needed).

- `plot_case`: one case, four panels like Figs 10-17: (a) horizontal path with the area, the
  no-fly zones, the target, the start and the landing point; (b) 3-D path; (c) control input
  over time; (d) yaw (heading, degrees in [0, 360)) over time, the line broken where it wraps
  (`headings.heading_track`, shared with the replays). Given several flights of the same start
  (several planners), the same panels compare them (Figs 18-22 style).
- `plot_paths`: several flights (e.g. all case starts of a scenario) on one horizontal map.
- `plot_training_starts`: the starts of training episodes over the scenario (Fig. 8).
- `plot_reward_curves`: smoothed episode return against episode, mean and a band over seeds,
  one colour per algorithm (Fig. 9), read from run folders' `episodes.csv`.

Each function writes one PNG atomically (temporary name, then rename) and returns its path.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from parafoil_rl import files
from parafoil_rl.experiments.headings import HEADING_AXIS_LABEL, heading_track
from parafoil_rl.experiments.paper_cases import Flight
from parafoil_rl.files import open_text
from parafoil_rl.sim.render import draw_scenario
from parafoil_rl.sim.scenario import Scenario

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
ALGO_COLORS = {"itd3": "#d62728", "td3": "#1f77b4", "ddpg": "#2ca02c", "ocp": "#9467bd", "guidance": "#7f7f7f"}
OUTCOME_TEXT = {
    "landed": "landed",
    "no_fly_zone": "entered a no-fly zone",
    "out_of_area": "left the area",
    "flying": "still flying",
}


def _save(fig: Figure, out: str | Path, dpi: int = 110) -> Path:
    """`fig` as a PNG cropped to its artists plus 0.1 in, as bbox_inches="tight" crops it (the same
    pixels, tested), but drawn once: "tight" draws the whole figure a first time to find the box."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    out = Path(out)
    fig.set_dpi(dpi)
    box = fig.get_tightbbox(FigureCanvasAgg(fig).get_renderer()).padded(0.1)
    with files.atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches=box)
    return out


def _color(i: int, label: str = "") -> str:
    key = label.split("-")[0].split(" ")[0].lower()
    return ALGO_COLORS.get(key, COLORS[i % len(COLORS)])


def _outcome_text(f: Flight) -> str:
    if f.landed:
        return f"landed, error {f.landing_error:.1f} m"
    return OUTCOME_TEXT.get(f.outcome, f.outcome)


def _draw_horizontal(ax, flights: Sequence[Flight], scenario: Scenario, labels: Sequence[str]) -> None:
    draw_scenario(ax, scenario)
    for i, (f, lab) in enumerate(zip(flights, labels)):
        c = _color(i, lab)
        ax.plot(f.x, f.y, color=c, lw=1.4, label=lab)
        lx, ly = f.landing_point
        ax.plot(
            [lx],
            [ly],
            marker="x" if f.landed else "X",
            ms=9 if f.landed else 11,
            mew=2,
            color=c if f.landed else "k",
            ls="none",
            zorder=6,
        )
    over = [(f, np.asarray(f.extra.get("overridden", ()), bool)) for f in flights]
    if any(o.any() for _, o in over):  # where the safety shield replaced the planner's action
        for f, o in over:
            ax.plot(f.x[: o.size][o], f.y[: o.size][o], "o", ms=4, mfc="none", mec="darkorange", zorder=5)
        ax.plot([], [], "o", ms=4, mfc="none", mec="darkorange", ls="none", label="shield override")
    f0 = flights[0]
    ax.plot([f0.x[0]], [f0.y[0]], marker="o", ms=7, color="k", ls="none", zorder=6, label="start")
    # An arrow for the start heading, 30 m long.
    h = f0.heading[0]
    ax.annotate(
        "",
        xy=(f0.x[0] + 30 * math.cos(h), f0.y[0] + 30 * math.sin(h)),
        xytext=(f0.x[0], f0.y[0]),
        arrowprops=dict(arrowstyle="->", color="k", lw=1.2),
    )
    ax.plot([], [], marker="x", color="gray", ls="none", mew=2, label="landing point")
    if any(not f.landed for f in flights):
        ax.plot([], [], marker="X", color="k", ls="none", ms=9, label="crash point")


def _draw_heading(ax, flights: Sequence[Flight], labels: Sequence[str]) -> None:
    """Panel (d): each flight's heading against time, broken where it wraps (`headings.heading_track`)."""
    for i, (f, lab) in enumerate(zip(flights, labels)):
        t, deg = heading_track(f.t, f.heading)
        ax.plot(t, deg, color=_color(i, lab), lw=1.2, label=lab)
    ax.set_ylim(0, 360)
    ax.set_yticks(range(0, 361, 60))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(HEADING_AXIS_LABEL, fontsize=8)
    ax.set_title("(d) yaw angle", fontsize=10)
    ax.grid(alpha=0.3)


def plot_case(
    flights: Flight | Sequence[Flight],
    scenario: Scenario,
    out: str | Path,
    *,
    title: str = "",
    labels: Sequence[str] | None = None,
) -> Path:
    """The four-panel case figure (Figs 10-17), or with several flights the comparison (Figs 18-22)."""
    flights = [flights] if isinstance(flights, Flight) else list(flights)
    if not flights:
        raise ValueError("plot_case needs at least one flight")
    labels = list(labels) if labels is not None else [f.label or f"flight {i + 1}" for i, f in enumerate(flights)]
    fig = Figure(figsize=(11, 9))
    ax = fig.add_subplot(2, 2, 1)
    _draw_horizontal(ax, flights, scenario, labels)
    ax.set_title("(a) horizontal path", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), framealpha=0.9)

    ax3 = fig.add_subplot(2, 2, 2, projection="3d")
    x0, x1, y0, y1 = scenario.area
    theta = np.linspace(0, 2 * np.pi, 60)
    for z in scenario.zones:  # the zones as cylinders' outlines, top and bottom
        for hz in (0.0, scenario.altitude):
            ax3.plot(
                z.x + z.radius * np.cos(theta), z.y + z.radius * np.sin(theta), hz, color="#b22222", lw=0.6, alpha=0.6
            )
    for i, (f, lab) in enumerate(zip(flights, labels)):
        ax3.plot(f.x, f.y, f.z, color=_color(i, lab), lw=1.3)
        ax3.plot(f.x, f.y, 0 * f.z, color=_color(i, lab), lw=0.5, alpha=0.3)
        ax3.scatter(
            [f.landing_point[0]],
            [f.landing_point[1]],
            [f.z[-1]],
            color=_color(i, lab) if f.landed else "k",
            marker="x" if f.landed else "X",
            s=30 if f.landed else 50,
        )
    ax3.scatter([flights[0].x[0]], [flights[0].y[0]], [flights[0].z[0]], color="k", s=20)
    ax3.scatter([scenario.target[0]], [scenario.target[1]], [0.0], marker="*", s=120, color="gold", edgecolors="k")
    ax3.set_xlim(x0, x1)
    ax3.set_ylim(y0, y1)
    ax3.set_zlim(0, scenario.altitude)
    ax3.set_xlabel("x (m)", fontsize=8)
    ax3.set_ylabel("y (m)", fontsize=8)
    ax3.set_zlabel("z (m)", fontsize=8)
    ax3.tick_params(labelsize=7)
    ax3.set_title("(b) 3-D path", fontsize=10)

    axu = fig.add_subplot(2, 2, 3)
    for i, (f, lab) in enumerate(zip(flights, labels)):
        n = len(f.t) - 1  # the action of row k is held over [t_k, t_{k+1}]
        if n > 0:
            axu.step(
                f.t[: n + 1],
                np.append(f.action[:n], f.action[n - 1]),
                where="post",
                color=_color(i, lab),
                lw=1.1,
                label=lab,
            )
    axu.axhline(0.0, color="gray", lw=0.6)
    axu.set_ylim(-1.1, 1.1)
    axu.set_xlabel("time (s)")
    axu.set_ylabel("control input a (normalised)")
    axu.set_title("(c) control input", fontsize=10)
    axu.grid(alpha=0.3)

    _draw_heading(fig.add_subplot(2, 2, 4), flights, labels)

    summary = "; ".join(f"{lab}: {_outcome_text(f)}" for f, lab in zip(flights, labels))
    fig.suptitle((title + "\n" if title else "") + summary, fontsize=10)
    return _save(fig, out)


def plot_paths(
    flights: Sequence[Flight],
    scenario: Scenario,
    out: str | Path,
    *,
    title: str = "",
    labels: Sequence[str] | None = None,
) -> Path:
    """Several flights (different starts) on one horizontal map, each with its start and landing point."""
    labels = list(labels) if labels is not None else [f.label for f in flights]
    fig = Figure(figsize=(6.5, 6.5))
    ax = fig.add_subplot(1, 1, 1)
    draw_scenario(ax, scenario)
    for i, (f, lab) in enumerate(zip(flights, labels)):
        c = COLORS[i % len(COLORS)]
        ax.plot(f.x, f.y, color=c, lw=1.2, label=f"{lab} ({_outcome_text(f)})")
        ax.plot([f.x[0]], [f.y[0]], marker="o", ms=5, color=c, ls="none")
        ax.plot(
            [f.landing_point[0]],
            [f.landing_point[1]],
            marker="x" if f.landed else "X",
            ms=8,
            mew=2,
            color=c if f.landed else "k",
            ls="none",
        )
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), framealpha=0.9)
    ax.set_title(title, fontsize=10)
    return _save(fig, out)


def plot_training_starts(starts_xy, scenario: Scenario, out: str | Path, *, title: str = "") -> Path:
    """Fig. 8: the (x, y) starts of training episodes, as dots over the scenario."""
    xy = np.asarray(starts_xy, dtype=float).reshape(-1, 2)
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot(1, 1, 1)
    draw_scenario(ax, scenario)
    ax.scatter(xy[:, 0], xy[:, 1], s=4, color="#1f77b4", alpha=0.5, linewidths=0, label=f"{len(xy)} starts")
    ax.legend(fontsize=7, loc="lower left", framealpha=0.85)
    ax.set_title(title or f"{scenario.name}: episode starts", fontsize=10)
    return _save(fig, out)


# ---------------------------------------------------------------------------------------------
# Fig. 9: reward curves over seeds


def t95(dof: int) -> float:
    """Two-sided 95% Student t quantile with `dof` degrees of freedom (scipy.stats.t)."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def read_returns(run_dir: str | Path) -> np.ndarray:
    """The `return` column of a run folder's episodes.csv (or of that csv file), in episode order.

    A gzipped log (episodes.csv.gz, as committed under results/logs) is read the same way."""
    path = Path(run_dir)
    if path.is_dir():
        path = path / "episodes.csv"
    with open_text(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if rows and "return" not in rows[0]:
        raise ValueError(f"{path}: no 'return' column")
    rows.sort(key=lambda r: int(r["episode"]))
    return np.array([float(r["return"]) for r in rows], dtype=float)


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the first points average what exists so far)."""
    v = np.asarray(values, float)
    if window <= 1 or len(v) == 0:
        return v
    c = np.cumsum(np.insert(v, 0, 0.0))
    idx = np.arange(1, len(v) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def reward_bands(curves: Sequence[np.ndarray], window: int = 50, band: str = "ci95"):
    """(episodes, mean, lo, hi) of smoothed returns over seeds, cut to the shortest run."""
    if not curves:
        raise ValueError("no runs")
    n = min(len(c) for c in curves)
    if n == 0:
        raise ValueError("a run has no episodes")
    m = np.stack([smooth(c[:n], window) for c in curves])
    mean = m.mean(axis=0)
    if band == "minmax":
        lo, hi = m.min(axis=0), m.max(axis=0)
    elif band == "ci95":
        if len(m) > 1:
            half = t95(len(m) - 1) * m.std(axis=0, ddof=1) / math.sqrt(len(m))
        else:
            half = np.zeros(n)
        lo, hi = mean - half, mean + half
    else:
        raise ValueError(f"band must be 'ci95' or 'minmax', got {band!r}")
    return np.arange(1, n + 1), mean, lo, hi


def plot_reward_curves(
    runs: Mapping[str, Iterable[str | Path]], out: str | Path, *, window: int = 50, band: str = "ci95", title: str = ""
) -> Path:
    """Fig. 9: for each algorithm (key) its run folders (one per seed) -> mean smoothed return
    with a band: the 95% CI of the mean over seeds (Student t) or the min-max over seeds."""
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for i, (algo, dirs) in enumerate(runs.items()):
        curves = [read_returns(d) for d in dirs]
        ep, mean, lo, hi = reward_bands(curves, window, band)
        c = _color(i, algo)
        ax.plot(ep, mean, color=c, lw=1.4, label=f"{algo} ({len(curves)} seed{'s' if len(curves) != 1 else ''})")
        ax.fill_between(ep, lo, hi, color=c, alpha=0.2, lw=0)
    what = "95% CI of the mean over seeds" if band == "ci95" else "min-max over seeds"
    ax.set_xlabel("episode")
    ax.set_ylabel(f"episode return ({window}-episode moving average)")
    ax.set_title(title or f"Mean reward, band: {what}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out)


def dispersion_ellipse(points: np.ndarray, k: float = 2.0) -> tuple[float, float, float] | None:
    """(semi-axis a, semi-axis b, angle in degrees) of the k-sigma ellipse of `points` (N, 2),
    from the eigen-decomposition of their sample covariance; None with fewer than 3 points."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    if len(points) < 3:
        return None
    values, vectors = np.linalg.eigh(np.cov(points.T))
    values = np.clip(values, 0.0, None)
    angle = math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
    return k * math.sqrt(values[1]), k * math.sqrt(values[0]), angle


def plot_landings(rows: Sequence[tuple[str, np.ndarray, float, float]], scenario: Scenario, out: str | Path) -> Path:
    """Where each planner landed: one panel per row (label, landing points (N, 2), CEP50, CEP90),
    zoomed on the target, with the CEP50/CEP90 circles about the target and the 2-sigma
    dispersion ellipse about the mean landing point."""
    from matplotlib.patches import Circle, Ellipse

    n = len(rows)
    cols = min(n, 3)
    fig = Figure(figsize=(4.2 * cols, 4.2 * math.ceil(n / cols)))
    tx, ty = scenario.target
    for i, (label, points, cep50, cep90) in enumerate(rows):
        ax = fig.add_subplot(math.ceil(n / cols), cols, i + 1)
        points = np.asarray(points, np.float64).reshape(-1, 2)
        points = points[np.all(np.isfinite(points), axis=1)]  # a flight that did not land has none
        ax.plot(points[:, 0] - tx, points[:, 1] - ty, ".", ms=3, color=COLORS[i % len(COLORS)], alpha=0.6)
        ax.plot([0], [0], marker="+", ms=12, mew=2, color="k", ls="none")
        for r, style, name in ((cep50, "-", "CEP50"), (cep90, "--", "CEP90")):
            if math.isfinite(r):
                ax.add_patch(Circle((0, 0), r, fill=False, ls=style, color="k", lw=1, label=f"{name} {r:.2f} m"))
        ellipse = dispersion_ellipse(points)
        if ellipse is not None:
            a, b, angle = ellipse
            centre = points.mean(axis=0) - (tx, ty)
            ax.add_patch(Ellipse(centre, 2 * a, 2 * b, angle=angle, fill=False, color="#d62728", lw=1, label="2σ"))
        half = 1.5 * (cep90 if math.isfinite(cep90) and cep90 > 0 else 1.0)  # the view: the CEP90 circle and around
        outside = int(np.sum(np.max(np.abs(points - (tx, ty)), axis=1) > half)) if len(points) else 0
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_aspect("equal")
        ax.set_xlabel("x - target (m)")
        ax.set_ylabel("y - target (m)")
        ax.set_title(
            f"{label}: {len(points)} landings" + (f", {outside} outside the view" if outside else ""), fontsize=9
        )
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out)
