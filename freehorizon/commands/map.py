"""`freehorizon map car|pendulum`: value maps T*(x0), J^M(x0) over a grid of starts.

    freehorizon map car [--x-range 0:20] [--y-range -10:15] [--grid 41] [--heading 0] [--speed 0]
                        [--beta 1] [--t-max 150] [--cluster local:N | --scheduler ADDRESS] [--out DIR]
    freehorizon map pendulum [--theta-range 0:6.28319] [--omega-range -6:6] [--grid 41] [--beta 1]
                             [--t-max 100] [--cluster local:N | --scheduler ADDRESS] [--out DIR]

One call of :func:`freehorizon.batch.first_hitting_times` over the grid's starts (the other
state coordinates fixed: the car's heading and speed; the pendulum's plane is its whole state,
phi its LQR terminal cost). ``--cluster local:N`` runs the chunks on a Dask ``LocalCluster``
of N worker processes (one thread each), ``--scheduler ADDRESS`` on a running Dask scheduler;
the map is the same as in this process. Neither flag is a setting of the folder: a run may be
resumed on another cluster.

Writes the results folder (:func:`freehorizon.commands._common.open_results`: flags and
``--out`` checked before any work, files renamed into place, ``result.json`` last):
``map.npz`` (the axes, the starts [N, n] and T_star, J_M, phi_T_star, status, iterations on the
grid [nx, ny]; T_star = -1 and J_M = NaN where Omega_M was not reached), the figures
``T_star.png``, ``J_M.png``, ``status.png`` and for beta < 1 ``region.png`` (the region of
attraction: the starts that reach Omega_M under the discount), and ``chunks/`` (every solved
chunk, :mod:`freehorizon.batch.store`): a killed run, rerun with the same flags, resumes from
its stored chunks and gives the identical map.
"""

from __future__ import annotations

import io
import math
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from freehorizon.commands._common import AsJson, Force, check_arg, open_results, rich_progress

CHUNKS = "chunks"
MAP = "map.npz"

# ``map`` is a group of its own on the root command line (freehorizon.cli adds it as ``map``).
app = typer.Typer(no_args_is_help=True, help="Value maps T*(x0), J^M(x0) over a grid of starts.")


def parse_range(text: str, flag: str) -> tuple[float, float]:
    """``"LO:HI"`` -> (LO, HI) with finite LO < HI; a ValueError names ``flag`` otherwise."""
    lo, sep, hi = str(text).partition(":")
    try:
        bounds = (float(lo), float(hi)) if sep else None
    except ValueError:
        bounds = None
    ok = bounds is not None and all(math.isfinite(b) for b in bounds) and bounds[0] < bounds[1]
    check_arg(ok, flag, "be LO:HI with finite LO < HI (e.g. 0:20)", text)
    return bounds


def _check_common(grid: int, beta: float, t_max: int, chunk_size: int | None, cluster: str | None,
                  scheduler: str | None) -> int | None:
    check_arg(grid >= 2, "--grid", "be >= 2 (points per axis)", grid)
    check_arg(0 < beta <= 1, "--beta", "lie in (0, 1] (1: no discount)", beta)
    check_arg(t_max >= 1, "--t-max", "be >= 1", t_max)
    check_arg(chunk_size is None or chunk_size >= 1, "--chunk-size", "be >= 1", chunk_size)
    from freehorizon.batch.executors import parse_cluster  # imports JAX: after the flags' own checks

    workers = parse_cluster(cluster)
    check_arg(workers is None or scheduler is None, "--scheduler", "not be given with --cluster (one cluster at a "
              "time)", scheduler)
    return workers


