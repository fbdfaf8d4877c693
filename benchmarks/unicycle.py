"""Unicycle, horizon T: freehorizon iLQR vs crocoddyl DDP and FDDP (crocoddyl's own benchmark).

The problem (crocoddyl's ``ActionModelUnicycle``; freehorizon's ``make("unicycle")``):

    minimize over us [T, 2]   sum_{k<T} 0.5 (100 |xs[k]|^2 + |us[k]|^2) + 0.5 * 100 |xs[T]|^2
    subject to                xs[k+1] = xs[k] + 0.1 (v cos th, v sin th, w),  xs[0] = (1, 0, 0)

(cost weights (10, 1) are crocoddyl's residual weights, squared here). Every solver starts from
us = 0 and xs = its rollout (x0 repeated) and runs to tight tolerances; the table gives the
median time per solve over ``repeats`` solves after warm-up, the iterations and the final
cost with its relative difference to freehorizon's. crocoddyl is run with one thread and with
its default thread count (OpenMP over the nodes: on a loaded machine more threads can be slower).
The table ends with where freehorizon's time goes (:func:`benchmarks._common.profile_pieces`:
each piece timed alone, its calls per solve read from the solution's trace).

    python -m benchmarks.unicycle [--T 200] [--repeats 50] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Callable

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks._common import (
    machine, markdown_table, measure_interleaved, ms, not_installed, parser, profile_pieces, profile_table, report, run_with_json,
)

import freehorizon as fh
from freehorizon.systems import make

GOAL_RATIO = 1.5  # freehorizon time per solve <= 1.5 x crocoddyl FDDP's
TIGHT = fh.Options(max_iter=500, rtol=1e-14, gtol=1e-16, utol=1e-14)
CROCODDYL_TH_STOP = 1e-18  # crocoddyl stops when its stationarity measure falls below this


@dataclasses.dataclass(frozen=True)
class Row:
    solver: str
    iterations: int
    cost: float
    rel_diff: float  # |cost - freehorizon (tight) cost| / |freehorizon cost|
    median_ms: float
    min_ms: float
    first_s: float  # first call: compile (JAX) or nothing special (crocoddyl)
    converged: bool


@dataclasses.dataclass(frozen=True)
class UnicycleBenchmark:
    T: int
    repeats: int
    rows: tuple[Row, ...]
    ratio: float | None  # freehorizon (tight) / best crocoddyl FDDP, time per solve
    goal_met: bool | None
    profile: object | None
    crocoddyl_missing: str | None

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["profile"] = None if self.profile is None else dataclasses.asdict(self.profile)
        return d


def crocoddyl_solvers(T: int, x0: np.ndarray) -> dict[str, Callable[[], tuple[bool, int, float]]]:
    """crocoddyl DDP and FDDP, with 1 thread and with its default thread count: label -> solve()."""
    import crocoddyl

    model = crocoddyl.ActionModelUnicycle()
    assert abs(model.dt - 0.1) < 1e-15 and np.allclose(model.costWeights, [10.0, 1.0]), (
        "crocoddyl's unicycle defaults changed: the freehorizon twin assumes dt = 0.1, weights (10, 1)"
    )
    out = {}
    for solver_cls in (crocoddyl.SolverDDP, crocoddyl.SolverFDDP):
        for threads in (1, None):
            problem = crocoddyl.ShootingProblem(x0, [model] * T, model)
            default_threads = problem.nthreads
            if threads is not None:
                problem.nthreads = threads
            solver = solver_cls(problem)
            solver.th_stop = CROCODDYL_TH_STOP
            xs = [x0.copy() for _ in range(T + 1)]
            us = [np.zeros(2) for _ in range(T)]

            def run(solver=solver, xs=xs, us=us):
                ok = solver.solve(xs, us, 1000, False)
                return bool(ok), int(solver.iter), float(solver.cost)

            n = threads or default_threads
            out[f"crocoddyl {solver_cls.__name__[6:]} ({n} thread{'s' if n > 1 else ''})"] = run
    return out


def run(
    T: int = 200,
    *,
    repeats: int = 50,
    warmup: int = 3,
    profile: bool = True,
    default_options_row: bool = True,
    append: bool = True,
    results: Path | None = None,
) -> UnicycleBenchmark:
    """Run the benchmark, print its table and (``append``) add it to benchmarks/RESULTS.md."""
    info = machine()
    problem = make("unicycle")
    x0 = np.asarray(problem.x0)
    variants = [("freehorizon iLQR (tight)", TIGHT)]
    if default_options_row:
        variants.append(("freehorizon iLQR (default Options)", fh.Options()))
    solvers = {}
    for label, options in variants:

        def fh_run(o=options):
            sol = fh.solve(problem, T, options=o)
            return sol.converged, sol.iterations, sol.total_cost

        solvers[label] = fh_run
    missing = None
    try:
        solvers.update(crocoddyl_solvers(T, x0))
    except ImportError as exc:
        missing = not_installed("crocoddyl", exc)
    # Interleave the single-threaded solvers; crocoddyl's multi-threaded runs go after them, each
    # alone: their OpenMP threads keep spinning after a solve and would slow whatever runs next.
    single = {k: v for k, v in solvers.items() if "(1 thread)" in k or not k.startswith("crocoddyl")}
    timed = measure_interleaved(single, repeats=repeats, warmup=warmup)
    for k, v in solvers.items():
        if k not in single:
            timed.update(measure_interleaved({k: v}, repeats=repeats, warmup=warmup))
    ref = timed[variants[0][0]][1][2]
    rows = tuple(
        Row(label, it, cost, abs(cost - ref) / abs(ref), ms(t.median_s), ms(t.min_s), t.first_s, ok)
        for label, (t, (ok, it, cost)) in timed.items()
    )
    fddp = [r for r in rows if "FDDP" in r.solver]
    ratio = rows[0].median_ms / min(r.median_ms for r in fddp) if fddp else None
    goal = None if ratio is None else ratio <= GOAL_RATIO
    prof = profile_pieces(problem, T, TIGHT, repeats=max(5, min(repeats, 30))) if profile else None

    table = markdown_table(
        ["solver", "iterations", "final cost", "rel. diff to freehorizon", "median ms/solve", "min ms", "first call s", "converged"],
        [[r.solver, r.iterations, f"{r.cost:.15g}", f"{r.rel_diff:.1e}", f"{r.median_ms:.3f}", f"{r.min_ms:.3f}", f"{r.first_s:.3f}", r.converged] for r in rows],
    )
    notes = [
        f"T = {T}, x0 = (1, 0, 0), us_init = 0, {repeats} timed solves per solver after {warmup} warm-up solves, "
        "the single-threaded solvers' timed calls interleaved (a change of load hits all alike), "
        "crocoddyl's multi-threaded runs after them; "
        "freehorizon's first call includes tracing + XLA compilation.",
        f"Tolerances: freehorizon tight = rtol {TIGHT.rtol:g}, gtol {TIGHT.gtol:g}, utol {TIGHT.utol:g}; "
        f"crocoddyl th_stop = {CROCODDYL_TH_STOP:g}.",
    ]
    if missing:
        notes.append(missing)
    if ratio is not None:
        notes.append(
            f"Goal (freehorizon <= {GOAL_RATIO}x crocoddyl FDDP, best thread count): ratio {ratio:.2f} -> "
            + ("met." if goal else "MISSED.")
        )
    if prof is not None:
        table += "\n\nWhere freehorizon's time goes (tight options, same T):\n\n" + profile_table(prof)
    report(f"Unicycle T = {T}: freehorizon vs crocoddyl", table, notes=notes, append=append,
           **({"results": results} if results is not None else {}), machine_info=info)
    return UnicycleBenchmark(T, repeats, rows, ratio, goal, prof, missing)


def main(argv=None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--T", type=int, default=200, help="horizon (crocoddyl's benchmark: 200)")
    ap.add_argument("--repeats", type=int, default=50, help="timed solves per solver")
    ap.add_argument("--warmup", type=int, default=3, help="untimed solves after the first call")
    ap.add_argument("--no-profile", action="store_true", help="skip the per-piece timing of freehorizon")
    args = ap.parse_args(argv)
    run_with_json(args.json, lambda: run(args.T, repeats=args.repeats, warmup=args.warmup,
                                         profile=not args.no_profile, append=not args.no_append))


if __name__ == "__main__":
    main()
