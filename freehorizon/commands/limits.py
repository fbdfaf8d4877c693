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

import math
import time
from pathlib import Path

import typer

from freehorizon.commands._common import check_arg, comma_list, open_results, rich_progress
from freehorizon.experiments import limits as limits_experiment
from freehorizon.report.plots import limits as limits_plots
from freehorizon.systems.car import CASES

UNITS = {"steer": "rad", "accel": "m/s^2"}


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
    check_arg(case in CASES, "--case", f"be one of {', '.join(map(str, sorted(CASES)))}", case)
    check_arg(input_name in UNITS, "--input", "be 'steer' or 'accel'", input_name)
    Ls = limits_experiment.DEFAULT_LIMITS[input_name] if limits is None else comma_list(limits, float, "--limits")
    top = math.pi / 2 if input_name == "steer" else math.inf
    check_arg(len(Ls) > 0 and all(0 < L < top for L in Ls), "--limits",
              f"be limits in (0, {'pi/2' if input_name == 'steer' else 'inf'}) {UNITS[input_name]}",
              limits)
    check_arg(t_max >= 1, "--t-max", "be >= 1", t_max)
    folder = open_results(Path(out) if out is not None else Path("results") / f"limits-case{case}-{input_name}",
                          {"command": "experiment limits", "case": case, "input": input_name, "limits": list(Ls),
                           "t_max": t_max}, force=force)
    t0 = time.perf_counter()
    with rich_progress(transient=as_json) as progress:
        exp = limits_experiment.run(case, input=input_name, limits=Ls, T_max=t_max, progress=progress)
    table = limits_experiment.table_markdown(exp)
    files = [folder.write_text("limits.md", table)]
    with folder.staged() as staging:
        figures = limits_plots.save_figures(exp, staging)
    files += folder.moved(figures)
    payload = {**exp.as_dict(), "wall_s": time.perf_counter() - t0}
    summary = (f"car case {case}, |{input_name}| <= limit ({UNITS[input_name]}); J^M ordered as the global "
               f"optima must be (monotone): {exp.monotone}\n{table.rstrip()}\n"
               f"  seconds {payload['wall_s']:.1f} (compilation included)")
    folder.finish(payload, files, as_json, summary)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``experiment limits`` to the command line's apps."""
    experiment.command("limits")(limits_command)
