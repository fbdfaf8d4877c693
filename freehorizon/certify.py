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
:func:`first_hitting_time` search from xs[k+1] with the rule the caller names (``warm``,
``T_min``), not warm-started from the plan. Each fresh search costs up to T* iLQR solves, so the
steps k are subsampled (``steps``; default every 5th step) and a ``window`` may restrict the
fresh search to horizons T >= (T* - k - 1) - window (a windowed search certifies J^M restricted
to those horizons; say so when you report it). All fresh searches share one ``T_max`` and so
one compiled program.

**Rules.** x^T (and so T* and J^M) is defined only with the rule that initializes each horizon
(see :mod:`freehorizon.horizon`). The certificates pass the rule through and record it; the
report of each says which rule produced its numbers.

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

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np

from freehorizon.horizon import HorizonResult, first_hitting_time
from freehorizon.ilqr import Options, Solution
from freehorizon.problem import Problem


def _costs(problem: Problem, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """c(xs[k], us[k]) for k < T, undiscounted: [T]."""
    import jax
    import jax.numpy as jnp

    return np.asarray(jax.vmap(problem.running_cost)(jnp.asarray(xs[:-1]), jnp.asarray(us)))


def plan_values(problem: Problem, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """V_k = sum_{j>=k} beta^(j-k) c_j + beta^(T-k) max(phi(x_T), M) along a plan: [T+1]."""
    c = _costs(problem, xs, us)
    T = us.shape[0]
    V = np.empty(T + 1)
    V[T] = max(problem.phi(xs[T]), problem.M)
    for k in range(T - 1, -1, -1):
        V[k] = c[k] + problem.beta * V[k + 1]
    return V


@dataclasses.dataclass(frozen=True)
class FreshValue:
    """J^M(x) from a fresh search: k (the plan step of x), T_star (None: Omega_M not reached), J_M."""

    k: int
    T_star: int | None
    J_M: float | None
    x: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class ValueSamples:
    """Fresh AC-OCP values at xs[k+1] for the sampled steps k, with the rule that produced them.

    steps [S]; V [T*+1] the plan values; c [T*] the stage costs; fresh: one FreshValue per step
    (for x = xs[k+1]); rule: a description of the search (warm, T_min/window, T_max).
    """

    steps: tuple[int, ...]
    V: tuple[float, ...]
    c: tuple[float, ...]
    fresh: tuple[FreshValue, ...]
    rule: dict
    T_star: int
    beta: float


def default_steps(T_star: int, every: int = 5) -> tuple[int, ...]:
    """k = 0, every, 2 every, ... and T* - 2 (the last step whose successor is outside Omega_M)."""
    ks = set(range(0, max(T_star - 1, 1), every))
    if T_star >= 2:
        ks.add(T_star - 2)
    return tuple(sorted(ks))


def fresh_values(
    problem: Problem,
    result: HorizonResult,
    *,
    steps: Sequence[int] | None = None,
    T_max: int | None = None,
    warm: str = "cold",
    window: int | None = None,
    options: Options | None = None,
    progress: Callable[[int], None] | None = None,
) -> ValueSamples:
    """Solve AC-OCP afresh from xs[k+1] for each k in ``steps`` (default :func:`default_steps`).

    ``warm`` is the rule of every fresh search (passed to :func:`first_hitting_time`); ``window``
    None searches T = 1, 2, ... (the full first-hitting-time search), an integer searches
    T >= max(1, T* - k - 1 - window). ``T_max`` (default ``result.T_max``) is shared by all
    searches, so they compile once.
    """
    _check_result(result)
    sol = result.solution
    T_star = int(result.T_star)
    steps = default_steps(T_star) if steps is None else tuple(sorted(int(k) for k in steps))
    if any(k < 0 or k >= T_star - 1 for k in steps) and T_star > 1:
        raise ValueError(f"`steps` must lie in [0, T* - 2] = [0, {T_star - 2}]; got {steps}")
    T_max = int(result.T_max if T_max is None else T_max)
    V = plan_values(problem, sol.xs, sol.us)
    c = _costs(problem, sol.xs, sol.us)
    fresh = []
    for k in steps:
        x_next = sol.xs[k + 1]
        remaining = T_star - k - 1
        T_min = 1 if window is None else max(1, remaining - int(window))
        T_hi = max(T_max, T_min)
        r = first_hitting_time(problem.replace(x0=x_next), T_hi, T_min=T_min, warm=warm, options=options)
        fresh.append(FreshValue(k, r.T_star, r.J_M, tuple(float(v) for v in x_next)))
        if progress is not None:
            progress(k)
    rule = {"warm": warm, "window": window, "T_max": T_max, "search": "first_hitting_time(mode='exact')"}
    return ValueSamples(steps, tuple(V), tuple(c), tuple(fresh), rule, T_star, problem.beta)


def _check_result(result: HorizonResult) -> None:
    if not isinstance(result, HorizonResult):
        raise TypeError(f"`result` must be a freehorizon.HorizonResult; got {type(result).__name__}")
    if result.T_star is None:
        raise ValueError(f"`result` did not reach Omega_M ({result.status.name}): there is no plan to certify.")


# ----------------------------------------------------------------------------- reports


@dataclasses.dataclass(frozen=True)
class BellmanReport:
    """Lemma 3 along the plan. residual[i] = V_k - (c_k + beta J^M_fresh(xs[k+1])) for k = steps[i].

    passed: every |residual| <= rtol * V_k (and every fresh search reached Omega_M).
    """

    steps: tuple[int, ...]
    V: tuple[float, ...]
    backup: tuple[float, ...]
    residual: tuple[float, ...]
    relative: tuple[float, ...]
    fresh_T_star: tuple[int | None, ...]
    rtol: float
    passed: bool
    rule: dict

    @property
    def max_relative(self) -> float:
        return max(self.relative) if self.relative else 0.0

    @property
    def message(self) -> str:
        if self.passed:
            return f"Bellman equation holds at {len(self.steps)} steps (max relative residual {self.max_relative:.2e})."
        return (
            f"Bellman residual above rtol = {self.rtol:g} (max relative {self.max_relative:.3g}): either the plan "
            "is not optimal (e.g. a perturbed control) or the fresh searches find another branch under the rule "
            f"{self.rule}; compare fresh_T_star with T* - k - 1."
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
                         samples.rule)


@dataclasses.dataclass(frozen=True)
class CLFReport:
    """CLF decrease along the closed loop: values [J^M(x0)] + [J^M_fresh(xs[k+1]) for k in steps].

    points: the plan steps of the values (0, then k + 1); decrease[i] = values[i] - values[i+1].
    passed: every decrease > -rtol * values[i] (strict up to round-off) and every search reached.
    """

    points: tuple[int, ...]
    values: tuple[float, ...]
    decrease: tuple[float, ...]
    rtol: float
    passed: bool
    rule: dict

    @property
    def message(self) -> str:
        if self.passed:
            return f"J^M decreases strictly along the closed loop (smallest decrease {min(self.decrease, default=0):.4g})."
        return (
            "J^M does not decrease along the closed loop at some step: the plan is not the AC-OCP optimum, or "
            f"(beta < 1) the discounted value is not a Lyapunov function there. Rule: {self.rule}."
        )


def clf_certificate(problem: Problem, result: HorizonResult, *, samples: ValueSamples | None = None,
                    rtol: float = 1e-6, **fresh_kwargs) -> CLFReport:
    """J^M strictly decreases along the plan until Omega_M is entered (shares ``samples``)."""
    samples = fresh_values(problem, result, **fresh_kwargs) if samples is None else samples
    points = [0] + [fv.k + 1 for fv in samples.fresh]
    values = [float(result.J_M)] + [float("inf") if fv.J_M is None else fv.J_M for fv in samples.fresh]
    dec = [values[i] - values[i + 1] for i in range(len(values) - 1)]
    ok = bool(np.all(np.isfinite(values))) and all(d > -rtol * abs(values[i]) for i, d in enumerate(dec))
    return CLFReport(tuple(points), tuple(values), tuple(dec), rtol, bool(ok), samples.rule)


@dataclasses.dataclass(frozen=True)
class MConvergenceReport:
    """Theorem 1: J^M(x0) for each M (decreasing), against the reference J* (horizon T_ref, phi = 0).

    M, T_star, J_M: per M (T_star/J_M None when not reached within T_max); gap = J_M - J_ref.
    passed: the smallest M was reached and |gap| <= rtol * |J_ref| there.
    """

    M: tuple[float, ...]
    T_star: tuple[int | None, ...]
    J_M: tuple[float | None, ...]
    gap: tuple[float | None, ...]
    J_ref: float
    T_ref: int
    rtol: float
    passed: bool
    rule: dict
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
                  warm: str = "cold", J_ref: float | None = None, rtol: float = 1e-2,
                  options: Options | None = None, progress=None,
                  sweep: HorizonResult | None = None) -> MConvergenceReport:
    """J^M(x0) for a decreasing sequence of M, against the horizon-``T_ref`` reference (Theorem 1).

    Under the cold rule FH-OCP at T does not depend on M, so one sweep T = 1..T_max
    (``first_hitting_time(..., stop_at_hit=False)`` at the smallest M) gives T*(M) = min{T: phi(x^T_T)
    <= M} and J^M for every M at once. Under ``warm="previous"`` the chain is the same for every M too.
    """
    from freehorizon.horizon import reference_solve

    Ms = tuple(float(m) for m in Ms)
    if not Ms or any(m <= 0 for m in Ms):
        raise ValueError(f"`Ms` must be a non-empty sequence of positive numbers; got {Ms}")
    Ms = tuple(sorted(Ms, reverse=True))
    if sweep is None:
        sweep = first_hitting_time(problem.replace(M=Ms[-1]), T_max, warm=warm, stop_at_hit=False, options=options,
                                   progress=progress)
    if J_ref is None:
        J_ref = reference_solve(problem, T_ref, options=options).total_cost
    Ts, Js, gaps = [], [], []
    for M in Ms:
        hit = next((row for row in sweep.table if row.phi_T <= M and np.isfinite(row.J_T)), None)
        if hit is None:
            Ts.append(None), Js.append(None), gaps.append(None)
            continue
        J = hit.running + problem.beta**hit.T * max(hit.phi_T, M)
        Ts.append(hit.T), Js.append(J), gaps.append(J - J_ref)
    ok = gaps[-1] is not None and abs(gaps[-1]) <= rtol * abs(J_ref)
    rule = {"warm": warm, "T_min": 1, "T_max": T_max, "search": "first_hitting_time(stop_at_hit=False)"}
    return MConvergenceReport(Ms, tuple(Ts), tuple(Js), tuple(gaps), float(J_ref), T_ref, rtol, bool(ok), rule,
                              tuple(r.phi_T for r in sweep.table), tuple(r.running for r in sweep.table))


@dataclasses.dataclass(frozen=True)
class HittingTimeReport:
    """Lemma 2: J^M(T) = sum beta^k c + beta^T max(phi, M) of FH-OCP at each feasible T in the range.

    T, J_M_T: every feasible horizon (phi(x^T_T) <= M) of the sweep; T_star, J_star: the first hit;
    T_best, J_best: the cheapest feasible T. passed: J_star <= J_best + rtol * |J_star|.
    """

    T: tuple[int, ...]
    J_M_T: tuple[float, ...]
    T_star: int | None
    J_star: float | None
    T_best: int | None
    J_best: float | None
    rtol: float
    passed: bool
    rule: dict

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


def hitting_time_certificate(problem: Problem, T_max: int, *, T_min: int = 1, warm: str = "cold",
                             rtol: float = 1e-9, options: Options | None = None,
                             progress=None, sweep: HorizonResult | None = None) -> HittingTimeReport:
    """Lemma 2 on T = T_min..T_max: solves every horizon (``stop_at_hit=False``) under the rule ``warm``.

    ``sweep`` reuses such a sweep instead of solving one.
    """
    if sweep is None:
        sweep = first_hitting_time(problem, T_max, T_min=T_min, warm=warm, stop_at_hit=False, options=options,
                                   progress=progress)
    feas = [(row.T, row.running + problem.beta**row.T * max(row.phi_T, problem.M)) for row in sweep.table
            if row.phi_T <= problem.M and np.isfinite(row.J_T)]
    rule = {"warm": warm, "T_min": T_min, "T_max": T_max, "search": "first_hitting_time(stop_at_hit=False)"}
    if not feas:
        return HittingTimeReport((), (), None, None, None, None, rtol, False, rule)
    T_star, J_star = feas[0]
    T_best, J_best = min(feas, key=lambda t: t[1])
    ok = J_star <= J_best + rtol * abs(J_star)
    return HittingTimeReport(tuple(t for t, _ in feas), tuple(j for _, j in feas), T_star, J_star, T_best, J_best,
                             rtol, bool(ok), rule)


def perturbed(result: HorizonResult, problem: Problem, du0, *, options: Options | None = None) -> HorizonResult:
    """A deliberately wrong plan: ``result`` with us[0] += du0 and xs, costs re-rolled (for tests)."""
    import jax.numpy as jnp

    sol = result.solution
    us = np.array(sol.us)
    us[0] = us[0] + np.asarray(du0, dtype=np.float64)
    xs = [np.asarray(sol.xs[0])]
    for u in us:
        xs.append(np.asarray(problem.dynamics(jnp.asarray(xs[-1]), jnp.asarray(u))))
    xs = np.stack(xs)
    c = _costs(problem, xs, us)
    running = float(np.sum(problem.beta ** np.arange(len(c)) * c))
    phi = problem.phi(xs[-1])
    new = dataclasses.replace(sol, xs=xs, us=us, running_cost=running, terminal_cost=phi,
                              total_cost=running + problem.beta**sol.T * phi)
    J_M = running + problem.beta**sol.T * max(phi, problem.M)
    return dataclasses.replace(result, solution=new, J_M=J_M)



# ----------------------------------------------------------------------------- all at once


@dataclasses.dataclass(frozen=True)
class Certificates:
    """Every certificate of one problem, from one sweep T = T_min..T_max under one rule.

    T_star, J_M: the first hit; bellman, clf, hitting_time, m_convergence: the reports
    (m_convergence is None when T_min > 1, since it needs every horizon from 1).
    """

    problem: str
    T_star: int | None
    J_M: float | None
    rule: dict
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


def certify(problem: Problem, T_max: int, *, T_min: int = 1, warm: str = "cold",
            steps: Sequence[int] | None = None, every: int = 5, window: int | None = None,
            Ms: Sequence[float] = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001), T_ref: int = 500,
            options: Options | None = None, progress: Callable[[str], None] | None = None) -> Certificates:
    """Solve AC-OCP under the rule (``warm``, ``T_min``) with one sweep to ``T_max`` and run every certificate.

    The sweep (``first_hitting_time(..., stop_at_hit=False)``) gives T*, the plan, Lemma 2 and (when
    T_min = 1) Theorem 1 for every M in ``Ms`` that is reached; the Bellman and CLF certificates
    re-solve AC-OCP afresh from xs[k+1] at ``steps`` (default k = 0, every, 2 every, ..., T* - 2).
    """
    note = progress or (lambda label: None)
    note("sweep T = %d..%d (%s)" % (T_min, T_max, warm))
    sweep = first_hitting_time(problem, T_max, T_min=T_min, warm=warm, stop_at_hit=False, options=options)
    ht = hitting_time_certificate(problem, T_max, T_min=T_min, warm=warm, sweep=sweep)
    mc = None
    if T_min == 1:
        note("reference T = %d" % T_ref)
        mc = m_convergence(problem, Ms, T_max=T_max, T_ref=T_ref, warm=warm, options=options, sweep=sweep)
    bell = clf = None
    if sweep.T_star is not None and sweep.T_star >= 2:
        ks = default_steps(sweep.T_star, every) if steps is None else steps
        note("fresh AC-OCP from %d states" % len(ks))
        samples = fresh_values(problem, sweep, steps=ks, T_max=T_max, warm=warm, window=window, options=options)
        bell = bellman_certificate(problem, sweep, samples=samples)
        clf = clf_certificate(problem, sweep, samples=samples)
    rule = {"warm": warm, "T_min": T_min, "T_max": T_max, "window": window}
    return Certificates(problem.name, sweep.T_star, sweep.J_M, rule, bell, clf, ht, mc)
