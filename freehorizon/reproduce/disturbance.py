"""The car under seeded process noise (this project): each policy's mean closed-loop cost and
the trials reaching Omega_M per noise level (:func:`freehorizon.experiments.disturbance.disturbance`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared


def config(quick: bool) -> dict:
    if quick:
        return {"case": 2, "runs": [[0.001]], "trials": 2, "steps": 60, "horizons": [20], "seed": 0}
    # The documented table came from two runs: levels (1e-3, 3e-3), and 3e-4 alone (its own level index 0).
    return {"case": 1, "runs": [[0.001, 0.003], [0.0003]], "trials": 20, "steps": 200, "horizons": [20, 40, 80],
            "seed": 0}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import disturbance as disturbance_experiment
    from freehorizon.report.plots import mpc as mpc_plots

    cfg = config(quick)
    steps = Steps("disturbance", out, len(cfg["runs"]), progress)
    rows = []
    for levels in cfg["runs"]:
        def compute(staging, inner, levels=levels):
            res = disturbance_experiment.disturbance(cfg["case"], levels=tuple(levels), trials=cfg["trials"],
                                                     seed=cfg["seed"], steps=cfg["steps"],
                                                     horizons=tuple(cfg["horizons"]), progress=inner)
            mpc_plots.plot_disturbance(res, staging / "disturbance.png")
            return res.as_dict() | {"table": disturbance_experiment.disturbance_markdown(res)}, \
                [staging / "disturbance.png"]

        d = steps("levels-" + "-".join(f"{v:g}" for v in levels), compute)
        where = f"disturbance case {cfg['case']} ({cfg['trials']} trials, {cfg['steps']} steps)"
        for r in d["rows"]:
            rows += compared((f"{where} level {r['level']:g}: {r['policy']} J mean", r["cost_mean"]),
                             (f"{where} level {r['level']:g}: {r['policy']} trials reaching Omega_M", r["reached"]))
    notes = ("Not in the paper: seeded process noise on the plant (docs/mpc.md, disturbance experiment); "
             "the same draws for every policy in a trial.",)
    return steps.result("The car under process noise: ours vs MPC-N (this project)", quick, rows, notes, config=cfg)


PART = Part("disturbance", "The car under process noise (this project)", run, config)
