"""The identification's result: the model, the paper's Table 1, both delay estimates and the fit figures."""

from __future__ import annotations

from dataclasses import dataclass, field

from fesdash.science.identification.irc_fit import FitRow
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel


@dataclass(frozen=True)
class IdentificationResult:
    """``model`` uses the model-based tau; ``tau_paper_rule_s`` is the paper's 10 % rule (None when the
    input had no step from rest). ``fit_percent`` is on the held-out tail of the data (the last
    ``validation_fraction``), ``fit_percent_train`` on the rows fitted."""

    model: HammersteinModel
    tau_paper_rule_s: float | None
    fit_table: tuple[FitRow, ...]
    order: int
    fit_percent: float
    fit_percent_train: float
    mode: str                                  # "full" or "irc" (quick identification)
    n_train: int
    n_validation: int
    initial_lad: Lad | None = None             # the ARX starting guess (full mode)
    details: dict = field(default_factory=dict)

    @property
    def tau_s(self) -> float:
        return self.model.tau_s

    def to_json(self) -> dict:
        """Exactly the ``"identification"`` object of ``session-sim --json`` (DESIGN.md section 5), plus the
        IRC's ``u_max`` (the largest intensity in the data: the range the polynomial is trusted on)."""
        irc = self.model.irc
        lad = self.model.lad
        return {
            "tau": self.model.tau_s,
            "tau_paper_rule": self.tau_paper_rule_s,
            "irc": {
                "kind": "polynomial",
                "order": self.order,
                "coefficients": list(irc.coefficients),
                "u_max": irc.u_max,
                "t_min": irc.t_min,
                "t_max": irc.t_max,
                "f_max": irc.f_max_n,
                "fit_table": [row.to_json() for row in self.fit_table],
            },
            "lad": {"b0": lad.b0, "a1": lad.a1, "a0": lad.a0, "fit_percent": self.fit_percent},
        }
