"""CLI: the MPC comparison (paper Table II) and the disturbance experiment.

    freehorizon experiment mpc --case 1 [--json] [--out DIR]
    freehorizon experiment disturbance [--case 1] [--trials 20] [--levels 0.001,0.003] [--json] [--out DIR]

Each maps 1:1 onto :func:`freehorizon.experiments.mpc.table2` / :func:`~freehorizon.experiments.mpc.disturbance`
and writes a results folder: ``table.md``, ``table.csv``, figures (PNG) and ``result.json``.
Progress goes to stderr, so ``--json`` prints exactly one JSON object on stdout.
"""

from __future__ import annotations

import json
import pathlib
from contextlib import contextmanager

import typer

from freehorizon.cli import experiment_app


@contextmanager
def _progress(total: int):
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(), console=Console(stderr=True))
    with bar:
        task = bar.add_task("starting", total=total)
        first = [True]

        def note(label: str) -> None:
            if not first[0]:
                bar.advance(task)
            first[0] = False
            bar.update(task, description=label)

        yield note
        bar.update(task, completed=total)


def _write(out: pathlib.Path, name: str, text: str) -> str:
    path = out / name
    path.write_text(text)
    return str(path)


@experiment_app.command("mpc")
def mpc_command(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2 (paper Table I)."),
    steps: int = typer.Option(200, help="Run length; the grid goes up to it (paper: 200)."),
    grid_step: int = typer.Option(10, help="Scoring grid step (paper: 10)."),
    horizons: str = typer.Option("20,40,80", help="MPC horizons N, comma separated."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/mpc-case<case>)."),
) -> None:
    """Paper Table II: ours vs MPC-N on the car; transfer times, costs vs T, solver time."""
    from freehorizon.experiments import mpc as exp
    from freehorizon.plots_mpc import plot_table2, plot_table2_paths, plot_table2_phi

    Ns = tuple(int(v) for v in horizons.split(",") if v.strip())
    with _progress(4 + len(Ns)) as note:
        result = exp.table2(case, steps=steps, grid_step=grid_step, horizons=Ns, progress=note)
    out = pathlib.Path(out or f"results/mpc-case{case}")
    out.mkdir(parents=True, exist_ok=True)
    payload = result.as_dict()
    payload["files"] = [
        _write(out, "table.md", exp.table2_markdown(result)),
        _write(out, "table.csv", exp.table2_csv(result)),
    ]
    for name, fn in (("costs.png", plot_table2), ("phi_steps.png", plot_table2_phi), ("paths.png", plot_table2_paths)):
        fn(result, out / name)
        payload["files"].append(str(out / name))
    payload["files"].append(str(out / "result.json"))
    (out / "result.json").write_text(json.dumps(payload, indent=2))
    if json_out:
        typer.echo(json.dumps(payload))
    else:
        typer.echo(exp.table2_markdown(result))
        typer.echo(f"wrote {out}")


@experiment_app.command("disturbance")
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
    from freehorizon.experiments import mpc as exp
    from freehorizon.plots_mpc import plot_disturbance

    Ns = tuple(int(v) for v in horizons.split(",") if v.strip())
    lv = tuple(float(v) for v in levels.split(",") if v.strip())
    with _progress(1 + len(lv) * trials * (2 + len(Ns))) as note:
        result = exp.disturbance(
            case, levels=lv, trials=trials, seed=seed, steps=steps, horizons=Ns, drift_tol=drift_tol, progress=note
        )
    out = pathlib.Path(out or f"results/disturbance-case{case}")
    out.mkdir(parents=True, exist_ok=True)
    payload = result.as_dict()
    payload["files"] = [
        _write(out, "table.md", exp.disturbance_markdown(result)),
        _write(out, "table.csv", exp.disturbance_csv(result)),
    ]
    plot_disturbance(result, out / "disturbance.png")
    payload["files"] += [str(out / "disturbance.png"), str(out / "result.json")]
    (out / "result.json").write_text(json.dumps(payload, indent=2))
    if json_out:
        typer.echo(json.dumps(payload))
    else:
        typer.echo(exp.disturbance_markdown(result))
        typer.echo(f"wrote {out}")
