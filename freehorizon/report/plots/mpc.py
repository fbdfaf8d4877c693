"""Figures of the MPC comparison (paper Fig. 4) and the disturbance experiment.

Free functions over the results of :mod:`freehorizon.experiments.mpc` (``Table2Result``) and
:mod:`freehorizon.experiments.disturbance` (``DisturbanceResult``). :func:`save_table2_figures` writes the three Table II figures of a results
folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from freehorizon.report.plots import _finish, _pyplot
from freehorizon.systems.car import TARGET


def plot_table2(result, path=None):
    """Total cost J(T) and terminal cost phi(x_T) vs T, one line per policy (paper Fig. 4).

    Left: J(T) with the reference cost (horizon 500, phi = 0) dashed; right: phi(x_T) on a log
    axis with the level M dotted.
    """
    plt = _pyplot()
    fig, (ax_j, ax_phi) = plt.subplots(1, 2, figsize=(11, 4.2))
    T = list(result.grid)
    for row in result.rows:
        style = dict(marker="o", ms=3, lw=2.0 if row.name.startswith("ours") else 1.3)
        ax_j.plot(T, row.costs, label=row.name, **style)
        ax_phi.plot(T, row.terminal, label=row.name, **style)
    ax_j.axhline(result.reference_cost, color="k", ls="--", lw=1, label=f"reference {result.reference_cost:.2f}")
    lo = result.reference_cost
    ax_j.set_ylim(lo - 0.05 * abs(lo) - 0.5, lo + 0.25 * abs(lo) + 2.0)
    ax_j.set_xlabel("T (steps)")
    ax_j.set_ylabel("sum_{k<T} c + phi(x_T)")
    ax_j.set_title(f"Car case {result.case}: total cost")
    ax_j.legend(fontsize=8)
    ax_phi.set_yscale("log")
    ax_phi.axhline(result.M, color="k", ls=":", lw=1, label=f"M = {result.M}")
    ax_phi.set_xlabel("T (steps)")
    ax_phi.set_ylabel("phi(x_T)")
    ax_phi.set_title(f"Car case {result.case}: terminal cost")
    ax_phi.legend(fontsize=8)
    for ax in (ax_j, ax_phi):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _finish(fig, path)


def plot_table2_paths(result, path=None):
    """The car's path (p_x, p_y) under each policy, with the target."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for name, traj in result.trajectories.items():
        ax.plot(traj.xs[:, 0], traj.xs[:, 1], label=name, lw=2.0 if name.startswith("ours") else 1.2)
    ax.plot([TARGET[0]], [TARGET[1]], "k*", ms=12, label="target")
    ax.set_xlabel("p_x (m)")
    ax.set_ylabel("p_y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"Car case {result.case}: closed-loop paths")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _finish(fig, path)


def plot_table2_phi(result, path=None):
    """phi(x_k) at every step k of each closed-loop run (log axis), with M: the 1-step view of
    entering, leaving and settling in Omega_M that the 10-step grid samples."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, traj in result.trajectories.items():
        ax.plot(range(traj.phi.shape[0]), traj.phi, label=name, lw=2.0 if name.startswith("ours") else 1.2)
    ax.axhline(result.M, color="k", ls=":", lw=1, label=f"M = {result.M}")
    for T in result.grid:
        ax.axvline(T, color="0.85", lw=0.6, zorder=0)
    ax.set_yscale("log")
    ax.set_ylim(1e-6, None)
    ax.set_xlabel("k (steps); grey lines: the 10-step grid")
    ax.set_ylabel("phi(x_k)")
    ax.set_title(f"Car case {result.case}: terminal cost along each run")
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    return _finish(fig, path)


def plot_disturbance(result, path=None):
    """Per noise level: cost J(steps) per trial (box) and fraction of time in Omega_M after entry."""
    plt = _pyplot()
    policies = []
    for (_, name) in result.samples:
        if name not in policies:
            policies.append(name)
    fig, axes = plt.subplots(2, len(result.levels), figsize=(5.2 * len(result.levels), 7), squeeze=False)
    for j, level in enumerate(result.levels):
        costs = [result.samples[(level, p)]["cost"] for p in policies]
        fracs = [result.samples[(level, p)]["in_set"] for p in policies]
        ax = axes[0, j]
        ax.boxplot(costs, showfliers=True)
        ax.set_xticks(range(1, len(policies) + 1), policies, rotation=20, fontsize=8)
        ax.axhline(result.nominal_cost, color="k", ls="--", lw=1, label=f"noise-free J^M {result.nominal_cost:.2f}")
        ax.set_title(f"noise level {level:g}: J({result.steps})")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax = axes[1, j]
        means = [float(np.nanmean(f)) if np.any(np.isfinite(f)) else 0.0 for f in fracs]
        ax.bar(range(1, len(policies) + 1), [100 * m for m in means])
        ax.set_xticks(range(1, len(policies) + 1), policies, rotation=20, fontsize=8)
        ax.set_ylim(0, 100)
        ax.set_ylabel("% of steps in Omega_M after entry")
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Car case {result.case}: {result.trials} seeded trials per level")
    fig.tight_layout()
    return _finish(fig, path)


def save_table2_figures(result, out: Path) -> list[Path]:
    """costs.png, phi_steps.png and paths.png of a Table2Result in ``out``; returns their paths."""
    out = Path(out)
    files = [out / "costs.png", out / "phi_steps.png", out / "paths.png"]
    for fn, path in zip((plot_table2, plot_table2_phi, plot_table2_paths), files):
        fn(result, path)
    return files
