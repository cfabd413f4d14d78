// The session's live stream (WebSocket /api/sessions/{id}/live, DESIGN.md section 5) and the live plot.
// The server sends batches of sample records (about 40-50 ms each) with sequence numbers, and events.
// Each client's queue on the server drops the oldest batch when it falls behind: a gap in the sequence
// numbers is shown on screen, never papered over.
//
// The plot draws at most once per animation frame with one Plotly.extendTraces call; it keeps a sliding
// window of `windowS` seconds on fixed axis ranges (no autorange: cheap, and the picture does not jump),
// and it does not draw while the tab is hidden (the newest window is drawn when it is shown again).

import { plotly, trialLayout, CONFIG, COLOURS } from "./plots.js";

const RECONNECT_MS = [250, 500, 1000, 2000, 4000];

function samplesOf(msg) {
  return msg.samples || msg.records || msg.batch || (msg.data && msg.data.samples) || [];
}

export class LiveStream {
  constructor(sessionId, { onSamples, onEvent, onGap, onState, onClose } = {}) {
    this.sessionId = sessionId;
    this.handlers = { onSamples, onEvent, onGap, onState, onClose };
    this.lastSeq = null;
    this.received = 0;
    this.dropped = 0;
    this.closed = false;
    this.attempt = 0;
    this.connect();
  }

  connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(`${scheme}://${location.host}/api/sessions/${this.sessionId}/live`);
    this.ws = ws;
    ws.addEventListener("open", () => {
      this.attempt = 0;
      this.handlers.onState?.("open");
    });
    ws.addEventListener("message", (ev) => this.receive(ev.data));
    ws.addEventListener("close", (ev) => {
      this.handlers.onState?.("closed");
      if (this.closed) return;
      // 4401/4403/1008: not (or no longer) allowed; the REST 401 handling sends the user to log in.
      if ([1008, 4401, 4403].includes(ev.code)) {
        this.handlers.onClose?.(ev);
        window.dispatchEvent(new CustomEvent("fesdash:unauthorized"));
        return;
      }
      const wait = RECONNECT_MS[Math.min(this.attempt, RECONNECT_MS.length - 1)];
      this.attempt += 1;
      this.timer = setTimeout(() => this.connect(), wait);
    });
  }

  receive(text) {
    let msg;
    try {
      msg = JSON.parse(text);
    } catch {
      return;
    }
    const type = msg.type || (msg.kind && !msg.samples ? "event" : "samples");
    if (type === "event" || type === "events") {
      const events = msg.events || [msg.event || msg];
      for (const e of events) this.handlers.onEvent?.(e);
      return;
    }
    if (type === "status" || type === "state") {
      this.handlers.onEvent?.({ kind: "status", ...msg });
      return;
    }
    const samples = samplesOf(msg);
    if (!samples.length) return;
    this.checkSequence(msg, samples);
    this.received += samples.length;
    this.handlers.onSamples?.(samples, msg);
  }

  // Sequence numbers: per sample (seq) when the records carry them, else per batch (seq_first/seq_last).
  // A new trial starts a new count (the station's counter runs on between trials). The server also says
  // how many batches it has dropped for this client so far ("dropped", cumulative).
  checkSequence(msg, samples) {
    const head = samples[0];
    const first = head.seq ?? msg.seq_first ?? msg.seq;
    const last = samples[samples.length - 1].seq ?? msg.seq_last ?? msg.seq;
    if (first === undefined || first === null) return;
    const trial = head.trial_id ?? null;
    if (trial !== this.lastTrial) this.dropped = 0; // counted per trial, as the screen shows it
    if (this.lastSeq !== null && trial === this.lastTrial && first > this.lastSeq + 1) {
      const missing = first - this.lastSeq - 1;
      this.dropped += missing;
      this.handlers.onGap?.({ missing, at_t_s: head.t_s, total: this.dropped, trial_id: trial });
    }
    if (typeof msg.dropped === "number" && msg.dropped > (this.droppedBatches || 0)) {
      this.droppedBatches = msg.dropped;
      if (this.lastSeq === null) {
        this.handlers.onGap?.({ missing: 0, at_t_s: head.t_s, total: this.dropped, trial_id: trial,
          batches: msg.dropped });
      }
    }
    this.lastSeq = last;
    this.lastTrial = trial;
  }

  close() {
    this.closed = true;
    clearTimeout(this.timer);
    this.ws?.close();
  }
}

// Traces drawn by the live plot, in order: [key, label, style, axis].
const TRACES = [
  ["reference_n", "reference", { color: COLOURS.reference, dash: "dash", width: 2 }, "y"],
  ["force_n", "force", { color: COLOURS.force, width: 2 }, "y"],
  ["z1", "observer z1", { color: COLOURS.observer, dash: "dot", width: 2 }, "y"],
  ["stimulation", "stimulation", { color: COLOURS.stimulation, width: 2 }, "y2"],
];

