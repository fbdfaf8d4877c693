"""Test twins: small independent re-implementations and deliberately wrong inputs for the tests.

    random_lq(seed, *, unstable, beta)      a seeded random LQ problem and its matrices
    riccati(A, B, Q, R, S, x0, T, beta)     its discounted solution by the textbook recursion
    central_jacobian(step, x, u, ...)       A, B of a step by central differences in the tangent space
    perturbed(result, problem, du0)         a plan with a wrong first control, re-rolled
    rollout(step, x0, us)                   xs [T+1, n] of a plan by the dynamics alone, step by step
    car_cold_sweep(case, T_max)             the car's cold sweep T = 1..T_max, solved once per session
    rollout_gradient(system, us, h)         dJ/du of a MuJoCo system's rollout cost by central differences

The box-limited LQ problem as one QP (tests/test_box.py, tests/test_properties.py): with U = (u_0,
..., u_{T-1}) and x = Phi x0 + G U, J(U) = 0.5 U'HU + g'U + const, H = G'WG + blkdiag(beta^k R),
g = G'W Phi x0, W = blkdiag(beta^k Q, beta^T S); its KKT conditions on lo <= U <= hi: the gradient
HU + g is 0 on free controls, >= 0 on those at their lower bound, <= 0 at their upper bound.

    condensed(A, B, Q, R, S, x0, T, beta)   H, g, const of that QP
    bvls(H, g, lo, hi)                      its minimizer by scipy's bounded least squares
    kkt_residual, roundoff                  the KKT residual at a plan, and what round-off leaves of it
    within_roundoff_of_the_minimizer        two plans within what their residuals allow of one minimizer
    condensed_value(_roundoff)              J(U) from H, g, const, and a bound on its rounding
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from scipy.optimize import lsq_linear

import freehorizon as fh
from freehorizon.horizon import HorizonResult, acocp_cost
from freehorizon.certify import COLD
from freehorizon.problem import Problem
from freehorizon.systems.car import car
from freehorizon.systems.linear import linear_dynamics


def random_lq(seed: int, n: int = 4, m: int = 2, *, unstable: bool, beta: float = 1.0, M: float = 1e-3):
    """A seeded LQ problem x_{k+1} = A x + B u with costs 0.5 x'Qx + 0.5 u'Ru, phi = 0.5 x'Sx.

    A has spectral radius 1.3 (``unstable``) or 0.8; Q, R, S are positive definite. Returns the
    Problem and (A, B, Q, R, S, x0).
    """
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    rho = max(abs(np.linalg.eigvals(A)))
    A = A / rho * (1.3 if unstable else 0.8)
    B = rng.normal(size=(n, m))
    Lq = rng.normal(size=(n, n))
    Q = Lq @ Lq.T / n + 0.1 * np.eye(n)
    Lr = rng.normal(size=(m, m))
    R = Lr @ Lr.T / m + 0.5 * np.eye(m)
    Ls = rng.normal(size=(n, n))
    S = Ls @ Ls.T + np.eye(n)
    x0 = rng.normal(size=n) * 3
    problem = fh.Problem(
        linear_dynamics(A, B),
        fh.quadratic_running_cost(Q, R, np.zeros(n)),
        fh.quadratic_terminal_cost(S, np.zeros(n)),
        x0,
        control_dim=m,
        M=M,
        beta=beta,
        name=f"lq-{seed}",
    )
    return problem, (A, B, Q, R, S, x0)


class RiccatiSolution(NamedTuple):
    us: np.ndarray  # [T, m]
    xs: np.ndarray  # [T+1, n]
    K: np.ndarray  # [T, m, n], u_k = K_k x_k
    J: float  # the cost of (xs, us), summed along the rollout
    V0: float  # the value function at x0, 0.5 x0'P_0 x0


def riccati(A, B, Q, R, S, x0, T: int, beta: float = 1.0) -> RiccatiSolution:
    """min sum_{k<T} beta^k 0.5 (x'Qx + u'Ru) + beta^T 0.5 x_T'S x_T by the textbook backward recursion.

    Current-value form, P_T = S:  K_k = -(R + beta B'P B)^-1 beta B'P A,
    P_k = Q + K_k'R K_k + beta (A + B K_k)' P (A + B K_k)  (the Joseph form, symmetric by construction).
    """
    n, m = B.shape
    P = S.copy()
    K = np.zeros((T, m, n))
    for k in reversed(range(T)):
        H = R + beta * B.T @ P @ B
        K[k] = -np.linalg.solve(H, beta * B.T @ P @ A)
        Acl = A + B @ K[k]
        P = Q + K[k].T @ R @ K[k] + beta * Acl.T @ P @ Acl
    xs = np.zeros((T + 1, n))
    us = np.zeros((T, m))
    xs[0] = x0
    J = 0.0
    for k in range(T):
        us[k] = K[k] @ xs[k]
        J += beta**k * 0.5 * (xs[k] @ Q @ xs[k] + us[k] @ R @ us[k])
        xs[k + 1] = A @ xs[k] + B @ us[k]
    J += beta**T * 0.5 * xs[T] @ S @ xs[T]
    return RiccatiSolution(us, xs, K, J, 0.5 * x0 @ P @ x0)


def _euclidean_difference(a, b):
    return b - a


def _euclidean_integrate(x, e):
    return x + e


def central_jacobian(step: Callable, x, u, *, difference: Callable = _euclidean_difference,
                     integrate: Callable = _euclidean_integrate, h: float) -> tuple[np.ndarray, np.ndarray]:
    """A [n, n], B [n, m] of y = step(x, u) by central differences with step h, in the tangent space:

        A[:, i] = (difference(y, step(integrate(x, h e_i), u)) - difference(y, step(integrate(x, -h e_i), u))) / 2h
        B[:, j] = (difference(y, step(x, u + h e_j)) - difference(y, step(x, u - h e_j))) / 2h

    ``difference(a, b)`` is the tangent vector from a to b and ``integrate(x, e)`` moves x along e
    (defaults: b - a and x + e, a Euclidean state). n is the tangent dimension, m = len(u).
    """
    x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
    y = step(x, u)
    n, m = np.asarray(difference(y, y)).shape[0], u.shape[0]
    A, B = np.zeros((n, n)), np.zeros((n, m))
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        A[:, i] = (np.asarray(difference(y, step(integrate(x, e), u)))
                   - np.asarray(difference(y, step(integrate(x, -e), u)))) / (2 * h)
    for j in range(m):
        e = np.zeros(m)
        e[j] = h
        B[:, j] = (np.asarray(difference(y, step(x, u + e))) - np.asarray(difference(y, step(x, u - e)))) / (2 * h)
    return A, B


def perturbed(result: HorizonResult, problem: Problem, du0) -> HorizonResult:
    """A deliberately wrong plan: ``result`` with us[0] += du0 and xs, costs and J^M re-rolled."""
    sol = result.solution
    us = np.array(sol.us)
    us[0] = us[0] + np.asarray(du0, dtype=np.float64)
    xs = [np.asarray(sol.xs[0])]
    for u in us:
        xs.append(np.asarray(problem.dynamics(jnp.asarray(xs[-1]), jnp.asarray(u))))
    xs = np.stack(xs)
    c = np.asarray(jax.vmap(problem.running_cost)(jnp.asarray(xs[:-1]), jnp.asarray(us)))
    running = float(np.sum(problem.beta ** np.arange(len(c)) * c))
    phi = problem.phi(xs[-1])
    new = dataclasses.replace(sol, xs=xs, us=us, running_cost=running, terminal_cost=phi,
                              total_cost=running + problem.beta**sol.T * phi)
    J_M = acocp_cost(running, phi, sol.T, problem.beta, problem.M)
    # The wrong plan usually ends outside Omega_M, which HorizonResult refuses to hold as a hit:
    # built without that check, since the certificates are what must refuse it here.
    fields = {f.name: getattr(result, f.name) for f in dataclasses.fields(result)}
    return _unchecked(HorizonResult, **dict(fields, solution=new, J_M=J_M))


def _unchecked(cls, **fields):
    """An instance of the frozen dataclass ``cls`` with ``fields``, built without its __post_init__."""
    obj = object.__new__(cls)
    for f in dataclasses.fields(cls):
        object.__setattr__(obj, f.name, fields[f.name])
    return obj


def rollout(step: Callable, x0, us) -> np.ndarray:
    """xs [T+1, n] with xs[0] = x0 and xs[k+1] = step(xs[k], us[k]) for us [T, m]: the plan's states
    from the dynamics alone (one jitted step at a time), never from a solver's own rollout."""
    f = jax.jit(step)
    xs = [np.asarray(x0, dtype=np.float64)]
    for u in np.asarray(us, dtype=np.float64):
        xs.append(np.asarray(f(jnp.asarray(xs[-1]), jnp.asarray(u))))
    return np.stack(xs)


@functools.lru_cache(maxsize=None)
def car_cold_sweep(case: int, T_max: int) -> HorizonResult:
    """``first_hitting_time(car(case), T_max, rule=COLD, stop_at_hit=False)``: every T = 1..T_max
    solved from zero controls alone (certify's ``COLD``), once per test session (several modules
    read it; the result is frozen). Under COLD no horizon depends on another, or on M."""
    return fh.first_hitting_time(car(case), T_max, rule=COLD, stop_at_hit=False)


def rollout_gradient(system, us, h: float) -> np.ndarray:
    """dJ/du [T, m] of a MujocoSystem's open-loop rollout cost (beta = 1) by central differences
    with step h, one-sided where the system's control limits cut the step (u_min <= u <= u_max)."""
    us = np.asarray(us, dtype=np.float64)
    T = us.shape[0]
    b = system.backend(T)
    J = lambda u: (lambda r: r.running + r.phi)(b.rollout(system.x0, u, T, 1.0))  # noqa: E731
    g = np.empty_like(us)
    for idx in np.ndindex(*us.shape):
        e = np.zeros_like(us)
        e[idx] = h
        up, down = np.minimum(us + e, system.u_max), np.maximum(us - e, system.u_min)
        g[idx] = (J(up) - J(down)) / (up[idx] - down[idx])
    return g


# ----------------------------------------------------------------------------- the condensed QP
EPS = np.finfo(float).eps


def condensed(A, B, Q, R, S, x0, T, beta):
    """H [T m, T m], g [T m] and the constant 0.5 x0'Phi'W Phi x0 of the condensed QP (module docstring)."""
    n, m = B.shape
    Phi = np.zeros(((T + 1) * n, n))
    G = np.zeros(((T + 1) * n, T * m))
    Phi[:n] = np.eye(n)
    for k in range(T):
        Phi[(k + 1) * n : (k + 2) * n] = A @ Phi[k * n : (k + 1) * n]
        G[(k + 1) * n : (k + 2) * n] = A @ G[k * n : (k + 1) * n]
        G[(k + 1) * n : (k + 2) * n, k * m : (k + 1) * m] = B
    W = scipy.linalg.block_diag(*[beta**k * Q for k in range(T)], beta**T * S)
    Rb = scipy.linalg.block_diag(*[beta**k * R for k in range(T)])
    return G.T @ W @ G + Rb, G.T @ W @ Phi @ x0, 0.5 * x0 @ Phi.T @ W @ Phi @ x0


def bvls(H, g, lo, hi):
    """argmin 0.5 U'HU + g'U on lo <= U <= hi by scipy's BVLS on the Cholesky form
    0.5 |L'U + L^-1 g|^2 (H = LL'), an active-set method exact up to round-off."""
    L = np.linalg.cholesky(H)
    return lsq_linear(L.T, -scipy.linalg.solve_triangular(L, g, lower=True), bounds=(lo, hi), method="bvls", tol=1e-15).x


def kkt_residual(H, g, U, lo, hi):
    """r [N]: the change of g that makes U an exact KKT point of the box QP (module docstring):
    the gradient HU + g on free controls, its wrong-signed part on those at a bound."""
    grad = H @ U + g
    r = grad.copy()
    r[U == lo] = np.minimum(grad[U == lo], 0.0)
    r[U == hi] = np.maximum(grad[U == hi], 0.0)
    return r


def roundoff(H, g, U):
    """[N] what round-off leaves of the KKT residual at a minimizer U of the box QP computed by a
    backward-stable solve, and of forming HU + g to check it, with gamma = gamma_{N+1} (Higham,
    Accuracy and Stability of Numerical Algorithms, 3.1 and 10.1): a Cholesky solve of the free
    block is exact for some H + dH with |dH_ij| <= gamma sqrt(H_ii H_jj) (|L||L'| bounded by
    Cauchy-Schwarz on the rows of L), and the check adds gamma (|H||U| + |g|)."""
    n = U.size + 1
    gamma = n * EPS / (1 - n * EPS)
    h = np.sqrt(np.diag(H))
    return gamma * (h * (h @ np.abs(U)) + np.abs(H) @ np.abs(U) + np.abs(g))


def within_roundoff_of_the_minimizer(V, W, H, g, lo, hi):
    """|V - W| <= r(V) + r(W), r(V) = |kkt_residual(V)| + roundoff(V) over lambda_min(H): V is the
    exact minimizer of the QP with g minus its true residual, and the minimizer of a QP strongly
    convex with modulus lambda_min(H) moves by at most |dg| / lambda_min(H); so each of V and W
    lies within its r of the true minimizer."""
    lam_min = np.linalg.eigvalsh(H)[0]
    r = lambda X: np.linalg.norm(np.abs(kkt_residual(H, g, X, lo, hi)) + roundoff(H, g, X)) / lam_min  # noqa: E731
    return np.linalg.norm(V - W) <= r(V) + r(W)


def condensed_value(H, g, const, U):
    """J(U) = 0.5 U'HU + g'U + const."""
    return 0.5 * U @ H @ U + g @ U + const


def condensed_value_roundoff(H, const, U, T, n_x):
    """A bound on the rounding of :func:`condensed_value` built by :func:`condensed`.

    The condensed value cancels large terms for unstable systems (const ~ 6e8 for J ~ 76 at T =
    30 in tests/test_box.py); its rounding is at most gamma_n times the same sum in absolute
    values, n = the longest inner product building and evaluating it ((T + 1) n_x + T m), and
    Cauchy-Schwarz (W diagonal, >= 0) bounds that sum by 0.5 (sum_i sqrt(H_ii) |U_i| + sqrt(2 const))^2.
    """
    n = (T + 1) * n_x + U.size
    magnitude = 0.5 * (np.sqrt(np.diag(H)) @ np.abs(U) + np.sqrt(2 * const)) ** 2
    return n * EPS / (1 - n * EPS) * magnitude
