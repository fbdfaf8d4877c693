"""What every command shares: the progress bars, the results writer, list flags.

- :func:`rich_progress` turns :class:`freehorizon.progress.ProgressEvent` s into rich bars on
  stderr, one bar per ``event.stage`` (total and info from the event), so ``--json`` keeps stdout
  to exactly one JSON object; under ``--json`` the bars are transient (erased when done).
- :func:`write_results` writes ``result.json`` once (the payload, its ``files`` list included)
  and prints either the payload as one JSON line or the human summary.
- :func:`comma_list` parses a comma-separated flag ("20,40,80"); a bad item is a ValueError
  naming the flag, which the command line prints as ``error: <message>`` (exit code 2).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Callable, Iterator, Sequence, TypeVar

import typer

from freehorizon.progress import Progress, ProgressEvent
from freehorizon.report.serialize import to_jsonable

T = TypeVar("T")


@contextlib.contextmanager
def rich_progress(*, transient: bool = False) -> Iterator[Progress]:
    """Yield a :class:`~freehorizon.progress.Progress` that draws one rich bar per event stage on stderr.

    The display starts at the first event (a call that fails on its arguments prints no bar), and
    a stage's bar appears at its first event; each event sets the bar's completed count to
    ``event.done``, its total to ``event.total`` (when given; None keeps an indeterminate bar)
    and its info column to ``event.info``. ``transient``: erase the bars on exit (``--json``).
    """
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress as Bars, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    bars = Bars(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                console=Console(stderr=True), transient=transient)
    tasks: dict[str, int] = {}

    def progress(event: ProgressEvent) -> None:
        if not tasks:
            bars.start()
        if event.stage not in tasks:
            tasks[event.stage] = bars.add_task(event.stage, total=event.total, info="")
        bars.update(tasks[event.stage], completed=event.done, total=event.total, info=event.info)

    try:
        yield progress
    finally:
        if tasks:
            bars.stop()


def write_results(out: Path, payload: object, files: Sequence[str | Path], json_out: bool, summary: str, *,
                  stdout_omits: Sequence[str] = ()) -> dict:
    """Write ``out/result.json`` once and print the outcome; returns the payload as written.

    ``payload``: the command's result, a result object or a dict (serialized with ``to_jsonable``,
    so it must serialize to a dict). ``files``: the other files the command wrote in ``out``
    (``result.json`` is appended). With ``json_out`` the payload is printed as one JSON line on
    stdout (without the keys in ``stdout_omits``, e.g. a MuJoCo plan's ``xs``/``us``), else
    ``summary`` and the folder.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    payload = to_jsonable(payload)
    payload["files"] = [str(f) for f in files] + [str(out / "result.json")]
    (out / "result.json").write_text(json.dumps(payload, indent=2))
    if json_out:
        typer.echo(json.dumps({k: v for k, v in payload.items() if k not in stdout_omits}))
    else:
        typer.echo(summary)
        typer.echo(f"wrote {out}")
    return payload


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path``; returns the path (for a command's ``files`` list)."""
    path = Path(path)
    path.write_text(text)
    return path


def comma_list(text: str, kind: Callable[[str], T], name: str) -> tuple[T, ...]:
    """``"20,40,80"`` -> ``(20, 40, 80)`` with ``kind`` per item; a bad item is a ValueError naming ``name``."""
    try:
        return tuple(kind(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"`{name}` must be a comma-separated list of {kind.__name__}; got {text!r}") from None

