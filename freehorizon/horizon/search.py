"""The first-hitting-time search: AC-OCP (and D-ACOCP) as a scan over the horizon T.

By Lemma 2 the optimal T of AC-OCP is the first hitting time T* = min {T : phi(x^T_T) <= M},
where x^T is the FH-OCP solution at horizon T under a :class:`~freehorizon.horizon.Rule`
(:mod:`freehorizon.horizon.rule` says why the rule is part of the definition).

**Why the search is exact.** :func:`first_hitting_time` solves the rule's horizons (T = T_min,
T_min + 1, ... for an exact scan) in order and stops at the first T with phi(x^T_T) <= M. Every
horizon below T* is solved and checked; none is skipped, so no hit can be missed, whatever the
shape of phi(x^T_T) in T (bisection or galloping would assume monotonicity, which is false
here). Because the rule makes x^T depend on x^(T-1), "brute force with the same warm start" is
this same scan continued to T_max, and it gives the same T* by construction; the tests also
compare with *cold* solves (every T from zero controls). The speed comes from the warm start
(the (T-1) optimum is close to the T optimum: a few iterations instead of dozens) and from
stopping at T*, not from skipping horizons.

**The tolerance schedule** (``Rule.loose_rtol``, off by default) stops a warm solve at a loose
rtol while the previous plan ends at phi > ``LOOSE_MARGIN`` M, and continues it with the tight
options once its own plan ends at phi <= ``LOOSE_MARGIN`` M; so T* is decided and J^M computed
by tight solves only. A hit is missed only if a plan kept loose (phi_loose > 2M) ends at
phi_tight <= M once converged: a move |phi_loose - phi_tight| > phi_loose - M >= M. The slow
test of tests/test_search_speed.py solves every kept loose plan on tightly and fails if a move
reaches a tenth of its margin phi - M, or if T* and J^M differ from the tight search's. The
loose plans also start the next horizon: that the converged plans are the tight chain's local
optima (not another branch) is what the same comparison of T* and J^M checks; that the margin
holds is a property of the systems tested, not a proof (docs/decisions.md).

**Systems.** The search uses only the :class:`~freehorizon.problem.System` protocol:
``system.capacities(T_max)`` gives the padded horizons a sweep runs in (each T on the smallest
capacity >= T) and ``system.solve(T, us_init, options=, capacity=, extends=)`` solves one
horizon. A warm start from a solution of this search passes ``extends=`` (a JAX Problem then
runs every horizon in one program padded to T_max, skipping padded stages in blocks of
``ilqr.BLOCK``, and continues the previous solve without relinearizing the stages they share;
MuJoCo starts from its controls padded). A warm start from stored controls (a resumed
checkpoint, ``us_init``) passes them as ``us_init`` padded with zeros. A cold start passes
``us_init=None``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from freehorizon._checks import check_controls, check_int
from freehorizon.horizon.check import consistency_check
from freehorizon.horizon.checkpoint import BadRow, _Checkpoint, sweep_settings
from freehorizon.horizon.objective import acocp_cost_of
from freehorizon.horizon.result import Check, HorizonResult, HorizonRow, HorizonStatus
from freehorizon.horizon.rule import LOOSE_MARGIN, Rule, extend_controls, improves
from freehorizon.horizon.starts import StartContext
from freehorizon.ilqr import Options, Solution, Status
from freehorizon.problem import System
from freehorizon.progress import Progress, report

NEGATIVE_PHI_TOL = 1e-12  # relative rounding below 0 a terminal cost phi >= 0 may show at a solved plan


@dataclasses.dataclass(frozen=True)
class _Chain:
    """The warm start of the next horizon: the controls us [T', m] of the last finite solve
    (or ``us_init``, or none: [0, m]) and, when this search solved them, their Solution."""

    us: np.ndarray
    solution: Solution | None = None
    phi: float = np.inf  # phi(x_T) of that plan (inf before the first): it picks the warm solve's options
    loose: bool = False  # the solution was solved with the rule's loose options (its program for ``extends``)


def _horizons(rule: Rule, T_max) -> list[int]:
    """The horizons the rule searches up to T_max, in order."""
    T_max = check_int(T_max, "T_max")
    if rule.exact:
        if T_max < rule.T_min:
            raise ValueError(f"`T_max` must be >= `T_min` = {rule.T_min} (and >= 1); got {T_max}")
        return list(range(rule.T_min, T_max + 1))
    horizons = list(range(rule.grid_step, T_max + 1, rule.grid_step))
    if not horizons:
        raise ValueError(f"`T_max` = {T_max} is below `grid_step` = {rule.grid_step}: no grid horizon to try.")
    return horizons


def _initial_controls(us_init, m: int) -> np.ndarray:
    """``us_init`` as finite controls [T', m] (any T' >= 0); [0, m] when None."""
    if us_init is None:
        return np.zeros((0, m))
    us = np.asarray(us_init, dtype=np.float64)
    return check_controls(us, "us_init", T=us.shape[0] if us.ndim == 2 else 1, m=m)


def _warm_controls(chain: _Chain, T: int) -> np.ndarray | None:
    """The chain's controls padded (or cut) to T; None (the cold start) when it has none."""
    return extend_controls(chain.us, T) if chain.us.shape[0] > 0 else None


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A plan the search solved: its horizon, costs and which start gave it (kept for the check)."""

    T: int
    running: float
    phi: float
    total: float
    start: str
    finite: bool
    us: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)  # kept when phi <= M


def _same_start(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and bool(np.array_equal(a, b))


def _solve_horizon(system: System, rule: Rule, T: int, chain: _Chain, context: StartContext, *, options: Options,
                   capacity: int, seen: list[Candidate]) -> tuple[Solution, str, bool]:
    """x^T under the rule: (the Solution, the label of the start that gave it, whether it is a
    loose warm solve: :func:`_warm_solve`).

    Every solve is appended to ``seen`` (the check compares the answer with them).
    """
    tried: list[np.ndarray | None] = []
    best, best_label, loose = None, "", False
    if rule.warm == "previous":
        warm = _warm_controls(chain, T)
        best, loose = _warm_solve(system, rule, T, chain, warm, options=options, capacity=capacity)
        best_label = "warm"
        tried.append(warm)
        seen.append(_candidate(best, best_label, system.M))
        if not rule.restarts_at(T):
            return best, best_label, loose
    screen = None if rule.screen == 0 else dataclasses.replace(options, max_iter=rule.screen)
    screened, screened_label = None, ""
    for start in rule.starts_for(system):
        us0 = start.controls(system, T, context)
        if any(_same_start(us0, u) for u in tried):
            continue
        tried.append(us0)
        sol = system.solve(T, us0, options=screen or options, capacity=capacity)
        seen.append(_candidate(sol, start.label, system.M))
        if screen is not None:  # keep the best screened start; only it is converged (below)
            if improves(sol, screened):
                screened, screened_label = sol, start.label
        elif improves(sol, best):
            best, best_label = sol, start.label
    if screened is not None:
        sol = _converge_screened(system, T, screened, options=options, capacity=capacity)
        if sol is not screened:
            seen.append(_candidate(sol, screened_label, system.M))
        if improves(sol, best):
            best, best_label = sol, screened_label
    return best, best_label, loose and best_label == "warm"


def _converge_screened(system: System, T: int, screened: Solution, *, options: Options, capacity: int) -> Solution:
    """The full solve from a screened start's plan; a screen that failed (NON_FINITE: its controls
    may be NaN) is the answer itself, there is nothing to continue."""
    if screened.status is Status.NON_FINITE:
        return screened
    return system.solve(T, screened.us, options=options, capacity=capacity)


def _warm_solve(system: System, rule: Rule, T: int, chain: _Chain, warm: np.ndarray, *, options: Options,
                capacity: int) -> tuple[Solution, bool]:
    """The warm solve of horizon T (from ``warm`` = :func:`_warm_controls` of the chain) under the
    rule's tolerance schedule (``Rule.loose_rtol``): (the Solution, whether it stopped at the
    loose tolerance).

    Loose only while the chain's plan ends at phi > ``LOOSE_MARGIN`` M; a loose plan that ends at
    phi <= ``LOOSE_MARGIN`` M is continued with ``options`` from its controls. A function of
    ``chain.us`` and ``chain.phi`` alone (``extends`` gives the arithmetic of its controls), so a
    resumed sweep re-solves a stored warm row bit for bit.
    """
    loose = rule.loose_rtol is not None and chain.phi > LOOSE_MARGIN * system.M
    use = _loose_options(rule, options) if loose else options
    if chain.solution is not None and chain.loose == loose:
        sol = system.solve(T, options=use, capacity=capacity, extends=chain.solution)
    else:
        sol = system.solve(T, warm, options=use, capacity=capacity)
    if loose and sol.status is not Status.NON_FINITE and not sol.terminal_cost > LOOSE_MARGIN * system.M:
        return system.solve(T, sol.us, options=options, capacity=capacity), False
    return sol, loose


LOOSE_START = "warm-loose"  # the row's start when its warm solve stopped at Rule.loose_rtol (its status is that tolerance's)


@functools.lru_cache(maxsize=16)
def _loose_options(rule: Rule, options: Options) -> Options:
    """``rule.loose_options(options)``, built (and validated) once per search, not per horizon."""
    return rule.loose_options(options)


def _candidate(sol: Solution, start: str, M: float) -> Candidate:
    _check_terminal_cost(sol)
    finite = sol.status is not Status.NON_FINITE
    us = sol.us if finite and sol.terminal_cost <= M else None
    return Candidate(sol.T, sol.running_cost, sol.terminal_cost, sol.total_cost, start, finite, us)


def _next_row(system: System, rule: Rule, T: int, chain: _Chain, ckpt: _Checkpoint | None, context: StartContext,
              seen: list[Candidate], *, options: Options, capacity: int) -> tuple[HorizonRow, Solution, _Chain]:
    """Horizon T solved under the rule (and stored): its row, its Solution and the next chain."""
    sol, start, loose = _solve_horizon(system, rule, T, chain, context, options=options, capacity=capacity, seen=seen)
    row = HorizonRow(T, sol.total_cost, sol.terminal_cost, sol.running_cost, sol.iterations, sol.status,
                     LOOSE_START if loose else start)
    if ckpt is not None:
        ckpt.save(row, sol.us)
    return row, sol, (_Chain(sol.us, sol, sol.terminal_cost, loose) if row.finite else chain)


def _resolve_row(system: System, rule: Rule, row: HorizonRow, chain: _Chain, context: StartContext, *,
                 options: Options, capacity: int) -> Solution:
    """Re-solve a stored row (a resumed sweep keeps rows and controls, not Solutions) from the
    start that gave it: the chain as it stood before the row, or the rule's start of that label."""
    if row.start in ("warm", LOOSE_START):
        sol, _ = _warm_solve(system, rule, row.T, chain, _warm_controls(chain, row.T), options=options,
                             capacity=capacity)
    else:
        start = next((s for s in rule.starts_for(system) if s.label == row.start), None)
        if start is None:
            raise BadRow(-1, f"names a start {row.start!r} the rule does not have")
        us0 = start.controls(system, row.T, context)
        if rule.screen:  # the same two solves as the search: screened, then converged from there
            screened = system.solve(row.T, us0, options=dataclasses.replace(options, max_iter=rule.screen),
                                    capacity=capacity)
            sol = _converge_screened(system, row.T, screened, options=options, capacity=capacity)
        else:
            sol = system.solve(row.T, us0, options=options, capacity=capacity)
    _check_terminal_cost(sol)
    return sol


