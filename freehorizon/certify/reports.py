"""The four certificates: Lemma 3 (Bellman), the CLF decrease, Theorem 1 (M -> 0), Lemma 2 (T*)."""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from freehorizon.certify.values import COLD, FreshSearch, ValueSamples, fresh_values
from freehorizon.horizon import HorizonResult, Rule, acocp_cost, first_hitting_time, reference_solve
from freehorizon.ilqr import Options
from freehorizon.problem import Problem
from freehorizon.progress import Progress


@dataclasses.dataclass(frozen=True)
class BellmanReport:
    """Lemma 3 along the plan. residual[i] = V_k - (c_k + beta J^M_fresh(xs[k+1])) for k = steps[i].

    passed: every |residual| <= rtol * V_k (and every fresh search reached Omega_M).
    search: how the fresh searches ran.
    """

    steps: tuple[int, ...]
    V: tuple[float, ...]
    backup: tuple[float, ...]
    residual: tuple[float, ...]
    relative: tuple[float, ...]
    fresh_T_star: tuple[int | None, ...]
    rtol: float
    passed: bool
    search: FreshSearch

    @property
    def max_relative(self) -> float:
        return max(self.relative) if self.relative else 0.0

    @property
    def message(self) -> str:
        if self.passed:
            return f"Bellman equation holds at {len(self.steps)} steps (max relative residual {self.max_relative:.2e})."
        return (
            f"Bellman residual above rtol = {self.rtol:g} (max relative {self.max_relative:.3g}): either the plan "
            "is not optimal (e.g. a perturbed control) or the fresh searches find another branch under "
            f"{self.search}; compare fresh_T_star with T* - k - 1."
        )


def bellman_certificate(problem: Problem, result: HorizonResult, *, samples: ValueSamples | None = None,
                        rtol: float = 1e-6, **fresh_kwargs) -> BellmanReport:
    """Lemma 3 (Bellman) along the plan; ``samples`` reuses fresh solves (else :func:`fresh_values`)."""
    samples = fresh_values(problem, result, **fresh_kwargs) if samples is None else samples
    V, backup, res, rel, Ts = [], [], [], [], []
    ok = True
    for fv in samples.fresh:
        k = fv.k
        Vk = samples.V[k]
        if fv.J_M is None:
            b = float("inf")
            ok = False
        else:
            b = samples.c[k] + samples.beta * fv.J_M
        r = Vk - b
        V.append(Vk)
        backup.append(b)
        res.append(r)
        rel.append(abs(r) / abs(Vk))
        Ts.append(fv.T_star)
        ok = ok and abs(r) <= rtol * abs(Vk)
    return BellmanReport(samples.steps, tuple(V), tuple(backup), tuple(res), tuple(rel), tuple(Ts), rtol, bool(ok),
                         samples.search)


@dataclasses.dataclass(frozen=True)
class CLFReport:
    """CLF decrease along the closed loop: values [J^M(x0)] + [J^M_fresh(xs[k+1]) for k in steps].

    points: the plan steps of the values (0, then k + 1); decrease[i] = values[i] - values[i+1].
    passed: every decrease > -rtol * values[i] (strict up to round-off) and every search reached.
    search: how the fresh searches ran.
    """

    points: tuple[int, ...]
    values: tuple[float, ...]
    decrease: tuple[float, ...]
    rtol: float
    passed: bool
    search: FreshSearch

    @property
    def message(self) -> str:
        if self.passed:
            return f"J^M decreases strictly along the closed loop (smallest decrease {min(self.decrease, default=0):.4g})."
        return (
            "J^M does not decrease along the closed loop at some step: the plan is not the AC-OCP optimum, or "
            f"(beta < 1) the discounted value is not a Lyapunov function there. Searches: {self.search}."
        )


def clf_certificate(problem: Problem, result: HorizonResult, *, samples: ValueSamples | None = None,
                    rtol: float = 1e-6, **fresh_kwargs) -> CLFReport:
    """J^M strictly decreases along the plan until Omega_M is entered (shares ``samples``)."""
    samples = fresh_values(problem, result, **fresh_kwargs) if samples is None else samples
    points = [0] + [fv.k + 1 for fv in samples.fresh]
    values = [float(result.J_M)] + [float("inf") if fv.J_M is None else fv.J_M for fv in samples.fresh]
    dec = [values[i] - values[i + 1] for i in range(len(values) - 1)]
    ok = bool(np.all(np.isfinite(values))) and all(d > -rtol * abs(values[i]) for i, d in enumerate(dec))
    return CLFReport(tuple(points), tuple(values), tuple(dec), rtol, bool(ok), samples.search)


@dataclasses.dataclass(frozen=True)
class MConvergenceReport:
    """Theorem 1: J^M(x0) for each M (decreasing), against the reference J* (horizon T_ref, phi = 0).

    M, T_star, J_M: per M (T_star/J_M None when not reached within T_max); gap = J_M - J_ref.
    passed: the smallest M was reached and |gap| <= rtol * |J_ref| there. rule, T_max: the sweep's.
    """

    M: tuple[float, ...]
    T_star: tuple[int | None, ...]
    J_M: tuple[float | None, ...]
    gap: tuple[float | None, ...]
    J_ref: float
    T_ref: int
    rtol: float
    passed: bool
    rule: Rule
    T_max: int
    phi_T: tuple[float, ...] = ()
    running_T: tuple[float, ...] = ()

    @property
    def message(self) -> str:
        g = self.gap[-1]
        if self.passed:
            return f"J^M -> J*: at M = {self.M[-1]:g} the gap is {g:.3g} ({abs(g) / abs(self.J_ref):.2e} relative)."
        return (
            f"J^M at the smallest M = {self.M[-1]:g} is not within rtol = {self.rtol:g} of J* = {self.J_ref:.6g} "
            f"(gap {g}); raise T_max if Omega_M was not reached, or check the reference's branch."
        )


