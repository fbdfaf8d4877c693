"""The paper's car experiment (Section V-B, Fig. 2 a-d): T* per case, cost vs T, the reference.

``run(case)`` returns a frozen :class:`CarExperiment`: the exact first-hitting-time search
(1-step resolution), the paper's 10-step grid sweep continued to ``T_max`` (the curves past
T*), and the infinite-horizon reference (horizon 500, no terminal cost). ``save`` writes a
results folder: ``result.json``, ``trajectory.csv`` and the figures.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

from freehorizon.horizon import HorizonResult, first_hitting_time, reference_solve
from freehorizon.ilqr import Options, Solution
from freehorizon.systems.car import car


@dataclasses.dataclass(frozen=True)
class CarExperiment:
    case: int
    exact: HorizonResult
    grid: HorizonResult  # grid sweep to T_max (not stopped at the hit)
    T_star_grid: int | None
    reference: Solution
    seconds: dict

    def summary(self) -> dict:
        e = self.exact
        return {
            "system": "car",
            "case": self.case,
            "T_star": e.T_star,
            "T_star_grid": self.T_star_grid,
            "J_M": e.J_M,
            "phi_T_star": e.phi_T_star,
            "status": e.status.value,
            "J_reference": self.reference.total_cost,
            "reference_T": self.reference.T,
            "M": e.M,
            "T_max": e.T_max,
            "per_T": e.per_T(),
            "per_T_grid": self.grid.per_T(),
            "seconds": self.seconds,
        }


def run(
    case: int = 1,
    *,
    T_max: int = 150,
    grid_step: int = 10,
    reference_T: int = 500,
    options: Options | None = None,
    progress: Callable | None = None,
) -> CarExperiment:
    problem = car(case)
    t0 = time.perf_counter()
    exact = first_hitting_time(problem, T_max, options=options, progress=progress)
    t1 = time.perf_counter()
    grid = first_hitting_time(problem, T_max, mode="grid", grid_step=grid_step, stop_at_hit=False, options=options)
    t2 = time.perf_counter()
    reference = reference_solve(problem, reference_T, options=options)
    t3 = time.perf_counter()
    return CarExperiment(
        case=case,
        exact=exact,
        grid=grid,
        T_star_grid=grid.T_star,
        reference=reference,
        seconds={"exact_search": t1 - t0, "grid_sweep": t2 - t1, "reference": t3 - t2},
    )


def save(exp: CarExperiment, out: Path) -> dict:
    """Write result.json, trajectory.csv and the figures into ``out``; return the summary."""
    from freehorizon import plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = exp.summary()
    (out / "result.json").write_text(json.dumps(summary, indent=1))
    sol = exp.exact.solution
    with open(out / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["k", "p_x", "p_y", "theta", "v", "a", "delta"])
        for k in range(sol.T + 1):
            u = sol.us[k] if k < sol.T else ["", ""]
            w.writerow([k, *sol.xs[k], *u])
    plots.cost_vs_T(exp.exact.table, exp.grid.table, exp.reference.total_cost, out / "total_cost.png",
                    title=f"Car case {exp.case}: total cost vs T")
    plots.terminal_cost_vs_T(exp.exact.table, exp.grid.table, exp.exact.M, out / "terminal_cost.png",
                             title=f"Car case {exp.case}: terminal cost vs T")
    plots.car_path(sol.xs, exp.reference.xs, out / "path.png", title=f"Car case {exp.case}: path (T* = {sol.T})")
    return summary
