// Shared plot settings: the Okabe-Ito palette (colour-blind safe), with dashes as a second cue, and a
// guard for a page where plotly.js did not load.

export const COLOURS = {
  reference: "#000000",
  force: "#0072B2",
  observer: "#E69F00",
  stimulation: "#D55E00",
  model: "#009E73",
  data: "#56B4E9",
  other: "#CC79A7",
};

export const CONFIG = { responsive: true, displaylogo: false };

export function plotly() {
  if (!window.Plotly) throw new Error("plotly.js did not load (GET /static/plotly.min.js).");
  return window.Plotly;
}

export function baseLayout(extra = {}) {
  return {
    margin: { l: 60, r: 20, t: 30, b: 45 },
    legend: { orientation: "h", y: 1.12 },
    font: { family: "system-ui, sans-serif", size: 13 },
    hovermode: "x unified",
    ...extra,
  };
}

// Force above, stimulation below, sharing the time axis.
export function trialLayout({ forceMax, stimMax, xRange, title }) {
  return baseLayout({
    title: title ? { text: title, font: { size: 14 } } : undefined,
    grid: { rows: 2, columns: 1, pattern: "coupled" },
    xaxis: { title: { text: "time (s)" }, range: xRange, autorange: !xRange },
    yaxis: { title: { text: "force (N)" }, domain: [0.38, 1], range: [0, forceMax], autorange: false },
    yaxis2: { title: { text: "stimulation" }, domain: [0, 0.28], range: [0, stimMax], autorange: false },
  });
}

// Times from the trial's first sample (the stored records carry the station's clock).
export function trialTraces(samples) {
  const col = (k) => samples.map((s) => s[k]);
  const t0 = samples.length ? samples[0].t_s : 0;
  const t = samples.map((s) => s.t_s - t0);
  const traces = [
    { name: "reference", x: t, y: col("reference_n"), mode: "lines",
      line: { color: COLOURS.reference, dash: "dash", width: 2 } },
    { name: "force", x: t, y: col("force_n"), mode: "lines", line: { color: COLOURS.force, width: 2 } },
    { name: "observer z1", x: t, y: col("z1"), mode: "lines",
      line: { color: COLOURS.observer, dash: "dot", width: 2 } },
    { name: "stimulation", x: t, y: col("stimulation"), mode: "lines", yaxis: "y2",
      line: { color: COLOURS.stimulation, width: 2 } },
  ];
  return traces;
}

export function finiteMax(values, fallback) {
  let m = -Infinity;
  for (const v of values) if (Number.isFinite(v) && v > m) m = v;
  return Number.isFinite(m) ? m : fallback;
}
