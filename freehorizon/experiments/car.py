"""The paper's car experiment (Section V-B, Fig. 2 a-d): T* per case, cost vs T, the reference.

``run(case)`` returns a frozen :class:`CarExperiment`: the exact first-hitting-time search
(1-step resolution), the paper's 10-step grid sweep continued past T* to ``grid_to`` (the
curves past T*), and the infinite-horizon reference (horizon 500, no terminal cost).
``x0=`` replaces the case's start. The grid sweep's last horizon is ``grid_to`` (at most
``T_max``); by default :func:`default_grid_to`: 2 T* rounded up to the grid, at most T_max
(T_max where the exact search does not reach Omega_M), so the curves show as much past T* as
before it and a large T_max costs only the exact search. ``as_dict()`` is the summary that
``result.json`` holds; with ``checkpoint_dir`` a killed (or interrupted) run resumes from its
stored horizons; ``trajectory_csv`` is the plan at T* as CSV; the figures are
:mod:`freehorizon.report.plots.car`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from freehorizon._checks import as_vector, check_int
from freehorizon.experiments._common import check_car_case, plan_csv
from freehorizon.progress import Progress, ProgressEvent, report

if TYPE_CHECKING:  # JAX is imported once the arguments are checked (settings builds the problem)
    from freehorizon.horizon import HorizonResult
    from freehorizon.ilqr import Options, Solution
    from freehorizon.problem import Problem

GRID_STAGE = "grid sweep"  # the progress stage of the grid sweep (one event per solved horizon)


def default_grid_to(T_star: int | None, T_max: int, grid_step: int) -> int:
    """The grid sweep's last horizon by default: 2 T* rounded up to the grid, at most T_max (T_max without T*)."""
    if T_star is None:
        return T_max
    return min(T_max, grid_step * math.ceil(2 * T_star / grid_step))


@dataclasses.dataclass(frozen=True)
class CarExperiment:
    case: int | None  # None when ``x0`` gave the start
    exact: HorizonResult
    grid: HorizonResult  # grid sweep to grid_to (not stopped at the hit)
    T_star_grid: int | None
    reference: Solution
    seconds: dict
    x0: np.ndarray | None = None  # the start, when not a case's
    grid_to: int | None = None  # the grid sweep's last horizon asked for
    limits: dict = dataclasses.field(default_factory=dict)  # the given actuator limits (accel_max, steer_max)

    @property
    def label(self) -> str:
        """``case 1`` or ``x0 = (6, -6, 1.05, 10)``, for titles."""
        if self.x0 is None:
            return f"case {self.case}"
        return "x0 = (" + ", ".join(f"{v:g}" for v in self.x0) + ")"

    def as_dict(self) -> dict:
        """The summary written to ``result.json`` (plain values; ``to_jsonable`` converts the rest)."""
        e = self.exact
        return {
            "system": "car",
            "case": self.case,
            **({} if self.x0 is None else {"x0": [float(v) for v in self.x0]}),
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
            "grid_to": self.grid_to,
            "per_T_grid": self.grid.table,
            "seconds": self.seconds,
            **({"limits": {**self.limits, "max_abs_u": self.peak_inputs()}} if self.limits else {}),
        }

    def peak_inputs(self) -> list[float] | None:
        """The plan's max |a|, max |delta| at T* (None without a plan)."""
        sol = self.exact.solution
        return None if sol is None else [float(v) for v in abs(sol.us).max(axis=0)]

    def summary(self) -> str:
        """The lines ``freehorizon solve car`` prints."""
        e, lines = self.exact, []
        if self.limits:
            peak = self.peak_inputs()
            lines.append(f"  limits            {', '.join(f'{k} = {v:g}' for k, v in self.limits.items())}"
                         + ("" if peak is None else f"; the plan's max |a| {peak[0]:.4g}, max |delta| {peak[1]:.4g}"))
        return "\n".join([
            f"car {self.label}: {e.status.message}",
            *lines,
            f"  T* (1-step)       {e.T_star}",
            f"  T* (10-step grid) {self.T_star_grid}  (grid sweep to T = {self.grid_to})",
            f"  J^M               {e.J_M}",
            f"  phi(x_T*)         {e.phi_T_star}",
            f"  J reference       {self.reference.total_cost}  (T = {self.reference.T}, no terminal cost)",
            f"  check             {e.check.message}",
            f"  seconds           {self.seconds['total_with_compile']:.1f} (compilation included)",
        ])


@dataclasses.dataclass(frozen=True)
class CarSettings:
    """The checked arguments of :func:`run` (made by :func:`settings`), the car problem built once."""
    problem: Problem
    case: int | None  # None when ``x0`` gave the start
    x0: np.ndarray | None
    T_max: int
    grid_step: int
    grid_to: int | None
    reference_T: int
    limits: dict  # the given actuator limits, {"accel_max": A, "steer_max": D} (each when given)

    @property
    def name(self) -> str:
        """``car-case1[-accel<A>][-steer<D>]``, or ``car-x0_6_-6_1.05_10[...]`` for a given start."""
        if self.x0 is None:
            return self.problem.name
        return "car-x0_" + "_".join(f"{v:g}" for v in self.x0) + self.problem.name[len("car"):]


