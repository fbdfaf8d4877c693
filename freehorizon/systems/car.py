"""The paper's car-like robot (Section V, Tables I-II; parameters in shared/paper/PARAMETERS.md).

    state x = [p_x, p_y, theta, v], input u = [a, delta]
    p_x' = v cos(theta),  p_y' = v sin(theta),  theta' = v tan(delta) / L,  v' = a
    discretized by forward Euler, 100 substeps of 0.001 s per dt = 0.1 s, u held over dt.
    c(x, u) = 0.5 e'Qe + 0.5 u'Ru,  phi(x) = 0.5 e'Se,  e = x - (10, 5, 0, 0),  M = 0.1
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from freehorizon.costs import quadratic_running_cost, quadratic_terminal_cost
from freehorizon.integrators import euler
from freehorizon.problem import Problem

WHEELBASE = 0.58
DT = 0.1
SUBSTEPS = 100
TARGET = np.array([10.0, 5.0, 0.0, 0.0])
Q = np.diag([0.3, 0.3, 0.0, 0.003])
R = np.diag([1.0, 100.0])
S = np.diag([2000.0, 2000.0, 0.0, 20.0])
M = 0.1
CASES = {
    1: np.array([6.0, -6.0, np.pi / 3, 10.0]),
    2: np.array([10.4626, 6.4612, 1.2644, -0.3284]),
}


def car_ode(x, u, wheelbase: float = WHEELBASE):
    """Continuous-time kinematic car: xdot for x = [p_x, p_y, theta, v], u = [a, delta]."""
    _, _, theta, v = x
    a, delta = u
    return jnp.stack([v * jnp.cos(theta), v * jnp.sin(theta), v * jnp.tan(delta) / wheelbase, a])


# Module-level so every car problem shares one compiled solver program.
car_dynamics = euler(car_ode, DT, SUBSTEPS)
car_running_cost = quadratic_running_cost(Q, R, TARGET)
car_terminal_cost = quadratic_terminal_cost(S, TARGET)


def car(case: int = 1, *, x0=None, M: float = M, beta: float = 1.0) -> Problem:
    """The car problem of the paper; ``case`` 1 or 2 picks x0 unless ``x0`` is given."""
    if x0 is None:
        if case not in CASES:
            raise ValueError(f"`case` must be one of {sorted(CASES)}; got {case!r}")
        x0 = CASES[case]
    return Problem(
        car_dynamics,
        car_running_cost,
        car_terminal_cost,
        x0,
        control_dim=2,
        M=M,
        beta=beta,
        name=f"car-case{case}" if x0 is None or case in CASES else "car",
    )
