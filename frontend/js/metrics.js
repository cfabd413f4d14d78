// The error statistics of a trial beside the paper's definitions (Tables 2-5; MATH.md section 4).

import { fmt, h } from "./dom.js";

export const METRIC_DEFINITIONS = [
  ["max", "N", "maximum of |e| = |y_ref − y| on the steady-state window (paper Tables 2–5)"],
  ["mean", "N", "mean of |e| on the window (Tables 2–5)"],
  ["mode", "N", "most frequent |e|, rounded to 0.01 N, smallest on ties (Tables 2–5)"],
  ["std", "N", "standard deviation of |e| on the window (Tables 2–5)"],
  ["rmse", "N", "root mean square of e on the window (added; not in the paper)"],
  // overshoot, rise and settling time are computed on the whole trial (science/metrics.py)
  ["overshoot", "%", "peak force above the step, in percent of the step; steps only (added)"],
  ["rise_time_s", "s", "time from 10 % to 90 % of the step; steps only (added)"],
  ["settling_time_s", "s", "from the step until |e| stays within 5 % of it; steps only (added)"],
  // how smooth the stimulation after the safety gate was on the same window (added; not in the paper)
  ["stimulation_std_percent", "%", "standard deviation of the stimulation, in percent of the ceiling (added)"],
  ["stimulation_activity_percent", "%",
    "RMS of the tick-to-tick change of the stimulation, in percent of the ceiling (added)"],
  ["stimulation_at_zero_fraction", "", "fraction of the window's ticks with the stimulation at 0 (added)"],
  ["stimulation_at_ceiling_fraction", "",
    "fraction of the window's ticks with the stimulation at 99 % of the ceiling or above (added)"],
];

function digitsFor(key, unit) {
  if (key.endsWith("_fraction")) return 2;
  return unit === "%" ? 1 : 3;
}

export function metricsTable(metrics, caption = "Error statistics") {
  if (!metrics) return h("p", { class: "empty" }, "No statistics (the trial did not complete).");
  const win = metrics.window_s;
  const rows = METRIC_DEFINITIONS.map(([key, unit, def]) =>
    h("tr", {}, h("th", { scope: "row" }, key), h("td", { class: "num", dataset: { metric: key } },
      metrics[key] == null && key.match(/overshoot|time/) ? "– (not a step)" : fmt(metrics[key], digitsFor(key, unit), unit)),
    h("td", { class: "def" }, def)));
  return h("table", { class: "data metrics" },
    h("caption", {}, caption + (Array.isArray(win) ? `: steady-state window ${fmt(win[0], 1)}–${fmt(win[1], 1)} s`
      : "")),
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "statistic"), h("th", { scope: "col" }, "value"),
      h("th", { scope: "col" }, "definition"))),
    h("tbody", {}, rows));
}
