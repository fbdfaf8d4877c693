"""Figures from result data. matplotlib is imported inside each function (Agg backend)."""

from __future__ import annotations

from pathlib import Path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def cost_vs_T(exact_rows, grid_rows, reference: float | None, path: Path, *, title: str = "") -> None:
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
    fig.savefig(path, dpi=120)
    plt.close(fig)


def terminal_cost_vs_T(exact_rows, grid_rows, M: float, path: Path, *, title: str = "") -> None:
    """phi(x_T) against T on a log scale, with M as a line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r.T for r in exact_rows], [max(r.phi_T, 1e-12) for r in exact_rows], ".-", ms=3, label="1-step search")
    if grid_rows:
        ax.plot([r.T for r in grid_rows], [max(r.phi_T, 1e-12) for r in grid_rows], "o--", ms=4, label="10-step grid")
    ax.axhline(M, color="r", lw=1, label=f"M = {M:g}")
    ax.set_yscale("log")
    ax.set_xlabel("horizon T")
    ax.set_ylabel("phi(x_T)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def car_path(xs, xs_reference, path: Path, *, title: str = "", target=(10.0, 5.0)) -> None:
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
    fig.savefig(path, dpi=120)
    plt.close(fig)
