"""Flight replays: an animation (GIF, or MP4 where ffmpeg exists) and an interactive HTML view.

- `animate(flights, scenario, out)`: one frame per decision. The top view shows the path so
  far and the canopy's heading (an arrow at the vehicle), the title the time and altitude,
  and a lower panel the control input. Drawn with matplotlib's object API (a `Figure` on its
  own Agg canvas) and written by `matplotlib.animation.PillowWriter` (.gif) or `FFMpegWriter`
  (.mp4).
- `html_fragment(flights, scenario)` / `html_page(...)`: a self-contained view (inline SVG and
  about a hundred lines of plain JavaScript, no CDN, works offline). It shows the area, the
  zones, the target, the wind arrow and every flight's path, with a time slider that moves
  one marker per flight and a readout of the values at that step (t, x, y, z, heading, action).
  Hovering a point of a path shows that step's values. `plan --html` writes the page, and the
  demo report embeds one fragment per scenario.

Headings are radians in `Flight` and degrees (counter-clockwise from +x) in everything shown.
"""

from __future__ import annotations

import html
import json
import math
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from parafoil_rl import files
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


def animate(flights: Sequence[Flight], scenario: Scenario, out: str | Path, fps: int = 10, dpi: int = 80) -> Path:
    """Write the animation of `flights` (one frame per decision step) to `out` (.gif or .mp4), atomically."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from parafoil_rl.sim.render import draw_scenario

    out = check_animation_path(out)
    if not flights:
        raise ValueError("nothing to animate: no flights")
    fig = Figure(figsize=(5.6, 7.0))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 1, height_ratios=(3.2, 1.0), hspace=0.3)
    ax, ax_u = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    draw_scenario(ax, scenario)
    n_frames = max(len(f.t) for f in flights)
    t_end = max(float(f.t[-1]) for f in flights)
    ax_u.set_xlim(0, max(t_end, 1.0))
    ax_u.set_ylim(-1.1, 1.1)
    ax_u.set_xlabel("t (s)")
    ax_u.set_ylabel("control a")
    ax_u.axhline(0, color="0.8", lw=0.8)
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
        artists.append((f, path, dot, head, u_line))
    if any(f.label for f in flights):
        ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    cursor = ax_u.axvline(0, color="k", lw=0.8)
    title = ax.set_title("")

    def draw(k):
        texts = []
        for f, path, dot, head, u_line in artists:
            j = min(k, len(f.t) - 1)
            path.set_data(f.x[: j + 1], f.y[: j + 1])
            dot.set_data([f.x[j]], [f.y[j]])
            hx, hy = f.x[j] + arrow_len * math.cos(f.heading[j]), f.y[j] + arrow_len * math.sin(f.heading[j])
            head.set_position((f.x[j], f.y[j]))  # the arrow's tail at the vehicle, its head along the heading
            head.xy = (hx, hy)
            a = np.asarray(f.action[: j + 1], float)
            u_line.set_data(f.t[: j + 1], np.where(np.isfinite(a), a, np.nan))
            texts.append(f"z {f.z[j]:.0f} m")
        t = min(float(flights[0].t[min(k, len(flights[0].t) - 1)]), t_end)
        cursor.set_xdata([t, t])
        title.set_text(f"{scenario.name}  t = {t:5.1f} s  " + ", ".join(texts))
        return []

    anim = FuncAnimation(fig, draw, frames=n_frames, interval=1000 / fps, blit=False)
    writer = PillowWriter(fps=fps) if out.suffix.lower() == ".gif" else FFMpegWriter(fps=fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    with files.atomic_output(out) as tmp:
        anim.save(str(tmp), writer=writer, dpi=dpi)
    return out


def _flight_data(f: Flight, i: int) -> dict:
    def num(v):
        v = float(v)
        return round(v, 3) if math.isfinite(v) else None

    return {
        "label": f.label or f"flight {i + 1}",
        "color": COLORS[i % len(COLORS)],
        "outcome": f.outcome,
        "landing_error": num(f.landing_error),
        "t": [num(v) for v in f.t],
        "x": [num(v) for v in f.x],
        "y": [num(v) for v in f.y],
        "z": [num(v) for v in f.z],
        "heading_deg": [num(v) for v in np.degrees(f.heading) % 360.0],
        "action": [num(v) for v in f.action],
    }


def _scenario_data(s: Scenario) -> dict:
    return {
        "name": s.name,
        "area": list(map(float, s.area)),
        "target": list(map(float, s.target)),
        "wind": list(map(float, s.wind)),
        "zones": [[z.x, z.y, z.radius] for z in s.zones],
    }


_SCRIPT = r"""
(function () {
  var root = document.getElementById(ROOT_ID);
  var data = JSON.parse(root.querySelector("script.replay-data").textContent);
  var s = data.scenario, fl = data.flights, NS = "http://www.w3.org/2000/svg";
  var W = 460, pad = 20, ax = s.area, span = Math.max(ax[1] - ax[0], ax[3] - ax[2]);
  var k = (W - 2 * pad) / span;
  function px(x) { return pad + (x - ax[0]) * k; }
  function py(y) { return W - pad - (y - ax[2]) * k; }
  function el(name, attrs, parent) {
    var e = document.createElementNS(NS, name);
    for (var a in attrs) e.setAttribute(a, attrs[a]);
    (parent || svg).appendChild(e);
    return e;
  }
  var svg = el("svg", {width: W, height: W, viewBox: "0 0 " + W + " " + W, "class": "replay-map"}, root.querySelector(".replay-plot"));
  el("rect", {x: px(ax[0]), y: py(ax[3]), width: (ax[1] - ax[0]) * k, height: (ax[3] - ax[2]) * k, fill: "none", stroke: "black"});
  s.zones.forEach(function (z) {
    el("circle", {cx: px(z[0]), cy: py(z[1]), r: z[2] * k, fill: "#f4b6b6", stroke: "#b22222", "class": "zone"});
  });
  el("circle", {cx: px(s.target[0]), cy: py(s.target[1]), r: 10 * k, fill: "none", stroke: "goldenrod", "stroke-dasharray": "2,2"});
  el("circle", {cx: px(s.target[0]), cy: py(s.target[1]), r: 4, fill: "gold", stroke: "black", "class": "target"});
  var wn = Math.hypot(s.wind[0], s.wind[1]);
  if (wn > 0) {
    var L = 40, x0 = W - pad - 50, y0 = pad + 30, ux = s.wind[0] / wn, uy = -s.wind[1] / wn;
    el("line", {x1: x0 - ux * L / 2, y1: y0 - uy * L / 2, x2: x0 + ux * L / 2, y2: y0 + uy * L / 2,
                stroke: "steelblue", "stroke-width": 3, "marker-end": "url(#" + ROOT_ID + "-arrow)", "class": "wind"});
    var t = el("text", {x: x0 - 30, y: y0 + 30, "font-size": 11, fill: "steelblue"});
    t.textContent = "wind (" + s.wind[0] + ", " + s.wind[1] + ") m/s";
  }
  var defs = el("defs", {});
  var mk = el("marker", {id: ROOT_ID + "-arrow", markerWidth: 6, markerHeight: 6, refX: 3, refY: 3, orient: "auto"}, defs);
  el("path", {d: "M0,0 L6,3 L0,6 z", fill: "steelblue"}, mk);
  var tip = root.querySelector(".replay-tip");
  function row(f, i) {
    function v(a, d) { return a[i] === null ? "-" : a[i].toFixed(d); }
    return f.label + ": t " + v(f.t, 1) + " s, x " + v(f.x, 1) + " m, y " + v(f.y, 1) + " m, z " + v(f.z, 1) +
      " m, heading " + v(f.heading_deg, 1) + " deg, action " + v(f.action, 3);
  }
  var markers = fl.map(function (f) {
    el("polyline", {points: f.x.map(function (x, i) { return px(x) + "," + py(f.y[i]); }).join(" "),
                    fill: "none", stroke: f.color, "stroke-width": 1.5, "class": "path"});
    f.x.forEach(function (x, i) {
      var c = el("circle", {cx: px(x), cy: py(f.y[i]), r: 2.5, fill: f.color, "fill-opacity": 0.01, "class": "step"});
      c.addEventListener("mouseenter", function () { tip.textContent = row(f, i); });
    });
    var m = el("g", {"class": "marker"});
    el("circle", {r: 5, fill: f.color, stroke: "white"}, m);
    el("line", {x1: 0, y1: 0, x2: 16, y2: 0, stroke: f.color, "stroke-width": 2}, m);
    return m;
  });
  var n = Math.max.apply(null, fl.map(function (f) { return f.t.length; }));
  var slider = root.querySelector("input.replay-slider");
  slider.max = n - 1;
  var out = root.querySelector(".replay-values");
  function show(step) {
    var lines = [];
    fl.forEach(function (f, j) {
      var i = Math.min(step, f.t.length - 1);
      markers[j].setAttribute("transform", "translate(" + px(f.x[i]) + "," + py(f.y[i]) + ") rotate(" + (-f.heading_deg[i]) + ")");
      markers[j].setAttribute("data-step", i);
      lines.push(row(f, i) + (i === f.t.length - 1 ? "  [" + f.outcome + (f.landing_error !== null ? ", error " + f.landing_error.toFixed(1) + " m" : "") + "]" : ""));
    });
    out.textContent = lines.join("\n");
  }
  slider.addEventListener("input", function () { show(parseInt(slider.value, 10)); });
  show(0);
})();
"""


def html_fragment(flights: Sequence[Flight], scenario: Scenario, title: str = "", dom_id: str = "replay") -> str:
    """The interactive view as an HTML fragment (a <div> with its data and script), embeddable in a page."""
    if not flights:
        raise ValueError("nothing to show: no flights")
    if not dom_id.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"dom_id must be letters, digits, - or _, got {dom_id!r}")
    data = {"scenario": _scenario_data(scenario), "flights": [_flight_data(f, i) for i, f in enumerate(flights)]}
    payload = json.dumps(data, allow_nan=False).replace("</", "<\\/")
    e = html.escape
    return "\n".join(
        [
            f"<div class='replay' id='{dom_id}'>",
            f"<p class='replay-title'>{e(title)}</p>" if title else "",
            "<div class='replay-plot'></div>",
            "<label>time step <input type='range' class='replay-slider' min='0' max='0' value='0' step='1' "
            "style='width:420px'></label>",
            "<pre class='replay-values'></pre>",
            "<pre class='replay-tip'>hover over a path for the values at that step</pre>",
            f"<script type='application/json' class='replay-data'>{payload}</script>",
            f"<script>{_SCRIPT.replace('ROOT_ID', json.dumps(dom_id))}</script>",
            "</div>",
        ]
    )


def html_page(flights: Sequence[Flight], scenario: Scenario, title: str = "") -> str:
    """A complete, self-contained HTML document with the interactive view."""
    e = html.escape
    return (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>{e(title or scenario.name)}</title>"
        "<style>body{font-family:sans-serif;margin:1em}pre{font-size:85%;background:#f6f6f6;padding:0.4em}</style>"
        "</head><body>"
        f"<h1>{e(title or scenario.name)}</h1>"
        "<p>Headings in degrees, counter-clockwise from +x; positions in m; action: the normalised turn command.</p>"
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
