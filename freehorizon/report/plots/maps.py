"""Figures of a value map: T*(x0), J^M(x0), the status of every start, the region of attraction.

``result`` is a :class:`freehorizon.batch.BatchResult` run on a two-axis
:class:`~freehorizon.batch.GridSpec` (``result.on_grid(name)`` has shape [nx, ny], entry [i, j]
the start with axis values (values[0][i], values[1][j])); the first axis is drawn across, the
second up. Starts that did not reach Omega_M have no T* or J^M and are drawn in grey.
:func:`save_figures` writes every figure of a map into a folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from freehorizon.batch.result import BatchStatus
from freehorizon.report.plots import _finish, _pyplot

MISSING = "0.85"  # the colour of starts without a value (not reached)
STATUS_COLOURS = {
    BatchStatus.REACHED: "tab:green",
    BatchStatus.CHEAPER_FOUND: "tab:olive",
    BatchStatus.UNCONVERGED: "tab:orange",
    BatchStatus.NOT_REACHED: "tab:gray",
    BatchStatus.SOLVER_FAILED: "tab:red",
    BatchStatus.INVALID: "black",
}


def _axes_of(result, names):
    grid = result.grid
    if grid is None or len(grid.shape) != 2:
        raise ValueError("`result` must come from a two-axis grid (result.grid with 2 axes) to be drawn as a map.")
    names = tuple(names) or tuple(grid.names) or ("x[%d]" % grid.dims[0], "x[%d]" % grid.dims[1])
    return grid.values[0], grid.values[1], names


def _edges(v: np.ndarray) -> tuple[float, float]:
    return float(v[0] - (v[1] - v[0]) / 2), float(v[-1] + (v[-1] - v[-2]) / 2)


def _frame(ax, xs, ys, names, target, title):
    if target is not None:
        ax.plot([target[0]], [target[1]], "k*", ms=10, label="target")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlim(*_edges(xs))  # each start is the centre of its cell
    ax.set_ylim(*_edges(ys))
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_title(title)


def value_map(result, name: str, path=None, *, label: str = "", title: str = "", names=(), target=None):
    """A heatmap of ``result.on_grid(name)`` (``"T_star"`` or ``"J_M"``); unreached starts grey."""
    plt = _pyplot()
    xs, ys, names = _axes_of(result, names)
    values = result.on_grid(name).astype(np.float64)
    values[~result.on_grid("reached")] = np.nan
    fig, ax = plt.subplots(figsize=(6, 4.8))
    ax.set_facecolor(MISSING)
    mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(values).T, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label or name)
    _frame(ax, xs, ys, names, target, title)
    fig.tight_layout()
    return _finish(fig, path)


def status_map(result, path=None, *, title: str = "", names=(), target=None):
    """Each start's :class:`~freehorizon.batch.BatchStatus` as a colour (a legend names those present)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    plt = _pyplot()
    xs, ys, names = _axes_of(result, names)
    members = list(BatchStatus)
    codes = result.on_grid("status")
    fig, ax = plt.subplots(figsize=(6, 4.8))
    cmap = ListedColormap([STATUS_COLOURS[s] for s in members])
    ax.pcolormesh(xs, ys, codes.T, shading="nearest", cmap=cmap, vmin=-0.5, vmax=len(members) - 0.5)
    counts = result.counts()
    handles = [Patch(color=STATUS_COLOURS[s], label=f"{s.value} ({counts[s.name]})") for s in members
               if counts[s.name]]
    ax.legend(handles=handles, loc="lower right", fontsize=8)
    _frame(ax, xs, ys, names, None, title)
    if target is not None:
        ax.plot([target[0]], [target[1]], "k*", ms=10)
    fig.tight_layout()
    return _finish(fig, path)


def region_of_attraction(result, path=None, *, title: str = "", names=(), target=None):
    """The starts whose D-ACOCP search reached Omega_M within T_max (under ``result.beta``)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    plt = _pyplot()
    xs, ys, names = _axes_of(result, names)
    reached = result.on_grid("reached")
    fig, ax = plt.subplots(figsize=(6, 4.8))
    ax.pcolormesh(xs, ys, reached.T.astype(float), shading="nearest", cmap=ListedColormap([MISSING, "tab:blue"]),
                  vmin=0, vmax=1)
    ax.legend(handles=[Patch(color="tab:blue", label=f"reached ({int(reached.sum())})"),
                       Patch(color=MISSING, label=f"not reached ({int((~reached).sum())})")],
              loc="lower right", fontsize=8)
    _frame(ax, xs, ys, names, None, title or f"region of attraction, beta = {result.beta:g}, T_max = {result.T_max}")
    if target is not None:
        ax.plot([target[0]], [target[1]], "k*", ms=10)
    fig.tight_layout()
    return _finish(fig, path)


def save_figures(result, folder, *, label: str, names=(), target=None) -> list[Path]:
    """Write ``T_star.png``, ``J_M.png``, ``status.png`` and, for beta < 1, ``region.png`` into ``folder``."""
    folder = Path(folder)
    where = f"{label}, beta = {result.beta:g}, T_max = {result.T_max}"
    paths = [folder / "T_star.png", folder / "J_M.png", folder / "status.png"]
    value_map(result, "T_star", paths[0], label="T* (steps)", title=f"first hitting time T*(x0): {where}",
              names=names, target=target)
    value_map(result, "J_M", paths[1], label="J^M", title=f"AC-OCP cost J^M(x0): {where}", names=names,
              target=target)
    status_map(result, paths[2], title=f"status: {where}", names=names, target=target)
    if result.beta < 1:
        paths.append(folder / "region.png")
        region_of_attraction(result, paths[3], title=f"region of attraction: {where}", names=names, target=target)
    return paths
