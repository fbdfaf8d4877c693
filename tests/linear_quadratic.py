"""Random linear-quadratic problems and their slow, obvious Riccati solution (the twin)."""

from __future__ import annotations

import numpy as np

import freehorizon as fh
from freehorizon.systems.linear import linear_dynamics


def random_lq(seed: int, n: int = 4, m: int = 2, *, unstable: bool, beta: float = 1.0, M: float = 1e-3):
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


def riccati(A, B, Q, R, S, x0, T: int, beta: float = 1.0):
    """Time-varying LQR by the textbook recursion: us [T, m], xs [T+1, n], K [T, m, n], J."""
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
    return us, xs, K, J, 0.5 * x0 @ P @ x0
