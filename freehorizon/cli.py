"""The command line: a thin Typer layer, one command per library call.

    freehorizon solve car --case 1 [--json] [--out DIR]
    freehorizon list

Command groups live in ``freehorizon/commands/<area>.py``; each registers its commands on the
Typer apps defined here (``solve_app``, ``experiment_app``, ``certify_app``).
"""

from __future__ import annotations

import importlib
import pkgutil

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Free-final-time optimal control (AC-OCP).")
solve_app = typer.Typer(no_args_is_help=True, help="Solve AC-OCP for a system and write a results folder.")
experiment_app = typer.Typer(no_args_is_help=True, help="Run one of the paper's experiments.")
certify_app = typer.Typer(no_args_is_help=True, help="Check the paper's theory on a computed solution.")


@app.callback()
def main(
    cache: bool = typer.Option(
        True, "--cache/--no-cache",
        help="Keep compiled solver programs on disk (~/.cache/freehorizon/jax or $FREEHORIZON_CACHE_DIR) "
        "so later runs skip XLA compilation.",
    ),
) -> None:
    """Free-final-time optimal control (AC-OCP)."""
    if cache:
        import freehorizon

        freehorizon.enable_compilation_cache()


app.add_typer(solve_app, name="solve")
app.add_typer(experiment_app, name="experiment")
app.add_typer(certify_app, name="certify")


@app.command("list")
def list_systems() -> None:
    """List the registered systems."""
    from freehorizon import systems

    for name in systems.names():
        typer.echo(name)


def _load_commands() -> None:
    import freehorizon.commands as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        importlib.import_module(f"freehorizon.commands.{info.name}")


_load_commands()
