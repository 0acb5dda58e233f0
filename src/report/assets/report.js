// pulsefit report: the zoomable spectrum (uPlot) and the self-test (index.html#selftest).
(function () {
  "use strict";
  function i16(s) {
    var b = atob(s), u = new Uint8Array(b.length);
    for (var i = 0; i < b.length; i++) u[i] = b.charCodeAt(i);
    return new Int16Array(u.buffer);
  }
  var spec = null;
  var el = document.getElementById("spec-data");
  if (el && window.uPlot) {
    var D = JSON.parse(el.textContent);
    var ser = D.series.map(function (s) {
      var q = i16(s.data), v = new Float32Array(q.length);
      for (var i = 0; i < q.length; i++) v[i] = q[i] === -32768 ? NaN : q[i] / 100;
      return v;
    });
    var N = ser[0].length, df = D.df, i0 = D.first_bin;
    var groups = D.groups.map(function (g, k) { return { g: g, on: k === 0 }; });
    // every bin in [lo, hi] reduced to at most 2 columns per pixel, keeping each column's max
    var view = function (lo, hi, w) {
      var a = Math.max(0, Math.floor(lo / df) - i0), b = Math.min(N, Math.ceil(hi / df) - i0 + 1);
      if (b <= a + 1) { a = 0; b = N; }
      var per = Math.max(1, Math.floor((b - a) / (2 * w)));
      var n = Math.ceil((b - a) / per), xs = new Array(n);
      var ys = ser.map(function () { return new Array(n); });
      for (var j = 0; j < n; j++) {
        var s = a + j * per, e = Math.min(b, s + per);
        xs[j] = (i0 + s + (e - s - 1) / 2) * df;
        for (var k = 0; k < ser.length; k++) {
          var m = -Infinity, v = ser[k];
          for (var i = s; i < e; i++) if (v[i] > m) m = v[i];
          ys[k][j] = m === -Infinity ? null : m;
        }
      }
      return [xs].concat(ys);
    };
    var host = document.getElementById("spec-plot");
    var width = Math.max(600, Math.min(1360, (host.clientWidth || 1300)));
    var drawMarks = function (u) {
      var ctx = u.ctx, bb = u.bbox, xmin = u.scales.x.min, xmax = u.scales.x.max;
      var dpr = window.devicePixelRatio || 1;
      ctx.save();
      ctx.font = Math.round(11 * dpr) + "px sans-serif";
      ctx.textAlign = "center";
      var row = 0;
      groups.forEach(function (G) {
        if (!G.on) return;
        var vis = G.g.lines.filter(function (l) { return l[0] >= xmin && l[0] <= xmax; });
        var y0 = bb.top + (14 + 13 * row) * dpr, last = -1e9;
        ctx.strokeStyle = G.g.color; ctx.fillStyle = G.g.color;
        ctx.globalAlpha = vis.length > 200 ? 0.25 : 0.55;
        vis.forEach(function (l) {
          var px = u.valToPos(l[0], "x", true);
          ctx.beginPath(); ctx.moveTo(px, y0 + 2 * dpr); ctx.lineTo(px, bb.top + bb.height); ctx.stroke();
        });
        ctx.globalAlpha = 1;
        vis.forEach(function (l) {
          var px = u.valToPos(l[0], "x", true), w = ctx.measureText(l[1]).width;
          if (px - last > w + 6 * dpr && px - w / 2 > bb.left && px + w / 2 < bb.left + bb.width) {
            ctx.fillText(l[1], px, y0); last = px;
          }
        });
        row++;
      });
      ctx.restore();
    };
    var zoom, reset;
    var opts = {
      title: D.title, width: width, height: 540,
      scales: { x: { time: false }, y: { range: [D.ymin_db, D.ymax_db] } },
      axes: [{ label: D.xlabel }, { label: D.ylabel, size: 70 }],
      series: [{ label: "frequency", value: function (u, v) { return v == null ? "–" : v.toFixed(3) + " Hz"; } }]
        .concat(D.series.map(function (s) {
          return { label: s.label, stroke: s.color, width: 1, spanGaps: false,
            value: function (u, v) { return v == null ? "–" : v.toFixed(1) + " dB"; } };
        })),
      cursor: { drag: { x: true, y: false, setScale: false } },
      hooks: {
        setSelect: [function (u) {
          if (u.select.width > 3) {
            zoom(u.posToVal(u.select.left, "x"), u.posToVal(u.select.left + u.select.width, "x"));
          }
          u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
        }],
        draw: [drawMarks],
      },
    };
    var u = new uPlot(opts, view(D.fmin, D.fmax, width), host);
    zoom = function (lo, hi) {
      u.setData(view(lo, hi, u.bbox.width / (window.devicePixelRatio || 1)), false);
      u.setScale("x", { min: lo, max: hi });
    };
    reset = function () { zoom(D.fmin, D.fmax); };
    u.over.addEventListener("dblclick", reset);
    reset();
    var ctl = document.getElementById("spec-ctl");
    var btn = document.createElement("button");
    btn.textContent = "reset zoom"; btn.onclick = reset; ctl.appendChild(btn);
    ctl.appendChild(document.createTextNode(" lines: "));
    groups.forEach(function (G) {
      var lab = document.createElement("label"), cb = document.createElement("input");
      cb.type = "checkbox"; cb.checked = G.on;
      cb.onchange = function () { G.on = cb.checked; u.redraw(false); };
      var sw = document.createElement("span");
      sw.className = "swatch"; sw.style.background = G.g.color;
      lab.appendChild(cb); lab.appendChild(sw);
      lab.appendChild(document.createTextNode(G.g.name + " (" + G.g.lines.length + ")"));
      ctl.appendChild(lab);
    });
    spec = { u: u, zoom: zoom, reset: reset, data: D };
    window.pulsefitSpectrum = spec;
  }

  // #selftest: read the page back and write the checks into a pre element (id selftest),
  // Chromium: --headless --allow-file-access-from-files --virtual-time-budget=… --dump-dom
  if (location.hash !== "#selftest") return;
  var lines = [], fails = 0;
  var check = function (ok, what) { lines.push((ok ? "ok   " : "FAIL ") + what); if (!ok) fails++; };
  var unitRe = /\[[^\]]+\]/;
  var svgTexts = function (src) {
    var x = new XMLHttpRequest();
    try { x.open("GET", src, false); x.send(); } catch (e) { return null; }
    if (!x.responseText) return null;
    var doc = new DOMParser().parseFromString(x.responseText, "image/svg+xml");
    return Array.prototype.map.call(doc.querySelectorAll("text"), function (t) { return t.textContent.trim(); });
  };
  var figs = document.querySelectorAll("img[src$='.svg']");
  check(figs.length >= 5, "static figures: " + figs.length);
  var budgetBand = [];
  document.querySelectorAll("#budget-table tr.budget-bar td.band").forEach(function (td) { budgetBand.push(td.textContent.trim()); });
  Array.prototype.forEach.call(figs, function (img) {
    var src = img.getAttribute("src"), t = svgTexts(src);
    if (!t) { check(false, src + ": not readable (run chromium with --allow-file-access-from-files)"); return; }
    var withUnit = t.filter(function (s) { return unitRe.test(s) && /[a-zA-Zθ]/.test(s.split("[")[0]); });
    // the budget's other axis is its bands (checked below)
    check(withUnit.length >= (src === "budget.svg" ? 1 : 2), src + ": axis labels with units: " + withUnit.join(" | "));
    if (src === "budget.svg") {
      var n = +img.getAttribute("data-bars"), empty = t.filter(function (s) { return s === ""; }).length;
      var labelled = budgetBand.filter(function (b) { return t.some(function (s) { return s.indexOf("(" + b + ")") >= 0; }); });
      check(n > 0 && labelled.length >= n && empty === 0, "budget.svg: " + n + " bars, " + labelled.length + " band labels found, " + empty + " empty text elements");
    }
    if (src === "fold.svg") {
      var tb = t.filter(function (s) { return s.indexOf("θ_b") >= 0; });
      check(tb.length > 0, "fold.svg: θ_b marked: " + tb.join(" | "));
      check(t.some(function (s) { return s.indexOf("[rad]") >= 0; }), "fold.svg: angle axis in rad");
    }
  });
  var empty = budgetBand.filter(function (b) { return b === ""; }).length;
  check(budgetBand.length > 0 && empty === 0, "budget table: " + budgetBand.length + " bars, each with a band label (" + budgetBand.join(", ") + ")");
  check(document.querySelectorAll("#params th").length >= 4 && document.querySelector("#params").textContent.indexOf("unit") >= 0, "parameter table has a unit column");
  var finish = function () {
    lines.push("page height: " + document.documentElement.scrollHeight + " px");
    lines.push("selftest: " + (lines.length - 1 - fails) + " ok, " + fails + " failed");
    var pre = document.createElement("pre");
    pre.id = "selftest"; pre.textContent = lines.join("\n");
    document.body.insertBefore(pre, document.body.firstChild);
    document.title = fails ? "selftest FAIL" : "selftest PASS";
  };
  // uPlot commits scale changes asynchronously: each step waits for the redraw
  if (!spec) { check(false, "interactive spectrum: not built (uPlot missing?)"); finish(); return; }
  var u = spec.u, before, nb, z;
  setTimeout(function () {
    check(unitRe.test(u.axes[0].label) && unitRe.test(u.axes[1].label), "interactive spectrum axes: " + u.axes[0].label + " | " + u.axes[1].label);
    before = [u.scales.x.min, u.scales.x.max]; nb = u.data[0].length;
    z = spec.data.zoom_test;
    spec.zoom(z[0], z[1]);
  }, 50);
  setTimeout(function () {
    var after = [u.scales.x.min, u.scales.x.max], na = u.data[0].length;
    var step = na > 1 ? u.data[0][1] - u.data[0][0] : NaN;
    check(Math.abs(after[0] - z[0]) < 1e-6 && Math.abs(after[1] - z[1]) < 1e-6 && after[1] - after[0] < 0.5 * (before[1] - before[0]),
      "scripted zoom: x " + before[0].toFixed(2) + "–" + before[1].toFixed(2) + " Hz (" + nb + " points) → " + after[0].toFixed(2) + "–" + after[1].toFixed(2) + " Hz (" + na + " points, " + step.toFixed(4) + " Hz apart; df " + spec.data.df.toFixed(4) + " Hz)");
    check(Math.abs(step - spec.data.df) < 1e-9, "zoomed view at full resolution");
    spec.reset();
  }, 150);
  setTimeout(function () {
    check(Math.abs(u.scales.x.min - spec.data.fmin) < 1e-6 && Math.abs(u.scales.x.max - spec.data.fmax) < 1e-6, "reset restores " + u.scales.x.min.toFixed(2) + "–" + u.scales.x.max.toFixed(2) + " Hz");
    check(spec.data.groups.length > 0, "line groups: " + spec.data.groups.map(function (g) { return g.name + " " + g.lines.length; }).join(", "));
    finish();
  }, 250);
})();
