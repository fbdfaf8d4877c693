"""The infinite-horizon reference of the paper: FH-OCP at a long horizon with phi = 0.

    J_ref = min over us [T, m]   sum_{k<T} beta^k c(xs[k], us[k])   (T = 500 by default)
"""

from __future__ import annotations

from freehorizon.costs import zero_terminal_cost
from freehorizon.ilqr import Options, Solution
from freehorizon.problem import Problem


def has_reference(system) -> bool:
    """Whether the reference is defined for ``system``: a JAX Problem, whose phi can be replaced by 0.

    (A MuJoCo system's costs are compiled for its model; its reference is not defined here.)
    """
    return isinstance(system, Problem)


def reference_problem(problem: Problem) -> Problem:
    """``problem`` with phi = 0 (the reference's FH-OCP); the zero callable is shared (one compile)."""
    return problem.replace(terminal_cost=zero_terminal_cost)


def reference_solve(problem: Problem, T: int = 500, us_init=None, *, options: Options | None = None) -> Solution:
    """FH-OCP of :func:`reference_problem` at horizon ``T``.

    ``us_init`` [T, m] warm-starts it (zeros by default; a swing-up needs a better guess).
    """
    return reference_problem(problem).solve(T, us_init, options=options)
