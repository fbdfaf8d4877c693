"""Discretization transforms continuous dynamics into a step function.

``euler(ode, dt, substeps)`` turns ``xdot = ode(x, u)`` into ``x_next = f(x, u)``: forward
Euler with ``substeps`` steps of ``dt / substeps``, the input held over the whole ``dt``
(the paper's car: dt = 0.1 s, 100 substeps). ``rk4`` is the classical Runge-Kutta step.
Both refuse, when they build the step, an ``ode`` that is not callable, a ``dt`` that is not a finite
number > 0 and a ``substeps`` that is not an integer >= 1 (``substeps=2.5`` or ``True``).
"""

from __future__ import annotations

from typing import Callable

import jax

from freehorizon._checks import check_int, check_scalar


def _check_ode(ode) -> None:
    if not callable(ode):
        raise TypeError(f"`ode` must be callable xdot = ode(x, u); got {ode!r}")


def euler(ode: Callable, dt: float, substeps: int = 1) -> Callable:
    """x_next = f(x, u): ``substeps`` forward-Euler steps of ``dt / substeps``, u held."""
    _check_ode(ode)
    dt = check_scalar(dt, "dt", positive=True)
    substeps = check_int(substeps, "substeps")
    h = dt / substeps

    def step(x, u):
        return jax.lax.fori_loop(0, substeps, lambda _, x: x + h * ode(x, u), x)

    return step


def rk4(ode: Callable, dt: float) -> Callable:
    """x_next = f(x, u): one classical Runge-Kutta step of ``dt``, u held."""
    _check_ode(ode)
    dt = check_scalar(dt, "dt", positive=True)

    def step(x, u):
        k1 = ode(x, u)
        k2 = ode(x + 0.5 * dt * k1, u)
        k3 = ode(x + 0.5 * dt * k2, u)
        k4 = ode(x + dt * k3, u)
        return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    return step
