"""Linear dynamics x_next = A x + B u as a JAX pytree (A, B are data: no recompilation per matrix)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class LinearDynamics:
    A: jax.Array  # [n, n]
    B: jax.Array  # [n, m]

    def __call__(self, x, u):
        return self.A @ x + self.B @ u

    @property
    def state_dim(self) -> int:
        """n, the size of x (Problem checks it against len(x0))."""
        return int(self.A.shape[0])

    @property
    def control_dim(self) -> int:
        """m, the size of u (Problem checks it against control_dim)."""
        return int(self.B.shape[1])


def linear_dynamics(A, B) -> LinearDynamics:
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"`A` must be square; got shape {A.shape}")
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ValueError(f"`B` must have shape ({A.shape[0]}, m); got {B.shape}")
    return LinearDynamics(jnp.asarray(A), jnp.asarray(B))