def m_convergence(problem: Problem, Ms: Sequence[float], *, T_max: int = 150, T_ref: int = 500,
                  rule: Rule = COLD, J_ref: float | None = None, rtol: float = 1e-2,
                  options: Options | None = None, progress: Progress | None = None,
                  sweep: HorizonResult | None = None) -> MConvergenceReport:
    """J^M(x0) for a decreasing sequence of M, against the horizon-``T_ref`` reference (Theorem 1).

    Under the cold rule FH-OCP at T does not depend on M, so one sweep of ``rule`` to T_max
    (``first_hitting_time(..., stop_at_hit=False)`` at the smallest M) gives T*(M) = min{T: phi(x^T_T)
    <= M} and J^M for every M at once. Under ``warm="previous"`` the chain is the same for every M too.
    ``sweep`` reuses such a sweep (the report then records its rule and T_max); ``progress`` goes
    to the sweep.
    """
    Ms = tuple(float(m) for m in Ms)
    if not Ms or any(m <= 0 for m in Ms):
        raise ValueError(f"`Ms` must be a non-empty sequence of positive numbers; got {Ms}")
    Ms = tuple(sorted(Ms, reverse=True))
    if sweep is None:
        sweep = first_hitting_time(problem.replace(M=Ms[-1]), T_max, rule=rule, stop_at_hit=False, options=options,
                                   progress=progress)
    if J_ref is None:
        J_ref = reference_solve(problem, T_ref, options=options).total_cost
    Ts, Js, gaps = [], [], []
    for M in Ms:
        hit = next((row for row in sweep.table if row.phi_T <= M and np.isfinite(row.J_T)), None)
        if hit is None:
            Ts.append(None), Js.append(None), gaps.append(None)
            continue
        J = acocp_cost(hit.running, hit.phi_T, hit.T, problem.beta, M)
        Ts.append(hit.T), Js.append(J), gaps.append(J - J_ref)
    ok = gaps[-1] is not None and abs(gaps[-1]) <= rtol * abs(J_ref)
    return MConvergenceReport(Ms, tuple(Ts), tuple(Js), tuple(gaps), float(J_ref), T_ref, rtol, bool(ok), sweep.rule,
                              sweep.T_max, tuple(r.phi_T for r in sweep.table), tuple(r.running for r in sweep.table))


@dataclasses.dataclass(frozen=True)
class HittingTimeReport:
    """Lemma 2: J^M(T) = sum beta^k c + beta^T max(phi, M) of FH-OCP at each feasible T in the range.

    T, J_M_T: every feasible horizon (phi(x^T_T) <= M) of the sweep; T_star, J_star: the first hit;
    T_best, J_best: the cheapest feasible T. passed: J_star <= J_best + rtol * |J_star|.
    rule, T_max: the sweep's.
    """

    T: tuple[int, ...]
    J_M_T: tuple[float, ...]
    T_star: int | None
    J_star: float | None
    T_best: int | None
    J_best: float | None
    rtol: float
    passed: bool
    rule: Rule
    T_max: int

    @property
    def message(self) -> str:
        if self.T_star is None:
            return "Omega_M was not reached in the searched range: nothing to certify; raise T_max."
        if self.passed:
            return f"Lemma 2 holds: the first hit T* = {self.T_star} is the cheapest feasible horizon."
        return (
            f"Lemma 2 fails under the rule {self.rule}: the first hit T* = {self.T_star} costs {self.J_star:.6g} "
            f"but T = {self.T_best} costs {self.J_best:.6g}. The first hitting time is a local optimum of this rule, "
            "not the AC-OCP optimum; try another rule (e.g. warm='cold')."
        )


def hitting_time_certificate(problem: Problem, T_max: int, *, rule: Rule = COLD, rtol: float = 1e-9,
                             options: Options | None = None, progress: Progress | None = None,
                             sweep: HorizonResult | None = None) -> HittingTimeReport:
    """Lemma 2 on the horizons of ``rule`` up to T_max: solves every one (``stop_at_hit=False``).

    ``sweep`` reuses such a sweep instead of solving one (the report then records its rule and
    T_max); ``progress`` goes to the sweep.
    """
    if sweep is None:
        sweep = first_hitting_time(problem, T_max, rule=rule, stop_at_hit=False, options=options, progress=progress)
    feas = [(row.T, acocp_cost(row.running, row.phi_T, row.T, problem.beta, problem.M)) for row in sweep.table
            if row.phi_T <= problem.M and np.isfinite(row.J_T)]
    rule, T_max = sweep.rule, sweep.T_max
    if not feas:
        return HittingTimeReport((), (), None, None, None, None, rtol, False, rule, T_max)
    T_star, J_star = feas[0]
    T_best, J_best = min(feas, key=lambda t: t[1])
    ok = J_star <= J_best + rtol * abs(J_star)
    return HittingTimeReport(tuple(t for t, _ in feas), tuple(j for _, j in feas), T_star, J_star, T_best, J_best,
                             rtol, bool(ok), rule, T_max)
