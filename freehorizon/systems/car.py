"""The paper's car-like robot (Section V, Tables I-II), with its terminal policy.

    state x = [p_x, p_y, theta, v], input u = [a, delta]
    p_x' = v cos(theta),  p_y' = v sin(theta),  theta' = v tan(delta) / L,  v' = a
    discretized by forward Euler, 100 substeps of 0.001 s per dt = 0.1 s, u held over dt.
    c(x, u) = 0.5 e'Qe + 0.5 u'Ru,  phi(x) = 0.5 e'Se,  e = x - (10, 5, 0, 0),  M = 0.1

The paper leaves out most of these numbers; they are the authors' public code's, and
docs/parameters.md lists each with its source.

After T* the paper only needs *some* policy that keeps Omega_M forward invariant (its
assumption A3). The car's linearization at rest is *not* stabilizable (at v = 0 the heading and
the lateral position cannot be moved), so no LQR policy exists; :func:`car_terminal` brakes
instead: a = -v / tau, steering 0 (:class:`BrakeToStop`). Inside Omega_M the position is within
about 0.01 m of the target and the speed within 0.1 m/s, at any heading. With tau = dt the speed
is exactly 0 after one step (Euler with the input held), the car travels |v| dt (1 + 1/100) / 2
<= 0.0051 m while braking (100 Euler substeps) and then never moves again. This keeps x in
Omega_M when the position error at T* is small (about 1e-4 m on the paper's two cases: checked
over 500 steps in tests/test_mpc_policy.py); it is *not* invariant on all of Omega_M (a state on
the boundary moving outward can leave by the braking distance). Zero steering rather than the
last steering: at v = 0 steering does nothing and would cost 0.5 R delta^2 every step.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from freehorizon._checks import check_int, check_scalar
from freehorizon.costs import quadratic_running_cost, quadratic_terminal_cost
from freehorizon.horizon.starts import corner_starts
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
# The car's own restart starts: full acceleration or braking (2 m/s^2) with a hard steer (0.5 rad)
# left or right for the first second. They pick the branch (turn which way, forward or reverse)
# that the cold start alone can miss from starts facing away from the target.
CORNER_STARTS = corner_starts((2.0, 0.5), 10)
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


@dataclasses.dataclass(frozen=True)
class BrakeToStop:
    """u[accel_index] = -x[speed_index] / tau, every other input 0 (see the module docstring).

    For the car: ``BrakeToStop(speed_index=3, accel_index=0, control_dim=2, tau=0.1)``
    (:func:`car_terminal`). tau = dt stops the car in one step.
    """

    speed_index: int
    accel_index: int
    control_dim: int
    tau: float

    def __post_init__(self):
        check_int(self.speed_index, "speed_index", min=0)
        check_int(self.control_dim, "control_dim")
        check_scalar(self.tau, "tau", positive=True)
        if not 0 <= self.accel_index < self.control_dim:
            raise ValueError(f"`accel_index` must lie in [0, control_dim = {self.control_dim}); got {self.accel_index}")

    def __call__(self, x, k: int = 0) -> np.ndarray:
        u = np.zeros(self.control_dim)
        u[self.accel_index] = -float(x[self.speed_index]) / self.tau
        return u


def car_terminal() -> BrakeToStop:
    """The car's terminal policy: brake to a stop in one step (a = -v / dt), steering 0."""
    return BrakeToStop(speed_index=3, accel_index=0, control_dim=2, tau=DT)


def car(case: int = 1, *, x0=None, M: float = M, beta: float = 1.0, accel_max: float | None = None,
        steer_max: float | None = None) -> Problem:
    """The car problem of the paper; ``case`` 1 or 2 picks x0 (and the name) unless ``x0`` is given.

    ``accel_max`` (m/s^2) and ``steer_max`` (rad) are actuator limits: |a| <= accel_max and
    |delta| <= steer_max (box limits ``u_min = -u_max``); None leaves that input unbounded (the
    paper's problem). ``steer_max`` must lie in (0, pi/2): tan(delta) in the model turns at
    pi/2. The name records the limits (``car-case1-steer0.3``).
    """
    if x0 is None:
        if case not in CASES:
            raise ValueError(f"`case` must be one of {sorted(CASES)}; got {case!r}")
        name, x0 = f"car-case{case}", CASES[case]
    else:
        name = "car"
    u_max = np.array([np.inf, np.inf])
    if accel_max is not None:
        u_max[0] = check_scalar(accel_max, "accel_max", positive=True)
        name += f"-accel{u_max[0]:g}"
    if steer_max is not None:
        u_max[1] = check_scalar(steer_max, "steer_max", positive=True)
        if u_max[1] >= np.pi / 2:
            raise ValueError(f"`steer_max` must lie in (0, pi/2) rad (tan(delta) turns at pi/2); got {steer_max!r}")
        name += f"-steer{u_max[1]:g}"
    return Problem(
        car_dynamics,
        car_running_cost,
        car_terminal_cost,
        x0,
        control_dim=2,
        M=M,
        beta=beta,
        name=name,
        terminal_policy=car_terminal(),
        starts=CORNER_STARTS,
        u_min=-u_max,
        u_max=u_max,
    )
