"""`freehorizon reproduce [--quick] [--only car,mpc,...] [--out DIR] [--force]`: every experiment, one report.

Runs the parts of :data:`freehorizon.report.reproduce.PARTS` (all, or those ``--only`` names, in
the registry's order), each in its own results folder ``DIR/<part>/``
(:func:`freehorizon.commands._common.open_results`: files renamed into place, ``result.json``
written last), then writes ``DIR/report.md`` and ``DIR/report.html`` (figures embedded) over
every part the folder holds. Resumable: a part whose ``result.json`` holds these settings is
skipped (no experiment runs; its rows are derived again from its stored step data with the
current references of :mod:`freehorizon.report.paper`), an unfinished one resumes at its first
unfinished step.
Every ``--only`` name and every part folder is checked before any work: a part folder of other
settings (a quick run's, an older configuration's) is refused unless ``--force``, which redoes it.
A part that cannot run here (a missing optional dependency) is reported as skipped, with why.
``--quick``: small horizons and coarse grids, for checking the report's structure (its numbers
are not the paper's): 113 s on 2 cores with an empty compilation cache, 64 s with a warm one. Progress: one bar per part on stderr.

The full run takes about 70 minutes on 2 cores, 40 of them the MuJoCo swimmers (measured per
part on a shared 2-core VM, 2026-12-16: car 27 s, mpc 97 s, theory 62 s with the compilation
cache warm, disturbance 305 s, limits 284 s, maps 200 s; the fish's and swimmers' sweeps take
about 9 and 40 minutes by docs/mujoco.md).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import typer

from freehorizon.commands._common import RESULT, ResultsFolder, _stored_settings, open_results, rich_progress
from freehorizon.report import reproduce as reproduce_report

DEFAULT_OUT = {False: Path("results/reproduce"), True: Path("results/reproduce-quick")}


def parse_only(text: str | None) -> tuple[str, ...]:
    """``"car,mpc"`` -> those parts in the registry's order; an unknown name or an empty list is a
    ValueError naming ``--only``."""
    known = tuple(reproduce_report.PARTS)
    if text is None:
        return known
    names = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in names if v not in known]
    if not names or unknown:
        raise ValueError(f"`--only` must be a comma-separated list of parts from {', '.join(known)}; got {text!r}")
    return tuple(v for v in known if v in names)


def part_settings(name: str, quick: bool) -> dict:
    """The settings a part's folder records: the command, the part, the mode and the part's config."""
    return {"command": "reproduce", "part": name, "quick": quick,
            "config": reproduce_report.PARTS[name].config(quick)}


def _complete(name: str, folder: Path, quick: bool) -> reproduce_report.PartResult | None:
    """A part folder complete with this mode's settings, replayed (rows from its stored steps), else None."""
    if _stored_settings(folder / RESULT) != json.loads(json.dumps(part_settings(name, quick))):
        return None
    return reproduce_report.replay(reproduce_report.PARTS[name], quick, folder)


def _check_root(root: Path) -> None:
    """Refuse (ValueError naming ``--out``) a report folder that is a file or cannot be created or written."""
    try:
        if root.exists() and not root.is_dir():
            raise ValueError(f"`--out` {root} is a file; pass a folder (new or one this command wrote).")
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"`--out` {root} cannot be created ({exc.strerror or type(exc).__name__}); "
                         "pass a writable folder.") from None
    if not os.access(root, os.W_OK | os.X_OK):
        raise ValueError(f"`--out` {root} cannot be written; pass a writable folder.")


def reproduce_command(
    quick: bool = typer.Option(False, "--quick", help="Small horizons and coarse grids (under 3 minutes): checks "
                               "the report's structure; the numbers are not the paper's."),
    only: str = typer.Option(None, "--only", help="Comma-separated parts to run: "
                             + ", ".join(reproduce_report.PARTS) + " (default: all)."),
    out: Path = typer.Option(None, "--out", help="Report folder (default results/reproduce, or "
                             "results/reproduce-quick with --quick): report.md, report.html, one folder per part."),
    force: bool = typer.Option(False, "--force", help="Redo the selected parts whose folders hold other settings."),
) -> None:
    """Every experiment of the paper and of this project; one report (paper's number, ours, ratio, verdict)."""
    t0 = time.perf_counter()
    names = parse_only(only)
    root = Path(out) if out is not None else DEFAULT_OUT[quick]
    _check_root(root)
    parts = reproduce_report.PARTS
    todo, done, missing = {}, {}, {}
    for name in names:  # every check before any work
        stored = None if parts[name].missing() else _complete(name, root / name, quick)
        if parts[name].missing():
            missing[name] = parts[name].missing()
        elif stored is not None:
            done[name] = stored
        else:
            todo[name] = open_results(root / name, part_settings(name, quick), force=force,
                                      checkpoints=(reproduce_report.STEPS, reproduce_report.CHECKPOINT))
    for name in done:
        typer.echo(f"{name}: complete in {root / name}, skipped")
    with rich_progress() as progress:
        for name, folder in todo.items():
            result = parts[name].run(quick, folder, progress)
            files = sorted(p for p in folder.path.iterdir() if p.is_file() and not p.name.startswith("."))
            done[name] = result
            folder.finish(result, files, False, result.summary())
    for name, why in missing.items():
        typer.echo(f"{name}: skipped ({why})", err=True)
    mode = ["--quick"] if quick else []
    results = []
    for name, part in parts.items():  # every part: its result, or why the folder has none
        if name in done:
            results.append(done[name])
            continue
        why = part.missing()
        stored = None if why else _complete(name, root / name, quick)
        if stored is not None:
            results.append(stored)
            continue
        why = why or f"not run yet: `{' '.join(['freehorizon reproduce', *mode, '--only', name, '--out', str(root)])}`"
        results.append(reproduce_report.PartResult(name, part.title, quick, (), (), (), 0.0, skipped=why))
    command = " ".join(["freehorizon reproduce", *mode, "--out", str(root)])
    invocation = " ".join(["freehorizon reproduce", *mode, *(["--only", ",".join(names)] if only is not None else []),
                           "--out", str(root)])
    wall = time.perf_counter() - t0
    writer = ResultsFolder(root, {})
    for name, text in (("report.md", reproduce_report.report_markdown), ("report.html", reproduce_report.report_html)):
        writer.write_text(name, text(results, root, quick=quick, command=command, invocation=invocation,
                                     wall_seconds=wall))
    typer.echo(f"wrote {root / 'report.md'} and {root / 'report.html'} ({wall:.0f} s)")
