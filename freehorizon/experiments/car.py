"""The paper's car experiment (Section V-B, Fig. 2 a-d): T* per case, cost vs T, the reference.

``run(case)`` returns a frozen :class:`CarExperiment`: the exact first-hitting-time search
(1-step resolution), the paper's 10-step grid sweep continued to ``T_max`` (the curves past
T*), and the infinite-horizon reference (horizon 500, no terminal cost). ``as_dict()`` is the
summary that ``result.json`` holds; with ``checkpoint_dir`` a killed run resumes from its stored
horizons; ``trajectory_csv`` is the plan at T* as CSV; the figures are
:mod:`freehorizon.report.plots.car`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import time
from pathlib import Path

from freehorizon._checks import check_int
from freehorizon.horizon import HorizonResult, Rule, first_hitting_time, reference_solve
from freehorizon.ilqr import Options, Solution
from freehorizon.progress import Progress, report
from freehorizon.systems.car import car


@dataclasses.dataclass(frozen=True)
class CarExperiment:
    case: int
    exact: HorizonResult
    grid: HorizonResult  # grid sweep to T_max (not stopped at the hit)
    T_star_grid: int | None
    reference: Solution
    seconds: dict

    def as_dict(self) -> dict:
        """The summary written to ``result.json`` (plain values; ``to_jsonable`` converts the rest)."""
        e = self.exact
        return {
            "system": "car",
            "case": self.case,
            "T_star": e.T_star,
            "T_star_grid": self.T_star_grid,
            "J_M": e.J_M,
            "phi_T_star": e.phi_T_star,
            "status": e.status,
            "check": e.check.message,
            "J_reference": self.reference.total_cost,
            "reference_T": self.reference.T,
            "M": e.M,
            "T_max": e.T_max,
            "per_T": e.table,
            "per_T_grid": self.grid.table,
            "seconds": self.seconds,
        }


def run(
    case: int = 1,
    *,
    T_max: int = 150,
    grid_step: int = 10,
    reference_T: int = 500,
    accel_max: float | None = None,
    steer_max: float | None = None,
    options: Options | None = None,
    checkpoint_dir=None,
    progress: Progress | None = None,
) -> CarExperiment:
    """The exact search (events of stage "horizon"), the grid sweep ("grid sweep") and the reference.

    ``checkpoint_dir``: a folder for the per-T checkpoints of both searches (``exact/``,
    ``grid/``; :func:`~freehorizon.horizon.first_hitting_time`): a killed run called again with
    the same arguments replays the stored horizons and returns the identical result (the
    reference is solved again, deterministically). ``T_max`` must reach the grid's first
    horizon, ``grid_step``; it is checked before anything is solved. ``accel_max``,
    ``steer_max``: the actuator limits of :func:`~freehorizon.systems.car.car` (None: unbounded).
    """
    problem = car(case, accel_max=accel_max, steer_max=steer_max)
    check_int(grid_step, "grid_step", min=1)
    check_int(T_max, "T_max", min=grid_step)
    check_int(reference_T, "reference_T", min=1)
    folder = None if checkpoint_dir is None else Path(checkpoint_dir)
    t0 = time.perf_counter()
    report(progress, "reference", 0, 1, f"T = {reference_T}, phi = 0")
    reference = reference_solve(problem, reference_T, options=options)
    report(progress, "reference", 1, 1, f"J = {reference.total_cost:.6g}")
    t1 = time.perf_counter()
    # The searches share the reference: the rule's reference start and the check use it.
    exact = first_hitting_time(problem, T_max, reference=reference, options=options,
                               checkpoint_dir=None if folder is None else folder / "exact", progress=progress)
    t2 = time.perf_counter()
    report(progress, "grid sweep", 0, 1, f"T = {grid_step}, {2 * grid_step}, ... <= {T_max}")
    grid = first_hitting_time(problem, T_max, rule=Rule(grid_step=grid_step), stop_at_hit=False,
                              reference=reference, options=options,
                              checkpoint_dir=None if folder is None else folder / "grid")
    t3 = time.perf_counter()
    report(progress, "grid sweep", 1, 1, f"T* on the grid: {grid.T_star}")
    return CarExperiment(
        case=case,
        exact=exact,
        grid=grid,
        T_star_grid=grid.T_star,
        reference=reference,
        seconds={"reference": t1 - t0, "exact_search": t2 - t1, "grid_sweep": t3 - t2},
    )


def trajectory_csv(exp: CarExperiment) -> str:
    """The plan at T*: one row per k = 0..T*, columns k, p_x, p_y, theta, v, a, delta (u empty at k = T*)."""
    sol = exp.exact.solution
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(["k", "p_x", "p_y", "theta", "v", "a", "delta"])
    for k in range(sol.T + 1):
        u = sol.us[k] if k < sol.T else ["", ""]
        w.writerow([k, *sol.xs[k], *u])
    return text.getvalue()
