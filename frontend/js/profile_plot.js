// A profile's opening and closing curves with its six torque points (BTO, RTO, ETO, BTC, RTC, ETC).
import { xyPlot, COLOURS } from "./plots.js";

function runningMin(curve, runDeg) {
  let best = null;
  curve.angle_deg.forEach((a, i) => {
    if (a < 0.1 * runDeg || a > 0.9 * runDeg) return;
    if (best === null || curve.torque_nm[i] < curve.torque_nm[best]) best = i;
  });
  return best === null ? [runDeg / 2, NaN] : [curve.angle_deg[best], curve.torque_nm[best]];
}

export function sixPointCoords(opening, closing, six) {
  const run = Math.max(opening.angle_deg.at(-1) ?? 90, closing.angle_deg.at(-1) ?? 90);
  const rto = runningMin(opening, run); const rtc = runningMin(closing, run);
  return [[0, six?.BTO ?? opening.torque_nm[0]], [rto[0], six?.RTO ?? rto[1]], [run, six?.ETO ?? opening.torque_nm.at(-1)],
    [run, six?.BTC ?? closing.torque_nm.at(-1)], [rtc[0], six?.RTC ?? rtc[1]], [0, six?.ETC ?? closing.torque_nm[0]]];
}

export function profilePlot(el, opening, closing, six, { height = 320 } = {}) {
  const pts = sixPointCoords(opening, closing, six);
  return xyPlot(el, {
    height, xLabel: "valve opening angle [deg]", yLabel: "torque [N·m]",
    series: [{ label: "opening", stroke: COLOURS.open, width: 2 }, { label: "closing", stroke: COLOURS.close, width: 2 },
      { label: "six points (BTO RTO ETO BTC RTC ETC)", stroke: "#222", fill: "#ffd34d", points: true, size: 10 }],
    data: [null, [opening.angle_deg, opening.torque_nm], [closing.angle_deg, closing.torque_nm], [pts.map((p) => p[0]), pts.map((p) => p[1])]],
  });
}
