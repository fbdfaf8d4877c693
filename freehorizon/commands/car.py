"""`freehorizon solve car [--case N | --x0 PX,PY,THETA,V] [--t-max T] [--grid-to T] [--accel-max A] [--steer-max D]`.

The paper's car experiment, one call of :func:`freehorizon.experiments.car.run`. ``--x0``
replaces the case's start (4 finite numbers: p_x, p_y in m, theta in rad, v in m/s; refused
with ``--case``). ``--grid-to`` is the grid sweep's last horizon (default 2 T* rounded up to the
10-step grid, at most ``--t-max``: :func:`freehorizon.experiments.car.default_grid_to`); the
sweep has its own progress bar, one step per horizon. ``--accel-max`` (m/s^2) and ``--steer-max``
(rad) are actuator limits |a| <= A, |delta| <= D (box limits of the solver; each unbounded when
omitted, the paper's problem). A given limit or ``--x0`` is part of the folder's settings (a
folder of other ones, or of none, is refused), and the default folder is named after the problem
(``results/car-case1-steer0.03``, ``results/car-x0_6_-6_1.05_10``).

Writes the results folder (:func:`freehorizon.commands._common.open_results`: checked before
any work, files renamed into place, ``result.json`` last): ``result.json`` (the summary, per-T
tables, seconds and the flags as ``settings``), ``trajectory.csv`` (the plan at T*), the
figures ``total_cost.png``, ``terminal_cost.png``, ``path.png``, and ``checkpoint/`` (every
solved horizon of both searches): a killed run, rerun with the same flags, resumes from its
stored horizons and gives the identical result; rerun with only another ``--t-max`` or
``--grid-to``, it replays the stored horizons and extends the sweep. Ctrl-C stops the run with
one line on stderr (exit code 130) and leaves the folder resumable the same way.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import typer

from freehorizon.commands._common import AsJson, Force, check_arg, open_results, parse_x0, rich_progress
from freehorizon.experiments import car as car_experiment
from freehorizon.report.plots import car as car_plots
from freehorizon.systems.car import car

GRID_STEP = 10  # the paper's grid pass: T = 10, 20, ...
CASES = (1, 2)
CHECKPOINT = "checkpoint"
INTERRUPTED_EXIT = 130  # the shell's code for a run stopped by SIGINT (Ctrl-C)
X0_NAMES = ("p_x", "p_y", "theta", "v")


def solve_car(
    case: int = typer.Option(None, "--case", help="1 (default): x0 = (6, -6, pi/3, 10); 2: x0 = (10.46, 6.46, 1.26, -0.33)."),
    x0: str = typer.Option(None, "--x0", help="Start p_x,p_y,theta,v (m, m, rad, m/s) instead of a case, e.g. 6,-6,1.05,10."),
    t_max: int = typer.Option(150, "--t-max", help=f"Largest horizon searched (>= {GRID_STEP}, the grid pass's step)."),
    grid_to: int = typer.Option(None, "--grid-to", help="Last horizon of the 10-step grid sweep, in [10, --t-max] "
                                "(default 2 T* rounded up to the grid, at most --t-max)."),
    accel_max: float = typer.Option(None, "--accel-max", help="Acceleration limit |a| <= A (m/s^2, > 0; default: none)."),
    steer_max: float = typer.Option(None, "--steer-max", help="Steering limit |delta| <= D (rad, < pi/2; default: none)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/car-case<N>[-accel<A>][-steer<D>])."),
    force: Force = False,
    as_json: AsJson = False,
) -> None:
    """Find T* (1-step and grid), J^M and the reference cost for the car; write a results folder."""
    check_arg(case is None or x0 is None, "--x0", "replace `--case`'s start; pass one of them, not both", x0)
    check_arg(case is None or case in CASES, "--case", "be 1 or 2", case)
    start = None if x0 is None else parse_x0(x0, X0_NAMES)
    case = 1 if case is None else case
    check_arg(t_max >= GRID_STEP, "--t-max", f"be >= {GRID_STEP} (the grid pass's step)", t_max)
    check_arg(grid_to is None or GRID_STEP <= grid_to <= t_max, "--grid-to",
              f"lie in [{GRID_STEP}, --t-max = {t_max}]", grid_to)
    check_arg(accel_max is None or 0 < accel_max < math.inf, "--accel-max", "be a finite limit > 0 (m/s^2)", accel_max)
    check_arg(steer_max is None or 0 < steer_max < math.pi / 2, "--steer-max",
              "lie in (0, pi/2) rad (tan(delta) in the model turns at pi/2)", steer_max)
    limits = {k: v for k, v in (("accel_max", accel_max), ("steer_max", steer_max)) if v is not None}
    name = car(case, **limits).name  # car-case1[-accel<A>][-steer<D>]
    if start is not None:
        name = "car-x0_" + "_".join(f"{v:g}" for v in start) + name[len(f"car-case{case}"):]
    # A limit, x0 or grid_to is a setting only when given: the paper's runs keep their settings;
    # grid_to, like t_max, only extends or cuts the checkpointed sweep.
    starts = {"case": case} if start is None else {"x0": list(start)}
    extra = {} if grid_to is None else {"grid_to": grid_to}
    folder = open_results(Path(out) if out is not None else Path("results") / name,
                          {"command": "solve car", **starts, "t_max": t_max, **extra, **limits}, force=force,
                          checkpoints=(CHECKPOINT,), may_differ=("t_max", "grid_to"))
    t0 = time.perf_counter()
    try:
        with rich_progress(transient=as_json) as progress:
            result = car_experiment.run(case, x0=start, T_max=t_max, grid_step=GRID_STEP, grid_to=grid_to,
                                        checkpoint_dir=folder.path / CHECKPOINT, progress=progress, **limits)
    except KeyboardInterrupt:
        typer.echo(f"interrupted: the solved horizons are kept in {folder.path / CHECKPOINT}; rerun the same "
                   "command to resume.", err=True)
        raise typer.Exit(INTERRUPTED_EXIT) from None
    files = [folder.write_text("trajectory.csv", car_experiment.trajectory_csv(result))]
    with folder.staged() as staging:
        figures = car_plots.save_figures(result, staging)
    files += folder.moved(figures)
    payload = result.as_dict()
    payload["seconds"] = {**payload["seconds"], "total_with_compile": time.perf_counter() - t0}
    e = result.exact
    lines = []
    if limits:
        peak = None if e.solution is None else [float(v) for v in abs(e.solution.us).max(axis=0)]
        payload["limits"] = {**limits, "max_abs_u": peak}  # the plan's max |a|, max |delta|
        lines.append(f"  limits            {', '.join(f'{k} = {v:g}' for k, v in limits.items())}"
                     + ("" if peak is None else f"; the plan's max |a| {peak[0]:.4g}, max |delta| {peak[1]:.4g}"))
    summary = "\n".join([
        f"car {result.label}: {e.status.message}",
        *lines,
        f"  T* (1-step)       {e.T_star}",
        f"  T* (10-step grid) {result.T_star_grid}  (grid sweep to T = {result.grid_to})",
        f"  J^M               {e.J_M}",
        f"  phi(x_T*)         {e.phi_T_star}",
        f"  J reference       {result.reference.total_cost}  (T = {result.reference.T}, no terminal cost)",
        f"  check             {e.check.message}",
        f"  seconds           {payload['seconds']['total_with_compile']:.1f} (compilation included)",
    ])
    folder.finish(payload, files, as_json, summary)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve car`` to the command line's apps."""
    solve.command("car")(solve_car)
