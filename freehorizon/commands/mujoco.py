"""CLI: the MuJoCo fish and swimmers (freehorizon.experiments.mujoco.sweep).

    freehorizon solve fish --case 1 [--substeps 5] [--grid-step 25] [--t-max 400] [--squash] [--max-iter 100]
                           [--rtol 1e-6] [--rtol-window 3] [--gtol 1e-6] [--anderson 0] [--video] [--json] [--out DIR]
    freehorizon solve swimmer --links 6 [...]

Each command is one call of :func:`freehorizon.experiments.mujoco.sweep` on the registered
system, then writes the results folder: ``result.json`` (tables, the plan), ``sweep.png`` (J_T
and phi(x_T) against T), ``plan.gif`` with ``--video``, and per-T checkpoints (``grid/``,
``exact/``: a killed run, rerun with the same flags, resumes; rerun with only a larger
``--t-max``, it extends the sweep). The folder is checked before any work and ``result.json``,
written last, marks it complete (:func:`freehorizon.commands._common.open_results`); a folder
of other flags (``--substeps``, ``--seed-padding``, ``--squash`` included) is refused unless ``--force``,
which removes its checkpoints. Progress (rich, with ETA) goes to stderr, so ``--json``
prints exactly one JSON object on stdout (without the plan's ``xs``/``us``, which
``result.json`` keeps). Without OpenGL, ``--video`` prints why and the rest of the run is
unaffected. Without the MuJoCo extra (``mujoco``, ``dm_control``) a command says, in one line
with exit code 2 and before any work, to ``pip install "freehorizon[mujoco]"``.

The commands' defaults are those of the documented results: box limits on ``ctrlrange``
(``--box``; ``--squash`` for the tanh squash, which is the default of the library's ``fish()``
and ``swimmer()``), 5 (fish) / 10 (swimmer) physics steps per control, 100 iterations per
horizon with the stopping rule for finite differences (``--anderson 3`` adds the Anderson
acceleration measured in docs/mujoco.md).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Annotated

import typer

from freehorizon.commands._common import AsJson, Force, ResultsFolder, check_arg, open_results, rich_progress
from freehorizon.experiments.mujoco import SweepConfig, sweep
from freehorizon.ilqr.options import MAX_ANDERSON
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
    check_arg(0 <= config.anderson <= MAX_ANDERSON, "--anderson", f"be in 0..{MAX_ANDERSON}", config.anderson)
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


# The options both commands share, each with its flag, help and default (the defaults stand in the
# signatures); their values are the settings a results folder is keyed on.
MaxIter = Annotated[int, typer.Option("--max-iter", help="iLQR iterations per horizon (the budget).")]
Rtol = Annotated[float, typer.Option("--rtol", help="Converged: --rtol-window accepted steps each gained (and were predicted to gain) less than this, relative.")]
RtolWindow = Annotated[int, typer.Option("--rtol-window", help="Consecutive small steps that stop a horizon (1..10).")]
Gtol = Annotated[float, typer.Option("--gtol", help="Converged: the model's first-order decrease below gtol (1 + |J|).")]
Anderson = Annotated[int, typer.Option("--anderson", help="Anderson acceleration depth of the accepted steps (0: off, the default; 3 measured in docs/mujoco.md).")]
Exact = Annotated[bool, typer.Option("--exact/--no-exact", help="Run the 1-step pass below the grid hit.")]
Threads = Annotated[int, typer.Option("--threads", help="Parallel workers (processes) for derivatives and line searches (default: CPUs).")]
SeedPadding = Annotated[bool, typer.Option("--seed-padding/--zero-padding", help="Warm starts: pad the previous plan with the seed gait, or with zeros (the authors' rule; default).")]
Squash = Annotated[bool, typer.Option("--squash/--box", help="Controls: u = ctrl kept in the ctrlrange by box limits (--box, default), or ctrl = tanh squash of u (--squash).")]
Video = Annotated[bool, typer.Option("--video", help="Render the plan at T* to plan.gif (needs EGL or OSMesa).")]
GridStep = Annotated[int, typer.Option("--grid-step", help="Coarse-pass spacing in control steps.")]
TMax = Annotated[int, typer.Option("--t-max", help="Largest horizon searched (control steps).")]


def _solve(command: str, system: tuple[str, int], start: dict, out: Path, camera: str, *, substeps: int,
           grid_step: int, t_max: int, max_iter: int, rtol: float, rtol_window: int, gtol: float, anderson: int, exact: bool,
           threads: int | None, seed_padding: bool, squash: bool, video: bool, force: bool, as_json: bool) -> None:
    """The shared body: check the flags, claim ``out`` for the settings, build the system, sweep.

    ``system``: (the module and factory in :mod:`freehorizon.systems`, its first argument), imported
    only after the checks (it imports mujoco, an optional dependency); ``start``: the setting
    that picks the problem (``{"case": 1}``, ``{"links": 6}``), the first after ``command``.
    """
    config = SweepConfig(grid_step=grid_step, T_max=t_max, exact=exact, max_iter=max_iter, rtol=rtol,
                         rtol_window=rtol_window, gtol=gtol, anderson=anderson)
    _check(substeps, config, threads)
    _require_extra(command)
    folder = _open(out, {"command": command, **start, "substeps": substeps, "grid_step": grid_step, "t_max": t_max,
                         "max_iter": max_iter, "rtol": rtol, "rtol_window": rtol_window, "gtol": gtol, "anderson": anderson,
                         "exact": exact, "seed_padding": seed_padding, "squash": squash}, force)
    name, first = system
    factory = getattr(importlib.import_module(f"freehorizon.systems.{name}"), name)
    _run(factory(first, substeps=substeps, threads=threads, seed_padding=seed_padding, squash=squash), config,
         folder, video, as_json, camera)


def solve_fish(
    case: int = typer.Option(1, "--case", help="1: torso (y, z) = (0.5, 0.25), upright; 2: (-0.2, -0.1), yawed 240 deg."),
    substeps: int = typer.Option(5, "--substeps", help="Physics steps (0.004 s) per control step."),
    grid_step: GridStep = 25,
    t_max: TMax = 400,
    max_iter: MaxIter = 100,
    rtol: Rtol = 1e-6,
    rtol_window: RtolWindow = 3,
    gtol: Gtol = 1e-6,
    anderson: Anderson = 0,
    exact: Exact = True,
    threads: Threads = None,
    seed_padding: SeedPadding = False,
    squash: Squash = False,
    video: Video = False,
    out: Path = typer.Option(None, "--out", help="Results folder (default results/fish-case<N>)."),
    force: Force = False,
    as_json: AsJson = False,
) -> None:
    """AC-OCP on dm_control's fish: T* by a grid then a 1-step pass; write a results folder."""
    check_arg(case in (1, 2), "--case", "be 1 or 2", case)
    _solve("solve fish", ("fish", case), {"case": case}, Path(out or f"results/fish-case{case}"), "tracking_x",
           substeps=substeps, grid_step=grid_step, t_max=t_max, max_iter=max_iter, rtol=rtol,
           rtol_window=rtol_window, gtol=gtol, anderson=anderson, exact=exact, threads=threads, seed_padding=seed_padding,
           squash=squash, video=video, force=force, as_json=as_json)


