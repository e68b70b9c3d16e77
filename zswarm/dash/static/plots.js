// The dashboard's charts over time: Xi and Theta, alive agents and tick
// duration, drawn with uPlot (static/vendor/, MIT licence): axes with
// labels and ticks, the values under the cursor in each legend, zoom by
// dragging across a chart (double-click zooms out), and a dotted violet
// line at each event's tick. dash.js calls drawPlots(w) with the window W.
"use strict";

const PLOT_POINTS = 1000;  // the history is thinned to about this many points a chart
const charts = { metrics: null, load: null, zoomed: false };
window.dashCharts = charts;  // tests read it

// Dotted violet lines at the events' ticks, under the series.
function eventLines(u) {
  const g = u.ctx, [t0, t1] = [u.scales.x.min, u.scales.x.max];
  g.save();
  g.strokeStyle = COLOURS.event;
  g.setLineDash([2, 3]);
  g.lineWidth = 1;
  for (const e of dash.events) {
    if (e.t === null || e.t < t0 || e.t > t1) continue;
    const x = Math.round(u.valToPos(e.t, "x", true)) + 0.5;
    g.beginPath(); g.moveTo(x, u.bbox.top); g.lineTo(x, u.bbox.top + u.bbox.height); g.stroke();
  }
  g.restore();
}

function chartWidth(el) {
  return Math.max(320, el.clientWidth || el.parentElement.clientWidth || 520);
}

function makeChart(el, height, series, axes, scales) {
  const opts = {
    width: chartWidth(el), height,
    scales: { x: { time: false }, ...scales },
    series: [{ label: "tick", value: (u, v) => (v === null || v === undefined ? "-" : String(Math.round(v))) },
             ...series],
    axes,
    cursor: { drag: { x: true, y: false }, points: { size: 6 } },
    legend: { live: true },
    hooks: {
      drawClear: [eventLines],
      setSelect: [(u) => { if (u.select.width > 0) charts.zoomed = true; }],
    },
  };
  const u = new uPlot(opts, [[], ...series.map(() => [])], el);
  u.over.addEventListener("dblclick", () => { charts.zoomed = false; });  // uPlot zooms out by itself
  return u;
}

function fraction(v) { return v === null || v === undefined ? "-" : v.toFixed(4); }

function ensureCharts() {
  if (charts.metrics !== null) return;
  const axis = (label, scale, side) => ({ label, scale, side, grid: { stroke: "#eee" }, ticks: { stroke: "#ccc" },
                                          labelSize: 18, size: 48 });
  charts.metrics = makeChart($("plot-metrics"), 200, [
    { label: "Xi (running)", stroke: COLOURS.xi, width: 2, scale: "frac", value: (u, v) => fraction(v) },
    { label: "Theta (running)", stroke: COLOURS.theta, width: 2, scale: "frac", value: (u, v) => fraction(v) },
    { label: "Xi (window)", stroke: COLOURS.xi, width: 1, dash: [4, 3], scale: "frac", value: (u, v) => fraction(v) },
    { label: "Theta (window)", stroke: COLOURS.theta, width: 1, dash: [4, 3], scale: "frac",
      value: (u, v) => fraction(v) },
  ], [axis("tick", "x", 2), axis("Xi, Theta", "frac", 3)], { frac: { range: [0, 1] } });
  charts.load = makeChart($("plot-load"), 170, [
    { label: "alive", stroke: COLOURS.alive, width: 2, scale: "agents",
      value: (u, v) => (v === null || v === undefined ? "-" : String(v)) },
    { label: "tick (ms)", stroke: COLOURS.duration, width: 1, scale: "ms",
      value: (u, v) => (v === null || v === undefined ? "-" : v.toFixed(2)) },
  ], [axis("tick", "x", 2), axis("agents alive", "agents", 3), { ...axis("tick (ms)", "ms", 1), grid: { show: false } }],
  { agents: { range: (u, lo, hi) => [0, Math.max(1, hi) * 1.1] }, ms: { range: (u, lo, hi) => [0, Math.max(1, hi) * 1.1] } });
  window.addEventListener("resize", () => {
    for (const [id, u] of [["plot-metrics", charts.metrics], ["plot-load", charts.load]]) {
      u.setSize({ width: chartWidth($(id)), height: u.height });
    }
  });
}

// The last row at or before tick t (or the first).
function lowerIndex(h, t) {
  let lo = 0, hi = h.length - 1;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (h[mid].t <= t) lo = mid; else hi = mid - 1;
  }
  return lo;
}

// Xi and Theta over the w ticks before each point, from the running values at both ends.
function windowedAt(h, i, w, name) {
  const a = h[lowerIndex(h, h[i].t - w)], b = h[i];
  return b.t === a.t ? null : (b[name] * (b.t + 1) - a[name] * (a.t + 1)) / (b.t - a.t);
}

function drawPlots(w) {
  const h = dash.history;
  if (h.length < 1) return;
  ensureCharts();
  const step = Math.max(1, Math.floor(h.length / PLOT_POINTS));
  const cols = { t: [], xi: [], theta: [], xiW: [], thW: [], alive: [], dur: [] };
  for (let i = 0; i < h.length; i += step) {
    const r = h[i];
    cols.t.push(r.t); cols.xi.push(r.xi); cols.theta.push(r.theta);
    cols.xiW.push(windowedAt(h, i, w, "xi")); cols.thW.push(windowedAt(h, i, w, "theta"));
    cols.alive.push(r.alive); cols.dur.push(r.duration_ms);
  }
  const keep = charts.zoomed;  // a zoomed chart keeps its range as data comes
  charts.metrics.setData([cols.t, cols.xi, cols.theta, cols.xiW, cols.thW], !keep);
  charts.load.setData([cols.t, cols.alive, cols.dur], !keep);
}
