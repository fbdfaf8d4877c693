"""The fish with box limits, converged horizons (this project): ``freehorizon solve fish --case 1``.

The documented MuJoCo result: box limits on the model's ctrlrange (``fish(case, squash=False)``),
100 iterations per horizon and the stopping rule for finite-difference derivatives
(:class:`freehorizon.experiments.mujoco.SweepConfig`: rtol = gtol = 1e-6 over 3 steps), T* by a
25-step grid then a 1-step pass (:func:`freehorizon.experiments.mujoco.sweep`). Its rows are the
README's fish row: T* of both passes, J^M, how many horizons of the exact pass converged and
whether the plan at T* did, the iterations of both passes, and the torso's distance to the
target at T*,

    distance = r sqrt(phi(x_T*) / M)     (phi = 0.5 S |p - p*|^2 with S = 2 M / r^2, r = RADIUS)
"""

from __future__ import annotations

import math

from freehorizon.progress import Progress
from freehorizon.reproduce import sweeps
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import Row, compared


def config(quick: bool) -> dict:
    if quick:
        return {"substeps": 5, "cases": {"1": {"grid_step": 10, "T_max": 20, "max_iter": 2, "exact": False}}}
    return {"substeps": 5, "cases": {"1": {"grid_step": 25, "T_max": 400, "max_iter": 100, "rtol": 1e-6,
                                           "rtol_window": 3, "gtol": 1e-6, "exact": True}}}


def box_rows(name: str, d: dict) -> list[Row]:
    """The rows of one sweep's step data ``d`` (module docstring); ``name`` carries its settings."""
    from freehorizon.systems.fish import RADIUS

    hit = [r for r in d["exact"] if r["T"] == d["T_star"]]
    distance = RADIUS * math.sqrt(max(hit[0]["phi_T"], 0.0) / d["M"]) if hit else None
    return compared(*sweeps.sweep_pairs(name, d),
                    (f"{name}: horizons of the exact pass", len(d["exact"])),
                    (f"{name}: converged horizons of the exact pass",
                     sum(r["status"] == "CONVERGED" for r in d["exact"])),
                    (f"{name}: the plan at T* converged", bool(hit) and hit[0]["status"] == "CONVERGED"),
                    (f"{name}: iLQR iterations, both passes", sum(r["iterations"] for r in d["grid"] + d["exact"])),
                    (f"{name}: torso's distance to the target at T* (m)", distance))


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.systems.fish import fish

    cfg = config(quick)
    steps = Steps("fish-box", out, len(cfg["cases"]), progress)
    rows = []
    for case, sweep in cfg["cases"].items():
        d = steps(f"case{case}", sweeps.sweep_step(
            lambda case=case: fish(int(case), substeps=cfg["substeps"], squash=False), sweep, out, f"case{case}"))
        rows += box_rows(sweeps.sweep_name(f"fish case {case}, box limits", sweep), d)
    notes = ("`freehorizon solve fish --case 1`: box limits on ctrlrange, 100 iterations per horizon and the stopping "
             "rule for finite-difference derivatives (docs/mujoco.md); a horizon that stops at the budget is "
             "UNCONVERGED: its plan is the budget's, not a stationary point.",)
    return steps.result("MuJoCo fish with box limits: `freehorizon solve fish --case 1` (this project)", quick, rows,
                        notes, config=cfg)


PART = Part("fish-box", "MuJoCo fish with box limits (this project)", run, config, sweeps.missing,
            code=(sweeps.sweep_step,))
