"""Quadratic costs about a target.

    running   c(x, u) = 0.5 (x - x_target)' Q (x - x_target) + 0.5 (u - u_target)' R (u - u_target)
    terminal  phi(x)  = 0.5 (x - x_target)' S (x - x_target)

The paper's heuristic terminal cost is ``quadratic_terminal_cost(S, x_target)``. The costs are
small frozen callables, so their weights stay inspectable (``cost.Q``, ``cost.x_target``), and
JAX pytrees: the solver passes their arrays as data, so changing a weight or the target does
not recompile.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.problem import as_vector


def weight_matrix(W, name: str, size: int | None = None, *, definite: bool = False) -> np.ndarray:
    """A symmetric PSD (or PD when ``definite``) float64 matrix, or a ValueError naming ``name``.

    A 1-D input is taken as the diagonal.
    """
    W = np.asarray(W, dtype=np.float64)
    if W.ndim == 1:
        W = np.diag(W)
    if W.ndim != 2 or W.shape[0] != W.shape[1]:
        raise ValueError(f"`{name}` must be a square matrix or a diagonal vector; got shape {W.shape}.")
    if size is not None and W.shape[0] != size:
        raise ValueError(f"`{name}` must be {size}x{size} to match the target; got {W.shape}.")
    if not np.all(np.isfinite(W)):
        raise ValueError(f"`{name}` contains NaN or inf.")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12):
        raise ValueError(f"`{name}` must be symmetric; use 0.5 * (W + W.T).")
    eig = np.linalg.eigvalsh(W)
    tol = 1e-12 * max(1.0, float(np.max(np.abs(eig))))
    if definite and eig.min() <= tol:
        raise ValueError(
            f"`{name}` must be positive definite (smallest eigenvalue {eig.min():.3g}); "
            "add a small multiple of the identity."
        )
    if eig.min() < -tol:
        raise ValueError(
            f"`{name}` must be positive semidefinite; its smallest eigenvalue is {eig.min():.3g}."
        )
    return W


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class QuadraticRunningCost:
    Q: np.ndarray
    R: np.ndarray
    x_target: np.ndarray
    u_target: np.ndarray

    def __call__(self, x, u):
        e = x - self.x_target
        w = u - self.u_target
        return 0.5 * e @ (self.Q @ e) + 0.5 * w @ (self.R @ w)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class QuadraticTerminalCost:
    S: np.ndarray
    x_target: np.ndarray

    def __call__(self, x):
        e = x - self.x_target
        return 0.5 * e @ (self.S @ e)


def zero_terminal_cost(x):
    """phi(x) = 0: the paper's long-horizon reference has no terminal cost.

    One module-level function, so every problem that uses it shares one compiled program.
    """
    return jnp.zeros((), dtype=x.dtype)


def quadratic_running_cost(Q, R, x_target, u_target=None) -> QuadraticRunningCost:
    """c(x, u) = 0.5 e'Qe + 0.5 w'Rw with e = x - x_target, w = u - u_target.

    Q must be symmetric PSD, R symmetric positive definite (so that iLQR's Quu is invertible).
    """
    x_target = as_vector(x_target, "x_target")
    Q = weight_matrix(Q, "Q", x_target.shape[0])
    R = weight_matrix(R, "R", definite=True)
    u_target = np.zeros(R.shape[0]) if u_target is None else as_vector(u_target, "u_target", size=R.shape[0])
    return QuadraticRunningCost(jnp.asarray(Q), jnp.asarray(R), jnp.asarray(x_target), jnp.asarray(u_target))


def quadratic_terminal_cost(S, x_target) -> QuadraticTerminalCost:
    """phi(x) = 0.5 e'Se with e = x - x_target; S symmetric PSD."""
    x_target = as_vector(x_target, "x_target")
    S = weight_matrix(S, "S", x_target.shape[0])
    return QuadraticTerminalCost(jnp.asarray(S), jnp.asarray(x_target))
