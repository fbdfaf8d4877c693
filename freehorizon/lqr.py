"""LQR terminal ingredients: phi = the LQR cost-to-go of the linearization at the goal.

The predecessor paper (arXiv 2304.00375; this paper's Remark 1) uses, for a system that is
linearly controllable at its goal ``(x_goal, u_goal)``, the terminal cost and policy of the
discounted LQR problem of the linearization

    A = df/dx (x_goal, u_goal) [n, n],   B = df/du (x_goal, u_goal) [n, m]
    c(x, u) ~= e'Qe + 2 w'Ne + w'Rw,     e = x - x_goal, w = u - u_goal
    Q = c_xx / 2 [n, n],  N = c_ux / 2 [m, n],  R = c_uu / 2 [m, m]   (second-order Taylor terms)

    minimize  sum_{k>=0} beta^k (e_k'Q e_k + 2 w_k'N e_k + w_k'R w_k)
    subject to  e_{k+1} = A e_k + B w_k

whose solution is ``w = -K e`` with value ``e'Pe``; P solves the discrete algebraic Riccati
equation of ``(sqrt(beta) A, sqrt(beta) B, Q, R, N')`` (:func:`scipy.linalg.solve_discrete_are`)
and ``K = (R + beta B'PB)^-1 (beta B'PA + N)``. So

    phi(x) = e(x)' P e(x)         (:attr:`LQRTerminal.terminal_cost`)
    pi(x)  = u_goal - K e(x)      (:attr:`LQRTerminal.policy`)
    e(x)   = x - x_goal, with the angles at ``wrap`` reduced to [-pi, pi] (:func:`costs.state_error`)

An angle is wrapped in phi and pi exactly where the running cost wraps it (``c.wrap``; the
cart-pole's pole angle), so a state a full turn from the goal is at the goal: phi = 0 there and
pi drives it to that copy of the goal. The wrap does not change the expansion: e(x) = x - x_goal
on (-pi, pi) bit for bit, with the plain derivatives, and phi and pi are smooth except on the
ridge where a wrapped angle is pi from the goal (there e jumps from pi to -pi: phi is
continuous with a kink, pi jumps by 2 pi K[:, i]), far outside any terminal set phi <= M the
linearization is valid in.

phi is ``costs.quadratic_terminal_cost(2 P, x_goal, wrap=wrap)`` (``0.5 e'(2P)e``, the 1/2 convention of
:mod:`freehorizon.costs`) and pi a :class:`LinearPolicy`; both are registered JAX pytrees, so a
new (A, B, Q, R) passes its matrices to the compiled solver as data and compiles nothing new.

and for a linear f with quadratic c, phi is exactly the infinite-horizon cost-to-go: FH-OCP with
this phi equals infinite-horizon LQR at every T (a test asserts it).

The DARE has a stabilizing solution only when ``(sqrt(beta) A, B)`` is stabilizable. This module
checks that first by the PBH test (every eigenvalue lambda of sqrt(beta) A with |lambda| >= 1
must have rank [A - lambda/sqrt(beta) I, B] = n) and raises :class:`NotStabilizableError`
otherwise: the paper's car at its target is such a system (its heading and lateral position
cannot be moved by the linearization at v = 0), and the error says to use a heuristic
quadratic phi instead and, for the closed loop, to pass ``terminal=`` to the Policy.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from freehorizon._checks import as_vector, check_beta
from freehorizon.costs import QuadraticTerminalCost, check_wrap, quadratic_terminal_cost, state_error
from freehorizon.problem import Problem

UNIT_CIRCLE_MARGIN = 1e-12  # |sqrt(beta) lambda| >= 1 - this counts as on or outside the unit circle
PBH_RANK_RTOL = 1e-9  # rank [A - lambda I, B] < n when its smallest singular value is below this x the largest
EQUILIBRIUM_RTOL = 1e-8  # |f(x_goal, u_goal) - x_goal| <= this x (1 + |x_goal|): the goal is an equilibrium
STATIONARY_ATOL = 1e-8  # |c_x|, |c_u| <= this at the goal: the goal minimizes c


class NotStabilizableError(ValueError):
    """The linearization at the goal is not stabilizable: there is no LQR terminal cost."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class LinearPolicy:
    """u = pi(x, k) = u_goal - K e(x) for every k; K [m, n], x_goal [n], u_goal [m].

    e(x) = x - x_goal with the angles at ``wrap`` reduced to [-pi, pi] (:func:`costs.state_error`).
    NumPy in, NumPy out; JAX-traceable (a pytree: its arrays are data under ``jax.jit``, ``wrap``
    is structure). ``k`` is accepted so the policy fits ``u = policy(x, k)`` and ignored.
    """

    K: np.ndarray
    x_goal: np.ndarray
    u_goal: np.ndarray
    wrap: tuple[int, ...] = dataclasses.field(default=(), metadata={"static": True})

    def __call__(self, x, k=None):
        return self.u_goal - self.K @ state_error(x, self.x_goal, self.wrap)


