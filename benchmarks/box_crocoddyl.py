"""Unicycle, horizon T, control bounds: freehorizon's box iLQR vs crocoddyl SolverBoxFDDP / SolverBoxDDP.

The problem (crocoddyl's ``ActionModelUnicycle`` with ``u_lb``, ``u_ub``; freehorizon's
``make("unicycle")`` with ``u_min``, ``u_max``):

    minimize over us [T, 2]   sum_{k<T} 0.5 (100 |xs[k]|^2 + |us[k]|^2) + 0.5 * 100 |xs[T]|^2
    subject to                xs[k+1] = xs[k] + 0.1 (v cos th, v sin th, w),   u_min <= us[k] <= u_max

with the bounds |v| <= 1, |w| <= 1 (the unbounded optimum from either start drives at up to 6
m/s and turns at up to 10 rad/s, so the bounds are active). Two starts: crocoddyl's benchmark
start (1, 0, 0), where the optimum drives straight back (w = 0), and (1, 1, pi/2), where it must
turn and both bounds bind. Every solver starts from us = 0 and xs = x0 repeated and runs to
tight tolerances (the settings of benchmarks/unicycle.py, imported); crocoddyl runs one thread
(benchmarks/unicycle.py: more threads are slower on this machine). Per start, the timed calls
of all solvers are interleaved; the table gives the median time per solve, the iterations, the
final cost with its relative difference to freehorizon's and the largest |u| of each plan; the
ratio is freehorizon / crocoddyl BoxFDDP.

    python -m benchmarks.box_crocoddyl [--T 200] [--repeats 20] [--quick] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Callable

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks._common import machine, markdown_table, measure_interleaved, ms, not_installed, parser, report, run_with_json
from benchmarks.unicycle import CROCODDYL_TH_STOP, TIGHT

import freehorizon as fh
from freehorizon.systems import make

U_MAX = np.array([1.0, 1.0])  # |v| <= 1 m/s, |w| <= 1 rad/s
STARTS = {"crocoddyl's start (1, 0, 0)": (1.0, 0.0, 0.0), "turning start (1, 1, pi/2)": (1.0, 1.0, np.pi / 2)}
MAX_ITER = 1000
QUICK = dict(T=20, repeats=1, warmup=0)


@dataclasses.dataclass(frozen=True)
class Row:
    start: str
    solver: str
    iterations: int
    cost: float
    rel_diff: float  # |cost - freehorizon's| / |freehorizon's|, same start
    median_ms: float
    min_ms: float
    first_s: float  # first call: compile (JAX) or nothing special (crocoddyl)
    converged: bool
    max_abs_u: tuple[float, float]  # max_k |v_k|, max_k |w_k| of the plan (<= U_MAX)


@dataclasses.dataclass(frozen=True)
class BoxCrocoddylBenchmark:
    T: int
    u_max: tuple[float, float]
    repeats: int
    rows: tuple[Row, ...]
    ratios: dict  # start -> freehorizon / crocoddyl BoxFDDP, time per solve
    crocoddyl_missing: str | None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def freehorizon_solver(T: int, x0, u_max=U_MAX) -> Callable[[], tuple[bool, int, float, np.ndarray]]:
    """freehorizon's box iLQR on the unicycle with |u| <= u_max: solve() -> (converged, iterations, cost, us)."""
    u_max = np.asarray(u_max, dtype=float)
    problem = make("unicycle", x0=np.asarray(x0, dtype=float)).replace(u_min=-u_max, u_max=u_max)

    def solve():
        sol = fh.solve(problem, T, options=TIGHT)
        return sol.converged, sol.iterations, sol.total_cost, np.asarray(sol.us)

    return solve


def crocoddyl_box_solvers(T: int, x0, u_max=U_MAX) -> dict[str, Callable[[], tuple[bool, int, float, np.ndarray]]]:
    """crocoddyl BoxFDDP and BoxDDP (1 thread) on ActionModelUnicycle with u_lb = -u_max, u_ub = u_max."""
    import crocoddyl

    x0 = np.asarray(x0, dtype=float)
    u_max = np.asarray(u_max, dtype=float)
    model = crocoddyl.ActionModelUnicycle()
    assert abs(model.dt - 0.1) < 1e-15 and np.allclose(model.costWeights, [10.0, 1.0]), (
        "crocoddyl's unicycle defaults changed: the freehorizon twin assumes dt = 0.1, weights (10, 1)"
    )
    model.u_lb, model.u_ub = -u_max, u_max
    out = {}
    for solver_cls in (crocoddyl.SolverBoxFDDP, crocoddyl.SolverBoxDDP):
        problem = crocoddyl.ShootingProblem(x0, [model] * T, model)
        problem.nthreads = 1
        solver = solver_cls(problem)
        solver.th_stop = CROCODDYL_TH_STOP
        xs = [x0.copy() for _ in range(T + 1)]
        us = [np.zeros(2) for _ in range(T)]

        def solve(solver=solver, xs=xs, us=us):
            ok = solver.solve(xs, us, MAX_ITER, False)
            return bool(ok), int(solver.iter), float(solver.cost), np.array(solver.us)

        out[f"crocoddyl {solver_cls.__name__[6:]} (1 thread)"] = solve
    return out


