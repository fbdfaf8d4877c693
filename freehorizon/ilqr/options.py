"""Solver settings (:class:`Options`) and the fixed thresholds of the iteration, named.

The constants are fixed rules of the iteration, not settings; the docstrings of the pieces that
use them (:mod:`freehorizon.ilqr.iterate`, :mod:`freehorizon.ilqr.riccati`) give the reasons.
"""

from __future__ import annotations

import dataclasses

from freehorizon._checks import check_bool, check_int, check_scalar

CURVATURE_STALE_RATIO = 0.1  # kept DDP curvature is stale once a step gains > this x the step before
REL_DECREASE_FLOOR = 1e-300  # floor of |J| in the relative decrease (J_old - J) / |J_old|
RESUME_BATCHES_ABOVE = 1  # the line search restarts this many batches above the last accepted one
UNROLLED_CHOLESKY_MAX_M = 4  # largest m whose Quu + mu I is solved by an unrolled Cholesky
MAX_ITER = 100_000  # largest Options.max_iter: the trace holds TRACE_BYTES_PER_ITER for each of max_iter + 1
OFF_BY_DEFAULT = ("rtol_window", "anderson")  # fields left out of repr(Options) at their defaults
TRACE_BYTES_PER_ITER = 9 * 8  # Trace: 9 fields of float64 per iteration (on the device, and again on the host)
MAX_ANDERSON = 10  # largest Options.anderson (history depth)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Options:
    """Solver settings; every field is keyword-only and validated at construction.

    A value outside a field's range is a ``ValueError`` naming the field. Numbers are floats or
    ints, never bools or strings (``second_order="no"`` would be truthy). The stopping rules
    (any one stops the solve CONVERGED) and the regularization schedule are those of
    :mod:`freehorizon.ilqr.iterate`; "relative" means relative to the cost J before the step.

    Attributes:
      max_iter: iteration limit, a count in [1, ``MAX_ITER``]; reaching it stops the solve
        with ``Status.MAX_ITERATIONS``.
      rtol: relative cost decrease (dimensionless, >= 0) below which an accepted step stops
        the solve (with ``rtol_window`` = 1: that one step).
      gtol: stationarity tolerance (dimensionless, >= 0): stop when the model's predicted
        first-order decrease ``-sum beta^k k'Qu`` is at most ``gtol * (1 + |J|)``.
      utol: control-change tolerance (dimensionless, >= 0): stop when the largest control
        change of an accepted step is below ``utol * (1 + max|u|)``.
      alphas: line-search step sizes (fractions of the full step, each in (0, 1]), tried
        largest first; the first accepted wins.
      armijo: sufficient-decrease fraction in (0, 1): a step is accepted when J falls by at
        least ``armijo`` times the decrease the quadratic model predicts.
      mu_min: smallest nonzero Levenberg-Marquardt regularization added to Quu (units of Quu:
        cost per control squared), finite and > 0. mu is 0 until the first failure; a
        failure sets mu = max(mu_min, mu * mu_factor); a success divides it by ``mu_factor``
        and drops it to 0 below mu_min.
      mu_max: largest regularization (units of Quu), finite and > mu_min: a failure past it
        stops the solve with ``Status.NO_DESCENT``.
      mu_factor: factor (dimensionless, > 1) by which mu grows after a failure and shrinks
        after a success.
      second_order: whether the solver may switch to DDP (a bool): once a full Gauss-Newton
        step lowers J by less than ``ddp_switch``, or once a step is accepted only at alpha <
        ``ddp_alpha``, the dynamics' second derivatives are added to Qxx, Quu, Qux. DDP
        converges quadratically near the optimum and takes far better steps where the
        Gauss-Newton model crawls (e.g. the car at horizons too short to reach the goal); a
        failed DDP step falls back to Gauss-Newton. A backend without second derivatives
        (MuJoCo) stays Gauss-Newton.
      ddp_switch: relative decrease (dimensionless, >= 0) of a full Gauss-Newton step below
        which the DDP phase starts (``second_order``).
      ddp_alpha: step size in (0, 1] below which an accepted step starts the DDP phase
        (``second_order``: the Gauss-Newton model is poor there).
      curvature_refresh: relative decrease (dimensionless, >= 0) above which a DDP step
        recomputes the dynamics' second derivatives. They are also recomputed after a step
        accepted at alpha < 1, or one that lowered J by more than ``CURVATURE_STALE_RATIO``
        of what the step before did (convergence has slowed: the kept curvature has gone
        stale); after a smaller full step that keeps converging fast the previous ones are
        kept, since they are most of an iteration's cost. 0 recomputes them after every step.
      rtol_window: number of consecutive accepted steps (an integer >= 1) that must each be
        below ``rtol``, in their relative decrease and (with > 1) in their predicted one
        relative to J, before the solve stops. Windows > 1 are the rule for derivatives by
        finite differences, whose crawling steps alternate between small and smaller decreases
        and whose model can predict gains that the true cost does not show.
      anderson: depth m of Anderson acceleration (type II) of the accepted steps, an integer
        in [0, ``MAX_ANDERSON``]; 0, the default, turns it off. After each accepted step the
        controls extrapolated from the last m + 1 accepted steps (a multisecant quasi-Newton
        step on the fixed point of the iteration, :func:`freehorizon.ilqr.iterate._anderson`)
        are rolled out and replace the step's plan when their cost is lower (one more rollout
        per accepted step; J still never rises). It pays where the Gauss-Newton steps crawl at
        a nearly constant small alpha, as with derivatives by finite differences.
    """

    max_iter: int = 200
    rtol: float = 1e-12
    gtol: float = 1e-14
    utol: float = 1e-12
    alphas: tuple[float, ...] = tuple(0.5**i for i in range(12))
    armijo: float = 1e-4
    mu_min: float = 1e-8
    mu_max: float = 1e10
    mu_factor: float = 10.0
    second_order: bool = True
    ddp_switch: float = 1e-3
    ddp_alpha: float = 0.5
    curvature_refresh: float = 1e-6
    rtol_window: int = 1
    anderson: int = 0

    def __repr__(self) -> str:
        # The fields in OFF_BY_DEFAULT appear only when set: checkpoints and stores key their
        # settings on this repr, so options that are off by default leave those keys unchanged.
        shown = [f for f in dataclasses.fields(self) if f.name not in OFF_BY_DEFAULT or getattr(self, f.name) != f.default]
        return f"Options({', '.join(f'{f.name}={getattr(self, f.name)!r}' for f in shown)})"

    def __post_init__(self):
        max_iter = check_int(self.max_iter, "max_iter")
        if max_iter > MAX_ITER:
            gib = (max_iter + 1) * TRACE_BYTES_PER_ITER / 2**30
            raise ValueError(
                f"`max_iter` must be <= MAX_ITER = {MAX_ITER}; got {max_iter}: its trace arrays "
                f"[max_iter + 1] alone would take {gib:.3g} GiB. Use a smaller `max_iter` (the default is 200)."
            )
        object.__setattr__(self, "max_iter", max_iter)
        object.__setattr__(self, "rtol_window", check_int(self.rtol_window, "rtol_window"))
        object.__setattr__(self, "anderson", check_int(self.anderson, "anderson", min=0, max=MAX_ANDERSON))
        for name in ("rtol", "gtol", "utol", "curvature_refresh", "ddp_switch"):
            object.__setattr__(self, name, check_scalar(getattr(self, name), name, nonnegative=True))
        if isinstance(self.alphas, (str, bytes)) or not hasattr(self.alphas, "__iter__"):
            raise ValueError(f"`alphas` must be a non-empty sequence of step sizes in (0, 1]; got {self.alphas!r}")
        alphas = tuple(check_scalar(a, "alphas") for a in self.alphas)
        if not alphas or any(not (0 < a <= 1) for a in alphas):
            raise ValueError(f"`alphas` must be a non-empty sequence in (0, 1]; got {self.alphas!r}")
        object.__setattr__(self, "alphas", tuple(sorted(alphas, reverse=True)))
        armijo = check_scalar(self.armijo, "armijo")
        if not 0 < armijo < 1:
            raise ValueError(f"`armijo` must lie in (0, 1); got {self.armijo!r}")
        object.__setattr__(self, "armijo", armijo)
        # mu_min > 0: a failure raises mu to max(mu_min, mu * mu_factor), which from mu = 0 stays 0.
        object.__setattr__(self, "mu_min", check_scalar(self.mu_min, "mu_min", positive=True))
        object.__setattr__(self, "mu_max", check_scalar(self.mu_max, "mu_max"))
        object.__setattr__(self, "mu_factor", check_scalar(self.mu_factor, "mu_factor"))
        if not self.mu_factor > 1:
            raise ValueError(f"`mu_factor` must be > 1; got {self.mu_factor!r}")
        if not self.mu_max > self.mu_min:
            raise ValueError(f"`mu_max` must be larger than `mu_min` = {self.mu_min}; got {self.mu_max!r}.")
        object.__setattr__(self, "second_order", check_bool(self.second_order, "second_order"))
        ddp_alpha = check_scalar(self.ddp_alpha, "ddp_alpha")
        if not 0 < ddp_alpha <= 1:
            raise ValueError(f"`ddp_alpha` must lie in (0, 1] (a step size); got {self.ddp_alpha!r}")
        object.__setattr__(self, "ddp_alpha", ddp_alpha)
