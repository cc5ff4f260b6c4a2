// The replay's script (flight_view.py inlines it once per view, with the view's element id as the
// argument). Plain JavaScript and SVG, no library, nothing fetched: the page works offline.
// Every number of the layout (the map's size in SVG units, the scale, the ticks and their labels)
// comes from Python in the view's JSON; this script only draws them. The SVGs have a viewBox and
// CSS width 100%, so they scale with the page and keep their aspect ratio.
(function (rootId) {
  "use strict";
  var NS = "http://www.w3.org/2000/svg";
  var root = document.getElementById(rootId);
  var data = JSON.parse(root.querySelector("script.replay-data").textContent);
  var s = data.scenario, fl = data.flights, view = data.view, g = view.map, dom = view.domain;

  function px(x) { return g.left + (x - dom[0]) * g.k; }
  function py(y) { return g.top + (dom[3] - y) * g.k; }
  function el(name, attrs, parent, text) {
    var e = document.createElementNS(NS, name);
    for (var a in attrs) e.setAttribute(a, attrs[a]);
    if (text !== undefined) e.textContent = text;
    parent.appendChild(e);
    return e;
  }
  function fmt(a, i, d) { return a[i] === null || a[i] === undefined ? "-" : a[i].toFixed(d); }
  function arrowMarker(defs, id, color) {
    var mk = el("marker", {id: id, markerWidth: 6, markerHeight: 6, refX: 3, refY: 3, orient: "auto"}, defs);
    el("path", {d: "M0,0 L6,3 L0,6 z", fill: color}, mk);
    return "url(#" + id + ")";
  }

  // ---- the map: axes, scale bar, north arrow, the scenario, the flights
  var svg = el("svg", {viewBox: "0 0 " + g.width + " " + g.height, "class": "replay-map", role: "img",
                       "aria-label": "map of " + s.name + ", x and y in metres"}, root.querySelector(".replay-map-box"));
  var defs = el("defs", {}, svg);
  var windHead = arrowMarker(defs, rootId + "-wind", "steelblue"), northHead = arrowMarker(defs, rootId + "-north", "#222");
  var left = g.left, right = g.left + g.plot_width, top = g.top, bottom = g.top + g.plot_height;

  function drawAxes() {
    el("rect", {x: left, y: top, width: g.plot_width, height: g.plot_height, fill: "#eef1f4"}, svg);
    el("rect", {x: px(s.area[0]), y: py(s.area[3]), width: (s.area[1] - s.area[0]) * g.k,
                height: (s.area[3] - s.area[2]) * g.k, fill: "#f4f8ee", stroke: "none", "class": "area"}, svg);
    view.x_ticks.forEach(function (t) {
      var x = px(t[0]);
      el("line", {x1: x, y1: top, x2: x, y2: bottom, "class": "grid"}, svg);
      el("line", {x1: x, y1: bottom, x2: x, y2: bottom + 6, stroke: "#333"}, svg);
      el("text", {x: x, y: bottom + 21, "text-anchor": "middle", "class": "tick tick-x"}, svg, t[1]);
    });
    view.y_ticks.forEach(function (t) {
      var y = py(t[0]);
      el("line", {x1: left, y1: y, x2: right, y2: y, "class": "grid"}, svg);
      el("line", {x1: left - 6, y1: y, x2: left, y2: y, stroke: "#333"}, svg);
      el("text", {x: left - 9, y: y + 4.5, "text-anchor": "end", "class": "tick tick-y"}, svg, t[1]);
    });
    el("rect", {x: left, y: top, width: g.plot_width, height: g.plot_height, fill: "none", stroke: "#555"}, svg);
    el("rect", {x: px(s.area[0]), y: py(s.area[3]), width: (s.area[1] - s.area[0]) * g.k,
                height: (s.area[3] - s.area[2]) * g.k, fill: "none", stroke: "black", "stroke-width": 1.5}, svg);
    el("text", {x: (left + right) / 2, y: g.height - 8, "text-anchor": "middle", "class": "axis-title"}, svg, "x (m, east)");
    el("text", {x: 16, y: (top + bottom) / 2, "text-anchor": "middle", "class": "axis-title",
                transform: "rotate(-90 16 " + (top + bottom) / 2 + ")"}, svg, "y (m, north)");
  }

  function drawScaleAndNorth() {  // the scale bar under the map, right of the x axis' title; north up
    var L = view.scale_m * g.k, x1 = right, x0 = right - L, y0 = g.height - 12;
    var bar = el("g", {"class": "scale-bar"}, svg);
    el("path", {d: "M" + x0 + "," + (y0 - 7) + " V" + y0 + " H" + x1 + " V" + (y0 - 7), fill: "none",
                stroke: "#111", "stroke-width": 2.5}, bar);
    el("text", {x: x0 - 8, y: y0 + 1, "text-anchor": "end", "class": "tick"}, bar, "scale " + view.scale_label);
    var n = el("g", {"class": "north", transform: "translate(" + (left + 30) + "," + (top + 32) + ")"}, svg);
    el("circle", {cx: 0, cy: 0, r: 24, fill: "white", "fill-opacity": 0.85, stroke: "#999"}, n);
    el("path", {d: "M0,-6 L8,14 L0,9 L-8,14 z", fill: "#222"}, n);
    el("text", {x: 0, y: -9, "text-anchor": "middle", "class": "axis-title", "font-weight": "bold"}, n, "N");
  }

  function drawScenario() {
    s.zones.forEach(function (z) {
      el("circle", {cx: px(z[0]), cy: py(z[1]), r: z[2] * g.k, fill: "#f4b6b6", stroke: "#b22222", "class": "zone"}, svg);
    });
    el("circle", {cx: px(s.target[0]), cy: py(s.target[1]), r: 10 * g.k, fill: "none", stroke: "goldenrod",
                  "stroke-dasharray": "3,3"}, svg);
    el("circle", {cx: px(s.target[0]), cy: py(s.target[1]), r: 5, fill: "gold", stroke: "black", "class": "target"}, svg);
    var wn = Math.hypot(s.wind[0], s.wind[1]);
    if (wn > 0) {
      var L = 44, x0 = right - 70, y0 = top + 34, ux = s.wind[0] / wn, uy = -s.wind[1] / wn;
      el("rect", {x: x0 - 62, y: y0 - 30, width: 124, height: 76, fill: "white", "fill-opacity": 0.7}, svg);
      el("line", {x1: x0 - ux * L / 2, y1: y0 - uy * L / 2, x2: x0 + ux * L / 2, y2: y0 + uy * L / 2,
                  stroke: "steelblue", "stroke-width": 3, "marker-end": windHead, "class": "wind"}, svg);
      el("text", {x: x0, y: y0 + 40, "text-anchor": "middle", "class": "tick", fill: "steelblue"}, svg,
         "wind (" + s.wind[0] + ", " + s.wind[1] + ") m/s");
    }
  }

  var tip = root.querySelector(".replay-tip"), slider = root.querySelector("input.replay-slider");
  function row(f, i) {
    return f.label + ": t " + fmt(f.t, i, 1) + " s, x " + fmt(f.x, i, 1) + " m, y " + fmt(f.y, i, 1) + " m, z " +
      fmt(f.z, i, 1) + " m, heading " + fmt(f.heading_deg, i, 1) + " deg, action " + fmt(f.action, i, 3);
  }

  function drawFlight(f) {
    el("polyline", {points: f.x.map(function (x, i) { return px(x) + "," + py(f.y[i]); }).join(" "),
                    fill: "none", stroke: f.color, "stroke-width": 2, "class": "path"}, svg);
    el("circle", {cx: px(f.x[0]), cy: py(f.y[0]), r: 4.5, fill: "white", stroke: f.color, "stroke-width": 2, "class": "start"}, svg);
    var ex = px(f.x[f.x.length - 1]), ey = py(f.y[f.y.length - 1]);
    el("path", {d: "M" + (ex - 6) + "," + (ey - 6) + " L" + (ex + 6) + "," + (ey + 6) + " M" + (ex - 6) + "," + (ey + 6) +
                " L" + (ex + 6) + "," + (ey - 6), stroke: f.outcome === "landed" ? f.color : "black", "stroke-width": 2.5,
                "class": "end"}, svg);
    f.x.forEach(function (x, i) {
      var c = el("circle", {cx: px(x), cy: py(f.y[i]), r: 4, fill: f.color, "fill-opacity": 0.01, "class": "step"}, svg);
      c.addEventListener("mouseenter", function () { tip.textContent = row(f, i); });
      c.addEventListener("click", function () { slider.value = i; show(i); });
    });
  }

  // ---- the time plots beside the map: heading and action against time, with the slider's time as a cursor
  function timePlot(box, opts) {
    var W = 400, H = opts.height, L = 52, R = 10, T = 26, B = 34, w = W - L - R, h = H - T - B;
    var ts = view.t_end > 0 ? view.t_end : 1;
    function tx(t) { return L + t / ts * w; }
    function ty(v) { return T + (opts.yMax - v) / (opts.yMax - opts.yMin) * h; }
    var p = el("svg", {viewBox: "0 0 " + W + " " + H, "class": opts.cls}, box);
    el("text", {x: 4, y: 16, "class": "axis-title"}, p, opts.title);
    el("rect", {x: L, y: T, width: w, height: h, fill: "#fbfbfb", stroke: "#555"}, p);
    opts.yTicks.forEach(function (t) {
      el("line", {x1: L, y1: ty(t[0]), x2: L + w, y2: ty(t[0]), "class": "grid"}, p);
      el("text", {x: L - 6, y: ty(t[0]) + 4.5, "text-anchor": "end", "class": "tick"}, p, t[1]);
    });
    view.t_ticks.forEach(function (t) {
      el("line", {x1: tx(t[0]), y1: T + h, x2: tx(t[0]), y2: T + h + 5, stroke: "#333"}, p);
      el("text", {x: tx(t[0]), y: T + h + 19, "text-anchor": "middle", "class": "tick tick-t"}, p, t[1]);
    });
    el("text", {x: L + w, y: H - 2, "text-anchor": "end", "class": "tick"}, p, "t (s)");
    opts.series.forEach(function (sr) {
      var pts = [];
      function flush() {
        if (pts.length > 1) el("polyline", {points: pts.join(" "), fill: "none", stroke: sr.color, "stroke-width": 1.8,
                                            "class": "series"}, p);
        pts = [];
      }
      sr.t.forEach(function (t, i) {
        if (t === null || sr.y[i] === null) flush(); else pts.push(tx(t) + "," + ty(sr.y[i]));
      });
      flush();
    });
    var cursor = el("line", {x1: L, y1: T, x2: L, y2: T + h, stroke: "black", "class": "cursor"}, p);
    return function (t) { cursor.setAttribute("x1", tx(t)); cursor.setAttribute("x2", tx(t)); };
  }

  function actionSteps(f) {  // the action of row i is held over [t_i, t_i+1]
    var t = [], y = [];
    for (var i = 0; i + 1 < f.t.length; i++) {
      if (f.action[i] === null) { t.push(null); y.push(null); continue; }
      t.push(f.t[i], f.t[i + 1]); y.push(f.action[i], f.action[i]);
    }
    return {t: t, y: y, color: f.color};
  }

  drawAxes();
  drawScenario();
  root.querySelector(".replay-legend").innerHTML = "";
  fl.forEach(function (f) {
    var k = document.createElement("span");
    k.className = "replay-key";
    k.innerHTML = "<i></i>";
    k.firstChild.style.background = f.color;
    k.appendChild(document.createTextNode(f.label + " (" + f.outcome +
      (f.landing_error !== null ? ", error " + f.landing_error.toFixed(1) + " m" : "") + ")"));
    root.querySelector(".replay-legend").appendChild(k);
    drawFlight(f);
  });
  drawScaleAndNorth();
  var markers = fl.map(function (f) {
    var m = el("g", {"class": "marker"}, svg);
    el("line", {x1: 0, y1: 0, x2: 26, y2: 0, stroke: f.color, "stroke-width": 3.5}, m);
    el("circle", {r: 7, fill: f.color, stroke: "white", "stroke-width": 2}, m);
    return m;
  });
  var headingCursor = timePlot(root.querySelector(".replay-heading"), {
    height: 180, yMin: 0, yMax: 360, yTicks: view.heading_ticks, title: view.heading_label, cls: "replay-heading-plot",
    series: fl.map(function (f) { return {t: f.heading_plot.t, y: f.heading_plot.deg, color: f.color}; })});
  var actionCursor = timePlot(root.querySelector(".replay-action"), {
    height: 140, yMin: -1.1, yMax: 1.1, yTicks: view.action_ticks, title: "control input a (normalised turn command)",
    cls: "replay-action-plot", series: fl.map(actionSteps)});
  var altitudeCursor = timePlot(root.querySelector(".replay-altitude"), {
    height: 140, yMin: 0, yMax: view.z_max, yTicks: view.z_ticks, title: "altitude z (m)", cls: "replay-altitude-plot",
    series: fl.map(function (f) { return {t: f.t, y: f.z, color: f.color}; })});

  var n = Math.max.apply(null, fl.map(function (f) { return f.t.length; }));
  slider.max = n - 1;
  var out = root.querySelector(".replay-values"), stepOut = root.querySelector(".replay-step");
  function show(step) {
    var lines = [], t = 0;
    fl.forEach(function (f, j) {
      var i = Math.min(step, f.t.length - 1);
      t = Math.max(t, f.t[i]);
      markers[j].setAttribute("transform", "translate(" + px(f.x[i]) + "," + py(f.y[i]) + ") rotate(" + (-f.heading_deg[i]) + ")");
      markers[j].setAttribute("data-step", i);
      lines.push(row(f, i) + (i === f.t.length - 1 ? "  [" + f.outcome + (f.landing_error !== null ? ", error " +
        f.landing_error.toFixed(1) + " m" : "") + "]" : ""));
    });
    out.textContent = lines.join("\n");
    stepOut.textContent = "step " + step + " of " + (n - 1) + ", t " + t.toFixed(1) + " s";
    headingCursor(t);
    actionCursor(t);
    altitudeCursor(t);
  }
  slider.addEventListener("input", function () { stop(); show(parseInt(slider.value, 10)); });

  var play = root.querySelector(".replay-play"), timer = null;
  function stop() { if (timer !== null) { clearInterval(timer); timer = null; play.textContent = "play"; } }
  play.addEventListener("click", function () {
    if (timer !== null) { stop(); return; }
    if (parseInt(slider.value, 10) >= n - 1) slider.value = 0;
    play.textContent = "pause";
    timer = setInterval(function () {
      var k = parseInt(slider.value, 10) + 1;
      if (k > n - 1) { stop(); return; }
      slider.value = k;
      show(k);
    }, 80);
  });
  show(0);
})(__ROOT_ID__);
