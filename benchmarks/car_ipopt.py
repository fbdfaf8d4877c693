"""Car, horizon T (case 1): freehorizon iLQR vs CasADi + IPOPT (multiple shooting).

The problem (freehorizon's ``car(1)``; paper Section V), on the same discretized dynamics:

    minimize over xs [T+1, 4], us [T, 2]   sum_{k<T} 0.5 e_k'Q e_k + 0.5 u_k'R u_k + 0.5 e_T'S e_T
    subject to   xs[k+1] = F(xs[k], us[k])   (100 forward-Euler substeps of 0.001 s, u held)
                 xs[0] = x0,   e_k = xs[k] - (10, 5, 0, 0)
    IPOPT only:  |delta_k| <= 1 rad  (without a steering bound IPOPT winds the steering through
                 periods of tan; the bound |delta| <= 1 rad is inactive at the optimum)

IPOPT gets the exact Hessian of the Lagrangian from CasADi's AD, the NLP built once
(``build_s``, reported apart, like our compile time); each timed solve starts from the same
guess as freehorizon: us = 0 and xs = the rollout of us = 0. A second IPOPT row starts from
freehorizon's solution: that it stays there (same cost to ~1e-9) shows both sides minimize
the same function, whatever local minimum each finds from zero.

    python -m benchmarks.car_ipopt [--T 80] [--repeats 10] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks._common import (
    machine, markdown_table, measure, ms, not_installed, parser, profile_pieces, profile_table, report, run_with_json,
)

import freehorizon as fh
from freehorizon.systems import car as carmod

TIGHT = fh.Options(max_iter=500, rtol=1e-14, gtol=1e-16, utol=1e-14)
IPOPT_TOL = 1e-10
DELTA_BOUND = 1.0


def ipopt_car(T: int, x0, **kwargs) -> tuple[IpoptCar | None, str | None]:
    """``(IpoptCar(T, x0, **kwargs), None)``, or ``(None, the note)`` without CasADi."""
    try:
        return IpoptCar(T, x0, **kwargs), None
    except ImportError as exc:
        return None, not_installed("casadi", exc)


class IpoptCar:
    """The car FH-OCP at horizon ``T`` as a CasADi multiple-shooting NLP solved by IPOPT.

    ``solve(us_init [T, 2], xs_init [T+1, 4] or None)`` -> dict(cost, us [T, 2], xs [T+1, 4],
    iterations, status, stats); ``build_s`` is the construction time of the NLP and solver.
    """

    def __init__(self, T: int, x0, *, delta_bound: float = DELTA_BOUND, tol: float = IPOPT_TOL, expand: bool = True):
        import casadi as ca

        if T < 1:
            raise ValueError(f"`T` must be >= 1; got {T}")
        t0 = time.perf_counter()
        n, m = 4, 2
        self.T, self.n, self.m = T, n, m
        self.x0 = np.asarray(x0, dtype=float)
        x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)

        def ode(x, u):  # the same ODE as freehorizon.systems.car.car_ode
            return ca.vertcat(
                x[3] * ca.cos(x[2]), x[3] * ca.sin(x[2]), x[3] * ca.tan(u[1]) / carmod.WHEELBASE, u[0]
            )

        h = carmod.DT / carmod.SUBSTEPS
        x_next = x
        for _ in range(carmod.SUBSTEPS):
            x_next = x_next + h * ode(x_next, u)
        self.F = ca.Function("F", [x, u], [x_next])
        e = x - carmod.TARGET
        c = ca.Function(
            "c", [x, u], [0.5 * ca.dot(e, ca.mtimes(ca.DM(carmod.Q), e)) + 0.5 * ca.dot(u, ca.mtimes(ca.DM(carmod.R), u))]
        )
        phi = ca.Function("phi", [x], [0.5 * ca.dot(e, ca.mtimes(ca.DM(carmod.S), e))])
        X, U = ca.MX.sym("X", n, T + 1), ca.MX.sym("U", m, T)
        J = ca.sum2(c.map(T)(X[:, :T], U)) + phi(X[:, T])
        g = ca.vertcat(X[:, 0] - self.x0, ca.vec(X[:, 1:] - self.F.map(T)(X[:, :T], U)))
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.max_iter": 3000,
            "expand": expand,
        }
        self.solver = ca.nlpsol("car", "ipopt", {"x": w, "f": J, "g": g}, opts)
        nX = n * (T + 1)
        self.nX = nX
        self.lbx = np.full(w.shape[0], -np.inf)
        self.ubx = np.full(w.shape[0], np.inf)
        self.lbx[nX + 1 :: 2] = -delta_bound  # U is stored column-major: (a_0, delta_0, a_1, ...)
        self.ubx[nX + 1 :: 2] = delta_bound
        self.build_s = time.perf_counter() - t0

    def rollout(self, us) -> np.ndarray:
        xs = [self.x0]
        for u in np.asarray(us):
            xs.append(np.asarray(self.F(xs[-1], u)).ravel())
        return np.array(xs)

    def solve(self, us_init, xs_init=None) -> dict:
        us_init = np.asarray(us_init, dtype=float)
        if us_init.shape != (self.T, self.m):
            raise ValueError(f"`us_init` must have shape ({self.T}, {self.m}); got {us_init.shape}")
        xs_init = self.rollout(us_init) if xs_init is None else np.asarray(xs_init, dtype=float)
        w0 = np.concatenate([xs_init.ravel(), us_init.ravel()])  # vec of [n, T+1] == row-major [T+1, n]
        t0 = time.perf_counter()
        r = self.solver(x0=w0, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
        wall = time.perf_counter() - t0
        stats = self.solver.stats()
        wopt = np.asarray(r["x"]).ravel()
        return {
            "cost": float(r["f"]),
            "xs": wopt[: self.nX].reshape(self.T + 1, self.n),
            "us": wopt[self.nX :].reshape(self.T, self.m),
            "iterations": int(stats["iter_count"]),
            "status": str(stats["return_status"]),
            "stats": _split(stats, wall),
        }


def _split(stats: dict, wall: float) -> dict:
    """Wall seconds by part of one IPOPT solve; 'ipopt_internal' is the rest (KKT linear algebra)."""
    parts = {k[len("t_wall_"):]: float(v) for k, v in stats.items() if k.startswith("t_wall_nlp")}
    parts["ipopt_internal"] = wall - sum(parts.values())
    parts["total"] = wall
    return parts


@dataclasses.dataclass(frozen=True)
class Row:
    solver: str
    iterations: int
    cost: float
    rel_diff: float
    median_ms: float
    min_ms: float
    setup_s: float  # compile (freehorizon) or NLP construction (CasADi)
    status: str
    max_abs_delta: float


@dataclasses.dataclass(frozen=True)
class CarBenchmark:
    T: int
    case: int
    repeats: int
    rows: tuple[Row, ...]
    ratio: float | None  # freehorizon / IPOPT from zero, time per solve
    ipopt_time_split: dict | None
    profile: object | None
    casadi_missing: str | None

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["profile"] = None if self.profile is None else dataclasses.asdict(self.profile)
        return d


def run(
    T: int = 80,
    *,
    case: int = 1,
    repeats: int = 10,
    warmup: int = 1,
    profile: bool = True,
    append: bool = True,
    results: Path | None = None,
) -> CarBenchmark:
    """Run the benchmark, print its table and (``append``) add it to benchmarks/RESULTS.md."""
    info = machine()
    problem = carmod.car(case)
    rows = []
    timing, sol = measure(lambda: fh.solve(problem, T, options=TIGHT), repeats=repeats, warmup=warmup)
    ref = sol.total_cost
    rows.append(
        Row("freehorizon iLQR (tight)", sol.iterations, ref, 0.0, ms(timing.median_s), ms(timing.min_s),
            timing.compile_s, sol.status.name, float(np.abs(sol.us[:, 1]).max()))
    )
    ratio, split = None, None
    nlp, missing = ipopt_car(T, problem.x0)
    if missing is None:
        zeros = np.zeros((T, 2))
        timing_ip, r = measure(lambda: nlp.solve(zeros), repeats=repeats, warmup=warmup)
        rows.append(
            Row(f"CasADi + IPOPT, from us = 0 (|delta| <= {DELTA_BOUND:g})", r["iterations"], r["cost"],
                abs(r["cost"] - ref) / abs(ref), ms(timing_ip.median_s), ms(timing_ip.min_s), nlp.build_s,
                r["status"], float(np.abs(r["us"][:, 1]).max()))
        )
        split = r["stats"]
        timing_w, rw = measure(lambda: nlp.solve(sol.us, sol.xs), repeats=max(1, repeats // 2), warmup=0)
        rows.append(
            Row("CasADi + IPOPT, from freehorizon's solution", rw["iterations"], rw["cost"],
                abs(rw["cost"] - ref) / abs(ref), ms(timing_w.median_s), ms(timing_w.min_s), 0.0,
                rw["status"], float(np.abs(rw["us"][:, 1]).max()))
        )
        ratio = rows[0].median_ms / rows[1].median_ms
    prof = profile_pieces(problem, T, TIGHT, repeats=max(5, min(repeats, 20))) if profile else None

    table = markdown_table(
        ["solver", "iterations", "final cost", "rel. diff to freehorizon", "median ms/solve", "min ms",
         "compile / build s", "status", "max abs delta (rad)"],
        [[r.solver, r.iterations, f"{r.cost:.12g}", f"{r.rel_diff:.1e}", f"{r.median_ms:.2f}", f"{r.min_ms:.2f}",
          f"{r.setup_s:.2f}", r.status, f"{r.max_abs_delta:.3f}"] for r in rows],
    )
    notes = [
        f"Car case {case}, T = {T}, us_init = 0 (xs_init = its rollout for IPOPT); {repeats} timed solves after "
        f"{warmup} warm-up; freehorizon tight = rtol {TIGHT.rtol:g}, gtol {TIGHT.gtol:g}, utol {TIGHT.utol:g}; "
        f"IPOPT tol {IPOPT_TOL:g}, exact Hessian, MUMPS, NLP expanded to SX.",
    ]
    if missing:
        notes.append(missing)
    if ratio is not None:
        notes.append(f"Time ratio freehorizon / IPOPT (from zero): {ratio:.3f}.")
        top = sorted(((v, k) for k, v in split.items() if k != "total"), reverse=True)
        notes.append("IPOPT's last solve from zero, wall time by part: " + ", ".join(f"{k} {ms(v):.1f} ms" for v, k in top)
                     + f" (total {ms(split['total']):.1f} ms). CasADi's `jit` (C code generation) of this "
                     "NLP did not finish compiling within 10 minutes here, so IPOPT runs CasADi's SX virtual machine.")
    if prof is not None:
        table += "\n\nWhere freehorizon's time goes (tight options, same T):\n\n" + profile_table(prof)
    report(f"Car case {case}, T = {T}: freehorizon vs CasADi + IPOPT", table, notes=notes, append=append,
           **({"results": results} if results is not None else {}), machine_info=info)
    return CarBenchmark(T, case, repeats, tuple(rows), ratio, split, prof, missing)


def main(argv=None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--T", type=int, default=80, help="horizon (the paper's T* on the 10-step grid: 80)")
    ap.add_argument("--case", type=int, default=1, choices=sorted(carmod.CASES))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--no-profile", action="store_true")
    args = ap.parse_args(argv)
    run_with_json(args.json, lambda: run(args.T, case=args.case, repeats=args.repeats, warmup=args.warmup,
                                         profile=not args.no_profile, append=not args.no_append))


if __name__ == "__main__":
    main()
