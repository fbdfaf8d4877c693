"""Free final time vs MPC-N on the car (paper Table II, Fig. 4): transfer times on the 10-step grid
and closed-loop costs J(steps) over the reference (:func:`freehorizon.experiments.mpc.table2`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared, quotient


def config(quick: bool) -> dict:
    if quick:
        return {"cases": [2], "steps": 60, "horizons": [20], "T_max_exact": 45, "reference_T": 200,
                "terminal_mpc": None}
    return {"cases": [1, 2], "steps": 200, "horizons": [20, 40, 80], "T_max_exact": 150, "reference_T": 500,
            "terminal_mpc": 20}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import mpc as mpc_experiment
    from freehorizon.report.plots import mpc as mpc_plots

    cfg = config(quick)
    steps = Steps("mpc", out, len(cfg["cases"]), progress)
    rows = []
    for case in cfg["cases"]:
        def compute(staging, inner, case=case):
            res = mpc_experiment.table2(case, steps=cfg["steps"], horizons=tuple(cfg["horizons"]),
                                        T_max_exact=cfg["T_max_exact"], reference_T=cfg["reference_T"],
                                        terminal_mpc=cfg["terminal_mpc"], progress=inner)
            return res.as_dict() | {"table": mpc_experiment.table2_markdown(res)}, \
                mpc_plots.save_table2_figures(res, staging)

        d = steps(f"case{case}", compute)
        ref, n = d["reference_cost"], cfg["steps"]
        for r in d["rows"]:
            rows += compared((f"mpc case {case}: {r['name']} transfer time (10-step grid)", r["entry_grid"]))
        for r in d["rows"]:
            rows += compared((f"mpc case {case}: {r['name']} J({n})", r["cost_final"]),
                             (f"mpc case {case}: {r['name']} J({n}) / reference", quotient(r["cost_final"], ref)))
    notes = ("Transfer time: the first T on the 10-step grid with phi(x_T) <= M, as the paper reports it. "
             "J(T) = sum_{k<T} c + phi(x_T) of the closed-loop run; 'ours' brakes to a stop after T* "
             "(docs/mpc.md: the brake costs 50 v(T*)^2).",)
    return steps.result("Free final time vs MPC-N on the car (paper Table II, Fig. 4)", quick, rows, notes, config=cfg)


PART = Part("mpc", "Free final time vs MPC-N (paper Table II, Fig. 4)", run, config)
