"""`freehorizon solve unicycle [--x0 PX,PY,THETA] [--t-max T] [--json] [--out DIR] [--force]`.

AC-OCP on a registered JAX system outside the paper's experiments: one call of
:func:`freehorizon.experiments.system.run` (:func:`freehorizon.first_hitting_time` on
``freehorizon.systems.make(name)``; ``--x0`` replaces its start: one finite number per state
entry) under the default rule. Writes the results folder
(:func:`freehorizon.commands._common.open_results`: checked before any work, ``result.json``
last): ``result.json`` (T*, J^M, phi(x_T*), the status, the per-T table, seconds and the flags
as ``settings``), ``trajectory.csv`` (the plan at T*, or at the last horizon tried), the figures
``total_cost.png`` and ``terminal_cost.png``, and ``checkpoint/`` (every solved horizon): a
killed or interrupted (Ctrl-C, exit code 130) run, rerun with the same flags, resumes; rerun with
only another ``--t-max``, it replays the stored horizons and extends the sweep.
"""

from __future__ import annotations

from pathlib import Path

import typer

from freehorizon.commands._common import flags_named, open_results, parse_x0, resumable, rich_progress

CHECKPOINT = "checkpoint"
# The flag of each argument of freehorizon.experiments.system.settings (its errors name the flag).
FLAGS = {"x0": "--x0", "T_max": "--t-max"}


def solve_system(name: str, x0: str | None, t_max: int, out, force: bool, as_json: bool) -> None:
    """The command body shared by every system of :data:`freehorizon.experiments.system.STATES`."""
    from freehorizon.experiments import system as system_experiment

    start = None if x0 is None else parse_x0(x0, system_experiment.STATES[name][0])
    with flags_named(FLAGS):
        run = system_experiment.settings(name, x0=start, T_max=t_max)
    folder = open_results(Path(out) if out is not None else Path("results") / run.label,
                          {"command": f"solve {name}", "t_max": run.T_max,
                           **({} if run.x0 is None else {"x0": list(run.x0)})}, force=force,
                          checkpoints=(CHECKPOINT,), may_differ=("t_max",))
    with resumable(folder.path / CHECKPOINT), rich_progress(transient=as_json) as progress:
        res = system_experiment.run(run, checkpoint_dir=folder.path / CHECKPOINT, progress=progress)
    from freehorizon.report.plots import car as curve_plots

    files = [folder.write_text("trajectory.csv", res.trajectory_csv())]
    with folder.staged() as staging:
        curve_plots.cost_vs_T(res.result.table, [], None, staging / "total_cost.png",
                              title=f"{run.label}: total cost vs T")
        curve_plots.terminal_cost_vs_T(res.result.table, [], res.problem.M, staging / "terminal_cost.png",
                                       title=f"{run.label}: terminal cost vs T")
    files += folder.moved(["total_cost.png", "terminal_cost.png"])
    folder.finish(res, files, as_json, res.summary())


def solve_unicycle(
    x0: str = typer.Option(None, "--x0", help="Start p_x,p_y,theta (m, m, rad); default crocoddyl's 1,0,0."),
    t_max: int = typer.Option(150, "--t-max", help="Largest horizon searched (>= 1)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/unicycle[-x0_...])."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """AC-OCP on crocoddyl's unicycle (the registry's `unicycle`); write a results folder."""
    solve_system("unicycle", x0, t_max, out, force, as_json)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve unicycle`` to the command line's apps."""
    solve.command("unicycle")(solve_unicycle)
