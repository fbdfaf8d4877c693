"""Fish sweeps: what converging costs against the sweep it replaces, with and without Anderson.

    baseline   squash, the older budget (30 iterations case 1, 20 case 2), no acceleration
    rule       box limits on ctrlrange, 100 iterations per horizon, the finite-difference
               stopping rule (``SweepConfig()``: what ``freehorizon solve fish`` runs)
    anderson   rule + Anderson acceleration of depth 3 (``SweepConfig(anderson=3)``)

each a full :func:`freehorizon.experiments.mujoco.sweep` (grid pass, then the 1-step pass) in this
process, one after the other, no checkpoints; wall seconds by time.perf_counter, after a warm-up
that compiles the backward pass of every capacity both control modes use (one 1-iteration solve
each), so no row pays compilation. Printed: T*
(grid), J^M, converged horizons, iterations and wall time, and each row's ratio to the baseline
(issue 14's goal: converging within 2x of it).

    python -m benchmarks.mujoco_sweep [--case 1|2] [--quick] [--json] [--no-append]

``--quick`` (the smoke test): grid step 5 to T = 10, 3 iterations, no 1-step pass.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks._common import markdown_table, parser, report, run_with_json  # noqa: E402

from freehorizon import Options  # noqa: E402
from freehorizon.experiments.mujoco import SweepConfig, sweep  # noqa: E402
from freehorizon.systems.fish import fish  # noqa: E402

GRIDS = {1: dict(grid_step=25, T_max=400), 2: dict(grid_step=50, T_max=1000)}
BASELINE_ITERATIONS = {1: 30, 2: 20}


@dataclasses.dataclass(frozen=True)
class Row:
    name: str
    squash: bool
    T_grid: int | None
    T_star: int | None
    J_M: float | None
    converged: int
    horizons: int
    iterations: int
    seconds: float


@dataclasses.dataclass(frozen=True)
class SweepBenchmark:
    case: int
    rows: tuple[Row, ...]

    def ratio(self, row: Row) -> float:
        return row.seconds / self.rows[0].seconds

    def as_dict(self) -> dict:
        return dict(case=self.case, rows=[dataclasses.asdict(r) | {"ratio": self.ratio(r)} for r in self.rows])


def configs(case: int, quick: bool) -> list[tuple[str, bool, SweepConfig]]:
    """(name, squash, config) of the three sweeps."""
    grid = dict(grid_step=5, T_max=10, exact=False) if quick else GRIDS[case]
    budget = 3 if quick else None
    base = SweepConfig(**grid, max_iter=budget or BASELINE_ITERATIONS[case])
    rule = SweepConfig(**grid, **({"max_iter": budget} if budget else {}))
    return [("baseline (squash, %d iterations)" % base.max_iter, True, base),
            ("rule (box, %d iterations)" % rule.max_iter, False, rule),
            ("rule + anderson 3", False, dataclasses.replace(rule, anderson=3))]


def warm_up(case: int, T_max: int) -> None:
    """Compile the backward pass (unbounded for the squash, box-limited for the box) at every
    capacity a sweep to T_max uses: one 1-iteration solve each."""
    for squash in (True, False):
        system = fish(case, substeps=5, squash=squash)
        for capacity in system.capacities(T_max):
            system.solve(min(capacity, T_max), options=Options(max_iter=1), capacity=capacity)


def run(case: int, quick: bool) -> SweepBenchmark:
    rows = []
    todo = configs(case, quick)
    warm_up(case, todo[0][2].T_max)
    for name, squash, config in todo:
        system = fish(case, substeps=5, squash=squash)
        t0 = time.perf_counter()
        res = sweep(system, config=config)
        seconds = time.perf_counter() - t0
        table = list(res.grid.table) + ([] if res.exact is None else list(res.exact.table))
        rows.append(Row(name, squash, res.T_grid, res.T_star, res.J_M,
                        sum(r.status.name == "CONVERGED" for r in table), len(table),
                        sum(r.iterations for r in table), seconds))
    return SweepBenchmark(case, tuple(rows))


def main():
    ap = parser(__doc__)
    ap.add_argument("--case", type=int, choices=(1, 2), default=1)
    ap.add_argument("--quick", action="store_true", help="smoke test: a 2-horizon grid, 3 iterations")
    args = ap.parse_args()

    def call():
        b = run(args.case, args.quick)
        table = markdown_table(
            ["sweep", "T* (grid)", "J^M", "CONVERGED / horizons", "iterations", "wall s", "/ baseline", "goal <= 2x"],
            [(r.name, f"{r.T_star} ({r.T_grid})", "-" if r.J_M is None else round(r.J_M, 3),
              f"{r.converged} / {r.horizons}", r.iterations, round(r.seconds, 1), f"{b.ratio(r):.2f}x",
              "-" if i == 0 else ("met" if b.ratio(r) <= 2 else "MISSED")) for i, r in enumerate(b.rows)])
        report(f"Fish case {args.case} sweeps: converging against the sweep it replaces" + (" (quick)" if args.quick else ""),
               table, notes=["Each a full sweep (grid pass, then the 1-step pass below the grid hit) in one process, "
                             "one after the other, 2 worker processes, line-search batch 2, no checkpoints; "
                             "the backward pass compiled beforehand for every capacity (no row pays compilation)."],
               append=not args.no_append and not args.quick)
        return b

    run_with_json(args.json, call)


if __name__ == "__main__":
    main()
