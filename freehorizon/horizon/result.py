"""What a first-hitting-time search returns: one row per solved horizon, what the consistency
check after it found (:mod:`freehorizon.horizon.check` computes it) and the AC-OCP result."""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from freehorizon.horizon.rule import Rule
from freehorizon.ilqr import Solution, Status


class HorizonStatus(enum.Enum):
    REACHED = "reached"
    NOT_REACHED = "not_reached"
    UNCONVERGED = "unconverged"
    CHEAPER_FOUND = "cheaper_found"
    SOLVER_FAILED = "solver_failed"

    @property
    def message(self) -> str:
        return {
            HorizonStatus.REACHED: "Omega_M reached: T* is the first hitting time under the warm-start rule.",
            HorizonStatus.NOT_REACHED: (
                "Omega_M was not reached within T_max: no FH-OCP solution with T <= T_max ends in "
                "{phi <= M}. Increase `T_max`, or enlarge `M`."
            ),
            HorizonStatus.UNCONVERGED: (
                "A hit was found but iLQR did not converge at T*: the hit is not certified. "
                "Increase `Options.max_iter` or loosen `Options.rtol`."
            ),
            HorizonStatus.CHEAPER_FOUND: (
                "A plan ending in Omega_M that is cheaper than the answer was found after the search "
                "(result.check says which): the answer is a worse local optimum under this rule. Add "
                "starts to the Rule (ReferenceStart(), corner_starts(...)) or keep Rule(adopt_cheaper=True), the default."
            ),
            HorizonStatus.SOLVER_FAILED: (
                "Omega_M was not reached and iLQR failed (NaN or inf: NON_FINITE) at some horizons, so the "
                "search cannot say that no T <= T_max reaches it. Check the dynamics for overflow along the "
                "plans tried (x0, the initial guess, unbounded controls: set `u_min`/`u_max`), or start from a "
                "better `us_init`; a larger `T_max` alone does not help horizons that fail."
            ),
        }[self]


@dataclasses.dataclass(frozen=True)
class HorizonRow:
    """One solved horizon: J_T = FH-OCP total cost, phi_T = phi(x_T), iLQR iterations and status.

    ``start`` names the initial guess that gave the row: ``"warm"`` (the rule's warm start),
    ``"warm-loose"`` (the warm start, solved only to ``Rule.loose_rtol`` far from Omega_M: its
    CONVERGED means converged to that looser tolerance) or the label of a restart start.
    :meth:`as_dict` writes ``status`` as its name (``"CONVERGED"``), the form of checkpoints and
    JSON; :meth:`from_dict` reads it back.
    """

    T: int
    J_T: float
    phi_T: float
    running: float
    iterations: int
    status: Status
    start: str = "warm"

    @property
    def finite(self) -> bool:
        return self.status is not Status.NON_FINITE

    def as_dict(self) -> dict:
        return dict(dataclasses.asdict(self), status=self.status.name)

    @classmethod
    def from_dict(cls, d: dict) -> "HorizonRow":
        return cls(**dict(d, status=Status[d["status"]]))


@dataclasses.dataclass(frozen=True)
class CheaperPlan:
    """A plan at hand that ends in Omega_M: horizon T, AC-OCP cost, phi(x_T), where it came from.

    ``source`` is ``"start:<label>"`` (a solve of the search), ``"reference"`` (a reference plan
    cut at T) or ``"horizon"`` (another searched horizon). ``us`` [T, m] are its controls when
    the check has them (a solve or a reference cut; a searched horizon replayed from a
    checkpoint has none).
    """

    T: int
    cost: float
    phi: float
    source: str
    us: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)


@dataclasses.dataclass(frozen=True)
class LocalHorizon:
    """A searched horizon T whose J_T is above the cost F_T of a plan of the same horizon at hand."""

    T: int
    J_T: float
    J_other: float
    source: str


@dataclasses.dataclass(frozen=True)
class Check:
    """What the consistency check found (:mod:`freehorizon.horizon.check` says how).

    cheaper: plans ending in Omega_M cheaper than the answer, cheapest first. local: horizons
    whose solve is beaten by a reference cut. compared: how many plans were compared.
    adopted: the plan the result returns instead of the first hit (``Rule(adopt_cheaper=True)``).
    """

    cheaper: tuple[CheaperPlan, ...] = ()
    local: tuple[LocalHorizon, ...] = ()
    compared: int = 0
    adopted: CheaperPlan | None = None

    @property
    def clean(self) -> bool:
        return not self.cheaper

    @property
    def message(self) -> str:
        if self.adopted is not None:
            p = self.adopted
            return (f"adopted a cheaper plan ending in Omega_M at T = {p.T} (J = {p.cost:.6g}, from {p.source}) "
                    "instead of the first hit of the rule.")
        if self.cheaper:
            p = self.cheaper[0]
            return (f"a plan ending in Omega_M at T = {p.T} costs {p.cost:.6g} (from {p.source}), less than "
                    "the answer: the search's branch is a worse local optimum. Add starts to the Rule "
                    "(e.g. ReferenceStart(), corner_starts(...)) or keep Rule(adopt_cheaper=True), the default.")
        note = f"; {len(self.local)} horizon(s) beaten by a reference cut at the same T" if self.local else ""
        return f"no plan at hand ending in Omega_M is cheaper ({self.compared} compared){note}."


@dataclasses.dataclass(frozen=True)
class HorizonResult:
    """The AC-OCP solution.

    T_star: first hitting time (None if not reached). J_M: sum_{k<T*} beta^k c + beta^T* max(phi, M)
    (None if not reached). solution: the FH-OCP Solution at T* (or at the last T solved when not
    reached). table: every horizon solved, in order. rule: the :class:`Rule` that defined x^T.
    check: what the consistency check found (:mod:`freehorizon.horizon.check`).
    """

    T_star: int | None
    J_M: float | None
    solution: Solution
    table: tuple[HorizonRow, ...]
    status: HorizonStatus
    rule: Rule
    T_max: int
    M: float
    beta: float
    check: Check | None = None

    def __post_init__(self):
        if self.T_star is not None and not (self.solution.T == self.T_star and self.solution.terminal_cost <= self.M):
            raise ValueError(
                f"`solution` must be the plan at T* = {self.T_star} ending in Omega_M (phi <= M = {self.M}); got "
                f"T = {self.solution.T}, phi = {self.solution.terminal_cost!r}: a hit whose plan is not in Omega_M "
                "is never reported."
            )

    @property
    def phi_T_star(self) -> float | None:
        return None if self.T_star is None else self.solution.terminal_cost

    @property
    def message(self) -> str:
        if self.status is HorizonStatus.SOLVER_FAILED:
            finite = [row.phi_T for row in self.table if row.finite]
            closest = f"{min(finite):.6g}" if finite else "none (every horizon failed)"
            return (f"iLQR failed (NON_FINITE) at {len(self.table) - len(finite)} of {len(self.table)} horizons "
                    f"searched; the smallest phi(x_T) reached is {closest} (M = {self.M:g}). {self.status.message}")
        if self.check is not None and self.check.adopted is not None:
            return f"{self.status.message} The check {self.check.message}"
        return self.status.message

    def per_T(self) -> list[dict]:
        return [row.as_dict() for row in self.table]
