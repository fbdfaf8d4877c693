"""Experiments on the paper's theory: LQR-terminal sweeps, M -> 0 convergence, the discount.

1. :func:`lqr_sweep` (predecessor paper; Remark 1). For a linearly controllable system with
   phi = the LQR cost-to-go x'Px, solve FH-OCP at T in ``Ts`` and score each transfer by

       total(T) = transfer(T) + tail(T),   transfer = sum_{k<T} c(x_k, u_k),
       tail     = sum_{j<tail_steps} c(x'_j, pi(x'_j)),  x'_0 = x_T, x'_{j+1} = f(x'_j, pi(x'_j))

   (the LQR policy pi run on the nonlinear f), against FH-OCP at horizon ``T_ref`` = 150 with
   phi = 0. The reference is solved twice: from zero controls (:func:`freehorizon.reference_solve`'s
   start) and warm-started from the best transfer followed by its LQR tail, because from zero
   controls a swing-up reference can stay in the hanging local minimum.
2. :func:`m_convergence_experiment` (Theorem 1): :func:`freehorizon.certify.m_convergence` on car
   cases 1 and 2.
3. :func:`discount_experiment` (Section IV, final remark): for each beta, which car starts on a
   grid around the target reach Omega_M within T_max under D-ACOCP, and when.

Each returns a frozen dataclass (written by ``freehorizon.report.serialize.to_jsonable``) and
reports progress as :class:`freehorizon.progress.ProgressEvent` s; the figures are
:mod:`freehorizon.report.plots.theory`.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from freehorizon._checks import check_int
from freehorizon.certify import COLD, Certificates, MConvergenceReport, certify, m_convergence
from freehorizon.horizon import Rule, acocp_cost, first_hitting_time, reference_problem, reference_solve
from freehorizon.ilqr import Options, solve
from freehorizon.problem import Problem
from freehorizon.progress import Progress, report
from freehorizon.systems.car import TARGET, car


# ----------------------------------------------------------------------------- 1. LQR-terminal sweeps


@dataclasses.dataclass(frozen=True)
class SweepRow:
    """One horizon: transfer = sum c over the plan, tail = LQR closed-loop cost from x_T, phi_T = x_T'Px_T."""

    T: int
    transfer: float
    tail: float
    total: float
    phi_T: float
    iterations: int
    status: str


@dataclasses.dataclass(frozen=True)
class LQRSweep:
    """The LQR-terminal sweep of one system (see the module docstring).

    rows: one per T. J_ref_cold / J_ref_warm: the horizon-T_ref references (phi = 0) from zero
    controls and from the best transfer + LQR tail; J_ref = J_ref_warm (the branch that reaches
    the goal; J_ref_cold when no transfer had a finite total). ref_cold_final_state shows where
    the zero-control reference ends (near hanging on the pendulum and the cart-pole). T_short: the smallest T
    whose total is within ``match_rtol`` of J_ref (None if none); T_hit: the first T with
    phi(x_T) <= M.
    """

    system: str
    x0: tuple[float, ...]
    rows: tuple[SweepRow, ...]
    T_ref: int
    J_ref_cold: float
    J_ref_warm: float
    J_ref: float
    ref_cold_final_state: tuple[float, ...]
    tail_steps: int
    match_rtol: float
    T_short: int | None
    T_hit: int | None
    M: float
    wall_s: float = 0.0  # the sweep's wall time in seconds, compilation included


