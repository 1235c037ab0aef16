// uPlot charts (canvas): time plots with shared cursor and drag-to-zoom, x-y plots (mode 2),
// and the bounded min/max buffer that feeds the live plots.
import uPlot from "/vendor/uplot/uPlot.esm.js";
import { h } from "./dom.js";

export { uPlot };

// A plot's place on the page: a figure with its title and a caption that says in words what
// the canvas shows (its text alternative); the canvas itself is hidden from screen readers.
// Returns {fig, el: the canvas's container, caption}.
export function plotFigure(title, id, { caption = "", level = "h3" } = {}) {
  const el = h("div", { class: "plot-canvas", "aria-hidden": "true" });
  const cap = h("figcaption", { class: "plot-summary", id: `${id}-caption` }, caption);
  const fig = h("figure", { class: "plot", id, "aria-labelledby": `${id}-title`, "aria-describedby": `${id}-caption` },
    h(level, { id: `${id}-title`, class: "plot-title" }, title), el, cap);
  return { fig, el, caption: cap };
}

function finiteRange(values) {
  let lo = Infinity; let hi = -Infinity; let n = 0;
  for (const v of values || []) if (v !== null && Number.isFinite(v)) { n++; if (v < lo) lo = v; if (v > hi) hi = v; }
  return n ? [lo, hi, n] : null;
}

const short = (v) => Number(v.toPrecision(4)).toString();

// "label: 1600 to 5000 N·m" for each [label, values, unit]
export function describeSeries(list) {
  return list.map(([label, values, unit]) => {
    const r = finiteRange(values);
    return r ? `${label}: ${short(r[0])} to ${short(r[1])}${unit ? ` ${unit}` : ""}` : `${label}: no values`;
  }).join("; ");
}

export const COLOURS = { ref: "#1f77b4", meas: "#d62728", angle: "#2ca02c", setpoint: "#9467bd",
  pressure: "#ff7f0e", pressureRef: "#17becf", open: "#1f77b4", close: "#d62728", extra: ["#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"] };

function widthOf(el) { return Math.max(280, Math.floor(el.clientWidth || el.parentElement?.clientWidth || 600) - 4); }

function autoResize(el, u, height) {
  const ro = new ResizeObserver(() => { const w = widthOf(el); if (Math.abs(w - u.width) > 2) u.setSize({ width: w, height }); });
  ro.observe(el);
  const destroy = u.destroy.bind(u);
  u.destroy = () => { ro.disconnect(); destroy(); };
}

// series: [{label, stroke, width, dash}], data: [x, y1, y2, ...]
export function timePlot(el, { series, xLabel = "time [s]", yLabel = "", height = 260, sync, onZoom, data }) {
  const opts = {
    width: widthOf(el), height,
    scales: { x: { time: false } },
    series: [{ label: xLabel, value: (u, v) => (v == null ? "–" : v.toFixed(3)) },
      ...series.map((s) => ({ label: s.label, stroke: s.stroke, width: s.width ?? 1.2, dash: s.dash,
        value: (u, v) => (v == null ? "–" : Number(v.toPrecision(5)).toString()), points: { show: false } }))],
    axes: [{ label: xLabel, size: 40 }, { label: yLabel, size: 60 }],
    cursor: { drag: { x: true, y: false, setScale: !onZoom }, sync: sync ? { key: sync, setSeries: false } : undefined },
    legend: { live: true },
    hooks: {},
  };
  if (onZoom) {
    opts.hooks.setSelect = [(u) => {
      if (u.select.width < 4) return;
      const t0 = u.posToVal(u.select.left, "x");
      const t1 = u.posToVal(u.select.left + u.select.width, "x");
      u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
      onZoom(t0, t1);
    }];
  }
  const u = new uPlot(opts, data || [[], ...series.map(() => [])], el);
  autoResize(el, u, height);
  return u;
}

