"""AC-OCP and D-ACOCP: the free final time as the first hitting time of Omega_M.

The problem (paper eq. (ACOCP); ``beta < 1`` gives eq. (D-ACOCP)):

    J^M(x0) = min over T, us   sum_{k<T} beta^k c(xs[k], us[k]) + beta^T max(phi(xs[T]), M)
              subject to       xs[k+1] = f(xs[k], us[k]),  xs[0] = x0,  phi(xs[T]) <= M

By Lemma 2 the optimal T is the first hitting time T* = min {T : phi(x^T_T) <= M}, where x^T is
the FH-OCP solution at horizon T (:func:`freehorizon.ilqr.solve`). So the search is over T.

**The rule that defines x^T.** iLQR finds a local optimum that depends on its initial guess,
and on the car phi(x^T_T) is not monotone in T, so T* is only defined together with a rule
for initializing every horizon. This module's rule (``warm="previous"``, ``restart_every=R``):

    x^T = the better (lower J_T) of  iLQR from [us^(T-1), 0]  (the solution at T-1, one zero
          appended: the authors' warm start at a 1-step stride)  and, when T = T_min or
          T is a multiple of R, iLQR from zero controls (a cold restart).

The cold restarts matter: a pure warm chain from T = 1 follows the optimum of horizons too
short to reach the goal (on car case 1 it lands on a branch that enters Omega_M at T = 36
with J^M = 576, against 287 on the branch every cold solve finds). ``warm="cold"`` solves
every T from zero controls (path-independent, slower).

**Why the search is exact.** ``first_hitting_time`` solves T = T_min, T_min + 1, ... in order
under that rule and stops at the first T with phi(x^T_T) <= M. Every horizon below T* is
solved and checked; none is skipped, so no hit can be missed, whatever the shape of
phi(x^T_T) in T (bisection or galloping would assume monotonicity, which is false here).
Because the rule makes x^T depend on x^(T-1), "brute force with the same warm start" is this
same scan continued to T_max, and it gives the same T* by construction; the tests also compare
with *cold* solves (every T from zero controls). The speed comes from the warm start (the
(T-1) optimum is close to the T optimum: a few iterations instead of dozens) and from stopping
at T*, not from skipping horizons. For a JAX Problem every horizon of a sweep runs in one
compiled program padded to T_max, which skips the padded stages in blocks of 16
(``ilqr.BLOCK``), and each warm solve continues the previous one (``solve(..., extends=...)``:
the same arithmetic as the warm start, without relinearizing the stages they share); other
systems share a few capacities (:func:`capacities`: 16, 64, 256, ... capped at T_max). Never
one program per T.

``mode="grid"`` is the paper's procedure: T = step, 2 step, ... each warm-started from the
previous grid solution padded with zeros, no restarts; T*_grid is the first grid T that hits.

**Systems other than a JAX Problem** (MuJoCo) take part through duck typing: any object with
``solve_fh(T, us_init, *, options, capacity) -> Solution`` and attributes ``M``, ``beta``,
``control_dim`` can be searched.

**Checkpoints.** With ``checkpoint_dir``, every solved horizon is written atomically
(``sweep.json`` with the table and settings, ``us_<T>.npy`` with its controls); a killed sweep
called again with the same arguments resumes after the last finished horizon and returns the
identical result (the solver is deterministic; the hit is re-solved from its stored start).
A rerun may change ``T_max`` alone: a sweep that did not reach Omega_M is extended by calling
it again with a larger T_max (the stored horizons are replayed, not re-solved).
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np

from freehorizon.costs import zero_terminal_cost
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
    start: str = "warm"  # which initial guess gave this row: "warm" (previous T) or "cold" (zeros)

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


def capacities(T_max: int, *, smallest: int = 16, factor: int = 4) -> list[int]:
    """The padded horizons a sweep of a duck-typed system uses: 16, 64, 256, ... capped at T_max.

    Each T runs on the smallest capacity >= T, so short horizons do not pay for T_max stages
    (at most ``factor`` x wasted work) and a sweep uses O(log T_max) backends, not T_max. (A JAX
    Problem needs none of this: its one program skips padded stages itself.)
    """
    out, c = [], smallest
    while c < T_max:
        out.append(c)
        c *= factor
    return out + [T_max]


def _solve_fn(problem):
    if hasattr(problem, "solve_fh"):
        return problem.solve_fh
    return lambda T, us_init, *, options, capacity: solve(problem, T, us_init, options=options, capacity=capacity)


def _without_T_max(settings: dict) -> dict:
    return {k: v for k, v in settings.items() if k != "T_max"}


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class _Checkpoint:
    """Per-T records of a sweep in ``folder``; settings must match to resume, except ``T_max``.

    A horizon's solution does not depend on T_max (the padded program gives bit-identical plans
    at any capacity, and a duck-typed system's buckets only pad), so a sweep rerun with a larger
    T_max continues where the stored one ended, and with a smaller one replays its first rows.
    """

    def __init__(self, folder, settings: dict):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.settings = settings
        self.rows: list[dict] = []
        path = self.folder / "sweep.json"
        if path.exists():
            saved = json.loads(path.read_text())
            if _without_T_max(saved["settings"]) != _without_T_max(settings):
                raise ValueError(
                    f"`checkpoint_dir` {self.folder} holds a sweep with other settings "
                    f"({saved['settings']}); pass an empty folder or the same arguments (T_max may differ)."
                )
            self.rows = saved["rows"]
            self.settings = dict(settings, T_max=max(settings["T_max"], saved["settings"]["T_max"]))

    def us(self, T: int) -> np.ndarray:
        return np.load(self.folder / f"us_{T}.npy")

    def save(self, row: "HorizonRow", us: np.ndarray) -> None:
        _atomic_write(self.folder / f"us_{row.T}.npy", lambda fh: np.save(fh, us))
        self.rows.append(row.as_dict())
        blob = json.dumps({"settings": self.settings, "rows": self.rows}, indent=1).encode()
        _atomic_write(self.folder / "sweep.json", lambda fh: fh.write(blob))


def first_hitting_time(
    problem: Problem,
    T_max: int,
    *,
    mode: str = "exact",
    grid_step: int = 10,
    T_min: int = 1,
    stop_at_hit: bool = True,
    warm: str = "previous",
    restart_every: int = 10,
    us_init=None,
    options: Options | None = None,
    checkpoint_dir=None,
    progress: Callable[[int, HorizonRow], None] | None = None,
) -> HorizonResult:
    """Solve AC-OCP (or D-ACOCP when ``problem.beta < 1``) by the first-hitting-time search.

    Args:
      problem: the Problem (or a duck-typed system, see the module docstring); ``problem.M``
        defines Omega_M.
      T_max: the largest horizon tried (>= 1).
      mode: ``"exact"`` (every T from T_min, 1-step resolution) or ``"grid"`` (T = grid_step,
        2 grid_step, ...: the paper's sweep).
      grid_step: the grid spacing in grid mode.
      T_min: the first horizon tried in exact mode.
      stop_at_hit: stop at T*; False solves every horizon up to T_max (brute force, same rule).
      warm: ``"previous"`` (the module's rule) or ``"cold"`` (every T from zero controls).
      restart_every: in exact mode with ``warm="previous"``, also solve cold at multiples of it
        and keep the lower J_T (0 turns restarts off).
      us_init: initial controls [T', m] for the first horizon (padded with zeros or cut to it);
        zeros by default. Later horizons follow the rule; ``warm="cold"`` ignores it.
      options: iLQR Options for every horizon.
      checkpoint_dir: folder for per-T checkpoints; a rerun with the same arguments resumes.
      progress: called as ``progress(T, row)`` after each horizon (a progress bar hooks here).
    """
    _check_horizons(T_max, T_min)
    if mode not in ("exact", "grid"):
        raise ValueError(f"`mode` must be 'exact' or 'grid'; got {mode!r}")
    if warm not in ("previous", "cold"):
        raise ValueError(f"`warm` must be 'previous' or 'cold'; got {warm!r}")
    if not isinstance(restart_every, (int, np.integer)) or restart_every < 0:
        raise ValueError(f"`restart_every` must be an integer >= 0; got {restart_every!r}")
    if mode == "grid":
        if not isinstance(grid_step, (int, np.integer)) or grid_step < 1:
            raise ValueError(f"`grid_step` must be an integer >= 1; got {grid_step!r}")
        horizons = list(range(grid_step, T_max + 1, grid_step))
        if not horizons:
            raise ValueError(f"`T_max` = {T_max} is below `grid_step` = {grid_step}: no grid horizon to try.")
        restart_every = 0
    else:
        horizons = list(range(T_min, T_max + 1))
    options = Options() if options is None else options
    solve_fh = _solve_fn(problem)
    # A JAX Problem: one program for the whole sweep (it skips padded stages in blocks, so a short
    # T costs about what T costs); other systems get capacity buckets (:func:`capacities`).
    buckets = [horizons[-1]] if isinstance(problem, Problem) else capacities(horizons[-1])

    def capacity_of(T: int) -> int:
        return next(b for b in buckets if b >= T)

    m = problem.control_dim
    ckpt = None
    if checkpoint_dir is not None:
        settings = dict(
            mode=mode, T_max=T_max, T_min=T_min, grid_step=grid_step, warm=warm, restart_every=restart_every,
            stop_at_hit=stop_at_hit, M=problem.M, beta=problem.beta, options=repr(options),
            name=getattr(problem, "name", ""),
            us_init=None if us_init is None else hashlib.sha256(np.ascontiguousarray(us_init, dtype=np.float64)).hexdigest(),
        )
        ckpt = _Checkpoint(checkpoint_dir, settings)

    def solve_T(T, us_prev, prev: Solution | None) -> tuple[Solution, str]:
        capacity = capacity_of(T)
        # A cold start passes us_init=None: zeros for a JAX Problem, the system's own seed for a
        # system that cannot leave u = 0 (the MuJoCo fish).
        if warm == "cold":
            return solve_fh(T, None, options=options, capacity=capacity), "cold"
        if prev is not None:  # a JAX Problem: the same solve, reusing prev's derivatives on its stages
            sol = solve(problem, T, options=options, capacity=capacity, extends=prev)
        else:
            warm_init = extend_controls(us_prev, T) if us_prev.shape[0] > 0 else None
            sol = solve_fh(T, warm_init, options=options, capacity=capacity)
        if restart_every and (T == horizons[0] or T % restart_every == 0) and us_prev.shape[0] > 0:
            cold = solve_fh(T, None, options=options, capacity=capacity)
            if cold.status is not Status.NON_FINITE and not (cold.total_cost >= sol.total_cost):
                return cold, "cold"
        return sol, "warm"

    rows: list[HorizonRow] = []
    us_prev = np.zeros((0, m))
    if us_init is not None:
        us_prev = np.asarray(us_init, dtype=np.float64)
        if us_prev.ndim != 2 or us_prev.shape[1] != m or not np.all(np.isfinite(us_prev)):
            raise ValueError(f"`us_init` must be a finite array of shape (T', {m}); got shape {us_prev.shape}.")
    hit_T: int | None = None
    hit: Solution | None = None
    last: Solution | None = None
    prev: Solution | None = None  # the solution us_prev came from (a JAX Problem's continuation)
    done = {r["T"]: r for r in ckpt.rows} if ckpt else {}
    for T in horizons:
        if T in done:  # resume: replay the stored horizon
            row = HorizonRow(**done[T])
            rows.append(row)
            if row.status != Status.NON_FINITE.name:
                us_prev, prev = ckpt.us(T), None
            if hit_T is None and row.status != Status.NON_FINITE.name and row.phi_T <= problem.M:
                hit_T = T
                if stop_at_hit:
                    break
            continue
        sol, start = solve_T(T, us_prev, prev)
        row = HorizonRow(T, sol.total_cost, sol.terminal_cost, sol.running_cost, sol.iterations, sol.status.name, start)
        rows.append(row)
        if ckpt:
            ckpt.save(row, sol.us)
        if progress is not None:
            progress(T, row)
        last = sol
        if sol.status is not Status.NON_FINITE:
            us_prev = sol.us
            prev = sol if isinstance(problem, Problem) else None
        if hit_T is None and sol.status is not Status.NON_FINITE and sol.terminal_cost <= problem.M:
            hit_T, hit = T, sol
            if stop_at_hit:
                break
    if hit_T is not None and hit is None:  # resumed past the hit: re-solve it from its stored start
        i = horizons.index(hit_T)
        row = rows[i]
        if row.start == "cold":
            us0 = None
        elif i == 0:
            us0 = None if us_init is None else extend_controls(us_init, hit_T)
        else:
            us0 = extend_controls(ckpt.us(horizons[i - 1]), hit_T)
        hit = solve_fh(hit_T, us0, options=options, capacity=capacity_of(hit_T))
    if last is None:
        T_last = rows[-1].T
        last = hit if hit is not None else solve_fh(
            T_last, extend_controls(us_prev, T_last), options=options, capacity=capacity_of(T_last)
        )
    if hit is None:
        return HorizonResult(None, None, last, tuple(rows), HorizonStatus.NOT_REACHED, mode, T_max, problem.M, problem.beta)
    status = HorizonStatus.REACHED if hit.status is Status.CONVERGED else HorizonStatus.UNCONVERGED
    return HorizonResult(
        hit.T, acocp_cost(hit, problem.M), hit, tuple(rows), status, mode, T_max, problem.M, problem.beta
    )


def reference_solve(problem: Problem, T: int = 500, us_init=None, *, options: Options | None = None) -> Solution:
    """The infinite-horizon reference of the paper: FH-OCP at a long horizon with phi = 0.

    ``us_init`` [T, m] warm-starts it (zeros by default; a swing-up needs a better guess).
    """
    return solve(problem.replace(terminal_cost=zero_terminal_cost), T, us_init, options=options)