def lqr_sweep(
    problem: Problem,
    lqr,
    *,
    Ts: Sequence[int] = (5, 10, 15, 20, 25, 30, 40, 50, 60, 80, 100, 150),
    T_ref: int = 150,
    tail_steps: int = 500,
    match_rtol: float = 1e-3,
    capacity: int | None = None,
    options: Options | None = None,
    progress: Progress | None = None,
) -> LQRSweep:
    """Sweep T with phi = ``lqr.terminal_cost`` (``problem`` must use it) and score transfer + LQR tail.

    Args:
      problem: a Problem whose terminal cost is the LQR cost-to-go (e.g. ``systems.make("pendulum")``).
      lqr: its :class:`freehorizon.lqr.LQRTerminal` (for the tail policy).
      Ts: horizons to solve (each from zero controls), all below one ``capacity`` (default max(Ts)).
      T_ref: the reference horizon (phi = 0). tail_steps: the length of the LQR tail (>= 1).
      match_rtol: "reaches the long-horizon cost" means total <= (1 + match_rtol) J_ref.
    """
    from freehorizon.simulate import simulate

    t_start = time.perf_counter()
    Ts = tuple(sorted(int(t) for t in Ts))
    if not Ts or Ts[0] < 1:
        raise ValueError(f"`Ts` must be a non-empty sequence of horizons >= 1; got {Ts}")
    capacity = max(Ts) if capacity is None else int(capacity)
    rows, best, tails = [], None, {}
    for T in Ts:
        sol = solve(problem, T, options=options, capacity=capacity)
        run = simulate(problem, lqr.policy, tail_steps, x0=sol.xs[-1], jit=True)
        us_tail, costs = run.us, run.c
        beta_T = problem.beta**T
        tail = float(beta_T * np.sum(problem.beta ** np.arange(tail_steps) * costs))
        total = sol.running_cost + tail
        if not np.isfinite(total):
            total = tail = float("inf")
        rows.append(SweepRow(T, sol.running_cost, tail, total, sol.terminal_cost, sol.iterations, sol.status.name))
        tails[T] = (sol.us, us_tail)
        if np.isfinite(total) and (best is None or total < best[1]):
            best = (T, total)
        report(progress, "lqr sweep", len(rows), len(Ts), f"T={T} total={total:.6g}")
    ref_cold = reference_solve(problem, T_ref, options=options)
    J_ref_warm = float("inf")
    if best is not None:
        us_plan, us_tail = tails[best[0]]
        us_init = np.concatenate([us_plan, us_tail])[:T_ref]
        if us_init.shape[0] < T_ref:
            us_init = np.concatenate([us_init, np.zeros((T_ref - us_init.shape[0], problem.control_dim))])
        zero_phi = reference_problem(problem)
        J_ref_warm = solve(zero_phi, T_ref, us_init, options=options).total_cost
    # The swing-up branch is the infinite-horizon candidate: the zero-control reference may stay near
    # the hanging equilibrium, whose cost grows without bound with the horizon.
    J_ref = J_ref_warm if np.isfinite(J_ref_warm) else ref_cold.total_cost
    T_short = next((r.T for r in rows if r.total <= (1 + match_rtol) * J_ref), None)
    T_hit = next((r.T for r in rows if r.phi_T <= problem.M), None)
    return LQRSweep(problem.name, tuple(map(float, problem.x0)), tuple(rows), T_ref, ref_cold.total_cost, J_ref_warm,
                    J_ref, tuple(map(float, ref_cold.xs[-1])), tail_steps, match_rtol, T_short, T_hit, problem.M,
                    time.perf_counter() - t_start)


def system_sweep(name: str, *, wrap: bool | None = None, x0=None, **kwargs) -> LQRSweep:
    """:func:`lqr_sweep` on a registered LQR-terminal system: "pendulum", "pendulum-75deg", "cartpole".

    ``wrap``: the angle error in c, phi and the LQR tail wrapped to [-pi, pi] (True) or plain
    (False); default the system's own (the cart-pole wraps its pole angle, the pendulum does
    not: ``freehorizon.systems.cartpole``, ``pendulum``). ``x0``: another start,
    ``systems.make(name, x0=x0)`` with the LQR of that problem (:func:`freehorizon.lqr.lqr_terminal`).
    """
    from freehorizon import systems
    from freehorizon.lqr import lqr_terminal
    from freehorizon.systems import cartpole, pendulum

    if name not in ("pendulum", "pendulum-75deg", "cartpole"):
        raise ValueError(f"`name` must be 'pendulum', 'pendulum-75deg' or 'cartpole'; got {name!r}")
    if x0 is not None:
        problem = systems.make(name, x0=x0)
        return lqr_sweep(problem, lqr_terminal(problem), **kwargs)
    if wrap is None:
        problem = systems.make(name)
        wrap = bool(problem.running_cost.wrap)
    elif name == "cartpole":
        problem = cartpole.cartpole(wrap=wrap)
    else:
        problem = pendulum.pendulum("down" if name == "pendulum" else name.removeprefix("pendulum-"), wrap=wrap)
    module = cartpole.cartpole_lqr if name == "cartpole" else pendulum.pendulum_lqr
    return lqr_sweep(problem, module(problem.beta, wrap=wrap), **kwargs)


@dataclasses.dataclass(frozen=True)
class CarCertificates:
    """:func:`freehorizon.certify.certify` on a car case, with its wall time (compilation included)."""

    case: int
    certificates: Certificates
    wall_s: float

    def as_dict(self) -> dict:
        """The certificates' summary (:meth:`~freehorizon.certify.Certificates.as_dict`) and ``wall_s``."""
        return {**self.certificates.as_dict(), "wall_s": self.wall_s}

    def summary(self) -> str:
        """The lines ``freehorizon certify car`` prints: T*, J^M, then PASS/FAIL per certificate."""
        cert = self.certificates
        lines = [f"car case {self.case}: T* = {cert.T_star}, J^M = {cert.J_M} (rule {cert.rule})"]
        for name in ("bellman", "clf", "hitting_time", "m_convergence"):
            rep = getattr(cert, name)
            lines.append(f"  {name}: {'-' if rep is None else ('PASS' if rep.passed else 'FAIL')}"
                         f"{'' if rep is None else ' - ' + rep.message}")
        return "\n".join(lines)


