"""Identification of the modified Hammerstein model (paper sec. 2.2.2, MATH.md section 2).

- ``experiments``: the input sequences (steps with rests, the slow sine sweep);
- ``tau``: the paper's 10 % rule and the model-based delay;
- ``hammerstein``: the joint Hammerstein fit's linear core (IRC coefficients through the dynamics);
- ``irc_fit``: orders 1..5, Table 1, the order rule;
- ``lad_fit``: ARX starting guess and output-error refinement, unit-DC-gain LAD;
- ``noise``: the force's noise variance (input disturbance only while stimulating) for weighting;
- ``identify``: ``identify`` (full) and ``identify_irc`` (quick), returning ``IdentificationResult``.
"""

from fesdash.science.identification.experiments import (
    identification_experiment,
    sine_sweep_experiment,
    step_experiment,
)
from fesdash.science.identification.identify import identify, identify_irc
from fesdash.science.identification.irc_fit import ORDER_RULE_TOLERANCE, FitRow
from fesdash.science.identification.result import IdentificationResult
from fesdash.science.identification.tau import tau_paper_rule

__all__ = [
    "FitRow",
    "IdentificationResult",
    "ORDER_RULE_TOLERANCE",
    "identification_experiment",
    "identify",
    "identify_irc",
    "sine_sweep_experiment",
    "step_experiment",
    "tau_paper_rule",
]
