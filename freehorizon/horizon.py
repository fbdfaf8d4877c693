"""AC-OCP and D-ACOCP: the free final time as the first hitting time of Omega_M.

The problem (paper eq. (ACOCP); ``beta < 1`` gives eq. (D-ACOCP)):

    J^M(x0) = min over T, us   sum_{k<T} beta^k c(xs[k], us[k]) + beta^T max(phi(xs[T]), M)
              subject to       xs[k+1] = f(xs[k], us[k]),  xs[0] = x0,  phi(xs[T]) <= M

By Lemma 2 the optimal T is the first hitting time T* = min {T : phi(x^T_T) <= M}, where x^T is
the FH-OCP solution at horizon T (:func:`freehorizon.ilqr.solve`). So the search is over T.

**The rule that defines x^T.** iLQR finds a local optimum that depends on its initial guess,
and on the car phi(x^T_T) is not monotone in T, so T* is only defined together with a rule
for initializing every horizon. This module's rule (``warm="previous"``):

    us_init(T_min) = 0;   us_init(T) = [us^(T-1), 0]   (the solution at T-1, one zero appended)

-- the authors' rule (previous solution padded with zeros) at a 1-step stride.

**Why the search is exact.** ``first_hitting_time`` solves T = T_min, T_min + 1, ... in order
under that rule and stops at the first T with phi(x^T_T) <= M. Every horizon below T* is
solved and checked; none is skipped, so no hit can be missed, whatever the shape of
phi(x^T_T) in T (bisection or galloping would assume monotonicity, which is false here).
Because the rule makes x^T depend on x^(T-1), "brute force with the same warm start" is this
same scan continued to T_max, and it gives the same T* by construction; the tests also compare
with *cold* solves (every T from zero controls). The speed comes from the warm start (the
(T-1) optimum is close to the T optimum: a few iterations instead of dozens) and from stopping
at T*, not from skipping horizons. All horizons share one compiled program (``capacity=T_max``).

``mode="grid"`` is the paper's procedure: T = step, 2 step, ... each warm-started from the
previous grid solution padded with zeros; T*_grid is the first grid T that hits.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Callable

import jax.numpy as jnp
import numpy as np

from freehorizon.ilqr import Options, Solution, Status, solve
from freehorizon.problem import Problem


class HorizonStatus(enum.Enum):
    REACHED = "reached"
    NOT_REACHED = "not_reached"
    UNCONVERGED = "unconverged"

    @property
    def message(self) -> str:
        return {
            HorizonStatus.REACHED: "Omega_M reached: T* is the first hitting time under the warm-start rule.",
            HorizonStatus.NOT_REACHED: (
                "Omega_M was not reached within T_max: no FH-OCP solution with T <= T_max ends in "
                "{phi <= M}. Increase `T_max`, or enlarge `M`."
            ),
            HorizonStatus.UNCONVERGED: (
                "A hit was found but iLQR did not converge at T*: the hit is not certified. "
                "Increase `Options.max_iter` or loosen `Options.rtol`."
            ),
        }[self]


@dataclasses.dataclass(frozen=True)
class HorizonRow:
    """One solved horizon: J_T = FH-OCP total cost, phi_T = phi(x_T), iLQR iterations and status."""

    T: int
    J_T: float
    phi_T: float
    running: float
    iterations: int
    status: str

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class HorizonResult:
    """The AC-OCP solution.

    T_star: first hitting time (None if not reached). J_M: sum_{k<T*} beta^k c + beta^T* max(phi, M)
    (None if not reached). solution: the FH-OCP Solution at T* (or at the last T solved when not
    reached). table: every horizon solved, in order.
    """

    T_star: int | None
    J_M: float | None
    solution: Solution
    table: tuple[HorizonRow, ...]
    status: HorizonStatus
    mode: str
    T_max: int
    M: float
    beta: float

    @property
    def phi_T_star(self) -> float | None:
        return None if self.T_star is None else self.solution.terminal_cost

    @property
    def message(self) -> str:
        return self.status.message

    def per_T(self) -> list[dict]:
        return [row.as_dict() for row in self.table]


def extend_controls(us: np.ndarray, T: int) -> np.ndarray:
    """us [T', m] -> [T, m], padding with zeros (or truncating): the warm-start rule."""
    us = np.asarray(us)
    out = np.zeros((T, us.shape[1]))
    n = min(T, us.shape[0])
    out[:n] = us[:n]
    return out


def acocp_cost(solution: Solution, M: float) -> float:
    """sum_{k<T} beta^k c + beta^T max(phi(x_T), M): the objective of eq. (ACOCP) / (D-ACOCP)."""
    return solution.running_cost + solution.beta**solution.T * max(solution.terminal_cost, M)


def _check_horizons(T_max, T_min):
    for name, value in (("T_max", T_max), ("T_min", T_min)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"`{name}` must be an integer; got {value!r}")
    if T_min < 1:
        raise ValueError(f"`T_min` must be >= 1; got {T_min}")
    if T_max < T_min:
        raise ValueError(f"`T_max` must be >= T_min = {T_min} (and >= 1); got {T_max}")


def first_hitting_time(
    problem: Problem,
    T_max: int,
    *,
    mode: str = "exact",
    grid_step: int = 10,
    T_min: int = 1,
    stop_at_hit: bool = True,
    warm: str = "previous",
    options: Options | None = None,
    progress: Callable[[int, HorizonRow], None] | None = None,
) -> HorizonResult:
    """Solve AC-OCP (or D-ACOCP when ``problem.beta < 1``) by the first-hitting-time search.

    Args:
      problem: the Problem; ``problem.M`` defines Omega_M.
      T_max: the largest horizon tried (>= 1).
      mode: ``"exact"`` (every T from T_min, 1-step resolution) or ``"grid"`` (T = grid_step,
        2 grid_step, ...: the paper's sweep).
      grid_step: the grid spacing in grid mode.
      T_min: the first horizon tried in exact mode.
      stop_at_hit: stop at T*; False solves every horizon up to T_max (brute force, same rule).
      warm: ``"previous"`` (the module's rule) or ``"cold"`` (every T from zero controls).
      options: iLQR Options for every horizon.
      progress: called as ``progress(T, row)`` after each horizon (a progress bar hooks here).
    """
    _check_horizons(T_max, T_min)
    if mode not in ("exact", "grid"):
        raise ValueError(f"`mode` must be 'exact' or 'grid'; got {mode!r}")
    if warm not in ("previous", "cold"):
        raise ValueError(f"`warm` must be 'previous' or 'cold'; got {warm!r}")
    if mode == "grid":
        if not isinstance(grid_step, (int, np.integer)) or grid_step < 1:
            raise ValueError(f"`grid_step` must be an integer >= 1; got {grid_step!r}")
        horizons = list(range(grid_step, T_max + 1, grid_step))
        if not horizons:
            raise ValueError(f"`T_max` = {T_max} is below `grid_step` = {grid_step}: no grid horizon to try.")
    else:
        horizons = list(range(T_min, T_max + 1))
    options = Options() if options is None else options
    capacity = horizons[-1]
    rows: list[HorizonRow] = []
    us_prev = np.zeros((0, problem.control_dim))
    hit: Solution | None = None
    last: Solution | None = None
    for T in horizons:
        us_init = extend_controls(us_prev, T) if warm == "previous" else None
        sol = solve(problem, T, us_init, options=options, capacity=capacity)
        row = HorizonRow(T, sol.total_cost, sol.terminal_cost, sol.running_cost, sol.iterations, sol.status.name)
        rows.append(row)
        if progress is not None:
            progress(T, row)
        last = sol
        if sol.status is not Status.NON_FINITE:
            us_prev = sol.us
        if hit is None and sol.status is not Status.NON_FINITE and sol.terminal_cost <= problem.M:
            hit = sol
            if stop_at_hit:
                break
    assert last is not None
    if hit is None:
        return HorizonResult(None, None, last, tuple(rows), HorizonStatus.NOT_REACHED, mode, T_max, problem.M, problem.beta)
    status = HorizonStatus.REACHED if hit.status is Status.CONVERGED else HorizonStatus.UNCONVERGED
    return HorizonResult(
        hit.T, acocp_cost(hit, problem.M), hit, tuple(rows), status, mode, T_max, problem.M, problem.beta
    )


def _zero_terminal_cost(x):
    return jnp.zeros((), dtype=x.dtype)


def reference_solve(problem: Problem, T: int = 500, *, options: Options | None = None) -> Solution:
    """The infinite-horizon reference of the paper: FH-OCP at a long horizon with phi = 0."""
    return solve(problem.replace(terminal_cost=_zero_terminal_cost), T, options=options)
