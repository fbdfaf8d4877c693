"""The command line: a thin Typer layer, one command per library call.

    freehorizon solve car --case 1 [--json] [--out DIR]
    freehorizon list

This module defines the apps (``app`` and its groups ``solve``, ``experiment``, ``certify``) and
registers every command group explicitly: each ``freehorizon/commands/<area>.py`` exposes
``register(solve=..., experiment=..., certify=...)`` and imports nothing from here; ``map``
(:mod:`freehorizon.commands.map`) is a group of its own (``freehorizon map car|pendulum``).

The rules of the command line, all in :class:`_Commands` (the root group):

- A bad argument is one line, ``error: <message>``, on stderr with exit code 2: a ``ValueError``
  raised by a command or the library (its message names the flag), and click's own usage errors
  (``--t-max abc``, an unknown option or command), whose message gets the command's ``--help``.
- The root's flags (``--cache/--no-cache``) are accepted anywhere before ``--``:
  ``freehorizon solve car --no-cache`` is ``freehorizon --no-cache solve car``.
- ``list`` prints every registered system (:func:`freehorizon.systems.names`) with the
  ``freehorizon solve ...`` command that solves it (:data:`SOLVE_COMMANDS`; a test parses each).

A compilation cache folder that cannot be used turns the cache off with one ``warning: ...``
line on stderr; every command, ``list`` and ``--help`` included, still runs.

Flags are checked before JAX or MuJoCo is imported, so a bad flag is answered at once: this
module and the command modules import only Typer and the command helpers; each command imports
the library inside its function, after Typer has parsed its flags, and checks them with the
experiment's ``settings``, which import no JAX. The root's ``--cache`` takes effect when the
command opens its results folder (:func:`freehorizon.commands._common.before_work`), that is,
after the checks and before any work.
"""

from __future__ import annotations

import re
import warnings

import typer
from typer.core import TyperGroup

try:  # Typer vendors its own click (typer._click) since 0.20; its errors are that copy's classes
    from typer._click.exceptions import NoArgsIsHelpError, UsageError
except ImportError:  # pragma: no cover - a Typer on the installed click
    from click.exceptions import NoArgsIsHelpError, UsageError

from freehorizon.commands import _common, car, jax_system, limits, mpc, mujoco, reproduce, theory
from freehorizon.commands import map as map_commands

BAD_ARGUMENT_EXIT = 2  # click's exit code for usage errors

# The registry's systems and the command that solves each (``freehorizon list`` prints them).
SOLVE_COMMANDS = {
    "car-case1": "solve car --case 1",
    "car-case2": "solve car --case 2",
    "pendulum": "solve pendulum",
    "pendulum-75deg": "solve pendulum --start 75deg",
    "cartpole": "solve cartpole",
    "unicycle": "solve unicycle",
    "fish-case1": "solve fish --case 1",
    "fish-case2": "solve fish --case 2",
    "swimmer3": "solve swimmer --links 3",
    "swimmer6": "solve swimmer --links 6",
}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _usage_error(exc: UsageError) -> typer.Exit:
    """Print click's usage error as ``error: <message> (see `<command> --help`)``; the Exit to raise."""
    message = re.sub(r"'(-[-\w]+)'", r"`\1`", exc.format_message())  # '--t-max' -> `--t-max`, as our errors
    path = exc.ctx.command_path if exc.ctx is not None else "freehorizon"
    typer.echo(f"error: {_one_line(message)} (see `{path} --help`)", err=True)
    return typer.Exit(BAD_ARGUMENT_EXIT)


class _Commands(TyperGroup):
    """The root group: one-line errors with exit code 2, root flags anywhere (module docstring)."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except NoArgsIsHelpError:
            raise
        except UsageError as exc:
            raise _usage_error(exc) from None

    def parse_args(self, ctx, args):
        return super().parse_args(ctx, self._root_flags_first(list(args)))

    def _root_flags_first(self, args: list[str]) -> list[str]:
        """Move the root's flags (no value: ``--no-cache``) from anywhere before ``--`` to the front."""
        flags = {opt for p in self.params if getattr(p, "is_flag", False)
                 for opt in (*p.opts, *getattr(p, "secondary_opts", ()))}
        end = args.index("--") if "--" in args else len(args)
        head = args[:end]
        return [a for a in head if a in flags] + [a for a in head if a not in flags] + args[end:]

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except NoArgsIsHelpError:
            raise
        except UsageError as exc:
            raise _usage_error(exc) from None
        except ValueError as exc:
            typer.echo(f"error: {_one_line(exc)}", err=True)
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
        "so later runs skip XLA compilation. Accepted anywhere on the line (`freehorizon solve car --no-cache`).",
    ),
) -> None:
    """Free-final-time optimal control (AC-OCP)."""
    _common.before_work(_enable_cache if cache else None)


def _enable_cache() -> None:
    """Turn the compilation cache on; a folder it cannot use is one ``warning: ...`` line on stderr."""
    import freehorizon
    from freehorizon.cache import CacheWarning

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
    """List the registered systems, each with the `freehorizon solve ...` command that solves it."""
    from freehorizon import systems

    _common.start_work()
    names = systems.names()
    width = max(map(len, names))
    for name in names:
        command = SOLVE_COMMANDS.get(name)
        typer.echo(f"{name:<{width}}  " + (f"freehorizon {command}" if command else
                                           f"(no command: freehorizon.first_hitting_time(systems.make({name!r}), T_max))"))


for _area in (car, jax_system, limits, mpc, mujoco, theory):
    _area.register(solve=solve_app, experiment=experiment_app, certify=certify_app)
app.command("reproduce")(reproduce.reproduce_command)
