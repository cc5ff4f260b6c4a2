"""Flight replays: the animation, and the interactive HTML view in a real headless browser."""

import json
import math
import re
import shutil
import subprocess

import numpy as np
import pytest

from parafoil_rl.app.cli import main as cli_main
from parafoil_rl.experiments import flight_view as replay
from parafoil_rl.experiments.paper_cases import Flight
from parafoil_rl.sim.scenario import load_scenario


def _flight(n=12, label="test", x0=100.0, heading=None):
    t = np.arange(n + 1, dtype=float)
    heading = np.linspace(0.0, math.pi, n + 1) if heading is None else heading
    x, y = x0 + 7.5 * np.cumsum(np.cos(heading)), 300.0 + 7.5 * np.cumsum(np.sin(heading))
    action = np.append(np.linspace(-1, 1, n), np.nan)
    return Flight(t, x, y, 500 - 3.7 * t, heading, action, "landed", (x[-1], y[-1]), 42.0, label=label)


@pytest.mark.slow
def test_animation_has_one_frame_per_step(tmp_path):
    from PIL import Image

    flights = [_wrapping_flight(6), _flight(4, "short", 200.0)]  # few frames: each draws three panels
    out = replay.animate(flights, load_scenario("env2"), tmp_path / "a.gif", dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 7
        im.seek(0)
        first = np.asarray(im.convert("RGB")).copy()
        im.seek(6)
        last = np.asarray(im.convert("RGB"))
    assert first.shape == last.shape and np.abs(first.astype(int) - last.astype(int)).sum() > 0
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]  # no temporary left
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        replay.check_animation_path(tmp_path / "a.avi")


def _wrapping_flight(n=40):
    """A left turn from 303 deg through 0/360 (east) to 143 deg: the heading wraps once."""
    return _flight(n, "wraps", 150.0, np.linspace(-1.0, 2.5, n + 1) % (2 * math.pi))


def _longest_segment(t, deg):
    """The largest |change| between two consecutive drawn points (a NaN or None ends a line)."""
    deg = np.array([np.nan if v is None else v for v in deg], float)
    steps = np.abs(np.diff(deg))
    return float(np.nanmax(steps)), int(np.isnan(deg).sum())


def test_heading_plots_break_at_the_wrap_instead_of_crossing_the_plot():
    from matplotlib.figure import Figure

    from parafoil_rl.experiments import plots
    from parafoil_rl.experiments.headings import HEADING_AXIS_LABEL, heading_track

    f = _wrapping_flight()
    raw = np.degrees(f.heading) % 360.0
    assert np.abs(np.diff(raw)).max() > 300  # the flight does cross 0/360
    t, deg = heading_track(f.t, f.heading)
    assert np.all(np.diff(t) > 0) and np.nanmin(deg) >= 0 and np.nanmax(deg) < 360
    assert _longest_segment(t, deg) == (pytest.approx(5.0, abs=0.1), 1)  # one break, 5 deg steps elsewhere
    # the HTML view plots the same track
    page = replay.html_page([f], load_scenario("env2"))
    data = json.loads(re.search(r"class='replay-data'>(.*?)</script>", page, re.S).group(1))
    track = data["flights"][0]["heading_plot"]
    assert _longest_segment(track["t"], track["deg"])[0] < 180 and track["deg"].count(None) == 1
    assert data["view"]["heading_label"] == HEADING_AXIS_LABEL and "wrap" in HEADING_AXIS_LABEL
    # and so does the case figure's panel (d)
    ax = Figure().add_subplot(1, 1, 1)
    plots._draw_heading(ax, [f, _flight()], ["a", "b"])
    for line in ax.lines:
        assert _longest_segment(line.get_xdata(), line.get_ydata())[0] < 180
    assert ax.get_ylabel() == HEADING_AXIS_LABEL


def test_axis_ticks_and_scale_bar_are_round_metres():
    assert replay.axis_ticks(-20, 520) == [(float(v), str(v)) for v in range(0, 501, 100)]
    assert [lab for _, lab in replay.axis_ticks(-40, 1040)] == ["0", "200", "400", "600", "800", "1000"]
    assert [lab for _, lab in replay.axis_ticks(0, 3)] == ["0", "0.5", "1", "1.5", "2", "2.5", "3"]
    assert replay.scale_length(500) == 100 and replay.scale_length(1000) == 200 and replay.scale_length(30) == 5
    view = replay.view_layout([_flight()], load_scenario("env2"))
    assert view["scale_label"] == "100 m" and view["map"]["plot_width"] == pytest.approx(800)


