"""MuJoCo experiments: the fish and the swimmers as AC-OCP, T* by the first-hitting-time search.

For a MujocoSystem with Omega_M = {phi <= M}:

    T* = min {T : phi(x^T_T) <= M},   x^T the FH-OCP solution at horizon T (iLQR)

found in two passes (a 1-step scan over thousands of physics steps is not affordable on 2 cores):
a coarse pass on the grid T = g, 2g, ... (``first_hitting_time(mode="grid")``, each T warm-started
from the previous grid solution padded with zeros, the authors' procedure), then an exact pass
T = T_grid - g + 1 .. T_grid at 1-step resolution (``mode="exact"``, no cold restarts) whose first
horizon is warm-started from the last grid miss (the solution at T_grid - g, padded with zeros) and
every later one from its predecessor: the grid chain continued at a 1-step stride. T* is exact
relative to that rule (every horizon of the pass is solved and checked); when the pass finds no hit
below T_grid the grid solution's T_grid is T* under the grid rule and is reported as such. Both passes checkpoint every horizon in the results folder
(``checkpoint_dir``), so a killed run resumes with the identical result.

Each function returns plain data (dicts of lists); plots are the free functions below.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import numpy as np

from freehorizon.horizon import extend_controls, first_hitting_time
from freehorizon.ilqr import Options


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Defaults for the MuJoCo sweeps; ranges in comments.

    grid_step: coarse-pass spacing in control steps (1..100). T_max: largest horizon (>= grid_step).
    exact: run the 1-step pass below the grid hit. max_iter: iLQR iterations per horizon (10..200):
    the fish's line search takes small steps (swimming through the drag model is far from
    quadratic), so convergence to rtol is not reached in budget; rows record the status.
    """

    grid_step: int = 25
    T_max: int = 400
    exact: bool = True
    max_iter: int = 40


def default_config() -> SweepConfig:
    return SweepConfig()


@dataclasses.dataclass(frozen=True)
class _ContinueFrom:
    """A system whose all-zero initial guesses become ``us_prev`` padded with zeros.

    first_hitting_time passes zeros at its first horizon; this continues the grid chain there.
    Duck-typed like the system (solve_fh, M, beta, control_dim, name).
    """

    system: object
    us_prev: np.ndarray

    def __getattr__(self, name):
        return getattr(self.system, name)

    def solve_fh(self, T, us_init, *, options, capacity):
        if us_init is None or not np.asarray(us_init).any():
            us_init = extend_controls(self.us_prev, T)
        return self.system.solve_fh(T, us_init, options=options, capacity=capacity)


def _rows(result) -> list[dict]:
    return [r.as_dict() for r in result.table]


