/* The kernel-free slider panel of the PPO-CMA book: precomputed didactic runs, redrawn on a canvas.
 *
 * No dependencies and no server: the data are plain <script> files next to this one (data-index.js
 * and data-<method>.js, written by `ppocma-viz panel-data`): the shown method's file first, the
 * others right after the first picture, so the page works from file:// as well as from a web server.
 * Every element with class "ppocma-panel" becomes a panel.
 *
 * What is drawn, per iteration and per kept minibatch step (colours of ppocma_viz.style): the
 * iteration's samples (green A > 0, red A <= 0, open green the mirrored 2 mu - a), the policy's
 * 1-std ellipse and mean (black), the distribution the samples were drawn from (dashed grey, once
 * the update has started), the trail of past sampling means (grey) and the optimum (blue cross).
 */
(function () {
  "use strict";
  var P = window.PPOCMA_PANEL = window.PPOCMA_PANEL || {};
  if (P.player) { return; }  // loaded twice on one page: one player is enough
  var here = document.currentScript ? document.currentScript.src : "";
  P.base = P.base || here.replace(/[^\/]*$/, "");
  P.index = null;
  P.data = {};
  P.panels = [];
  P.errors = [];
  var waiting = {};

  // the colours and names of ppocma_viz/style.py (tests/test_viz_style.py checks they agree)
  var COLORS = {pos: "#2ca02c", neg: "#d62728", mir: "#2ca02c", mean: "#000000", trail: "#7f7f7f",
                contour: "#c7c7c7", old: "#7b3294", opt: "#000000", axis: "#333333"};
  var LABELS = {"pg": "PG", "pg-pos": "PG, positive advantages", "ppo": "PPO", "ppo-cma": "PPO-CMA, no mirroring",
                "ppo-cma-m": "PPO-CMA-m"};
  var KEY_LABELS = {N: "N", H: "H", epsilon: "\u03b5", seed: "seed"};
  var KEY_TIPS = {N: "actions sampled per iteration", H: "iterations of history for the variance network",
                  epsilon: "PPO's clip range", seed: "random seed"};
  var DEFAULTS = {N: 64, H: 5, epsilon: 0.2, seed: 0};

  function loadScript(name, onerror) {
    var s = document.createElement("script");
    s.src = P.base + name;
    s.onerror = function () { onerror("could not load " + s.src); };
    document.head.appendChild(s);
  }

  function whenLoaded(what, file, cb, onerror) {
    if (what === "index" ? P.index : P.data[what]) { cb(); return; }
    if (!waiting[what]) { waiting[what] = []; loadScript(file, function (msg) {
      var w = waiting[what] || []; delete waiting[what];
      w.forEach(function (x) { x[1](msg); });
    }); }
    waiting[what].push([cb, onerror]);
  }

  function done(what) {
    var w = waiting[what] || []; delete waiting[what];
    w.forEach(function (x) { x[0](); });
  }

  function bytesOf(b64) {
    var bin = atob(b64), out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) { out[i] = bin.charCodeAt(i); }
    return out.buffer;
  }

  /* Every method's data file, loaded one after another once the first picture is drawn, so that a
   * later switch of the method finds its runs parsed and base64-decoded instead of waiting for an
   * 850 kB script (the one-off cost that made a first switch the slowest change).  P.prefetched is
   * the performance.now() at which the last file arrived. */
  P.prefetched = 0;
  var prefetching = false;
  function prefetch() {
    if (prefetching) { return; }
    prefetching = true;
    var todo = Object.keys(P.index.methods).filter(function (m) { return !P.data[m]; });
    function next() {
      if (!todo.length) { P.prefetched = performance.now(); return; }
      var m = todo.shift();
      // each file in its own task, so an input event between two files is handled at once
      whenLoaded(m, P.index.methods[m].file, function () { setTimeout(next, 0); },
                 function (msg) { P.errors.push(msg); setTimeout(next, 0); });
    }
    setTimeout(next, 0);
  }

  P.setIndex = function (index) { P.index = index; done("index"); };
  P.add = function (d) {
    P.data[d.method] = {runs: d.runs, i8: new Int8Array(bytesOf(d.int8)), i16: new Int16Array(bytesOf(d.int16))};
    done(d.method);
  };

  function fmt(v) { return String(v); }  // as Python's "%g" for the grid's values
  function runKey(keys, s) { return keys.map(function (k) { return k + "=" + fmt(s[k]); }).join(","); }

  /* One run, decoded: per iteration the samples (x, y pairs, shipped order), n_pos, n_mir, and the
   * kept states' means and stds.  The layout is ppocma_viz.panel_data.extract_run's. */
  function decodeRun(method, key) {
    var info = P.index.methods[method], d = P.data[method], at = d.runs[key];
    if (!at) { return null; }
    var zs = 1 / P.index.z_scale, ss = 1 / P.index.state_scale, nS = info.states.length;
    var a = at[0], b = at[1], its = [];
    for (var t = 0; t < P.index.iterations; t++) {
      var n = d.i16[b], nPos = d.i16[b + 1], nMir = d.i16[b + 2];
      var mean = new Float64Array(2 * nS), std = new Float64Array(2 * nS);
      for (var s = 0; s < nS; s++) {
        var o = b + 3 + 4 * s;
        mean[2 * s] = d.i16[o] * ss; mean[2 * s + 1] = d.i16[o + 1] * ss;
        std[2 * s] = Math.exp(d.i16[o + 2] * ss); std[2 * s + 1] = Math.exp(d.i16[o + 3] * ss);
      }
      b += 3 + 4 * nS;
      var pts = new Float64Array(2 * n), mir = new Float64Array(2 * nMir);
      for (var i = 0; i < n; i++) {
        var zx = d.i8[a + 2 * i] * zs, zy = d.i8[a + 2 * i + 1] * zs;
        pts[2 * i] = mean[0] + zx * std[0]; pts[2 * i + 1] = mean[1] + zy * std[1];
        if (i >= nPos && i < nPos + nMir) {  // mirrored: 2 mu - a about the sampling mean, i.e. -z
          mir[2 * (i - nPos)] = mean[0] - zx * std[0]; mir[2 * (i - nPos) + 1] = mean[1] - zy * std[1];
        }
      }
      a += 2 * n;
      its.push({n: n, nPos: nPos, nMir: nMir, pts: pts, mir: mir, mean: mean, std: std});
    }
    return {its: its, view: viewOf(its, info), views: its.map(function (it) { return viewOf([it], info); })};
  }

  /* Decoded runs, most recently used last: switching back to a setting (or a method) reuses its
   * decoded samples and views instead of decoding them again. */
  var decoded = [], DECODED_MAX = 48;
  function cachedRun(method, key) {
    var id = method + "|" + key;
    for (var i = 0; i < decoded.length; i++) {
      if (decoded[i][0] === id) { var hit = decoded.splice(i, 1)[0]; decoded.push(hit); return hit[1]; }
    }
    var run = decodeRun(method, key);
    if (run) { decoded.push([id, run]); if (decoded.length > DECODED_MAX) { decoded.shift(); } }
    return run;
  }

  /* The run's view: where its samples, means and the optimum are, square, padded, inside the action
   * box (a little wider); fixed for the whole run so scrubbing does not jump. */
  function viewOf(its, info) {
    var x0 = info.optimum[0], x1 = x0, y0 = info.optimum[1], y1 = y0;
    function take(x, y) { if (x < x0) x0 = x; if (x > x1) x1 = x; if (y < y0) y0 = y; if (y > y1) y1 = y; }
    its.forEach(function (it) {
      for (var i = 0; i < it.n; i++) { take(it.pts[2 * i], it.pts[2 * i + 1]); }
      for (var j = 0; j < it.nMir; j++) { take(it.mir[2 * j], it.mir[2 * j + 1]); }
      for (var s = 0; s < it.mean.length / 2; s++) {  // the policy's 1-std box at every kept step
        take(it.mean[2 * s] - it.std[2 * s], it.mean[2 * s + 1] - it.std[2 * s + 1]);
        take(it.mean[2 * s] + it.std[2 * s], it.mean[2 * s + 1] + it.std[2 * s + 1]);
      }
    });
    var lo = info.action_low, hi = info.action_high, m = 0.1;
    x0 = Math.max(x0, lo[0] - m); x1 = Math.min(x1, hi[0] + m); y0 = Math.max(y0, lo[1] - m); y1 = Math.min(y1, hi[1] + m);
    var span = Math.max(x1 - x0, y1 - y0, 0.2) * 1.1, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    return {x0: cx - span / 2, x1: cx + span / 2, y0: cy - span / 2, y1: cy + span / 2};
  }

  function niceStep(span) {
    var raw = span / 5, p = Math.pow(10, Math.floor(Math.log10(raw))), f = raw / p;
    return p * (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10);
  }

  function el(tag, attrs, parent) {
    var e = document.createElement(tag);
    Object.keys(attrs || {}).forEach(function (k) {
      if (k === "text") { e.textContent = attrs[k]; } else if (k === "style") { e.style.cssText = attrs[k]; }
      else { e.setAttribute(k, attrs[k]); }
    });
    if (parent) { parent.appendChild(e); }
    return e;
  }

  var CSS = ".ppocma-panel{font:14px/1.4 system-ui,-apple-system,'Segoe UI',sans-serif;max-width:900px;margin:1em 0;" +
    "border:1px solid #ddd;border-radius:6px;padding:10px}" +
    ".ppocma-panel .pp-row{display:flex;flex-wrap:wrap;gap:14px;align-items:flex-start}" +
    ".ppocma-panel .pp-controls{flex:1 1 250px;min-width:240px}" +
    ".ppocma-panel label{display:flex;align-items:center;gap:6px;margin:3px 0}" +
    ".ppocma-panel label span.pp-name{width:62px;flex:none}" +
    ".ppocma-panel label span.pp-val{width:74px;flex:none;font-variant-numeric:tabular-nums}" +
    ".ppocma-panel input[type=range]{flex:1;min-width:90px}" +
    ".ppocma-panel label.pp-off{color:#aaa}" +
    ".ppocma-panel canvas{border:1px solid #eee;width:454px;height:auto;max-width:100%;flex:none}" +
    ".ppocma-panel .pp-legend{display:flex;flex-wrap:wrap;gap:4px 12px;font-size:12.5px;margin-top:6px}" +
    ".ppocma-panel .pp-legend i{display:inline-block;width:10px;height:10px;border-radius:50%;margin-right:4px;vertical-align:-1px}" +
    ".ppocma-panel .pp-status{font-size:12.5px;margin-top:6px;font-variant-numeric:tabular-nums}" +
    ".ppocma-panel .pp-warn{color:#b35900}" +
    ".ppocma-panel .pp-note{font-size:12px;color:#555;margin-top:6px}";

  function Panel(root) {
    var self = this;
    this.root = root;
    this.method = root.getAttribute("data-method") || "ppo-cma-m";
    if (!P.index.methods[this.method]) { this.method = Object.keys(P.index.methods)[0]; }
    this.setting = {N: DEFAULTS.N, H: DEFAULTS.H, epsilon: DEFAULTS.epsilon, seed: DEFAULTS.seed};
    this.iteration = 1; this.state = 0; this.run = null; this.playing = false;
    this.draws = 0; this.lastDrawMs = 0; this.lastDrawAt = 0;
    root.textContent = "";
    var row = el("div", {"class": "pp-row"}, root);
    var controls = el("div", {"class": "pp-controls"}, row);
    this.canvas = el("canvas", {width: 454, height: 440, "aria-label": "the selected run: samples, policy ellipse, trail of means and optimum"}, row);
    var lab = el("label", {}, controls);
    el("span", {"class": "pp-name", text: "method"}, lab);
    this.select = el("select", {}, lab);
    Object.keys(P.index.methods).forEach(function (m) { el("option", {value: m, text: LABELS[m] || m}, self.select); });
    this.select.value = this.method;
    this.select.addEventListener("change", function () { self.setMethod(self.select.value); });
    this.sliders = {};
    ["N", "H", "epsilon", "seed"].forEach(function (k) {
      var values = P.index.grid[k];
      var l = el("label", {title: KEY_TIPS[k]}, controls);
      el("span", {"class": "pp-name", text: KEY_LABELS[k]}, l);
      var input = el("input", {type: "range", min: 0, max: values.length - 1, step: 1, "aria-label": k}, l);
      var val = el("span", {"class": "pp-val"}, l);
      var i0 = values.indexOf(self.setting[k]);
      input.value = i0 < 0 ? 0 : i0;
      self.setting[k] = values[+input.value];
      input.addEventListener("input", function () { self.setting[k] = values[+input.value]; self.select_run(); });
      self.sliders[k] = {input: input, label: l, value: val, values: values};
    });
    el("hr", {style: "border:0;border-top:1px solid #eee;margin:6px 0"}, controls);
    this.itSlider = this.slider(controls, "iteration", 1, P.index.iterations, function (v) { self.iteration = v; self.draw(); });
    this.stSlider = this.slider(controls, "step", 0, 1, function (v) { self.state = v; self.draw(); });
    var buttons = el("div", {style: "margin:4px 0;display:flex;gap:14px;align-items:center"}, controls);
    this.playButton = el("button", {type: "button", text: "\u25b6 play"}, buttons);
    this.playButton.addEventListener("click", function () { self.togglePlay(); });
    var zl = el("label", {title: "zoom the axes to this iteration's samples, or keep the whole run in view"}, buttons);
    this.zoom = el("input", {type: "checkbox", "aria-label": "zoom"}, zl);
    zl.appendChild(document.createTextNode("zoom to the iteration"));
    this.zoom.addEventListener("change", function () { self.draw(); });
    this.legend = el("div", {"class": "pp-legend"}, controls);
    this.status = el("div", {"class": "pp-status"}, controls);
    this.note = el("div", {"class": "pp-note"}, root);
    this.setMethod(this.method);
  }

  Panel.prototype.slider = function (parent, name, min, max, onInput) {
    var l = el("label", {}, parent);
    el("span", {"class": "pp-name", text: name}, l);
    var input = el("input", {type: "range", min: min, max: max, step: 1, value: min, "aria-label": name}, l);
    var val = el("span", {"class": "pp-val", text: String(min)}, l);
    input.addEventListener("input", function () { val.textContent = input.value; onInput(+input.value); });
    return {input: input, value: val};
  };

  Panel.prototype.setMethod = function (method) {
    var self = this, info = P.index.methods[method];
    this.method = method;
    Object.keys(this.sliders).forEach(function (k) {
      var on = info.keys.indexOf(k) >= 0, s = self.sliders[k];
      s.input.disabled = !on;
      s.label.className = on ? "" : "pp-off";
      s.label.title = on ? KEY_TIPS[k] : (LABELS[method] || method) + " has no " + k;
    });
    var st = this.stSlider;
    st.input.max = info.states.length - 1;
    this.status.textContent = "loading " + info.file + " \u2026";
    whenLoaded(method, info.file, function () { if (self.method === method) { self.select_run(); } },
               function (msg) { self.fail(msg); });
  };

  Panel.prototype.fail = function (msg) {
    P.errors.push(msg);
    this.status.innerHTML = "";
    el("span", {"class": "pp-warn", text: "The panel's data did not load: " + msg +
      ". Rebuild it with `ppocma-viz panel-data --out book/static/panel`."}, this.status);
  };

  Panel.prototype.select_run = function () {
    var self = this, info = P.index.methods[this.method];
    if (!P.data[this.method]) { return; }
    Object.keys(this.sliders).forEach(function (k) {
      var s = self.sliders[k];
      s.value.textContent = info.keys.indexOf(k) >= 0 ? fmt(self.setting[k]) : "\u2013";
    });
    var key = runKey(info.keys, this.setting);
    this.run = cachedRun(this.method, key);
    this.runKey = key;
    if (!this.run) { this.fail("no run " + key + " in " + info.file); return; }
    this.legendFor(info);
    var kb = function (b) { return (b / 1024).toFixed(0) + " kB"; };
    this.note.textContent = "Precomputed with ppocma.run_didactic (the authors' didactic settings, " +
      P.index.iterations + " iterations; K = " + info.K + " minibatch steps per " +
      (Object.keys(info.phase_names).length > 1 ? "phase, the variance phase then the mean phase" : "iteration") +
      "). Minibatch steps are subsampled: every " + P.index.step_stride + "th step and each phase's last step are kept (" +
      info.states.length + " states per iteration). Samples are shipped as int8 z-scores, means and log-stds as int16: " +
      kb(info.bytes) + " of data for " + (LABELS[this.method] || this.method) + ", " + kb(P.index.bytes) + " for the whole panel.";
    this.draw();
  };

  Panel.prototype.legendFor = function (info) {
    var items = [["pos", "A > 0", "filled"], ["neg", "A \u2264 0", "filled"]];
    if (this.method === "ppo-cma-m") { items.push(["mir", "mirrored 2\u03bc \u2212 a", "open"]); }
    items.push(["mean", "policy mean, 1 std", "filled"], ["old", "sampling distribution (dashed)", "ring"],
               ["trail", "trail of past means", "filled"], ["opt", "optimum", "cross"]);
    this.legend.textContent = "";
    var self = this;
    items.forEach(function (it) {
      var s = el("span", {}, self.legend), c = COLORS[it[0]];
      var dot = el("i", {}, s);
      if (it[2] === "filled") { dot.style.background = c; }
      else if (it[2] === "open") { dot.style.border = "1.5px solid " + c; }
      else if (it[2] === "ring") { dot.style.border = "1.5px dashed " + c; }
      else { dot.style.cssText += ";border-radius:0;background:linear-gradient(45deg,transparent 40%," + c + " 40%," + c +
             " 60%,transparent 60%),linear-gradient(-45deg,transparent 40%," + c + " 40%," + c + " 60%,transparent 60%)"; }
      s.appendChild(document.createTextNode(it[1]));
    });
  };

  Panel.prototype.togglePlay = function () {
    var self = this;
    this.playing = !this.playing;
    this.playButton.textContent = this.playing ? "\u275a\u275a pause" : "\u25b6 play";
    if (!this.playing) { return; }
    var nS = P.index.methods[this.method].states.length;
    if (this.iteration === P.index.iterations && this.state === nS - 1) { this.iteration = 1; this.state = 0; }
    var last = 0;
    function tick(t) {
      if (!self.playing) { return; }
      if (t - last > 40) {
        last = t;
        nS = P.index.methods[self.method].states.length;
        if (self.state < nS - 1) { self.state++; }
        else if (self.iteration < P.index.iterations) { self.iteration++; self.state = 0; }
        else { self.togglePlay(); return; }
        self.draw();
      }
      requestAnimationFrame(tick);
    }
    requestAnimationFrame(tick);
  };

  Panel.prototype.draw = function () {
    if (!this.run) { return; }
    var t0 = performance.now();
    var info = P.index.methods[this.method], its = this.run.its;
    var nS = info.states.length;
    this.iteration = Math.min(Math.max(1, this.iteration), its.length);
    var v = this.zoom.checked ? this.run.views[this.iteration - 1] : this.run.view;
    this.state = Math.min(Math.max(0, this.state), nS - 1);
    this.itSlider.input.value = this.iteration; this.itSlider.value.textContent = this.iteration + " / " + its.length;
    this.stSlider.input.value = this.state;
    var it = its[this.iteration - 1], s = this.state;
    var c = this.canvas, dpr = window.devicePixelRatio || 1, W = 454, H = 440;
    if (c.width !== W * dpr) { c.width = W * dpr; c.height = H * dpr; }
    var g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#ffffff"; g.fillRect(0, 0, W, H);
    // a left margin of 58 px holds y tick labels such as "-0.25" beside the rotated axis label
    var L = 58, R = 10, T = 10, B = 34, pw = W - L - R, ph = H - T - B;
    function X(x) { return L + (x - v.x0) / (v.x1 - v.x0) * pw; }
    function Y(y) { return T + (v.y1 - y) / (v.y1 - v.y0) * ph; }
    var pxPerUnit = pw / (v.x1 - v.x0);
    g.save(); g.beginPath(); g.rect(L, T, pw, ph); g.clip();
    // contours of the objective -||a - a*||^2 around the optimum
    g.strokeStyle = COLORS.contour; g.lineWidth = 0.8;
    for (var r = 0.5; r <= 3.01; r += 0.5) { g.beginPath(); g.arc(X(info.optimum[0]), Y(info.optimum[1]), r * pxPerUnit, 0, 2 * Math.PI); g.stroke(); }
    // samples: positive first in the data, then mirrored negatives, then the other negatives
    for (var i = 0; i < it.n; i++) {
      g.fillStyle = i < it.nPos ? COLORS.pos : COLORS.neg;
      g.beginPath(); g.arc(X(it.pts[2 * i]), Y(it.pts[2 * i + 1]), 2.6, 0, 2 * Math.PI); g.fill();
    }
    g.strokeStyle = COLORS.mir; g.lineWidth = 1.1;
    for (var j = 0; j < it.nMir; j++) {
      g.beginPath(); g.arc(X(it.mir[2 * j]), Y(it.mir[2 * j + 1]), 3.4, 0, 2 * Math.PI); g.stroke();
    }
    function ellipse(mx, my, sx, sy) {
      g.beginPath(); g.ellipse(X(mx), Y(my), Math.max(sx * pxPerUnit, 0.5), Math.max(sy * pxPerUnit, 0.5), 0, 0, 2 * Math.PI); g.stroke();
    }
    if (s > 0) {  // the distribution this iteration's samples came from
      g.strokeStyle = COLORS.old; g.lineWidth = 1.2; g.setLineDash([5, 4]);
      ellipse(it.mean[0], it.mean[1], it.std[0], it.std[1]);
      g.setLineDash([]);
    }
    // trail: the sampling means of iterations 1..i, then the current mean
    var trail = [];
    for (var k = 0; k < this.iteration; k++) { trail.push([its[k].mean[0], its[k].mean[1]]); }
    var mx = it.mean[2 * s], my = it.mean[2 * s + 1], sx = it.std[2 * s], sy = it.std[2 * s + 1];
    if (s > 0) { trail.push([mx, my]); }
    g.strokeStyle = COLORS.trail; g.fillStyle = COLORS.trail; g.lineWidth = 1.2;
    g.beginPath();
    trail.forEach(function (p, q) { if (q === 0) { g.moveTo(X(p[0]), Y(p[1])); } else { g.lineTo(X(p[0]), Y(p[1])); } });
    g.stroke();
    trail.slice(0, -1).forEach(function (p) { g.beginPath(); g.arc(X(p[0]), Y(p[1]), 1.8, 0, 2 * Math.PI); g.fill(); });
    // the policy: 1-std ellipse and mean
    g.strokeStyle = COLORS.mean; g.lineWidth = 1.6;
    ellipse(mx, my, sx, sy);
    g.fillStyle = COLORS.mean; g.beginPath(); g.arc(X(mx), Y(my), 3.2, 0, 2 * Math.PI); g.fill();
    // optimum
    g.strokeStyle = COLORS.opt; g.lineWidth = 2.2;
    var ox = X(info.optimum[0]), oy = Y(info.optimum[1]);
    g.beginPath(); g.moveTo(ox - 6, oy - 6); g.lineTo(ox + 6, oy + 6); g.moveTo(ox - 6, oy + 6); g.lineTo(ox + 6, oy - 6); g.stroke();
    g.restore();
    // axes with ticks
    g.strokeStyle = COLORS.axis; g.lineWidth = 1; g.strokeRect(L, T, pw, ph);
    g.fillStyle = COLORS.axis; g.font = "11px system-ui, sans-serif";
    var step = niceStep(v.x1 - v.x0), dec = step < 0.1 ? 2 : step < 1 ? 1 : 0;
    g.textAlign = "center"; g.textBaseline = "top";
    for (var tx = Math.ceil(v.x0 / step) * step; tx <= v.x1 + 1e-9; tx += step) {
      g.beginPath(); g.moveTo(X(tx), T + ph); g.lineTo(X(tx), T + ph + 4); g.stroke();
      g.fillText((Math.abs(tx) < step / 2 ? 0 : tx).toFixed(dec), X(tx), T + ph + 6);
    }
    g.textAlign = "right"; g.textBaseline = "middle";
    for (var ty = Math.ceil(v.y0 / step) * step; ty <= v.y1 + 1e-9; ty += step) {
      g.beginPath(); g.moveTo(L - 4, Y(ty)); g.lineTo(L, Y(ty)); g.stroke();
      g.fillText((Math.abs(ty) < step / 2 ? 0 : ty).toFixed(dec), L - 6, Y(ty));
    }
    g.textAlign = "center"; g.textBaseline = "bottom"; g.fillText("action 1", L + pw / 2, H - 1);
    g.save(); g.translate(11, T + ph / 2); g.rotate(-Math.PI / 2); g.textBaseline = "middle"; g.fillText("action 2", 0, 0); g.restore();
    // status line
    var st = info.states[s], phase = info.phases[s], K = info.K;
    var where = s === 0 ? "before the update" :
      (info.phase_names[String(phase)] === "mean" ? "mean phase, step " + (st - K) + " of " + K :
       info.phase_names[String(phase)] === "variance" ? "variance phase, step " + st + " of " + K :
       "minibatch step " + st + " of " + K);
    this.stSlider.value.textContent = st + " / " + info.states[nS - 1];
    var d = Math.hypot(mx - info.optimum[0], my - info.optimum[1]);
    var text = "iteration " + this.iteration + ", " + where + ": mean (" + mx.toFixed(3) + ", " + my.toFixed(3) +
      "), std (" + sx.toFixed(3) + ", " + sy.toFixed(3) + "), distance to the optimum " + d.toFixed(3) + ".";
    var out = mx < v.x0 || mx > v.x1 || my < v.y0 || my > v.y1;
    var outside = 0;
    for (var q = 0; q < it.n; q++) { var px = it.pts[2 * q], py = it.pts[2 * q + 1]; if (px < v.x0 || px > v.x1 || py < v.y0 || py > v.y1) { outside++; } }
    this.status.textContent = text;
    if (out || outside) {
      el("span", {"class": "pp-warn", text: " " + (out ? "The mean is outside the view. " : "") +
        (outside ? outside + " of " + it.n + " samples are outside the view." : "")}, this.status);
    }
    this.draws++;
    this.lastDrawAt = performance.now();
    this.lastDrawMs = this.lastDrawAt - t0;
    prefetch();
  };

  function mountAll() {
    var roots = document.querySelectorAll(".ppocma-panel");
    if (!roots.length) { return; }
    if (!document.getElementById("ppocma-panel-css")) { el("style", {id: "ppocma-panel-css", text: CSS}, document.head); }
    whenLoaded("index", "data-index.js", function () {
      Array.prototype.forEach.call(roots, function (r) { if (!r.ppocmaPanel) { r.ppocmaPanel = new Panel(r); P.panels.push(r.ppocmaPanel); } });
    }, function (msg) {
      P.errors.push(msg);
      Array.prototype.forEach.call(roots, function (r) {
        r.textContent = "The slider panel's data did not load (" + msg + "). Rebuild it with " +
          "`ppocma-viz panel-data --out book/static/panel`.";
      });
    });
  }

  P.player = {Panel: Panel, decodeRun: decodeRun, cachedRun: cachedRun, mountAll: mountAll};
  if (document.readyState === "loading") { document.addEventListener("DOMContentLoaded", mountAll); } else { mountAll(); }
})();