def settings(
    case: int = 1,
    *,
    x0=None,
    T_max: int = 150,
    grid_step: int = 10,
    grid_to: int | None = None,
    reference_T: int = 500,
    accel_max: float | None = None,
    steer_max: float | None = None,
) -> CarSettings:
    """Check :func:`run`'s arguments (each error names its argument) and build the car problem.

    ``x0`` replaces ``case``'s start. Every argument is checked before JAX is imported; the car
    itself checks its limits (:func:`~freehorizon.systems.car.car`) when the problem is built, last.
    """
    if x0 is not None:
        x0 = as_vector(x0, "x0", size=4)
        if not np.all(np.isfinite(x0)):
            raise ValueError(f"`x0` must be finite (p_x, p_y, theta, v); got {x0.tolist()}")
    else:
        check_car_case(case)
    check_int(grid_step, "grid_step", min=1)
    check_int(T_max, "T_max")
    if T_max < grid_step:
        raise ValueError(f"`T_max` must be >= {grid_step} (the grid sweep's step, its first horizon); got {T_max}")
    if grid_to is not None:
        check_int(grid_to, "grid_to")
        if not grid_step <= grid_to <= T_max:
            raise ValueError(f"`grid_to` must lie in [{grid_step} (the grid step), `T_max` = {T_max}] (the grid "
                             f"sweep stays within the search); got {grid_to}")
    check_int(reference_T, "reference_T", min=1)
    from freehorizon.systems.car import car

    problem = car(case, x0=x0, accel_max=accel_max, steer_max=steer_max)
    limits = {k: float(v) for k, v in (("accel_max", accel_max), ("steer_max", steer_max)) if v is not None}
    return CarSettings(problem, None if x0 is not None else case, x0, T_max, grid_step, grid_to, reference_T, limits)


def run(
    case: int | CarSettings = 1,
    *,
    options: Options | None = None,
    checkpoint_dir=None,
    progress: Progress | None = None,
    **arguments,
) -> CarExperiment:
    """The reference ("reference"), the exact search ("horizon") and the grid sweep ("grid sweep").

    ``case`` and ``arguments`` are :func:`settings`' (``x0``, ``T_max``, ``grid_step``,
    ``grid_to``, ``reference_T``, ``accel_max``, ``steer_max``), checked before anything is
    solved; or ``case`` is the :class:`CarSettings` it returned (then no ``arguments``).
    Each search sends one progress event per solved horizon. ``checkpoint_dir``: a folder for the
    per-T checkpoints of both searches (``exact/``, ``grid/``;
    :func:`~freehorizon.horizon.first_hitting_time`): a run killed or interrupted (Ctrl-C, a
    KeyboardInterrupt out of any search) and called again with the same arguments replays the
    stored horizons and returns the identical result (the reference is solved again,
    deterministically; another ``T_max`` or ``grid_to`` extends or cuts the replayed sweeps).
    """
    from freehorizon.horizon import Rule, first_hitting_time, reference_solve

    if isinstance(case, CarSettings) and arguments:
        raise ValueError(f"`case` is checked settings already; pass no other arguments (got {sorted(arguments)})")
    s = case if isinstance(case, CarSettings) else settings(case, **arguments)
    problem, T_max, grid_step = s.problem, s.T_max, s.grid_step
    folder = None if checkpoint_dir is None else Path(checkpoint_dir)
    t0 = time.perf_counter()
    report(progress, "reference", 0, 1, f"T = {s.reference_T}, phi = 0")
    reference = reference_solve(problem, s.reference_T, options=options)
    report(progress, "reference", 1, 1, f"J = {reference.total_cost:.6g}")
    t1 = time.perf_counter()
    # The searches share the reference: the rule's reference start and the check use it.
    exact = first_hitting_time(problem, T_max, reference=reference, options=options,
                               checkpoint_dir=None if folder is None else folder / "exact", progress=progress)
    t2 = time.perf_counter()
    last = default_grid_to(exact.T_star, T_max, grid_step) if s.grid_to is None else s.grid_to
    report(progress, GRID_STAGE, 0, last // grid_step, f"T = {grid_step}, {2 * grid_step}, ... <= {last}")
    grid = first_hitting_time(problem, last, rule=Rule(grid_step=grid_step), stop_at_hit=False,
                              reference=reference, options=options,
                              checkpoint_dir=None if folder is None else folder / "grid",
                              progress=None if progress is None else _as_stage(progress, GRID_STAGE))
    t3 = time.perf_counter()
    return CarExperiment(
        case=s.case,
        exact=exact,
        grid=grid,
        T_star_grid=grid.T_star,
        reference=reference,
        seconds={"reference": t1 - t0, "exact_search": t2 - t1, "grid_sweep": t3 - t2,
                 "total_with_compile": time.perf_counter() - t0},
        x0=s.x0,
        grid_to=last,
        limits=s.limits,
    )


def _as_stage(progress: Progress, stage: str) -> Progress:
    """``progress`` receiving a search's events under ``stage`` (its own bar, not the exact search's)."""
    def renamed(event: ProgressEvent) -> None:
        progress(dataclasses.replace(event, stage=stage))
    return renamed


def trajectory_csv(exp: CarExperiment) -> str:
    """The plan at T*: one row per k = 0..T*, columns k, p_x, p_y, theta, v, a, delta (u empty at k = T*)."""
    return plan_csv(exp.exact.solution, ("p_x", "p_y", "theta", "v"), ("a", "delta"))
