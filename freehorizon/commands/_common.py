"""What every command shares: the progress bars, the results writer, list flags.

- :func:`rich_progress` turns :class:`freehorizon.progress.ProgressEvent` s into rich bars on
  stderr, one bar per ``event.stage`` (total and info from the event), so ``--json`` keeps stdout
  to exactly one JSON object; under ``--json`` the bars are transient (erased when done).
- :func:`open_results` checks ``--out`` before any work and returns a :class:`ResultsFolder`;
  then it runs the action the root command left for :func:`before_work` (the compilation
  cache, which imports JAX), so every flag is checked before JAX is imported.
  The rule for a results folder: one process writes it, holding ``.lock`` (its pid inside;
  :class:`freehorizon._files.Lock`) from :func:`open_results` to :meth:`ResultsFolder.finish`;
  a second process on the folder is refused at once with one line naming that pid, and a killed
  holder's lock is taken over. Every file is written through a temporary name in the folder and
  renamed; ``result.json`` (the payload with the command's ``settings`` and its ``files`` list)
  is written last and marks the folder complete; ``.started.json`` (the settings) is written
  first and removed at the end. A folder holding a complete result or an unfinished run of other
  settings is refused (the message names ``--out`` and ``--force``); ``--force`` removes the
  markers and the command's checkpoints first, but never a checkpoint a live process holds. A
  rerun with the same settings is not refused: a complete result stays until the new run
  replaces it (a note on stderr says so; the checkpointed commands replay their stored horizons,
  so it costs little), an unfinished one resumes from its checkpoints. ``finish`` prints the
  payload as one JSON line or the summary.
- :func:`check_arg` raises the ValueError for a bad flag the library does not check (how flags
  combine); :func:`flags_named` turns a library's check of an argument into an error naming the
  flag, so every command checks its flags and its ``--out`` before it computes anything, each
  rule in one place.
- :func:`resumable` wraps a checkpointed run: Ctrl-C is one ``interrupted: ...`` line on stderr
  naming the checkpoint folder and exit code 130 (rerunning the same command resumes).
- :func:`comma_list` parses a comma-separated flag ("20,40,80"); a bad item is a ValueError
  naming the flag, which the command line prints as ``error: <message>`` (exit code 2).
- :func:`parse_x0` parses ``--x0`` ("6,-6,1.05,10"): exactly the state's entries, each finite.
- :data:`Force` and :data:`AsJson` are the ``--force`` and ``--json`` options (Typer ``Annotated``
  aliases) of every command that writes a results folder, so each says the same.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Annotated, Callable, Iterator, Sequence, TypeVar

import typer

from freehorizon import _files as files
from freehorizon.progress import Progress, ProgressEvent

T = TypeVar("T")

RESULT = "result.json"  # written last: the folder is complete
STARTED = ".started.json"  # written first: a run of these settings works here
STAGING_PREFIX = ".staging-"
LOCK = ".lock"  # held by the one process that writes the folder (its pid inside)
OUT = "--out"  # the flag every error about a results folder names
PROBE_NAME_CHARS = 96  # the probe file's name is longer than any file a command writes

# The options of every command that writes a results folder (default False in each signature).
Force = Annotated[bool, typer.Option("--force", help="Replace a results folder of other settings.")]
AsJson = Annotated[bool, typer.Option("--json", help="Print the summary as one JSON object on stdout.")]


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically with the mode open() would give (errors name ``--out``)."""
    files.write(path, data, OUT, mode=FILE_MODE)


def _file_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


FILE_MODE = _file_mode()  # what open() would give a new file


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


