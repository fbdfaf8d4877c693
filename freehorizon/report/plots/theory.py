"""Figures of the theory experiments (:mod:`freehorizon.experiments.theory`, :mod:`freehorizon.certify`).

    plot_lqr_sweep      total / transfer cost against T per LQR-terminal sweep   (LQRSweep)
    plot_m_convergence  |J^M(x0) - J*| and T*(M) against M per car case          (MConvergenceReport)
    plot_discount       the grid T* of every start per beta                      (DiscountResult)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from freehorizon.report.plots import _finish, _pyplot

if TYPE_CHECKING:
    from freehorizon.certify import MConvergenceReport
    from freehorizon.experiments.theory import DiscountResult, LQRSweep


def plot_lqr_sweep(sweeps: Sequence[LQRSweep], path=None):
    """Total / transfer / tail cost against T, one panel per sweep, the reference dashed."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(sweeps), figsize=(4.5 * len(sweeps), 3.5), squeeze=False)
    for ax, sw in zip(axes[0], sweeps):
        T = [r.T for r in sw.rows]
        ax.plot(T, [r.total for r in sw.rows], "o-", label="transfer + LQR tail")
        ax.plot(T, [r.transfer for r in sw.rows], "s--", ms=3, label="transfer")
        ax.axhline(sw.J_ref, color="k", ls=":", label=f"T={sw.T_ref}, phi=0 (best start)")
        if np.isfinite(sw.J_ref_cold) and sw.J_ref_cold != sw.J_ref:
            ax.axhline(sw.J_ref_cold, color="r", ls=":", label=f"T={sw.T_ref}, phi=0 (zero start)")
        ax.set_yscale("log")
        ax.set_xlabel("T (steps)")
        ax.set_title(f"{sw.system}")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("cost")
    fig.tight_layout()
    return _finish(fig, path)


def plot_m_convergence(reports: Mapping[int, MConvergenceReport], path=None):
    """|J^M(x0) - J*| against M (log-log) per case, and T*(M)."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    for case, rep in reports.items():
        M = [m for m, g in zip(rep.M, rep.gap) if g is not None]
        g = [abs(x) for x in rep.gap if x is not None]
        ax1.loglog(M, g, "o-", label=f"case {case} (J* = {rep.J_ref:.5g})")
        ax2.semilogx(M, [t for t in rep.T_star if t is not None], "o-", label=f"case {case}")
    ax1.loglog(rep.M, rep.M, "k:", label="gap = M")
    ax1.set_xlabel("M")
    ax1.set_ylabel("|J^M(x0) - J*|")
    ax1.invert_xaxis()
    ax1.legend(fontsize=7)
    ax2.set_xlabel("M")
    ax2.set_ylabel("T*(M) (steps)")
    ax2.invert_xaxis()
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return _finish(fig, path)


def plot_discount(result: DiscountResult, path=None):
    """One panel per beta: the grid T* of each start (colour), crosses where Omega_M is not reached."""
    plt = _pyplot()
    nb = len(result.betas)
    fig, axes = plt.subplots(1, nb, figsize=(3.2 * nb, 3.4), squeeze=False)
    off = np.asarray(result.offsets)
    vmax = result.T_max
    im = None
    for ax, beta in zip(axes[0], result.betas):
        T = np.array([[np.nan if t is None else t for t in row] for row in result.T_star[beta]], dtype=float)
        h = 0.5 * (off[1] - off[0])
        im = ax.imshow(T, origin="lower", extent=(off[0] - h, off[-1] + h, off[0] - h, off[-1] + h), vmin=0, vmax=vmax,
                       cmap="viridis", interpolation="nearest")
        ii, jj = np.where(np.isnan(T))
        ax.plot(off[jj], off[ii], "rx", ms=6)
        ax.plot(0, 0, "w*", ms=8)
        ax.set_title(f"beta={beta:g}: {result.reached[beta]}/{result.n_starts} reach")
        ax.set_xlabel("dx (m)")
    axes[0][0].set_ylabel("dy (m)")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="T* (steps; x = not reached)")
    return _finish(fig, path, bbox_inches="tight")