def _reproduces(sol: Solution, row: HorizonRow) -> bool:
    """Whether a re-solve gives the stored row (the solver is deterministic: bit for bit)."""
    return (sol.status is row.status and sol.iterations == row.iterations
            and np.array_equal([sol.total_cost, sol.terminal_cost, sol.running_cost],
                               [row.J_T, row.phi_T, row.running], equal_nan=True))


def _check_terminal_cost(sol: Solution) -> None:
    """phi(x_T) >= 0 at every solved plan, up to rounding (``NEGATIVE_PHI_TOL`` (1 + |J_T|)).

    The search minimizes J_T = running + phi; a phi that can go negative rewards ending anywhere
    it is low, and Omega_M = {phi <= M} is entered at T = 1 trivially: a ValueError, not a T*."""
    if sol.status is not Status.NON_FINITE and sol.terminal_cost < -NEGATIVE_PHI_TOL * (1.0 + abs(sol.total_cost)):
        raise ValueError(
            f"`terminal_cost` is negative at the plan of horizon T = {sol.T}: phi(x_T) = {sol.terminal_cost:.6g}. "
            "The first-hitting-time search needs phi >= 0 (otherwise Omega_M = {phi <= M} is entered at T = 1 "
            "trivially): use a nonnegative terminal cost, e.g. 0.5 (x - x_target)' S (x - x_target) with S PSD."
        )


