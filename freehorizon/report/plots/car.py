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


def cost_vs_T(exact_rows, grid_rows, reference: float | None, path=None, *, title: str = ""):
    """Total FH-OCP cost J_T against T: 1-step rows, grid rows, the reference as a line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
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


def car_path(xs, xs_reference, path=None, *, title: str = "", target=(float(TARGET[0]), float(TARGET[1]))):
    """The car's path (p_x, p_y) with the reference path and the target."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(xs[:, 0], xs[:, 1], "-", label="AC-OCP plan")
    if xs_reference is not None:
        ax.plot(xs_reference[:, 0], xs_reference[:, 1], ":", label="reference (T=500)")
    ax.plot(xs[0, 0], xs[0, 1], "go", label="start")
    ax.plot(*target, "r*", ms=12, label="target")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("p_x [m]")
    ax.set_ylabel("p_y [m]")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return _finish(fig, path)


def save_figures(exp, out: Path) -> list[Path]:
    """total_cost.png, terminal_cost.png and path.png of a CarExperiment in ``out``; returns their paths."""
    out = Path(out)
    exact, grid, case = exp.exact, exp.grid, exp.case
    files = [out / "total_cost.png", out / "terminal_cost.png", out / "path.png"]
    cost_vs_T(exact.table, grid.table, exp.reference.total_cost, files[0], title=f"Car case {case}: total cost vs T")
    terminal_cost_vs_T(exact.table, grid.table, exact.M, files[1], title=f"Car case {case}: terminal cost vs T")
    car_path(exact.solution.xs, exp.reference.xs, files[2],
             title=f"Car case {case}: path (T* = {exact.solution.T})")
    return files
