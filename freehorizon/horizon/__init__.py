"""AC-OCP and D-ACOCP: the free final time as the first hitting time of Omega_M.

The problem (paper eq. (ACOCP); ``beta < 1`` gives eq. (D-ACOCP)):

    J^M(x0) = min over T, us   sum_{k<T} beta^k c(xs[k], us[k]) + beta^T max(phi(xs[T]), M)
              subject to       xs[k+1] = f(xs[k], us[k]),  xs[0] = x0,  phi(xs[T]) <= M

By Lemma 2 the optimal T is the first hitting time T* = min {T : phi(x^T_T) <= M}, where x^T is
the FH-OCP solution at horizon T (:func:`freehorizon.ilqr.solve`) under a :class:`Rule` for
initializing every horizon. So the search is over T.

    rule.py        Rule (what defines x^T, and so T*), extend_controls
    starts.py      the initial guesses of restart horizons: ZeroStart, ReferenceStart, ...
    check.py       the consistency check: is a plan at hand cheaper than the answer?
    search.py      first_hitting_time
    result.py      HorizonResult, HorizonRow, HorizonStatus; Check, CheaperPlan, LocalHorizon
    checkpoint.py  per-T checkpoints of a sweep (keyed on the system's fingerprint, verified rows, a lock)
    objective.py   acocp_cost: the AC-OCP objective, spelled once
    reference.py   reference_problem / reference_solve: the long-horizon reference with phi = 0
"""

from freehorizon.horizon.checkpoint import CheckpointWarning
from freehorizon.horizon.objective import acocp_cost, acocp_cost_of
from freehorizon.horizon.reference import reference_problem, reference_solve
from freehorizon.horizon.result import Check, CheaperPlan, HorizonResult, HorizonRow, HorizonStatus, LocalHorizon
from freehorizon.horizon.rule import AUTHORS_RULE, DEFAULT_STARTS, ZERO_ONLY, Rule, extend_controls
from freehorizon.horizon.starts import ConstantStart, RandomStart, ReferenceStart, ZeroStart, corner_starts
from freehorizon.horizon.search import first_hitting_time

__all__ = [
    "Rule",
    "ZERO_ONLY",
    "AUTHORS_RULE",
    "DEFAULT_STARTS",
    "ZeroStart",
    "ReferenceStart",
    "ConstantStart",
    "RandomStart",
    "corner_starts",
    "Check",
    "CheaperPlan",
    "LocalHorizon",
    "first_hitting_time",
    "reference_solve",
    "reference_problem",
    "HorizonResult",
    "HorizonRow",
    "HorizonStatus",
    "CheckpointWarning",
    "acocp_cost",
    "acocp_cost_of",
    "extend_controls",
]
