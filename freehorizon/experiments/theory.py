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
from typing import TYPE_CHECKING, Sequence

import numpy as np

from freehorizon._checks import check_choice, check_int, check_scalar
from freehorizon.experiments._common import CAR_CASES, check_car_case
from freehorizon.progress import Progress, report

if TYPE_CHECKING:  # JAX is imported once the arguments are checked
    from freehorizon.certify import Certificates, MConvergenceReport
    from freehorizon.ilqr import Options
    from freehorizon.problem import Problem

WARM = ("cold", "previous")  # the rules of every horizon: from zero controls, or from the previous plan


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

    def summary(self) -> str:
        """The lines ``freehorizon solve pendulum|cartpole`` prints: the reference, then one row per T."""
        lines = [f"{self.system}: x0 = {self.x0}, reference T = {self.T_ref} (phi = 0): {self.J_ref:.6g} "
                 f"(zero-control start: {self.J_ref_cold:.6g})", "| T | transfer | LQR tail | total | phi(x_T) |",
                 "|---|---|---|---|---|"]
        lines += [f"| {r.T} | {r.transfer:.6g} | {r.tail:.4g} | {r.total:.6g} | {r.phi_T:.3g} |" for r in self.rows]
        lines.append(f"shortest T with total within {self.match_rtol:g} of the reference: {self.T_short}")
        return "\n".join(lines)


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
    from freehorizon.horizon import reference_problem, reference_solve
    from freehorizon.ilqr import solve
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


@dataclasses.dataclass(frozen=True)
class CertifySettings:
    """The checked arguments of :func:`certify_car` (made by :func:`certify_settings`)."""

    case: int
    T_max: int
    T_min: int
    warm: str
    every: int
    window: int | None


def certify_settings(case: int = 1, *, T_max: int = 150, T_min: int = 1, warm: str = "cold", every: int = 5,
                     window: int | None = None) -> CertifySettings:
    """Check :func:`certify_car`'s arguments (each error names its argument; JAX is not imported).

    T_max: the sweep's last horizon (also every fresh search's); T_min in [1, T_max]: its first
    (Theorem 1's M -> 0 needs 1). warm: the rule of every horizon, one of :data:`WARM`. every:
    the Bellman/CLF steps k = 0, every, 2 every, ...; window: fresh searches start at
    T* - k - 1 - window (None: at T = 1).
    """
    T_max = check_int(T_max, "T_max")
    if not (isinstance(T_min, int) and 1 <= T_min <= T_max):
        raise ValueError(f"`T_min` must lie in [1, `T_max` = {T_max}]; got {T_min!r}")
    window = None if window is None else check_int(window, "window", min=0)
    return CertifySettings(check_car_case(case), T_max, T_min, check_choice(warm, "warm", WARM),
                           check_int(every, "every"), window)


def certify_car(case: int | CertifySettings = 1, *, progress: Progress | None = None, **arguments) -> CarCertificates:
    """:func:`freehorizon.certify.certify` on ``car(case)``, timed: the rule is the certificates'
    (:data:`freehorizon.certify.COLD`) with ``warm`` and ``T_min``. ``case`` and ``arguments``
    are :func:`certify_settings`' (checked first), or ``case`` is what it returned."""
    from freehorizon.certify import COLD, certify
    from freehorizon.systems.car import car

    t_start = time.perf_counter()
    s = case if isinstance(case, CertifySettings) else certify_settings(case, **arguments)
    cert = certify(car(s.case), s.T_max, rule=dataclasses.replace(COLD, warm=s.warm, T_min=s.T_min), every=s.every,
                   window=s.window, progress=progress)
    return CarCertificates(s.case, cert, time.perf_counter() - t_start)


# ----------------------------------------------------------------------------- 2. M -> 0


DEFAULT_MS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001, 0.0003)


@dataclasses.dataclass(frozen=True)
class MConvergenceExperiment:
    """Theorem 1 on the car cases: ``cases[case]`` is that case's :class:`~freehorizon.certify.MConvergenceReport`."""

    cases: dict[int, MConvergenceReport]
    wall_s: float = 0.0  # the experiment's wall time in seconds, compilation included

    def summary(self) -> str:
        """The lines ``freehorizon experiment m-convergence`` prints: per case, J* then one line per M."""
        lines = []
        for c, r in self.cases.items():
            lines.append(f"case {c}: J* (T = {r.T_ref}) = {r.J_ref:.6g}")
            lines += [f"  M = {m:g}: T* = {t}, J^M = {j}, gap = {g}" for m, t, j, g in zip(r.M, r.T_star, r.J_M, r.gap)]
        return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class MConvergenceSettings:
    """The checked arguments of :func:`m_convergence_experiment` (made by :func:`m_convergence_settings`)."""

    cases: tuple[int, ...]
    Ms: tuple[float, ...]
    T_max: int
    T_ref: int
    warm: str
    rtol: float


