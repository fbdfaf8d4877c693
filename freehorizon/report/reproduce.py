"""Every experiment as a part of one report: the paper's number, ours, their ratio and a verdict.

A :class:`Part` is a value: ``Part(name, title, run, config, missing)`` with ``run(quick, out,
progress) -> PartResult``. ``out`` is the part's results folder (a
:class:`freehorizon.commands._common.ResultsFolder`: ``path``, ``write_text``, ``staged``);
``config(quick)`` is the part's settings (the experiments' arguments), recorded in its folder so a
folder of other settings is refused. A part is a sequence of *steps* (:class:`Steps`), each one
library call: a step's figures are renamed into ``out`` and its JSON data is written last to
``out/steps/<step>.json``, which marks it done, so a killed part resumes at its first unfinished
step (and inside a step from the experiment's own checkpoints, ``out/checkpoint/``). A complete
part is replayed (:func:`replay`): its rows are derived again from the stored step data, with the
references as they are now, and nothing is computed.

Every compared number is a :class:`Row`: ``quantity`` names it (the keys of
:mod:`freehorizon.report.paper`, settings that change its meaning in the name, e.g. ``J(200)``),
``ours`` is this run's value, and each :class:`~freehorizon.report.paper.Reference` it has (the
paper's, then this project's documented one) gives one row with

    ratio   = ours / reference                   (None for a yes/no claim)
    verdict = "reproduced"  the reference's rule holds (paper.py: |ratio - 1| <= tol, ratio > 1 + tol, ...)
              "differs"     it does not; ``why`` is the documented reason, or says there is none
              "new"         no reference exists: a measurement of this run

:func:`report_markdown` and :func:`report_html` turn the parts' results into ``report.md``
(figures linked) and ``report.html`` (figures embedded as base64 PNG, the one file to share).

**A stored part is replayed only for the code that computed it.** Its folder records
:func:`code_stamp`: the freehorizon version and ``code``, the
:func:`~freehorizon.fingerprint.code_fingerprint` of the part's ``run`` function, :class:`Steps`,
:mod:`freehorizon.report.serialize` and ``Part.code``, with every freehorizon module they import,
transitively (the experiment, its plots, the system, the solver, ``freehorizon/__init__``). A
part whose settings match but whose stamp differs, or that has none ("unknown code"), is *stale*
(:func:`plan`): never replayed, and never resumed from its steps, unless asked. With ``redo``
(``"stale"``, ``"all"`` or part names) it is computed afresh, its steps and checkpoints removed;
with ``touch`` its stored results are stamped with this code and replayed (for a change known not
to touch them); otherwise the run is refused before any work, naming both. Per part, not per
package: a fix in the MuJoCo backend leaves the car's parts current, a fix in the iLQR solver
makes every part stale. Docstrings, comments and formatting do not count.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime
import enum
import html
import importlib
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from freehorizon.fingerprint import code_fingerprint, code_modules
from freehorizon.progress import Progress, ProgressEvent, report
from freehorizon.report.paper import Reference, references
from freehorizon.report.serialize import to_jsonable

STEPS = "steps"  # out/steps/<step>.json: the step's data, written last
CHECKPOINT = "checkpoint"  # out/checkpoint/<step>/: the experiment's own per-horizon checkpoints
VERDICTS = ("reproduced", "differs", "new")


# ----------------------------------------------------------------------------- rows and verdicts


@dataclasses.dataclass(frozen=True)
class Row:
    """One compared number: ``ours`` against ``reference`` (None for a new measurement).

    source: where the reference comes from; rule: the verdict rule as text; ratio: ours / reference
    (None for yes/no claims, a missing value or no reference); verdict: one of :data:`VERDICTS`;
    why: the rule that held, or the documented reason for a difference.
    """

    quantity: str
    ours: Any
    reference: Any
    source: str
    rule: str
    ratio: float | None
    verdict: str
    why: str


def _rule(ref: Reference) -> str:
    if ref.kind == "same" or (ref.kind == "equal" and ref.tol == 0):
        return "ours = reference"
    if ref.kind == "equal":
        return f"|ours / reference - 1| <= {ref.tol:g}"
    if ref.kind == "above":
        return f"ours / reference > {1 + ref.tol:g}"
    return f"ours / reference < {1 - ref.tol:g}"


def _holds(ref: Reference, ours, ratio: float | None) -> bool:
    if ref.kind == "same":
        return ours == ref.value
    if ratio is None or not math.isfinite(ratio):
        return False
    if ref.kind == "equal":
        return abs(ratio - 1.0) <= ref.tol
    return ratio > 1.0 + ref.tol if ref.kind == "above" else ratio < 1.0 - ref.tol


def compare(quantity: str, ours) -> tuple[Row, ...]:
    """The rows of ``quantity``: one per reference it has (paper first), or one "new" row (module docstring).

    ``ours`` None means the run did not produce the value (e.g. Omega_M not reached by T_max).
    """
    ours = to_jsonable(ours)
    refs = references(quantity)
    if not refs:
        return (Row(quantity, ours, None, "", "", None, "new",
                    "no published or documented value: measured by this run"),)
    rows = []
    for ref in refs:
        ratio = None
        if ref.kind != "same" and isinstance(ours, (int, float)) and not isinstance(ours, bool):
            ratio = float(ours) / float(ref.value)
        rule = _rule(ref)
        if _holds(ref, ours, ratio):
            verdict, why = "reproduced", f"{rule} ({ref.why_tol})"
        else:
            missing = "ours: not obtained by this run; " if ours is None else ""
            verdict = "differs"
            why = missing + (f"known: {ref.known}" if ref.known else f"no documented reason ({rule} fails)")
        rows.append(Row(quantity, ours, to_jsonable(ref.value), ref.source, rule, ratio, verdict, why))
    return tuple(rows)


# ----------------------------------------------------------------------------- parts


@dataclasses.dataclass(frozen=True)
class PartResult:
    """What one part produced: its rows, figures (paths relative to the report's folder) and notes.

    seconds: the compute time of its steps (summed over the runs that computed them, so a resumed
    part counts each step once); skipped: why the part did not run ("" when it ran); config: the
    settings it ran with (:attr:`Part.config`); code: the :func:`code_stamp` of its stored results.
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
        return {v: sum(r.verdict == v for r in self.rows) for v in VERDICTS}

    def summary(self) -> str:
        """One line: the part, its verdict counts and its seconds (or why it was skipped)."""
        if self.skipped:
            return f"{self.name}: skipped ({self.skipped})"
        c = self.counts()
        return (f"{self.name}: {len(self.rows)} rows, {c['reproduced']} reproduced, {c['differs']} differ, "
                f"{c['new']} new ({self.seconds:.1f} s)")


@dataclasses.dataclass(frozen=True)
class Part:
    """One experiment of the report.

    name: the ``--only`` name. title: the report's section title. run(quick, out, progress):
    computes the part into the results folder ``out`` and returns its :class:`PartResult`.
    config(quick): the settings it runs with (a JSON dict). missing(): why the part cannot run
    here (a missing optional dependency, with the install command), "" when it can. code: the
    functions (and module names) its steps call besides ``run`` and the modules that imports,
    for :func:`code_stamp` (a helper of this module such as ``_sweep_step``).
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
    with the current references (:mod:`freehorizon.report.paper`): no experiment runs."""
    return part.run(quick, _Stored(path), None)


# ----------------------------------------------------------------------------- the code a part ran with


_STAMPS: dict[str, dict] = {}  # part name -> its code_stamp, computed once per process


def code_stamp(part: Part) -> dict:
    """The code a part's stored results come from: ``{"freehorizon": version, "code": sha256 hex}``
    (module docstring: what ``code`` covers). The same in every process for the same source.

    Computed once per process, at the first call (a run stamps every part it selects before it
    computes anything), and every module it hashes is imported then: a source file edited while
    a long run goes on neither changes the stamp nor the code the run executes.
    """
    if part.name not in _STAMPS:
        import freehorizon

        code = (part.run, Steps, "freehorizon.report.serialize", *part.code)
        for name in code_modules(*code):
            importlib.import_module(name)
        _STAMPS[part.name] = {"freehorizon": freehorizon.__version__, "code": code_fingerprint(*code)}
    return dict(_STAMPS[part.name])


def stamp_text(stamp: dict | None) -> str:
    """``"freehorizon 0.1.0, code 8d971f5a4b35"`` (12 hex digits), or ``"no code recorded"``."""
    if not isinstance(stamp, dict) or "code" not in stamp:
        return "no code recorded"
    return f"freehorizon {stamp.get('freehorizon')}, code {str(stamp['code'])[:12]}"


class Action(enum.Enum):
    """What a run does with one part's folder (:func:`plan`)."""

    COMPUTE = "compute"  # a new folder, an unfinished run of this code (resumed), or other settings
    REPLAY = "replay"  # complete with these settings and this code: rows from the stored steps
    REDO = "redo"  # asked by `redo`: computed afresh, its stored steps and checkpoints removed
    TOUCH = "touch"  # stale, kept by `touch`: stamped with this code, then replayed (or resumed)
    STALE = "stale"  # stale and not asked about: the run is refused; `redo` recomputes, `touch` keeps


REDO_WORDS = ("stale", "all")


def _selects(selection: str | Sequence[str], name: str, stale: bool) -> bool:
    return selection == "all" or (selection == "stale" and stale) or (
        not isinstance(selection, str) and name in selection)


def _check_selection(selection, argument: str) -> None:
    if isinstance(selection, str):
        if selection not in REDO_WORDS:
            raise ValueError(f"`{argument}` must be 'stale', 'all' or part names from {', '.join(PARTS)}; "
                             f"got {selection!r}")
        return
    unknown = [v for v in selection if v not in PARTS]
    if unknown:
        raise ValueError(f"`{argument}` must be 'stale', 'all' or part names from {', '.join(PARTS)}; "
                         f"got {', '.join(map(repr, unknown))}")


def plan(name: str, stored: dict | None, settings: dict, *, complete: bool,
         redo: str | Sequence[str] = (), touch: str | Sequence[str] = ()) -> Action:
    """What to do with part ``name``'s folder (module docstring: a stale part is never replayed unasked).

    stored: the settings its folder records (``result.json``'s when ``complete``, else the
    unfinished run's; None: no run there), with the ``"code"`` :func:`code_stamp`; settings: this
    run's, with this code's stamp. The part is *stale* when the two agree but for ``"code"``.
    redo / touch: ``"stale"``, ``"all"`` or part names; one part selected by both is a ValueError.
    """
    _check_selection(redo, "redo")
    _check_selection(touch, "touch")
    same_settings = stored is not None and (
        {k: v for k, v in stored.items() if k != "code"} == {k: v for k, v in settings.items() if k != "code"})
    stale = same_settings and stored.get("code") != settings.get("code")
    if _selects(redo, name, stale) and _selects(touch, name, stale):
        raise ValueError(f"`redo` and `touch` both select part {name!r}: recompute it or keep it, not both")
    if _selects(redo, name, stale):
        return Action.REDO
    if not stale:
        return Action.REPLAY if same_settings and complete else Action.COMPUTE
    return Action.TOUCH if _selects(touch, name, stale) else Action.STALE


def _rows(*pairs) -> list[Row]:
    """compare() over (quantity, ours) pairs, flattened."""
    return [row for quantity, ours in pairs for row in compare(quantity, ours)]


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


# ----------------------------------------------------------------------------- car (Table I, Fig. 2)


def _car_config(quick: bool) -> dict:
    if quick:
        return {"cases": [2], "T_max": 40, "grid_step": 10, "reference_T": 200}
    return {"cases": [1, 2], "T_max": 150, "grid_step": 10, "reference_T": 500}  # the grid sweep runs to T_max


def _run_car(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import car as car_experiment
    from freehorizon.report.plots import car as car_plots

    cfg = _car_config(quick)
    steps = Steps("car", out, len(cfg["cases"]), progress)
    rows = []
    for case in cfg["cases"]:
        def compute(staging, inner, case=case):
            exp = car_experiment.run(case, T_max=cfg["T_max"], grid_step=cfg["grid_step"], grid_to=cfg["T_max"],
                                     reference_T=cfg["reference_T"],
                                     checkpoint_dir=out.path / CHECKPOINT / f"case{case}", progress=inner)
            figures = car_plots.save_figures(exp, staging)
            d = exp.as_dict()
            last = exp.grid.table[-1]
            return ({k: d[k] for k in ("T_star", "T_star_grid", "J_M", "phi_T_star", "J_reference", "reference_T",
                                        "T_max", "status", "check", "seconds")}
                    | {"T_last": last.T, "J_T_last": last.J_T}), figures

        d = steps(f"case{case}", compute)
        rows += _rows(
            (f"car case {case}: T* (10-step grid)", d["T_star_grid"]),
            (f"car case {case}: T* (1-step)", d["T_star"]),
            (f"car case {case}: J^M", d["J_M"]),
            (f"car case {case}: J reference (T = {d['reference_T']}, phi = 0)", d["J_reference"]),
            (f"car case {case}: J_T at T = {d['T_last']} / reference", _ratio(d["J_T_last"], d["J_reference"])),
        )
    return steps.result("The car: T*, J^M and the reference (paper Table I, Fig. 2 a-d)", quick, rows, config=cfg)


# ----------------------------------------------------------------------------- MPC (Table II, Fig. 4)


def _mpc_config(quick: bool) -> dict:
    if quick:
        return {"cases": [2], "steps": 60, "horizons": [20], "T_max_exact": 45, "reference_T": 200,
                "terminal_mpc": None}
    return {"cases": [1, 2], "steps": 200, "horizons": [20, 40, 80], "T_max_exact": 150, "reference_T": 500,
            "terminal_mpc": 20}


def _run_mpc(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import mpc as mpc_experiment
    from freehorizon.report.plots import mpc as mpc_plots

    cfg = _mpc_config(quick)
    steps = Steps("mpc", out, len(cfg["cases"]), progress)
    rows = []
    for case in cfg["cases"]:
        def compute(staging, inner, case=case):
            res = mpc_experiment.table2(case, steps=cfg["steps"], horizons=tuple(cfg["horizons"]),
                                        T_max_exact=cfg["T_max_exact"], reference_T=cfg["reference_T"],
                                        terminal_mpc=cfg["terminal_mpc"], progress=inner)
            return res.as_dict() | {"table": mpc_experiment.table2_markdown(res)}, \
                mpc_plots.save_table2_figures(res, staging)

        d = steps(f"case{case}", compute)
        ref, n = d["reference_cost"], cfg["steps"]
        for r in d["rows"]:
            rows += _rows((f"mpc case {case}: {r['name']} transfer time (10-step grid)", r["entry_grid"]))
        for r in d["rows"]:
            rows += _rows((f"mpc case {case}: {r['name']} J({n})", r["cost_final"]),
                          (f"mpc case {case}: {r['name']} J({n}) / reference", _ratio(r["cost_final"], ref)))
    notes = ("Transfer time: the first T on the 10-step grid with phi(x_T) <= M, as the paper reports it. "
             "J(T) = sum_{k<T} c + phi(x_T) of the closed-loop run; 'ours' brakes to a stop after T* "
             "(docs/mpc.md: the brake costs 50 v(T*)^2).",)
    return steps.result("Free final time vs MPC-N on the car (paper Table II, Fig. 4)", quick, rows, notes, config=cfg)


# ----------------------------------------------------------------------------- disturbance (this project)


def _disturbance_config(quick: bool) -> dict:
    if quick:
        return {"case": 2, "runs": [[0.001]], "trials": 2, "steps": 60, "horizons": [20], "seed": 0}
    # The documented table came from two runs: levels (1e-3, 3e-3), and 3e-4 alone (its own level index 0).
    return {"case": 1, "runs": [[0.001, 0.003], [0.0003]], "trials": 20, "steps": 200, "horizons": [20, 40, 80],
            "seed": 0}


def _run_disturbance(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import disturbance as disturbance_experiment
    from freehorizon.report.plots import mpc as mpc_plots

    cfg = _disturbance_config(quick)
    steps = Steps("disturbance", out, len(cfg["runs"]), progress)
    rows = []
    for levels in cfg["runs"]:
        def compute(staging, inner, levels=levels):
            res = disturbance_experiment.disturbance(cfg["case"], levels=tuple(levels), trials=cfg["trials"],
                                                     seed=cfg["seed"], steps=cfg["steps"],
                                                     horizons=tuple(cfg["horizons"]), progress=inner)
            mpc_plots.plot_disturbance(res, staging / "disturbance.png")
            return res.as_dict() | {"table": disturbance_experiment.disturbance_markdown(res)}, \
                [staging / "disturbance.png"]

        d = steps("levels-" + "-".join(f"{v:g}" for v in levels), compute)
        where = f"disturbance case {cfg['case']} ({cfg['trials']} trials, {cfg['steps']} steps)"
        for r in d["rows"]:
            rows += _rows((f"{where} level {r['level']:g}: {r['policy']} J mean", r["cost_mean"]),
                          (f"{where} level {r['level']:g}: {r['policy']} trials reaching Omega_M", r["reached"]))
    notes = ("Not in the paper: seeded process noise on the plant (docs/mpc.md, disturbance experiment); "
             "the same draws for every policy in a trial.",)
    return steps.result("The car under process noise: ours vs MPC-N (this project)", quick, rows, notes, config=cfg)


# ----------------------------------------------------------------------------- theory (Remark 1, Theorem 1, Sec. IV)


def _theory_config(quick: bool) -> dict:
    if quick:
        return {"systems": ["pendulum"], "Ts": [5, 10, 15], "T_ref": 150, "m_cases": [2], "Ms": [0.3, 0.1],
                "m_T_max": 40, "m_T_ref": 200, "betas": [1.0, 0.95], "n_grid": 3, "discount_T_max": 40}
    from freehorizon.experiments.theory import DEFAULT_BETAS, DEFAULT_MS

    return {"systems": ["pendulum", "pendulum-75deg", "cartpole"], "Ts": [5, 10, 15, 20, 25, 30, 40, 50, 60, 80, 100,
                                                                           150],
            "T_ref": 150, "m_cases": [1, 2], "Ms": list(DEFAULT_MS), "m_T_max": 150, "m_T_ref": 500,
            "betas": list(DEFAULT_BETAS), "n_grid": 5, "discount_T_max": 120}


def _run_theory(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import theory as theory_experiment
    from freehorizon.report.plots import theory as theory_plots

    cfg = _theory_config(quick)
    steps = Steps("theory", out, len(cfg["systems"]) + 2, progress)
    rows = []
    for name in cfg["systems"]:
        def sweep(staging, inner, name=name):
            sw = theory_experiment.system_sweep(name, Ts=tuple(cfg["Ts"]), T_ref=cfg["T_ref"], progress=inner)
            theory_plots.plot_lqr_sweep([sw], staging / "sweep.png")
            return sw, [staging / "sweep.png"]

        d = steps(f"sweep-{name}", sweep)
        rows += _rows((f"{name}: swing-up cost (T = {d['T_ref']}, phi = 0)", d["J_ref"]),
                      (f"{name}: shortest T within {d['match_rtol']:g} of the reference (T = {d['T_ref']})",
                       d["T_short"]))

    def m_convergence(staging, inner):
        res = theory_experiment.m_convergence_experiment(tuple(cfg["m_cases"]), Ms=tuple(cfg["Ms"]),
                                                         T_max=cfg["m_T_max"], T_ref=cfg["m_T_ref"], progress=inner)
        theory_plots.plot_m_convergence(res.cases, staging / "m_convergence.png")
        return res, [staging / "m_convergence.png"]

    d = steps("m-convergence", m_convergence)
    for case, r in d["cases"].items():
        for M, T_star, J_M in zip(r["M"], r["T_star"], r["J_M"]):
            if M == 0.1:
                rows += _rows((f"theory case {case}: T* at M = 0.1 (cold rule)", T_star),
                              (f"theory case {case}: J^M at M = 0.1 (cold rule)", J_M))
        rows += _rows((f"theory case {case}: J^M at M = {r['M'][-1]:g} / J* (T = {r['T_ref']})",
                       _ratio(r["J_M"][-1], r["J_ref"])))

    def discount(staging, inner):
        res = theory_experiment.discount_experiment(tuple(cfg["betas"]), n_grid=cfg["n_grid"],
                                                    T_max=cfg["discount_T_max"], progress=inner)
        theory_plots.plot_discount(res, staging / "discount.png")
        return res, [staging / "discount.png"]

    d = steps("discount", discount)
    where = f"discount {cfg['n_grid']}x{cfg['n_grid']} starts, T_max = {d['T_max']}"
    reached = {float(b): n for b, n in d["reached"].items()}
    rows += _rows(*((f"{where}, beta = {b:g}: starts reaching Omega_M", reached[b]) for b in sorted(reached,
                                                                                                  reverse=True)))
    rows += _rows(("discount: starts reaching Omega_M at the smallest beta / at beta = 1",
                   _ratio(reached[min(reached)], reached.get(1.0))))
    notes = ("Pendulum and cart-pole: phi = the LQR cost-to-go; total = transfer + the LQR tail (docs/theory.md). "
             "M -> 0 and the car's T* here use the cold rule (every horizon from zero controls).",)
    return steps.result("The theory: LQR-terminal sweeps, M -> 0 (Theorem 1), the discount (Sec. IV)", quick,
                        rows, notes, config=cfg)


# ----------------------------------------------------------------------------- actuator limits (this project)


def _limits_config(quick: bool) -> dict:
    if quick:
        return {"runs": [[2, "steer", [0.0001]]], "T_max": 40}
    from freehorizon.experiments.limits import DEFAULT_LIMITS

    return {"runs": [[1, "steer", list(DEFAULT_LIMITS["steer"])], [1, "accel", list(DEFAULT_LIMITS["accel"])]],
            "T_max": 300}


def _run_limits(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.experiments import limits as limits_experiment
    from freehorizon.report.plots import limits as limits_plots

    cfg = _limits_config(quick)
    steps = Steps("limits", out, len(cfg["runs"]), progress)
    rows = []
    for case, input_name, limits in cfg["runs"]:
        def compute(staging, inner, case=case, input_name=input_name, limits=limits):
            exp = limits_experiment.run(case, input=input_name, limits=tuple(limits), T_max=cfg["T_max"],
                                        progress=inner)
            return exp.as_dict() | {"table": limits_experiment.table_markdown(exp)}, \
                limits_plots.save_figures(exp, staging)

        d = steps(f"case{case}-{input_name}", compute)
        for r in d["rows"]:
            bound = "none" if r["limit"] is None else f"{r['limit']:g}"  # inf is written as None
            rows += _rows((f"limits case {case}, |{input_name}| <= {bound}: T*", r["T_star"]),
                          (f"limits case {case}, |{input_name}| <= {bound}: J^M", r["J_M"]))
        rows += _rows((f"limits case {case}, {input_name}: J^M does not fall as the limit tightens", d["monotone"]))
    notes = ("Not in the paper: box limits on one input (control-limited DDP, docs/solver.md). A tighter box cannot "
             "lower the global optimum; the search's local optima need not be ordered.",)
    return steps.result("Actuator limits and the free final time (this project)", quick, rows, notes, config=cfg)


# ----------------------------------------------------------------------------- MuJoCo: fish (Fig. 2 e-h), swimmers


def _missing_mujoco() -> str:
    try:
        import dm_control  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError as exc:
        return f"{exc}; install the MuJoCo extra: pip install \"freehorizon[mujoco]\""
    return ""


def _fish_config(quick: bool) -> dict:
    if quick:
        return {"substeps": 5, "cases": {"1": {"grid_step": 10, "T_max": 20, "max_iter": 2, "exact": False}},
                "no_terminal_cost": None}
    return {"substeps": 5, "cases": {"1": {"grid_step": 25, "T_max": 400, "max_iter": 30, "exact": True},
                                     "2": {"grid_step": 50, "T_max": 1000, "max_iter": 20, "exact": True}},
            "no_terminal_cost": {"T": 400, "max_iter": 60}}


def _sweep_step(system_of, config, out, step: str):
    """A step computing :func:`freehorizon.experiments.mujoco.sweep` (checkpointed) and its figure."""
    def compute(staging, inner):
        from freehorizon.experiments.mujoco import SweepConfig, sweep
        from freehorizon.report.plots.mujoco import plot_sweep

        res = sweep(system_of(), config=SweepConfig(**config), out=out.path / CHECKPOINT / step, progress=inner)
        payload = {k: v for k, v in to_jsonable(res).items() if k not in ("xs", "us")}
        plot_sweep(payload, staging / "sweep.png")
        return payload, [staging / "sweep.png"]

    return compute


def _mujoco_rows(name: str, config: dict, d: dict) -> list[Row]:
    """T* of both passes and J^M, named with the settings that define them (grid step, iteration budget)."""
    name = f"{name} (grid {config['grid_step']}, {config['max_iter']} iterations)"
    return _rows((f"{name}: T* (grid)", d["T_grid"]), (f"{name}: T* (1-step)", d["T_star"]), (f"{name}: J^M", d["J_M"]))


def _run_fish(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.systems.fish import fish

    cfg = _fish_config(quick)
    steps = Steps("fish", out, len(cfg["cases"]) + (cfg["no_terminal_cost"] is not None), progress)
    rows = []
    for case, config in cfg["cases"].items():
        d = steps(f"case{case}", _sweep_step(lambda case=case: fish(int(case), substeps=cfg["substeps"]), config, out,
                                             f"case{case}"))
        rows += _mujoco_rows(f"fish case {case}", config, d)
    if cfg["no_terminal_cost"] is not None:
        from freehorizon.experiments.mujoco import no_terminal_cost

        nt = cfg["no_terminal_cost"]
        d = steps("no-terminal-cost", lambda staging, inner: (
            no_terminal_cost(fish(1, substeps=cfg["substeps"]), nt["T"], max_iter=nt["max_iter"]), []))
        rows += _rows(("fish case 1: iLQR converges without a terminal cost", d["status"] == "CONVERGED"),
                      (f"fish case 1 without phi, T = {d['T']}: ends in Omega_M", d["in_terminal_set"]))
    notes = ("dm_control's fish (5 actuators; the paper says 6), control step 0.02 s, S = 24000 so M = 30 means "
             "the torso within 5 cm; every horizon stops at its iteration budget (docs/mujoco.md).",)
    return steps.result("MuJoCo fish: T* by a grid then a 1-step pass (paper Fig. 2 e-h)", quick, rows, notes,
                        config=cfg)


def _swimmer_config(quick: bool) -> dict:
    if quick:
        return {"links": {"3": {"grid_step": 10, "T_max": 20, "max_iter": 2, "exact": False}}}
    return {"links": {"3": {"grid_step": 100, "T_max": 1500, "max_iter": 30, "exact": False},
                      "6": {"grid_step": 100, "T_max": 3000, "max_iter": 30, "exact": True}}}


def _run_swimmer(quick: bool, out, progress: Progress | None) -> PartResult:
    from freehorizon.systems.swimmer import swimmer

    cfg = _swimmer_config(quick)
    steps = Steps("swimmer", out, len(cfg["links"]), progress)
    rows = []
    for links, config in cfg["links"].items():
        d = steps(f"swimmer{links}", _sweep_step(lambda links=links: swimmer(int(links)), config, out,
                                                 f"swimmer{links}"))
        rows += _mujoco_rows(f"swimmer{links}", config, d)
        rows += _rows((f"swimmer{links} (grid {config['grid_step']}, {config['max_iter']} iterations): reaches "
                       f"Omega_M by T = {config['T_max']}", d["T_grid"] is not None))
    notes = ("dm_control's swimmers, the nose to the XML's target; zero padding of warm starts (the authors' rule), "
             "30 iterations per horizon (docs/mujoco.md).",)
    return steps.result("MuJoCo swimmers, 3 and 6 links (this project)", quick, rows, notes, config=cfg)


# ----------------------------------------------------------------------------- value maps (this project)


def _missing_maps() -> str:
    try:
        from freehorizon.batch import first_hitting_times  # noqa: F401
    except ImportError as exc:
        return f"freehorizon.batch.first_hitting_times is not importable ({exc}); the value maps are not built yet"
    return ""


def _maps_config(quick: bool) -> dict:
    if quick:
        return {"car": {"x_range": [0, 20], "y_range": [-10, 15], "grid": 3, "T_max": 30}}
    # 11 x 11 starts: each start is a search to T_max (the starts that never reach cost the whole sweep)
    return {"car": {"x_range": [0, 20], "y_range": [-10, 15], "grid": 11, "T_max": 150}}


def _run_maps(quick: bool, out, progress: Progress | None) -> PartResult:
    import numpy as np

    from freehorizon.batch import GridSpec, first_hitting_times
    from freehorizon.report.plots import maps as map_plots
    from freehorizon.systems.car import TARGET, car

    cfg = _maps_config(quick)["car"]
    steps = Steps("maps", out, 1, progress)
    n = cfg["grid"]

    def compute(staging, inner):
        spec = GridSpec((0, 1), (np.linspace(*cfg["x_range"], n), np.linspace(*cfg["y_range"], n)),
                        np.array([cfg["x_range"][0], cfg["y_range"][0], 0.0, 0.0]), names=("p_x (m)", "p_y (m)"))
        res = first_hitting_times(car(x0=spec.base), None, cfg["T_max"], grid=spec,
                                  out=out.path / CHECKPOINT / "car", progress=inner)
        figures = map_plots.save_figures(res, staging, label="car", names=spec.names,
                                         target=(float(TARGET[0]), float(TARGET[1])))
        reached = res.reached
        return {"starts": len(res), "counts": res.counts(), "reached": int(reached.sum()),
                "T_star_median": float(np.median(res.T_star[reached])) if reached.any() else None,
                "J_M_median": float(np.median(res.J_M[reached])) if reached.any() else None}, figures

    d = steps("car", compute)
    where = f"map car {n}x{n} starts at rest, heading 0, T_max = {cfg['T_max']}"
    rows = _rows((f"{where}: starts reaching Omega_M (of {d['starts']})", d["reached"]),
                 (f"{where}: median T* of those", d["T_star_median"]),
                 (f"{where}: median J^M of those", d["J_M_median"]))
    return steps.result("Value maps T*(x0), J^M(x0) of the car (this project)", quick, rows, config=cfg)


# ----------------------------------------------------------------------------- the registry


PARTS: dict[str, Part] = {p.name: p for p in (
    Part("car", "The car (paper Table I, Fig. 2 a-d)", _run_car, _car_config),
    Part("mpc", "Free final time vs MPC-N (paper Table II, Fig. 4)", _run_mpc, _mpc_config),
    Part("theory", "The theory (Theorem 1, Sec. IV, the predecessor's LQR systems)", _run_theory, _theory_config),
    Part("fish", "MuJoCo fish (paper Fig. 2 e-h)", _run_fish, _fish_config, _missing_mujoco, code=(_sweep_step,)),
    Part("disturbance", "The car under process noise (this project)", _run_disturbance, _disturbance_config),
    Part("limits", "Actuator limits (this project)", _run_limits, _limits_config),
    Part("swimmer", "MuJoCo swimmers (this project)", _run_swimmer, _swimmer_config, _missing_mujoco,
         code=(_sweep_step,)),
    Part("maps", "Value maps (this project)", _run_maps, _maps_config, _missing_maps),
)}


# ----------------------------------------------------------------------------- the report


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.7g}"
    return str(v)


def _fmt_ratio(r) -> str:
    return "-" if r is None else f"{r:.7g}"


ROW_HEADER = ("quantity", "paper / documented", "source", "ours", "ratio", "verdict", "why")


def _row_cells(r: Row) -> tuple[str, ...]:
    return (r.quantity, _fmt(r.reference), r.source or "-", _fmt(r.ours), _fmt_ratio(r.ratio), r.verdict, r.why)


RULES = (
    "reproduced: the reference's rule holds; for a number, |ours / reference - 1| <= tol, with tol given per number "
    "and its reason (T*, transfer times and counts exact; documented costs to the digits their page prints; curves "
    "the paper draws without digits 0.1 %); for a claim 'costlier than' ours / reference > 1 + tol; for a yes/no "
    "claim, the same answer.",
    "differs: the rule fails; 'why' gives the documented reason (docs/car.md, docs/theory.md, docs/mujoco.md, "
    "docs/parameters.md) or says there is none.",
    "new: no published or documented value exists; the number is a measurement of this run.",
)


def _header(results: list[PartResult], *, quick: bool, command: str, invocation: str, wall_seconds: float) -> dict:
    import freehorizon

    compute = sum(r.seconds for r in results if not r.skipped)
    return {
        "title": "freehorizon: the paper's experiments reproduced" + (" (quick run)" if quick else ""),
        "command": command,
        "invocation": invocation,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
                   f"freehorizon {freehorizon.__version__}",
        "time": f"{compute:.0f} s of compute in the parts (compilation included, summed over resumed runs); "
                f"this invocation {wall_seconds:.0f} s",
        "quick": ("Quick run: small horizons and coarse grids, for checking the report's structure; most numbers "
                  "are not comparable with the paper's.") if quick else "",
    }


def report_markdown(results: list[PartResult], folder: Path, *, quick: bool, command: str, invocation: str,
                    wall_seconds: float) -> str:
    """``report.md``: the header, the verdict rules, a summary table, then one section per part.

    ``command`` completes every part; ``invocation`` is the command that wrote this report.
    Figures are linked relative to ``folder``, the report's own (``report.md`` sits in it).
    """
    h = _header(results, quick=quick, command=command, invocation=invocation, wall_seconds=wall_seconds)
    lines = [f"# {h['title']}", "", f"Command: `{h['command']}` (this report: `{h['invocation']}`)  ",
             f"Run: {h['date']}; {h['machine']}  ", f"Time: {h['time']}", ""]
    if h["quick"]:
        lines += [f"**{h['quick']}**", ""]
    lines += ["Verdicts:", ""] + [f"- {rule}" for rule in RULES] + [""]
    lines += ["| part | rows | reproduced | differs | new | seconds |", "|---|---|---|---|---|---|"]
    for r in results:
        c = r.counts()
        lines.append(f"| [{r.name}](#{r.name}) | {len(r.rows)} | {c['reproduced']} | {c['differs']} | {c['new']} | "
                     + ("skipped: " + r.skipped if r.skipped else f"{r.seconds:.0f}") + " |")
    for r in results:
        lines += ["", f"## {r.name}", "", f"**{r.title}**", ""]
        if r.skipped:
            lines += [f"Skipped: {r.skipped}"]
            continue
        lines += ["| " + " | ".join(ROW_HEADER) + " |", "|" + "---|" * len(ROW_HEADER)]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in _row_cells(row)) + " |" for row in r.rows]
        lines += [""] + [f"{note}" for note in r.notes] + ["", f"Settings: `{json.dumps(r.config)}`  ",
                                                           f"Code: {stamp_text(r.code)}"]
        lines += [""] + [f"![{Path(f).stem}]({f})" for f in r.figures]
    return "\n".join(lines) + "\n"


_CSS = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}table{border-collapse:collapse;"
        "margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;font-size:90%;vertical-align:top}"
        ".reproduced{background:#e6f4e6}.differs{background:#fbe9e0}.new{background:#eef}img{max-width:560px;"
        "margin:4px}")


def report_html(results: list[PartResult], folder: Path, *, quick: bool, command: str, invocation: str,
                wall_seconds: float) -> str:
    """``report.html``: the same content with every figure (read from ``folder``) embedded as a base64 PNG."""
    e = html.escape
    h = _header(results, quick=quick, command=command, invocation=invocation, wall_seconds=wall_seconds)
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(h['title'])}</title>"
           f"<style>{_CSS}</style></head><body>", f"<h1>{e(h['title'])}</h1>",
           f"<p>Command: <code>{e(h['command'])}</code> (this report: <code>{e(h['invocation'])}</code>)<br>"
           f"Run: {e(h['date'])}; {e(h['machine'])}<br>"
           f"Time: {e(h['time'])}</p>"]
    if h["quick"]:
        out.append(f"<p><b>{e(h['quick'])}</b></p>")
    out.append("<p>Verdicts:</p><ul>" + "".join(f"<li>{e(rule)}</li>" for rule in RULES) + "</ul>")
    out.append("<table><tr><th>part</th><th>rows</th><th>reproduced</th><th>differs</th><th>new</th>"
               "<th>seconds</th></tr>")
    for r in results:
        c = r.counts()
        seconds = "skipped: " + r.skipped if r.skipped else f"{r.seconds:.0f}"
        out.append(f"<tr><td><a href='#{e(r.name)}'>{e(r.name)}</a></td><td>{len(r.rows)}</td>"
                   f"<td>{c['reproduced']}</td><td>{c['differs']}</td><td>{c['new']}</td><td>{e(seconds)}</td></tr>")
    out.append("</table>")
    for r in results:
        out.append(f"<section id='{e(r.name)}'><h2>{e(r.name)}</h2><p><b>{e(r.title)}</b></p>")
        if r.skipped:
            out.append(f"<p>Skipped: {e(r.skipped)}</p></section>")
            continue
        out.append("<table><tr>" + "".join(f"<th>{e(c)}</th>" for c in ROW_HEADER) + "</tr>")
        for row in r.rows:
            out.append(f"<tr class='{e(row.verdict)}'>" + "".join(f"<td>{e(c)}</td>" for c in _row_cells(row))
                       + "</tr>")
        out.append("</table>" + "".join(f"<p>{e(note)}</p>" for note in r.notes)
                   + f"<p>Settings: <code>{e(json.dumps(r.config))}</code><br>Code: {e(stamp_text(r.code))}</p>")
        for f in r.figures:
            data = base64.b64encode((folder / f).read_bytes()).decode("ascii")
            out.append(f"<img alt='{e(Path(f).stem)}' src='data:image/png;base64,{data}'>")
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
