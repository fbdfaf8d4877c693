"""`freehorizon solve car --case N`: the paper's car experiment (freehorizon.experiments.car.run).

Writes the results folder: ``result.json`` (the summary, per-T tables and seconds),
``trajectory.csv`` (the plan at T*) and the figures ``total_cost.png``, ``terminal_cost.png``,
``path.png``.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from freehorizon.commands._common import rich_progress, write_results, write_text
from freehorizon.experiments import car as car_experiment
from freehorizon.report.plots import car as car_plots


def solve_car(
    case: int = typer.Option(1, "--case", help="1: x0 = (6, -6, pi/3, 10); 2: x0 = (10.46, 6.46, 1.26, -0.33)."),
    t_max: int = typer.Option(150, "--t-max", help="Largest horizon searched."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/car-case<N>)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """Find T* (1-step and grid), J^M and the reference cost for the car; write a results folder."""
    out = Path(out) if out is not None else Path("results") / f"car-case{case}"
    t0 = time.perf_counter()
    with rich_progress(transient=as_json) as progress:
        result = car_experiment.run(case, T_max=t_max, progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_text(out / "trajectory.csv", car_experiment.trajectory_csv(result)),
             *car_plots.save_figures(result, out)]
    payload = result.as_dict()
    payload["seconds"] = {**payload["seconds"], "total_with_compile": time.perf_counter() - t0}
    e = result.exact
    summary = "\n".join([
        f"car case {case}: {e.status.message}",
        f"  T* (1-step)       {e.T_star}",
        f"  T* (10-step grid) {result.T_star_grid}",
        f"  J^M               {e.J_M}",
        f"  phi(x_T*)         {e.phi_T_star}",
        f"  J reference       {result.reference.total_cost}  (T = {result.reference.T}, no terminal cost)",
        f"  check             {e.check.message}",
        f"  seconds           {payload['seconds']['total_with_compile']:.1f} (compilation included)",
    ])
    write_results(out, payload, files, as_json, summary)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve car`` to the command line's apps."""
    solve.command("car")(solve_car)
