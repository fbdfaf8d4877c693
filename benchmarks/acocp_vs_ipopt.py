"""Free final time on car case 1: the whole AC-OCP vs one IPOPT solve at T*, and vs brute force.

The problem (paper eq. (ACOCP), freehorizon's ``first_hitting_time``):

    J^M(x0) = min over T, us   sum_{k<T} c(xs[k], us[k]) + max(phi(xs[T]), M)
              subject to       xs[k+1] = f(xs[k], us[k]),  phi(xs[T]) <= M   (M = 0.1)

Three ways to get it, timed in one run:
  * ``first_hitting_time(problem, T_max)`` -- the exact search (every T from 1, warm-started
    from T-1, stopping at the first hit T*); the whole AC-OCP, all horizons in one program.
  * one CasADi + IPOPT solve of the FH-OCP at the fixed horizon T* (IPOPT cannot choose T: it
    needs T* given), from us = 0, |delta| <= 1 rad (see benchmarks/car_ipopt.py).
  * brute force with our own solver: every T = 1..T_max solved cold (us = 0), in one program
    (``first_hitting_time(..., rule=replace(AUTHORS_RULE, warm="cold"), stop_at_hit=False)``), then the first T that hits. The AC-OCP row runs the default Rule (its
    restart horizons also try the reference plan and the car's hard steers).

    python -m benchmarks.acocp_vs_ipopt [--T-max 150] [--repeats 3] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks._common import Timing, machine, markdown_table, measure, parser, report, run_with_json

import freehorizon as fh
from freehorizon.systems import car as carmod


@dataclasses.dataclass(frozen=True)
class Row:
    method: str
    T: int | None  # the T* it gives (or the T it was given)
    J_M: float | None  # sum c + max(phi, M) at that T
    phi_T: float | None
    horizons_solved: int
    iterations: int  # total iLQR / IPOPT iterations
    median_s: float
    setup_s: float  # compile (freehorizon) or NLP build (CasADi)


@dataclasses.dataclass(frozen=True)
class AcocpBenchmark:
    T_max: int
    rows: tuple[Row, ...]
    acocp_over_ipopt: float | None  # whole AC-OCP time / one IPOPT solve at T*
    brute_over_acocp: float | None
    goal_met: bool | None  # AC-OCP faster than one IPOPT solve at T*
    casadi_missing: str | None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def run(
    T_max: int = 150,
    *,
    case: int = 1,
    repeats: int = 3,
    brute_repeats: int = 1,
    options: fh.Options | None = None,
    append: bool = True,
    results: Path | None = None,
) -> AcocpBenchmark:
    """Run the three, print the table and (``append``) add it to benchmarks/RESULTS.md."""
    info = machine()
    problem = carmod.car(case)
    options = fh.Options() if options is None else options
    M = problem.M

    t_ac, res = measure(lambda: fh.first_hitting_time(problem, T_max, options=options), repeats=repeats, warmup=0)
    T_star = res.T_star
    t_au, res_au = measure(lambda: fh.first_hitting_time(problem, T_max, rule=fh.AUTHORS_RULE, options=options),
                           repeats=repeats, warmup=0)
    rows = [
        Row("freehorizon: whole AC-OCP (exact search, default Rule())", T_star, res.J_M, res.phi_T_star,
            len(res.table), sum(r.iterations for r in res.table), t_ac.median_s, t_ac.compile_s),
        Row("freehorizon: whole AC-OCP (exact search, AUTHORS_RULE: zero-control restarts)", res_au.T_star,
            res_au.J_M, res_au.phi_T_star, len(res_au.table), sum(r.iterations for r in res_au.table),
            t_au.median_s, t_au.compile_s),
    ]
    # Brute force shares the search's compiled program (same problem, capacity T_max, options).
    # Every brute-force run is timed: the program is already compiled by the search above.
    bf_times = []
    for _ in range(max(1, brute_repeats)):
        t0 = time.perf_counter()
        bf = fh.first_hitting_time(problem, T_max, rule=dataclasses.replace(fh.AUTHORS_RULE, warm="cold"),
                                   stop_at_hit=False, options=options)
        bf_times.append(time.perf_counter() - t0)
    t_bf = Timing(bf_times[0], statistics.median(bf_times), min(bf_times), max(bf_times), tuple(bf_times))
    rows.append(
        Row("freehorizon: brute force (every T cold, first hit)", bf.T_star, bf.J_M, bf.phi_T_star,
            len(bf.table), sum(r.iterations for r in bf.table), t_bf.median_s, 0.0)
    )
    T_fixed = T_star if T_star is not None else T_max
    ratio, authors_ratio = None, None
    from benchmarks.car_ipopt import DELTA_BOUND, ipopt_car

    nlp, missing = ipopt_car(T_fixed, problem.x0)
    if missing is None:
        t_ip, r = measure(lambda: nlp.solve(np.zeros((T_fixed, 2))), repeats=repeats, warmup=1)
        phi_ip = problem.phi(r["xs"][-1])
        J_ip = r["cost"] - phi_ip + max(phi_ip, M)
        rows.append(
            Row(f"CasADi + IPOPT: one FH-OCP solve at T = {T_fixed} given (|delta| <= {DELTA_BOUND:g})", T_fixed,
                J_ip, phi_ip, 1, r["iterations"], t_ip.median_s, nlp.build_s)
        )
        ratio = t_ac.median_s / t_ip.median_s
        authors_ratio = t_au.median_s / t_ip.median_s
    brute_ratio = t_bf.median_s / t_ac.median_s

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    table = markdown_table(
        ["method", "T*", "J^M", "phi(x_T)", "horizons solved", "total iterations", "median s", "compile / build s"],
        [[r.method, f(r.T, "d"), f(r.J_M, ".10g"), f(r.phi_T, ".4g"), r.horizons_solved, r.iterations,
          f"{r.median_s:.3f}", f"{r.setup_s:.2f}"] for r in rows],
    )
    notes = [
        f"Car case {case}, M = {M:g}, T_max = {T_max}; Options: max_iter {options.max_iter}, rtol {options.rtol:g}, "
        f"gtol {options.gtol:g}, utol {options.utol:g}. AC-OCP: {repeats} timed runs after the first (compiling) one; "
        f"brute force: {max(1, brute_repeats)} timed run(s), no compile (it reuses the search's program); IPOPT: {repeats} timed solves after 1 warm-up.",
        f"AC-OCP status: {res.status.name}; brute force's first cold hit agrees with the search's T*: "
        f"{bf.T_star is not None and bf.T_star == T_star}.",
        f"Brute force / AC-OCP time: {brute_ratio:.1f}x.",
    ]
    if missing:
        notes.append(missing)
    goal = None
    if ratio is not None:
        goal = ratio < 1.0
        notes.append(
            f"Goal (whole AC-OCP faster than one IPOPT solve at T*): AC-OCP / IPOPT = {ratio:.3f} -> "
            + ("met." if goal else "MISSED.")
            + f" Under AUTHORS_RULE: {authors_ratio:.3f}. The default rule also solves each restart horizon "
            "from the reference cut and the car's 4 hard steers (benchmarks/local_optima.py)."
        )
    report(f"Free final time, car case {case}: AC-OCP vs IPOPT at T* vs brute force", table, notes=notes,
           append=append, **({"results": results} if results is not None else {}), machine_info=info)
    return AcocpBenchmark(T_max, tuple(rows), ratio, brute_ratio, goal, missing)


def main(argv=None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--T-max", dest="T_max", type=int, default=150)
    ap.add_argument("--case", type=int, default=1, choices=sorted(carmod.CASES))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--brute-repeats", type=int, default=1)
    args = ap.parse_args(argv)
    run_with_json(args.json, lambda: run(args.T_max, case=args.case, repeats=args.repeats,
                                         brute_repeats=args.brute_repeats, append=not args.no_append))


if __name__ == "__main__":
    main()
