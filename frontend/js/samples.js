// Trial samples as the server gives them (GET /api/trials/{id}/samples?format=json), turned into a list
// of records {t_s, reference_n, force_n, ..., stimulation, z1, z2, z3, flags} whatever the layout:
// a list of records, {"samples": [...]}, columns {"t_s": [...], ...} or {"columns": [...], "rows": [[...]]}.

import { api } from "./api.js";

export function toRecords(payload) {
  if (!payload) return [];
  if (Array.isArray(payload)) return payload;
  if (Array.isArray(payload.samples)) return payload.samples;
  if (Array.isArray(payload.records)) return payload.records;
  const rows = payload.rows || payload.data;
  if (Array.isArray(payload.columns) && Array.isArray(rows)) {
    return rows.map((row) => Object.fromEntries(payload.columns.map((c, i) => [c, row[i]])));
  }
  const cols = payload.columns && !Array.isArray(payload.columns) ? payload.columns
    : payload.samples && !Array.isArray(payload.samples) ? payload.samples : payload;
  if (Array.isArray(cols.t_s)) {
    const keys = Object.keys(cols).filter((k) => Array.isArray(cols[k]) && cols[k].length === cols.t_s.length);
    return cols.t_s.map((_, i) => Object.fromEntries(keys.map((k) => [k, cols[k][i]])));
  }
  return [];
}

export async function fetchSamples(trialId) {
  return toRecords(await api.get(`/trials/${trialId}/samples?format=json`));
}

// Steady points of a staircase/step experiment for the recruitment curve: for every stretch where the
// stimulation is constant for at least minHoldS, the mean force over its last 40 %.
export function steadyPoints(samples, minHoldS = 0.5) {
  const points = [];
  let start = 0;
  for (let i = 1; i <= samples.length; i += 1) {
    const same = i < samples.length && Math.abs(samples[i].stimulation - samples[start].stimulation) < 1e-9;
    if (same) continue;
    const seg = samples.slice(start, i);
    if (seg.length > 1 && seg[seg.length - 1].t_s - seg[0].t_s >= minHoldS) {
      const tail = seg.slice(Math.floor(seg.length * 0.6));
      const f = tail.reduce((a, s) => a + s.force_n, 0) / tail.length;
      points.push({ u: seg[0].stimulation, f });
    }
    start = i;
  }
  return points;
}
