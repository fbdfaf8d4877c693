"""CLI: the MPC comparison (paper Table II) and the disturbance experiment.

    freehorizon experiment mpc --case 1 [--json] [--out DIR]
    freehorizon experiment disturbance [--case 1] [--trials 20] [--levels 0.001,0.003] [--json] [--out DIR]

Each maps 1:1 onto :func:`freehorizon.experiments.mpc.table2` / :func:`~freehorizon.experiments.disturbance.disturbance`
and writes a results folder (checked before any work; ``result.json`` last marks it complete;
:func:`freehorizon.commands._common.open_results`): ``table.md``, ``table.csv``, figures (PNG)
and ``result.json``.
Progress goes to stderr, so ``--json`` prints exactly one JSON object on stdout.
"""

from __future__ import annotations

import pathlib

import typer

from freehorizon.commands._common import comma_list, flags_named, open_results, rich_progress

# The flag of each argument of the experiments' settings (their errors name the flag).
MPC_FLAGS = {"case": "--case", "steps": "--steps", "grid_step": "--grid-step", "horizons": "--horizons"}
DISTURBANCE_FLAGS = {"case": "--case", "trials": "--trials", "levels": "--levels", "seed": "--seed", "steps": "--steps",
                     "horizons": "--horizons", "drift_tol": "--drift-tol"}


def mpc_command(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2 (paper Table I)."),
    steps: int = typer.Option(200, help="Run length; the grid goes up to it (paper: 200)."),
    grid_step: int = typer.Option(10, help="Scoring grid step (paper: 10)."),
    horizons: str = typer.Option("20,40,80", help="MPC horizons N, comma separated."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/mpc-case<case>)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """Paper Table II: ours vs MPC-N on the car; transfer times, costs vs T, solver time."""
    from freehorizon.experiments import mpc as mpc_experiment

    with flags_named(MPC_FLAGS):
        run = mpc_experiment.settings(case, steps=steps, grid_step=grid_step,
                                      horizons=comma_list(horizons, int, "horizons"))
    folder = open_results(pathlib.Path(out or f"results/mpc-case{run.case}"),
                          {"command": "experiment mpc", "case": run.case, "steps": run.steps,
                           "grid_step": run.grid_step, "horizons": list(run.horizons)}, force=force)
    from freehorizon.report.plots import mpc as mpc_plots

    with rich_progress(transient=json_out) as progress:
        result = mpc_experiment.table2(run, progress=progress)
    markdown = mpc_experiment.table2_markdown(result)
    files = [folder.write_text("table.md", markdown), folder.write_text("table.csv", mpc_experiment.table2_csv(result))]
    with folder.staged() as staging:
        figures = mpc_plots.save_table2_figures(result, staging)
    files += folder.moved(figures)
    folder.finish(result, files, json_out, markdown)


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
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """Process noise on the plant: ours (with and without re-solve) vs MPC-N over seeded trials."""
    from freehorizon.experiments import disturbance as disturbance_experiment

    with flags_named(DISTURBANCE_FLAGS):
        run = disturbance_experiment.settings(case, levels=comma_list(levels, float, "levels"), trials=trials,
                                              seed=seed, steps=steps, horizons=comma_list(horizons, int, "horizons"),
                                              drift_tol=drift_tol)
    folder = open_results(pathlib.Path(out or f"results/disturbance-case{run.case}"),
                          {"command": "experiment disturbance", "case": run.case, "trials": run.trials,
                           "levels": list(run.levels), "seed": run.seed, "steps": run.steps,
                           "horizons": list(run.horizons), "drift_tol": run.drift_tol}, force=force)
    from freehorizon.report.plots import mpc as mpc_plots

    with rich_progress(transient=json_out) as progress:
        result = disturbance_experiment.disturbance(run, progress=progress)
    markdown = disturbance_experiment.disturbance_markdown(result)
    files = [folder.write_text("table.md", markdown),
             folder.write_text("table.csv", disturbance_experiment.disturbance_csv(result))]
    with folder.staged() as staging:
        mpc_plots.plot_disturbance(result, staging / "disturbance.png")
    files += folder.moved(["disturbance.png"])
    folder.finish(result, files, json_out, markdown)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``experiment mpc`` and ``experiment disturbance`` to the command line's apps."""
    experiment.command("mpc")(mpc_command)
    experiment.command("disturbance")(disturbance_command)
