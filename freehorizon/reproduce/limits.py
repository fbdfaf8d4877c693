"""Actuator limits on the car (this project): T* and J^M per box on one input
(:func:`freehorizon.experiments.limits.run`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared


def config(quick: bool) -> dict:
    if quick:
        return {"runs": [[2, "steer", [0.0001]]], "T_max": 40}
    from freehorizon.experiments.limits import DEFAULT_LIMITS

    return {"runs": [[1, "steer", list(DEFAULT_LIMITS["steer"])], [1, "accel", list(DEFAULT_LIMITS["accel"])]],
            "T_max": 300}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import limits as limits_experiment
    from freehorizon.report.plots import limits as limits_plots

    cfg = config(quick)
    steps = Steps("limits", out, len(cfg["runs"]), progress)
    rows = []
    for case, input_name, limits in cfg["runs"]:
        def compute(staging, inner, case=case, input_name=input_name, limits=limits):
            exp = limits_experiment.run(case, input=input_name, limits=tuple(limits), T_max=cfg["T_max"],
                                        progress=inner)
            return exp.as_dict() | {"table": limits_experiment.table_markdown(exp)}, \
                limits_plots.save_figures(exp, staging)

        d = steps(f"case{case}-{input_name}", compute)
        for r in d["rows"]:
            bound = "none" if r["limit"] is None else f"{r['limit']:g}"  # inf is written as None
            rows += compared((f"limits case {case}, |{input_name}| <= {bound}: T*", r["T_star"]),
                             (f"limits case {case}, |{input_name}| <= {bound}: J^M", r["J_M"]))
        rows += compared((f"limits case {case}, {input_name}: J^M rises or stays at every tighter limit",
                          d["monotone"]))
    notes = ("Not in the paper: box limits on one input (control-limited DDP, docs/solver.md). A tighter box cannot "
             "lower the global optimum; the search's local optima need not be ordered.",)
    return steps.result("Actuator limits and the free final time (this project)", quick, rows, notes, config=cfg)


PART = Part("limits", "Actuator limits (this project)", run, config)
