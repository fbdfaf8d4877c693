"""The AC-OCP objective, spelled once (paper eq. (ACOCP); ``beta < 1`` gives eq. (D-ACOCP)):

    J^M_T = running + beta^T max(phi, M),   running = sum_{k<T} beta^k c(xs[k], us[k]),  phi = phi(xs[T])

The search, the certificates and the experiments all evaluate it here.
"""

from __future__ import annotations

from freehorizon.ilqr import Solution


def acocp_cost(running: float, phi: float, T: int, beta: float, M: float) -> float:
    """running + beta^T max(phi, M): the AC-OCP / D-ACOCP objective of a plan of horizon T."""
    return running + beta**T * max(phi, M)


def acocp_cost_of(solution: Solution, M: float) -> float:
    """:func:`acocp_cost` of an FH-OCP Solution (its running cost, phi(x_T), T and beta)."""
    return acocp_cost(solution.running_cost, solution.terminal_cost, solution.T, solution.beta, M)