@dataclasses.dataclass(frozen=True, eq=False)
class LQRTerminal:
    """The LQR terminal ingredients of a problem at its goal (see the module docstring).

    A [n, n], B [n, m], Q [n, n], R [m, m], N [m, n]: the linear-quadratic model; P [n, n] the
    DARE solution, K [m, n] the gain, closed_loop_eigenvalues [n] those of A - B K (all inside
    the unit circle, scaled by sqrt(beta)). ``terminal_cost`` is phi, ``policy`` is pi; ``wrap``
    the state indices whose error both wrap to [-pi, pi].
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    N: np.ndarray
    P: np.ndarray
    K: np.ndarray
    x_goal: np.ndarray
    u_goal: np.ndarray
    beta: float
    wrap: tuple[int, ...]
    closed_loop_eigenvalues: np.ndarray
    terminal_cost: QuadraticTerminalCost
    policy: LinearPolicy
    problem_name: str

    def apply(self, problem: Problem) -> Problem:
        """``problem`` with phi replaced by the LQR cost-to-go."""
        return problem.replace(terminal_cost=self.terminal_cost)


def _default_goal(problem: Problem, x_goal, u_goal):
    c = problem.running_cost
    if x_goal is None:
        if not hasattr(c, "x_target"):
            raise ValueError(
                f"`x_goal` is required: the running cost of problem {problem.name!r} has no `x_target`."
            )
        x_goal = np.asarray(c.x_target)
    if u_goal is None:
        u_goal = np.asarray(c.u_target) if hasattr(c, "u_target") else np.zeros(problem.control_dim)
    x_goal = as_vector(x_goal, "x_goal", size=problem.state_dim)
    u_goal = as_vector(u_goal, "u_goal", size=problem.control_dim)
    return x_goal, u_goal


def uncontrollable_modes(A: np.ndarray, B: np.ndarray, *, beta: float = 1.0,
                         tol: float = PBH_RANK_RTOL) -> list[complex]:
    """Eigenvalues lambda of A with |sqrt(beta) lambda| >= 1 that fail the PBH rank test.

    A [n, n], B [n, m]. ``rank [A - lambda I, B] < n`` is decided by the smallest singular
    value being below ``tol`` times the largest (relative rank test). An empty list means
    ``(sqrt(beta) A, B)`` is stabilizable.
    """
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if np.sqrt(beta) * abs(lam) < 1.0 - UNIT_CIRCLE_MARGIN:
            continue
        H = np.hstack([A - lam * np.eye(n), B])
        s = np.linalg.svd(H, compute_uv=False)
        if s[n - 1] <= tol * max(1.0, s[0]):
            bad.append(complex(lam))
    return bad


def _expansion(problem: Problem, x_goal: np.ndarray, u_goal: np.ndarray):
    """(A, B, Q, N, R) of f and c at the goal, after checking the goal is an equilibrium and c's minimizer."""
    xg, ug = jnp.asarray(x_goal), jnp.asarray(u_goal)
    drift = np.asarray(problem.dynamics(xg, ug)) - x_goal
    if np.max(np.abs(drift)) > EQUILIBRIUM_RTOL * (1.0 + np.max(np.abs(x_goal))):
        raise ValueError(
            f"(x_goal, u_goal) is not an equilibrium of problem {problem.name!r}: f(x_goal, u_goal) - x_goal "
            f"= {drift}. Pass the goal state and the control that holds it."
        )
    A, B = (np.asarray(J) for J in jax.jacfwd(problem.dynamics, argnums=(0, 1))(xg, ug))
    cx, cu = (np.asarray(g) for g in jax.grad(problem.running_cost, argnums=(0, 1))(xg, ug))
    if max(np.max(np.abs(cx)), np.max(np.abs(cu))) > STATIONARY_ATOL:
        raise ValueError(
            f"the running cost of problem {problem.name!r} is not stationary at the goal (c_x = {cx}, "
            f"c_u = {cu}): the LQR expansion assumes the goal is the minimizer of c."
        )
    (cxx, _), (cux, cuu) = jax.hessian(problem.running_cost, argnums=(0, 1))(xg, ug)
    Q, N, R = 0.5 * np.asarray(cxx), 0.5 * np.asarray(cux), 0.5 * np.asarray(cuu)
    if np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0:
        raise ValueError(f"c_uu of problem {problem.name!r} is not positive definite at the goal; LQR needs R > 0.")
    return A, B, Q, N, R


