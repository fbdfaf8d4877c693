"""The car (paper Table I, Fig. 2 a-d): T* on the 10-step grid and at 1-step resolution, J^M and
the long-horizon reference, per case (:func:`freehorizon.experiments.car.run`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce.steps import CHECKPOINT, Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared, quotient


def config(quick: bool) -> dict:
    if quick:
        return {"cases": [2], "T_max": 40, "grid_step": 10, "reference_T": 200}
    return {"cases": [1, 2], "T_max": 150, "grid_step": 10, "reference_T": 500}  # the grid sweep runs to T_max


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import car as car_experiment
    from freehorizon.report.plots import car as car_plots

    cfg = config(quick)
    steps = Steps("car", out, len(cfg["cases"]), progress)
    rows = []
    for case in cfg["cases"]:
        def compute(staging, inner, case=case):
            exp = car_experiment.run(case, T_max=cfg["T_max"], grid_step=cfg["grid_step"], grid_to=cfg["T_max"],
                                     reference_T=cfg["reference_T"],
                                     checkpoint_dir=out.path / CHECKPOINT / f"case{case}", progress=inner)
            figures = car_plots.save_figures(exp, staging)
            d = exp.as_dict()
            last = exp.grid.table[-1]
            return ({k: d[k] for k in ("T_star", "T_star_grid", "J_M", "phi_T_star", "J_reference", "reference_T",
                                        "T_max", "status", "check", "seconds")}
                    | {"T_last": last.T, "J_T_last": last.J_T}), figures

        d = steps(f"case{case}", compute)
        rows += compared(
            (f"car case {case}: T* (10-step grid)", d["T_star_grid"]),
            (f"car case {case}: T* (1-step)", d["T_star"]),
            (f"car case {case}: J^M", d["J_M"]),
            (f"car case {case}: J reference (T = {d['reference_T']}, phi = 0)", d["J_reference"]),
            (f"car case {case}: J_T at T = {d['T_last']} / reference", quotient(d["J_T_last"], d["J_reference"])),
        )
    return steps.result("The car: T*, J^M and the reference (paper Table I, Fig. 2 a-d)", quick, rows, config=cfg)


PART = Part("car", "The car (paper Table I, Fig. 2 a-d)", run, config)
