"""Quadratic costs about a target.

    running   c(x, u) = 0.5 (x - x_target)' Q (x - x_target) + 0.5 (u - u_target)' R (u - u_target)
    terminal  phi(x)  = 0.5 (x - x_target)' S (x - x_target)

The paper's heuristic terminal cost is ``quadratic_terminal_cost(S, x_target)``. The costs are
small frozen callables, so their weights stay inspectable (``cost.Q``, ``cost.x_target``), and
JAX pytrees: the solver passes their arrays as data, so changing a weight or the target does
not recompile. They declare their sizes (``state_dim``; ``control_dim`` for the running cost),
and a :class:`~freehorizon.Problem` refuses a cost sized for another n or m: a 2x2 R with
``control_dim=1`` would broadcast u [1] against u_target [2] and price u = 1 as two inputs.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon._checks import as_vector, weight_matrix  # noqa: F401 - weight_matrix is part of costs' API


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class QuadraticRunningCost:
    Q: np.ndarray
    R: np.ndarray
    x_target: np.ndarray
    u_target: np.ndarray

    @property
    def state_dim(self) -> int:
        """n: the size of Q and x_target (a :class:`~freehorizon.Problem` checks it against x0)."""
        return int(np.shape(self.Q)[0])

    @property
    def control_dim(self) -> int:
        """m: the size of R and u_target (checked against ``control_dim``: u [1] would broadcast)."""
        return int(np.shape(self.R)[0])

    def __call__(self, x, u):
        e = x - self.x_target
        w = u - self.u_target
        return 0.5 * e @ (self.Q @ e) + 0.5 * w @ (self.R @ w)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class QuadraticTerminalCost:
    S: np.ndarray
    x_target: np.ndarray

    @property
    def state_dim(self) -> int:
        """n: the size of S and x_target (checked against x0)."""
        return int(np.shape(self.S)[0])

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
