"""Certificates: the paper's statements about J^M, measured on a computed AC-OCP solution.

With the names of :mod:`freehorizon.horizon` (``result`` a :class:`HorizonResult` at T* with
plan xs [T*+1, n], us [T*, m]), and J^M(x) the AC-OCP / D-ACOCP value from x:

    Lemma 3 (Bellman)   J^M(xs[k]) = c(xs[k], us[k]) + beta J^M(xs[k+1])       for k < T*
    Corollary (CLF)     J^M(xs[k+1]) < J^M(xs[k])   while xs[k] is outside Omega_M   (beta = 1)
    Theorem 1 (M -> 0)  J^M(x0) -> J*(x0), the infinite-horizon cost (horizon-500 reference)
    Lemma 2 (T*)        J^M at T* <= sum_{k<T} beta^k c + beta^T max(phi(x_T), M) of FH-OCP at every
                        feasible T (phi(x^T_T) <= M) in the searched range

**What is computed.** The left side of the Bellman equation is the plan's own value from step k,
``V_k = sum_{j=k}^{T*-1} beta^(j-k) c(xs[j], us[j]) + beta^(T*-k) max(phi(xs[T*]), M)`` (what the
plan claims J^M(xs[k]) is; V_0 = result.J_M). ``J^M(xs[k+1])`` is computed *afresh*: a new
:func:`first_hitting_time` search from xs[k+1] under the caller's :class:`~freehorizon.horizon.Rule`
(its T_min replaced by the window), not warm-started from the plan. Each fresh search costs up to T* iLQR solves, so the
steps k are subsampled (``steps``; default every 5th step) and a ``window`` may restrict the
fresh search to horizons T >= (T* - k - 1) - window (a windowed search certifies J^M restricted
to those horizons; say so when you report it). All fresh searches share one ``T_max`` and so
one compiled program.

**Rules.** x^T (and so T* and J^M) is defined only with the rule that initializes each horizon
(see :mod:`freehorizon.horizon.rule`). The certificates take a :class:`~freehorizon.horizon.Rule`
(default ``COLD``: the authors' rule with ``warm="cold"``, every horizon from zero controls alone) and each report records the
Rule that produced its numbers.

    values.py   plan_values, fresh_values (the fresh searches from xs[k+1])
    reports.py  bellman_certificate, clf_certificate, m_convergence, hitting_time_certificate
    suite.py    certify: one sweep and every certificate

**Tolerances** (each report stores its own):
- Bellman: ``|r_k| <= rtol * V_k`` with rtol = 1e-6 by default. The principle of optimality
  makes the tail of an FH-OCP optimum optimal for the shorter FH-OCP, so a fresh search that
  finds the same local optimum reproduces V_{k+1} up to iLQR's convergence (relative cost
  change 1e-12, Options.rtol) times the conditioning; 1e-6 leaves room for that and for a
  slightly different local optimum, while a wrong u_0 or a different branch (relative
  differences of 1e-3 and more on the car) fails.
- CLF: strict decrease, with a margin ``J^M(x_k) - J^M(x_{k+1}) > -rtol J^M(x_k)``
  (same rtol, for the round-off of two independent solves).
- M -> 0: ``|J^M(x0; M_min) - J*| <= rtol * J*`` with rtol = 1e-2 by default. Theorem 1 says the
  gap tends to 0; measured on the car (docs/theory.md) it plateaus at about 0.027 for M <= 0.01
  in both cases (1e-4 relative on case 1, 5.8e-3 on case 2), because the first-hitting-time
  solution of FH-OCP with a heavy phi lands deep inside Omega_M at a short T* while J^M(T) keeps
  falling for T > T*. So 1e-2 checks "within 1 %", not the limit; the report keeps every gap.
- Lemma 2: ``J^M(T*) <= min_T J^M(T) + rtol * J^M(T*)`` with rtol = 1e-9 (the iLQR convergence
  level: anything above is a real counterexample under the rule, not round-off).
"""

from freehorizon.certify.reports import (BellmanReport, CLFReport, HittingTimeReport, MConvergenceReport,
                                         bellman_certificate, clf_certificate, hitting_time_certificate, m_convergence)
from freehorizon.certify.suite import Certificates, certify
from freehorizon.certify.values import COLD, FreshSearch, FreshValue, ValueSamples, default_steps, fresh_values, plan_values

__all__ = [
    "COLD",
    "certify",
    "Certificates",
    "bellman_certificate",
    "clf_certificate",
    "m_convergence",
    "hitting_time_certificate",
    "BellmanReport",
    "CLFReport",
    "MConvergenceReport",
    "HittingTimeReport",
    "fresh_values",
    "plan_values",
    "default_steps",
    "FreshSearch",
    "FreshValue",
    "ValueSamples",
]
