// Test-sequence vocabulary for display: labels and approximate step durations (scaled so that
// they add up to the run's expected duration, which the server computes exactly).
export function stepLabel(s) {
  switch (s.type) {
    case "hold": return `hold ${s.duration_s} s`;
    case "ramp": return `ramp to ${s.target_deg}°`;
    case "stroke": return "stroke (open, close)";
    case "cycles": return `${s.count} cycles`;
    case "prompt": return "operator prompt";
    default: return s.type || "step";
  }
}

export function stepDurations(steps, runDeg, total) {
  let angle = 0;
  const raw = steps.map((s) => {
    const speed = s.speed_deg_s || 8.19;
    switch (s.type) {
      case "hold": return s.duration_s || 0;
      case "ramp": { const d = Math.abs((s.target_deg ?? angle) - angle) / (s.speed_deg_s || speed); angle = s.target_deg ?? angle; return d; }
      case "stroke": return (s.start_hold_s ?? 1) + (s.open_hold_s ?? 2) + (2 * runDeg) / speed;
      case "cycles": return (s.count || 1) * ((2 * runDeg) / speed + 2 * (s.dwell_s || 0));
      case "prompt": return 0; // takes no sequence time: the run waits, the clock stands
      default: return 1;
    }
  });
  const sum = raw.reduce((a, b) => a + b, 0) || 1;
  return raw.map((d) => (d * (total || sum)) / sum);
}