def certify_car(case: int = 1, *, T_max: int = 150, rule: Rule = COLD, every: int = 5, window: int | None = None,
                progress: Progress | None = None) -> CarCertificates:
    """:func:`freehorizon.certify.certify` on ``car(case)`` to ``T_max`` under ``rule``, timed."""
    t_start = time.perf_counter()
    cert = certify(car(case), T_max, rule=rule, every=every, window=window, progress=progress)
    return CarCertificates(case, cert, time.perf_counter() - t_start)


# ----------------------------------------------------------------------------- 2. M -> 0


DEFAULT_MS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001, 0.0003)


@dataclasses.dataclass(frozen=True)
class MConvergenceExperiment:
    """Theorem 1 on the car cases: ``cases[case]`` is that case's :class:`~freehorizon.certify.MConvergenceReport`."""

    cases: dict[int, MConvergenceReport]
    wall_s: float = 0.0  # the experiment's wall time in seconds, compilation included


def m_convergence_experiment(cases: Sequence[int] = (1, 2), *, Ms: Sequence[float] = DEFAULT_MS, T_max: int = 150,
                             T_ref: int = 500, rule: Rule = COLD, rtol: float = 1e-2,
                             progress: Progress | None = None) -> MConvergenceExperiment:
    """Theorem 1 on the car: :func:`freehorizon.certify.m_convergence` per case under ``rule``
    (default: every horizon from zero controls); its events go to ``progress``."""
    t_start = time.perf_counter()
    reports = {int(c): m_convergence(car(int(c)), Ms, T_max=T_max, T_ref=T_ref, rule=rule, rtol=rtol, progress=progress)
               for c in cases}
    return MConvergenceExperiment(reports, time.perf_counter() - t_start)


# ----------------------------------------------------------------------------- 3. the discount


DEFAULT_BETAS = (1.0, 0.999, 0.99, 0.97, 0.95)


@dataclasses.dataclass(frozen=True)
class DiscountResult:
    """Region of attraction of D-ACOCP on the car, per beta.

    offsets [n_grid]: the grid of (dx, dy) offsets from the target (metres), the same on both
    axes; starts are x0 = (10 + dx, 5 + dy, heading, speed). T_star[beta][i][j]: the grid
    first-hitting time at (dx = offsets[j], dy = offsets[i]), None when Omega_M is not reached by
    T_max. reached[beta]: how many starts reach.
    """

    betas: tuple[float, ...]
    offsets: tuple[float, ...]
    heading: float
    speed: float
    T_max: int
    grid_step: int
    T_star: dict
    J_M: dict
    reached: dict
    n_starts: int
    wall_s: float = 0.0  # the experiment's wall time in seconds, compilation included


def discount_experiment(
    betas: Sequence[float] = DEFAULT_BETAS,
    *,
    n_grid: int = 5,
    extent: float = 6.0,
    heading: float = 0.0,
    speed: float = 0.0,
    T_max: int = 120,
    grid_step: int = 10,
    options: Options | None = None,
    progress: Progress | None = None,
) -> DiscountResult:
    """For each beta, run D-ACOCP from every start of an ``n_grid`` x ``n_grid`` grid around the car target.

    Args:
      betas: discounts in (0, 1]. n_grid: points per axis (>= 2; cost grows as n_grid^2 len(betas)).
      extent: the grid spans offsets in [-extent, extent] metres on both axes.
      heading, speed: theta and v of every start (default: at rest, facing +x).
      T_max, grid_step: the search is :func:`first_hitting_time` under ``Rule(grid_step=grid_step)``
        (the paper's 10-step grid, each horizon warm-started from the previous grid solution), T <= T_max.
      progress: one event (stage "discount") per finished row of starts.
    """
    t_start = time.perf_counter()
    n_grid = check_int(n_grid, "n_grid", min=2)
    betas = tuple(float(b) for b in betas)
    offsets = tuple(float(v) for v in np.linspace(-extent, extent, n_grid))
    T_star, J_M, reached = {}, {}, {}
    for beta in betas:
        Tm, Jm = [], []
        for dy in offsets:
            row_T, row_J = [], []
            for dx in offsets:
                x0 = np.array([TARGET[0] + dx, TARGET[1] + dy, heading, speed])
                p = car(x0=x0, beta=beta)
                if p.in_terminal_set(x0):
                    row_T.append(0), row_J.append(acocp_cost(0.0, p.phi(x0), 0, p.beta, p.M))
                    continue
                r = first_hitting_time(p, T_max, rule=Rule(grid_step=grid_step), options=options)
                row_T.append(r.T_star), row_J.append(r.J_M)
            Tm.append(row_T), Jm.append(row_J)
            report(progress, "discount", len(T_star) * n_grid + len(Tm), len(betas) * n_grid,
                   f"beta={beta:g} row {len(Tm)}/{n_grid}")
        T_star[beta], J_M[beta] = Tm, Jm
        reached[beta] = int(sum(t is not None for row in Tm for t in row))
    return DiscountResult(betas, offsets, float(heading), float(speed), int(T_max), int(grid_step), T_star, J_M,
                          reached, n_grid * n_grid, time.perf_counter() - t_start)