def sweep(system, *, config: SweepConfig | None = None, out: str | Path | None = None,
          progress: Callable | None = None) -> dict:
    """Coarse then exact first-hitting-time search on ``system`` (a MujocoSystem or Problem).

    Returns dict(name, dt, M, T_grid, T_star, J_M, grid rows, exact rows, us/xs of the hit,
    seconds). ``out``: results folder for checkpoints (``grid/``, ``exact/``).
    ``progress(pass_name, T, row)`` is called after each horizon (pass_name "grid" or "exact").
    """
    report = (lambda name: None) if progress is None else (lambda name: lambda T, row: progress(name, T, row))
    config = default_config() if config is None else config
    options = Options(max_iter=config.max_iter)
    t0 = time.perf_counter()
    ck = (lambda sub: None) if out is None else (lambda sub: Path(out) / sub)
    grid = first_hitting_time(system, config.T_max, mode="grid", grid_step=config.grid_step, options=options,
                              checkpoint_dir=ck("grid"), progress=report("grid"))
    result = dict(
        name=getattr(system, "name", "system"),
        dt=float(getattr(system, "dt", 1.0)),
        M=float(system.M),
        T_grid=grid.T_star,
        J_M_grid=grid.J_M,
        grid=_rows(grid),
        exact=[],
        T_star=None,
        J_M=None,
        status=grid.status.name,
    )
    best = grid
    if grid.T_star is not None and config.exact and config.grid_step > 1:
        lo = max(1, grid.T_star - config.grid_step + 1)
        miss = [r for r in grid.table if r.T == lo - 1]
        start = system
        if miss:
            us_miss = np.load(Path(out) / "grid" / f"us_{lo - 1}.npy") if out is not None else None
            if us_miss is None:  # no checkpoints: re-solve the chain's last miss
                us_miss = _grid_solution(system, lo - 1, config, options)
            start = _ContinueFrom(system, us_miss)
        exact = first_hitting_time(start, grid.T_star, mode="exact", T_min=lo, restart_every=0, options=options,
                                   checkpoint_dir=ck("exact"), progress=report("exact"))
        result.update(exact=_rows(exact), T_star=exact.T_star, J_M=exact.J_M, status=exact.status.name)
        if exact.T_star is not None:
            best = exact
        else:  # the 1-step chain missed below T_grid: T_grid stands (grid rule)
            result.update(T_star=grid.T_star, J_M=grid.J_M, status=grid.status.name, exact_missed=True)
    elif grid.T_star is not None:
        result.update(T_star=grid.T_star, J_M=grid.J_M)
    result["us"] = np.asarray(best.solution.us).tolist()
    result["xs"] = np.asarray(best.solution.xs).tolist()
    result["seconds"] = time.perf_counter() - t0
    return result


def _grid_solution(system, T, config, options):
    g = first_hitting_time(system, T, mode="grid", grid_step=config.grid_step, stop_at_hit=False, options=options)
    return np.asarray(g.solution.us)


