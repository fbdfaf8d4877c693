"""A part of the report and the steps it runs in its results folder.

A :class:`Part` is a value: ``Part(name, title, run, config, missing, code)`` with ``run(quick,
out, progress) -> PartResult``. ``out`` is the part's results folder (a
:class:`freehorizon.commands._common.ResultsFolder`: ``path``, ``write_text``, ``staged``);
``config(quick)`` is the part's settings (the experiments' arguments), recorded in its folder so a
folder of other settings is refused. A part is a sequence of *steps* (:class:`Steps`), each one
library call: a step's figures are renamed into ``out`` and its JSON data is written last to
``out/steps/<step>.json``, which marks it done, so a killed part resumes at its first unfinished
step (and inside a step from the experiment's own checkpoints, ``out/checkpoint/``). A complete
part is replayed (:func:`replay`): its rows are derived again from the stored step data, with the
references as they are now, and nothing is computed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any, Callable

from freehorizon.progress import Progress, ProgressEvent, report
from freehorizon.reproduce.verdicts import QUICK_NEW, Row, counts
from freehorizon.report.serialize import to_jsonable

STEPS = "steps"  # out/steps/<step>.json: the step's data, written last
CHECKPOINT = "checkpoint"  # out/checkpoint/<step>/: the experiment's own per-horizon checkpoints


@dataclasses.dataclass(frozen=True)
class PartResult:
    """What one part produced: its rows, figures (paths relative to the report's folder) and notes.

    seconds: the compute time of its steps (summed over the runs that computed them, so a resumed
    part counts each step once); skipped: why the part did not run ("" when it ran); config: the
    settings it ran with (:attr:`Part.config`); code: the
    :func:`~freehorizon.reproduce.stamps.code_stamp` of its stored results.
    """

    name: str
    title: str
    quick: bool
    rows: tuple[Row, ...]
    figures: tuple[str, ...]
    notes: tuple[str, ...]
    seconds: float
    skipped: str = ""
    config: dict = dataclasses.field(default_factory=dict)
    code: dict = dataclasses.field(default_factory=dict)

    def counts(self) -> dict[str, int]:
        """Rows per family and verdict (:func:`freehorizon.reproduce.verdicts.counts`)."""
        return counts(self.rows)

    def summary(self) -> str:
        """One line: the part, its verdict counts per family and its seconds (or why it was skipped)."""
        if self.skipped:
            return f"{self.name}: skipped ({self.skipped})"
        c = self.counts()
        return (f"{self.name}: {len(self.rows)} rows; the paper: {c['paper reproduced']} reproduced, "
                f"{c['paper differs']} differ; published numbers: {c['published reproduced']} reproduced, "
                f"{c['published differs']} differ; {c['new']} new ({self.seconds:.1f} s)")


@dataclasses.dataclass(frozen=True)
class Part:
    """One experiment of the report.

    name: the ``--only`` name. title: the report's section title. run(quick, out, progress):
    computes the part into the results folder ``out`` and returns its :class:`PartResult`.
    config(quick): the settings it runs with (a JSON dict). missing(): why the part cannot run
    here (a missing optional dependency, with the install command), "" when it can. code: the
    functions (and module names) its steps call besides ``run`` and the modules that imports,
    for :func:`~freehorizon.reproduce.stamps.code_stamp` (a helper such as
    :func:`freehorizon.reproduce.mujoco.sweep_step`).
    """

    name: str
    title: str
    run: Callable[[bool, Any, Progress | None], PartResult]
    config: Callable[[bool], dict]
    missing: Callable[[], str] = lambda: ""
    code: tuple = ()


class Steps:
    """The steps of one part run: ``steps(name, compute)`` runs ``compute`` once per results folder.

    ``compute(staging, progress) -> (data, figures)``: ``data`` is the step's JSON data,
    ``figures`` the PNG files it wrote in the ``staging`` folder (renamed into the part's folder
    as ``<step>_<file>``). A step whose ``steps/<name>.json`` exists is not run again: its data is
    read back. Progress: one bar per part (stage = the part's name), advanced once per step; the
    experiments' own events show in its info column.
    """

    def __init__(self, name: str, out, total: int, progress: Progress | None):
        self.name, self.out, self.total, self.progress = name, out, total, progress
        self.done = 0
        self.seconds = 0.0
        self.figures: list[str] = []

    def _event(self, info: str) -> None:
        report(self.progress, self.name, self.done, self.total, info)

    def _inner(self, step: str) -> Progress:
        def forward(event: ProgressEvent) -> None:
            of = "" if event.total is None else f"/{event.total}"
            self._event(f"{step}: {event.stage} {event.done}{of} {event.info}".strip())

        return forward

    def __call__(self, step: str, compute: Callable[[Path, Progress], tuple[dict, list]]) -> dict:
        marker = self.out.path / STEPS / f"{step}.json"
        if marker.exists():
            stored = json.loads(marker.read_text())
        else:
            self._event(f"{step}: starting")
            t0 = time.perf_counter()
            with self.out.staged() as staging:
                data, figures = compute(staging, self._inner(step))
                names = []
                for fig in figures:
                    fig = Path(fig)
                    os.replace(fig, staging / f"{step}_{fig.name}")
                    names.append(f"{step}_{fig.name}")
            (self.out.path / STEPS).mkdir(exist_ok=True)
            stored = {"data": to_jsonable(data), "figures": names, "seconds": time.perf_counter() - t0}
            self.out.write_text(f"{STEPS}/{step}.json", json.dumps(stored, indent=1))
        self.done += 1
        self.seconds += stored["seconds"]
        self.figures += [f"{self.out.path.name}/{n}" for n in stored["figures"]]
        self._event(f"{step}: done")
        return stored["data"]

    def result(self, title: str, quick: bool, rows, notes=(), *, config: dict) -> PartResult:
        """The part's result; in a quick run a new row says that its settings are not comparable."""
        if quick:
            rows = [dataclasses.replace(r, why=QUICK_NEW) if r.verdict == "new" else r for r in rows]
        return PartResult(self.name, title, quick, tuple(rows), tuple(self.figures), tuple(notes), self.seconds,
                          config=to_jsonable(config))


class _Stored:
    """A complete part folder, read only: :class:`Steps` reads its steps back; computing one is an error."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def staged(self):
        raise RuntimeError(f"{self.path} is marked complete but misses a step's data; remove its result.json "
                           "and rerun: the part resumes at that step")

    write_text = staged


def replay(part: Part, quick: bool, path: Path) -> PartResult:
    """The PartResult of a complete part folder, its rows derived again from the stored step data
    with the current references (:mod:`freehorizon.reproduce.references`): no experiment runs."""
    return part.run(quick, _Stored(path), None)
