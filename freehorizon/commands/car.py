"""`freehorizon solve car [--case N | --x0 PX,PY,THETA,V] [--t-max T] [--grid-to T] [--accel-max A] [--steer-max D]`.

The paper's car experiment, one call of :func:`freehorizon.experiments.car.run` on the
arguments :func:`freehorizon.experiments.car.settings` checked (its errors name the flags). ``--x0``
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

from pathlib import Path

import typer

from freehorizon.commands._common import (AsJson, Force, check_arg, flags_named, open_results, parse_x0, resumable,
                                          rich_progress)

GRID_STEP = 10  # the paper's grid pass: T = 10, 20, ...
CHECKPOINT = "checkpoint"
X0_NAMES = ("p_x", "p_y", "theta", "v")
# The flag of each argument of freehorizon.experiments.car.settings (its errors name the flag).
FLAGS = {"case": "--case", "T_max": "--t-max", "grid_to": "--grid-to", "accel_max": "--accel-max",
         "steer_max": "--steer-max"}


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
    from freehorizon.experiments import car as car_experiment

    check_arg(case is None or x0 is None, "--x0", "replace `--case`'s start; pass one of them, not both", x0)
    start = None if x0 is None else parse_x0(x0, X0_NAMES)
    with flags_named(FLAGS):
        run = car_experiment.settings(1 if case is None else case, x0=start, T_max=t_max, grid_step=GRID_STEP,
                                      grid_to=grid_to, accel_max=accel_max, steer_max=steer_max)
    # A limit, x0 or grid_to is a setting only when given: the paper's runs keep their settings;
    # grid_to, like t_max, only extends or cuts the checkpointed sweep.
    starts = {"case": run.case} if start is None else {"x0": list(start)}
    extra = {} if grid_to is None else {"grid_to": grid_to}
    limits = {k: v for k, v in (("accel_max", accel_max), ("steer_max", steer_max)) if v is not None}
    folder = open_results(Path(out) if out is not None else Path("results") / run.name,
                          {"command": "solve car", **starts, "t_max": t_max, **extra, **limits}, force=force,
                          checkpoints=(CHECKPOINT,), may_differ=("t_max", "grid_to"))
    with resumable(folder.path / CHECKPOINT), rich_progress(transient=as_json) as progress:
        result = car_experiment.run(run, checkpoint_dir=folder.path / CHECKPOINT, progress=progress)
    from freehorizon.report.plots import car as car_plots

    files = [folder.write_text("trajectory.csv", car_experiment.trajectory_csv(result))]
    with folder.staged() as staging:
        figures = car_plots.save_figures(result, staging)
    files += folder.moved(figures)
    folder.finish(result, files, as_json, result.summary())


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve car`` to the command line's apps."""
    solve.command("car")(solve_car)
