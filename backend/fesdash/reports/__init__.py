"""Plotly figures and CSV/JSON exports of trials."""
