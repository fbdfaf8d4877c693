"""The rule that defines x^T, and so T*.

iLQR finds a local optimum that depends on its initial guess, and on the car phi(x^T_T) is not
monotone in T, so the first hitting time T* = min {T : phi(x^T_T) <= M} is only defined together
with a rule for initializing every horizon. A :class:`Rule` is that rule, as a value: the search
(:func:`freehorizon.horizon.first_hitting_time`), the re-solving policy and the certificates
take one and record it, and a checkpointed sweep refuses to resume under another.

The default rule (``warm="previous"``, ``restart_every=R``, exact scan from ``T_min``):

    x^T = the best (lowest J_T) of  iLQR from [us^(T-1), 0]  (the solution at T-1, one zero
          appended: the authors' warm start at a 1-step stride)  and, when T = T_min or
          T is a multiple of R, iLQR from each of the rule's ``starts``
          (:mod:`freehorizon.horizon.starts`: the cold start, the reference plan cut to T, ...).

The cold restarts matter: a pure warm chain from T = 1 follows the optimum of horizons too
short to reach the goal, and can stay on a branch whose J^M is far above the one every cold
solve finds (car case 1: docs/decisions.md). ``warm="cold"`` solves every T from the cold start
(path-independent, slower).

More starts make each restart horizon's optimum less dependent on one guess (iLQR is local:
from one guess it can land on a branch whose J^M is well above the one another start finds),
at the price of one solve per start and restart horizon.
Whatever the starts, every x^T is still a *local* optimum: the rule fixes which one, so T* is
deterministic; :mod:`freehorizon.horizon.check` compares the answer with the other plans the
search has at hand and says when one of them is cheaper.

``grid_step=k`` is the paper's procedure: T = k, 2k, ... each warm-started from the previous
grid solution padded with zeros, no restarts; T*_grid is the first grid T that hits.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from freehorizon._checks import check_choice, check_int, check_scalar
from freehorizon.horizon.starts import ReferenceStart, Start, ZeroStart
from freehorizon.ilqr import Status

WARM_STARTS = ("previous", "cold")
ZERO_ONLY = (ZeroStart(),)  # the authors' restarts: the cold start alone
DEFAULT_STARTS = (ZeroStart(), ReferenceStart())  # chosen by benchmarks/local_optima.py
SCREEN_ITERATIONS = 20  # iterations each restart start gets before only the best is converged
CHECK_RTOL = 0.01  # the check counts a plan 1 % cheaper than the answer: below that, the same branch
OFF_BY_DEFAULT = ("loose_rtol",)  # fields left out of Rule.key() at their defaults
LOOSE_MARGIN = 2.0  # a warm horizon is solved loosely only while phi(x_T) > LOOSE_MARGIN * M (``loose_rtol``)


@dataclasses.dataclass(frozen=True)
class Rule:
    """How every horizon of a search is initialized: what defines x^T, and so T*.

    Attributes:
      warm: which plan starts each horizon, ``"previous"`` or ``"cold"``. ``"previous"``:
        each horizon starts from the last finite solution of the search (us^(T-1) for an exact
        scan, the previous grid solution for a grid), padded with zero controls to T
        (:func:`extend_controls`); the first horizon starts from the search's ``us_init``
        (padded or cut to T) or, without one, from the cold start.
        ``"cold"``: every horizon starts from the system's cold start (``us_init=None``: zero
        controls for a JAX Problem, the system's own seed for one that cannot leave u = 0);
        the search's ``us_init`` is ignored.
      restart_every: spacing R of the restart horizons, in control steps (an integer >= 0;
        0 turns restarts off). With ``warm="previous"`` on an exact scan, a horizon T with
        T = T_min or T % R == 0 is also solved from each of ``starts``, in order; a solve
        replaces the best so far unless it is NON_FINITE or its J_T is not lower (a tie keeps
        the earlier one, the warm solve first). A start that gives the same controls as an
        earlier one (the cold start at a first horizon that has no warm start) is not solved
        again. Unused on a grid.
      T_min: the first horizon of an exact scan, in control steps (an integer >= 1). Unused on
        a grid.
      grid_step: spacing k of the grid of horizons, in control steps (an integer >= 1), or
        None. None: the exact scan T = T_min, T_min + 1, ..., T_max. k: the grid T = k, 2k,
        ..., <= T_max.
      starts: the initial guesses of each restart horizon, a non-empty tuple of starts
        (:mod:`freehorizon.horizon.starts`); with ``warm="cold"`` every horizon is solved from
        each of them. Default: the cold start and the reference plan cut to T
        (``DEFAULT_STARTS``); ``ZERO_ONLY`` is the authors' rule.
      system_starts: whether to also try the system's own starts (a bool), ``system.starts``
        (e.g. the car's hard steers), after ``starts``.
      screen: iterations (a count >= 0, default ``SCREEN_ITERATIONS``) each start gets before
        only the lowest-J_T one of them is converged, from where it got to (the warm solve is
        always converged); 0 converges the solve from every start. A start that is behind after
        k iterations is dropped: a restart horizon then costs about one converged solve, not
        one per start.
      adopt_cheaper: whether to return a cheaper plan the check finds (a bool). True (the
        default): when the check after the search (:mod:`freehorizon.horizon.check`) finds a
        plan ending in Omega_M that is cheaper than the first hit, return that plan (its T,
        re-solved from its controls; ``result.check.adopted`` says which): it is a feasible
        AC-OCP plan with a lower J^M. False keeps the first hit and reports the plan with
        ``HorizonStatus.CHEAPER_FOUND``.
      check_rtol: how much cheaper a plan at hand must be for the check to count it, relative
        to J^M (dimensionless, in [0, 1); default ``CHECK_RTOL``).
      loose_rtol: relative tolerance r of the loose warm solves (dimensionless, in (0, 1)), or
        None, the default, which solves every horizon with the search's ``options``. A number
        r is a tolerance schedule for the warm solves: while the previous
        plan ends far from Omega_M (phi(x_T) > ``LOOSE_MARGIN`` M), the warm solve runs with
        ``rtol = r`` and Gauss-Newton steps (``ddp_switch = 0``: the DDP phase only after a
        damped step), and when its plan ends at phi(x_T) <= ``LOOSE_MARGIN`` M it is continued
        with ``options`` from where it stopped; every other solve (near Omega_M, the restarts)
        runs with ``options``. T* and J^M are decided by tight solves only: a hit would be
        missed only if a plan stopped loosely at phi > ``LOOSE_MARGIN`` M (at least M above M)
        ended at phi <= M once converged (:mod:`freehorizon.horizon.search` says how the tests
        bound that move). That argument needs warm solves that converge: where horizons stop at
        their iteration budget (the MuJoCo sweeps), a loose plan's worse warm start propagates
        and T* can move, so the MuJoCo sweeps do not use it.

    A horizon whose solve is NON_FINITE is recorded but does not move the warm chain: the next
    horizon starts from the last finite solution. T* is the first searched T whose solve is
    finite with phi(x^T_T) <= M (T*_grid on a grid).
    """

    warm: str = "previous"
    restart_every: int = 10
    T_min: int = 1
    grid_step: int | None = None
    starts: tuple = DEFAULT_STARTS
    system_starts: bool = True
    screen: int = SCREEN_ITERATIONS
    adopt_cheaper: bool = True
    check_rtol: float = CHECK_RTOL
    loose_rtol: float | None = None

    def __post_init__(self):
        check_choice(self.warm, "warm", WARM_STARTS)
        starts = tuple(self.starts) if isinstance(self.starts, (tuple, list)) else None
        if not starts or not all(isinstance(s, Start) for s in starts):
            raise ValueError(f"`starts` must be a non-empty tuple of starts (freehorizon.horizon.starts: ZeroStart(), "
                             f"ReferenceStart(), ...); got {self.starts!r}")
        object.__setattr__(self, "starts", starts)
        for flag in ("system_starts", "adopt_cheaper"):
            if not isinstance(getattr(self, flag), bool):
                raise ValueError(f"`{flag}` must be True or False; got {getattr(self, flag)!r}")
        object.__setattr__(self, "screen", check_int(self.screen, "screen", min=0))
        rtol = check_scalar(self.check_rtol, "check_rtol")
        if not 0.0 <= rtol < 1.0:
            raise ValueError(f"`check_rtol` must lie in [0, 1); got {rtol}")
        object.__setattr__(self, "check_rtol", rtol)
        if self.loose_rtol is not None:
            loose = check_scalar(self.loose_rtol, "loose_rtol")
            if not 0.0 < loose < 1.0:
                raise ValueError(f"`loose_rtol` must be None (off) or lie in (0, 1), e.g. 1e-3; got {self.loose_rtol!r}")
            object.__setattr__(self, "loose_rtol", loose)
        object.__setattr__(self, "restart_every", check_int(self.restart_every, "restart_every", min=0))
        object.__setattr__(self, "T_min", check_int(self.T_min, "T_min"))
        if self.grid_step is not None:
            object.__setattr__(self, "grid_step", check_int(self.grid_step, "grid_step"))

    @property
    def exact(self) -> bool:
        """True for the 1-step scan from T_min, False for the paper's grid."""
        return self.grid_step is None

    def restarts_at(self, T: int) -> bool:
        """Whether horizon T is also solved from the cold start (see ``restart_every``)."""
        return (self.exact and self.warm == "previous" and self.restart_every > 0
                and (T == self.T_min or T % self.restart_every == 0))

    def key(self) -> dict:
        """The fields that define the rule (``dataclasses.asdict``), those in ``OFF_BY_DEFAULT``
        only when set: checkpoints key on it, so a field that is off keeps stored sweeps valid."""
        fields = {f.name: f.default for f in dataclasses.fields(self)}
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in OFF_BY_DEFAULT or v != fields[k]}

    def loose_options(self, options):
        """The Options of a loose warm solve (see ``loose_rtol``); None when the schedule is off."""
        if self.loose_rtol is None:
            return None
        return dataclasses.replace(options, rtol=max(options.rtol, self.loose_rtol), ddp_switch=0.0)

    def starts_for(self, system) -> tuple:
        """The starts tried at a restart horizon of ``system``: the rule's, then the system's own."""
        return self.starts + (tuple(system.starts) if self.system_starts else ())


def improves(candidate, best) -> bool:
    """Whether a solve ``candidate`` replaces ``best`` (a Solution or None) under a Rule: it does
    unless it is NON_FINITE or its J_T is not lower (a tie keeps ``best``; a NaN best is replaced)."""
    return best is None or (candidate.status is not Status.NON_FINITE
                            and not (candidate.total_cost >= best.total_cost))


def extend_controls(us: np.ndarray, T: int) -> np.ndarray:
    """us [T', m] -> [T, m], padding with zero rows (or truncating): the warm start's padding."""
    us = np.asarray(us)
    out = np.zeros((T, us.shape[1]))
    n = min(T, us.shape[0])
    out[:n] = us[:n]
    return out


# The authors' rule, bit for bit: restarts from zero controls alone, no system starts, the first
# hit returned as it is (the consistency check still reports a cheaper plan: CHEAPER_FOUND).
AUTHORS_RULE = Rule(starts=ZERO_ONLY, system_starts=False, screen=0, adopt_cheaper=False)
