"""Flight replays: an animation (GIF, or MP4 where ffmpeg exists) and an interactive HTML view.

- `animate(flights, scenario, out)`: one frame per decision. The top view shows the path so
  far and the canopy's heading (an arrow at the vehicle), the title the time and altitude,
  and two lower panels the control input and the heading against time. Drawn with
  matplotlib's object API (a `Figure` on its own Agg canvas) and written by
  `matplotlib.animation.PillowWriter` (.gif) or `FFMpegWriter` (.mp4).
- `html_fragment(flights, scenario)` / `html_page(...)`: a self-contained view (inline SVG, the
  plain JavaScript of flight_view.js and the style of flight_view.css, both inlined: no CDN,
  works offline). The map shows the area, the zones, the target, the wind and every flight's
  path, with axes in metres (ticks, labels, grid), a scale bar and a north arrow; it is as
  wide as the page allows while staying on the screen (the area's aspect ratio kept), and the
  side panel (beside it, or below in a narrow window) holds a time slider with a play button,
  the values at that step (t, x, y, z, heading, action), and the heading, the control input
  and the altitude against time with the slider's time as a cursor. Hovering a point of a path shows that step's
  values. `view_layout` computes every number of the layout (sizes, ticks and their labels),
  so the script only draws. `plan --html` writes the page, and the demo report embeds one
  fragment per scenario.

Headings are radians in `Flight` and degrees (counter-clockwise from +x) in everything shown;
against time they are drawn by `headings.heading_track`, broken where they wrap at 0/360.
"""

from __future__ import annotations

import html
import json
import math
import shutil
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from parafoil_rl import files
from parafoil_rl.experiments.headings import HEADING_AXIS_LABEL, heading_track
from parafoil_rl.experiments.paper_cases import Flight
from parafoil_rl.sim.scenario import Scenario

ANIMATION_SUFFIXES = (".gif", ".mp4")
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def check_animation_path(path: str | Path) -> Path:
    """Raise ValueError (one line) unless `path` is an animation this machine can write."""
    path = Path(path)
    if path.suffix.lower() not in ANIMATION_SUFFIXES:
        raise ValueError(f"--animate {path}: the file must end in .gif or .mp4")
    if path.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"--animate {path}: .mp4 needs ffmpeg on the PATH (not found); write a .gif instead")
    if path.is_dir():
        raise ValueError(f"--animate {path} is a folder")
    return path


