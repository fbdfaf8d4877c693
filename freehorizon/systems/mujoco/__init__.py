"""MuJoCo systems under the one iLQR: f by ``mj_step``, its linearization by ``mjd_transitionFD``.

The problem is FH-OCP / AC-OCP of :mod:`freehorizon.ilqr` and :mod:`freehorizon.horizon` with

    x = (qpos [nq], qvel [nv], act [na])                    state, nx = nq + nv + na
    f(x, u)  = ``substeps`` calls of mj_step with ctrl = sigma(u)   one control step
    dx = x (-) x_ref,  x (+) dx                             tangent, n = 2 nv + na

iLQR works in the tangent space: ``fx [n, n]``, ``fu [n, m]`` are ``mjd_transitionFD``'s A and
B, the gains ``K [m, n]`` act on ``x (-) xs[k]``, so the free joint's unit quaternion (the fish)
is never perturbed off the unit sphere.

    model.py    load_model, suite_model (and the MUJOCO_GL default)
    costs.py    PointTerm, StateTerm, QuadraticCost and the CompiledCost bound to a model
    tangent.py  difference_into / difference / integrate, and the control squash Squash (sigma)
    system.py   MujocoSystem (a freehorizon.problem.System) and its InitialGuess
    backend.py  MujocoBackend (rollout, line_search, derivatives) and one control step
    workers.py  the forked worker processes and their shared buffer
"""

from freehorizon.systems.mujoco.model import load_model, suite_model  # first: sets MUJOCO_GL
from freehorizon.systems.mujoco.backend import MujocoBackend  # noqa: I001
from freehorizon.systems.mujoco.costs import CompiledCost, PointTerm, QuadraticCost, StateTerm
from freehorizon.systems.mujoco.system import InitialGuess, MujocoSystem
from freehorizon.systems.mujoco.tangent import Squash, difference, difference_into, integrate

__all__ = [
    "CompiledCost", "InitialGuess", "MujocoBackend", "MujocoSystem", "PointTerm", "QuadraticCost", "Squash",
    "StateTerm", "difference", "difference_into", "integrate", "load_model", "suite_model",
]
