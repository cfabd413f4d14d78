"""Plotly figures and CSV/JSON exports of trials.

May import ``fesdash.store`` and plotly.
"""