def _animation_axes(scenario: Scenario, t_end: float):
    """(figure, map axes, control axes, heading axes) of the animation, on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from parafoil_rl.sim.render import draw_scenario

    fig = Figure(figsize=(5.6, 8.4))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 1, height_ratios=(3.2, 1.0, 1.0), hspace=0.45)
    ax, ax_u, ax_h = (fig.add_subplot(grid[i]) for i in range(3))
    draw_scenario(ax, scenario)
    for a in (ax_u, ax_h):
        a.set_xlim(0, max(t_end, 1.0))
        a.grid(alpha=0.3)
    ax_u.set_ylim(-1.1, 1.1)
    ax_u.set_ylabel("control a")
    ax_u.axhline(0, color="0.8", lw=0.8)
    ax_h.set_ylim(0, 360)
    ax_h.set_yticks(range(0, 361, 90))
    ax_h.set_ylabel("heading (deg)")
    ax_h.set_title(HEADING_AXIS_LABEL, fontsize=8)
    ax_h.set_xlabel("t (s)")
    return fig, ax, ax_u, ax_h


def animate(flights: Sequence[Flight], scenario: Scenario, out: str | Path, fps: int = 10, dpi: int = 80) -> Path:
    """Write the animation of `flights` (one frame per decision step) to `out` (.gif or .mp4), atomically.

    Each frame: the map with the paths so far and the heading as an arrow; below, the control
    input and the heading against time (`headings.heading_track`: broken where it wraps)."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    out = check_animation_path(out)
    if not flights:
        raise ValueError("nothing to animate: no flights")
    n_frames = max(len(f.t) for f in flights)
    t_end = max(float(f.t[-1]) for f in flights)
    fig, ax, ax_u, ax_h = _animation_axes(scenario, t_end)
    arrow_len = 0.06 * max(scenario.area[1] - scenario.area[0], scenario.area[3] - scenario.area[2])
    artists = []
    for i, f in enumerate(flights):
        c = COLORS[i % len(COLORS)]
        (path,) = ax.plot([], [], "-", color=c, lw=1.4, label=f.label or None)
        (dot,) = ax.plot([], [], "o", color=c, ms=5)
        head = ax.annotate(
            "", xy=(0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": c, "lw": 1.6}, annotation_clip=False
        )
        (u_line,) = ax_u.plot([], [], "-", color=c, lw=1.2)
        (h_line,) = ax_h.plot([], [], "-", color=c, lw=1.2)
        artists.append((f, heading_track(f.t, f.heading), path, dot, head, u_line, h_line))
    if any(f.label for f in flights):
        ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    cursors = [a.axvline(0, color="k", lw=0.8) for a in (ax_u, ax_h)]
    title = ax.set_title("")

    def draw(k):
        texts = []
        for f, (ht, hd), path, dot, head, u_line, h_line in artists:
            j = min(k, len(f.t) - 1)
            path.set_data(f.x[: j + 1], f.y[: j + 1])
            dot.set_data([f.x[j]], [f.y[j]])
            hx, hy = f.x[j] + arrow_len * math.cos(f.heading[j]), f.y[j] + arrow_len * math.sin(f.heading[j])
            head.set_position((f.x[j], f.y[j]))  # the arrow's tail at the vehicle, its head along the heading
            head.xy = (hx, hy)
            a = np.asarray(f.action[: j + 1], float)
            u_line.set_data(f.t[: j + 1], np.where(np.isfinite(a), a, np.nan))
            m = int(np.searchsorted(ht, f.t[j], side="right"))
            h_line.set_data(ht[:m], hd[:m])
            texts.append(f"z {f.z[j]:.0f} m")
        t = min(float(flights[0].t[min(k, len(flights[0].t) - 1)]), t_end)
        for c in cursors:
            c.set_xdata([t, t])
        title.set_text(f"{scenario.name}  t = {t:5.1f} s  " + ", ".join(texts))
        return []

    anim = FuncAnimation(fig, draw, frames=n_frames, interval=1000 / fps, blit=False)
    writer = PillowWriter(fps=fps) if out.suffix.lower() == ".gif" else FFMpegWriter(fps=fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    with files.atomic_output(out) as tmp:
        anim.save(str(tmp), writer=writer, dpi=dpi)
    return out


def _num(v) -> float | None:
    v = float(v)
    return round(v, 3) if math.isfinite(v) else None


def _flight_data(f: Flight, i: int) -> dict:
    track_t, track_deg = heading_track(f.t, f.heading)
    return {
        "label": f.label or f"flight {i + 1}",
        "color": COLORS[i % len(COLORS)],
        "outcome": f.outcome,
        "landing_error": _num(f.landing_error),
        "t": [_num(v) for v in f.t],
        "x": [_num(v) for v in f.x],
        "y": [_num(v) for v in f.y],
        "z": [_num(v) for v in f.z],
        "heading_deg": [_num(v) for v in np.degrees(f.heading) % 360.0],
        "heading_plot": {"t": [_num(v) for v in track_t], "deg": [_num(v) for v in track_deg]},
        "action": [_num(v) for v in f.action],
    }


def _scenario_data(s: Scenario) -> dict:
    return {
        "name": s.name,
        "area": list(map(float, s.area)),
        "target": list(map(float, s.target)),
        "wind": list(map(float, s.wind)),
        "zones": [[z.x, z.y, z.radius] for z in s.zones],
    }


def nice_step(raw: float) -> float:
    """The round step (1, 2 or 5 x 10^k) nearest above `raw` > 0, for axis ticks."""
    if not (raw > 0 and math.isfinite(raw)):
        raise ValueError(f"a tick step must be positive, got {raw}")
    e = 10.0 ** math.floor(math.log10(raw))
    f = raw / e
    return e * (1.0 if f < 1.5 else 2.0 if f < 3.0 else 5.0 if f < 7.0 else 10.0)


def tick_label(v: float) -> str:
    """How a tick's value is written: 100, -50, 2.5 (no trailing zeros, no exponent below 1e9)."""
    v = round(float(v), 9)
    return str(int(v)) if v == int(v) and abs(v) < 1e9 else f"{v:g}"


def axis_ticks(lo: float, hi: float, target: int = 6) -> list[tuple[float, str]]:
    """About `target` round ticks (value, label) that lie in [lo, hi]."""
    if not hi > lo:
        return [(float(lo), tick_label(lo))]
    step = nice_step((hi - lo) / target)
    first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    return [(round(k * step, 9), tick_label(k * step)) for k in range(first, last + 1)]


def scale_length(span: float) -> float:
    """The scale bar's length: the largest 1, 2 or 5 x 10^k metres at most a quarter of `span`."""
    q = span / 4.0
    e = 10.0 ** math.floor(math.log10(q))
    return e * max(m for m in (1.0, 2.0, 5.0) if m * e <= q * (1 + 1e-9))


MAP_UNITS = 800.0  # the longer side of the map's plot, in SVG units (the SVG scales to its box)
MAP_MARGINS = {"left": 66.0, "right": 14.0, "top": 14.0, "bottom": 50.0}


def view_layout(flights: Sequence[Flight], scenario: Scenario) -> dict:
    """Everything the script needs to draw the axes: the map's domain (the area and a 4% margin)
    and size in SVG units, the ticks with their labels, the scale bar, the time axis."""
    x0, x1, y0, y1 = map(float, scenario.area)
    pad = 0.04 * max(x1 - x0, y1 - y0)
    dom = [x0 - pad, x1 + pad, y0 - pad, y1 + pad]
    k = MAP_UNITS / max(dom[1] - dom[0], dom[3] - dom[2])
    pw, ph = (dom[1] - dom[0]) * k, (dom[3] - dom[2]) * k
    m = MAP_MARGINS
    t_end = max(float(f.t[-1]) for f in flights)
    z_max = max([float(np.nanmax(f.z)) for f in flights if np.isfinite(f.z).any()] + [1.0])
    scale = scale_length(x1 - x0)
    return {
        "domain": dom,
        "map": {
            "k": k,
            "left": m["left"],
            "top": m["top"],
            "plot_width": pw,
            "plot_height": ph,
            "width": m["left"] + pw + m["right"],
            "height": m["top"] + ph + m["bottom"],
        },
        "x_ticks": axis_ticks(dom[0], dom[1]),
        "y_ticks": axis_ticks(dom[2], dom[3]),
        "scale_m": scale,
        "scale_label": f"{tick_label(scale)} m",
        "t_end": t_end,
        "t_ticks": axis_ticks(0.0, t_end) if t_end > 0 else [(0.0, "0")],
        "heading_ticks": [(v, str(v)) for v in range(0, 361, 90)],
        "heading_label": HEADING_AXIS_LABEL,
        "action_ticks": [(-1.0, "-1"), (0.0, "0"), (1.0, "1")],
        "z_max": z_max,
        "z_ticks": axis_ticks(0.0, z_max, 4),
    }


def _asset(name: str) -> str:
    """A file shipped beside this module (the view's script and style sheet)."""
    return resources.files("parafoil_rl.experiments").joinpath(name).read_text(encoding="utf-8")


def html_fragment(flights: Sequence[Flight], scenario: Scenario, title: str = "", dom_id: str = "replay") -> str:
    """The interactive view as an HTML fragment (a <div> with its style, data and script), embeddable in a page."""
    if not flights:
        raise ValueError("nothing to show: no flights")
    if not dom_id.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"dom_id must be letters, digits, - or _, got {dom_id!r}")
    view = view_layout(flights, scenario)
    data = {
        "scenario": _scenario_data(scenario),
        "flights": [_flight_data(f, i) for i, f in enumerate(flights)],
        "view": view,
    }
    payload = json.dumps(data, allow_nan=False).replace("</", "<\\/")
    aspect = view["map"]["width"] / view["map"]["height"]
    e = html.escape
    return "\n".join(
        [
            f"<div class='replay' id='{dom_id}'>",
            f"<style>{_asset('flight_view.css')}</style>",
            f"<p class='replay-title'>{e(title)}</p>" if title else "",
            "<div class='replay-body'>",
            f"<div class='replay-map-box' style='--replay-aspect:{aspect:.4f}'></div>",
            "<div class='replay-side'>",
            "<div class='replay-legend'></div>",
            "<div class='replay-controls'><button type='button' class='replay-play'>play</button>"
            "<label>time step <input type='range' class='replay-slider' min='0' max='0' value='0' step='1'></label>"
            "<output class='replay-step'></output></div>",
            "<pre class='replay-values'></pre>",
            "<div class='replay-plots'><div class='replay-heading'></div><div class='replay-action'></div>"
            "<div class='replay-altitude'></div></div>",
            "<pre class='replay-tip'>hover over a path for the values at that step (click: move the slider there)</pre>",
            "</div>",
            "</div>",
            f"<script type='application/json' class='replay-data'>{payload}</script>",
            f"<script>{_asset('flight_view.js').replace('__ROOT_ID__', json.dumps(dom_id))}</script>",
            "</div>",
        ]
    )


def html_page(flights: Sequence[Flight], scenario: Scenario, title: str = "") -> str:
    """A complete, self-contained HTML document with the interactive view, as wide as the window."""
    e = html.escape
    return (
        "<!doctype html><html><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{e(title or scenario.name)}</title>"
        "<style>body{font-family:sans-serif;margin:0.6rem 1rem}h1{font-size:1.25rem;margin:0 0 0.2rem}"
        "p.replay-note{margin:0 0 0.5rem;font-size:90%;color:#444}</style>"
        "</head><body>"
        f"<h1>{e(title or scenario.name)}</h1>"
        "<p class='replay-note'>Positions in m (x east, y north); headings in degrees, counter-clockwise from +x "
        "(east); action: the normalised turn command.</p>"
        f"{html_fragment(flights, scenario, dom_id='replay')}"
        "</body></html>\n"
    )


def write_html(flights: Sequence[Flight], scenario: Scenario, out: str | Path, title: str = "") -> Path:
    """Write `html_page(...)` to `out`, atomically."""
    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--html {out}: the file must end in .html")
    text = html_page(flights, scenario, title)
    out.parent.mkdir(parents=True, exist_ok=True)
    files.atomic_write(out, text)
    return out
