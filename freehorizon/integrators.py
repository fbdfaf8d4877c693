"""Discretization transforms continuous dynamics into a step function.

``euler(ode, dt, substeps)`` turns ``xdot = ode(x, u)`` into ``x_next = f(x, u)``: forward
Euler with ``substeps`` steps of ``dt / substeps``, the input held over the whole ``dt``
(the paper's car: dt = 0.1 s, 100 substeps). ``rk4`` is the classical Runge-Kutta step.
"""

from __future__ import annotations

from typing import Callable

import jax


def euler(ode: Callable, dt: float, substeps: int = 1) -> Callable:
    if substeps < 1:
        raise ValueError(f"`substeps` must be >= 1; got {substeps}")
    h = dt / substeps

    def step(x, u):
        return jax.lax.fori_loop(0, substeps, lambda _, x: x + h * ode(x, u), x)

    return step


def rk4(ode: Callable, dt: float) -> Callable:
    def step(x, u):
        k1 = ode(x, u)
        k2 = ode(x + 0.5 * dt * k1, u)
        k3 = ode(x + 0.5 * dt * k2, u)
        k4 = ode(x + dt * k3, u)
        return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    return step
