"""The consistency check after a search: is a plan already at hand cheaper than the answer?

Every x^T of a search is a local optimum (iLQR), so the first hit can sit on a worse branch than
a plan the search has already computed. The check costs no extra solve; it compares the answer
with every plan at hand:

  * every solve of the search (the warm chain, each start of each restart horizon);
  * every reference plan at hand (the long-horizon plan with phi = 0), cut at each T:
    its first T stages are a feasible plan of horizon T with cost
        F_T = sum_{k<T} beta^k c_k + beta^T phi(xs_ref[T])          (an FH-OCP plan at T)
        A_T = sum_{k<T} beta^k c_k + beta^T max(phi(xs_ref[T]), M)   (an AC-OCP plan, if phi <= M)
  * the other searched horizons that end in Omega_M (with ``stop_at_hit=False``).

Two findings (:class:`~freehorizon.horizon.result.Check`, with the other result types in
:mod:`freehorizon.horizon.result`), both relative to ``rtol`` (the Rule's ``check_rtol``):

  cheaper  a plan ending in Omega_M whose AC-OCP cost is below (1 - rtol) J^M (any plan ending
           in Omega_M when the search did not reach it): the answer is a worse local optimum.
           With ``Rule(adopt_cheaper=True)`` (the default) the cheapest such plan is re-solved
           and returned; with False the status becomes ``HorizonStatus.CHEAPER_FOUND``.
  local    a searched horizon T whose J_T is above (1 + rtol) F_T of a reference cut: x^T is
           not the best plan of horizon T the search has seen. Reported; T* stands.

A clean check proves nothing global: it only says that no plan at hand contradicts the answer.
"""

from __future__ import annotations

import numpy as np

from freehorizon.horizon.objective import acocp_cost
from freehorizon.horizon.result import Check, CheaperPlan, HorizonRow, LocalHorizon
from freehorizon.horizon.rule import CHECK_RTOL
from freehorizon.ilqr import Solution


def _reference_cuts(system, ref: Solution, M: float, beta: float):
    """(F, A, phi), each [T_ref+1], of a reference plan cut at every T (A = inf where phi > M)."""
    c, phi = system.stage_costs(ref.xs, ref.us)
    disc = beta ** np.arange(len(phi))
    running = np.concatenate([[0.0], np.cumsum(disc[:-1] * c)])
    F = running + disc * phi
    A = np.where(phi <= M, running + disc * np.maximum(phi, M), np.inf)
    return F, A, phi


def consistency_check(system, J_M: float | None, T_star: int | None, rows: tuple[HorizonRow, ...], seen,
                      references: tuple[Solution, ...], *, T_max: int, rtol: float = CHECK_RTOL) -> Check:
    """Compare the answer (J^M at T*, or no hit) with every plan at hand of horizon <= T_max
    (``seen``: the search's solves; ``references``: reference plans, cut at each T); see the
    module docstring."""
    M, beta = system.M, system.beta
    bound = np.inf if J_M is None else (1.0 - rtol) * J_M
    cheaper: list[CheaperPlan] = []
    local: list[LocalHorizon] = []
    compared = 0
    for cand in seen:
        compared += 1
        if cand.finite and cand.phi <= M and cand.T != T_star:
            cost = acocp_cost(cand.running, cand.phi, cand.T, beta, M)
            if cost < bound:
                cheaper.append(CheaperPlan(cand.T, cost, cand.phi, f"start:{cand.start}", cand.us))
    for row in rows:
        if row.finite and row.phi_T <= M and row.T != T_star:
            compared += 1
            cost = acocp_cost(row.running, row.phi_T, row.T, beta, M)
            if cost < bound:
                cheaper.append(CheaperPlan(row.T, cost, row.phi_T, "horizon"))
    for ref in references:
        F, A, phi = _reference_cuts(system, ref, M, beta)
        A = A[: T_max + 1]
        compared += len(A) - 1
        T_best = int(np.argmin(A[1:])) + 1
        if A[T_best] < bound:
            cheaper.append(CheaperPlan(T_best, float(A[T_best]), float(phi[T_best]), "reference",
                                       ref.us[:T_best].copy()))
        for row in rows:
            if row.finite and row.T < len(F) and row.J_T > (1.0 + rtol) * F[row.T]:
                local.append(LocalHorizon(row.T, row.J_T, float(F[row.T]), "reference"))
    cheaper.sort(key=lambda p: p.cost)
    return Check(tuple(cheaper), tuple(local), compared)
