/* ppocma-glue: glued values in JupyterLab's rendered MyST (scripts/build_book.py lab loads it).
 *
 * A chapter computes its numbers in code cells and glues them (myst_nb.glue(name, value,
 * display=False): an output whose metadata.scrapbook names it, its mime types prefixed with
 * "application/papermill.record/"); the prose refers to them with {glue:text}`name:.3f` roles,
 * which the book build (myst-nb) fills in.  jupyterlab-myst 2.7.0 does not read glue and leaves
 * each role as a bare <span>name:.3f</span>.  This plugin reads the glued outputs from the
 * notebook's model and writes the value, formatted by the role's format spec (Python's
 * [,][.precision][f|e|g|d|%]), into those spans, again whenever the notebook's page changes (a
 * cell runs, a Markdown cell is rendered).  A span it filled keeps its key in data-glue-key.
 *
 * It also makes the lab render as the built book does (issue 30): jupyterlab-myst numbers every
 * display equation itself, beside the number KaTeX draws from the chapter's \tag{N} ("(1) (1)", and
 * an untagged equation gets one the book does not give it), so its own labels are hidden and only
 * the paper's \tag numbers show, as in the HTML; and a {cite} or {ref}/{numref} it cannot resolve
 * (the bibliography and the other chapters are not in the notebook) shows as readable text, the key
 * in brackets or the label, instead of a warning sign before the bare key.
 *
 * It is a JupyterLab 4 federated extension written by hand, without a build step: this file
 * registers the module-federation container that JupyterLab's bootstrap expects
 * (window._JUPYTERLAB[name] with init() and get()), and its one plugin needs no service token,
 * only the application's shell.
 */
(function () {
  "use strict";
  var NAME = "ppocma-glue";

  var ROLE = /^([A-Za-z_][\w.+\-]*)(?::(.*))?$/;

  function unquote(s) {
    s = String(s).trim();
    var m = /^(['"])([\s\S]*)\1$/.exec(s);  // the text/plain of a str is its repr
    return m ? m[2] : s;
  }

  function plainText(md) {  // a glued Markdown value, as plain text (no emphasis marks)
    return unquote(md).replace(/\*\*|__|`/g, "");
  }

  function format(text, spec) {
    var s = unquote(text);
    if (!spec) return s;
    var x = Number(s.replace(/^np\.(?:float|int)\d*\((.*)\)$/, "$1"));
    var m = /^(,)?(?:\.(\d+))?([fFeEgGd%])?$/.exec(spec);
    if (!m || !isFinite(x)) return s;
    var comma = !!m[1], p = m[2] === undefined ? null : Number(m[2]), type = (m[3] || "g").toLowerCase();
    var out;
    if (type === "f") out = x.toFixed(p === null ? 6 : p);
    else if (type === "%") out = (100 * x).toFixed(p === null ? 6 : p) + "%";
    else if (type === "e") out = x.toExponential(p === null ? 6 : p).replace(/e([+-])(\d)$/, "e$10$2");
    else if (type === "d") out = Math.round(x).toFixed(0);
    else out = p === null ? String(x) : String(Number(x.toPrecision(Math.max(p, 1))));
    if (comma) {
      var parts = out.split(".");
      parts[0] = parts[0].replace(/\B(?=(\d{3})+(?!\d))/g, ",");
      out = parts.join(".");
    }
    return out;
  }

  function gluedValues(panel) {
    var values = {}, model = panel.content && panel.content.model;
    if (!model || !model.cells) return values;
    for (var i = 0; i < model.cells.length; i++) {
      var cell = model.cells.get(i);
      if (!cell || cell.type !== "code" || !cell.outputs) continue;
      cell.outputs.toJSON().forEach(function (o) {
        var meta = o.metadata && o.metadata.scrapbook;
        if (!meta || !meta.name || !o.data) return;
        var prefix = meta.mime_prefix || "";
        values[meta.name] = {plain: o.data[prefix + "text/plain"], md: o.data[prefix + "text/markdown"]};
      });
    }
    return values;
  }

  function join(v) { return Array.isArray(v) ? v.join("") : v; }

  function fill(panel) {
    var values = gluedValues(panel), filled = 0;
    if (!Object.keys(values).length) return 0;
    panel.node.querySelectorAll(".jp-MarkdownCell .myst span").forEach(function (span) {
      if (span.children.length) return;
      var role = span.getAttribute("data-glue-key");
      if (role === null) {
        if (span.className) return;  // a span jupyterlab-myst made for something else
        role = span.textContent;
      }
      var m = ROLE.exec(role);
      if (!m || !(m[1] in values)) return;
      var v = values[m[1]], text;
      if (m[2]) text = format(join(v.plain), m[2]);
      else if (v.md !== undefined) text = plainText(join(v.md));
      else if (v.plain !== undefined) text = unquote(join(v.plain));
      else return;
      if (span.textContent !== text) span.textContent = text;
      if (span.getAttribute("data-glue-key") !== role) {
        span.setAttribute("data-glue-key", role);
        span.className = "ppocma-glue";
        span.title = "glued value " + m[1];
      }
      filled++;
    });
    return filled;
  }

  var STYLE = ".jp-MarkdownCell .myst a[title='Link to this Equation'] { display: none; }";

  function addStyle() {
    if (document.getElementById(NAME + "-style")) return;
    var style = document.createElement("style");
    style.id = NAME + "-style";
    style.textContent = STYLE;
    document.head.appendChild(style);
  }

  function readable(root) {  // unresolved citations and cross-references, as plain readable text
    var n = 0;
    root.querySelectorAll(".jp-MarkdownCell .myst span[title='Citation Not Found'], "
                          + ".jp-MarkdownCell .myst span[title='Cross Reference Not Found']").forEach(function (span) {
      var cite = span.getAttribute("title") === "Citation Not Found";
      var key = span.textContent.trim();
      span.textContent = cite ? "[" + key + "]" : key;
      span.className = cite ? "ppocma-cite" : "ppocma-ref";
      span.setAttribute("title", cite ? "citation " + key + " (the references are listed in the built book)"
                                      : "cross-reference " + key + " (resolved in the built book)");
      n++;
    });
    return n;
  }

  var plugin = {
    id: NAME + ":plugin",
    description: "Glued values (myst_nb.glue) in the prose rendered by jupyterlab-myst.",
    autoStart: true,
    activate: function (app) {
      var pending = null;
      function run() {
        pending = null;
        var total = 0, refs = 0;
        for (var w of app.shell.widgets("main")) {
          if (w && w.content && w.content.model && w.node) {
            total += fill(w);
            refs += readable(w.node);
          }
        }
        var last = window.PPOCMA_GLUE || {readable: 0};
        window.PPOCMA_GLUE = {filled: total, readable: last.readable + refs, at: Date.now()};
      }
      var observer = new MutationObserver(function () {
        if (pending === null) pending = setTimeout(run, 250);
      });
      app.restored.then(function () {
        addStyle();
        observer.observe(document.body, {childList: true, subtree: true, characterData: false});
        run();
      });
    }
  };

  var container = {
    init: function () { return Promise.resolve(); },
    get: function (module) {
      if (module !== "./extension") return Promise.reject(new Error(NAME + " has no module " + module));
      return Promise.resolve(function () { return {__esModule: true, default: [plugin], format: format}; });
    }
  };
  window._JUPYTERLAB = window._JUPYTERLAB || {};
  window._JUPYTERLAB[NAME] = container;
})();
