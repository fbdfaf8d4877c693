"""Unicycle FH-OCP at T = 200 from N random starts: freehorizon vmapped vs loops, crocoddyl FDDP.

The problem of benchmarks/unicycle.py (crocoddyl's ``ActionModelUnicycle``, freehorizon's
``make("unicycle")``), from N seeded starts x0 = (p_x, p_y, theta) uniform in
[-2, 2] x [-2, 2] x [-pi, pi], every solver from us = 0 to the tight tolerances of that
benchmark. Rows, each the wall time of all N solves:

    freehorizon batched    freehorizon.batch.fixed.solve_fixed (one program vmapped over x0, ``--lanes`` per call)
    freehorizon loop       fh.solve(problem, T, x0=x) per start
    freehorizon 2 proc     the loop with the starts split over 2 worker processes (spawned, XLA
                           single-threaded as in freehorizon.batch's LocalCluster, warmed up)
    crocoddyl FDDP loop    one thread, per start
    crocoddyl FDDP 2 proc  the starts split over 2 worker processes (spawned, warmed up before timing)

Ratios are measured in the same run (the machine's load hits every row); the final costs are
compared start by start with freehorizon's loop: from random headings the unicycle has several
local optima, and the table counts the starts where each side ends more than 1e-6 (relative)
lower. ``--quick`` runs 20 starts (a smoke test).

    python -m benchmarks.batch_unicycle [--starts 1000] [--T 200] [--lanes 16] [--quick] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks._common import machine, markdown_table, not_installed, parser, report, run_with_json
from benchmarks.unicycle import CROCODDYL_TH_STOP, TIGHT

import freehorizon as fh
from freehorizon.batch.fixed import solve_fixed
from freehorizon.systems import make

GOAL = "freehorizon's best row ahead of crocoddyl FDDP's best"


def starts(N: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-2, 2, N), rng.uniform(-2, 2, N), rng.uniform(-np.pi, np.pi, N)])


def freehorizon_loop(x0s: np.ndarray, T: int) -> np.ndarray:
    """fh.solve from each start, us = 0, tight tolerances: final costs [N]."""
    problem = make("unicycle")
    return np.array([fh.solve(problem, T, options=TIGHT, x0=x).total_cost for x in x0s])


def _single_thread_worker() -> None:
    """A pool worker's initializer: XLA single-threaded (one core per process), before JAX starts."""
    import os

    from freehorizon.batch.executors import single_thread_xla_flags

    os.environ["XLA_FLAGS"] = single_thread_xla_flags()


