"""CLI: the MuJoCo fish and swimmers (freehorizon.experiments.mujoco.sweep).

    freehorizon solve fish --case 1 [--substeps 5] [--grid-step 25] [--t-max 400] [--box] [--max-iter 100]
                           [--rtol 1e-6] [--rtol-window 3] [--gtol 1e-6] [--video] [--json] [--out DIR]
    freehorizon solve swimmer --links 6 [...]

Each command is one call of :func:`freehorizon.experiments.mujoco.sweep` on the registered
system, then writes the results folder: ``result.json`` (tables, the plan), ``sweep.png`` (J_T
and phi(x_T) against T), ``plan.gif`` with ``--video``, and per-T checkpoints (``grid/``,
``exact/``: a killed run, rerun with the same flags, resumes; rerun with only a larger
``--t-max``, it extends the sweep). The folder is checked before any work and ``result.json``,
written last, marks it complete (:func:`freehorizon.commands._common.open_results`); a folder
of other flags (``--substeps``, ``--seed-padding``, ``--box`` included) is refused unless ``--force``,
which removes its checkpoints. Progress (rich, with ETA) goes to stderr, so ``--json``
prints exactly one JSON object on stdout (without the plan's ``xs``/``us``, which
``result.json`` keeps). Without OpenGL, ``--video`` prints why and the rest of the run is
unaffected. Without the MuJoCo extra (``mujoco``, ``dm_control``) a command says, in one line
with exit code 2 and before any work, to ``pip install "freehorizon[mujoco]"``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import typer

from freehorizon.commands._common import ResultsFolder, check_arg, open_results, rich_progress
from freehorizon.experiments.mujoco import SweepConfig, sweep
from freehorizon.report.plots.mujoco import plot_sweep
from freehorizon.report.serialize import to_jsonable


CHECKPOINTS = ("grid", "exact")
EXTRA_MODULES = ("mujoco", "dm_control")  # the packages of the `mujoco` extra


def _require_extra(command: str) -> None:
    """Raise the one-line ValueError naming the install command when the MuJoCo extra is missing."""
    missing = [name for name in EXTRA_MODULES if importlib.util.find_spec(name) is None]
    if missing:
        raise ValueError(f"`{command}` needs the MuJoCo extra ({', '.join(missing)} not installed): "
                         'pip install "freehorizon[mujoco]"')


def _check(substeps: int, config: SweepConfig, threads: int | None) -> None:
    check_arg(substeps >= 1, "--substeps", "be >= 1", substeps)
    check_arg(config.grid_step >= 1, "--grid-step", "be >= 1", config.grid_step)
    check_arg(config.T_max >= config.grid_step, "--t-max", f"be >= --grid-step ({config.grid_step})", config.T_max)
    check_arg(config.max_iter >= 1, "--max-iter", "be >= 1", config.max_iter)
    check_arg(config.rtol >= 0, "--rtol", "be >= 0", config.rtol)
    check_arg(config.rtol_window >= 1, "--rtol-window", "be >= 1", config.rtol_window)
    check_arg(config.gtol >= 0, "--gtol", "be >= 0", config.gtol)
    check_arg(threads is None or threads >= 1, "--threads", "be >= 1", threads)


def _open(out: Path, settings: dict, force: bool) -> ResultsFolder:
    return open_results(out, settings, force=force, checkpoints=CHECKPOINTS, may_differ=("t_max",))


def _run(system, config: SweepConfig, folder: ResultsFolder, video: bool, as_json: bool, camera: str) -> None:
    out = folder.path
    with rich_progress(transient=as_json) as progress:
        result = sweep(system, config=config, out=out, progress=progress)
    payload = to_jsonable(result)
    with folder.staged() as staging:
        plot_sweep(payload, staging / "sweep.png")
        names = ["sweep.png"]
        if video:
            from freehorizon.report.video import NoGLError, render_plan  # needs mujoco's renderer and Pillow

            try:
                names.append(Path(render_plan(system, payload["xs"], staging / "plan.gif", camera=camera)).name)
            except NoGLError as exc:
                typer.echo(f"--video skipped: {exc}", err=True)
    files = folder.moved(names)
    summary = "\n".join([
        f"{payload['name']} (control step {payload['dt']:g} s): status {payload['status']}",
        f"  T* grid ({config.grid_step}-step)  {payload['T_grid']}",
        f"  T* (1-step)          {payload['T_star']}",
        f"  J^M                  {payload['J_M']}",
        f"  seconds              {payload['seconds']:.0f}",
    ])
    folder.finish(payload, files, as_json, summary, stdout_omits=("xs", "us"))


def solve_fish(
    case: int = typer.Option(1, "--case", help="1: torso (y, z) = (0.5, 0.25), upright; 2: (-0.2, -0.1), yawed 240 deg."),
    substeps: int = typer.Option(5, "--substeps", help="Physics steps (0.004 s) per control step."),
    grid_step: int = typer.Option(25, "--grid-step", help="Coarse-pass spacing in control steps."),
    t_max: int = typer.Option(400, "--t-max", help="Largest horizon searched (control steps)."),
    max_iter: int = typer.Option(100, "--max-iter", help="iLQR iterations per horizon (the budget)."),
    rtol: float = typer.Option(1e-6, "--rtol", help="Converged: --rtol-window accepted steps each gained (and were predicted to gain) less than this, relative."),
    rtol_window: int = typer.Option(3, "--rtol-window", help="Consecutive small steps that stop a horizon (1..10)."),
    gtol: float = typer.Option(1e-6, "--gtol", help="Converged: the model's first-order decrease below gtol (1 + |J|)."),
    exact: bool = typer.Option(True, "--exact/--no-exact", help="Run the 1-step pass below the grid hit."),
    threads: int = typer.Option(None, "--threads", help="Parallel workers (processes) for derivatives and line searches (default: CPUs)."),
    seed_padding: bool = typer.Option(False, "--seed-padding/--zero-padding", help="Warm starts: pad the previous plan with the seed gait, or with zeros (the authors' rule; default)."),
    squash: bool = typer.Option(True, "--squash/--box", help="Controls: ctrl = tanh squash of u (default), or u = ctrl kept in the ctrlrange by box limits."),
    video: bool = typer.Option(False, "--video", help="Render the plan at T* to plan.gif (needs EGL or OSMesa)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/fish-case<N>)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """AC-OCP on dm_control's fish: T* by a grid then a 1-step pass; write a results folder."""
    check_arg(case in (1, 2), "--case", "be 1 or 2", case)
    config = SweepConfig(grid_step=grid_step, T_max=t_max, exact=exact, max_iter=max_iter, rtol=rtol,
                         rtol_window=rtol_window, gtol=gtol)
    _check(substeps, config, threads)
    _require_extra("solve fish")
    folder = _open(Path(out or f"results/fish-case{case}"),
                   {"command": "solve fish", "case": case, "substeps": substeps, "grid_step": grid_step,
                    "t_max": t_max, "max_iter": max_iter, "rtol": rtol, "rtol_window": rtol_window, "gtol": gtol, "exact": exact, "seed_padding": seed_padding, "squash": squash}, force)
    from freehorizon.systems.fish import fish  # imports mujoco, an optional dependency

    system = fish(case, substeps=substeps, threads=threads, seed_padding=seed_padding, squash=squash)
    _run(system, config, folder, video, as_json, "tracking_x")


