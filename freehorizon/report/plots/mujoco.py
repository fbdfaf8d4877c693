"""Figure of a MuJoCo sweep (:func:`freehorizon.experiments.mujoco.sweep`): J_T and phi(x_T) against T.

The figure reads the sweep's JSON-ready form, ``to_jsonable(result)``: keys ``name``, ``dt``,
``M``, ``T_star`` and the row lists ``grid`` / ``exact`` (each row with ``T``, ``J_T``, ``phi_T``),
the same data that ``result.json`` holds.
"""

from __future__ import annotations

from freehorizon.report.plots import _finish, _pyplot
from freehorizon.report.serialize import to_jsonable


def plot_sweep(result, path=None):
    """Total cost J_T and terminal cost phi(x_T) against T (both passes), M marked."""
    result = to_jsonable(result)
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for rows, label, style in ((result["grid"], "grid pass", "o-"), (result["exact"], "exact pass", ".-")):
        if not rows:
            continue
        T = [r["T"] for r in rows]
        axes[0].plot(T, [r["J_T"] for r in rows], style, label=label, ms=4)
        axes[1].semilogy(T, [r["phi_T"] for r in rows], style, label=label, ms=4)
    axes[1].axhline(result["M"], color="k", ls="--", lw=1, label="M")
    if result.get("T_star") is not None:
        for ax in axes:
            ax.axvline(result["T_star"], color="r", lw=1, alpha=0.6)
    axes[0].set(xlabel=f"T (control steps of {result['dt']:g} s)", ylabel="J_T (FH-OCP total cost)")
    axes[1].set(xlabel="T", ylabel="phi(x_T)")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.suptitle(f"{result['name']}: T* = {result.get('T_star')}")
    fig.tight_layout()
    return _finish(fig, path, dpi=110)