def _adopt(system: System, check: Check, bound: float, *, options: Options, capacity_of) -> tuple[Solution, Check] | None:
    """The cheapest plan of the check, re-solved from its controls, if it still ends in Omega_M
    below ``bound``; None when no plan qualifies (the result then reports them)."""
    for plan in check.cheaper:
        if plan.us is None:
            continue
        sol = system.solve(plan.T, plan.us, options=options, capacity=capacity_of(plan.T))
        if sol.status is not Status.NON_FINITE and sol.terminal_cost <= system.M and acocp_cost_of(sol, system.M) < bound:
            return sol, dataclasses.replace(check, adopted=plan)
    return None


def _result(system: System, rule: Rule, T_max: int, rows: list[HorizonRow], hit: Solution | None,
            last: Solution, seen: list[Candidate], context: StartContext, *, options: Options,
            capacity_of) -> HorizonResult:
    """The HorizonResult of the search, after the consistency check (and the adoption it allows)."""
    J_M = None if hit is None else acocp_cost_of(hit, system.M)
    check = consistency_check(system, J_M, None if hit is None else hit.T, tuple(rows), seen, context.references,
                              T_max=T_max, rtol=rule.check_rtol)
    if check.cheaper and rule.adopt_cheaper:
        adopted = _adopt(system, check, np.inf if J_M is None else J_M, options=options, capacity_of=capacity_of)
        if adopted is not None:
            hit, check = adopted
            J_M = acocp_cost_of(hit, system.M)
    if hit is None:
        if check.cheaper:
            status = HorizonStatus.CHEAPER_FOUND
        elif any(not row.finite for row in rows):
            status = HorizonStatus.SOLVER_FAILED
        else:
            status = HorizonStatus.NOT_REACHED
        return HorizonResult(None, None, last, tuple(rows), status, rule, T_max, system.M, system.beta, check)
    if hit.status is not Status.CONVERGED:
        status = HorizonStatus.UNCONVERGED
    elif check.cheaper and check.adopted is None:
        status = HorizonStatus.CHEAPER_FOUND
    else:
        status = HorizonStatus.REACHED
    return HorizonResult(hit.T, J_M, hit, tuple(rows), status, rule, T_max, system.M, system.beta, check)


