"""What a solve returns: :class:`Solution`, its :class:`Status` and the per-iteration trace."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np


class Status(enum.Enum):
    """Why the solver stopped; ``.message`` says what to do about it."""

    RUNNING = 0
    CONVERGED = 1
    MAX_ITERATIONS = 2
    NO_DESCENT = 3
    NON_FINITE = 4

    @property
    def message(self) -> str:
        return _STATUS_MESSAGES[self]


_STATUS_MESSAGES = {
    Status.RUNNING: "The solver has not finished.",
    Status.CONVERGED: "Converged: the predicted decrease, the relative cost change or the step is below tolerance.",
    Status.MAX_ITERATIONS: (
        "Stopped at the iteration limit before convergence: increase `Options.max_iter`, "
        "or warm-start with a better `us_init`."
    ),
    Status.NO_DESCENT: (
        "No step lowered the cost even with regularization `Options.mu_max`: the plan is a "
        "stationary point to within round-off or the model is not smooth there; check the "
        "derivatives, loosen `Options.rtol`, or start from a different `us_init`."
    ),
    Status.NON_FINITE: (
        "The rollout of the initial guess is not finite: the dynamics or costs returned NaN/inf "
        "along it. Check `dynamics` and the costs, and pass a smaller or different `us_init`."
    ),
}


@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """One iteration of the trace: the cost before the step and what the step did."""

    iteration: int
    cost: float
    mu: float
    alpha: float  # accepted step size; 0 when no step was accepted
    expected_decrease: float  # predicted by the quadratic model at the accepted alpha
    accepted: bool
    second_order: bool = False  # the step came from the DDP sweep (dynamics' curvature on)
    curvature: bool = False  # the dynamics' second derivatives were (re)computed after the step
    trials: int = 0  # line-search batches tried (each of Backend.batch step sizes); 0 when stationary
    extrapolated: bool = False  # the Anderson-extrapolated plan replaced the step's (Options.anderson)


@dataclasses.dataclass(frozen=True)
class Solution:
    """The FH-OCP solution at horizon ``T``.

    xs [T+1, n], us [T, m]; K [T, m, n] and k [T, m] are the feedback and feedforward terms of
    the backward pass at the returned plan (time-varying LQR about it: u = us + K (x - xs)).
    ``running_cost`` = sum beta^k c, ``terminal_cost`` = phi(xs[T]) (not discounted),
    ``total_cost`` = running_cost + beta^T phi(xs[T]).

    Control limits: ``u_min``, ``u_max`` [m] (-inf / +inf where open; all open without limits)
    and ``clamped`` [T, m] bool, the controls of the plan at a bound with the gradient pushing
    out of the box (all False without limits). K's rows of clamped controls are zero, so the
    feedback law consistent with the solver is u = clip(us + K (x - xs), u_min, u_max).
    """

    xs: np.ndarray
    us: np.ndarray
    K: np.ndarray
    k: np.ndarray
    running_cost: float
    terminal_cost: float
    total_cost: float
    T: int
    beta: float
    iterations: int
    status: Status
    trace: tuple[IterationRecord, ...]
    clamped: np.ndarray | None = None  # [T, m] bool; None is filled with all False
    u_min: np.ndarray | None = None  # [m]; None is filled with -inf
    u_max: np.ndarray | None = None  # [m]; None is filled with +inf
    # The derivatives along the returned plan, left on the device for a continuation
    # (``solve(..., extends=this)``); not part of the result's value.
    _linearization: Any = dataclasses.field(default=None, repr=False, compare=False)

    def __post_init__(self):
        T, m = np.shape(self.us)
        if self.clamped is None:
            object.__setattr__(self, "clamped", np.zeros((T, m), bool))
        if self.u_min is None:
            object.__setattr__(self, "u_min", np.full(m, -np.inf))
        if self.u_max is None:
            object.__setattr__(self, "u_max", np.full(m, np.inf))

    @property
    def bounded(self) -> bool:
        """Whether any control limit is finite."""
        return bool(np.any(np.isfinite(self.u_min)) or np.any(np.isfinite(self.u_max)))

    def __getstate__(self):  # pickle / copy: the result's value, not the device-side linearization
        return dict(self.__dict__, _linearization=None)

    def __setstate__(self, state):
        self.__dict__.update({"clamped": None, "u_min": None, "u_max": None, **state})
        self.__post_init__()

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def message(self) -> str:
        return self.status.message
