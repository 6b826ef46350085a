/* The kernel-free slider panel of the PPO-CMA book: precomputed didactic runs, redrawn on a canvas.
 *
 * No dependencies and no server: the data are plain <script> files next to this one (data-index.js
 * and data-<method>.js, written by `ppocma-viz panel-data`): the shown method's file first, the
 * others right after the first picture, so the page works from file:// as well as from a web server.
 * Every element with class "ppocma-panel" becomes a panel; several on one page share one player and
 * one copy of the data (this script may be included more than once: it runs once).
 *
 * A panel starts from the settings its element names, as data attributes (all optional; a value
 * that is not in the panel's grid is reported in the panel and in PPOCMA_PANEL.errors, and the
 * default is shown instead):
 *   data-method       pg, pg-pos, ppo, ppo-cma or ppo-cma-m (default ppo-cma-m)
 *   data-N            actions per iteration, one of the grid's N (default 64, the didactic setting)
 *   data-H            PPO-CMA's history length, one of the grid's H (default 5)
 *   data-epsilon      PPO's clip range, one of the grid's epsilon (default 0.2)
 *   data-seed         one of the grid's seeds (default 0)
 *   data-iteration    the iteration shown first, 1..iterations or "last" (default 1)
 *   data-step         the kept minibatch step shown first, an index 0.. or "last" (default 0)
 *   data-fixed-scale  "on" (default) or "off": the same axes for every setting and method (the
 *                     teaser's box), so that ellipse sizes compare across N, H and epsilon
 * e.g. <div class="ppocma-panel" data-method="ppo" data-N="64" data-epsilon="0.2"></div>
 *
 * What is drawn, per iteration and per kept minibatch step (colours of ppocma_viz.style): the
 * iteration's samples (green A > 0, red A <= 0, open green the mirrored 2 mu - a), the policy's
 * 1-std ellipse and mean (black), the distribution the samples were drawn from (dashed purple, once
 * the update has started), the trail of past sampling means (grey) and the optimum (black cross).
 * Under the picture, a strip of the run's policy std (dashed) and distance of the mean to the
 * optimum (solid) over the iterations, log scale, in the method's colour, with the shown iteration
 * and step marked.  Play steps whole iterations (the policy after each update); "steps" walks the
 * minibatch steps of the shown iteration.
 *
 * For tests and benchmarks: PPOCMA_PANEL.panels[i] is the i-th panel of the page, with .view (the
 * picture's axes {x0, x1, y0, y1}), .stripView (the strip's {y0, y1}), .draws and .lastDrawMs.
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
  // the method colours of ppocma_viz/style.py (METHOD_COLORS; tests/test_viz_style.py checks them)
  var METHOD_COLORS = {"pg": "#9467bd", "pg-pos": "#8c564b", "ppo": "#ff7f0e", "ppo-cma": "#17becf",
                       "ppo-cma-m": "#1f77b4"};
  // the fixed scale's box on both axes: the teaser's (ppocma_viz.figures.parts.TEASER_LIMITS,
  // checked by tests/test_viz_style.py), widened only if a method's optimum were near its edge
  var FIXED_BOX = [-2.0, 1.0];
  // the strip's log axis in the fixed scale, as the live panel's (ppocma_viz.widgets): 0.001 to 3
  var STRIP_FIXED = [1e-3, 3.0];
  var PLAY_MS = 400;  // per iteration when playing iterations (20 iterations in 8 s)
  var STEP_MS = 40;   // per kept minibatch step when playing the steps of one iteration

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
    return {its: its, view: viewOf(its, info), views: its.map(function (it) { return viewOf([it], info); }),
            series: seriesOf(its, info)};
  }

  /* The strip's curves, as the book's figures draw them (ppocma_viz.figures.variance_series): at
   * x = 0 the initial policy, at x = t the policy after iteration t's update; the policy std is the
   * mean over the two axes.  lo and hi are the run's extremes (a distance of 0 left out). */
  function seriesOf(its, info) {
    var last = info.states.length - 1, n = its.length + 1;
    var std = new Float64Array(n), dist = new Float64Array(n), lo = Infinity, hi = 0;
    function put(q, it, s) {
      std[q] = 0.5 * (it.std[2 * s] + it.std[2 * s + 1]);
      dist[q] = Math.hypot(it.mean[2 * s] - info.optimum[0], it.mean[2 * s + 1] - info.optimum[1]);
      lo = Math.min(lo, std[q], dist[q] > 0 ? dist[q] : Infinity); hi = Math.max(hi, std[q], dist[q]);
    }
    put(0, its[0], 0);
    for (var t = 0; t < its.length; t++) { put(t + 1, its[t], last); }
    return {std: std, dist: dist, lo: lo, hi: hi};
  }

  /* The fixed scale: the teaser's box, the same for every run, so that an ellipse's size on screen is
   * its size in action space whatever N, H, epsilon, the seed or the method. */
  function fixedViewOf(info) {
    var x0 = FIXED_BOX[0], x1 = FIXED_BOX[1], y0 = FIXED_BOX[0], y1 = FIXED_BOX[1], o = info.optimum, m = 0.5;
    x0 = Math.min(x0, o[0] - m); x1 = Math.max(x1, o[0] + m); y0 = Math.min(y0, o[1] - m); y1 = Math.max(y1, o[1] + m);
    var span = Math.max(x1 - x0, y1 - y0), cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    return {x0: cx - span / 2, x1: cx + span / 2, y0: cy - span / 2, y1: cy + span / 2};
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

  // the canvas: the picture (CW x PIC_H), then the strip of std and distance (CW x STRIP_H)
  var CW = 454, PIC_H = 440, STRIP_H = 150, CH = PIC_H + STRIP_H;

  var CSS = ".ppocma-panel{font:14px/1.4 system-ui,-apple-system,'Segoe UI',sans-serif;max-width:900px;margin:1em 0;" +
    "border:1px solid #ddd;border-radius:6px;padding:10px}" +
    ".ppocma-panel .pp-row{display:flex;flex-wrap:wrap;gap:14px;align-items:flex-start}" +
    // side by side down to a book's text column (about 670 px inside the border): the controls at
    // least 200 px, the canvas shrinking from its 454 px to 380 px before it wraps under them
    ".ppocma-panel .pp-controls{flex:1 1 210px;min-width:200px}" +
    ".ppocma-panel label{display:flex;align-items:center;gap:6px;margin:3px 0}" +
    ".ppocma-panel label span.pp-name{width:58px;flex:none}" +
    ".ppocma-panel label span.pp-val{min-width:52px;flex:none;white-space:nowrap;font-variant-numeric:tabular-nums}" +
    ".ppocma-panel select{flex:1 1 auto;min-width:0;max-width:100%}" +
    ".ppocma-panel input[type=range]{flex:1;min-width:60px;width:60px}" +
    ".ppocma-panel label.pp-off{color:#aaa}" +
    ".ppocma-panel canvas{border:1px solid #eee;flex:1 1 380px;min-width:0;max-width:" + CW + "px;height:auto}" +
    ".ppocma-panel .pp-buttons{margin:4px 0;display:flex;flex-wrap:wrap;gap:4px 14px;align-items:center}" +
    ".ppocma-panel .pp-buttons label{margin:0}" +
    ".ppocma-panel .pp-legend{display:flex;flex-wrap:wrap;gap:4px 12px;font-size:12.5px;margin-top:6px}" +
    ".ppocma-panel .pp-legend i{display:inline-block;width:10px;height:10px;border-radius:50%;margin-right:4px;vertical-align:-1px}" +
    ".ppocma-panel .pp-status{font-size:12.5px;margin-top:6px;font-variant-numeric:tabular-nums}" +
    ".ppocma-panel .pp-warn{color:#b35900}" +
    ".ppocma-panel .pp-note{font-size:12px;color:#555;margin-top:6px}" +
    ".ppocma-panel .pp-preset{font-size:12.5px;margin-top:6px}.ppocma-panel .pp-preset:empty{display:none}";

  /* The element's data-* presets (see the top of this file), checked against the grid: a value
   * the grid does not hold is reported (this.warnings, PPOCMA_PANEL.errors) and the default kept. */
  Panel.prototype.presets = function (root) {
    var self = this, grid = P.index.grid, iterations = P.index.iterations;
    function warn(msg) { self.warnings.push(msg); P.errors.push(msg); }
    var method = root.getAttribute("data-method");
    if (method !== null && !P.index.methods[method]) {
      warn('data-method="' + method + '" is not one of the panel\'s methods (' + Object.keys(P.index.methods).join(", ") + ")");
      method = null;
    }
    this.method = method || (P.index.methods["ppo-cma-m"] ? "ppo-cma-m" : Object.keys(P.index.methods)[0]);
    ["N", "H", "epsilon", "seed"].forEach(function (k) {
      var text = root.getAttribute("data-" + k), values = grid[k];
      if (text === null) { return; }
      var v = +text, i = values.indexOf(v);
      if (text.trim() === "" || i < 0) {
        warn("data-" + k + '="' + text + '" is not in the panel\'s grid (' + values.map(fmt).join(", ") +
             "); showing " + KEY_LABELS[k] + " = " + fmt(self.setting[k]));
      } else { self.setting[k] = v; }
    });
    function position(name, text, max, first) {
      if (text === null) { return first; }
      if (text === "last") { return max; }
      var v = +text;
      if (text.trim() === "" || !(v === Math.floor(v)) || v < first || v > max) {
        warn("data-" + name + '="' + text + '" must be an integer ' + first + ".." + max + ' or "last"');
        return first;
      }
      return v;
    }
    this.iteration = position("iteration", root.getAttribute("data-iteration"), iterations, 1);
    this.state = position("step", root.getAttribute("data-step"), P.index.methods[this.method].states.length - 1, 0);
    var fixed = root.getAttribute("data-fixed-scale");
    if (fixed !== null && fixed !== "on" && fixed !== "off") { warn('data-fixed-scale="' + fixed + '" must be "on" or "off"'); }
    this.fixedFirst = fixed !== "off";
  };

  function Panel(root) {
    var self = this;
    this.root = root;
    this.warnings = [];
    this.setting = {N: DEFAULTS.N, H: DEFAULTS.H, epsilon: DEFAULTS.epsilon, seed: DEFAULTS.seed};
    this.iteration = 1; this.state = 0; this.run = null; this.playing = null;
    this.presets(root);
    this.draws = 0; this.lastDrawMs = 0; this.lastDrawAt = 0; this.view = null; this.stripView = null;
    root.textContent = "";
    var row = el("div", {"class": "pp-row"}, root);
    var controls = el("div", {"class": "pp-controls"}, row);
    this.canvas = el("canvas", {width: CW, height: CH, "aria-label": "the selected run: samples, policy ellipse, " +
                                "trail of means and optimum; under it the run's std and distance over the iterations"}, row);
    var lab = el("label", {}, controls);
    el("span", {"class": "pp-name", text: "method"}, lab);
    this.select = el("select", {"aria-label": "method"}, lab);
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
    var buttons = el("div", {"class": "pp-buttons"}, controls);
    this.playButton = el("button", {type: "button", "aria-label": "play", title: "play the iterations, one update after another",
                                    text: "\u25b6 play"}, buttons);
    this.playButton.addEventListener("click", function () { self.togglePlay("iterations"); });
    this.stepsButton = el("button", {type: "button", "aria-label": "play steps",
                                     title: "play the minibatch steps of this iteration", text: "\u25b6 steps"}, buttons);
    this.stepsButton.addEventListener("click", function () { self.togglePlay("steps"); });
    var boxes = el("div", {"class": "pp-buttons"}, controls);
    var fl = el("label", {title: "the same axes for every setting and method (the teaser's box), so that ellipse sizes " +
                          "compare across N, H and \u03b5; off: the axes fit the run"}, boxes);
    this.fixed = el("input", {type: "checkbox", "aria-label": "fixed scale"}, fl);
    fl.appendChild(document.createTextNode("fixed scale"));
    this.fixed.checked = this.fixedFirst;
    var zl = el("label", {title: "zoom the axes to this iteration's samples, or keep the whole run in view"}, boxes);
    this.zoom = el("input", {type: "checkbox", "aria-label": "zoom"}, zl);
    zl.appendChild(document.createTextNode("zoom to the iteration"));
    // two ways to choose the axes: ticking one unticks the other (neither: the axes fit the run)
    this.fixed.addEventListener("change", function () { if (self.fixed.checked) { self.zoom.checked = false; } self.draw(); });
    this.zoom.addEventListener("change", function () { if (self.zoom.checked) { self.fixed.checked = false; } self.draw(); });
    this.legend = el("div", {"class": "pp-legend"}, controls);
    this.status = el("div", {"class": "pp-status"}, controls);
    this.warn = el("div", {"class": "pp-warn pp-preset"}, root);
    this.warn.textContent = this.warnings.length ? "Preset ignored: " + this.warnings.join("; ") + "." : "";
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
    // a switch of the method keeps "after the update" (methods keep different numbers of steps)
    if (this.run && this.method !== method && this.state === P.index.methods[this.method].states.length - 1) {
      this.state = info.states.length - 1;
    }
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

  /* Play: "iterations" shows each iteration after its update (its last kept step), one every
   * PLAY_MS, from the shown one to the last; "steps" walks the kept minibatch steps of the shown
   * iteration, one every STEP_MS.  The same button again (or the other one) pauses. */
  Panel.prototype.togglePlay = function (mode) {
    var self = this, was = this.playing;
    this.playing = was === mode ? null : mode;
    this.playButton.textContent = this.playing === "iterations" ? "\u275a\u275a pause" : "\u25b6 play";
    this.stepsButton.textContent = this.playing === "steps" ? "\u275a\u275a pause" : "\u25b6 steps";
    if (!this.playing) { return; }
    var nS = P.index.methods[this.method].states.length, last = P.index.iterations;
    if (mode === "iterations" && this.iteration === last && this.state === nS - 1) { this.iteration = 1; this.state = 0; }
    if (mode === "steps" && this.state === nS - 1) { this.state = 0; }
    var token = this.playToken = {}, before = -Infinity;
    function tick(t) {
      if (self.playing !== mode || self.playToken !== token) { return; }
      if (t - before >= (mode === "iterations" ? PLAY_MS : STEP_MS)) {
        before = t;
        nS = P.index.methods[self.method].states.length;
        if (mode === "iterations") {
          if (self.state < nS - 1) { self.state = nS - 1; }  // first the shown iteration's update
          else if (self.iteration < last) { self.iteration++; }
          else { self.togglePlay(mode); return; }
        } else if (self.state < nS - 1) { self.state++; }
        else { self.togglePlay(mode); return; }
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
    var v = this.fixed.checked ? (info.fixedView = info.fixedView || fixedViewOf(info)) :
      this.zoom.checked ? this.run.views[this.iteration - 1] : this.run.view;
    this.view = v;
    this.state = Math.min(Math.max(0, this.state), nS - 1);
    this.itSlider.input.value = this.iteration; this.itSlider.value.textContent = this.iteration + " / " + its.length;
    this.stSlider.input.value = this.state;
    var it = its[this.iteration - 1], s = this.state;
    var c = this.canvas, dpr = window.devicePixelRatio || 1, W = CW, H = PIC_H;
    if (c.width !== W * dpr || c.height !== CH * dpr) { c.width = W * dpr; c.height = CH * dpr; }
    var g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#ffffff"; g.fillRect(0, 0, W, CH);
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
    this.drawStrip(g, info, s, L, pw);
    this.draws++;
    this.lastDrawAt = performance.now();
    this.lastDrawMs = this.lastDrawAt - t0;
    prefetch();
  };

  /* The strip under the picture: the run's policy std (dashed) and distance of the mean to the
   * optimum (solid) at every kept state, log scale, in the method's colour; the shown iteration and
   * step marked by a vertical line and a dot on each curve.  In the fixed scale its axis is
   * STRIP_FIXED for every run; otherwise it fits the run. */
  Panel.prototype.drawStrip = function (g, info, s, L, pw) {
    var sr = this.run.series, nS = info.states.length, T = PIC_H + 8, it = this.run.its[this.iteration - 1], ph = STRIP_H - 8 - 30, its = P.index.iterations;
    var y0, y1;
    if (this.fixed.checked) { y0 = STRIP_FIXED[0]; y1 = STRIP_FIXED[1]; }
    else {
      y0 = Math.pow(10, Math.floor(Math.log10(Math.max(sr.lo, 1e-4)) * 2) / 2);
      y1 = Math.pow(10, Math.ceil(Math.log10(Math.max(sr.hi, 2 * y0)) * 2) / 2);
    }
    this.stripView = {y0: y0, y1: y1};
    var ly0 = Math.log10(y0), lspan = Math.log10(y1) - ly0;
    function X(x) { return L + x / its * pw; }
    function Y(v) { return T + (1 - (Math.log10(Math.max(v, y0)) - ly0) / lspan) * ph; }
    var colour = METHOD_COLORS[this.method] || COLORS.trail;
    g.save(); g.beginPath(); g.rect(L, T - 1, pw, ph + 2); g.clip();
    // decades, faint
    g.strokeStyle = "#eeeeee"; g.lineWidth = 1;
    for (var d = Math.ceil(ly0); d <= Math.log10(y1) + 1e-9; d++) { g.beginPath(); g.moveTo(L, Y(Math.pow(10, d))); g.lineTo(L + pw, Y(Math.pow(10, d))); g.stroke(); }
    g.strokeStyle = colour; g.lineWidth = 1.5;
    g.fillStyle = colour;
    [[sr.std, [5, 3]], [sr.dist, []]].forEach(function (q) {
      var ys = q[0];
      g.setLineDash(q[1]); g.beginPath();
      for (var k = 0; k < ys.length; k++) { if (k === 0) { g.moveTo(X(k), Y(ys[k])); } else { g.lineTo(X(k), Y(ys[k])); } }
      g.stroke();
      for (var j = 0; j < ys.length; j++) { g.fillRect(X(j) - 1.2, Y(ys[j]) - 1.2, 2.4, 2.4); }
    });
    g.setLineDash([]);
    // the shown policy: iteration i's step s sits between x = i - 1 (before its update) and x = i
    var cx = X(this.iteration - 1 + info.states[s] / (info.states[nS - 1] || 1));
    var curStd = 0.5 * (it.std[2 * s] + it.std[2 * s + 1]);
    var curDist = Math.hypot(it.mean[2 * s] - info.optimum[0], it.mean[2 * s + 1] - info.optimum[1]);
    g.strokeStyle = COLORS.axis; g.lineWidth = 1; g.setLineDash([2, 2]);
    g.beginPath(); g.moveTo(cx, T); g.lineTo(cx, T + ph); g.stroke(); g.setLineDash([]);
    g.fillStyle = colour;
    g.beginPath(); g.arc(cx, Y(curDist), 3.4, 0, 2 * Math.PI); g.fill();
    g.fillStyle = "#ffffff"; g.lineWidth = 1.5; g.strokeStyle = colour;
    g.beginPath(); g.arc(cx, Y(curStd), 3.4, 0, 2 * Math.PI); g.fill(); g.stroke();
    g.restore();
    // axes: a box, decade ticks on the left, iterations below, and a legend of the two line styles
    g.strokeStyle = COLORS.axis; g.fillStyle = COLORS.axis; g.lineWidth = 1; g.strokeRect(L, T, pw, ph);
    g.font = "11px system-ui, sans-serif"; g.textAlign = "right"; g.textBaseline = "middle";
    for (var e = Math.ceil(ly0 - 1e-9); e <= Math.log10(y1) + 1e-9; e++) {
      g.beginPath(); g.moveTo(L - 4, Y(Math.pow(10, e))); g.lineTo(L, Y(Math.pow(10, e))); g.stroke();
      g.fillText(e >= 0 ? String(Math.pow(10, e)) : Math.pow(10, e).toFixed(-e), L - 6, Y(Math.pow(10, e)));
    }
    g.textAlign = "center"; g.textBaseline = "top";
    var every = its > 10 ? 5 : 1;
    for (var t = 0; t <= its; t += every) {
      g.beginPath(); g.moveTo(X(t), T + ph); g.lineTo(X(t), T + ph + 4); g.stroke();
      g.fillText(String(t), X(t), T + ph + 6);
    }
    g.textBaseline = "bottom"; g.fillText("iterations done", L + pw / 2, CH - 1);
    g.save(); g.translate(11, T + ph / 2); g.rotate(-Math.PI / 2); g.textBaseline = "middle"; g.fillText("log scale", 0, 0); g.restore();
    g.textAlign = "left"; g.textBaseline = "middle"; g.font = "10.5px system-ui, sans-serif";
    var names = ["distance to the optimum", "policy std"];
    // the legend in the right-hand corner (top or bottom) that fewer of the curves' points cross
    var top = 0, bottom = 0, from = Math.floor(sr.std.length * 0.55);
    [sr.std, sr.dist].forEach(function (ys) {
      for (var k = from; k < ys.length; k++) { var yy = Y(ys[k]); if (yy < T + 32) { top++; } else if (yy > T + ph - 32) { bottom++; } }
    });
    var lw = 26 + Math.max(g.measureText(names[0]).width, g.measureText(names[1]).width), lx = L + pw - lw - 4;
    var lyy = top > bottom ? T + ph - 22 : T + 9;
    g.fillStyle = "rgba(255,255,255,0.85)"; g.fillRect(lx - 4, lyy - 7, lw + 6, 27);
    g.strokeStyle = colour; g.lineWidth = 1.5;
    g.beginPath(); g.moveTo(lx, lyy); g.lineTo(lx + 18, lyy); g.stroke();
    g.setLineDash([5, 3]); g.beginPath(); g.moveTo(lx, lyy + 13); g.lineTo(lx + 18, lyy + 13); g.stroke(); g.setLineDash([]);
    g.fillStyle = COLORS.axis;
    g.fillText(names[0], lx + 22, lyy);
    g.fillText(names[1], lx + 22, lyy + 13);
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
