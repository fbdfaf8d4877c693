"""The predecessor paper's cart-pole (arXiv 2304.00375; parameters from the
authors' public code, with their sources in docs/parameters.md).

    state x = [p, p', theta, theta'] (theta = 0 upright, theta = pi hanging), input u = force on the cart
    point-mass pole (Tedrake, Underactuated Robotics, ch. 3, with psi = theta + pi measured from down):
      p''   = (u + m_p sin(psi) (l psi'^2 + g cos(psi))) / (m_c + m_p sin^2(psi))
      psi'' = (-u cos(psi) - m_p l psi'^2 cos(psi) sin(psi) - (m_c + m_p) g sin(psi))
              / (l (m_c + m_p sin^2(psi)))
    m_c = 1 kg, m_p = 0.01 kg, l = 0.6 m, g = 9.81 m/s^2, no friction; one classical RK4 step per
    dt = 0.1 s, u held over dt.
    c(x, u) = 0.5 e'Qe + 0.5 u'Ru,  goal x = 0 (upright, cart at the origin),  Q = 0.1 I, R = 1
    e = (p, p', wrap_angle(theta), theta'),  wrap_angle(theta) = atan2(sin theta, cos theta) in [-pi, pi]
    phi(x) = e'Pe, pi(x) = -K e: the LQR cost-to-go and policy of the linearization at the goal
    (:mod:`freehorizon.lqr`), with the same wrapped e

The pole angle's error is wrapped, as in the predecessor's code when its cart-pole runs were
recorded (``compute_state_error.m``, March 2023; docs/parameters.md): a pole turned by a full
circle is upright, so theta = 2 pi at rest is in Omega_M and the swing-up may lift the pole
either way round. ``wrap=False`` gives the plain error e = x (theta = 2 pi counts as 2 pi from
upright), for comparison. With the wrap, c, phi and pi are smooth except on the ridge
theta = pi (mod 2 pi), the hanging pole, where the error jumps from pi to -pi (c and phi have
a kink there, pi a jump); the start x0 lies on it.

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
THETA = 2  # the index of the pole angle, the state entry whose error wraps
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
cartpole_running_cost = quadratic_running_cost(Q, R, GOAL, wrap=(THETA,))
cartpole_running_cost_unwrapped = quadratic_running_cost(Q, R, GOAL)


def _running_cost(wrap: bool):
    if not isinstance(wrap, (bool, np.bool_)):
        raise TypeError(f"`wrap` must be True (the wrapped pole-angle error) or False (the plain one); got {wrap!r}")
    return cartpole_running_cost if wrap else cartpole_running_cost_unwrapped


def cartpole_lqr(beta: float = 1.0, *, wrap: bool = True) -> LQRTerminal:
    """The LQR terminal ingredients at the upright goal (phi is a pytree: every beta shares one program).

    ``wrap``: phi and pi wrap the pole angle's error as the running cost does (default) or not.
    """
    base = Problem(cartpole_dynamics, _running_cost(wrap), zero_terminal_cost, GOAL, control_dim=1, M=M, beta=beta,
                   name="cartpole")
    return lqr_terminal(base, GOAL, np.zeros(1))


def cartpole(*, x0=None, M: float = M, beta: float = 1.0, wrap: bool = True) -> Problem:
    """The cart-pole swing-up with the LQR terminal cost; ``wrap=False``: the plain angle error in c and phi."""
    x0 = X0 if x0 is None else x0
    name = "cartpole" if wrap else "cartpole-unwrapped"
    return Problem(cartpole_dynamics, _running_cost(wrap), cartpole_lqr(float(beta), wrap=wrap).terminal_cost, x0,
                   control_dim=1, M=M, beta=beta, name=name)
