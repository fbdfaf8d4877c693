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

import numpy as np

from freehorizon._checks import check_controls, check_int
from freehorizon.horizon.check import Check, consistency_check
from freehorizon.horizon.checkpoint import _Checkpoint, sweep_settings
from freehorizon.horizon.objective import acocp_cost_of
from freehorizon.horizon.result import HorizonResult, HorizonRow, HorizonStatus
from freehorizon.horizon.rule import Rule, extend_controls, improves
from freehorizon.horizon.starts import StartContext
from freehorizon.ilqr import Options, Solution, Status
from freehorizon.problem import System
from freehorizon.progress import Progress, report


@dataclasses.dataclass(frozen=True)
class _Chain:
    """The warm start of the next horizon: the controls us [T', m] of the last finite solve
    (or ``us_init``, or none: [0, m]) and, when this search solved them, their Solution."""

    us: np.ndarray
    solution: Solution | None = None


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
                   capacity: int, seen: list[Candidate]) -> tuple[Solution, str]:
    """x^T under the rule: (the Solution, the label of the start that gave it).

    Every solve is appended to ``seen`` (the check compares the answer with them).
    """
    tried: list[np.ndarray | None] = []
    best, best_label = None, ""
    if rule.warm == "previous":
        warm = _warm_controls(chain, T)
        if chain.solution is not None:
            best = system.solve(T, options=options, capacity=capacity, extends=chain.solution)
        else:
            best = system.solve(T, warm, options=options, capacity=capacity)
        best_label = "warm"
        tried.append(warm)
        seen.append(_candidate(best, best_label, system.M))
        if not rule.restarts_at(T):
            return best, best_label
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
        sol = system.solve(T, screened.us, options=options, capacity=capacity)
        seen.append(_candidate(sol, screened_label, system.M))
        if improves(sol, best):
            best, best_label = sol, screened_label
    return best, best_label


def _candidate(sol: Solution, start: str, M: float) -> Candidate:
    finite = sol.status is not Status.NON_FINITE
    us = sol.us if finite and sol.terminal_cost <= M else None
    return Candidate(sol.T, sol.running_cost, sol.terminal_cost, sol.total_cost, start, finite, us)


def _next_row(system: System, rule: Rule, T: int, chain: _Chain, stored: dict, ckpt: _Checkpoint | None,
              context: StartContext, seen: list[Candidate], *, options: Options,
              capacity: int) -> tuple[HorizonRow, Solution | None, _Chain]:
    """Horizon T, replayed from the checkpoint when stored, else solved under the rule (and stored).

    Returns its row, its Solution (None when replayed) and the chain the next horizon starts from.
    """
    if T in stored:
        row = stored[T]
        return row, None, (_Chain(ckpt.us(T)) if row.finite else chain)
    sol, start = _solve_horizon(system, rule, T, chain, context, options=options, capacity=capacity, seen=seen)
    row = HorizonRow(T, sol.total_cost, sol.terminal_cost, sol.running_cost, sol.iterations, sol.status, start)
    if ckpt is not None:
        ckpt.save(row, sol.us)
    return row, sol, (_Chain(sol.us, sol) if row.finite else chain)


def _resolve_hit(system: System, rule: Rule, row: HorizonRow, chain: _Chain, context: StartContext, *,
                 options: Options, capacity: int) -> Solution:
    """Re-solve a stored hit (a resumed sweep keeps rows and controls, not Solutions) from the
    start that gave it: the chain as it stood before the hit, or the rule's start of that label."""
    if row.start == "warm":
        return system.solve(row.T, _warm_controls(chain, row.T), options=options, capacity=capacity)
    start = next(s for s in rule.starts_for(system) if s.label == row.start)
    us0 = start.controls(system, row.T, context)
    if rule.screen:  # the same two solves as the search: screened, then converged from there
        us0 = system.solve(row.T, us0, options=dataclasses.replace(options, max_iter=rule.screen),
                           capacity=capacity).us
    return system.solve(row.T, us0, options=options, capacity=capacity)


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
        status = HorizonStatus.CHEAPER_FOUND if check.cheaper else HorizonStatus.NOT_REACHED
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
    chain = _Chain(_initial_controls(us_init, system.control_dim))
    capacity_of = _capacity_lookup(system.capacities(horizons[-1]))
    ckpt = None if checkpoint_dir is None else _Checkpoint(checkpoint_dir, sweep_settings(
        system, rule, T_max, stop_at_hit=stop_at_hit, options=options, us_init=us_init, reference=reference))
    stored = {} if ckpt is None else ckpt.rows()
    context, seen = StartContext(system, options, reference), []
    rows: list[HorizonRow] = []
    hit: Solution | None = None
    hit_row, hit_chain, last = None, chain, None
    for i, T in enumerate(horizons):
        start_chain = chain
        row, sol, chain = _next_row(system, rule, T, chain, stored, ckpt, context, seen, options=options,
                                    capacity=capacity_of(T))
        rows.append(row)
        if sol is not None:
            report(progress, "horizon", i + 1, len(horizons), f"T={T} phi={row.phi_T:.3g} J={row.J_T:.4g}", row)
            last = sol
        if hit_row is None and row.finite and row.phi_T <= system.M:
            hit_row, hit_chain, hit = row, start_chain, sol
            if stop_at_hit:
                break
    if hit_row is not None and hit is None:
        hit = _resolve_hit(system, rule, hit_row, hit_chain, context, options=options, capacity=capacity_of(hit_row.T))
    if last is None:  # every row was replayed: the result needs a Solution
        last = hit if hit is not None else system.solve(
            rows[-1].T, extend_controls(chain.us, rows[-1].T), options=options, capacity=capacity_of(rows[-1].T))
    return _result(system, rule, T_max, rows, hit, last, seen, context, options=options, capacity_of=capacity_of)
