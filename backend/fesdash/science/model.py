"""The modified Hammerstein model of the stimulated biceps (paper sec. 2.2.1, MATH.md section 1):

    u --> [ IRC f(u) ] --w--> [ LAD G_L(s) ] --> [ EMD e^(-tau s) ] --> F

JSON (DESIGN.md section 5): ``{"irc": {...}, "lad": {"b0", "a1", "a0"}, "tau": s}``. A file may also carry
an identification's report keys (``order``, ``t_min``, ``t_max``, ``f_max``, ``fit_table``, ``fit_percent``,
``tau_paper_rule``), which are derived and so ignored on load; any other unknown key is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fesdash.science.irc import Irc, ModelError, PolynomialIrc, SigmoidIrc, check_number, irc_from_json
from fesdash.science.lad import Lad

__all__ = ["HammersteinModel", "ModelError", "MODEL_KEYS", "REPORT_KEYS_MODEL"]

MODEL_KEYS = frozenset({"irc", "lad", "tau"})
#: top-level report keys of an identification result; ignored on load.
REPORT_KEYS_MODEL = frozenset({"tau_paper_rule"})


@dataclass(frozen=True, slots=True)
class HammersteinModel:
    irc: Irc
    lad: Lad
    tau_s: float

    def __post_init__(self) -> None:
        if not isinstance(self.irc, (PolynomialIrc, SigmoidIrc)):
            raise ModelError(f"irc: expected a PolynomialIrc or SigmoidIrc, got {type(self.irc).__name__}")
        if not isinstance(self.lad, Lad):
            raise ModelError(f"lad: expected a Lad, got {type(self.lad).__name__}")
        object.__setattr__(self, "tau_s", check_number(self.tau_s, "tau", non_negative=True))

    def delay_samples(self, period_s: float) -> int:
        """The electromechanical delay in whole periods, ``round(tau / h)`` (MATH.md section 1)."""
        h = check_number(period_s, "period_s", positive=True)
        return int(round(self.tau_s / h))

    @property
    def f_max_n(self) -> float:
        """The largest static force, ``f_max`` of the IRC times the LAD's DC gain."""
        return self.irc.f_max_n * self.lad.dc_gain

    def with_irc(self, irc: Irc) -> HammersteinModel:
        return HammersteinModel(irc, self.lad, self.tau_s)

    def to_json(self) -> dict:
        return {"irc": self.irc.to_json(), "lad": self.lad.to_json(), "tau": self.tau_s}

    @classmethod
    def from_json(cls, d: Any, *, extra_keys: frozenset[str] | set[str] = frozenset()) -> HammersteinModel:
        """The model of a model file, or a ``ModelError`` whose message starts with the bad key.

        ``extra_keys`` are further top-level keys the caller handles itself (a participant file's
        ``tolerated_max`` and so on); they are neither refused nor read here.
        """
        if not isinstance(d, dict):
            raise ModelError(f"model: expected a JSON object with irc, lad and tau, got {type(d).__name__}")
        unknown = sorted(set(d) - MODEL_KEYS - REPORT_KEYS_MODEL - set(extra_keys))
        if unknown:
            raise ModelError(f"{unknown[0]}: unknown key")
        for name in ("irc", "lad", "tau"):
            if name not in d:
                raise ModelError(f"{name}: missing")
        irc = irc_from_json(d["irc"])
        lad = Lad.from_json(d["lad"])
        tau = check_number(d["tau"], "tau")
        if tau < 0:
            raise ModelError(f"tau: the electromechanical delay cannot be negative, got {tau!r}")
        return cls(irc, lad, tau)