export class LivePlot {
  constructor(el, { windowS = 20, periodS = 0.01, forceMax = 30, stimMax = 100, title = "" } = {}) {
    this.el = el;
    this.windowS = windowS;
    this.maxPoints = Math.ceil(windowS / periodS) + 10;
    this.forceMax = forceMax;
    this.stimMax = stimMax;
    this.title = title;
    this.pending = [];
    this.lastT = null;
    this.frame = null;
    this.restUntil = 0;
    this.drawn = 0;
    this.trialId = null;
    this.onVisibility = () => {
      if (!document.hidden) this.schedule();
    };
    document.addEventListener("visibilitychange", this.onVisibility);
    this.reset(null);
  }

  // A new picture for a trial. Times are drawn from the trial's start t0 (station time of its first tick);
  // without t0 the first sample received sets it.
  reset(trialId, { forceMax, stimMax, title, t0 = null } = {}) {
    this.trialId = trialId === null || trialId === undefined ? null : String(trialId);
    this.t0 = t0;
    if (forceMax) this.forceMax = forceMax;
    if (stimMax) this.stimMax = stimMax;
    if (title !== undefined) this.title = title;
    this.pending = [];
    this.lastT = null;
    this.drawn = 0;
    this.el.dataset.drawn = "0";
    const data = TRACES.map(([, name, line, yaxis]) => ({ name, x: [], y: [], mode: "lines", line, yaxis }));
    const layout = trialLayout({ forceMax: this.forceMax, stimMax: this.stimMax, xRange: [0, this.windowS],
      title: this.title });
    plotly().react(this.el, data, layout, { ...CONFIG, staticPlot: false });
    this.el.dataset.trialId = this.trialId ?? "";
    this.el.dataset.t0 = t0 ?? "";
  }

  setRanges({ forceMax, stimMax }) {
    if (forceMax) this.forceMax = forceMax;
    if (stimMax) this.stimMax = stimMax;
    plotly().relayout(this.el, { "yaxis.range": [0, this.forceMax], "yaxis2.range": [0, this.stimMax] });
  }

  // Keep only the newest window's worth while waiting for a frame (or while hidden).
  push(samples) {
    for (const s of samples) {
      if (this.trialId !== null && s.trial_id !== undefined && s.trial_id !== null
          && String(s.trial_id) !== this.trialId) continue;
      if (this.t0 === null) {
        this.t0 = s.t_s;
        this.el.dataset.t0 = String(s.t_s);
      }
      this.pending.push(s);
    }
    if (this.pending.length > this.maxPoints) this.pending.splice(0, this.pending.length - this.maxPoints);
    this.schedule();
  }

  schedule() {
    if (this.frame !== null || document.hidden || !this.pending.length) return;
    this.frame = requestAnimationFrame(() => this.draw());
  }

  draw() {
    this.frame = null;
    if (document.hidden || !this.pending.length) return;
    // On a slow machine a redraw can take longer than a frame: leave the page at least twice that time
    // for everything else (the e-stop's answer, the stream) before the next redraw.
    if (performance.now() < this.restUntil) {
      this.schedule();
      return;
    }
    const began = performance.now();
    const batch = this.pending;
    this.pending = [];
    const update = { x: TRACES.map(() => []), y: TRACES.map(() => []) };
    for (const s of batch) {
      TRACES.forEach(([key], i) => {
        update.x[i].push(s.t_s - this.t0);
        const v = s[key];
        update.y[i].push(v === null || v === undefined || Number.isNaN(v) ? null : v);
      });
    }
    this.lastT = batch[batch.length - 1].t_s - this.t0;
    const start = Math.max(0, this.lastT - this.windowS);
    // Slide the fixed-width window before extendTraces redraws, so that one redraw does both.
    const xaxis = this.el.layout.xaxis;
    xaxis.range = [start, Math.max(this.windowS, this.lastT)];
    xaxis.autorange = false;
    plotly().extendTraces(this.el, update, TRACES.map((_, i) => i), this.maxPoints);
    this.drawn += batch.length;
    this.el.dataset.drawn = String(this.drawn);
    const took = performance.now() - began;
    this.restUntil = took > 8 ? performance.now() + 2 * took : 0;
  }

  destroy() {
    if (this.frame !== null) cancelAnimationFrame(this.frame);
    document.removeEventListener("visibilitychange", this.onVisibility);
    try {
      plotly().purge(this.el);
    } catch {
      // plotly never drew here
    }
  }
}
