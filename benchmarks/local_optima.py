"""Local optima of the search on random car starts: which restart starts define a good T*.

iLQR finds a local optimum per horizon, so T* and J^M depend on the starts a Rule tries at its
restart horizons (freehorizon.horizon.starts). This benchmark draws seeded random starts of the
paper's car (positions within ``--radius`` m of the target, any heading, speeds in -3..10) and
runs ``first_hitting_time(car(x0=...), 150, rule=...)`` under each rule below, in one run:

    authors          AUTHORS_RULE: restarts from the cold start alone, the first hit as it is
    zero+reference   the cold start and the reference plan cut to T (no system starts, no adoption)
    all starts, converged
                     Rule(screen=0): the cold start, the reference plan, and the car's own starts
                     (its four hard steers, systems.car.CORNER_STARTS), each converged; a cheaper
                     plan in Omega_M the check finds is returned
    default          Rule(): the same starts, each screened with 20 iterations and only the best
                     converged

For each rule: the share of starts whose J^M is more than 1 % above the best J^M any rule found
on that start, the largest such gap, how often its consistency check reported a cheaper plan,
and its total search time (compilation apart: every program is compiled before timing). The
peer, on the first ``--ipopt`` starts: CasADi + IPOPT (benchmarks/car_ipopt.py's NLP, |delta| <=
1 rad) at the default rule's T*, from several guesses (zeros, freehorizon's plan, the reference
cut, the four corners); goal: freehorizon's J_T within 1 % of, or below, the best IPOPT cost on
at least 98 % of those starts.

    python -m benchmarks.local_optima [--starts 200] [--ipopt 50] [--seed 0] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from benchmarks._common import RESULTS, markdown_table, parser, report, run_with_json  # noqa: E402

import freehorizon as fh  # noqa: E402
from freehorizon.systems import car as carmod  # noqa: E402

T_MAX = 150
GAP = 0.01  # a J^M more than 1 % above the best is "on a worse branch"
CAR_CORNERS = fh.corner_starts((2.0, 0.5), 10)
RULES = {
    "authors": fh.AUTHORS_RULE,
    "zero+reference": fh.Rule(starts=(fh.ZeroStart(), fh.ReferenceStart()), system_starts=False,
                              adopt_cheaper=False),
    "all starts, converged": fh.Rule(screen=0),
    "default": fh.Rule(),
}


def random_starts(count: int, seed: int, radius: float = 15.0) -> np.ndarray:
    """[count, 4] starts: uniform in the disc of ``radius`` about the target, any heading, v in -3..10."""
    rng = np.random.default_rng(seed)
    r = radius * np.sqrt(rng.uniform(size=count))
    a = rng.uniform(0.0, 2 * np.pi, size=count)
    target = carmod.TARGET
    return np.stack([target[0] + r * np.cos(a), target[1] + r * np.sin(a),
                     rng.uniform(-np.pi, np.pi, size=count), rng.uniform(-3.0, 10.0, size=count)], axis=1)


@dataclasses.dataclass(frozen=True)
class StartResult:
    x0: tuple[float, ...]
    T_star: dict  # rule -> T* (None: not reached)
    J_M: dict  # rule -> J^M (inf: not reached)
    status: dict  # rule -> HorizonStatus name
    seconds: dict  # rule -> search seconds


@dataclasses.dataclass(frozen=True)
class RuleSummary:
    rule: str
    worse_share: float  # share of starts with J^M > (1 + GAP) best
    worst_gap: float  # largest J^M / best - 1 over the starts this rule reached
    flagged: int  # starts whose check reported a cheaper plan (CHEAPER_FOUND)
    not_reached: int
    seconds: float
    time_ratio: float  # seconds / the authors' rule's seconds


@dataclasses.dataclass(frozen=True)
class IpoptRow:
    x0: tuple[float, ...]
    T: int
    ours: float
    ipopt_best: float
    best_guess: str
    within: bool


@dataclasses.dataclass(frozen=True)
class LocalOptimaBenchmark:
    starts: tuple[StartResult, ...]
    rules: tuple[RuleSummary, ...]
    zero_vs_default_share: float  # share of starts where the authors' and the default J^M differ by > 1 %
    zero_vs_default_max: float  # largest relative difference between them
    ipopt: tuple[IpoptRow, ...]
    ipopt_share: float | None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _search(x0, rule: fh.Rule):
    problem = carmod.car(x0=x0)
    t = time.perf_counter()
    res = fh.first_hitting_time(problem, T_MAX, rule=rule)
    return res, time.perf_counter() - t


def _compile_all() -> None:
    for rule in RULES.values():
        _search(carmod.CASES[1], rule)


def _summaries(starts: list[StartResult]) -> tuple[RuleSummary, ...]:
    best = np.array([min(s.J_M.values()) for s in starts])
    base_s = sum(s.seconds["authors"] for s in starts)
    out = []
    for name in RULES:
        J = np.array([s.J_M[name] for s in starts])
        reached = np.isfinite(J)
        gap = np.where(reached, J / best - 1.0, np.inf)
        secs = sum(s.seconds[name] for s in starts)
        worst = float(np.max(gap[reached])) if reached.any() else float("nan")
        out.append(RuleSummary(name, float(np.mean(gap > GAP)), worst,
                               sum(s.status[name] == "CHEAPER_FOUND" for s in starts),
                               sum(s.T_star[name] is None for s in starts), secs, secs / base_s))
    return tuple(out)


def _ipopt_row(x0, T: int, us: np.ndarray, J_T: float) -> IpoptRow | None:
    """IPOPT at horizon T from zeros, freehorizon's plan ``us``, the reference cut and the corners."""
    from benchmarks.car_ipopt import IpoptCar

    nlp = IpoptCar(T, x0)
    problem = carmod.car(x0=x0)
    ref = fh.reference_solve(problem, 500)
    guesses = {"zeros": np.zeros((T, 2)), "freehorizon": us, "reference": ref.us[:T]}
    for s in CAR_CORNERS:
        guesses[s.label] = s.controls(problem, T, None)
    costs = {}
    for name, us in guesses.items():
        r = nlp.solve(us)
        if r["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            costs[name] = r["cost"]
    if not costs:
        return None
    name = min(costs, key=costs.get)
    return IpoptRow(tuple(x0), T, J_T, costs[name], name, bool(J_T <= (1 + GAP) * costs[name]))


def run(count: int, ipopt: int, seed: int) -> LocalOptimaBenchmark:
    _compile_all()
    starts, ipopt_rows, plans = [], [], []
    for i, x0 in enumerate(random_starts(count, seed)):
        results = {name: _search(x0, rule) for name, rule in RULES.items()}
        starts.append(StartResult(
            tuple(float(v) for v in x0),
            {n: r.T_star for n, (r, _) in results.items()},
            {n: (r.J_M if r.J_M is not None else float("inf")) for n, (r, _) in results.items()},
            {n: r.status.name for n, (r, _) in results.items()},
            {n: s for n, (_, s) in results.items()},
        ))
        best = results["default"][0]
        if i < ipopt and best.T_star is not None:
            plans.append((x0, best.T_star, best.solution.us, best.solution.total_cost))
        print(f"start {i + 1}/{count}: " + ", ".join(f"{n} J^M = {starts[-1].J_M[n]:.5g}" for n in RULES),
              file=sys.stderr, flush=True)
    try:
        for j, plan in enumerate(plans):  # the peer after every search: its time stays out of theirs
            row = _ipopt_row(*plan)
            if row is not None:
                ipopt_rows.append(row)
            print(f"ipopt {j + 1}/{len(plans)}", file=sys.stderr, flush=True)
    except ImportError:
        ipopt_rows = []
    zero = np.array([s.J_M["authors"] for s in starts])
    default = np.array([s.J_M["default"] for s in starts])
    both = np.isfinite(zero) & np.isfinite(default)
    diff = np.full(len(starts), np.inf)  # a start only one rule reached differs by more than any bound
    diff[both] = np.abs(zero[both] - default[both]) / np.minimum(zero[both], default[both])
    share = float(np.mean([r.within for r in ipopt_rows])) if ipopt_rows else None
    largest = float(np.max(diff[both])) if both.any() else float("nan")
    return LocalOptimaBenchmark(tuple(starts), _summaries(starts), float(np.mean(diff > GAP)), largest,
                                tuple(ipopt_rows), share)


def main(argv=None, *, results: Path = RESULTS) -> LocalOptimaBenchmark:
    ap = parser(__doc__)
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--ipopt", type=int, default=50, help="starts also solved by IPOPT at the default rule's T*")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    return run_with_json(args.json, lambda: _report(run(args.starts, args.ipopt, args.seed), args, results))


def _report(res: LocalOptimaBenchmark, args, results: Path) -> LocalOptimaBenchmark:
    table = markdown_table(
        ["rule", "J^M > 1 % above the best rule (or not reached)", "largest gap (reached)", "check flagged",
         "not reached", "search s",
         "time / authors"],
        [[r.rule, f"{100 * r.worse_share:.1f} %", f"{100 * r.worst_gap:.1f} %", r.flagged, r.not_reached,
          f"{r.seconds:.1f}", f"{r.time_ratio:.2f}x"] for r in res.rules],
    )
    notes = [
        f"{len(res.starts)} seeded random car starts (seed {args.seed}; within 15 m of the target, any heading, "
        f"v in -3..10), T_max = {T_MAX}. authors vs default: J^M differs by more than 1 % on "
        f"{100 * res.zero_vs_default_share:.1f} % of starts (or only one reaches Omega_M), by at most "
        f"{100 * res.zero_vs_default_max:.1f} % where both reach it.",
        "Search seconds exclude compilation; the default rule's time includes its reference solve (T = 500).",
    ]
    if res.ipopt_share is not None:
        bad = [r for r in res.ipopt if not r.within]
        notes.append(
            f"IPOPT peer on {len(res.ipopt)} starts at the default rule's T* (best of zeros, freehorizon's plan, "
            f"reference cut, 4 corners): freehorizon's J_T within 1 % of or below the best IPOPT cost on "
            f"{100 * res.ipopt_share:.0f} % (goal >= 98 %: {'met' if res.ipopt_share >= 0.98 else 'MISSED'})."
            + ("" if not bad else " Exceptions: " + "; ".join(
                f"x0 = ({', '.join(f'{v:.2f}' for v in r.x0)}), T = {r.T}: ours {r.ours:.5g} vs IPOPT {r.ipopt_best:.5g}"
                f" ({r.best_guess})" for r in bad))
        )
    else:
        notes.append("IPOPT peer not run (casadi missing or --ipopt 0).")
    report("Local optima: restart starts on random car starts", table, notes=notes, append=not args.no_append,
           results=results)
    return res


if __name__ == "__main__":
    main()
