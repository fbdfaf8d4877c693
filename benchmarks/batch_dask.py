"""A value map on a Dask LocalCluster: 1 worker vs 2 workers on the same 1,000-start car map.

    python -m benchmarks.batch_dask [--starts 1000] [--t-max 150] [--chunk-size 25]
                                    [--rule default|scan] [--workers 1 2] [--quick] [--no-append]

The map: the car's starts on a regular grid of p_x in [0, 20] m, p_y in [-10, 15] m (heading 0,
speed 0; ``--starts`` rounded to a grid of 40 x 25 for 1,000), searched by
:func:`freehorizon.batch.first_hitting_times` with ``executor=Dask(client)`` on a
``LocalCluster`` of 1 and then 2 worker processes (one thread each, XLA single-threaded:
:func:`freehorizon.batch.executors.local_cluster`). Both runs use the same chunks. Before the
timed run every worker solves the first chunk and a start that runs to T_max (compiling every
program the map uses), so the wall time is the map's; the warm-up is reported apart. The
speed-up is t(1 worker) / t(2 workers) in the same run, and the two maps must be equal bit for
bit. Goal: >= 1.8x on 2 cores.

``--rule default`` is the library's default Rule (restarts from the cold start and the
reference every 10 horizons, the car's corner starts); ``scan`` the warm 1-step scan alone
(no restarts), about 3x cheaper per start. ``--quick``: 24 starts, T_max 60, the scan rule,
chunks of 2 (a smoke run; its ratio says little: too few chunks to even out).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from benchmarks._common import RESULTS, markdown_table, parser, report  # noqa: E402
from freehorizon.batch import Dask, GridSpec, first_hitting_times  # noqa: E402
from freehorizon.batch.executors import local_cluster, solve_chunk_task  # noqa: E402
from freehorizon.horizon import ZERO_ONLY, Rule  # noqa: E402
from freehorizon.systems.car import car  # noqa: E402

GOAL_SPEEDUP = 1.8
X_RANGE, Y_RANGE = (0.0, 20.0), (-10.0, 15.0)
RULES = {"default": Rule(), "scan": Rule(starts=ZERO_ONLY, system_starts=False, restart_every=0)}


def map_grid(starts: int) -> GridSpec:
    """About ``starts`` car starts on a grid of aspect 20 : 25 (40 x 25 for 1,000)."""
    nx = max(2, round(math.sqrt(starts * 1.6)))
    ny = max(2, round(starts / nx))
    return GridSpec((0, 1), (np.linspace(*X_RANGE, nx), np.linspace(*Y_RANGE, ny)),
                    np.array([X_RANGE[0], Y_RANGE[0], 0.0, 0.0]), names=("p_x (m)", "p_y (m)"))


FAR = np.array([500.0, 5.0, 0.0, 0.0])  # a start that cannot reach Omega_M: its search runs every horizon


def _warm(system, x0s, T_max, rule, options):
    """Run on every worker before timing: the first chunk and a start that runs to T_max (every
    capacity's program) are solved, so the timed run compiles nothing."""
    t = time.perf_counter()
    solve_chunk_task(system, x0s, T_max, rule, options, False)
    return time.perf_counter() - t


def run_on(workers: int, system, spec: GridSpec, *, T_max: int, rule: Rule, chunk_size: int) -> dict:
    """The map on a fresh LocalCluster of ``workers`` processes: warm-up, then the timed run."""
    from distributed import Client, get_task_stream

    x0s = spec.starts()
    with local_cluster(workers) as cluster, Client(cluster) as client:
        t = time.perf_counter()
        warm = client.run(_warm, system, np.vstack([x0s[:chunk_size], FAR]), T_max, rule, None)
        warm_s = time.perf_counter() - t
        cpu0 = client.run(time.process_time)
        t = time.perf_counter()
        with get_task_stream(client) as stream:
            result = first_hitting_times(system, None, T_max, grid=spec, rule=rule, executor=Dask(client),
                                         chunk_size=chunk_size)
        seconds = time.perf_counter() - t
        cpu1 = client.run(time.process_time)
    busy = sum(p["stop"] - p["start"] for task in stream.data for p in task["startstops"] if p["action"] == "compute")
    return {"workers": workers, "seconds": seconds, "warm_s": warm_s, "warm_worker_s": sorted(warm.values()),
            "task_s": busy, "cpu_s": sum(cpu1[a] - cpu0[a] for a in cpu1), "result": result}


def main(argv=None, *, results: Path = RESULTS) -> dict:
    ap = parser(__doc__, json=False)
    ap.add_argument("--starts", type=int, default=1000, help="starts of the map (rounded to a grid)")
    ap.add_argument("--t-max", type=int, default=150)
    ap.add_argument("--chunk-size", type=int, default=25, help="starts per chunk (one Dask task each)")
    ap.add_argument("--rule", choices=sorted(RULES), default="default")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--quick", action="store_true", help="24 starts, T_max 60, the scan rule, chunks of 2")
    args = ap.parse_args(argv)
    if args.quick:
        args.starts, args.t_max, args.rule, args.chunk_size = 24, 60, "scan", 2
    if args.starts < 4 or args.t_max < 1 or args.chunk_size < 1 or not args.workers or min(args.workers) < 1:
        ap.error("--starts >= 4, --t-max >= 1, --chunk-size >= 1, --workers >= 1 each")
    spec = map_grid(args.starts)
    system = car(x0=spec.base)
    rule = RULES[args.rule]
    runs = [run_on(w, system, spec, T_max=args.t_max, rule=rule, chunk_size=args.chunk_size)
            for w in args.workers]
    base = runs[0]
    rows, equal = [], True
    for r in runs:
        same = all(np.array_equal(getattr(r["result"], f), getattr(base["result"], f), equal_nan=True)
                   for f in ("T_star", "J_M", "phi_T_star", "status", "iterations"))
        equal &= same
        rows.append([r["workers"], r["seconds"], len(r["result"]) / r["seconds"], base["seconds"] / r["seconds"],
                     r["task_s"], r["cpu_s"], r["warm_s"], "yes" if same else "NO"])
    N = len(base["result"])
    chunks = -(-N // args.chunk_size)
    counts = base["result"].counts()
    speedup = base["seconds"] / runs[-1]["seconds"] if len(runs) > 1 else float("nan")
    table = markdown_table(["workers", "map wall (s)", "starts / s", f"speed-up vs {base['workers']}",
                            "task wall, summed (s)", "worker CPU (s)", "warm-up (s, compile)",
                            f"map equal to {base['workers']} worker"], rows)
    notes = [
        f"{N} car starts on a {spec.shape[0]} x {spec.shape[1]} grid (p_x in {list(X_RANGE)}, p_y in "
        f"{list(Y_RANGE)}, heading 0, speed 0), T_max = {args.t_max}, rule `{args.rule}`, {chunks} chunks of "
        f"{args.chunk_size}; statuses {', '.join(f'{k.lower()} {v}' for k, v in counts.items() if v)}.",
        f"Speed-up {speedup:.2f}x (goal >= {GOAL_SPEEDUP}x): t(1 worker) / t(2 workers) in this run.",
        "LocalCluster workers are processes with one thread each and XLA single-threaded; each worker solved "
        "the first chunk and a start that runs to T_max before timing (its compilation: the warm-up column).",
        "Task wall, summed: the compute time of every chunk task as Dask recorded it, added over workers; "
        "worker CPU: the CPU seconds the workers' processes used during the map. With free cores both stay "
        "near the 1-worker map's wall time at any worker count; a summed task wall well above the CPU "
        "seconds means the workers waited for cores (other jobs on the machine).",
        "The machine is shared and loaded by other jobs (load average below): the ratio is only meaningful "
        "within one run and is capped by the cores the other jobs leave free.",
    ]
    report("Dask LocalCluster: 1 vs 2 workers on one car map", table, notes=notes, append=not args.no_append,
           results=results)
    return {"speedup": speedup, "equal": equal, "rows": rows, "starts": N}


if __name__ == "__main__":
    main()