def no_terminal_cost(system, T: int, *, max_iter: int = 100) -> dict:
    """The paper's claim: without phi a long horizon "does not converge". Solve FH-OCP at T with
    phi = 0 and report the iLQR status, cost trace and where the torso/nose ends (distance to the
    target's point term)."""
    free = system.replace(terminal_cost=dataclasses.replace(system.terminal_cost, terms=tuple(
        dataclasses.replace(t, W=0.0 * t.W) for t in system.terminal_cost.terms)))
    t0 = time.perf_counter()
    sol = free.solve_fh(T, options=Options(max_iter=max_iter))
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

    Solves FH-OCP at T for ``iterations`` iLQR iterations from the system's seed; at that plan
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

    sol = system.solve_fh(T, options=Options(max_iter=iterations))
    xs, us = np.asarray(sol.xs), np.asarray(sol.us)
    b = system.backend(T)
    D = b.derivatives(xs, us, T)
    bw = ilqr.backward_pass(D, float(mu), 1.0, T)
    K, k, d1, d2 = np.asarray(bw.K), np.asarray(bw.k), float(bw.d1), float(bw.d2)
    fx, fu = np.asarray(D.fx), np.asarray(D.fu)
    n = system.tangent_dim

    def J_of(roll):
        return float(np.asarray(roll.running).reshape(-1)[0] + np.asarray(roll.phi).reshape(-1)[0])

    def linear_trial(a):  # the policy u = us + a k + K dx on the linear model: dx [T+1, n], du [T, m]
        dx, du = np.zeros((T + 1, n)), np.zeros_like(us)
        for i in range(T):
            du[i] = a * k[i] + K[i] @ dx[i]
            dx[i + 1] = fx[i] @ dx[i] + fu[i] @ du[i]
        return dx, du

    J0 = J_of(b.rollout(system.x0, us, T, 1.0))
    rows = []
    for a in alphas:
        ls = b.line_search(system.x0, xs, us, K, k, np.array([a]), T, 1.0)
        xa, ua = np.asarray(ls.xs[0]), np.asarray(ls.us[0])
        dx = np.stack([system.difference(xs[i], xa[i]) for i in range(T + 1)])
        du = ua[:T] - us
        dxl, _ = linear_trial(a)
        one = 0.0
        for i in range(T):
            nxt = np.linalg.norm(dx[i + 1])
            if nxt > 0:
                one = max(one, float(np.linalg.norm(dx[i + 1] - fx[i] @ dx[i] - fu[i] @ du[i]) / nxt))
        scale = max(float(np.linalg.norm(dx, axis=1).max()), 1e-300)
        Ja = J_of(ls)
        rows.append(dict(alpha=float(a), decrease=J0 - Ja, predicted=-(a * d1 + 0.5 * a * a * d2),
                         lin_error=float(np.linalg.norm(dx - dxl, axis=1).max() / scale), one_step=one,
                         max_du=float(np.abs(du).max())))
    # curvature along the full step's linear-model control change
    dx, du = linear_trial(1.0)
    cxx, cuu, pxx = np.asarray(D.cxx)[:T], np.asarray(D.cuu)[:T], np.asarray(D.pxx)
    gn = float(np.einsum("ti,tij,tj->", dx[:T], cxx, dx[:T]) + np.einsum("ti,tij,tj->", du, cuu, du) + dx[T] @ pxx @ dx[T])

    def J_u(t):
        return J_of(b.rollout(system.x0, us + t * du, T, 1.0))

    true = (J_u(h) - 2 * J0 + J_u(-h)) / h**2
    flat = system.replace(squash=False)
    fb = flat.backend(T)
    c0, dc = system.ctrl(us), system.ctrl_slope(us) * du
    R = system._c.R if system._c.R is not None else np.zeros((system.control_dim,) * 2)
    ut = system._c.u_target

    def J_c(t):  # physics and state costs with ctrl = c0 + t dc; the control cost on u = us + t du
        w_c, w_u = c0 + t * dc - ut, us + t * du - ut
        ctrl_cost = 0.5 * (np.einsum("ti,ij,tj->", w_u, R, w_u) - np.einsum("ti,ij,tj->", w_c, R, w_c))
        return J_of(fb.rollout(flat.x0, c0 + t * dc, T, 1.0)) + ctrl_cost

    linear_ctrl = (J_c(h) - 2 * J_c(0.0) + J_c(-h)) / h**2
    slope = system.ctrl_slope(us)
    return dict(
        name=getattr(system, "name", "system"), T=T, iterations=iterations, mu=float(mu), J=J0, d1=d1, d2=d2,
        rows=rows, curvature=dict(true=true, gauss_newton=gn, linear_ctrl=linear_ctrl, alpha_star=-d1 / true),
        max_abs_k=float(np.abs(k).max()), max_abs_K=float(np.abs(K).max()),
        controls=dict(max_abs_u=float(np.abs(us).max()), frac_slope_below_half=float((slope < 0.5).mean()),
                      median_slope=float(np.median(slope))),
    )


def plot_sweep(result: dict, path: str | Path) -> None:
    """Total cost J_T and terminal cost phi(x_T) against T (both passes), M marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for rows, label, style in ((result["grid"], "grid pass", "o-"), (result["exact"], "exact pass", ".-")):
        if not rows:
            continue
        T = [r["T"] for r in rows]
        axes[0].plot(T, [r["J_T"] for r in rows], style, label=label, ms=4)
        axes[1].semilogy(T, [r["phi_T"] for r in rows], style, label=label, ms=4)
    axes[1].axhline(result["M"], color="k", ls="--", lw=1, label="M")
    if result.get("T_star") is not None:
        for ax in axes:
            ax.axvline(result["T_star"], color="r", lw=1, alpha=0.6)
    axes[0].set(xlabel=f"T (control steps of {result['dt']:g} s)", ylabel="J_T (FH-OCP total cost)")
    axes[1].set(xlabel="T", ylabel="phi(x_T)")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.suptitle(f"{result['name']}: T* = {result.get('T_star')}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
