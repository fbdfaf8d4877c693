"""CLI: the MPC comparison (paper Table II) and the disturbance experiment.

    freehorizon experiment mpc --case 1 [--json] [--out DIR]
    freehorizon experiment disturbance [--case 1] [--trials 20] [--levels 0.001,0.003] [--json] [--out DIR]

Each maps 1:1 onto :func:`freehorizon.experiments.mpc.table2` / :func:`~freehorizon.experiments.disturbance.disturbance`
and writes a results folder: ``table.md``, ``table.csv``, figures (PNG) and ``result.json``.
Progress goes to stderr, so ``--json`` prints exactly one JSON object on stdout.
"""

from __future__ import annotations

import pathlib

import typer

from freehorizon.commands._common import comma_list, rich_progress, write_results, write_text
from freehorizon.experiments import disturbance as disturbance_experiment
from freehorizon.experiments import mpc as mpc_experiment
from freehorizon.report.plots import mpc as mpc_plots


def mpc_command(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2 (paper Table I)."),
    steps: int = typer.Option(200, help="Run length; the grid goes up to it (paper: 200)."),
    grid_step: int = typer.Option(10, help="Scoring grid step (paper: 10)."),
    horizons: str = typer.Option("20,40,80", help="MPC horizons N, comma separated."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/mpc-case<case>)."),
) -> None:
    """Paper Table II: ours vs MPC-N on the car; transfer times, costs vs T, solver time."""
    Ns = comma_list(horizons, int, "horizons")
    with rich_progress(transient=json_out) as progress:
        result = mpc_experiment.table2(case, steps=steps, grid_step=grid_step, horizons=Ns, progress=progress)
    out = pathlib.Path(out or f"results/mpc-case{case}")
    out.mkdir(parents=True, exist_ok=True)
    markdown = mpc_experiment.table2_markdown(result)
    files = [write_text(out / "table.md", markdown),
             write_text(out / "table.csv", mpc_experiment.table2_csv(result)),
             *mpc_plots.save_table2_figures(result, out)]
    write_results(out, result, files, json_out, markdown)


def disturbance_command(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2."),
    trials: int = typer.Option(20, help="Seeded trials per noise level (>= 1)."),
    levels: str = typer.Option("0.001,0.003", help="Noise standard deviations per step, comma separated."),
    seed: int = typer.Option(0, help="Base seed of the noise draws."),
    steps: int = typer.Option(200, help="Run length."),
    horizons: str = typer.Option("20,40,80", help="MPC horizons N, comma separated."),
    drift_tol: float = typer.Option(0.1, help="Re-solve threshold on ||x - xs[k]||_2 for ours-resolve."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/disturbance-case<case>)."),
) -> None:
    """Process noise on the plant: ours (with and without re-solve) vs MPC-N over seeded trials."""
    Ns = comma_list(horizons, int, "horizons")
    lv = comma_list(levels, float, "levels")
    with rich_progress(transient=json_out) as progress:
        result = disturbance_experiment.disturbance(case, levels=lv, trials=trials, seed=seed, steps=steps,
                                                    horizons=Ns, drift_tol=drift_tol, progress=progress)
    out = pathlib.Path(out or f"results/disturbance-case{case}")
    out.mkdir(parents=True, exist_ok=True)
    markdown = disturbance_experiment.disturbance_markdown(result)
    files = [write_text(out / "table.md", markdown),
             write_text(out / "table.csv", disturbance_experiment.disturbance_csv(result)),
             out / "disturbance.png"]
    mpc_plots.plot_disturbance(result, out / "disturbance.png")
    write_results(out, result, files, json_out, markdown)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``experiment mpc`` and ``experiment disturbance`` to the command line's apps."""
    experiment.command("mpc")(mpc_command)
    experiment.command("disturbance")(disturbance_command)
