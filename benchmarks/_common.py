"""What every benchmark shares: timing, the machine description and appending to RESULTS.md.

Timing rule: ``measure(fn, repeats=R, warmup=W)`` calls ``fn`` once and records that first
call's time as ``first_s`` (for a JAX program this is tracing + compilation + one run, i.e.
the compile time is ``first_s - median_s``), then runs ``W`` more unrecorded warm-up calls,
then ``R`` recorded calls; ``median_s`` is their median. Peers with no compile step (crocoddyl)
report the construction time of their problem as ``setup_s`` instead.

The shared machine is often loaded by other jobs: the description records the load average
before the run, and a benchmark's ratios are only meaningful within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

from freehorizon.report.serialize import to_jsonable

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
ROOT = Path(__file__).resolve().parent.parent


@dataclasses.dataclass(frozen=True)
class Timing:
    """Seconds: ``first_s`` (first call, incl. compilation), ``median_s``/``min_s``/``max_s`` of ``times_s``."""

    first_s: float
    median_s: float
    min_s: float
    max_s: float
    times_s: tuple[float, ...]

    @property
    def compile_s(self) -> float:
        """First call minus a steady call: the tracing and compile time of a JIT program."""
        return max(self.first_s - self.median_s, 0.0)


def measure(fn: Callable[[], object], *, repeats: int, warmup: int = 1) -> tuple[Timing, object]:
    """Time ``fn()``: first call apart, ``warmup`` unrecorded calls, then ``repeats`` recorded.

    Returns the :class:`Timing` and the result of the last call (:func:`measure_interleaved`
    with one callable).
    """
    return measure_interleaved({"fn": fn}, repeats=repeats, warmup=warmup)["fn"]


def measure_interleaved(
    fns: dict[str, Callable[[], object]], *, repeats: int, warmup: int = 1
) -> dict[str, tuple[Timing, object]]:
    """:func:`measure` for several callables at once, their timed calls interleaved (a, b, c, a,
    b, c, ...), so that a change in the machine's load during the run hits all of them alike and
    their ratios stay meaningful. First calls and warm-up calls come before any timed call."""
    if repeats < 1:
        raise ValueError(f"`repeats` must be >= 1; got {repeats}")
    if warmup < 0:
        raise ValueError(f"`warmup` must be >= 0; got {warmup}")
    first, out, times = {}, {}, {name: [] for name in fns}
    for name, fn in fns.items():
        t = time.perf_counter()
        out[name] = fn()
        first[name] = time.perf_counter() - t
    for _ in range(warmup):
        for name, fn in fns.items():
            out[name] = fn()
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            out[name] = fn()
            times[name].append(time.perf_counter() - t)
    return {
        name: (Timing(first[name], statistics.median(ts), min(ts), max(ts), tuple(ts)), out[name])
        for name, ts in times.items()
    }


def _version(module: str) -> str:
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:  # noqa: BLE001 - not installed
        return "not installed"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _git() -> str:
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        return rev + (" (uncommitted changes in tracked files)" if dirty else "")
    except Exception:  # noqa: BLE001
        return "unknown"


def _usable_cores() -> int:
    """Cores this process may run on (its CPU affinity, e.g. 1 under ``taskset -c 0``)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def machine() -> dict:
    """The machine and software of this run, as a flat dict of strings."""
    try:
        load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        load = "unknown"
    import jax

    return {
        "date (UTC)": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "cpu": f"{_cpu_model()}, {os.cpu_count()} logical cores, {_usable_cores()} usable by this process",
        "load average (1, 5, 15 min) before": load,
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "jax": f"{jax.__version__} (backend {jax.default_backend()}, float64)",
        "numpy": _version("numpy"),
        "crocoddyl": _version("crocoddyl"),
        "casadi": _version("casadi"),
        "freehorizon commit": _git(),
    }


def command() -> str:
    """The command line of this process, as one would retype it from the repository root."""
    argv = list(sys.argv)
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name:
        head = ["python", "-m", spec.name]
    else:
        try:
            script = str(Path(argv[0]).resolve().relative_to(ROOT))
        except ValueError:
            script = argv[0]
        head = ["python", script]
    return shlex.join(head + argv[1:])


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def cell(v) -> str:
        if isinstance(v, float):
            return f"{v:.6g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def report(
    title: str,
    table: str,
    *,
    notes: Sequence[str] = (),
    append: bool = True,
    results: Path = RESULTS,
    machine_info: dict | None = None,
) -> str:
    """Print the section (title, table, notes, machine, command) and append it to ``results``."""
    info = machine() if machine_info is None else machine_info
    parts = [f"## {title}", "", table, ""]
    parts += [f"- {n}" for n in notes]
    if notes:
        parts.append("")
    parts.append("Machine: " + "; ".join(f"{k}: {v}" for k, v in info.items()) + ".")
    parts += ["", "Command:", "", "```", command(), "```", ""]
    text = "\n".join(parts)
    print(text)
    if append:
        results = Path(results)
        header = "" if results.exists() else "# Benchmark results\n\nAppended by the scripts in benchmarks/.\n\n"
        with results.open("a") as fh:
            fh.write(header + text + "\n")
    return text


def not_installed(package: str, exc: ImportError) -> str:
    """The note of a benchmark whose peer ``package`` is missing: what failed and how to install it."""
    return f"{package} is not installed ({exc}); `pip install -e .[bench]`"