def solve_swimmer(
    links: int = typer.Option(6, "--links", help="3 or 6 links."),
    substeps: int = typer.Option(10, "--substeps", help="Physics steps (0.002 s) per control step."),
    grid_step: GridStep = 25,
    t_max: TMax = 500,
    max_iter: MaxIter = 100,
    rtol: Rtol = 1e-6,
    rtol_window: RtolWindow = 3,
    gtol: Gtol = 1e-6,
    anderson: Anderson = 0,
    exact: Exact = True,
    threads: Threads = None,
    seed_padding: SeedPadding = False,
    squash: Squash = False,
    video: Video = False,
    out: Path = typer.Option(None, "--out", help="Results folder (default results/swimmer<links>)."),
    force: Force = False,
    as_json: AsJson = False,
) -> None:
    """AC-OCP on dm_control's swimmer: the nose to the target; write a results folder."""
    check_arg(links in (3, 6), "--links", "be 3 or 6", links)
    _solve("solve swimmer", ("swimmer", links), {"links": links}, Path(out or f"results/swimmer{links}"), "tracking1",
           substeps=substeps, grid_step=grid_step, t_max=t_max, max_iter=max_iter, rtol=rtol,
           rtol_window=rtol_window, gtol=gtol, anderson=anderson, exact=exact, threads=threads, seed_padding=seed_padding,
           squash=squash, video=video, force=force, as_json=as_json)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve fish`` and ``solve swimmer`` to the command line's apps."""
    solve.command("fish")(solve_fish)
    solve.command("swimmer")(solve_swimmer)
