"""Car AC-OCP searches from N random starts: ``freehorizon.batch.lanes.solve_chunk`` vs a loop of
``first_hitting_time``, and where a vmapped fast path would spend its time.

Starts x0 = (p_x, p_y, theta, v) seeded uniform in [0, 20] x [-10, 15] x [-pi, pi] x [-2, 2]
(the map of issue 15), every search under the same Rule and Options up to ``--T-max``. Rows:
the wall time of all N searches by ``solve_chunk`` (one chunk) and by the loop, and their
results compared start by start (T*, status exactly; J^M relative).

The second table times the pieces of one iLQR iteration on the car (T = 50 in a program of
capacity 100) for one lane and for ``--lanes`` lanes under ``jax.vmap``, per lane: the
per-stage derivatives through the 100 Euler substeps (first and second order) are arithmetic
that one solve already vectorizes over stages, so vmap over lanes cannot make them cheaper
per lane, and they are most of an iteration. ``--quick`` runs 5 starts at T_max = 45.

    python -m benchmarks.batch_car [--starts 1000] [--T-max 100] [--rule default|authors] [--quick] [--no-append] [--json]
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._common import machine, markdown_table, parser, report, run_with_json

import freehorizon as fh
from freehorizon.batch import BatchStatus
from freehorizon.batch.lanes import solve_chunk
from freehorizon.horizon import AUTHORS_RULE, Rule
from freehorizon.ilqr.backend import JaxBackend
from freehorizon.ilqr.riccati import backward_pass
from freehorizon.systems.car import car

GOAL_RATIO = 5.0  # issue 15: the batched searches >= 5x faster than the loop on 2 cores
RULES = {"default": Rule(), "authors": AUTHORS_RULE}


def starts(N: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 20, N), rng.uniform(-10, 15, N), rng.uniform(-np.pi, np.pi, N),
                            rng.uniform(-2, 2, N)])


def _ms(fn, *args, repeats: int = 5) -> float:
    jax.block_until_ready(fn(*args))
    t = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(fn(*args))
    return 1e3 * (time.perf_counter() - t) / repeats


def vmap_pieces(lanes: int, T: int = 50, capacity: int = 100) -> list[tuple[str, float, float]]:
    """(piece, ms for one lane, ms per lane with ``lanes`` lanes vmapped) for one iLQR iteration's pieces."""
    p = car(1)
    b = JaxBackend(p.dynamics, p.running_cost, p.terminal_cost, capacity, second_order=True, blocked=True)
    x0, us = jnp.asarray(p.x0), jnp.full((capacity, 2), 0.1)
    X0, US, TT = jnp.tile(x0, (lanes, 1)), jnp.tile(us, (lanes, 1, 1)), jnp.full(lanes, T)
    roll = lambda x0, us, T: b.rollout(x0, us, T, 1.0)  # noqa: E731
    der = lambda xs, us, T, s: b.derivatives(xs, us, T, s)  # noqa: E731
    bw = lambda D, T: backward_pass(D, 0.0, 1.0, T, False, blocked=True)  # noqa: E731
    r, R = jax.jit(roll)(x0, us, T), jax.jit(jax.vmap(roll))(X0, US, TT)
    D = jax.jit(der)(r.xs, us, T, False)
    DD = jax.jit(jax.vmap(der))(R.xs, US, TT, jnp.zeros(lanes, bool))
    return [
        ("rollout", _ms(jax.jit(roll), x0, us, T), _ms(jax.jit(jax.vmap(roll)), X0, US, TT) / lanes),
        ("derivatives (first order)", _ms(jax.jit(der), r.xs, us, T, False),
         _ms(jax.jit(jax.vmap(der)), R.xs, US, TT, jnp.zeros(lanes, bool)) / lanes),
        ("derivatives (with DDP curvature)", _ms(jax.jit(der), r.xs, us, T, True),
         _ms(jax.jit(jax.vmap(der)), R.xs, US, TT, jnp.ones(lanes, bool)) / lanes),
        ("backward pass (Gauss-Newton)", _ms(jax.jit(bw), D, T), _ms(jax.jit(jax.vmap(bw)), DD, TT) / lanes),
    ]