def _capacity_lookup(buckets: list[int]):
    """T -> the smallest of the system's capacities >= T (each horizon runs in that program)."""
    return lambda T: next(b for b in buckets if b >= T)


def first_hitting_time(
    system: System,
    T_max: int,
    *,
    rule: Rule = Rule(),
    stop_at_hit: bool = True,
    us_init=None,
    reference: Solution | None = None,
    options: Options | None = None,
    checkpoint_dir=None,
    progress: Progress | None = None,
) -> HorizonResult:
    """Solve AC-OCP (or D-ACOCP when ``system.beta < 1``) by the first-hitting-time search.

    Args:
      system: any :class:`~freehorizon.problem.System` (a JAX Problem, a MuJoCo system);
        ``system.M`` defines Omega_M.
      T_max: the largest horizon tried (>= the rule's first horizon).
      rule: the :class:`~freehorizon.horizon.Rule` that defines x^T: exact scan or grid,
        warm or cold starts, restarts.
      stop_at_hit: stop at T*; False solves every horizon up to T_max (brute force, same rule).
      us_init: initial controls [T', m] for the first horizon (padded with zeros or cut to it);
        the cold start by default. Later horizons follow the rule; ``warm="cold"`` ignores it.
      reference: a reference Solution of this system (:func:`reference_solve`) the caller
        already has: a ``ReferenceStart`` uses it instead of solving one, and the consistency
        check compares the answer with its cuts (:mod:`freehorizon.horizon.check`).
      options: iLQR Options for every horizon.
      checkpoint_dir: folder for per-T checkpoints (:mod:`freehorizon.horizon.checkpoint`); a
        rerun with the same arguments resumes, one under another rule is refused.
      progress: receives ``ProgressEvent("horizon", done, len(horizons), info, data=row)``
        after each solved horizon.
    """
    if not isinstance(rule, Rule):
        raise TypeError(f"`rule` must be a freehorizon.Rule; got {rule!r}")
    horizons = _horizons(rule, T_max)
    options = Options() if options is None else options
    initial = _Chain(_initial_controls(us_init, system.control_dim))
    capacity_of = _capacity_lookup(system.capacities(horizons[-1]))
    if checkpoint_dir is None:
        return _search(system, rule, T_max, horizons, initial, None, stop_at_hit=stop_at_hit, reference=reference,
                       options=options, capacity_of=capacity_of, progress=progress)
    settings = sweep_settings(system, rule, T_max, stop_at_hit=stop_at_hit, options=options, us_init=us_init,
                              reference=reference)
    with _Checkpoint(checkpoint_dir, settings, rule=rule, m=system.control_dim) as ckpt:
        while True:  # repeats only after a stored row failed verification (it and the rows after are dropped)
            try:
                return _search(system, rule, T_max, horizons, initial, ckpt, stop_at_hit=stop_at_hit,
                               reference=reference, options=options, capacity_of=capacity_of, progress=progress)
            except BadRow as bad:
                ckpt.drop(bad)


