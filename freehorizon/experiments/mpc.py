"""The paper's Table II: free final time vs MPC-N on the car.

Table II (:func:`table2`), for car case 1 or 2: each policy is run on the plant for ``steps``
steps (default 200) and scored, for T on the grid ``grid_step, 2 grid_step, ..., steps``, by

    J(T) = sum_{k<T} c(x_k, u_k) + phi(x_T)          (the paper's "cost of running it to T")

with the first entry time into Omega_M = {phi <= M} at 1-step resolution and on the grid (the
paper's transfer time), the time it *settles* (enters and never leaves again within the run),
and the solver time spent until entry. Policies:

* ``ours``: the paper's procedure, ``first_hitting_time(problem, steps, rule=Rule(grid_step=10))`` (T* on
  the 10-step grid), run as :class:`~freehorizon.policy.Policy` (plan + feedback gains, then the
  car's brake-to-stop terminal policy).
* ``ours-exact``: T* at 1-step resolution, ``first_hitting_time(problem, T_max, rule=Rule(T_min=10))``
  (the search starts at T = 10: a warm chain from T = 1 lands on a worse branch on case 1).
* ``MPC-N`` for N in ``horizons``: :func:`freehorizon.mpc.run_mpc`, every step solved to convergence.
* ``ours+MPC-20 after T*`` (not in the paper): the ``ours`` plan, then MPC-20 instead of braking.

The reference is ``reference_solve(problem, 500)`` (horizon 500, phi = 0), as in the paper.
Solver times exclude compilation, which is timed apart (``compile_seconds``): each AC-OCP search is
run twice and the second run is timed; MPC compiles in :meth:`~freehorizon.mpc.MPC.warmup`.
The same car under process noise is :mod:`freehorizon.experiments.disturbance`.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

from typing import TYPE_CHECKING

import numpy as np

from freehorizon._checks import check_int
from freehorizon.experiments._common import counter
from freehorizon.progress import Progress

if TYPE_CHECKING:  # JAX is imported once the arguments are checked
    from freehorizon.horizon import HorizonResult
    from freehorizon.problem import Problem
    from freehorizon.simulate import Trajectory

# Paper, Table II: transfer time into Omega_M (steps, on the 10-step grid).
PAPER_TRANSFER_TIMES = {
    1: {"ours": 80, "MPC-20": 70, "MPC-40": 130, "MPC-80": 130},
    2: {"ours": 40, "MPC-20": 60, "MPC-40": 90, "MPC-80": 90},
}


@dataclasses.dataclass(frozen=True)
class PolicyRow:
    """One policy of Table II.

    costs [G], terminal [G]: J(T) and phi(x_T) on the grid. entry / entry_grid / settle: steps
    (None: never within the run). seconds_to_entry: solver seconds spent before the (1-step)
    entry, for ours the whole offline search; seconds_total: over the whole run (plus the search
    for ours). T_plan: the plan length T* for ours, None for MPC.
    """

    name: str
    T_plan: int | None
    entry: int | None
    entry_grid: int | None
    settle: int | None
    cost_final: float
    costs: tuple[float, ...]
    terminal: tuple[float, ...]
    seconds_to_entry: float
    seconds_total: float
    compile_seconds: float
    paper_transfer: int | None


@dataclasses.dataclass(frozen=True)
class Table2Result:
    case: int
    grid: tuple[int, ...]
    rows: tuple[PolicyRow, ...]
    reference_cost: float
    M: float
    trajectories: dict  # name -> Trajectory (not serialized)

    def as_dict(self) -> dict:
        """What result.json holds: everything but the trajectories."""
        return dict(case=self.case, grid=self.grid, M=self.M, reference_cost=self.reference_cost, rows=self.rows)


def settle_time(traj: Trajectory) -> int | None:
    """The first T after which phi(x_t) <= M for every t >= T in the run (None if the run ends outside)."""
    inside = traj.phi <= traj.M
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return 0 if outside.size == 0 else int(outside[-1] + 1)


def _row(name, traj: Trajectory, grid, *, T_plan, search_seconds, compile_seconds, paper) -> PolicyRow:
    entry = traj.entry_time()
    return PolicyRow(
        name=name,
        T_plan=T_plan,
        entry=entry,
        entry_grid=traj.entry_time(grid_step=grid[0]) if grid else None,
        settle=settle_time(traj),
        cost_final=traj.cost_to(traj.steps),
        costs=tuple(traj.cost_to(T) for T in grid),
        terminal=tuple(float(traj.phi[T]) for T in grid),
        seconds_to_entry=search_seconds + traj.seconds_until(entry),
        seconds_total=search_seconds + traj.seconds_until(None),
        compile_seconds=compile_seconds,
        paper_transfer=paper,
    )


@dataclasses.dataclass(frozen=True)
class Table2Settings:
    """The checked arguments of :func:`table2` (made by :func:`settings`)."""

    case: int
    steps: int
    grid_step: int
    horizons: tuple[int, ...]
    T_max_exact: int
    T_min_exact: int
    reference_T: int
    terminal_mpc: int | None


def settings(
    case: int = 1,
    *,
    steps: int = 200,
    grid_step: int = 10,
    horizons: tuple[int, ...] = (20, 40, 80),
    T_max_exact: int = 150,
    T_min_exact: int = 10,
    reference_T: int = 500,
    terminal_mpc: int | None = 20,
) -> Table2Settings:
    """Check :func:`table2`'s arguments (each error names its argument; JAX is not imported).

    steps: run length, >= the largest grid T (paper: 200). grid_step: the scoring grid (paper: 10).
    horizons: MPC horizons N (paper: 20, 40, 80). T_max_exact, T_min_exact: the 1-step search
    range. reference_T: the infinite-horizon reference horizon (paper: 500). terminal_mpc: if not
    None, one more row, ``ours`` with MPC-``terminal_mpc`` as the terminal policy after T* (not in
    the paper: it shows what replanning inside Omega_M buys over braking).
    """
    if case not in PAPER_TRANSFER_TIMES:
        raise ValueError(f"`case` must be 1 or 2; got {case!r}")
    if not (isinstance(grid_step, int) and isinstance(steps, int)) or steps < grid_step or grid_step < 1:
        raise ValueError(f"`steps` ({steps}) must be >= `grid_step` ({grid_step}) >= 1.")
    horizons = check_horizons(horizons)
    T_min_exact = check_int(T_min_exact, "T_min_exact")
    T_max_exact = check_int(T_max_exact, "T_max_exact", min=T_min_exact)
    reference_T = check_int(reference_T, "reference_T")
    terminal_mpc = None if terminal_mpc is None else check_int(terminal_mpc, "terminal_mpc")
    return Table2Settings(case, steps, grid_step, horizons, T_max_exact, T_min_exact, reference_T, terminal_mpc)


def check_horizons(horizons) -> tuple[int, ...]:
    """The MPC horizons N as a non-empty tuple of ints >= 1, else a ValueError naming ``horizons``."""
    horizons = tuple(horizons)
    if not horizons or not all(isinstance(N, int) and not isinstance(N, bool) and N >= 1 for N in horizons):
        raise ValueError(f"`horizons` must be MPC horizons N >= 1 (at least one); got {list(horizons)}")
    return horizons


def table2(case: int | Table2Settings = 1, *, progress: Progress | None = None, **arguments) -> Table2Result:
    """Reproduce Table II and Fig. 4 for car case 1 or 2 (module docstring).

    ``case`` and ``arguments`` are :func:`settings`' (checked before anything is solved), or
    ``case`` is the :class:`Table2Settings` it returned. progress: one event (stage "table II") as
    each policy starts, one as the reference starts, one at the end.
    """
    from freehorizon.horizon import Rule, first_hitting_time, reference_solve
    from freehorizon.systems import car as car_system

    s = case if isinstance(case, Table2Settings) else settings(case, **arguments)
    case, steps, grid_step, horizons, terminal_mpc = s.case, s.steps, s.grid_step, s.horizons, s.terminal_mpc
    T_max_exact, T_min_exact, reference_T = s.T_max_exact, s.T_min_exact, s.reference_T
    problem = car_system.car(case)
    paper = PAPER_TRANSFER_TIMES[case]
    grid = tuple(range(grid_step, steps + 1, grid_step))
    note = counter(progress, "table II", 2 + len(horizons) + (terminal_mpc is not None) + 1)
    searches = {
        "ours": lambda: first_hitting_time(problem, steps, rule=Rule(grid_step=grid_step)),
        "ours-exact": lambda: first_hitting_time(problem, T_max_exact, rule=Rule(T_min=T_min_exact)),
    }
    runs, plans = [], {}
    for name, search in searches.items():
        note(name)
        plans[name] = _timed_search(search)
        runs.append(_plan_run(problem, name, plans[name], grid, steps, paper=paper.get(name)))
    for N in horizons:
        note(f"MPC-{N}")
        runs.append(_mpc_run(problem, N, grid, steps, paper=paper.get(f"MPC-{N}")))
    if terminal_mpc is not None:
        note(f"ours+MPC-{terminal_mpc} after T*")
        runs.append(_terminal_mpc_run(problem, plans["ours"], terminal_mpc, grid, steps))
    note("reference")
    reference = reference_solve(problem, reference_T)
    note("done")
    rows = tuple(row for row, _ in runs)
    trajectories = {row.name: traj for row, traj in runs}
    return Table2Result(case, grid, rows, reference.total_cost, problem.M, trajectories)


def _plan_run(problem: Problem, name: str, plan, grid, steps: int, *, paper) -> tuple[PolicyRow, Trajectory]:
    """An AC-OCP plan ``plan = (result, search seconds, compile seconds)`` run as a Policy (then the brake)."""
    from freehorizon.policy import Policy
    from freehorizon.simulate import simulate

    result, seconds, compile_s = plan
    traj = simulate(problem, Policy.from_horizon(problem, result), steps)
    row = _row(name, traj, grid, T_plan=result.T_star, search_seconds=seconds, compile_seconds=compile_s,
               paper=paper)
    return row, traj


def _mpc_run(problem: Problem, N: int, grid, steps: int, *, paper) -> tuple[PolicyRow, Trajectory]:
    """MPC-N on the plant, every step solved to convergence."""
    from freehorizon.mpc import run_mpc

    res = run_mpc(problem, N, steps)
    row = _row(f"MPC-{N}", res.trajectory, grid, T_plan=None, search_seconds=0.0,
               compile_seconds=res.compile_seconds, paper=paper)
    return row, res.trajectory


def _terminal_mpc_run(problem: Problem, plan, N: int, grid, steps: int) -> tuple[PolicyRow, Trajectory]:
    """The ``ours`` plan, then MPC-N as the terminal policy after T* instead of the brake."""
    from freehorizon.mpc import MPC
    from freehorizon.policy import Policy
    from freehorizon.simulate import simulate

    result, seconds, _ = plan
    terminal = MPC(problem, N)
    compile_s = terminal.warmup(result.solution.xs[-1])
    traj = simulate(problem, Policy.from_horizon(problem, result, terminal=terminal), steps)
    row = _row(f"ours+MPC-{N} after T*", traj, grid, T_plan=result.T_star, search_seconds=seconds,
               compile_seconds=compile_s, paper=None)
    return row, traj


def _timed_search(search: Callable[[], HorizonResult]) -> tuple[HorizonResult, float, float]:
    """(result, seconds of the second run, compile seconds = first run - second run, >= 0)."""
    t0 = time.perf_counter()
    search()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = search()
    seconds = time.perf_counter() - t0
    return result, seconds, max(first - seconds, 0.0)


def _fmt(v, spec=".2f", none="never") -> str:
    if v is None:
        return none
    return format(v, spec) if isinstance(v, float) else str(v)


def table2_markdown(result: Table2Result) -> str:
    """Table II as Markdown: the paper's transfer time beside ours, costs, solver seconds."""
    lines = [
        f"Car case {result.case}, M = {result.M}; reference (T = 500, phi = 0): {result.reference_cost:.3f}",
        "",
        "| policy | T* of plan | paper transfer (grid) | transfer, grid | first entry, 1-step | settles | "
        f"J({result.grid[-1]}) | solver s to entry | solver s total | compile s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        lines.append(
            f"| {r.name} | {_fmt(r.T_plan, none='-')} | {_fmt(r.paper_transfer, none='-')} | {_fmt(r.entry_grid)} | {_fmt(r.entry)} | "
            f"{_fmt(r.settle)} | {r.cost_final:.3f} | {r.seconds_to_entry:.2f} | {r.seconds_total:.2f} | "
            f"{r.compile_seconds:.1f} |"
        )
    lines += ["", "J(T) = sum_{k<T} c + phi(x_T) on the grid:", ""]
    lines.append("| T | " + " | ".join(r.name for r in result.rows) + " |")
    lines.append("|---|" + "---|" * len(result.rows))
    for i, T in enumerate(result.grid):
        lines.append(f"| {T} | " + " | ".join(f"{r.costs[i]:.3f}" for r in result.rows) + " |")
    return "\n".join(lines) + "\n"


def table2_csv(result: Table2Result) -> str:
    """One row per (policy, T): policy, T, J(T), phi(x_T), entry, entry_grid, settle, paper_transfer."""
    out = ["policy,T,J_T,phi_T,entry,entry_grid,settle,paper_transfer,seconds_to_entry,seconds_total"]
    for r in result.rows:
        for i, T in enumerate(result.grid):
            out.append(
                f"{r.name},{T},{r.costs[i]:.9g},{r.terminal[i]:.9g},{_fmt(r.entry)},{_fmt(r.entry_grid)},"
                f"{_fmt(r.settle)},{_fmt(r.paper_transfer)},{r.seconds_to_entry:.4f},{r.seconds_total:.4f}"
            )
    return "\n".join(out) + "\n"