def solve_swimmer(
    links: int = typer.Option(6, "--links", help="3 or 6 links."),
    substeps: int = typer.Option(10, "--substeps", help="Physics steps (0.002 s) per control step."),
    grid_step: int = typer.Option(25, "--grid-step", help="Coarse-pass spacing in control steps."),
    t_max: int = typer.Option(500, "--t-max", help="Largest horizon searched (control steps)."),
    max_iter: int = typer.Option(100, "--max-iter", help="iLQR iterations per horizon (the budget)."),
    rtol: float = typer.Option(1e-6, "--rtol", help="Converged: --rtol-window accepted steps each gained (and were predicted to gain) less than this, relative."),
    rtol_window: int = typer.Option(3, "--rtol-window", help="Consecutive small steps that stop a horizon (1..10)."),
    gtol: float = typer.Option(1e-6, "--gtol", help="Converged: the model's first-order decrease below gtol (1 + |J|)."),
    exact: bool = typer.Option(True, "--exact/--no-exact", help="Run the 1-step pass below the grid hit."),
    threads: int = typer.Option(None, "--threads", help="Parallel workers (processes) for derivatives and line searches (default: CPUs)."),
    seed_padding: bool = typer.Option(False, "--seed-padding/--zero-padding", help="Warm starts: pad the previous plan with the seed gait, or with zeros (the authors' rule; default)."),
    squash: bool = typer.Option(True, "--squash/--box", help="Controls: ctrl = tanh squash of u (default), or u = ctrl kept in the ctrlrange by box limits."),
    video: bool = typer.Option(False, "--video", help="Render the plan at T* to plan.gif (needs EGL or OSMesa)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/swimmer<links>)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """AC-OCP on dm_control's swimmer: the nose to the target; write a results folder."""
    check_arg(links in (3, 6), "--links", "be 3 or 6", links)
    config = SweepConfig(grid_step=grid_step, T_max=t_max, exact=exact, max_iter=max_iter, rtol=rtol,
                         rtol_window=rtol_window, gtol=gtol)
    _check(substeps, config, threads)
    _require_extra("solve swimmer")
    folder = _open(Path(out or f"results/swimmer{links}"),
                   {"command": "solve swimmer", "links": links, "substeps": substeps, "grid_step": grid_step,
                    "t_max": t_max, "max_iter": max_iter, "rtol": rtol, "rtol_window": rtol_window, "gtol": gtol, "exact": exact, "seed_padding": seed_padding, "squash": squash}, force)
    from freehorizon.systems.swimmer import swimmer  # imports mujoco, an optional dependency

    system = swimmer(links, substeps=substeps, threads=threads, seed_padding=seed_padding, squash=squash)
    _run(system, config, folder, video, as_json, "tracking1")


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve fish`` and ``solve swimmer`` to the command line's apps."""
    solve.command("fish")(solve_fish)
    solve.command("swimmer")(solve_swimmer)
