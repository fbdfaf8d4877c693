"""Figures of the car experiment (paper Fig. 2 a-d): J_T and phi(x_T) against T, and the path.

``exact_rows`` / ``grid_rows`` are ``HorizonResult.table`` rows (``T``, ``J_T``, ``phi_T``);
``xs`` [T+1, 4] are car states (p_x, p_y, theta, v). :func:`save_figures` writes the three figures of
a :class:`freehorizon.experiments.car.CarExperiment` into its results folder.
"""

from __future__ import annotations

from pathlib import Path

from freehorizon.report.plots import _finish, _pyplot
from freehorizon.systems.car import TARGET

PHI_FLOOR = 1e-12  # phi(x_T) is drawn as max(phi, PHI_FLOOR) on the log axis (an exact hit of 0 has no log)


def cost_vs_T(exact_rows, grid_rows, reference: float | None, path=None, *, title: str = "",
              T_star: int | None = None, J_M: float | None = None):
    """Total FH-OCP cost J_T against T: the whole sweep, and the gap to the reference near T*.

    Left: J_T of the 1-step rows and the grid rows on a log axis, the reference as a line (J_T
    spans orders of magnitude). Right (with a ``reference``): the gap J_T / J_ref - 1 in percent on
    a linear axis, over the rows with J_T <= 2 J_ref, with J^M at T* marked: the gaps the README
    tabulates (J^M / reference - 1), which the log axis hides.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2 if reference is not None else 1, figsize=(11 if reference is not None else 6, 4),
                             squeeze=False)
    ax = axes[0, 0]
    ax.plot([r.T for r in exact_rows], [r.J_T for r in exact_rows], ".-", ms=3, label="1-step search")
    if grid_rows:
        ax.plot([r.T for r in grid_rows], [r.J_T for r in grid_rows], "o--", ms=4, label="10-step grid")
    if reference is not None:
        ax.axhline(reference, color="k", lw=1, label=f"reference (T=500) {reference:.2f}")
    ax.set_yscale("log")
    ax.set_xlabel("horizon T")
    ax.set_ylabel("J_T = sum c + phi(x_T)")
    ax.set_title(title)
    ax.legend()
    if reference is not None:
        gap = axes[0, 1]
        for rows, style, label in ((exact_rows, ".-", "1-step search"), (grid_rows, "o--", "10-step grid")):
            near = [r for r in rows if r.J_T <= 2.0 * reference]
            if near:
                gap.plot([r.T for r in near], [100.0 * (r.J_T / reference - 1.0) for r in near], style, ms=3,
                         label=label)
        gap.axhline(0.0, color="k", lw=1, label="reference (T=500)")
        if T_star is not None and J_M is not None:
            gap.plot([T_star], [100.0 * (J_M / reference - 1.0)], "r*", ms=12,
                     label=f"J^M at T* = {T_star}: {100.0 * (J_M / reference - 1.0):+.2f} %")
        gap.set_xlabel("horizon T")
        gap.set_ylabel("J_T / J_reference - 1  [%]")
        gap.set_title("gap to the reference (rows with J_T <= 2 J_ref)")
        gap.legend()
    fig.tight_layout()
    return _finish(fig, path)


def terminal_cost_vs_T(exact_rows, grid_rows, M: float, path=None, *, title: str = ""):
    """phi(x_T) against T on a log scale, with M as a line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r.T for r in exact_rows], [max(r.phi_T, PHI_FLOOR) for r in exact_rows], ".-", ms=3,
            label="1-step search")
    if grid_rows:
        ax.plot([r.T for r in grid_rows], [max(r.phi_T, PHI_FLOOR) for r in grid_rows], "o--", ms=4,
                label="10-step grid")
    ax.axhline(M, color="r", lw=1, label=f"M = {M:g}")
    ax.set_yscale("log")
    ax.set_xlabel("horizon T")
    ax.set_ylabel("phi(x_T)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return _finish(fig, path)


def car_path(xs, xs_reference, path=None, *, title: str = "", target=(float(TARGET[0]), float(TARGET[1])),
             plan_label: str = "AC-OCP plan"):
    """The car's path (p_x, p_y): the plan (solid, a dot every 10 steps, its end marked) over the
    reference path (dashed, wider, another colour) and the target; the two often coincide."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5))
    if xs_reference is not None:
        ax.plot(xs_reference[:, 0], xs_reference[:, 1], "--", color="tab:orange", lw=3.5, alpha=0.6,
                label=f"reference (T={len(xs_reference) - 1}, phi = 0)", zorder=1)
    ax.plot(xs[:, 0], xs[:, 1], "-", color="tab:blue", lw=1.5, marker="o", ms=3, markevery=10,
            label=f"{plan_label} (T={len(xs) - 1}, a dot every 10 steps)", zorder=2)
    ax.plot(xs[-1, 0], xs[-1, 1], "bs", ms=6, mfc="none", label="plan's end x_T", zorder=3)
    ax.plot(xs[0, 0], xs[0, 1], "go", label="start", zorder=3)
    ax.plot(*target, "r*", ms=12, label="target", zorder=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("p_x [m]")
    ax.set_ylabel("p_y [m]")
    ax.set_title(title)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return _finish(fig, path)


def save_figures(exp, out: Path) -> list[Path]:
    """total_cost.png, terminal_cost.png and path.png of a CarExperiment in ``out``; returns their paths.

    The path's title says T* where the search reached Omega_M, else that it did not and at which
    horizon the plan drawn (the last one solved) ends.
    """
    out = Path(out)
    exact, grid = exp.exact, exp.grid
    label = exp.label if hasattr(exp, "label") else f"case {exp.case}"
    files = [out / "total_cost.png", out / "terminal_cost.png", out / "path.png"]
    cost_vs_T(exact.table, grid.table, exp.reference.total_cost, files[0], title=f"Car {label}: total cost vs T",
              T_star=exact.T_star, J_M=exact.J_M)
    terminal_cost_vs_T(exact.table, grid.table, exact.M, files[1], title=f"Car {label}: terminal cost vs T")
    if exact.T_star is not None:
        title, plan_label = f"Car {label}: path (T* = {exact.T_star})", "AC-OCP plan"
    else:
        title = f"Car {label}: Omega_M not reached by T = {exact.T_max}"
        plan_label = "last plan tried, outside Omega_M"
    car_path(exact.solution.xs, exp.reference.xs, files[2], title=title, plan_label=plan_label)
    return files
