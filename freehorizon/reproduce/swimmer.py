"""MuJoCo swimmers, 3 and 6 links (this project): T* by a grid then a 1-step pass
(:func:`freehorizon.experiments.mujoco.sweep`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce import sweeps
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared


def config(quick: bool) -> dict:
    if quick:
        return {"links": {"3": {"grid_step": 10, "T_max": 20, "max_iter": 2, "exact": False}}}
    return {"links": {"3": {"grid_step": 100, "T_max": 1500, "max_iter": 30, "exact": False},
                      "6": {"grid_step": 100, "T_max": 3000, "max_iter": 30, "exact": True}}}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.systems.swimmer import swimmer

    cfg = config(quick)
    steps = Steps("swimmer", out, len(cfg["links"]), progress)
    rows = []
    for links, sweep in cfg["links"].items():
        d = steps(f"swimmer{links}", sweeps.sweep_step(lambda links=links: swimmer(int(links)), sweep, out,
                                                       f"swimmer{links}"))
        rows += compared(*sweeps.sweep_pairs(sweeps.sweep_name(f"swimmer{links}", sweep), d))
        rows += compared((f"swimmer{links} (grid {sweep['grid_step']}, {sweep['max_iter']} iterations): reaches "
                          f"Omega_M by T = {sweep['T_max']}", d["T_grid"] is not None))
    notes = ("dm_control's swimmers, the nose to the XML's target; zero padding of warm starts (the authors' rule), "
             "30 iterations per horizon (docs/mujoco.md).",)
    return steps.result("MuJoCo swimmers, 3 and 6 links (this project)", quick, rows, notes, config=cfg)


PART = Part("swimmer", "MuJoCo swimmers (this project)", run, config, sweeps.missing,
            code=(sweeps.sweep_step,))
