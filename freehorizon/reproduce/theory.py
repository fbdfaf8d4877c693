"""The theory: the LQR-terminal sweeps of the pendulums and the cart-pole, M -> 0 (Theorem 1) and
the discount's region of attraction (Sec. IV) (:mod:`freehorizon.experiments.theory`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce.steps import Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared, quotient


def config(quick: bool) -> dict:
    if quick:
        return {"systems": ["pendulum"], "Ts": [5, 10, 15], "T_ref": 150, "m_cases": [2], "Ms": [0.3, 0.1],
                "m_T_max": 40, "m_T_ref": 200, "betas": [1.0, 0.95], "n_grid": 3, "discount_T_max": 40}
    from freehorizon.experiments.theory import DEFAULT_BETAS, DEFAULT_MS

    return {"systems": ["pendulum", "pendulum-75deg", "cartpole"], "Ts": [5, 10, 15, 20, 25, 30, 40, 50, 60, 80, 100,
                                                                           150],
            "T_ref": 150, "m_cases": [1, 2], "Ms": list(DEFAULT_MS), "m_T_max": 150, "m_T_ref": 500,
            "betas": list(DEFAULT_BETAS), "n_grid": 5, "discount_T_max": 120}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import theory as theory_experiment
    from freehorizon.report.plots import theory as theory_plots

    cfg = config(quick)
    steps = Steps("theory", out, len(cfg["systems"]) + 2, progress)
    rows = []
    for name in cfg["systems"]:
        def sweep(staging, inner, name=name):
            sw = theory_experiment.system_sweep(name, Ts=tuple(cfg["Ts"]), T_ref=cfg["T_ref"], progress=inner)
            theory_plots.plot_lqr_sweep([sw], staging / "sweep.png")
            return sw, [staging / "sweep.png"]

        d = steps(f"sweep-{name}", sweep)
        rows += compared((f"{name}: swing-up cost (T = {d['T_ref']}, phi = 0)", d["J_ref"]),
                         (f"{name}: shortest T within {d['match_rtol']:g} of the reference (T = {d['T_ref']})",
                          d["T_short"]))

    def m_convergence(staging, inner):
        res = theory_experiment.m_convergence_experiment(tuple(cfg["m_cases"]), Ms=tuple(cfg["Ms"]),
                                                         T_max=cfg["m_T_max"], T_ref=cfg["m_T_ref"], progress=inner)
        theory_plots.plot_m_convergence(res.cases, staging / "m_convergence.png")
        return res, [staging / "m_convergence.png"]

    d = steps("m-convergence", m_convergence)
    for case, r in d["cases"].items():
        for M, T_star, J_M in zip(r["M"], r["T_star"], r["J_M"]):
            if M == 0.1:
                rows += compared((f"theory case {case}: T* at M = 0.1 (cold rule)", T_star),
                                 (f"theory case {case}: J^M at M = 0.1 (cold rule)", J_M))
        rows += compared((f"theory case {case}: J^M at M = {r['M'][-1]:g} / J* (T = {r['T_ref']})",
                          quotient(r["J_M"][-1], r["J_ref"])))

    def discount(staging, inner):
        res = theory_experiment.discount_experiment(tuple(cfg["betas"]), n_grid=cfg["n_grid"],
                                                    T_max=cfg["discount_T_max"], progress=inner)
        theory_plots.plot_discount(res, staging / "discount.png")
        return res, [staging / "discount.png"]

    d = steps("discount", discount)
    where = f"discount {cfg['n_grid']}x{cfg['n_grid']} starts, T_max = {d['T_max']}"
    reached = {float(b): n for b, n in d["reached"].items()}
    rows += compared(*((f"{where}, beta = {b:g}: starts reaching Omega_M", reached[b])
                       for b in sorted(reached, reverse=True)))
    rows += compared(("discount: starts reaching Omega_M at the smallest beta / at beta = 1",
                      quotient(reached[min(reached)], reached.get(1.0))))
    notes = ("Pendulum and cart-pole: phi = the LQR cost-to-go; total = transfer + the LQR tail (docs/theory.md). "
             "M -> 0 and the car's T* here use the cold rule (every horizon from zero controls).",)
    return steps.result("The theory: LQR-terminal sweeps, M -> 0 (Theorem 1), the discount (Sec. IV)", quick,
                        rows, notes, config=cfg)


PART = Part("theory", "The theory (Theorem 1, Sec. IV, the predecessor's LQR systems)", run, config)