def test_plan_refuses_bad_replay_paths_before_flying(tmp_path, capsys):
    base = ["plan", "--scenario", "env1", "--start", "150", "150", "--out", str(tmp_path / "o")]
    assert cli_main(base + ["--animate", str(tmp_path / "x.avi")]) == 2
    assert cli_main(base + ["--html", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert ".gif or .mp4" in err and "must end in .html" in err and not (tmp_path / "o").exists()


def test_html_view_is_self_contained():
    page = replay.html_page([_flight()], load_scenario("env2"), "t")
    assert "http://" not in page.replace("http://www.w3.org/2000/svg", "") and "https://" not in page
    assert "<script src" not in page
    data = json.loads(re.search(r"class='replay-data'>(.*?)</script>", page, re.S).group(1))
    assert data["scenario"]["wind"] == [-2.0, -1.0] and len(data["flights"][0]["t"]) == 13


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")

PROBE = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message)); });
var _ce = console.error; console.error = function () { window.__errors.push([].join.call(arguments, " ")); _ce.apply(console, arguments); };
</script>"""
CHECK = """<script>
(function () {
  var root = document.getElementById("replay"), slider = root.querySelector("input.replay-slider");
  var m = root.querySelector("g.marker"), before = m.getAttribute("transform"), text0 = root.querySelector(".replay-values").textContent;
  slider.value = 7; slider.dispatchEvent(new Event("input"));
  function texts(sel) { return [].map.call(root.querySelectorAll(sel), function (e) { return e.textContent; }); }
  function box(sel) { var b = root.querySelector(sel).getBoundingClientRect(); return [b.left, b.top, b.width, b.height]; }
  var r = {errors: window.__errors, before: before, after: m.getAttribute("transform"), step: m.getAttribute("data-step"),
           max: slider.max, zones: root.querySelectorAll("circle.zone").length, wind: root.querySelectorAll(".wind").length,
           steps: root.querySelectorAll("circle.step").length, text0: text0, text7: root.querySelector(".replay-values").textContent,
           x_ticks: texts("text.tick-x"), y_ticks: texts("text.tick-y"), scale: texts(".scale-bar text"), north: texts(".north text"),
           heading_lines: root.querySelectorAll(".replay-heading-plot polyline.series").length,
           map: box("svg.replay-map"), side: box(".replay-side"), window: [window.innerWidth, window.innerHeight]};
  var pre = document.createElement("pre"); pre.id = "probe-result"; pre.textContent = JSON.stringify(r); document.body.appendChild(pre);
})();
</script>"""


def _ink(png):
    """(fraction of the width that the drawn pixels span, blank fraction of the bottom half, of the right half,
    fraction of the picture that is the map's area fill): 'blank' is the white page background."""
    from PIL import Image

    with Image.open(png) as im:
        rgb = np.asarray(im.convert("RGB")).astype(int)
    h, w, _ = rgb.shape
    ink = (np.abs(rgb - 255) > 8).any(axis=2)
    cols = np.flatnonzero(ink.any(axis=0))
    area_fill = (np.abs(rgb - (0xF4, 0xF8, 0xEE)) <= 2).all(axis=2)
    return (cols[-1] - cols[0] + 1) / w, 1 - ink[h // 2 :].mean(), 1 - ink[:, w // 2 :].mean(), area_fill.mean()


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (CI installs Debian's chromium)")
def test_html_view_in_headless_chromium(tmp_path):
    """The page runs without errors, the slider moves the marker, and at a 1280x900 window the map
    with its axes fills the width beside the side panel, all on the screen, with no blank half."""
    f, scenario = _flight(12), load_scenario("env2")
    page = replay.html_page([f], scenario, "browser test")
    page = page.replace("<head>", "<head>" + PROBE, 1).replace("</body>", CHECK + "</body>", 1)
    path, shot = tmp_path / "view.html", tmp_path / "view.png"
    path.write_text(page, encoding="utf-8")
    proc = subprocess.run(
        [
            CHROMIUM,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1280,900",
            "--user-data-dir=" + str(tmp_path / "profile"),
            "--screenshot=" + str(shot),
            "--dump-dom",
            path.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    m = re.search(r'<pre id="probe-result">(.*?)</pre>', proc.stdout, re.S)
    assert m, f"the page did not run its script: {proc.stderr[-2000:]}"
    import html as html_mod

    r = json.loads(html_mod.unescape(m.group(1)))
    assert r["errors"] == []
    assert r["zones"] == 3 and r["wind"] == 1 and r["steps"] == 13 and r["max"] == "12"
    assert r["before"] != r["after"] and r["step"] == "7"  # the slider moved the marker
    assert "t 0.0 s" in r["text0"] and "t 7.0 s" in r["text7"] and f"x {f.x[7]:.1f} m" in r["text7"]
    # the axes: JS drew the tick labels that Python computed, in metres, with a scale bar and a north arrow
    assert r["x_ticks"] == r["y_ticks"] == ["0", "100", "200", "300", "400", "500"]
    assert r["scale"] == ["scale 100 m"] and r["north"] == ["N"] and r["heading_lines"] == 1
    # the layout: the map is as tall as the window allows, the side panel beside it takes the rest
    (mx, my, mw, mh), (sx, _, sw, _), (ww, wh) = r["map"], r["side"], r["window"]
    assert ww == 1280 and my + mh <= wh and mh > 0.8 * wh and mw > 0.5 * ww
    assert sx >= mx + mw and (sx + sw - mx) > 0.95 * ww
    span, bottom_blank, right_blank, area = _ink(shot)
    assert span >= 0.8 and bottom_blank < 0.95 and right_blank < 0.95 and area > 0.25, (
        span,
        bottom_blank,
        right_blank,
        area,
    )