def lqr_terminal(problem: Problem, x_goal=None, u_goal=None, *, beta: float | None = None,
                 wrap=None) -> LQRTerminal:
    """Linearize ``problem`` at ``(x_goal, u_goal)`` and return its LQR terminal ingredients.

    Args:
      problem: the Problem (its f and c are linearized / expanded by JAX autodiff).
      x_goal: the goal state [n]; default ``problem.running_cost.x_target``.
      u_goal: the goal control [m]; default ``problem.running_cost.u_target`` or zeros.
      beta: the discount of the LQR problem; default ``problem.beta``.
      wrap: state indices (angles) whose error phi and pi wrap to [-pi, pi]; default the running
        cost's ``wrap`` (``()`` for a running cost without one).

    Raises:
      ValueError: if (x_goal, u_goal) is not an equilibrium of f or not a stationary point of c.
      NotStabilizableError: if the linearization fails the PBH test; its message names the
        problem, suggests a heuristic quadratic phi and names ``terminal=`` for the policy.
    """
    x_goal, u_goal = _default_goal(problem, x_goal, u_goal)
    beta = problem.beta if beta is None else check_beta(beta)
    wrap = check_wrap(getattr(problem.running_cost, "wrap", ()) if wrap is None else wrap, problem.state_dim)
    A, B, Q, N, R = _expansion(problem, x_goal, u_goal)
    bad = uncontrollable_modes(A, B, beta=beta)
    if bad:
        raise NotStabilizableError(
            f"The linearization of problem {problem.name!r} at its goal x_goal = {x_goal.tolist()}, "
            f"u_goal = {u_goal.tolist()} is not stabilizable: the eigenvalues "
            f"{[complex(round(z.real, 6), round(z.imag, 6)) for z in bad]} of A fail the PBH test "
            "(rank [A - lambda I, B] < n). There is no LQR cost-to-go to use as phi (Remark 1 does not "
            "apply, e.g. a nonholonomic system). Use a heuristic quadratic terminal cost instead, e.g. "
            "`freehorizon.quadratic_terminal_cost(S, x_goal)` with a diagonal S as in the paper's car. "
            "For the policy after T*, pass `terminal=` to freehorizon.Policy (any u = terminal(x, k), e.g. a "
            "brake) or Problem(terminal_policy=...); without one, Policy brakes to rest "
            "(freehorizon.policy.BrakeToRest) and warns once."
        )
    sb = np.sqrt(beta)
    try:
        P = scipy.linalg.solve_discrete_are(sb * A, sb * B, Q, R, s=N.T)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NotStabilizableError(
            f"scipy.linalg.solve_discrete_are failed for problem {problem.name!r} ({exc}); the pair "
            "(A, Q) may be undetectable at the goal. Add weight on the unobserved states to Q, or use a "
            "heuristic quadratic terminal cost `freehorizon.quadratic_terminal_cost(S, x_goal)`."
        ) from exc
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R + beta * B.T @ P @ B, beta * B.T @ P @ A + N)
    return LQRTerminal(
        A=A, B=B, Q=Q, R=R, N=N, P=P, K=K, x_goal=x_goal, u_goal=u_goal, beta=beta, wrap=wrap,
        closed_loop_eigenvalues=np.linalg.eigvals(A - B @ K),
        terminal_cost=quadratic_terminal_cost(2.0 * P, x_goal, wrap=wrap),
        policy=LinearPolicy(K, x_goal, u_goal, wrap),
        problem_name=problem.name,
    )