class ResultsFolder:
    """A command's ``--out`` folder, checked before any work and completed by ``result.json`` last.

    Made by :func:`open_results`. Every file goes in through a temporary name in the folder and a
    rename (:meth:`write_text`, :meth:`staged`), and :meth:`finish` writes ``result.json`` (the
    payload with the command's ``settings``) last: its presence marks the folder complete.
    """

    def __init__(self, path: Path, settings: dict, lock: files.Lock | None = None):
        self.path = Path(path)
        self.settings = settings
        self.lock = lock  # held from open_results until finish

    def release(self) -> None:
        """Give the folder up without a result (a run stopped early); :meth:`finish` does it too."""
        if self.lock is not None:
            self.lock.release(remove=True)
            _HELD.pop(self.path.resolve(), None)
            self.lock = None

    def write_text(self, name: str, text: str) -> Path:
        """Write ``text`` to ``<folder>/<name>`` atomically; returns the path (for the ``files`` list)."""
        return self.write_bytes(name, text.encode())

    def write_bytes(self, name: str, data: bytes) -> Path:
        """Write ``data`` to ``<folder>/<name>`` atomically; returns the path (for the ``files`` list)."""
        path = self.path / name
        _atomic_write(path, data)
        return path

    @contextlib.contextmanager
    def staged(self) -> Iterator[Path]:
        """A temporary folder inside the results folder for writers that take a folder or a path
        (the plots); on exit, each file in it is renamed into the results folder (a killed run
        leaves only the hidden ``.staging-*`` folder, which the next run removes)."""
        try:
            staging = Path(tempfile.mkdtemp(dir=self.path, prefix=STAGING_PREFIX))
        except OSError as exc:
            raise files.write_error(exc, self.path / STAGING_PREFIX, OUT) from None
        try:
            yield staging
            for item in sorted(staging.iterdir()):
                os.replace(item, self.path / item.name)
        except OSError as exc:  # a figure the disk refused: one line naming the file
            if isinstance(exc, files.WriteError):
                raise
            raise files.write_error(exc, Path(exc.filename or staging), OUT) from None
        finally:
            shutil.rmtree(staging, ignore_errors=True)

    def moved(self, paths: Sequence[str | Path]) -> list[Path]:
        """``paths`` written under :meth:`staged` as the paths they have in the results folder."""
        return [self.path / Path(p).name for p in paths]

    def finish(self, payload: object, files: Sequence[str | Path], json_out: bool, summary: str, *,
               stdout_omits: Sequence[str] = ()) -> dict:
        """Write ``result.json`` (last, atomically) and print the outcome; returns the payload as written.

        ``payload``: the command's result, a result object or a dict (serialized with
        ``to_jsonable``, so it must serialize to a dict); ``settings`` is added. ``files``: the
        other files the command wrote in the folder (``result.json`` is appended). With
        ``json_out`` the payload is printed as one JSON line on stdout (without the keys in
        ``stdout_omits``, e.g. a MuJoCo plan's ``xs``/``us``), else ``summary`` and the folder.
        """
        from freehorizon.report.serialize import to_jsonable  # NumPy: not needed to check a flag

        payload = to_jsonable(payload)
        payload["settings"] = self.settings
        payload["files"] = [str(f) for f in files] + [str(self.path / RESULT)]
        _atomic_write(self.path / RESULT, json.dumps(payload, indent=2).encode())
        _remove(self.path / STARTED)
        self.release()
        if json_out:
            typer.echo(json.dumps({k: v for k, v in payload.items() if k not in stdout_omits}))
        else:
            typer.echo(summary)
            typer.echo(f"wrote {self.path}")
        return payload


# What the root command asks to run once before any work (turning the compilation cache on): it
# runs when a command opens its results folder, after every flag is checked (:func:`before_work`).
_PENDING: dict[str, Callable[[], None] | None] = {"action": None}


def before_work(action: Callable[[], None] | None) -> None:
    """Run ``action`` once, when this command opens its results folder (or calls :func:`start_work`);
    it replaces what an earlier command of the process left pending (None: nothing)."""
    _PENDING["action"] = action


def start_work() -> None:
    """Run the pending :func:`before_work` action, once: the flags are checked, work begins."""
    action, _PENDING["action"] = _PENDING["action"], None
    if action is not None:
        action()


def open_results(out: str | Path, settings: dict, *, force: bool = False, checkpoints: Sequence[str] = (),
                 may_differ: Sequence[str] = ()) -> ResultsFolder:
    """Check ``--out`` before any work and claim it for a run with ``settings``.

    Refused (ValueError naming ``--out``): a path that is a file, that cannot be created or
    written (no permission, a name too long), a folder another live process holds (its pid
    named), or a folder holding a complete result (``result.json``) or an unfinished run
    (``.started.json``) of other settings, unless ``force``: then those markers and the
    ``checkpoints`` subfolders are removed first (refused while a live process holds a lock in
    one). The same settings rerun: a complete result stays until :meth:`ResultsFolder.finish`
    replaces it (a note on stderr), an unfinished run resumes from its ``checkpoints``. The
    folder is held (``.lock``) until ``finish`` or :meth:`ResultsFolder.release`.
    ``may_differ``: settings whose change (or absence on either side) is a rerun of the same
    settings, because the checkpoints handle it (``t_max``: the stored horizons are replayed, the
    sweep extended). ``settings`` must be JSON values (the command's flags).
    """
    path = Path(out)
    settings = json.loads(json.dumps(settings))
    try:
        if path.exists() and not path.is_dir():
            raise ValueError(f"`--out` {path} is a file; pass a folder (new or one this command wrote).")
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix="." + "p" * PROBE_NAME_CHARS, suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"`--out` {path} cannot be written ({exc.strerror or type(exc).__name__}); "
                         "pass a writable folder with a shorter path.") from None
    lock = _lock(path)
    try:
        replace = _check_markers(path, settings, force, may_differ)
        if force:
            for name in checkpoints:
                _remove_unless_held(path / name)
        for stale in path.glob(STAGING_PREFIX + "*"):  # a killed run's: this process holds the folder
            shutil.rmtree(stale, ignore_errors=True)
        if replace:  # a result of other settings: it goes now (one of these settings stays until replaced)
            _remove(path / RESULT)
        _atomic_write(path / STARTED, json.dumps({"settings": settings}).encode())
    except BaseException:
        lock.release(remove=True)
        _HELD.pop(path.resolve(), None)
        raise
    start_work()
    return ResultsFolder(path, settings, lock)


