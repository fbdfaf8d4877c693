"""Figure of the limits experiment: T* and J^M against the limit on one input of the car.

``rows`` are :class:`freehorizon.experiments.limits.LimitRow` s; the unbounded row (limit inf)
is drawn as a horizontal line on both panels.
"""

from __future__ import annotations

import math

from freehorizon.report.plots import _finish, _pyplot


def limits_figure(rows, input_name: str, path=None, *, title: str = ""):
    """Two panels over the limit (log axis): T* and J^M; limits whose search did not reach Omega_M are marked."""
    plt = _pyplot()
    bounded = sorted((r for r in rows if not math.isinf(r.limit)), key=lambda r: r.limit)
    free = next((r for r in rows if math.isinf(r.limit)), None)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, label in ((axes[0], "T_star", "T* (steps of 0.1 s)"), (axes[1], "J_M", "J^M")):
        hit = [r for r in bounded if getattr(r, key) is not None]
        ax.plot([r.limit for r in hit], [getattr(r, key) for r in hit], "o-", label="with the limit")
        missed = [r.limit for r in bounded if getattr(r, key) is None]
        if missed:
            ax.plot(missed, [ax.get_ylim()[1]] * len(missed), "rx", label="not reached")
        if free is not None and getattr(free, key) is not None:
            ax.axhline(getattr(free, key), color="k", lw=1, ls="--", label="unbounded")
        ax.set_xscale("log")
        ax.minorticks_off()  # the log axis's own labels (2x10^-2, 3x10^-2, ...) overlap: label the limits
        ax.set_xticks([r.limit for r in bounded], [f"{r.limit:g}" for r in bounded], rotation=45)
        ax.set_xlabel(f"limit on |{input_name}|")
        ax.set_ylabel(label)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    return _finish(fig, path)


def save_figures(exp, out) -> list:
    """``limits.png`` in ``out``; returns the paths written."""
    from pathlib import Path

    path = Path(out) / "limits.png"
    limits_figure(exp.rows, exp.input, path, title=f"car case {exp.case}: T* and J^M under |{exp.input}| <= limit")
    return [path]
