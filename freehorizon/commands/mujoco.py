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
import inspect
from pathlib import Path
from typing import Annotated, Callable

import typer

from freehorizon.commands._common import AsJson, Force, ResultsFolder, flags_named, open_results, rich_progress

CHECKPOINTS = ("grid", "exact")
EXTRA_MODULES = ("mujoco", "dm_control")  # the packages of the `mujoco` extra
# The flag of each argument of SystemSpec and SweepConfig (their errors name the flag).
FLAGS = {"case": "--case", "links": "--links", "substeps": "--substeps", "threads": "--threads",
         "grid_step": "--grid-step", "T_max": "--t-max", "max_iter": "--max-iter", "rtol": "--rtol",
         "rtol_window": "--rtol-window", "gtol": "--gtol", "anderson": "--anderson"}


def _require_extra(command: str) -> None:
    """Raise the one-line ValueError naming the install command when the MuJoCo extra is missing."""
    missing = [name for name in EXTRA_MODULES if importlib.util.find_spec(name) is None]
    if missing:
        raise ValueError(f"`{command}` needs the MuJoCo extra ({', '.join(missing)} not installed): "
                         'pip install "freehorizon[mujoco]"')


def _run(system, config, folder: ResultsFolder, video: bool, as_json: bool, camera: str) -> None:
    from freehorizon.experiments.mujoco import sweep
    from freehorizon.report.plots.mujoco import plot_sweep
    from freehorizon.report.serialize import to_jsonable

    with rich_progress(transient=as_json) as progress:
        result = sweep(system, config=config, out=folder.path, progress=progress)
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
    folder.finish(payload, folder.moved(names), as_json, result.summary(config.grid_step), stdout_omits=("xs", "us"))


# The options both commands share, each with its flag, help and default; their values are the
# settings a results folder is keyed on.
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


def _shared_flags(grid_step: GridStep = 25, t_max: TMax = 400, max_iter: MaxIter = 100, rtol: Rtol = 1e-6,
                  rtol_window: RtolWindow = 3, gtol: Gtol = 1e-6, anderson: Anderson = 0, exact: Exact = True,
                  threads: Threads = None, seed_padding: SeedPadding = False, squash: Squash = False,
                  video: Video = False, force: Force = False, as_json: AsJson = False) -> None:
    """The flags every ``solve <mujoco system>`` command takes after its own (the signature is read)."""


def _solve(system: str, first: int, out: Path | None, camera: str, *, substeps: int, grid_step: int, t_max: int,
           max_iter: int, rtol: float, rtol_window: int, gtol: float, anderson: int, exact: bool, threads: int | None,
           seed_padding: bool, squash: bool, video: bool, force: bool, as_json: bool) -> None:
    """The body of every command: check the flags, claim ``out`` for the settings, build the system, sweep."""
    from freehorizon.experiments.mujoco import SYSTEMS, SweepConfig, SystemSpec

    with flags_named(FLAGS):
        spec = SystemSpec(system, first, substeps, threads, seed_padding, squash)
        config = SweepConfig(grid_step=grid_step, T_max=t_max, exact=exact, max_iter=max_iter, rtol=rtol,
                             rtol_window=rtol_window, gtol=gtol, anderson=anderson)
    command = f"solve {system}"
    _require_extra(command)
    argument = SYSTEMS[system][0]
    folder = open_results(out or Path("results") / f"{system}{'-case' if argument == 'case' else ''}{first}",
                          {"command": command, argument: first, "substeps": substeps, "grid_step": grid_step,
                           "t_max": t_max, "max_iter": max_iter, "rtol": rtol, "rtol_window": rtol_window, "gtol": gtol,
                           "anderson": anderson, "exact": exact, "seed_padding": seed_padding, "squash": squash},
                          force=force, checkpoints=CHECKPOINTS, may_differ=("t_max",))
    _run(spec.build(), config, folder, video, as_json, camera)


def _command(system: str, first: typer.models.OptionInfo, substeps: typer.models.OptionInfo, t_max: int,
             out: typer.models.OptionInfo, camera: str, doc: str) -> Callable[..., None]:
    """The ``solve <system>`` command: its first flag (``--case``, ``--links``), ``--substeps``,
    then the shared flags (:func:`_shared_flags`, ``--t-max`` defaulting to ``t_max``) with ``--out``."""
    argument = "case" if "--case" in first.param_decls else "links"

    def command(**flags) -> None:
        _solve(system, flags.pop(argument), flags.pop("out"), camera, **flags)

    keyword = inspect.Parameter.POSITIONAL_OR_KEYWORD
    shared = [p.replace(default=t_max) if p.name == "t_max" else p
              for p in inspect.signature(_shared_flags, eval_str=True).parameters.values()]
    at = [p.name for p in shared].index("force")  # --out stands before --force and --json
    command.__signature__ = inspect.Signature([inspect.Parameter(argument, keyword, default=first, annotation=int),
                                               inspect.Parameter("substeps", keyword, default=substeps, annotation=int),
                                               *shared[:at], inspect.Parameter("out", keyword, default=out, annotation=Path),
                                               *shared[at:]])
    command.__name__, command.__doc__ = f"solve_{system}", doc
    return command


solve_fish = _command(
    "fish", typer.Option(1, "--case", help="1: torso (y, z) = (0.5, 0.25), upright; 2: (-0.2, -0.1), yawed 240 deg."),
    typer.Option(5, "--substeps", help="Physics steps (0.004 s) per control step."), 400,
    typer.Option(None, "--out", help="Results folder (default results/fish-case<N>)."), "tracking_x",
    "AC-OCP on dm_control's fish: T* by a grid then a 1-step pass; write a results folder.")
solve_swimmer = _command(
    "swimmer", typer.Option(6, "--links", help="3 or 6 links."),
    typer.Option(10, "--substeps", help="Physics steps (0.002 s) per control step."), 500,
    typer.Option(None, "--out", help="Results folder (default results/swimmer<links>)."), "tracking1",
    "AC-OCP on dm_control's swimmer: the nose to the target; write a results folder.")


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve fish`` and ``solve swimmer`` to the command line's apps."""
    solve.command("fish")(solve_fish)
    solve.command("swimmer")(solve_swimmer)
