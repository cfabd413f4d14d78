"""IRC fits of order 1 to 5 through the dynamics, the paper's Table 1, and the order-selection rule.

With the LAD and the delay fixed, each order's fit is linear least squares in the coefficients (see
``hammerstein``) inside a one-dimensional search for the dead zone ``t_min``; the flat top follows the
polynomial's peak (a fixed point: refit until the peak stays). Table 1's figures are on the force the fit
explains (paper eq. 4 and Table 1): R-square ``1 - SS_res / SS_tot``, adjusted R-square with ``n - q - 1``
degrees of freedom, RMSE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from fesdash.science.identification.hammerstein import FitRows, IrcShape, filtered_basis, peak_clamp, solve
from fesdash.science.lad import Lad

#: order-selection rule: the smallest order whose RMSE is within this fraction of the best order's RMSE.
ORDER_RULE_TOLERANCE = 0.05
MAX_ORDER = 5


@dataclass(frozen=True, slots=True)
class FitRow:
    """One row of the paper's Table 1."""

    order: int
    r2: float
    adj_r2: float
    rmse: float

    def to_json(self) -> dict:
        return {"order": self.order, "r2": self.r2, "adj_r2": self.adj_r2, "rmse": self.rmse}


@dataclass(frozen=True, slots=True)
class IrcFit:
    shape: IrcShape
    coefficients: np.ndarray
    sse: float
    row: FitRow


def table_row(order: int, sse: float, y_rows: np.ndarray) -> FitRow:
    n = y_rows.size
    ss_tot = float(np.sum((y_rows - y_rows.mean()) ** 2))
    r2 = 1.0 - sse / ss_tot if ss_tot > 0 else float("nan")
    dof = n - order - 1
    adj = 1.0 - (1.0 - r2) * (n - 1) / dof if dof > 0 else float("nan")
    return FitRow(order, r2, adj, float(np.sqrt(sse / n)))


def sse_for(u: np.ndarray, y: np.ndarray, rows: FitRows, lad: Lad, d: int, period_s: float,
            shape: IrcShape) -> tuple[float, np.ndarray]:
    fit = solve(filtered_basis(u, shape, lad, period_s), d, y, rows)
    return fit.sse, fit.coefficients


def fit_irc_order(u: np.ndarray, y: np.ndarray, rows: FitRows, lad: Lad, d: int, period_s: float,
                  order: int, t_min_start: float | None, u_top: float, *, coarse: int = 10) -> IrcFit:
    """The order-``order`` IRC with the best dead zone, LAD and delay fixed.

    The dead zone is searched globally first (a coarse grid over ``[0, 0.6 u_top]``, plus the starting
    value), then refined by bounded Brent around the best point: the error has local minima in ``t_min``
    (the paper participant's flat stretch near u = 30 is one).
    """
    clamp = u_top
    t_min = None if t_min_start is None else float(np.clip(t_min_start, 0.0, 0.6 * u_top))
    for _ in range(4):  # bounded fixed point on the flat top
        scale = max(clamp, 1.0)

        def cost(tm: float, clamp: float = clamp, scale: float = scale) -> float:
            return sse_for(u, y, rows, lad, d, period_s, IrcShape(tm, clamp, scale, order))[0]

        grid = list(np.linspace(0.0, min(0.6 * u_top, clamp - 0.1 * u_top), coarse))
        if t_min is not None:
            grid.append(t_min)
        costs = [cost(t) for t in grid]
        best = float(grid[int(np.argmin(costs))])
        step = grid[1] - grid[0]
        lo, hi = max(0.0, best - step), min(best + step, clamp - 0.05 * u_top)
        res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4 * u_top})
        t_min = float(res.x) if res.fun <= min(costs) else best
        shape = IrcShape(t_min, clamp, scale, order)
        sse, coef = sse_for(u, y, rows, lad, d, period_s, shape)
        new_clamp = max(peak_clamp(coef, shape, u_top), t_min + 0.1 * u_top)
        if abs(new_clamp - clamp) <= 1e-3 * u_top:
            break
        clamp = new_clamp
    shape = IrcShape(t_min, clamp, max(clamp, 1.0), order)
    fit = solve(filtered_basis(u, shape, lad, period_s), d, y, rows)
    return IrcFit(shape, fit.coefficients, fit.sse, table_row(order, fit.sse_unweighted, y[rows.slice]))


def fit_table(u: np.ndarray, y: np.ndarray, rows: FitRows, lad: Lad, d: int, period_s: float,
              t_min_start: float | None, u_top: float, max_order: int = MAX_ORDER) -> list[IrcFit]:
    """Fits of order 1..max_order (Table 1), each from the same starting dead zone."""
    return [fit_irc_order(u, y, rows, lad, d, period_s, q, t_min_start, u_top)
            for q in range(1, max_order + 1)]


def select_order(fits: list[IrcFit], tolerance: float = ORDER_RULE_TOLERANCE) -> IrcFit:
    """The stated rule: the smallest order whose RMSE is within ``tolerance`` (5 %) of the best order's
    (the paper chose 4 because 5 added nothing). On clean synthetic data adjusted R-squares all sit near
    0.999, where a rule on their absolute difference (MATH.md's example, 0.002) would accept an order
    with several times the residual; a relative rule on the residual does not."""
    best = min(f.row.rmse for f in fits)
    return next(f for f in fits if f.row.rmse <= (1.0 + tolerance) * best)
