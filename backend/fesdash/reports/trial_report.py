"""``GET /api/trials/{id}/report``: one self-contained HTML page (plotly.js inlined, no network needed)
with the trial's figures and its statistics table."""

from __future__ import annotations

import html
import json
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.io import to_html
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

#: What each statistic means (paper Tables 2-5; MATH.md section 4).
METRIC_LABELS = {"max": ("max |e|", "N"), "mean": ("mean |e|", "N"), "mode": ("mode |e|", "N"),
                 "std": ("std |e|", "N"), "rmse": ("RMSE", "N"), "overshoot": ("overshoot", "%"),
                 "rise_time_s": ("rise time", "s"), "settling_time_s": ("settling time", "s"),
                 "window_s": ("steady-state window", "s"),
                 # the stimulation after the gate on the same window (issue 12; not in the paper)
                 "stimulation_std_percent": ("stimulation std", "% of the ceiling"),
                 "stimulation_activity_percent": ("stimulation activity (RMS tick-to-tick change)",
                                                  "% of the ceiling"),
                 "stimulation_at_zero_fraction": ("stimulation at 0", "fraction of the window's ticks"),
                 "stimulation_at_ceiling_fraction": ("stimulation at >= 99 % of the ceiling",
                                                     "fraction of the window's ticks")}


def _nan_to_none(values: np.ndarray) -> list:
    return [None if v != v else v for v in values.tolist()]


def trial_figure(samples: dict[str, np.ndarray], title: str) -> go.Figure:
    t = samples["t_s"] - (samples["t_s"][0] if len(samples["t_s"]) else 0.0)
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.08,
                        subplot_titles=("Force (N)", "Stimulation (device units)"))
    fig.add_trace(go.Scatter(x=t.tolist(), y=_nan_to_none(samples["reference_n"]), name="reference",
                             line={"dash": "dash", "color": "#444"}), row=1, col=1)
    fig.add_trace(go.Scatter(x=t.tolist(), y=_nan_to_none(samples["force_n"]), name="force",
                             line={"color": "#0072B2"}), row=1, col=1)
    if np.isfinite(samples["z1"]).any():
        fig.add_trace(go.Scatter(x=t.tolist(), y=_nan_to_none(samples["z1"]), name="ESO z1",
                                 line={"color": "#E69F00", "width": 1}), row=1, col=1)
    fig.add_trace(go.Scatter(x=t.tolist(), y=_nan_to_none(samples["stimulation"]), name="stimulation",
                             line={"color": "#009E73"}), row=2, col=1)
    fig.add_trace(go.Scatter(x=t.tolist(), y=_nan_to_none(samples["command"]), name="command (before gate)",
                             line={"color": "#CC79A7", "width": 1, "dash": "dot"}), row=2, col=1)
    fig.update_layout(title=title, height=640, template="plotly_white", legend={"orientation": "h"})
    fig.update_xaxes(title_text="time (s)", row=2, col=1)
    return fig


def _metrics_table(metrics: dict[str, Any] | None) -> str:
    if not metrics:
        return "<p>No statistics (not a completed tracking trial).</p>"
    rows = []
    for key, (label, unit) in METRIC_LABELS.items():
        if key in metrics:
            value = metrics[key]
            text = "-" if value is None else (f"{value[0]:g} to {value[1]:g}" if isinstance(value, list)
                                              else f"{value:.4g}")
            rows.append(f"<tr><th scope='row'>{html.escape(label)}</th><td>{html.escape(text)}</td>"
                        f"<td>{html.escape(unit)}</td></tr>")
    return ("<table><caption>Tracking error e = reference - force, and the stimulation, on the steady-state "
            "window</caption>"
            "<thead><tr><th>statistic</th><th>value</th><th>unit</th></tr></thead><tbody>"
            + "".join(rows) + "</tbody></table>")


def _time(t_s: float | None) -> str:
    return "" if t_s is None else f"{t_s:.2f}"


def report_html(meta: dict[str, Any], samples: dict[str, np.ndarray], events: list[dict[str, Any]]) -> str:
    kind = meta["kind"].replace("_", " ")
    title = f"Trial {meta['trial_id']} ({kind}) of participant {meta['participant_code']}"
    figure = trial_figure(samples, title)
    figure_html = to_html(figure, include_plotlyjs=False, full_html=False, div_id="trial-figure")
    event_rows = "".join(
        f"<tr><td>{_time(e.get('t_s'))}</td><td>{html.escape(str(e['kind']))}</td>"
        f"<td>{html.escape(str(e.get('reason') or ''))}</td></tr>" for e in events)
    params = html.escape(json.dumps(meta.get("parameters"), indent=2, sort_keys=True, default=str))
    model = html.escape(json.dumps(meta.get("model"), indent=2, sort_keys=True, default=str))
    reason = " - " + html.escape(meta["reason"]) if meta.get("reason") else ""
    pain = meta.get("pain_rating") if meta.get("pain_rating") is not None else "not given"
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:system-ui,sans-serif;margin:2rem;max-width:1100px}}table{{border-collapse:collapse;
margin:1rem 0}}th,td{{border:1px solid #ccc;padding:.3rem .6rem;text-align:left}}pre{{background:#f6f6f6;
padding:.6rem;overflow:auto}}</style>
<script>{get_plotlyjs()}</script></head>
<body><h1>{html.escape(title)}</h1>
<p>Status: <strong>{html.escape(str(meta['status']))}</strong>{reason}. Started
{html.escape(str(meta['started_at']))}; {meta['sample_count']} samples; pain rating {pain}.</p>
{figure_html}
<h2>Statistics</h2>{_metrics_table(meta.get('metrics'))}
<h2>Events</h2><table><thead><tr><th>t (s)</th><th>event</th><th>reason</th></tr></thead>
<tbody>{event_rows}</tbody></table>
<h2>Notes</h2><p>{html.escape(meta.get('notes') or '')}</p>
<h2>Parameters</h2><pre>{params}</pre><h2>Model</h2><pre>{model}</pre>
<p>Generated by fesdash.</p></body></html>"""