# The folders this process holds: a second open_results in the process (a command run after one
# that stopped without finishing, as in tests) takes the folder over; other processes are refused.
_HELD: dict[Path, files.Lock] = {}


def _lock(path: Path) -> files.Lock:
    held = _HELD.pop(path.resolve(), None)
    if held is not None:
        held.release()
    lock = files.Lock(path / LOCK, OUT, path, writer="command", kind="results folder", unit="checkpoints")
    _HELD[path.resolve()] = lock
    return lock


def _check_markers(path: Path, settings: dict, force: bool, may_differ: Sequence[str]) -> bool:
    """Refuse a folder of other settings unless ``force``; True when its ``result.json`` must go."""
    replace = False
    for marker, what in ((RESULT, "a complete result"), (STARTED, "an unfinished run")):
        stored = _stored_settings(path / marker)
        if stored is None:
            continue
        stored = {**{k: v for k, v in stored.items() if k not in may_differ},
                  **{k: settings[k] for k in may_differ if k in settings}}
        if stored != settings and not force:
            changed = ("settings not recorded: another command or version" if "unreadable" in stored else
                       ", ".join(f"{k}: {stored.get(k, '-')!r} -> {settings.get(k, '-')!r}"
                                 for k in sorted(set(stored) | set(settings)) if stored.get(k) != settings.get(k)))
            raise ValueError(f"`--out` {path} holds {what} of other settings ({changed}); pass another "
                             "`--out`, or `--force` to replace it.")
        if marker == RESULT:
            replace = stored != settings
            if not replace and not force:
                typer.echo(f"note: `--out` {path} holds a complete result of these settings; it is replaced when "
                           "this run completes.", err=True)
    return replace


def _remove_unless_held(folder: Path) -> None:
    """Remove ``folder`` (``--force``), refused while a live process holds a lock file in it."""
    for lock_file in sorted(folder.rglob("*.lock")) if folder.is_dir() else ():
        pid = files.holder(lock_file)
        if pid is not None:
            raise ValueError(f"`--force` would remove {folder}, which process {pid} is writing (it holds "
                             f"{lock_file}); wait for it to finish, or pass another `--out`.")
    shutil.rmtree(folder, ignore_errors=True)


def _stored_settings(marker: Path) -> dict | None:
    """The settings a marker file records; ``{"unreadable": ...}`` when it is not ours or is damaged."""
    if not marker.exists():
        return None
    try:
        settings = json.loads(marker.read_text())["settings"]
        return settings if isinstance(settings, dict) else {"unreadable": str(marker)}
    except (OSError, ValueError, KeyError, TypeError):
        return {"unreadable": str(marker)}


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


INTERRUPTED_EXIT = 130  # the shell's code for a run stopped by SIGINT (Ctrl-C)


@contextlib.contextmanager
def resumable(checkpoint: Path) -> Iterator[None]:
    """Turn Ctrl-C (a KeyboardInterrupt) inside into one line on stderr, saying that the solved
    horizons are kept in ``checkpoint`` and how to resume, and exit code 130."""
    try:
        yield
    except KeyboardInterrupt:
        typer.echo(f"interrupted: the solved horizons are kept in {checkpoint}; rerun the same command to resume.",
                   err=True)
        raise typer.Exit(INTERRUPTED_EXIT) from None


@contextlib.contextmanager
def flags_named(flags: dict[str, str]) -> Iterator[None]:
    """Re-raise a library's ValueError naming the command's flag (``--t-max``) where it names the
    argument (``T_max``): the library checks the arguments, the message points at the flag."""
    try:
        yield
    except ValueError as exc:
        text = str(exc)
        for argument, flag in flags.items():
            text = text.replace(f"`{argument}`", f"`{flag}`")
        raise ValueError(text) from None


def check_arg(ok: bool, flag: str, rule: str, value: object) -> None:
    """Raise ``ValueError("`flag` must rule; got value")`` unless ``ok`` (checks run before any work)."""
    if not ok:
        raise ValueError(f"`{flag}` must {rule}; got {value!r}")


def comma_list(text: str, kind: Callable[[str], T], name: str) -> tuple[T, ...]:
    """``"20,40,80"`` -> ``(20, 40, 80)`` with ``kind`` per item; a bad item is a ValueError naming ``name``."""
    try:
        return tuple(kind(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"`{name}` must be a comma-separated list of {kind.__name__}; got {text!r}") from None



def parse_x0(text: str, names: Sequence[str]) -> tuple[float, ...]:
    """``--x0 "6,-6,1.05,10"`` -> the start, one finite number per state entry ``names``; else a ValueError."""
    rule = f"be {len(names)} finite numbers {','.join(names)} separated by commas"
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"`--x0` must {rule}; got {text!r}") from None
    check_arg(len(values) == len(names), "--x0", f"{rule} ({len(values)} given)", text)
    check_arg(all(math.isfinite(v) for v in values), "--x0", rule, text)
    return values
