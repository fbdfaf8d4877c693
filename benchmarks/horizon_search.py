"""Exact first-hitting-time search vs brute force (a cold solve of every T in 1..T_max).

    python benchmarks/horizon_search.py [--case 1|2] [--t-max 150] [--no-append]

Both sides use the same solver and the same compiled programs (capacity buckets), which are
compiled before timing (compile time reported apart). Brute force solves every T from zero
controls and takes the smallest T with phi(x_T) <= M; the exact search is
``first_hitting_time`` with its default rule (warm start from T-1 plus cold restarts every
10 steps), stopping at T*. The ratio is brute / exact in the same run. Goal: >= 20x, same T*.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import freehorizon as fh  # noqa: E402
from benchmarks._common import markdown_table, report  # noqa: E402
from freehorizon.horizon import capacities  # noqa: E402
from freehorizon.systems.car import car  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--t-max", type=int, default=150)
    ap.add_argument("--no-append", action="store_true", help="print only; do not append to RESULTS.md")
    args = ap.parse_args(argv)
    rows, out = [], {}
    for case in args.case:
        problem = car(case)
        t = time.perf_counter()
        for cap in capacities(args.t_max):
            fh.solve(problem, min(cap, 5), capacity=cap)
        compile_s = time.perf_counter() - t
        t = time.perf_counter()
        exact = fh.first_hitting_time(problem, args.t_max)
        exact_s = time.perf_counter() - t
        t = time.perf_counter()
        brute = fh.first_hitting_time(problem, args.t_max, warm="cold", stop_at_hit=False)
        brute_s = time.perf_counter() - t
        brute_T = brute.T_star
        it_exact = sum(r.iterations for r in exact.table)
        it_brute = sum(r.iterations for r in brute.table)
        ratio = brute_s / exact_s
        out[case] = dict(exact_s=exact_s, brute_s=brute_s, ratio=ratio, T_exact=exact.T_star, T_brute=brute_T)
        rows.append([
            f"car case {case}", exact.T_star, brute_T, "yes" if exact.T_star == brute_T else "NO",
            f"{exact_s:.2f}", len(exact.table), it_exact, f"{brute_s:.2f}", len(brute.table), it_brute,
            f"{ratio:.1f}x", f"{compile_s:.1f}",
        ])
    table = markdown_table(
        ["problem", "T* exact", "T* brute", "same", "exact s", "horizons", "iters", "brute s", "horizons",
         "iters", "brute/exact", "compile s (apart)"],
        rows,
    )
    report(
        f"Horizon search: exact first hitting time vs brute force (T = 1..{args.t_max}, cold)",
        table,
        notes=["Goal: brute/exact >= 20x with the same T*. Times exclude compilation (programs compiled first)."],
        append=not args.no_append,
    )
    return out


if __name__ == "__main__":
    main()