def _run_map(label: str, factory, goal, ranges: dict[str, tuple[float, float]], fixed: dict[str, float], *,
             axes: tuple[tuple[str, str], tuple[str, str]], grid: int, beta: float, t_max: int, chunk_size: int | None,
             cluster: str | None, scheduler: str | None, out: Path | None, force: bool, as_json: bool) -> None:
    """The shared body: check the common flags, claim ``out``, solve the grid, write map.npz, the figures
    and result.json.

    The starts vary the first two state coordinates over ``ranges`` (keyed by their settings,
    ``{"x_range": (LO, HI), ...}``) and fix the others at ``fixed`` (keyed by their settings, in
    state order); ``axes`` names the two (name, unit); the system is ``factory(x0=..., beta=beta)``
    and ``goal[:2]`` marks the target in the figures.
    """
    workers = _check_common(grid, beta, t_max, chunk_size, cluster, scheduler)
    from freehorizon.batch import GridSpec, first_hitting_times
    from freehorizon.batch.executors import open_executor
    from freehorizon.batch.result import check_grid_size
    from freehorizon.batch.run import CHUNK_SIZE
    from freehorizon.report.plots import maps as map_plots

    chunk_size = CHUNK_SIZE if chunk_size is None else chunk_size
    check_grid_size((grid, grid), len(ranges) + len(fixed), "--grid")  # before the axes are allocated
    (a, b), names = ranges.values(), tuple(name for name, _ in axes)  # the npz's axis_<name> keys
    spec = GridSpec((0, 1), (np.linspace(*a, grid), np.linspace(*b, grid)), np.array([a[0], b[0], *fixed.values()]),
                    names=tuple(f"{name} ({unit})" for name, unit in axes))
    system = factory(x0=spec.base, beta=beta)
    target = (float(goal[0]), float(goal[1]))
    settings = {"command": f"map {label}", **{key: list(r) for key, r in ranges.items()}, "grid": grid, **fixed,
                "beta": beta, "t_max": t_max, "chunk_size": chunk_size}
    folder = open_results(out or _default_out(label, grid, beta), settings, force=force, checkpoints=(CHUNKS,))
    t0 = time.perf_counter()
    with open_executor(workers=workers, scheduler=scheduler) as executor, rich_progress(transient=as_json) as progress:
        result = first_hitting_times(system, None, t_max, grid=spec, executor=executor, chunk_size=chunk_size,
                                     out=folder.path / CHUNKS, progress=progress)
    seconds = time.perf_counter() - t0
    buffer = io.BytesIO()
    np.savez(buffer, **{f"axis_{name}": v for name, v in zip(names, spec.values)}, x0s=result.x0s,
             **{name: result.on_grid(name) for name in ("T_star", "J_M", "phi_T_star", "status", "iterations")})
    files = [folder.write_bytes(MAP, buffer.getvalue())]
    with folder.staged() as staging:
        figures = map_plots.save_figures(result, staging, label=label, names=spec.names, target=target)
    files += folder.moved(figures)
    counts = result.counts()
    reached = result.reached
    value = result.value_function() if reached.any() else None
    payload = {
        "starts": len(result), "grid": list(spec.shape), "counts": counts, "reached": int(reached.sum()),
        "T_star": _summary(result.T_star[reached]), "J_M": _summary(result.J_M[reached]),
        "value_function_loo_error": None if value is None else value.loo_error,
        "seconds": {"total_with_compile": seconds},
    }
    summary = "\n".join([
        f"{label}: {len(result)} starts on a {spec.shape[0]} x {spec.shape[1]} grid, beta = {system.beta:g}, "
        f"T_max = {t_max}",
        "  " + ", ".join(f"{k.lower()} {v}" for k, v in counts.items() if v),
        f"  T*   {_line(payload['T_star'])}",
        f"  J^M  {_line(payload['J_M'])}",
        f"  seconds {seconds:.1f} (compilation included)",
    ])
    folder.finish(payload, files, as_json, summary)


def _summary(values: np.ndarray) -> dict | None:
    if values.size == 0:
        return None
    return {"min": float(np.min(values)), "median": float(np.median(values)), "max": float(np.max(values))}


def _line(s: dict | None) -> str:
    return "none reached" if s is None else f"min {s['min']:.6g}, median {s['median']:.6g}, max {s['max']:.6g}"


def _default_out(name: str, grid: int, beta: float) -> Path:
    return Path("results") / (f"map-{name}-grid{grid}" + ("" if beta == 1 else f"-beta{beta:g}"))


