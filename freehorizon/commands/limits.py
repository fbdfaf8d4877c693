"""CLI: actuator limits and the free final time on the car (freehorizon.experiments.limits.run).

    freehorizon experiment limits --case 1 [--input steer|accel] [--limits 0.05,0.03,...] [--t-max 300]
                                  [--json] [--out DIR] [--force]

One call of :func:`freehorizon.experiments.limits.run`: AC-OCP on the car unbounded and with
|u_input| <= L for each limit L (the other input unbounded). Writes the results folder
(:func:`freehorizon.commands._common.open_results`: checked before any work, files renamed into
place, ``result.json`` last): ``result.json`` (the rows: limit, T*, J^M, phi(x_T*), status,
max |u_input| of the plan, seconds; and the flags as ``settings``, the limits as solved, so a
folder of other limits is refused), ``limits.md`` (the table) and ``limits.png`` (T* and J^M
against the limit). Progress (one step per limit) goes to stderr; ``--json`` prints one JSON
object on stdout.
"""

from __future__ import annotations

from pathlib import Path

import typer

from freehorizon.commands._common import comma_list, flags_named, open_results, rich_progress
from freehorizon.experiments import limits as limits_experiment
from freehorizon.report.plots import limits as limits_plots

# The flag of each argument of freehorizon.experiments.limits.settings (its errors name the flag).
FLAGS = {"case": "--case", "input": "--input", "limits": "--limits", "T_max": "--t-max"}


def limits_command(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2."),
    input_name: str = typer.Option("steer", "--input", help="The limited input: 'steer' (delta) or 'accel' (a)."),
    limits: str = typer.Option(None, "--limits", help="Limits, comma separated, each > 0 (steer: rad, below pi/2; "
                               "accel: m/s^2). Default: "
                               + "; ".join(f"{k} {','.join(f'{v:g}' for v in vs)}"
                                           for k, vs in limits_experiment.DEFAULT_LIMITS.items()) + "."),
    t_max: int = typer.Option(300, "--t-max", help="Largest horizon of every search (a weaker actuator needs longer)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/limits-case<N>-<input>)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object on stdout."),
) -> None:
    """T* and J^M of the car against a limit on one input; write result.json, limits.md, limits.png."""
    with flags_named(FLAGS):
        run = limits_experiment.settings(case, input=input_name, T_max=t_max,
                                         limits=None if limits is None else comma_list(limits, float, "--limits"))
    folder = open_results(Path(out) if out is not None else Path("results") / run.name,
                          {"command": "experiment limits", "case": run.case, "input": run.input,
                           "limits": list(run.limits), "t_max": run.T_max}, force=force)
    with rich_progress(transient=as_json) as progress:
        exp = limits_experiment.run(run, progress=progress)
    files = [folder.write_text("limits.md", limits_experiment.table_markdown(exp))]
    with folder.staged() as staging:
        figures = limits_plots.save_figures(exp, staging)
    files += folder.moved(figures)
    folder.finish(exp.as_dict(), files, as_json, exp.summary())


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``experiment limits`` to the command line's apps."""
    experiment.command("limits")(limits_command)
