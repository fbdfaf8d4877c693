"""CLI: the MuJoCo fish and swimmers (freehorizon.experiments.mujoco.sweep).

    freehorizon solve fish --case 1 [--substeps 5] [--grid-step 25] [--t-max 400] [--video] [--json] [--out DIR]
    freehorizon solve swimmer --links 6 [...]

Each command is one call of :func:`freehorizon.experiments.mujoco.sweep` on the registered
system, then writes the results folder: ``result.json`` (tables, the plan), ``sweep.png`` (J_T
and phi(x_T) against T), ``plan.gif`` with ``--video``, and per-T checkpoints (``grid/``,
``exact/``: a killed run, rerun with the same flags, resumes; rerun with only a larger
``--t-max``, it extends the sweep). Progress (rich, with ETA) goes to
stderr, so ``--json`` prints exactly one JSON object on stdout. Without OpenGL, ``--video``
prints why and the rest of the run is unaffected.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from freehorizon.cli import solve_app


def _run(system, config, out: Path, video: bool, as_json: bool, camera) -> None:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from freehorizon.experiments import mujoco as exp

    out.mkdir(parents=True, exist_ok=True)
    err = Console(stderr=True)
    n_grid = config.T_max // config.grid_step
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=err, transient=as_json) as bar:
        tasks = {"grid": bar.add_task("grid pass", total=n_grid, info=""),
                 "exact": bar.add_task("exact pass", total=config.grid_step if config.exact else 0, info="")}

        def progress(name, T, row):
            bar.advance(tasks[name])
            bar.update(tasks[name], info=f"T={T} phi={row.phi_T:.3g} J={row.J_T:.4g}")

        result = exp.sweep(system, config=config, out=out, progress=progress)
    exp.plot_sweep(result, out / "sweep.png")
    files = [str(out / "result.json"), str(out / "sweep.png")]
    if video:
        from freehorizon.video import NoGLError, render_plan

        try:
            files.append(str(render_plan(system, result["xs"], out / "plan.gif", camera=camera)))
        except NoGLError as exc:
            err.print(f"[yellow]--video skipped:[/yellow] {exc}")
    (out / "result.json").write_text(json.dumps(result))
    summary = {k: v for k, v in result.items() if k not in ("xs", "us")}
    summary["files"] = files
    if as_json:
        typer.echo(json.dumps(summary))
        return
    typer.echo(f"{result['name']} (control step {result['dt']:g} s): status {result['status']}")
    typer.echo(f"  T* grid ({config.grid_step}-step)  {result['T_grid']}")
    typer.echo(f"  T* (1-step)          {result['T_star']}")
    typer.echo(f"  J^M                  {result['J_M']}")
    typer.echo(f"  results              {out}/  ({result['seconds']:.0f} s)")


def _config(grid_step, t_max, max_iter, exact):
    from freehorizon.experiments.mujoco import SweepConfig

    return SweepConfig(grid_step=grid_step, T_max=t_max, exact=exact, max_iter=max_iter)


@solve_app.command("fish")
def solve_fish(
    case: int = typer.Option(1, "--case", help="1: torso (y, z) = (0.5, 0.25), upright; 2: (-0.2, -0.1), yawed 240 deg."),
    substeps: int = typer.Option(5, "--substeps", help="Physics steps (0.004 s) per control step."),
    grid_step: int = typer.Option(25, "--grid-step", help="Coarse-pass spacing in control steps."),
    t_max: int = typer.Option(400, "--t-max", help="Largest horizon searched (control steps)."),
    max_iter: int = typer.Option(30, "--max-iter", help="iLQR iterations per horizon."),
    exact: bool = typer.Option(True, "--exact/--no-exact", help="Run the 1-step pass below the grid hit."),
    threads: int = typer.Option(None, "--threads", help="Parallel workers (processes) for derivatives and line searches (default: CPUs)."),
    seed_padding: bool = typer.Option(False, "--seed-padding/--zero-padding", help="Warm starts: pad the previous plan with the seed gait, or with zeros (the authors' rule; default)."),
    video: bool = typer.Option(False, "--video", help="Render the plan at T* to plan.gif (needs EGL or OSMesa)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/fish-case<N>)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """AC-OCP on dm_control's fish: T* by a grid then a 1-step pass; write a results folder."""
    from freehorizon.systems.fish import fish

    system = fish(case, substeps=substeps, threads=threads, seed_padding=seed_padding)
    _run(system, _config(grid_step, t_max, max_iter, exact), Path(out or f"results/fish-case{case}"), video, as_json,
         "tracking_x")


@solve_app.command("swimmer")
def solve_swimmer(
    links: int = typer.Option(6, "--links", help="3 or 6 links."),
    substeps: int = typer.Option(10, "--substeps", help="Physics steps (0.002 s) per control step."),
    grid_step: int = typer.Option(25, "--grid-step", help="Coarse-pass spacing in control steps."),
    t_max: int = typer.Option(500, "--t-max", help="Largest horizon searched (control steps)."),
    max_iter: int = typer.Option(30, "--max-iter", help="iLQR iterations per horizon."),
    exact: bool = typer.Option(True, "--exact/--no-exact", help="Run the 1-step pass below the grid hit."),
    threads: int = typer.Option(None, "--threads", help="Parallel workers (processes) for derivatives and line searches (default: CPUs)."),
    seed_padding: bool = typer.Option(False, "--seed-padding/--zero-padding", help="Warm starts: pad the previous plan with the seed gait, or with zeros (the authors' rule; default)."),
    video: bool = typer.Option(False, "--video", help="Render the plan at T* to plan.gif (needs EGL or OSMesa)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/swimmer<links>)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """AC-OCP on dm_control's swimmer: the nose to the target; write a results folder."""
    from freehorizon.systems.swimmer import swimmer

    system = swimmer(links, substeps=substeps, threads=threads, seed_padding=seed_padding)
    _run(system, _config(grid_step, t_max, max_iter, exact), Path(out or f"results/swimmer{links}"), video, as_json,
         "tracking1")