# The options both maps share, each with its flag and help (the defaults stand in the signatures).
Grid = Annotated[int, typer.Option("--grid", help="Points per axis (>= 2): grid^2 starts.")]
Beta = Annotated[float, typer.Option("--beta", help="Discount in (0, 1]; < 1 also draws the region of attraction.")]
TMax = Annotated[int, typer.Option("--t-max", help="Largest horizon searched (>= 1).")]
ChunkSize = Annotated[int, typer.Option("--chunk-size", help="Starts per chunk (one vmapped program each; default: "
                                         "freehorizon.batch.run.CHUNK_SIZE).")]
Cluster = Annotated[str, typer.Option("--cluster", help="local:N: a Dask LocalCluster of N worker processes.")]
Scheduler = Annotated[str, typer.Option("--scheduler", help="Address of a running Dask scheduler (tcp://HOST:PORT).")]


@app.command("car")
def map_car(
    x_range: str = typer.Option("0:20", "--x-range", help="p_x of the starts, LO:HI (m)."),
    y_range: str = typer.Option("-10:15", "--y-range", help="p_y of the starts, LO:HI (m)."),
    grid: Grid = 41,
    heading: float = typer.Option(0.0, "--heading", help="Heading theta of every start (rad)."),
    speed: float = typer.Option(0.0, "--speed", help="Speed v of every start (m/s)."),
    beta: Beta = 1.0,
    t_max: TMax = 150,
    chunk_size: ChunkSize = None,
    cluster: Cluster = None,
    scheduler: Scheduler = None,
    out: Path = typer.Option(None, "--out", help="Results folder (default results/map-car-grid<N>[-beta<B>])."),
    force: Force = False,
    as_json: AsJson = False,
) -> None:
    """T*(x0) and J^M(x0) of the car over (p_x, p_y) at a fixed heading and speed; write a results folder."""
    from freehorizon.systems.car import TARGET, car

    xr, yr = parse_range(x_range, "--x-range"), parse_range(y_range, "--y-range")
    check_arg(math.isfinite(heading), "--heading", "be finite (rad)", heading)
    check_arg(math.isfinite(speed), "--speed", "be finite (m/s)", speed)
    _run_map("car", car, TARGET, {"x_range": xr, "y_range": yr}, {"heading": heading, "speed": speed},
             axes=(("p_x", "m"), ("p_y", "m")), grid=grid, beta=beta, t_max=t_max, chunk_size=chunk_size,
             cluster=cluster, scheduler=scheduler, out=out, force=force, as_json=as_json)


@app.command("pendulum")
def map_pendulum(
    theta_range: str = typer.Option(f"0:{2 * math.pi:.6f}", "--theta-range",
                                    help="theta of the starts, LO:HI (rad; 0 hanging, pi upright)."),
    omega_range: str = typer.Option("-6:6", "--omega-range", help="omega of the starts, LO:HI (rad/s)."),
    grid: Grid = 41,
    beta: Beta = 1.0,
    t_max: TMax = 100,
    chunk_size: ChunkSize = None,
    cluster: Cluster = None,
    scheduler: Scheduler = None,
    out: Path = typer.Option(None, "--out", help="Results folder (default results/map-pendulum-grid<N>[-beta<B>])."),
    force: Force = False,
    as_json: AsJson = False,
) -> None:
    """T*(x0) and J^M(x0) of the pendulum (LQR terminal cost) over the (theta, omega) plane."""
    from freehorizon.systems.pendulum import GOAL, pendulum

    tr, wr = parse_range(theta_range, "--theta-range"), parse_range(omega_range, "--omega-range")
    _run_map("pendulum", pendulum, GOAL, {"theta_range": tr, "omega_range": wr}, {},
             axes=(("theta", "rad"), ("omega", "rad/s")), grid=grid, beta=beta, t_max=t_max, chunk_size=chunk_size,
             cluster=cluster, scheduler=scheduler, out=out, force=force, as_json=as_json)
