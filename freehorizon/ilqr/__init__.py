"""FH-OCP by iLQR: the one solver of this project.

The problem, with the names of this package (paper eq. (FH-OCP); ``beta < 1`` is D-ACOCP's
weighting):

    minimize over us [T, m]   J(us) = sum_{k<T} beta^k c(xs[k], us[k]) + beta^T phi(xs[T])
    subject to                xs[k+1] = f(xs[k], us[k]),  xs[0] = x0,   xs [T+1, n]
                              u_min <= us[k] <= u_max   (control limits; open by default)

Each iteration: a backward pass (:mod:`.riccati`) gives K [T, m, n] and k [T, m]; a line
search tries ``u = us[k] + alpha k[k] + K[k] (x - xs[k])`` for the alphas of
``Options.alphas`` in backtracking order (a backend may try several at once) and accepts a
step when the true cost decreases by at least ``armijo`` times the decrease the quadratic
model predicts, ``-(alpha sum beta^k k'Qu + alpha^2/2 sum beta^k k'Quu k)``. No accepted step
ever raises J. ``mu`` (Levenberg-Marquardt) starts at 0, grows on a failed backward pass or
line search and shrinks after success (:mod:`.iterate`). With control limits it is
control-limited DDP: k is each stage's box QP (:mod:`.boxqp`), K acts on the free controls,
and every control applied is clamped to the box (an initial guess outside it is projected).

The horizon is padded: a program is compiled for a *capacity* ``Tp >= T`` and T is a traced
integer, stages ``k >= T`` being no-ops (x frozen, zero cost, zero gains). Solving many
horizons below one capacity compiles once; such a program skips blocks of ``BLOCK`` stages
wholly past T (:mod:`.padding`), so a short T is not charged for the padding.

Systems plug in through a :class:`Backend` (rollouts and linearizations); the iteration is
written once: JAX systems run it inside one compiled ``lax.while_loop`` (:mod:`.program`),
backends that are not JAX-traceable (MuJoCo's C library) run the same step function from
Python (:func:`solve_backend`).

Modules: result (Solution, Status, IterationRecord), options (Options and the iteration's
named thresholds), backend (the JaxProblem and Backend protocols, Derivatives, Rollout,
JaxBackend), padding, boxqp (the box QP of a stage, the small SPD solves), riccati
(backward_pass), iterate (the step), program (compiled programs), solve.
"""

from freehorizon._checks import check_horizon
from freehorizon.ilqr.backend import Backend, Derivatives, JaxBackend, JaxProblem, Rollout
from freehorizon.ilqr.boxqp import BoxQP, box_qp
from freehorizon.ilqr.options import Options
from freehorizon.ilqr.padding import BLOCK
from freehorizon.ilqr.program import clear_programs, compile_count
from freehorizon.ilqr.result import IterationRecord, Solution, Status
from freehorizon.ilqr.riccati import BackwardPass, backward_pass
from freehorizon.ilqr.solve import solve, solve_backend

__all__ = [
    "BLOCK",
    "Backend",
    "BackwardPass",
    "BoxQP",
    "Derivatives",
    "IterationRecord",
    "JaxBackend",
    "JaxProblem",
    "Options",
    "Rollout",
    "Solution",
    "Status",
    "backward_pass",
    "box_qp",
    "check_horizon",
    "clear_programs",
    "compile_count",
    "solve",
    "solve_backend",
]
