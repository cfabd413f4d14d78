"""The plotly figure of ``fesdash simulate --plot``: reference, force and the observer's estimate of it
(top), stimulation command and what the gate let through (bottom), the steady-state window shaded."""

from __future__ import annotations

from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots


def simulation_figure(run: Any, title: str = "") -> go.Figure:
    """``run`` is a ``fesdash.science.closed_loop.TrialRun``."""
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.07, row_heights=[0.62, 0.38],
                        subplot_titles=("force (N)", "stimulation (device units)"))
    t = run.t_s
    fig.add_trace(go.Scatter(x=t, y=run.reference_n, name="reference",
                             line={"color": "black", "dash": "dash"}), row=1, col=1)
    fig.add_trace(go.Scatter(x=t, y=run.force_n, name="force (measured)", line={"color": "#1f77b4"}),
                  row=1, col=1)
    if np.any(np.isfinite(run.z1)):
        fig.add_trace(go.Scatter(x=t, y=run.z1, name="observer z1", line={"color": "#ff7f0e", "width": 1}),
                      row=1, col=1)
    fig.add_trace(go.Scatter(x=t, y=run.command, name="command", line={"color": "#999999", "width": 1}),
                  row=2, col=1)
    fig.add_trace(go.Scatter(x=t, y=run.stimulation, name="stimulation (after the gate)",
                             line={"color": "#2ca02c"}), row=2, col=1)
    start, end = run.window_s
    for row in (1, 2):
        fig.add_vrect(x0=start, x1=end, fillcolor="#dddddd", opacity=0.25, line_width=0, row=row, col=1)
    m = run.metrics
    subtitle = (f"steady state [{start:g}, {end:g}] s: mean |e| {m.mean:.3f} N, max {m.max:.3f} N, "
                f"std {m.std:.3f} N")
    fig.update_layout(title={"text": f"{title}<br><sup>{subtitle}</sup>" if title else subtitle},
                      height=640, legend={"orientation": "h", "y": -0.12}, template="plotly_white")
    fig.update_xaxes(title_text="time (s)", row=2, col=1)
    return fig


def write_simulation_html(run: Any, path: str, title: str = "") -> None:
    """A self-contained HTML page (plotly.js inlined: it must open on a clinic network without internet)."""
    simulation_figure(run, title).write_html(path, include_plotlyjs=True, full_html=True)
