"""The predecessor paper's cart-pole (arXiv 2304.00375; parameters from the
authors' public code, with their sources in docs/parameters.md).

    state x = [p, p', theta, theta'] (theta = 0 upright, theta = pi hanging), input u = force on the cart
    point-mass pole (Tedrake, Underactuated Robotics, ch. 3, with psi = theta + pi measured from down):
      p''   = (u + m_p sin(psi) (l psi'^2 + g cos(psi))) / (m_c + m_p sin^2(psi))
      psi'' = (-u cos(psi) - m_p l psi'^2 cos(psi) sin(psi) - (m_c + m_p) g sin(psi))
              / (l (m_c + m_p sin^2(psi)))
    m_c = 1 kg, m_p = 0.01 kg, l = 0.6 m, g = 9.81 m/s^2, no friction; one classical RK4 step per
    dt = 0.1 s, u held over dt.
    c(x, u) = 0.5 x'Qx + 0.5 u'Ru,  goal x = 0 (upright, cart at the origin),  Q = 0.1 I, R = 1
    phi = the LQR cost-to-go of the linearization at the goal (:mod:`freehorizon.lqr`)

Start: x0 = (0, 0, pi, 0), the pole hanging. M = 0.01 (our choice; not given by the predecessor).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from freehorizon.costs import quadratic_running_cost, zero_terminal_cost
from freehorizon.integrators import rk4
from freehorizon.lqr import LQRTerminal, lqr_terminal
from freehorizon.problem import Problem

CART_MASS = 1.0
POLE_MASS = 0.01
POLE_LENGTH = 0.6
GRAVITY = 9.81
DT = 0.1
GOAL = np.zeros(4)
Q = 0.1 * np.eye(4)
R = np.array([[1.0]])
M = 0.01
X0 = np.array([0.0, 0.0, np.pi, 0.0])


def cartpole_ode(x, u, cart_mass: float = CART_MASS, pole_mass: float = POLE_MASS, length: float = POLE_LENGTH,
                 gravity: float = GRAVITY):
    """Continuous-time cart-pole: xdot for x = [p, p', theta, theta'], u = [force]."""
    _, v, theta, omega = x
    s, c = jnp.sin(theta + jnp.pi), jnp.cos(theta + jnp.pi)
    den = cart_mass + pole_mass * s**2
    acc = (u[0] + pole_mass * s * (length * omega**2 + gravity * c)) / den
    alpha = (-u[0] * c - pole_mass * length * omega**2 * c * s - (cart_mass + pole_mass) * gravity * s) / (length * den)
    return jnp.stack([v, acc, omega, alpha])


cartpole_dynamics = rk4(cartpole_ode, DT)
cartpole_running_cost = quadratic_running_cost(Q, R, GOAL)


def cartpole_lqr(beta: float = 1.0) -> LQRTerminal:
    """The LQR terminal ingredients at the upright goal (phi is a pytree: every beta shares one program)."""
    base = Problem(cartpole_dynamics, cartpole_running_cost, zero_terminal_cost, GOAL, control_dim=1, M=M, beta=beta,
                   name="cartpole")
    return lqr_terminal(base, GOAL, np.zeros(1))


def cartpole(*, x0=None, M: float = M, beta: float = 1.0) -> Problem:
    """The cart-pole swing-up with the LQR terminal cost."""
    x0 = X0 if x0 is None else x0
    return Problem(cartpole_dynamics, cartpole_running_cost, cartpole_lqr(float(beta)).terminal_cost, x0,
                   control_dim=1, M=M, beta=beta, name="cartpole")