def run(
    T: int = 200,
    *,
    repeats: int = 20,
    warmup: int = 2,
    u_max=U_MAX,
    append: bool = True,
    results: Path | None = None,
) -> BoxCrocoddylBenchmark:
    """Run the benchmark, print its table and (``append``) add it to benchmarks/RESULTS.md."""
    info = machine()
    u_max = np.asarray(u_max, dtype=float)
    rows, ratios, missing = [], {}, None
    for start, x0 in STARTS.items():
        solvers = {"freehorizon box iLQR (tight)": freehorizon_solver(T, x0, u_max)}
        try:
            solvers.update(crocoddyl_box_solvers(T, x0, u_max))
        except ImportError as exc:
            missing = not_installed("crocoddyl", exc)
        timed = measure_interleaved(solvers, repeats=repeats, warmup=warmup)
        ref = next(iter(timed.values()))[1][2]
        here = [Row(start, label, it, cost, abs(cost - ref) / abs(ref), ms(t.median_s), ms(t.min_s), t.first_s, ok,
                    tuple(float(v) for v in np.abs(us).max(axis=0)))
                for label, (t, (ok, it, cost, us)) in timed.items()]
        fddp = [r for r in here if "BoxFDDP" in r.solver]
        if fddp:
            ratios[start] = here[0].median_ms / fddp[0].median_ms
        rows += here

    table = markdown_table(
        ["start", "solver", "iterations", "final cost", "rel. diff to freehorizon", "median ms/solve", "min ms",
         "first call s", "converged", "max abs v, w"],
        [[r.start, r.solver, r.iterations, f"{r.cost:.15g}", f"{r.rel_diff:.1e}", f"{r.median_ms:.3f}",
          f"{r.min_ms:.3f}", f"{r.first_s:.3f}", r.converged, f"{r.max_abs_u[0]:.6g}, {r.max_abs_u[1]:.6g}"]
         for r in rows],
    )
    notes = [
        f"T = {T}, |v| <= {u_max[0]:g}, |w| <= {u_max[1]:g}, us_init = 0; per start, {repeats} timed solves per "
        f"solver after the first call and {warmup} warm-up, interleaved; freehorizon's first call includes tracing "
        "+ XLA compilation (the two starts share one program).",
        f"Tolerances: freehorizon tight = rtol {TIGHT.rtol:g}, gtol {TIGHT.gtol:g}, utol {TIGHT.utol:g}; "
        f"crocoddyl th_stop = {CROCODDYL_TH_STOP:g}, at most {MAX_ITER} iterations.",
    ]
    if missing:
        notes.append(missing)
    for start, ratio in ratios.items():
        notes.append(f"Time ratio freehorizon / crocoddyl BoxFDDP, {start}: {ratio:.3g}.")
    report(f"Unicycle T = {T}, |u| <= ({u_max[0]:g}, {u_max[1]:g}): freehorizon box iLQR vs crocoddyl BoxFDDP",
           table, notes=notes, append=append, **({"results": results} if results is not None else {}),
           machine_info=info)
    return BoxCrocoddylBenchmark(T, (float(u_max[0]), float(u_max[1])), repeats, tuple(rows), ratios, missing)


def main(argv=None) -> BoxCrocoddylBenchmark:
    ap = parser(__doc__)
    ap.add_argument("--T", type=int, default=200, help="horizon (crocoddyl's benchmark: 200)")
    ap.add_argument("--repeats", type=int, default=20, help="timed solves per solver and start")
    ap.add_argument("--warmup", type=int, default=2, help="untimed solves after the first call")
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run: T = {QUICK['T']}, 1 timed solve, no warm-up, nothing appended")
    args = ap.parse_args(argv)
    T, repeats, warmup = (QUICK["T"], QUICK["repeats"], QUICK["warmup"]) if args.quick else (args.T, args.repeats,
                                                                                           args.warmup)
    return run_with_json(args.json, lambda: run(T, repeats=repeats, warmup=warmup,
                                                append=not (args.no_append or args.quick)))


if __name__ == "__main__":
    main()
