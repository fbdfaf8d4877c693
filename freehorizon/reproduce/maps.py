"""Value maps T*(x0), J^M(x0) of the car over a grid of starts (this project)
(:func:`freehorizon.batch.first_hitting_times`).
"""

from __future__ import annotations

from freehorizon.progress import Progress
from freehorizon.reproduce.steps import CHECKPOINT, Part, PartResult, Steps
from freehorizon.reproduce.verdicts import compared


def missing() -> str:
    try:
        from freehorizon.batch import first_hitting_times  # noqa: F401
    except ImportError as exc:
        return f"freehorizon.batch.first_hitting_times is not importable ({exc}); the value maps are not built yet"
    return ""


def config(quick: bool) -> dict:
    if quick:
        # 3 x 3 starts, a subset of the full run's 11 x 11, which all reach Omega_M by T_max = 150
        return {"car": {"x_range": [0, 20], "y_range": [-10, 15], "grid": 3, "T_max": 150}}
    # 11 x 11 starts: each start is a search to T_max (the starts that never reach cost the whole sweep)
    return {"car": {"x_range": [0, 20], "y_range": [-10, 15], "grid": 11, "T_max": 150}}


def run(quick: bool, out, progress: Progress | None) -> PartResult:
    import numpy as np

    from freehorizon.batch import GridSpec, first_hitting_times
    from freehorizon.report.plots import maps as map_plots
    from freehorizon.systems.car import TARGET, car

    cfg = config(quick)["car"]
    steps = Steps("maps", out, 1, progress)
    n = cfg["grid"]

    def compute(staging, inner):
        spec = GridSpec((0, 1), (np.linspace(*cfg["x_range"], n), np.linspace(*cfg["y_range"], n)),
                        np.array([cfg["x_range"][0], cfg["y_range"][0], 0.0, 0.0]), names=("p_x (m)", "p_y (m)"))
        res = first_hitting_times(car(x0=spec.base), None, cfg["T_max"], grid=spec,
                                  out=out.path / CHECKPOINT / "car", progress=inner)
        figures = map_plots.save_figures(res, staging, label="car", names=spec.names,
                                         target=(float(TARGET[0]), float(TARGET[1])))
        reached = res.reached
        return {"starts": len(res), "counts": res.counts(), "reached": int(reached.sum()),
                "T_star_median": float(np.median(res.T_star[reached])) if reached.any() else None,
                "J_M_median": float(np.median(res.J_M[reached])) if reached.any() else None}, figures

    d = steps("car", compute)
    where = f"map car {n}x{n} starts at rest, heading 0, T_max = {cfg['T_max']}"
    rows = compared((f"{where}: starts reaching Omega_M (of {d['starts']})", d["reached"]),
                    (f"{where}: median T* of those", d["T_star_median"]),
                    (f"{where}: median J^M of those", d["J_M_median"]))
    return steps.result("Value maps T*(x0), J^M(x0) of the car (this project)", quick, rows, config=cfg)


PART = Part("maps", "Value maps (this project)", run, config, missing)
