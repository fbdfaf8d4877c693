"""The predecessor paper's pendulum (arXiv 2304.00375; parameters from the
authors' public code, with their sources in docs/parameters.md).

    state x = [theta, omega] (theta = 0 hanging down, theta = pi upright), input u = torque
    theta' = omega,   omega' = -(g / l) sin(theta) + u / (m l^2)      (point mass, no friction)
    m = 0.5 kg, l = 0.5 m, g = 9.81 m/s^2; discretized by one classical RK4 step per dt = 0.1 s,
    u held over dt.
    c(x, u) = 0.5 e'Qe + 0.5 u'Ru,  e = x - (pi, 0),  Q = I, R = 2
    phi(x) = e'Pe, pi(x) = -K e: the LQR cost-to-go and policy of the linearization at the
    upright goal (:mod:`freehorizon.lqr`)

The angle's error is the plain difference, so theta = -pi counts as 2 pi from upright (the
predecessor's code wrapped it while its runs were recorded and commented the wrap out on
2023-03-29; docs/parameters.md). From both starts the swing-up optimum keeps theta in
[0, pi] (it swings straight up), within pi of upright, where the two errors agree: ``wrap=True``
(e = (wrap_angle(theta - pi), omega), wrap_angle(d) = atan2(sin d, cos d) in [-pi, pi], in c,
phi and pi) has the same optimum, but from zero controls iLQR finds it at fewer horizons
(docs/theory.md). The wrapped costs are smooth except on the ridge theta = 0 (mod 2 pi),
hanging, where the error jumps from -pi to pi.

Starts: ``start="down"`` x0 = (0, 0) (hanging), ``start="75deg"`` x0 = (75 deg, 0) (at rest,
75 degrees from hanging: our reading of the predecessor's "second start at 75 degrees").
M = 0.01 (not given by the predecessor; our choice, so that Omega_M lies well inside the region
where the LQR policy stabilizes the pendulum).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from freehorizon.costs import quadratic_running_cost, zero_terminal_cost
from freehorizon.integrators import rk4
from freehorizon.lqr import LQRTerminal, lqr_terminal
from freehorizon.problem import Problem

MASS = 0.5
LENGTH = 0.5
GRAVITY = 9.81
DT = 0.1
GOAL = np.array([np.pi, 0.0])
Q = np.eye(2)
R = np.array([[2.0]])
THETA = 0  # the index of the angle, the state entry whose error wraps
M = 0.01
STARTS = {"down": np.array([0.0, 0.0]), "75deg": np.array([np.deg2rad(75.0), 0.0])}


def pendulum_ode(x, u, mass: float = MASS, length: float = LENGTH, gravity: float = GRAVITY):
    """Continuous-time pendulum: xdot for x = [theta, omega], u = [torque]."""
    theta, omega = x
    return jnp.stack([omega, -(gravity / length) * jnp.sin(theta) + u[0] / (mass * length**2)])


pendulum_dynamics = rk4(pendulum_ode, DT)
pendulum_running_cost = quadratic_running_cost(Q, R, GOAL, wrap=(THETA,))
pendulum_running_cost_unwrapped = quadratic_running_cost(Q, R, GOAL)


def _running_cost(wrap: bool):
    if not isinstance(wrap, (bool, np.bool_)):
        raise TypeError(f"`wrap` must be True (the wrapped angle error) or False (the plain one); got {wrap!r}")
    return pendulum_running_cost if wrap else pendulum_running_cost_unwrapped


def pendulum_lqr(beta: float = 1.0, *, wrap: bool = False) -> LQRTerminal:
    """The LQR terminal ingredients at the upright goal (phi is a pytree: every beta shares one program).

    ``wrap``: phi and pi wrap the angle's error as the running cost then does (default: plain).
    """
    base = Problem(pendulum_dynamics, _running_cost(wrap), zero_terminal_cost, GOAL, control_dim=1, M=M, beta=beta,
                   name="pendulum")
    return lqr_terminal(base, GOAL, np.zeros(1))


def pendulum(start: str = "down", *, x0=None, M: float = M, beta: float = 1.0, wrap: bool = False) -> Problem:
    """The pendulum swing-up with the LQR terminal cost; ``start`` is "down" or "75deg";
    ``wrap=True``: the wrapped angle error in c and phi."""
    if x0 is None:
        if start not in STARTS:
            raise ValueError(f"`start` must be one of {sorted(STARTS)}; got {start!r}")
        x0 = STARTS[start]
    name = "pendulum" if start == "down" else f"pendulum-{start}"
    if wrap:
        name += "-wrapped"
    return Problem(pendulum_dynamics, _running_cost(wrap), pendulum_lqr(float(beta), wrap=wrap).terminal_cost, x0,
                   control_dim=1, M=M, beta=beta, name=name)