// x-y plot: series [{label, stroke, width}], data [null, [xs, ys], [xs, ys], ...]
export function xyPlot(el, { series, xLabel, yLabel, height = 260, data, points = [] }) {
  const opts = {
    mode: 2, width: widthOf(el), height,
    scales: { x: { time: false }, y: {} },
    series: [{}, ...series.map((s) => ({ label: s.label, stroke: s.stroke, width: s.width ?? 1.2, fill: undefined,
      paths: s.points ? uPlot.paths.points() : uPlot.paths.linear(),
      points: s.points ? { show: true, size: s.size ?? 9, stroke: s.stroke, fill: s.fill ?? s.stroke, width: 2 } : { show: false } }))],
    axes: [{ label: xLabel, size: 40 }, { label: yLabel, size: 60 }],
    cursor: { drag: { x: true, y: true, setScale: true }, points: { show: false } },
    legend: { live: false },
  };
  const u = new uPlot(opts, data || [null, ...series.map(() => [[], []])], el);
  autoResize(el, u, height);
  void points;
  return u;
}

// A fixed-capacity, min/max-preserving buffer of samples for live plots. Samples are grouped in
// blocks of `block` samples; each complete block keeps, per channel, its minimum and maximum in
// time order (2 points). When the buffer is full, neighbouring blocks are merged (block doubles):
// memory stays bounded however long the run, and spikes survive.
export class LiveBuffer {
  constructor(names, capacity = 8192) {
    this.names = names;
    this.capacity = capacity - (capacity % 4);
    this.cols = Object.fromEntries(names.map((n) => [n, new Float64Array(this.capacity)]));
    this.len = 0; // points stored (even)
    this.block = 2; // samples per block (2 samples -> 2 points: raw resolution)
    this.pending = Object.fromEntries(names.map((n) => [n, []]));
    this.samples = 0;
    this.lastTime = null;
  }

  push(channels) {
    const t = channels[this.names[0]];
    if (!t) return;
    for (let i = 0; i < t.length; i++) {
      for (const n of this.names) { const v = channels[n]; this.pending[n].push(v && v[i] != null ? v[i] : NaN); }
      this.samples++;
      if (this.pending[this.names[0]].length >= this.block) this._emit();
    }
    if (t.length) this.lastTime = t[t.length - 1];
  }

  _emit() {
    if (this.len + 2 > this.capacity) this._compact();
    for (const n of this.names) {
      const p = this.pending[n];
      let iMin = 0; let iMax = 0;
      for (let i = 1; i < p.length; i++) { if (p[i] < p[iMin]) iMin = i; if (p[i] > p[iMax]) iMax = i; }
      const [a, b] = iMin <= iMax ? [iMin, iMax] : [iMax, iMin];
      const col = this.cols[n];
      if (n === this.names[0]) { col[this.len] = p[0]; col[this.len + 1] = p[p.length - 1]; } else { col[this.len] = p[a]; col[this.len + 1] = p[b]; }
      p.length = 0;
    }
    this.len += 2;
  }

  _compact() {
    // merge block pairs: 4 points -> 2 points
    const time = this.names[0];
    const n = Math.floor(this.len / 4);
    for (const name of this.names) {
      const c = this.cols[name];
      for (let k = 0; k < n; k++) {
        const j = 4 * k;
        if (name === time) { c[2 * k] = c[j]; c[2 * k + 1] = c[j + 3]; continue; }
        let iMin = j; let iMax = j;
        for (let i = j + 1; i < j + 4; i++) { if (c[i] < c[iMin]) iMin = i; if (c[i] > c[iMax]) iMax = i; }
        const lo = c[iMin]; const hi = c[iMax];
        if (iMin <= iMax) { c[2 * k] = lo; c[2 * k + 1] = hi; } else { c[2 * k] = hi; c[2 * k + 1] = lo; }
      }
      const rest = this.len - 4 * n; // at most 2 points: an uncompacted last block
      for (let i = 0; i < rest; i++) c[2 * n + i] = c[4 * n + i];
    }
    this.len = 2 * n + (this.len - 4 * n);
    this.block *= 2;
  }

  view(name) { return this.cols[name].subarray(0, this.len); }
}
