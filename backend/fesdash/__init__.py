"""fesdash: FES force-tracking sessions with hybrid ADRC (Huo et al., Electronics 2022, 11, 1727).

Packages, with the one-way dependencies of DESIGN.md section 1:
``science`` (pure numerics) <- ``devices`` <- ``runtime``; ``store``; ``reports``; ``api`` (composition root).
"""

__version__ = "0.1.0"
