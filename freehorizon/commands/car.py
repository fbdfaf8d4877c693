"""`freehorizon solve car --case N`: the paper's car experiment (freehorizon.experiments.car.run)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from freehorizon.cli import solve_app


@solve_app.command("car")
def solve_car(
    case: int = typer.Option(1, "--case", help="1: x0 = (6, -6, pi/3, 10); 2: x0 = (10.46, 6.46, 1.26, -0.33)."),
    t_max: int = typer.Option(150, "--t-max", help="Largest horizon searched."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/car-case<N>)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """Find T* (1-step and grid), J^M and the reference cost for the car; write a results folder."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from freehorizon.experiments import car as experiment

    out = Path(out) if out is not None else Path("results") / f"car-case{case}"
    err = Console(stderr=True)
    t0 = time.perf_counter()
    with Progress(
        TextColumn("[bold]search T"), BarColumn(), TextColumn("T={task.completed:.0f}/{task.total:.0f}"),
        TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=err, transient=as_json,
    ) as bar:
        task = bar.add_task("search", total=t_max, info="compiling")

        def progress(T, row):
            bar.update(task, completed=T, info=f"phi={row.phi_T:.3g}")

        exp = experiment.run(case, T_max=t_max, progress=progress)
    summary = experiment.save(exp, out)
    summary["seconds"]["total_with_compile"] = time.perf_counter() - t0
    (out / "result.json").write_text(json.dumps(summary, indent=1))
    if as_json:
        typer.echo(json.dumps(summary))
        return
    e = exp.exact
    typer.echo(f"car case {case}: {e.status.message}")
    typer.echo(f"  T* (1-step)      {e.T_star}")
    typer.echo(f"  T* (10-step grid) {exp.T_star_grid}")
    typer.echo(f"  J^M              {e.J_M}")
    typer.echo(f"  phi(x_T*)        {e.phi_T_star}")
    typer.echo(f"  J reference      {exp.reference.total_cost}  (T = {exp.reference.T}, no terminal cost)")
    typer.echo(f"  results          {out}/  ({summary['seconds']['total_with_compile']:.1f} s)")