def _stored_chain(ckpt: _Checkpoint | None, rule: Rule, rows: list[HorizonRow], j: int, initial: _Chain) -> _Chain:
    """The warm start in effect before row j of a resumed sweep: the controls of the last finite
    row before it (read and verified now, the only file this needs), else the search's initial one."""
    if rule.warm == "previous":
        for k in range(j - 1, -1, -1):
            if rows[k].finite:
                return _Chain(ckpt.us(k), phi=rows[k].phi_T)
    return initial


def _prime_context(system: System, rule: Rule, rows: list[HorizonRow], context: StartContext) -> None:
    """Ask the starts for their controls at the first replayed horizon where the search would have
    solved them, as the search would have: the reference plan a fresh sweep computes there is then
    at hand for later horizons and for the consistency check, so a resume equals a fresh sweep."""
    for row in rows:
        if rule.warm == "cold" or rule.restarts_at(row.T):
            for start in rule.starts_for(system):
                start.controls(system, row.T, context)
            return


def _search(system: System, rule: Rule, T_max: int, horizons: list[int], initial: _Chain, ckpt: _Checkpoint | None,
            *, stop_at_hit: bool, reference: Solution | None, options: Options, capacity_of,
            progress: Progress | None) -> HorizonResult:
    """The scan over ``horizons``: the verified stored rows replayed, the rest solved (and stored).

    Raises :class:`BadRow` when a stored row the search needs fails verification (a controls file,
    or a re-solve that does not reproduce its row); the caller drops it and the rows after it."""
    stored = [] if ckpt is None else ckpt.rows()[: len(horizons)]
    hit_index = next((i for i, r in enumerate(stored) if r.finite and r.phi_T <= system.M), None)
    n = hit_index + 1 if hit_index is not None and stop_at_hit else len(stored)
    rows: list[HorizonRow] = list(stored[:n])
    context, seen = StartContext(system, options, reference), []
    _prime_context(system, rule, rows, context)
    hit: Solution | None = None
    last: Solution | None = None
    if hit_index is not None and hit_index < n:  # a stored hit: the result needs its Solution
        hit = _replayed(system, rule, ckpt, rows, hit_index, initial, context, options=options,
                        capacity=capacity_of(rows[hit_index].T))
    todo = range(len(horizons) if hit is not None and stop_at_hit else n, len(horizons))
    chain = _stored_chain(ckpt, rule, rows, n, initial) if todo else initial
    for i in todo:
        T = horizons[i]
        row, sol, chain = _next_row(system, rule, T, chain, ckpt, context, seen, options=options,
                                    capacity=capacity_of(T))
        rows.append(row)
        report(progress, "horizon", i + 1, len(horizons), f"T={T} phi={row.phi_T:.3g} J={row.J_T:.4g}", row)
        last = sol
        if hit is None and row.finite and row.phi_T <= system.M:
            hit = sol
            if stop_at_hit:
                break
    if last is None:  # every row was replayed: the result needs a Solution
        last = hit if hit is not None else _replayed(system, rule, ckpt, rows, len(rows) - 1, initial, context,
                                                     options=options, capacity=capacity_of(rows[-1].T))
    return _result(system, rule, T_max, rows, hit, last, seen, context, options=options, capacity_of=capacity_of)


def _replayed(system: System, rule: Rule, ckpt: _Checkpoint, rows: list[HorizonRow], j: int, initial: _Chain,
              context: StartContext, *, options: Options, capacity: int) -> Solution:
    """Stored row j re-solved from its start; :class:`BadRow` unless it reproduces the row."""
    try:
        sol = _resolve_row(system, rule, rows[j], _stored_chain(ckpt, rule, rows, j, initial), context,
                           options=options, capacity=capacity)
    except BadRow as bad:
        raise BadRow(j if bad.index < 0 else bad.index, bad.reason) from None
    if not _reproduces(sol, rows[j]):
        raise BadRow(j, f"does not reproduce: re-solved, horizon {rows[j].T} gives phi = {sol.terminal_cost:.6g}, "
                        f"J = {sol.total_cost:.6g} ({sol.status.name}); the row says phi = {rows[j].phi_T:.6g}, "
                        f"J = {rows[j].J_T:.6g} ({rows[j].status.name})")
    return sol