def parser(doc: str, *, json: bool = True) -> argparse.ArgumentParser:
    """A benchmark's argument parser (described by its docstring's first line) with the flags
    every benchmark takes: ``--no-append`` and, when ``json``, ``--json``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--no-append", action="store_true", help="print only; do not append to RESULTS.md")
    if json:
        ap.add_argument("--json", action="store_true", help="print one JSON object on stdout (tables go to stderr)")
    return ap


def run_with_json(json_out: bool, call: Callable[[], object]):
    """``call()``; with ``json_out`` its printed tables go to stderr and its result's ``as_dict()``
    is printed as the one JSON object on stdout (each benchmark's ``--json``), through
    :func:`freehorizon.report.serialize.to_jsonable` (enums by name, arrays as lists, inf/NaN as null)."""
    if not json_out:
        return call()
    real, sys.stdout = sys.stdout, sys.stderr
    try:
        res = call()
    finally:
        sys.stdout = real
    print(json.dumps(to_jsonable(res.as_dict())))
    return res


def ms(seconds: float) -> float:
    return 1e3 * seconds


# ----------------------------------------------------------------------------- where our time goes


@dataclasses.dataclass(frozen=True)
class PieceProfile:
    """Per-call median times (s) of the pieces of one freehorizon solve, and how often each ran.

    ``pieces`` maps a piece name to (median seconds per call, calls in the solve); ``model_s``
    is the sum of time x calls; ``measured_s`` is the median of the whole compiled solve, so
    ``measured_s - model_s`` is what the loop itself (and the Python wrapper) costs.
    """

    pieces: dict
    model_s: float
    measured_s: float


def profile_pieces(problem, T: int, options, *, repeats: int = 30) -> PieceProfile:
    """Time rollout, derivatives, backward_pass and one line-search trial, each jitted alone.

    Calls per solve are read from the solution's trace (:class:`freehorizon.ilqr.IterationRecord`):
    one backward pass per iteration (``second_order``: the DDP sweep), plus one at the returned
    plan unless the last iteration found the plan stationary (not accepted, yet converged: its
    gains are returned); derivatives at the initial guess and after every accepted step (with
    the dynamics' second derivatives where ``curvature``); one rollout (of the initial guess:
    accepted trials carry their costs); ``trials`` line-search trials per iteration.
    """
    import jax
    import jax.numpy as jnp

    from freehorizon import ilqr

    sol = ilqr.solve(problem, T, options=options)
    second_order = bool(getattr(options, "second_order", False))
    backend = ilqr.JaxBackend(
        problem.dynamics, problem.running_cost, problem.terminal_cost, T, second_order=second_order
    )
    x0 = jnp.asarray(problem.x0)
    us = jnp.asarray(sol.us)
    Tj, beta = jnp.asarray(T), jnp.asarray(problem.beta)
    rollout = jax.jit(backend.rollout)
    deriv1 = jax.jit(lambda xs, us: backend.derivatives(xs, us, Tj, False))
    deriv2 = jax.jit(lambda xs, us: backend.derivatives(xs, us, Tj, True))
    r = rollout(x0, us, Tj, beta)
    D1 = deriv1(r.xs, r.us)
    bw = ilqr.backward_pass(D1, 0.0, beta, Tj)
    trial = jax.jit(lambda a: backend.line_search(x0, r.xs, r.us, bw.K, bw.k, a, Tj, beta))
    one = jnp.ones(1)

    def med(fn):
        timing, _ = measure(lambda: jax.block_until_ready(fn()), repeats=repeats, warmup=2)
        return timing.median_s

    trace = sol.trace
    n_bp = {ddp: sum(rec.second_order == ddp for rec in trace) for ddp in (False, True)}
    n_der = {ddp: sum(rec.accepted and rec.curvature == ddp for rec in trace) for ddp in (False, True)}
    n_der[False] += 1  # at the initial guess
    ended_stationary = bool(trace) and sol.converged and not trace[-1].accepted
    if not ended_stationary:  # the gains at the returned plan, in the phase the run ended in
        n_bp[bool(trace) and trace[-1].accepted and (trace[-1].curvature or trace[-1].second_order)] += 1
    pieces = {
        "rollout": (med(lambda: rollout(x0, us, Tj, beta)), 1),
        "derivatives (Gauss-Newton: f', c'')": (med(lambda: deriv1(r.xs, r.us)), n_der[False]),
        "backward_pass (Gauss-Newton)": (med(lambda: ilqr.backward_pass(D1, 0.0, beta, Tj)), n_bp[False]),
        "line-search trial (1 step size)": (med(lambda: trial(one)), sum(rec.trials for rec in trace)),
    }
    if second_order and (n_der[True] or n_bp[True]):
        D2 = deriv2(r.xs, r.us)
        pieces["derivatives (DDP phase: + f'')"] = (med(lambda: deriv2(r.xs, r.us)), n_der[True])
        pieces["backward_pass (DDP phase)"] = (med(lambda: ilqr.backward_pass(D2, 0.0, beta, Tj, True)), n_bp[True])
    model = sum(t * n for t, n in pieces.values())
    whole, _ = measure(lambda: ilqr.solve(problem, T, options=options), repeats=repeats, warmup=2)
    return PieceProfile({k: (float(t), int(n)) for k, (t, n) in pieces.items()}, float(model), whole.median_s)


def profile_table(p: PieceProfile) -> str:
    rows = [[name, f"{ms(t):.3f}", n, f"{ms(t * n):.3f}"] for name, (t, n) in p.pieces.items()]
    rows.append(["sum of pieces", "", "", f"{ms(p.model_s):.3f}"])
    rows.append(["whole solve (measured)", "", "", f"{ms(p.measured_s):.3f}"])
    rows.append(["rest (loop, wrapper, estimate error)", "", "", f"{ms(p.measured_s - p.model_s):.3f}"])
    return markdown_table(["piece (each jitted alone)", "ms per call", "calls per solve", "ms per solve"], rows)
