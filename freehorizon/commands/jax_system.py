"""`freehorizon solve unicycle [--x0 PX,PY,THETA] [--t-max T] [--json] [--out DIR] [--force]`.

AC-OCP on a registered JAX system that has no experiment of its own: one call of
:func:`freehorizon.first_hitting_time` on ``freehorizon.systems.make(name)`` (``--x0`` replaces
its start: one finite number per state entry) under the default rule. Writes the results folder
(:func:`freehorizon.commands._common.open_results`: checked before any work, ``result.json``
last): ``result.json`` (T*, J^M, phi(x_T*), the status, the per-T table, seconds and the flags
as ``settings``), ``trajectory.csv`` (the plan at T*, or at the last horizon tried), the figures
``total_cost.png`` and ``terminal_cost.png``, and ``checkpoint/`` (every solved horizon): a
killed or interrupted (Ctrl-C, exit code 130) run, rerun with the same flags, resumes; rerun with
only another ``--t-max``, it replays the stored horizons and extends the sweep.
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

import typer

from freehorizon import systems
from freehorizon.commands._common import check_arg, open_results, parse_x0, rich_progress
from freehorizon.horizon import first_hitting_time
from freehorizon.report.plots import car as curve_plots

CHECKPOINT = "checkpoint"
INTERRUPTED_EXIT = 130  # the shell's code for a run stopped by SIGINT (Ctrl-C)
# The registered JAX systems solved here, with their state entries (the --x0 and CSV columns) and inputs.
STATES = {"unicycle": (("p_x", "p_y", "theta"), ("v", "w"))}


def _trajectory_csv(solution, states, inputs) -> str:
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(["k", *states, *inputs])
    for k in range(solution.T + 1):
        w.writerow([k, *solution.xs[k], *(solution.us[k] if k < solution.T else [""] * len(inputs))])
    return text.getvalue()


def solve_system(name: str, x0: str | None, t_max: int, out, force: bool, as_json: bool) -> None:
    """The command body shared by every system of :data:`STATES` (module docstring)."""
    states, inputs = STATES[name]
    check_arg(t_max >= 1, "--t-max", "be >= 1", t_max)
    start = None if x0 is None else parse_x0(x0, states)
    problem = systems.make(name) if start is None else systems.make(name, x0=start)
    label = name if start is None else f"{name}-x0_" + "_".join(f"{v:g}" for v in start)
    settings = {"command": f"solve {name}", "t_max": t_max, **({} if start is None else {"x0": list(start)})}
    folder = open_results(Path(out) if out is not None else Path("results") / label, settings, force=force,
                          checkpoints=(CHECKPOINT,), may_differ=("t_max",))
    t0 = time.perf_counter()
    try:
        with rich_progress(transient=as_json) as progress:
            res = first_hitting_time(problem, t_max, checkpoint_dir=folder.path / CHECKPOINT, progress=progress)
    except KeyboardInterrupt:
        typer.echo(f"interrupted: the solved horizons are kept in {folder.path / CHECKPOINT}; rerun the same "
                   "command to resume.", err=True)
        raise typer.Exit(INTERRUPTED_EXIT) from None
    files = [folder.write_text("trajectory.csv", _trajectory_csv(res.solution, states, inputs))]
    with folder.staged() as staging:
        curve_plots.cost_vs_T(res.table, [], None, staging / "total_cost.png", title=f"{label}: total cost vs T")
        curve_plots.terminal_cost_vs_T(res.table, [], problem.M, staging / "terminal_cost.png",
                                       title=f"{label}: terminal cost vs T")
    files += folder.moved(["total_cost.png", "terminal_cost.png"])
    payload = {"system": name, "x0": [float(v) for v in problem.x0], "T_star": res.T_star, "J_M": res.J_M,
               "phi_T_star": res.phi_T_star, "status": res.status, "check": res.check.message, "M": res.M,
               "T_max": res.T_max, "per_T": res.table, "seconds": {"total_with_compile": time.perf_counter() - t0}}
    summary = "\n".join([
        f"{label}: {res.status.message}",
        f"  T*                {res.T_star}",
        f"  J^M               {res.J_M}",
        f"  phi(x_T*)         {res.phi_T_star}",
        f"  check             {res.check.message}",
        f"  seconds           {payload['seconds']['total_with_compile']:.1f} (compilation included)",
    ])
    folder.finish(payload, files, as_json, summary)


def solve_unicycle(
    x0: str = typer.Option(None, "--x0", help="Start p_x,p_y,theta (m, m, rad); default crocoddyl's 1,0,0."),
    t_max: int = typer.Option(150, "--t-max", help="Largest horizon searched (>= 1)."),
    out: Path = typer.Option(None, "--out", help="Results folder (default results/unicycle[-x0_...])."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
) -> None:
    """AC-OCP on crocoddyl's unicycle (the registry's `unicycle`); write a results folder."""
    solve_system("unicycle", x0, t_max, out, force, as_json)


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add ``solve unicycle`` to the command line's apps."""
    solve.command("unicycle")(solve_unicycle)
