"""Every certificate of one problem from one sweep: :func:`certify`."""

from __future__ import annotations

import dataclasses
from typing import Sequence

from freehorizon.certify.reports import (
    BellmanReport,
    CLFReport,
    HittingTimeReport,
    MConvergenceReport,
    bellman_certificate,
    clf_certificate,
    hitting_time_certificate,
    m_convergence,
)
from freehorizon.certify.values import COLD, _check_exact, default_steps, fresh_values
from freehorizon.horizon import Rule, first_hitting_time
from freehorizon.ilqr import Options
from freehorizon.problem import Problem
from freehorizon.progress import Progress, report


@dataclasses.dataclass(frozen=True)
class Certificates:
    """Every certificate of one problem, from one sweep of one rule to T_max.

    T_star, J_M: the first hit; rule, T_max, window: the sweep's rule and largest horizon and the
    fresh searches' window; bellman, clf, hitting_time, m_convergence: the reports
    (m_convergence is None when rule.T_min > 1, since it needs every horizon from 1).
    """

    problem: str
    T_star: int | None
    J_M: float | None
    rule: Rule
    T_max: int
    window: int | None
    bellman: BellmanReport | None
    clf: CLFReport | None
    hitting_time: HittingTimeReport
    m_convergence: MConvergenceReport | None

    @property
    def passed(self) -> dict:
        return {name: (None if rep is None else rep.passed)
                for name, rep in (("bellman", self.bellman), ("clf", self.clf), ("hitting_time", self.hitting_time),
                                  ("m_convergence", self.m_convergence))}

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["passed"] = self.passed
        for name in ("bellman", "clf", "hitting_time", "m_convergence"):
            rep = getattr(self, name)
            if rep is not None:
                out[name]["message"] = rep.message
        return out


def certify(problem: Problem, T_max: int, *, rule: Rule = COLD,
            steps: Sequence[int] | None = None, every: int = 5, window: int | None = None,
            Ms: Sequence[float] = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001), T_ref: int = 500,
            options: Options | None = None, progress: Progress | None = None) -> Certificates:
    """Solve AC-OCP under ``rule`` (an exact scan) with one sweep to ``T_max`` and run every certificate.

    The sweep (``first_hitting_time(..., stop_at_hit=False)``) gives T*, the plan, Lemma 2 and (when
    rule.T_min = 1) Theorem 1 for every M in ``Ms`` that is reached; the Bellman and CLF certificates
    re-solve AC-OCP afresh from xs[k+1] at ``steps`` (default k = 0, every, 2 every, ..., T* - 2).
    ``progress`` receives the sweep's and the fresh searches' events and one
    ``ProgressEvent("certify", done, 3, info)`` after each of the three stages.
    """
    _check_exact(rule)
    sweep = first_hitting_time(problem, T_max, rule=rule, stop_at_hit=False, options=options, progress=progress)
    report(progress, "certify", 1, 3, f"sweep T = {rule.T_min}..{T_max}: T* = {sweep.T_star}")
    ht = hitting_time_certificate(problem, T_max, sweep=sweep)
    mc = None
    if rule.T_min == 1:
        mc = m_convergence(problem, Ms, T_max=T_max, T_ref=T_ref, options=options, sweep=sweep)
    report(progress, "certify", 2, 3, f"reference T = {T_ref}" if mc is not None else "reference skipped (T_min > 1)")
    bell = clf = None
    if sweep.T_star is not None and sweep.T_star >= 2:
        ks = default_steps(sweep.T_star, every) if steps is None else steps
        samples = fresh_values(problem, sweep, steps=ks, T_max=T_max, rule=rule, window=window, options=options,
                               progress=progress)
        bell = bellman_certificate(problem, sweep, samples=samples)
        clf = clf_certificate(problem, sweep, samples=samples)
    report(progress, "certify", 3, 3, "fresh AC-OCP searches done")
    return Certificates(problem.name, sweep.T_star, sweep.J_M, rule, T_max, window, bell, clf, ht, mc)
