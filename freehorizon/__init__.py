"""freehorizon: infinite-horizon optimal control by free-final-time trajectory optimization.

Importing this package turns on 64-bit floats in JAX (``jax_enable_x64``). That is a
process-wide JAX setting: after ``import freehorizon`` your own ``jnp.array(1.0)`` is float64
too. Every solver here assumes float64 (tolerances of 1e-8 and below are not reachable in
float32). Set ``JAX_ENABLE_X64=1`` yourself if you import JAX code before freehorizon.
"""

import jax

jax.config.update("jax_enable_x64", True)

from freehorizon.problem import Problem  # noqa: E402
from freehorizon.costs import quadratic_running_cost, quadratic_terminal_cost  # noqa: E402
from freehorizon.ilqr import Options, Solution, Status, solve  # noqa: E402
from freehorizon.horizon import (  # noqa: E402
    HorizonResult,
    HorizonStatus,
    first_hitting_time,
    reference_solve,
)
from freehorizon.mpc import MPC, run_mpc  # noqa: E402
from freehorizon.policy import Policy, simulate  # noqa: E402

__all__ = [
    "Problem",
    "quadratic_running_cost",
    "quadratic_terminal_cost",
    "Options",
    "Solution",
    "Status",
    "solve",
    "HorizonResult",
    "HorizonStatus",
    "first_hitting_time",
    "reference_solve",
    "MPC",
    "run_mpc",
    "Policy",
    "simulate",
]

__version__ = "0.1.0"
