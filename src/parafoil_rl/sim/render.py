"""Drawing a scenario on a matplotlib axes (area, no-fly zones, target, wind): the one map that the
Gymnasium render, the figures and the scenario previews share."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.patches import Circle, Rectangle

from parafoil_rl.sim.scenario import Scenario


def draw_scenario(ax, scenario: Scenario, *, wind_arrow: bool = True) -> None:
    """Area, no-fly zones (circles), target, and the wind as an arrow, on a 2-D axes."""
    x0, x1, y0, y1 = scenario.area
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="k", lw=1.2))
    for i, z in enumerate(scenario.zones):
        ax.add_patch(
            Circle(
                (z.x, z.y),
                z.radius,
                fc="#f4b6b6",
                ec="#b22222",
                lw=1.0,
                alpha=0.8,
                label="no-fly zone" if i == 0 else None,
            )
        )
    tx, ty = scenario.target
    ax.plot([tx], [ty], marker="*", ms=14, color="gold", mec="k", ls="none", zorder=5, label="target")
    ax.add_patch(Circle((tx, ty), 10.0, fill=False, ec="goldenrod", ls=":", lw=0.8))
    wx, wy = scenario.wind
    if wind_arrow and math.hypot(wx, wy) > 0:  # a legend entry whose arrow points downwind
        ang = math.atan2(wy, wx)
        arrow = np.array([(-1, -0.12), (0.3, -0.12), (0.3, -0.4), (1, 0), (0.3, 0.4), (0.3, 0.12), (-1, 0.12)])
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        ax.plot(
            [],
            [],
            marker=[tuple(p) for p in arrow @ rot.T],
            ms=12,
            color="steelblue",
            ls="none",
            label=f"wind ({wx:g}, {wy:g}) m/s",
        )
    pad = 0.04 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
