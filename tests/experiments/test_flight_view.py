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


def _flight(n=12, label="test", x0=100.0):
    t = np.arange(n + 1, dtype=float)
    heading = np.linspace(0.0, math.pi, n + 1)
    x, y = x0 + 7.5 * np.cumsum(np.cos(heading)), 300.0 + 7.5 * np.cumsum(np.sin(heading))
    action = np.append(np.linspace(-1, 1, n), np.nan)
    return Flight(t, x, y, 500 - 3.7 * t, heading, action, "landed", (x[-1], y[-1]), 42.0, label=label)


@pytest.mark.slow
def test_animation_has_one_frame_per_step(tmp_path):
    from PIL import Image

    out = replay.animate([_flight(12), _flight(8, "short", 200.0)], load_scenario("env2"), tmp_path / "a.gif", dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 13
        im.seek(0)
        first = np.asarray(im.convert("RGB")).copy()
        im.seek(12)
        last = np.asarray(im.convert("RGB"))
    assert first.shape == last.shape and np.abs(first.astype(int) - last.astype(int)).sum() > 0
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]  # no temporary left
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        replay.check_animation_path(tmp_path / "a.avi")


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
  var r = {errors: window.__errors, before: before, after: m.getAttribute("transform"), step: m.getAttribute("data-step"),
           max: slider.max, zones: root.querySelectorAll("circle.zone").length, wind: root.querySelectorAll(".wind").length,
           steps: root.querySelectorAll("circle.step").length, text0: text0, text7: root.querySelector(".replay-values").textContent};
  var pre = document.createElement("pre"); pre.id = "probe-result"; pre.textContent = JSON.stringify(r); document.body.appendChild(pre);
})();
</script>"""


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (CI installs Debian's chromium)")
def test_html_view_in_headless_chromium(tmp_path):
    f = _flight(12)
    page = replay.html_page([f], load_scenario("env2"), "browser test")
    page = page.replace("<head>", "<head>" + PROBE, 1).replace("</body>", CHECK + "</body>", 1)
    path = tmp_path / "view.html"
    path.write_text(page, encoding="utf-8")
    proc = subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--user-data-dir=" + str(tmp_path / "profile"),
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
