"""`freehorizon reproduce [--quick] [--only car,mpc,...] [--out DIR] [--force] [--redo WHICH] [--touch WHICH]`.

Every experiment, one report.

Runs the parts of :data:`freehorizon.reproduce.parts.PARTS` (all, or those ``--only`` names, in
the registry's order), each in its own results folder ``DIR/<part>/``
(:func:`freehorizon.commands._common.open_results`: files renamed into place, ``result.json``
written last), then writes ``DIR/report.md`` and ``DIR/report.html`` (figures embedded) over
every part the folder holds. Resumable: a part whose ``result.json`` holds these settings is
skipped (no experiment runs; its rows are derived again from its stored step data with the
current references of :mod:`freehorizon.reproduce.references`), an unfinished one resumes at its first
unfinished step.
Every ``--only`` name and every part folder is checked before any work: a part folder of other
settings (a quick run's, an older configuration's) is refused unless ``--force``, which redoes it.
A part folder records the code it was computed by (:func:`freehorizon.reproduce.stamps.code_stamp`);
one of these settings but other code, or none recorded, is *stale*
(:func:`freehorizon.reproduce.plan.plan`, the ``redo`` and ``touch`` arguments): the run is
refused, naming the stale parts, unless ``--redo stale|all|PART,...`` (recompute them afresh) or
``--touch stale|all|PART,...`` (keep their stored results as this code's, e.g. after a change
that cannot affect them). A stale part outside ``--only`` is not replayed into the report: its
section says it is stale and names both flags.
A part that cannot run here (a missing optional dependency) is reported as skipped, with why.
``--quick``: small horizons and coarse grids, for checking the report's structure (its numbers
are not the paper's; rows without a reference say they are not comparable). Progress: one bar
per part on stderr. How long a full and a quick run take: docs/report/README.md.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import typer

from freehorizon.commands._common import (RESULT, STARTED, ResultsFolder, _stored_settings, open_results,
                                          rich_progress)
from freehorizon.reproduce.parts import PARTS
from freehorizon.reproduce.plan import REDO_WORDS, Action, plan
from freehorizon.reproduce.render import report_html, report_markdown
from freehorizon.reproduce.stamps import code_stamp, stamp_text
from freehorizon.reproduce.steps import CHECKPOINT, STEPS, PartResult, replay

DEFAULT_OUT = {False: Path("results/reproduce"), True: Path("results/reproduce-quick")}


def parse_only(text: str | None) -> tuple[str, ...]:
    """``"car,mpc"`` -> those parts in the registry's order; an unknown name or an empty list is a
    ValueError naming ``--only``."""
    known = tuple(PARTS)
    if text is None:
        return known
    names = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in names if v not in known]
    if not names or unknown:
        raise ValueError(f"`--only` must be a comma-separated list of parts from {', '.join(known)}; got {text!r}")
    return tuple(v for v in known if v in names)


def parse_which(text: str | None, flag: str, selected: tuple[str, ...]) -> str | tuple[str, ...]:
    """``--redo`` / ``--touch``: None -> (); ``"stale"`` / ``"all"`` -> the word; ``"car,mpc"`` -> those
    parts, each one of ``selected`` (the ``--only`` parts); else a ValueError naming ``flag``."""
    if text is None:
        return ()
    if text.strip() in REDO_WORDS:
        return text.strip()
    names = [v.strip() for v in text.split(",") if v.strip()]
    outside = [v for v in names if v not in selected]
    if not names or outside:
        raise ValueError(f"`{flag}` must be 'stale', 'all' or a comma-separated list of the parts this run selects "
                         f"({', '.join(selected)}); got {text!r}")
    return tuple(names)


def part_settings(name: str, quick: bool) -> dict:
    """The settings a part's folder records: the command, the part, the mode, the part's config and
    ``code``, the :func:`~freehorizon.reproduce.stamps.code_stamp` of this code (JSON values)."""
    part = PARTS[name]
    return json.loads(json.dumps({"command": "reproduce", "part": name, "quick": quick, "config": part.config(quick),
                                  "code": code_stamp(part)}))


def _stored(folder: Path) -> tuple[dict | None, bool]:
    """The settings a part folder records and whether it is complete (``result.json``), else those of
    its unfinished run (``.started.json``), else (None, False)."""
    stored = _stored_settings(folder / RESULT)
    return (stored, True) if stored is not None else (_stored_settings(folder / STARTED), False)


def _complete(name: str, folder: Path, quick: bool) -> tuple[PartResult | None, str]:
    """A part folder complete with this mode's settings and this code, replayed (rows from its stored
    steps), else None; with why it is stale ("" when it is not)."""
    settings = part_settings(name, quick)
    stored, complete = _stored(folder)
    action = plan(name, stored, settings, complete=complete)
    if action is Action.STALE:
        return None, _stale_why(stored, settings)
    if action is not Action.REPLAY:
        return None, ""
    return _replay(name, folder, quick, settings["code"]), ""


def _replay(name: str, folder: Path, quick: bool, code: dict) -> PartResult:
    return dataclasses.replace(replay(PARTS[name], quick, folder), code=code)


def _stale_why(stored: dict, settings: dict) -> str:
    return (f"computed by other code ({stamp_text(stored.get('code'))}; this is "
            f"{stamp_text(settings['code'])})")


def _touch(folder: Path, settings: dict) -> None:
    """Stamp a complete part folder's ``result.json`` with this code's settings (written atomically)."""
    payload = json.loads((folder / RESULT).read_text())
    payload["settings"] = settings
    ResultsFolder(folder, settings).write_text(RESULT, json.dumps(payload, indent=2))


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
                             + ", ".join(PARTS) + " (default: all)."),
    out: Path = typer.Option(None, "--out", help="Report folder (default results/reproduce, or "
                             "results/reproduce-quick with --quick): report.md, report.html, one folder per part."),
    force: bool = typer.Option(False, "--force", help="Redo the selected parts whose folders hold other settings."),
    redo: str = typer.Option(None, "--redo", help="Recompute afresh: 'stale' (the selected parts computed by "
                             "other code), 'all', or comma-separated parts."),
    touch: str = typer.Option(None, "--touch", help="Keep stored results as this code's without computing: "
                              "'stale', 'all', or comma-separated parts (for a change that cannot affect them)."),
) -> None:
    """Every experiment of the paper and of this project; one report (paper's number, ours, ratio, verdict)."""
    t0 = time.perf_counter()
    names = parse_only(only)
    redo_which, touch_which = parse_which(redo, "--redo", names), parse_which(touch, "--touch", names)
    root = Path(out) if out is not None else DEFAULT_OUT[quick]
    _check_root(root)
    parts = PARTS
    actions, settings, missing, stale, restamp = {}, {}, {}, {}, set()
    for name in names:  # every check before any work
        if parts[name].missing():
            missing[name] = parts[name].missing()
            continue
        settings[name] = part_settings(name, quick)
        stored, complete = _stored(root / name)
        try:
            actions[name] = plan(name, stored, settings[name], complete=complete,
                                                  redo=redo_which, touch=touch_which)
        except ValueError as exc:
            raise ValueError(f"`--redo` and `--touch` both select part {name!r}; pass it to one of them") from exc
        if actions[name] is Action.TOUCH and complete:
            actions[name] = Action.REPLAY
            restamp.add(name)
        if actions[name] is Action.STALE:
            stale[name] = _stale_why(stored, settings[name])
    if stale:
        raise ValueError("`--redo`: " + "; ".join(f"{name} is {why}" for name, why in stale.items())
                         + f". Pass `--redo stale` to recompute {'it' if len(stale) == 1 else 'them'}, or "
                         "`--touch stale` to keep the stored results as this code's.")
    todo, done = {}, {}
    for name, action in actions.items():
        if name in restamp:
            _touch(root / name, settings[name])
            typer.echo(f"{name}: stored results in {root / name} stamped with this code (--touch)")
        if action is Action.REPLAY:
            done[name] = _replay(name, root / name, quick, settings[name]["code"])
            continue
        todo[name] = open_results(root / name, settings[name], force=force or action is Action.REDO,
                                  checkpoints=(STEPS, CHECKPOINT),
                                  may_differ=("code",) if action is Action.TOUCH else ())
    for name in done:
        typer.echo(f"{name}: complete in {root / name}, skipped")
    with rich_progress() as progress:
        for name, folder in todo.items():
            result = dataclasses.replace(parts[name].run(quick, folder, progress), code=settings[name]["code"])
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
        stored, stale_why = (None, "") if why else _complete(name, root / name, quick)
        if stored is not None:
            results.append(stored)
            continue
        run = " ".join(["freehorizon reproduce", *mode, "--only", name, "--out", str(root)])
        if stale_why:
            why = f"stale: {stale_why}; `{run} --redo {name}` recomputes it, `--touch {name}` keeps its stored results"
        why = why or f"not run yet: `{run}`"
        results.append(PartResult(name, part.title, quick, (), (), (), 0.0, skipped=why))
    command = " ".join(["freehorizon reproduce", *mode, "--out", str(root)])
    invocation = " ".join(["freehorizon reproduce", *mode, *(["--only", ",".join(names)] if only is not None else []),
                           "--out", str(root)])
    wall = time.perf_counter() - t0
    writer = ResultsFolder(root, {})
    for name, text in (("report.md", report_markdown), ("report.html", report_html)):
        writer.write_text(name, text(results, root, quick=quick, command=command, invocation=invocation,
                                     wall_seconds=wall))
    typer.echo(f"wrote {root / 'report.md'} and {root / 'report.html'} ({wall:.0f} s)")