def two_processes(solve, x0s: np.ndarray, T: int, initializer=None) -> tuple[float, np.ndarray]:
    """``solve`` over the starts split in 2 spawned worker processes: (wall s after warm-up, costs [N])."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2, initializer=initializer) as pool:
        pool.starmap(solve, [(x0s[:2], T)] * 2)  # start and warm (compile in) both workers
        halves = np.array_split(x0s, 2)
        seconds, parts = _timed(lambda: pool.starmap(solve, [(h, T) for h in halves]))
    return seconds, np.concatenate(parts)


def crocoddyl_fddp(x0s: np.ndarray, T: int) -> np.ndarray:
    """crocoddyl FDDP (1 thread) from each start, us = 0: final costs [N]."""
    import crocoddyl

    model = crocoddyl.ActionModelUnicycle()
    costs = np.empty(len(x0s))
    for i, x0 in enumerate(x0s):
        problem = crocoddyl.ShootingProblem(np.array(x0), [model] * T, model)
        problem.nthreads = 1
        solver = crocoddyl.SolverFDDP(problem)
        solver.th_stop = CROCODDYL_TH_STOP
        solver.solve([np.array(x0)] * (T + 1), [np.zeros(2)] * T, 1000, False)
        costs[i] = solver.cost
    return costs


@dataclasses.dataclass(frozen=True)
class Row:
    solver: str
    seconds: float
    per_solve_ms: float
    max_rel_cost_diff: float  # against freehorizon's loop, start by start
    lower: int = 0  # starts where this row ends > 1e-6 (relative) below freehorizon's loop
    higher: int = 0  # starts where it ends > 1e-6 above


@dataclasses.dataclass(frozen=True)
class BatchUnicycleBenchmark:
    starts: int
    T: int
    lanes: int
    rows: tuple[Row, ...]
    ratio_best: float | None  # freehorizon's best row time / crocoddyl's best row time (< 1: ahead)
    goal_met: bool | None
    crocoddyl_missing: str | None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def run(N: int = 1000, T: int = 200, *, lanes: int = 16, append: bool = True) -> BatchUnicycleBenchmark:
    info = machine()
    problem = make("unicycle")
    x0s = starts(N)
    # Warm-up: compile both programs (the vmapped one at the timed lane width) outside the timings.
    solve_fixed(problem, T, x0s[: min(lanes, N)], options=TIGHT, lanes=lanes)
    fh.solve(problem, T, options=TIGHT, x0=x0s[0])
    t_loop, sols = _timed(lambda: [fh.solve(problem, T, options=TIGHT, x0=x) for x in x0s])
    ref = np.array([s.total_cost for s in sols])
    t_batch, batch = _timed(lambda: solve_fixed(problem, T, x0s, options=TIGHT, lanes=lanes))

    def row(name, seconds, costs):
        d = (costs - ref) / np.abs(ref)
        return Row(name, seconds, 1e3 * seconds / N, float(np.max(np.abs(d))), int(np.sum(d < -1e-6)),
                   int(np.sum(d > 1e-6)))

    t_fh2, fh2 = two_processes(freehorizon_loop, x0s, T, initializer=_single_thread_worker)
    rows = [row(f"freehorizon batched (vmap, {lanes} lanes)", t_batch, batch.total),
            row("freehorizon loop (1 process)", t_loop, ref),
            row("freehorizon loop (2 processes)", t_fh2, fh2)]
    missing = None
    try:
        crocoddyl_fddp(x0s[:2], T)  # warm-up
        t_c1, c1 = _timed(lambda: crocoddyl_fddp(x0s, T))
        rows.append(row("crocoddyl FDDP loop (1 thread)", t_c1, c1))
        t_c2, c2 = two_processes(crocoddyl_fddp, x0s, T)
        rows.append(row("crocoddyl FDDP (2 processes)", t_c2, c2))
    except ImportError as exc:
        missing = not_installed("crocoddyl", exc)
    fh_best = min(r.seconds for r in rows if r.solver.startswith("freehorizon"))
    croc = [r.seconds for r in rows if r.solver.startswith("crocoddyl")]
    ratio = fh_best / min(croc) if croc else None
    goal = None if ratio is None else ratio < 1.0
    table = markdown_table(
        ["solver", f"wall s ({N} solves)", "ms / solve", "max rel. cost diff to freehorizon loop",
         "starts lower / higher (> 1e-6)", "time / freehorizon loop"],
        [[r.solver, f"{r.seconds:.3f}", f"{r.per_solve_ms:.3f}", f"{r.max_rel_cost_diff:.1e}",
          f"{r.lower} / {r.higher}", f"{r.seconds / t_loop:.2f}"] for r in rows],
    )
    notes = [
        f"T = {T}, {N} seeded starts uniform in [-2, 2]^2 x [-pi, pi], us_init = 0, tight tolerances "
        f"(benchmarks/unicycle.py); every row timed once in this run after a warm-up (compile, worker start).",
        f"freehorizon batched: {int(np.sum(batch.converged))}/{N} converged, iterations mean "
        f"{batch.iterations.mean():.1f}, max {batch.iterations.max()} (a call runs at its slowest lane's count).",
    ]
    if missing:
        notes.append(missing)
    if ratio is not None:
        notes.append(f"Goal ({GOAL}): freehorizon best / crocoddyl best = {ratio:.2f} -> "
                     + ("met." if goal else "MISSED."))
    report(f"Unicycle T = {T}, {N} starts: freehorizon batched vs crocoddyl FDDP", table, notes=notes,
           append=append, machine_info=info)
    return BatchUnicycleBenchmark(N, T, lanes, tuple(rows), ratio, goal, missing)


def main(argv=None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--starts", type=int, default=1000, help="random starts (solves per row)")
    ap.add_argument("--T", type=int, default=200, help="horizon (crocoddyl's benchmark: 200)")
    ap.add_argument("--lanes", type=int, default=16, help="starts per vmapped call")
    ap.add_argument("--quick", action="store_true", help="20 starts, 16 lanes: a smoke test")
    args = ap.parse_args(argv)
    N, lanes = (20, 16) if args.quick else (args.starts, args.lanes)
    run_with_json(args.json, lambda: run(N, args.T, lanes=lanes, append=not args.no_append))


if __name__ == "__main__":
    main()
