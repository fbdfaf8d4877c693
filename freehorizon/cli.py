"""The command line: a thin Typer layer, one command per library call.

    freehorizon solve car --case 1 [--json] [--out DIR]
    freehorizon list

This module defines the apps (``app`` and its groups ``solve``, ``experiment``, ``certify``) and
registers every command group explicitly: each ``freehorizon/commands/<area>.py`` exposes
``register(solve=..., experiment=..., certify=...)`` and imports nothing from here. A
``ValueError`` raised by the library (a bad argument; the message names it) is printed as one
line, ``error: <message>``, on stderr with exit code 2, like click's own usage errors. A
compilation cache folder that cannot be used turns the cache off with one ``warning: ...``
line on stderr; every command, ``list`` and ``--help`` included, still runs.
"""

from __future__ import annotations

import warnings

import typer
from typer.core import TyperGroup

import freehorizon
from freehorizon import systems
from freehorizon.cache import CacheWarning
from freehorizon.commands import car, limits, mpc, mujoco, theory
from freehorizon.commands import map as map_commands

BAD_ARGUMENT_EXIT = 2  # click's exit code for usage errors


class _Commands(TyperGroup):
    """The root group: a ValueError from any command becomes ``error: <message>`` and exit code 2."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ValueError as exc:
            typer.echo(f"error: {' '.join(str(exc).split())}", err=True)
            raise typer.Exit(BAD_ARGUMENT_EXIT) from None


app = typer.Typer(cls=_Commands, add_completion=False, no_args_is_help=True,
                  help="Free-final-time optimal control (AC-OCP).")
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
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CacheWarning)
            freehorizon.enable_compilation_cache()
        for w in caught:
            if issubclass(w.category, CacheWarning):
                typer.echo(f"warning: {w.message}", err=True)
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


app.add_typer(solve_app, name="solve")
app.add_typer(experiment_app, name="experiment")
app.add_typer(certify_app, name="certify")
app.add_typer(map_commands.app, name="map")


@app.command("list")
def list_systems() -> None:
    """List the registered systems."""
    for name in systems.names():
        typer.echo(name)


for _area in (car, limits, mpc, mujoco, theory):
    _area.register(solve=solve_app, experiment=experiment_app, certify=certify_app)