@dataclasses.dataclass(frozen=True)
class BatchCarBenchmark:
    starts: int
    T_max: int
    rule: str
    chunk_s: float
    loop_s: float
    ratio: float  # loop time / chunk time (> 1: the chunk is faster)
    goal_met: bool
    same_results: bool
    max_rel_J_diff: float
    counts: dict
    pieces: list

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def run(N: int = 1000, T_max: int = 100, *, rule: str = "default", lanes: int = 32,
        append: bool = True) -> BatchCarBenchmark:
    info = machine()
    system, the_rule = car(1), RULES[rule]
    x0s = starts(N)
    fh.first_hitting_time(system.replace(x0=x0s[0]), T_max, rule=the_rule)  # compile outside the timings
    t = time.perf_counter()
    batch = solve_chunk(system, x0s, T_max, rule=the_rule)
    chunk_s = time.perf_counter() - t
    t = time.perf_counter()
    loop = [fh.first_hitting_time(system.replace(x0=x), T_max, rule=the_rule) for x in x0s]
    loop_s = time.perf_counter() - t
    T_loop = np.array([-1 if r.T_star is None else r.T_star for r in loop])
    st_loop = np.array([BatchStatus.of(r.status).code for r in loop])
    J_loop = np.array([np.nan if r.J_M is None else r.J_M for r in loop])
    same = bool(np.array_equal(T_loop, batch.T_star) and np.array_equal(st_loop, batch.status))
    both = np.isfinite(J_loop) & np.isfinite(batch.J_M)
    rel = float(np.max(np.abs(batch.J_M[both] - J_loop[both]) / np.abs(J_loop[both]))) if both.any() else 0.0
    ratio = loop_s / chunk_s
    pieces = vmap_pieces(lanes)
    table = markdown_table(
        ["searches", f"wall s ({N} starts)", "s / start", "loop / this"],
        [["solve_chunk (one chunk)", f"{chunk_s:.2f}", f"{chunk_s / N:.3f}", f"{ratio:.2f}"],
         ["loop of first_hitting_time", f"{loop_s:.2f}", f"{loop_s / N:.3f}", "1.00"]],
    )
    table += "\n\nOne iLQR iteration's pieces on the car (T = 50, capacity 100), one lane vs vmapped:\n\n"
    table += markdown_table(
        ["piece", "ms, 1 lane", f"ms per lane, {lanes} lanes vmapped", "vmap gain per lane"],
        [[name, f"{one:.3f}", f"{per:.3f}", f"{one / per:.2f}x"] for name, one, per in pieces],
    )
    notes = [
        f"Rule {rule!r}, T_max = {T_max}, {N} seeded starts over [0, 20] x [-10, 15] x [-pi, pi] x [-2, 2]; "
        "compilation outside the timings.",
        f"Results: T* and status {'identical' if same else 'DIFFER'} start by start; max relative J^M "
        f"difference {rel:.1e}; statuses {batch.counts()}.",
        f"Goal (>= {GOAL_RATIO:g}x): {ratio:.2f}x -> " + ("met." if ratio >= GOAL_RATIO else "MISSED."),
        "The vmap gains per lane (second table) bound what a vmapped chunk could win: the derivatives "
        "through the Euler substeps dominate an iteration and gain nothing from lanes.",
    ]
    report(f"Car searches, {N} starts: solve_chunk vs a loop of first_hitting_time", table, notes=notes,
           append=append, machine_info=info)
    return BatchCarBenchmark(N, T_max, rule, chunk_s, loop_s, ratio, ratio >= GOAL_RATIO, same, rel,
                             batch.counts(), pieces)


def main(argv=None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--starts", type=int, default=1000, help="random starts")
    ap.add_argument("--T-max", type=int, default=100, help="largest horizon of each search")
    ap.add_argument("--rule", choices=sorted(RULES), default="default", help="the Rule of every search")
    ap.add_argument("--lanes", type=int, default=32, help="lanes of the vmapped pieces table")
    ap.add_argument("--quick", action="store_true", help="5 starts, T_max = 45, 8 lanes: a smoke test")
    args = ap.parse_args(argv)
    N, T_max, lanes = (5, 45, 8) if args.quick else (args.starts, args.T_max, args.lanes)
    run_with_json(args.json, lambda: run(N, T_max, rule=args.rule, lanes=lanes, append=not args.no_append))


if __name__ == "__main__":
    main()
