"""Exact first-hitting-time search vs brute force (a cold solve of every T in 1..T_max).

    python -m benchmarks.horizon_search [--case 1 2] [--t-max 150] [--repeats 3] [--no-append]

Both sides use the same solver and the same compiled program (padded to T_max; it skips the
padded stages of a short horizon in blocks), compiled before timing (compile time reported
apart). Brute force solves every T from zero controls and takes the smallest T with
phi(x_T) <= M; the exact search is
``first_hitting_time`` with the zero-only rule (warm start from T-1 plus cold restarts every
10 steps: ``AUTHORS_RULE``), stopping at T*. The ratio is brute / exact in the same run. Goal: >= 10x, same T*
(half the bound below). A second exact search runs the same rule with the warm chain's tolerance schedule
(``Rule.loose_rtol``, ``SCHEDULE_RULE``): timed in the same run, with its T* and J^M against the tight one's.

Where the exact search's time goes (second table): its solves split into the warm chain and the
cold restarts (wall time and iterations of each, from one run through a timing wrapper), and a
*bound*: any exact scan must solve each of the T* horizons 1..T* at least once, and no solve is cheaper than one iteration (rollout,
derivatives, backward pass, line search, gains), so the sum over T <= T* of the measured time
of a one-iteration solve at T bounds every exact scan with this solver from below;
brute / bound is the largest ratio any such scan could show.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import freehorizon as fh  # noqa: E402
from benchmarks._common import RESULTS, markdown_table, measure, parser, report  # noqa: E402
from freehorizon.systems.car import car  # noqa: E402

GOAL_RATIO = 10.0  # issue 18: half the bound (brute / bound, about 18x-21x)
LOOSE_RTOL = 1e-6  # the schedule's loose tolerance (tests/test_search_speed.py, scripts/ in the report)
# Both sides under the cold start alone: the benchmark times the scan, not the restart starts
# (what more starts cost is benchmarks/local_optima.py's table).
EXACT_RULE = fh.AUTHORS_RULE
BRUTE_RULE = dataclasses.replace(fh.AUTHORS_RULE, warm="cold")
SCHEDULE_RULE = dataclasses.replace(fh.AUTHORS_RULE, loose_rtol=LOOSE_RTOL)


class TimedProblem:
    """``problem`` for ``first_hitting_time`` (the part of the System protocol the search uses),
    timing each FH-OCP solve; every solve passes through to ``problem.solve`` unchanged."""

    def __init__(self, problem: fh.Problem):
        self.problem = problem
        self.M, self.beta, self.control_dim, self.name = problem.M, problem.beta, problem.control_dim, problem.name
        self.starts, self.stage_costs = problem.starts, problem.stage_costs
        self.calls: list[tuple[int, str, float, int]] = []  # (T, "warm" | "cold", seconds, iterations)

    def capacities(self, T_max):
        return self.problem.capacities(T_max)

    def solve(self, T, us_init=None, *, options=None, capacity=None, x0=None, extends=None):
        t = time.perf_counter()
        sol = self.problem.solve(T, us_init, options=options, capacity=capacity, x0=x0, extends=extends)
        cold = us_init is None and extends is None
        self.calls.append((T, "cold" if cold else "warm", time.perf_counter() - t, sol.iterations))
        return sol


@dataclasses.dataclass(frozen=True)
class CaseResult:
    case: int
    T_exact: int | None
    T_brute: int | None
    exact_s: float
    brute_s: float
    ratio: float
    warm_s: float
    warm_solves: int
    warm_iterations: int
    cold_s: float
    cold_solves: int
    cold_iterations: int
    bound_s: float  # sum over T <= T* of a one-iteration solve at T
    compile_s: float
    split_s: float  # wall time of the run through the timing wrapper that gave the split
    schedule_s: float = float("nan")  # the exact search under SCHEDULE_RULE
    T_schedule: int | None = None
    J_M_rel: float = float("nan")  # |J^M (schedule) - J^M (tight)| / J^M (tight)
    schedule_iterations: int = 0
    exact_iterations: int = 0

    @property
    def max_ratio(self) -> float:
        return self.brute_s / self.bound_s

    @property
    def schedule_ratio(self) -> float:
        return self.brute_s / self.schedule_s


def one_iteration_seconds(problem: fh.Problem, T: int, capacity: int, repeats: int = 5) -> float:
    """Median wall time of a solve at horizon T stopped after one iteration (from zero controls)."""
    options = fh.Options(max_iter=1)
    timing, _ = measure(lambda: fh.solve(problem, T, options=options, capacity=capacity), repeats=repeats, warmup=0)
    return timing.median_s


def run_case(case: int, t_max: int, repeats: int = 3) -> CaseResult:
    problem = car(case)
    t = time.perf_counter()
    fh.solve(problem, 5, capacity=t_max)  # the one program every horizon of the sweep runs in
    compile_s = time.perf_counter() - t
    fh.first_hitting_time(problem, t_max, rule=SCHEDULE_RULE)  # compiles the schedule's loose program
    exact_times, brute_times, schedule_times = [], [], []
    for _ in range(repeats):  # the two exact searches interleaved: the same load on both
        t = time.perf_counter()
        exact = fh.first_hitting_time(problem, t_max, rule=EXACT_RULE)
        exact_times.append(time.perf_counter() - t)
        t = time.perf_counter()
        scheduled = fh.first_hitting_time(problem, t_max, rule=SCHEDULE_RULE)
        schedule_times.append(time.perf_counter() - t)
    # The split into warm chain and cold restarts comes from one more run of the same search
    # through a timing wrapper.
    timed = TimedProblem(problem)
    t = time.perf_counter()
    fh.first_hitting_time(timed, t_max, rule=EXACT_RULE)
    split_s = time.perf_counter() - t
    for _ in range(repeats):
        t = time.perf_counter()
        brute = fh.first_hitting_time(problem, t_max, rule=BRUTE_RULE, stop_at_hit=False)
        brute_times.append(time.perf_counter() - t)
    exact_s, brute_s = statistics.median(exact_times), statistics.median(brute_times)
    warm = [c for c in timed.calls if c[1] == "warm"]
    cold = [c for c in timed.calls if c[1] == "cold"]
    T_star = exact.T_star if exact.T_star is not None else t_max
    fh.solve(problem, 1, options=fh.Options(max_iter=1), capacity=t_max)  # compile
    bound_s = sum(one_iteration_seconds(problem, T, t_max, repeats=3) for T in range(1, T_star + 1))
    return CaseResult(
        case, exact.T_star, brute.T_star, exact_s, brute_s, brute_s / exact_s,
        sum(c[2] for c in warm), len(warm), sum(c[3] for c in warm),
        sum(c[2] for c in cold), len(cold), sum(c[3] for c in cold),
        bound_s, compile_s, split_s, statistics.median(schedule_times), scheduled.T_star,
        _relative(scheduled.J_M, exact.J_M), sum(r.iterations for r in scheduled.table),
        sum(r.iterations for r in exact.table),
    )


def _relative(a, b) -> float:
    return float("nan") if a is None or b is None else abs(a - b) / abs(b)


def main(argv=None, *, results: Path = RESULTS) -> dict:
    ap = parser(__doc__, json=False)
    ap.add_argument("--case", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--t-max", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of each side; medians are reported")
    args = ap.parse_args(argv)
    out = {case: run_case(case, args.t_max, args.repeats) for case in args.case}
    table = markdown_table(
        ["problem", "T* exact", "T* brute", "same", "exact s", "brute s", "brute/exact",
         f"exact, schedule {LOOSE_RTOL:g}: T* / J^M rel. diff / s / iters (tight iters)", "brute/exact (schedule)",
         "compile s (apart)"],
        [[f"car case {r.case}", r.T_exact, r.T_brute, "yes" if r.T_exact == r.T_brute else "NO",
          f"{r.exact_s:.2f}", f"{r.brute_s:.2f}", f"{r.ratio:.1f}x",
          f"{r.T_schedule} / {r.J_M_rel:.1e} / {r.schedule_s:.2f} / {r.schedule_iterations} ({r.exact_iterations})",
          f"{r.schedule_ratio:.1f}x", f"{r.compile_s:.1f}"] for r in out.values()],
    )
    where = markdown_table(
        ["problem", "warm solves (s / n / iters)", "cold restarts (s / n / iters)",
         "bound: T* one-iteration solves (s)", "brute / bound (largest possible ratio)"],
        [[f"car case {r.case}", f"{r.warm_s:.2f} / {r.warm_solves} / {r.warm_iterations}",
          f"{r.cold_s:.2f} / {r.cold_solves} / {r.cold_iterations}", f"{r.bound_s:.3f}",
          f"{r.max_ratio:.1f}x"] for r in out.values()],
    )
    met = all(r.ratio >= GOAL_RATIO and r.T_exact == r.T_brute for r in out.values())
    met_schedule = all(r.schedule_ratio >= GOAL_RATIO and r.T_schedule == r.T_brute and r.J_M_rel <= 1e-9
                       for r in out.values())
    report(
        f"Horizon search: exact first hitting time vs brute force (T = 1..{args.t_max}, cold)",
        table + "\n\nWhere the exact search's time goes:\n\n" + where,
        notes=[
            f"Goal: brute/exact >= {GOAL_RATIO:.0f}x with the same T*: {'met' if met else 'MISSED'}; "
            f"with the schedule (same T*, J^M within 1e-9): {'met' if met_schedule else 'MISSED'}. "
            f"Times are medians of {args.repeats} runs of each side and exclude compilation (programs compiled first).",
            "Bound: every exact scan solves T = 1..T* (phi(x_T) is not monotone in T, so none may be "
            "skipped), each at least one iteration; the bound sums the measured one-iteration solve "
            "time at each T.",
        ],
        append=not args.no_append,
        results=results,
    )
    return out


if __name__ == "__main__":
    main()
