"""MuJoCo experiments: the fish and the swimmers as AC-OCP, T* by the first-hitting-time search.

For a MujocoSystem with Omega_M = {phi <= M}:

    T* = min {T : phi(x^T_T) <= M},   x^T the FH-OCP solution at horizon T (iLQR)

found in two passes (a 1-step scan over thousands of physics steps is not affordable on 2 cores):
a coarse pass on the grid T = g, 2g, ... (``Rule(grid_step=g)``, each T warm-started from the
previous grid solution padded with zeros, the authors' procedure), then an exact pass
T = T_grid - g + 1 .. T_grid at 1-step resolution (``Rule(T_min=T_grid - g + 1,
restart_every=0)``) whose first horizon is warm-started from the last grid miss (the solution at
T_grid - g, padded with zeros) and every later one from its predecessor: the grid chain continued
at a 1-step stride. T* is exact relative to that rule (every horizon of the pass is solved and
checked); when the pass finds no hit below T_grid the grid solution's T_grid is T* under the grid
rule and is reported as such. Both passes checkpoint every horizon in the results folder
(``checkpoint_dir``), so a killed run resumes with the identical result.

:func:`sweep` returns a :class:`SweepResult`; :func:`no_terminal_cost` and :func:`diagnose_step`
return plain dicts. The figure is :func:`freehorizon.report.plots.mujoco.plot_sweep`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import importlib
from typing import TYPE_CHECKING

import numpy as np

from freehorizon._checks import check_bool, check_int
from freehorizon.progress import Progress

if TYPE_CHECKING:  # JAX (and MuJoCo) are imported once the arguments are checked
    from freehorizon.horizon import HorizonResult, HorizonStatus
    from freehorizon.ilqr import Options, Solution

# The registered MuJoCo systems: the factory in freehorizon.systems.<name>, its first argument and its values.
SYSTEMS = {"fish": ("case", (1, 2)), "swimmer": ("links", (3, 6))}


@dataclasses.dataclass(frozen=True)
class SystemSpec:
    """A registered MuJoCo system, its arguments checked (each error names its argument) before
    MuJoCo or JAX is imported; :meth:`build` makes it (``freehorizon.systems.<name>.<name>``).

    name: "fish" or "swimmer". first: its first argument (:data:`SYSTEMS`: the fish's case 1 or
    2, the swimmer's links 3 or 6). substeps: physics steps per control step (>= 1). threads:
    worker processes for derivatives and line searches (>= 1; None: the CPUs). seed_padding,
    squash: the factory's warm-start padding and control map.
    """

    name: str
    first: int
    substeps: int
    threads: int | None = None
    seed_padding: bool = False
    squash: bool = False

    def __post_init__(self):
        if self.name not in SYSTEMS:
            raise ValueError(f"`name` must be one of {', '.join(map(repr, SYSTEMS))}; got {self.name!r}")
        argument, values = SYSTEMS[self.name]
        if self.first not in values:
            raise ValueError(f"`{argument}` must be {' or '.join(map(str, values))}; got {self.first!r}")
        check_int(self.substeps, "substeps")
        if self.threads is not None:
            check_int(self.threads, "threads")
        check_bool(self.seed_padding, "seed_padding")
        check_bool(self.squash, "squash")

    def build(self):
        """The system: ``freehorizon.systems.<name>.<name>(first, substeps=..., threads=..., ...)``."""
        factory = getattr(importlib.import_module(f"freehorizon.systems.{self.name}"), self.name)
        return factory(self.first, substeps=self.substeps, threads=self.threads, seed_padding=self.seed_padding,
                       squash=self.squash)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Settings of the MuJoCo sweeps.

    The stopping rule is the one for finite-difference derivatives
    (:class:`freehorizon.ilqr.Options`): a horizon is CONVERGED once ``rtol_window``
    consecutive accepted steps each lowered J by less than ``rtol`` relative *and* were
    predicted by the model to lower it by less than that, or once the plan is stationary.
    Forward differences give A to ~3e-5 relative, so the model's slope is exact to ~1e-5
    relative and the default rtol = gtol = 1e-12 of :class:`Options` can never be met; 1e-6
    asks for a plan whose steps no longer change J in its sixth digit. Rows record the status.

    Attributes:
      grid_step: spacing of the coarse pass's horizons, in control steps (1..100).
      T_max: largest horizon searched, in control steps (>= grid_step).
      exact: whether to run the 1-step pass below the grid hit (a bool).
      max_iter: iLQR iterations per horizon, the budget (10..1000).
      rtol: relative cost decrease below which a step counts as small (1e-8..1e-4).
      rtol_window: consecutive small accepted steps that stop a horizon (1..10).
      gtol: stationarity tolerance, dimensionless (1e-8..1e-4): stop when the model's
        first-order decrease -sum k'Qu is at most gtol (1 + |J|).
      anderson: depth of Anderson acceleration of the accepted steps (0..10; 0, the default,
        turns it off; :class:`freehorizon.ilqr.Options`).
    """

    grid_step: int = 25
    T_max: int = 400
    exact: bool = True
    max_iter: int = 100
    rtol: float = 1e-6
    rtol_window: int = 3
    gtol: float = 1e-6
    anderson: int = 0

    def __post_init__(self):
        check_int(self.grid_step, "grid_step")
        check_int(self.T_max, "T_max", min=self.grid_step)  # the grid pass's first horizon
        check_bool(self.exact, "exact")
        self.options()  # the iLQR options check their fields, each error naming it

    def options(self) -> Options:
        """The iLQR Options of every horizon of the sweep."""
        from freehorizon.ilqr import Options

        return Options(max_iter=self.max_iter, rtol=self.rtol, rtol_window=self.rtol_window, gtol=self.gtol,
                       anderson=self.anderson)


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """The two passes of :func:`sweep`.

    grid: the grid pass. exact: the 1-step pass below the grid hit (None when it did not run:
    no grid hit, ``config.exact`` off or a grid step of 1). The result (``T_star``, ``J_M``,
    ``status``, ``solution``) is the exact pass's when it hit, else the grid pass's
    (``exact_missed``: the exact pass ran and found no hit below T_grid, so T_grid stands).
    """

    name: str
    dt: float  # seconds per control step
    M: float
    grid: HorizonResult
    exact: HorizonResult | None
    seconds: float

    @property
    def exact_missed(self) -> bool:
        return self.exact is not None and self.exact.T_star is None

    @property
    def final(self) -> HorizonResult:
        """The pass whose T* is the result."""
        return self.grid if self.exact is None or self.exact_missed else self.exact

    @property
    def T_grid(self) -> int | None:
        return self.grid.T_star

    @property
    def T_star(self) -> int | None:
        return self.final.T_star

    @property
    def J_M(self) -> float | None:
        return self.final.J_M

    @property
    def status(self) -> HorizonStatus:
        return self.final.status

    @property
    def solution(self) -> Solution:
        """The FH-OCP solution at T* (at the last grid T when no pass hit)."""
        return self.final.solution

    def summary(self, grid_step: int) -> str:
        """The lines ``freehorizon solve fish|swimmer`` prints (``grid_step``: the grid pass's spacing)."""
        return "\n".join([
            f"{self.name} (control step {self.dt:g} s): status {self.status.name}",
            f"  T* grid ({grid_step}-step)  {self.T_grid}",
            f"  T* (1-step)          {self.T_star}",
            f"  J^M                  {self.J_M}",
            f"  seconds              {self.seconds:.0f}",
        ])

    def as_dict(self) -> dict:
        """The result file's fields: settings, T* of both passes, their rows, the plan (us, xs)."""
        return dict(
            name=self.name, dt=self.dt, M=self.M, T_grid=self.T_grid, J_M_grid=self.grid.J_M,
            grid=[r.as_dict() for r in self.grid.table],
            exact=[] if self.exact is None else [r.as_dict() for r in self.exact.table],
            T_star=self.T_star, J_M=self.J_M, status=self.status, exact_missed=self.exact_missed,
            us=np.asarray(self.solution.us), xs=np.asarray(self.solution.xs), seconds=self.seconds,
        )


def _relabel(progress: Progress | None, stage: str) -> Progress | None:
    """The search's events under the pass's name (``"grid pass"``, ``"exact pass"``)."""
    if progress is None:
        return None
    return lambda event: progress(dataclasses.replace(event, stage=stage))


def sweep(system, *, config: SweepConfig | None = None, out: str | Path | None = None,
          progress: Progress | None = None) -> SweepResult:
    """Coarse then exact first-hitting-time search on ``system`` (any System).

    ``out``: results folder for checkpoints (``grid/``, ``exact/``). ``progress`` receives each
    horizon's :class:`ProgressEvent` with stage ``"grid pass"`` or ``"exact pass"``.
    """
    from freehorizon.horizon import Rule, first_hitting_time
    from freehorizon.horizon.checkpoint import stored_controls

    config = SweepConfig() if config is None else config
    options = config.options()
    t0 = time.perf_counter()
    folder = None if out is None else Path(out)
    grid = first_hitting_time(system, config.T_max, rule=Rule(grid_step=config.grid_step), options=options,
                              checkpoint_dir=_subfolder(folder, "grid"), progress=_relabel(progress, "grid pass"))
    exact = None
    if grid.T_star is not None and config.exact and config.grid_step > 1:
        lo = max(1, grid.T_star - config.grid_step + 1)
        us_miss = None  # the grid chain's last miss starts the pass (none when lo is the first T)
        if any(r.T == lo - 1 for r in grid.table):
            if folder is not None:
                us_miss = stored_controls(folder / "grid", lo - 1, system.control_dim)  # verified
            else:  # no checkpoints: re-solve the chain's last miss
                us_miss = _grid_solution(system, lo - 1, config, options)
        exact = first_hitting_time(system, grid.T_star, rule=Rule(T_min=lo, restart_every=0), us_init=us_miss,
                                   options=options, checkpoint_dir=_subfolder(folder, "exact"),
                                   progress=_relabel(progress, "exact pass"))
    return SweepResult(str(getattr(system, "name", "system")), float(getattr(system, "dt", 1.0)), float(system.M),
                       grid, exact, time.perf_counter() - t0)


def _subfolder(folder: Path | None, name: str) -> Path | None:
    return None if folder is None else folder / name


def _grid_solution(system, T, config, options) -> np.ndarray:
    from freehorizon.horizon import Rule, first_hitting_time

    g = first_hitting_time(system, T, rule=Rule(grid_step=config.grid_step), stop_at_hit=False, options=options)
    return np.asarray(g.solution.us)


def no_terminal_cost(system, T: int, *, max_iter: int = 100) -> dict:
    """The paper's claim: without phi a long horizon "does not converge". Solve FH-OCP at T with
    phi = 0 and report the iLQR status, cost trace and where the torso/nose ends (distance to the
    target's point term)."""
    from freehorizon.ilqr import Options

    free = system.replace(terminal_cost=dataclasses.replace(system.terminal_cost, terms=tuple(
        dataclasses.replace(t, W=0.0 * t.W) for t in system.terminal_cost.terms)))
    t0 = time.perf_counter()
    sol = free.solve(T, options=Options(max_iter=max_iter))
    with_phi = system.phi(sol.xs[-1])
    return dict(
        name=system.name, T=T, status=sol.status.name, iterations=sol.iterations,
        running_cost=sol.running_cost, trace=[r.cost for r in sol.trace],
        phi_of_final_state=with_phi, in_terminal_set=bool(with_phi <= system.M),
        seconds=time.perf_counter() - t0,
    )


def diagnose_step(system, T: int, *, iterations: int = 8, alphas=(1.0, 0.5, 0.25, 0.125, 1 / 16, 1 / 32, 1 / 64, 1 / 128),
                  mu: float = 0.0, h: float = 1e-3) -> dict:
    """Why iLQR's line search takes short steps: measurements at a mid-solve plan (beta = 1).

    Solves FH-OCP at T for ``iterations`` iLQR iterations from the system's initial guess; at that plan
    (xs, us) runs one backward pass (regularization ``mu``) and measures, for each alpha:

        decrease      J - J(alpha), the closed-loop trial u = us + alpha k + K (x (-) xs)
        predicted     -(alpha d1 + alpha^2 d2 / 2), the model's decrease (the Armijo reference)
        lin_error     max_k |dx_k - dx_k^lin| / max_k |dx_k|: the trial's state deviations against
                      the linear model's prediction of them (same policy, dx^lin_{k+1} = A dx^lin + B du^lin)
        one_step      max_k |dx_{k+1} - (A dx_k + B du_k)| / |dx_{k+1}| along the true trial
        max_du        the largest control change of the trial

    and the curvature of J along the full step's (alpha = 1) linear-model control change du:
    ``true`` by a second difference of J(us + t du) with step h, ``gauss_newton`` = the model's
    sum dx'cxx dx + du'cuu du + dx_T'pxx dx_T (the dynamics' curvature is what it leaves out),
    ``linear_ctrl`` = the true curvature along the path that is linear in ctrl = sigma(u) (the
    squash's own curvature removed; the control cost still on u). ``alpha_star`` = -d1 / true is
    the best step along the Gauss-Newton direction if J were quadratic with the true curvature.
    """
    from freehorizon import ilqr

    sol = system.solve(T, options=ilqr.Options(max_iter=iterations))
    xs, us = np.asarray(sol.xs), np.asarray(sol.us)
    b = system.backend(T)
    D = b.derivatives(xs, us, T)
    bw = ilqr.backward_pass(D, float(mu), 1.0, T)
    K, k, d1, d2 = np.asarray(bw.K), np.asarray(bw.k), float(bw.d1), float(bw.d2)
    fx, fu = np.asarray(D.fx), np.asarray(D.fu)
    J0 = _rollout_cost(b.rollout(system.x0, us, T, 1.0))
    rows = [_alpha_row(system, b, xs, us, K, k, fx, fu, float(a), J0=J0, d1=d1, d2=d2) for a in alphas]
    curvature = _step_curvature(system, b, D, us, K, k, J0=J0, d1=d1, h=h)
    slope = system.sigma.slope(us)
    return dict(
        name=getattr(system, "name", "system"), T=T, iterations=iterations, mu=float(mu), J=J0, d1=d1, d2=d2,
        rows=rows, curvature=curvature, max_abs_k=float(np.abs(k).max()), max_abs_K=float(np.abs(K).max()),
        controls=dict(max_abs_u=float(np.abs(us).max()), frac_slope_below_half=float((slope < 0.5).mean()),
                      median_slope=float(np.median(slope))),
    )


def _linear_trial(K, k, fx, fu, a: float, T: int) -> tuple[np.ndarray, np.ndarray]:
    """The policy u = us + a k + K dx on the linear model dx_{k+1} = A dx_k + B du_k from dx_0 = 0,
    over the first T stages of K [>=T, m, n]: dx [T+1, n], du [T, m]."""
    m, n = K.shape[1:]
    dx, du = np.zeros((T + 1, n)), np.zeros((T, m))
    for i in range(T):
        du[i] = a * k[i] + K[i] @ dx[i]
        dx[i + 1] = fx[i] @ dx[i] + fu[i] @ du[i]
    return dx, du


def _alpha_row(system, b, xs, us, K, k, fx, fu, a: float, *, J0: float, d1: float, d2: float) -> dict:
    """One row of :func:`diagnose_step`: the closed-loop trial at step ``a`` against the model's prediction."""
    T = us.shape[0]
    ls = b.line_search(system.x0, xs, us, K, k, np.array([a]), T, 1.0)
    xa, ua = np.asarray(ls.xs[0]), np.asarray(ls.us[0])
    dx = np.stack([system.difference(xs[i], xa[i]) for i in range(T + 1)])
    du = ua[:T] - us
    dxl, _ = _linear_trial(K, k, fx, fu, a, T)
    scale = max(float(np.linalg.norm(dx, axis=1).max()), 1e-300)
    return dict(alpha=a, decrease=J0 - _rollout_cost(ls), predicted=-(a * d1 + 0.5 * a * a * d2),
                lin_error=float(np.linalg.norm(dx - dxl, axis=1).max() / scale),
                one_step=_one_step_error(dx, du, fx, fu), max_du=float(np.abs(du).max()))


def _step_curvature(system, b, D, us, K, k, *, J0: float, d1: float, h: float) -> dict:
    """Curvature of J along the full step's (alpha = 1) linear-model control change du: true (second
    difference, step h), Gauss-Newton (the model's), linear in ctrl, and alpha_star = -d1 / true."""
    T = us.shape[0]
    dx, du = _linear_trial(K, k, np.asarray(D.fx), np.asarray(D.fu), 1.0, T)
    cxx, cuu, pxx = np.asarray(D.cxx)[:T], np.asarray(D.cuu)[:T], np.asarray(D.pxx)
    gn = float(np.einsum("ti,tij,tj->", dx[:T], cxx, dx[:T]) + np.einsum("ti,tij,tj->", du, cuu, du) + dx[T] @ pxx @ dx[T])

    def J_u(t):
        return _rollout_cost(b.rollout(system.x0, us + t * du, T, 1.0))

    true = (J_u(h) - 2 * J0 + J_u(-h)) / h**2
    linear_ctrl = _ctrl_linear_curvature(system, us, du, T, h)
    return dict(true=true, gauss_newton=gn, linear_ctrl=linear_ctrl, alpha_star=-d1 / true)


def _rollout_cost(rollout) -> float:
    """J of a backend rollout or of a line search's first trial."""
    return float(np.asarray(rollout.running).reshape(-1)[0] + np.asarray(rollout.phi).reshape(-1)[0])


def _one_step_error(dx, du, fx, fu) -> float:
    """max_k |dx_{k+1} - (A dx_k + B du_k)| / |dx_{k+1}| along a trial's deviations dx [T+1, n], du [T, m]."""
    one = 0.0
    for i in range(du.shape[0]):
        nxt = np.linalg.norm(dx[i + 1])
        if nxt > 0:
            one = max(one, float(np.linalg.norm(dx[i + 1] - fx[i] @ dx[i] - fu[i] @ du[i]) / nxt))
    return one


def _ctrl_linear_curvature(system, us, du, T: int, h: float) -> float:
    """Second difference (step h) of J along the path linear in ctrl = sigma(u): ctrl = c0 + t dc,
    c0 = sigma(us), dc = sigma'(us) du, with the control cost still on u = us + t du."""
    flat = system.replace(squash=False)
    fb = flat.backend(T)
    c0, dc = system.sigma.apply(us), system.sigma.slope(us) * du
    cost = system.compiled_running_cost
    R = cost.R if cost.R is not None else np.zeros((system.control_dim,) * 2)
    ut = cost.u_target

    def J_c(t):  # physics and state costs on ctrl; the control cost on u instead of on ctrl
        w_c, w_u = c0 + t * dc - ut, us + t * du - ut
        ctrl_cost = 0.5 * (np.einsum("ti,ij,tj->", w_u, R, w_u) - np.einsum("ti,ij,tj->", w_c, R, w_c))
        return _rollout_cost(fb.rollout(flat.x0, c0 + t * dc, T, 1.0)) + ctrl_cost

    return (J_c(h) - 2 * J_c(0.0) + J_c(-h)) / h**2
