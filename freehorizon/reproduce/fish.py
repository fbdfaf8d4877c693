"""MuJoCo fish (paper Fig. 2 e-h): T* by a grid then a 1-step pass, per case, and the plan without
a terminal cost (:mod:`freehorizon.experiments.mujoco`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce import sweeps
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared


def config(quick: bool) -> dict:
    if quick:
        return {"substeps": 5, "cases": {"1": {"grid_step": 10, "T_max": 20, "max_iter": 2, "exact": False}},
                "no_terminal_cost": None}
    return {"substeps": 5, "cases": {"1": {"grid_step": 25, "T_max": 400, "max_iter": 30, "exact": True},
                                     "2": {"grid_step": 50, "T_max": 1000, "max_iter": 20, "exact": True}},
            "no_terminal_cost": {"T": 400, "max_iter": 60}}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.systems.fish import fish

    cfg = config(quick)
    steps = Steps("fish", out, len(cfg["cases"]) + (cfg["no_terminal_cost"] is not None), progress)
    rows = []
    for case, sweep in cfg["cases"].items():
        d = steps(f"case{case}", sweeps.sweep_step(lambda case=case: fish(int(case), substeps=cfg["substeps"]), sweep,
                                                   out, f"case{case}"))
        rows += compared(*sweeps.sweep_pairs(sweeps.sweep_name(f"fish case {case}", sweep), d))
    if cfg["no_terminal_cost"] is not None:
        from freehorizon.experiments.mujoco import no_terminal_cost

        nt = cfg["no_terminal_cost"]
        d = steps("no-terminal-cost", lambda staging, inner: (
            no_terminal_cost(fish(1, substeps=cfg["substeps"]), nt["T"], max_iter=nt["max_iter"]), []))
        rows += compared(("fish case 1: iLQR converges without a terminal cost", d["status"] == "CONVERGED"),
                         (f"fish case 1 without phi, T = {d['T']}: ends in Omega_M", d["in_terminal_set"]))
    notes = ("dm_control's fish (5 actuators; the paper says 6), control step 0.02 s, S = 24000 so M = 30 means "
             "the torso within 5 cm; every horizon stops at its iteration budget (docs/mujoco.md).",)
    return steps.result("MuJoCo fish: T* by a grid then a 1-step pass (paper Fig. 2 e-h)", quick, rows, notes,
                        config=cfg)


PART = Part("fish", "MuJoCo fish (paper Fig. 2 e-h)", run, config, sweeps.missing, code=(sweeps.sweep_step,))