def m_convergence_settings(cases: Sequence[int] = CAR_CASES, *, Ms: Sequence[float] = DEFAULT_MS, T_max: int = 150,
                           T_ref: int = 500, warm: str = "cold", rtol: float = 1e-2) -> MConvergenceSettings:
    """Check :func:`m_convergence_experiment`'s arguments (each error names its argument; JAX is not
    imported): car cases (at least one), levels M > 0 (at least one), horizons >= 1, ``warm`` one of
    :data:`WARM`, ``rtol`` >= 0."""
    cases = tuple(cases)
    if not cases or not set(cases) <= set(CAR_CASES):
        raise ValueError(f"`cases` must be car cases among {', '.join(map(str, CAR_CASES))}; got {list(cases)}")
    Ms = tuple(check_scalar(M, "Ms", positive=True) for M in Ms)
    if not Ms:
        raise ValueError("`Ms` must hold at least one level M > 0.")
    return MConvergenceSettings(cases, Ms, check_int(T_max, "T_max"), check_int(T_ref, "T_ref"),
                                check_choice(warm, "warm", WARM), check_scalar(rtol, "rtol", nonnegative=True))


def m_convergence_experiment(cases: Sequence[int] | MConvergenceSettings = CAR_CASES, *,
                             progress: Progress | None = None, **arguments) -> MConvergenceExperiment:
    """Theorem 1 on the car: :func:`freehorizon.certify.m_convergence` per case, every horizon by
    the certificates' rule (:data:`freehorizon.certify.COLD`) with ``warm``; its events go to
    ``progress``. ``cases`` and ``arguments`` are :func:`m_convergence_settings`' (checked first),
    or ``cases`` is what it returned."""
    from freehorizon.certify import COLD, m_convergence
    from freehorizon.systems.car import car

    t_start = time.perf_counter()
    s = cases if isinstance(cases, MConvergenceSettings) else m_convergence_settings(cases, **arguments)
    rule = dataclasses.replace(COLD, warm=s.warm)
    reports = {int(c): m_convergence(car(int(c)), s.Ms, T_max=s.T_max, T_ref=s.T_ref, rule=rule, rtol=s.rtol,
                                     progress=progress)
               for c in s.cases}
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

    def summary(self) -> str:
        """The lines ``freehorizon experiment discount`` prints: per beta, the starts that reach Omega_M."""
        return "\n".join(f"beta = {b:g}: {self.reached[b]}/{self.n_starts} starts reach Omega_M by T = {self.T_max}"
                         for b in self.betas)


@dataclasses.dataclass(frozen=True)
class DiscountSettings:
    """The checked arguments of :func:`discount_experiment` (made by :func:`discount_settings`)."""

    betas: tuple[float, ...]
    n_grid: int
    extent: float
    heading: float
    speed: float
    T_max: int
    grid_step: int


def discount_settings(betas: Sequence[float] = DEFAULT_BETAS, *, n_grid: int = 5, extent: float = 6.0,
                      heading: float = 0.0, speed: float = 0.0, T_max: int = 120,
                      grid_step: int = 10) -> DiscountSettings:
    """Check :func:`discount_experiment`'s arguments (each error names its argument; JAX is not imported).

    betas: discounts in (0, 1] (at least one). n_grid: points per axis (>= 2; cost grows as
    n_grid^2 len(betas)). extent: the grid spans offsets in [-extent, extent] metres on both
    axes (> 0). heading, speed: theta and v of every start (finite). grid_step >= 1, T_max >= grid_step.
    """
    betas = tuple(check_scalar(b, "betas", positive=True) for b in betas)
    if not betas or any(b > 1 for b in betas):
        raise ValueError(f"`betas` must be discounts in (0, 1] (at least one); got {list(betas)}")
    grid_step = check_int(grid_step, "grid_step")
    T_max = check_int(T_max, "T_max")
    if T_max < grid_step:
        raise ValueError(f"`T_max` must be >= `grid_step` ({grid_step}); got {T_max}")
    return DiscountSettings(betas, check_int(n_grid, "n_grid", min=2), check_scalar(extent, "extent", positive=True),
                            check_scalar(heading, "heading"), check_scalar(speed, "speed"), T_max, grid_step)


def discount_experiment(
    betas: Sequence[float] | DiscountSettings = DEFAULT_BETAS,
    *,
    options: Options | None = None,
    progress: Progress | None = None,
    **arguments,
) -> DiscountResult:
    """For each beta, run D-ACOCP from every start of an ``n_grid`` x ``n_grid`` grid around the car target.

    ``betas`` and ``arguments`` are :func:`discount_settings`' (checked first), or ``betas`` is
    what it returned. The search from each start is :func:`first_hitting_time` under
    ``Rule(grid_step=grid_step)`` (the paper's 10-step grid, each horizon warm-started from the
    previous grid solution), T <= T_max. progress: one event (stage "discount") per finished row
    of starts.
    """
    from freehorizon.horizon import Rule, acocp_cost, first_hitting_time
    from freehorizon.systems.car import TARGET, car

    t_start = time.perf_counter()
    s = betas if isinstance(betas, DiscountSettings) else discount_settings(betas, **arguments)
    betas, n_grid, extent, heading, speed, T_max, grid_step = (s.betas, s.n_grid, s.extent, s.heading, s.speed,
                                                                s.T_max, s.grid_step)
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