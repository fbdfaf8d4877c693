"""Car, horizon T, steering limit |delta| <= D: freehorizon's box iLQR vs CasADi + IPOPT, same bounds.

The problem (freehorizon's ``car(case, steer_max=D)``; paper Section V with an actuator limit):

    minimize over xs [T+1, 4], us [T, 2]   sum_{k<T} 0.5 e_k'Q e_k + 0.5 u_k'R u_k + 0.5 e_T'S e_T
    subject to   xs[k+1] = F(xs[k], us[k])   (100 forward-Euler substeps of 0.001 s, u held)
                 xs[0] = x0,   e_k = xs[k] - (10, 5, 0, 0),   |delta_k| <= D

freehorizon solves it by control-limited DDP (a box QP per stage, clamping rollouts); IPOPT
solves the multiple-shooting NLP of :class:`benchmarks.car_ipopt.IpoptCar` (the same CasADi
model, exact Hessian) with the bound D on every delta as a variable bound. The default D =
0.03 rad is active: the unbounded plan at T = 80 steers up to ~0.05 rad. Both start from the
same guess, us = 0 (xs = its rollout for IPOPT); a second IPOPT row starts from freehorizon's
solution, the same basin by construction: that it stays there (costs equal to 1e-6 relative)
shows both minimize the same bounded problem. Times are medians of ``repeats`` solves after a
warm-up, the three solvers' timed calls interleaved; the ratio is freehorizon / IPOPT.

    python -m benchmarks.box_ipopt [--T 80] [--steer-max 0.03] [--repeats 5] [--quick] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks._common import machine, markdown_table, measure_interleaved, ms, parser, report, run_with_json
from benchmarks.car_ipopt import IPOPT_TOL, TIGHT, ipopt_car

import freehorizon as fh
from freehorizon.systems import car as carmod

STEER_MAX = 0.03  # rad; active at T = 80 (the unbounded case 1 plan steers up to ~0.05 rad)
QUICK = dict(T=20, repeats=1, warmup=0)


@dataclasses.dataclass(frozen=True)
class Row:
    solver: str
    iterations: int
    cost: float
    rel_diff: float  # |cost - freehorizon's| / |freehorizon's|
    median_ms: float
    min_ms: float
    setup_s: float  # compile (freehorizon) or NLP construction (CasADi)
    status: str
    max_abs_delta: float  # max_k |delta_k| of the returned plan (<= steer_max up to IPOPT's bound tolerance)


@dataclasses.dataclass(frozen=True)
class BoxIpoptBenchmark:
    T: int
    case: int
    steer_max: float
    repeats: int
    rows: tuple[Row, ...]  # freehorizon; IPOPT from us = 0; IPOPT from freehorizon's solution
    unbounded_max_abs_delta: float  # the unbounded plan's max |delta| at T (> steer_max: the limit is active)
    ratio_same_guess: float | None  # freehorizon / IPOPT from us = 0, time per solve
    ratio_same_basin: float | None  # freehorizon / IPOPT from freehorizon's solution
    casadi_missing: str | None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def run(
    T: int = 80,
    *,
    case: int = 1,
    steer_max: float = STEER_MAX,
    repeats: int = 5,
    warmup: int = 1,
    append: bool = True,
    results: Path | None = None,
) -> BoxIpoptBenchmark:
    """Run the benchmark, print its table and (``append``) add it to benchmarks/RESULTS.md."""
    info = machine()
    problem = carmod.car(case, steer_max=steer_max)
    unbounded = fh.solve(carmod.car(case), T, options=TIGHT)
    last = {}

    def fh_solve():
        last["sol"] = fh.solve(problem, T, options=TIGHT)  # deterministic: the same plan every call
        return last["sol"]

    solvers = {"fh": fh_solve}  # first in the dict: its first call precedes IPOPT's from its solution
    nlp, missing = ipopt_car(T, problem.x0, delta_bound=steer_max)
    if missing is None:
        zeros = np.zeros((T, 2))
        solvers["ipopt zero"] = lambda: nlp.solve(zeros)
        solvers["ipopt basin"] = lambda: nlp.solve(last["sol"].us, last["sol"].xs)
    timed = measure_interleaved(solvers, repeats=repeats, warmup=warmup)
    t_fh, sol = timed["fh"]
    ref = sol.total_cost
    rows = [Row("freehorizon box iLQR (tight), from us = 0", sol.iterations, ref, 0.0, ms(t_fh.median_s),
                ms(t_fh.min_s), t_fh.compile_s, sol.status.name, float(np.abs(sol.us[:, 1]).max()))]
    for key, label, setup in (("ipopt zero", "CasADi + IPOPT, from us = 0", True),
                              ("ipopt basin", "CasADi + IPOPT, from freehorizon's solution", False)):
        if key not in timed:
            continue
        t, r = timed[key]
        rows.append(Row(label, r["iterations"], r["cost"], abs(r["cost"] - ref) / abs(ref), ms(t.median_s),
                        ms(t.min_s), nlp.build_s if setup else 0.0, r["status"], float(np.abs(r["us"][:, 1]).max())))
    ratios = [rows[0].median_ms / r.median_ms for r in rows[1:]]
    ratio_zero, ratio_basin = (ratios + [None, None])[:2]
    table = markdown_table(
        ["solver", "iterations", "final cost", "rel. diff to freehorizon", "median ms/solve", "min ms",
         "compile / build s", "status", "max abs delta (rad)"],
        [[r.solver, r.iterations, f"{r.cost:.12g}", f"{r.rel_diff:.1e}", f"{r.median_ms:.2f}", f"{r.min_ms:.2f}",
          f"{r.setup_s:.2f}", r.status, f"{r.max_abs_delta:.6g}"] for r in rows],
    )
    u_free = float(np.abs(unbounded.us[:, 1]).max())
    notes = [
        f"Car case {case}, T = {T}, |delta| <= {steer_max:g} rad (the unbounded plan at this T steers up to "
        f"{u_free:.4g} rad: the limit is {'active' if u_free > steer_max else 'INACTIVE'}), acceleration unbounded; "
        f"{repeats} timed solves per solver after the first call and {warmup} warm-up, interleaved.",
        f"freehorizon tight = rtol {TIGHT.rtol:g}, gtol {TIGHT.gtol:g}, utol {TIGHT.utol:g}; IPOPT tol {IPOPT_TOL:g}, "
        "exact Hessian, MUMPS, NLP expanded to SX, the limit as variable bounds on every delta_k (IPOPT relaxes "
        "them by its bound_relax_factor, 1e-8 rad here, so its plans may steer up to D + 1e-8).",
    ]
    if missing:
        notes.append(missing)
    else:
        notes.append(f"Time ratio freehorizon / IPOPT: {ratio_zero:.3g} (both from us = 0), "
                     f"{ratio_basin:.3g} (IPOPT from freehorizon's solution).")
    report(f"Car case {case}, T = {T}, |delta| <= {steer_max:g}: freehorizon box iLQR vs CasADi + IPOPT", table,
           notes=notes, append=append, **({"results": results} if results is not None else {}), machine_info=info)
    return BoxIpoptBenchmark(T, case, steer_max, repeats, tuple(rows), u_free, ratio_zero, ratio_basin, missing)


def main(argv=None) -> BoxIpoptBenchmark:
    ap = parser(__doc__)
    ap.add_argument("--T", type=int, default=80, help="horizon (the paper's T* on the 10-step grid: 80)")
    ap.add_argument("--case", type=int, default=1, choices=sorted(carmod.CASES))
    ap.add_argument("--steer-max", type=float, default=STEER_MAX, help="steering limit D (rad)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run: T = {QUICK['T']}, 1 timed solve, no warm-up, nothing appended")
    args = ap.parse_args(argv)
    T, repeats, warmup = (QUICK["T"], QUICK["repeats"], QUICK["warmup"]) if args.quick else (args.T, args.repeats,
                                                                                           args.warmup)
    return run_with_json(args.json, lambda: run(T, case=args.case, steer_max=args.steer_max, repeats=repeats,
                                                warmup=warmup, append=not (args.no_append or args.quick)))


if __name__ == "__main__":
    main()
