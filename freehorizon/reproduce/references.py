"""The numbers `freehorizon reproduce` compares with, each with its source, tolerance and known difference.

A :class:`Reference` is one number (or yes/no claim) and how ours is judged against it:

    kind "equal":  reproduced when |ours / value - 1| <= tol   (tol = 0: exactly equal)
    kind "above":  reproduced when ours / value > 1 + tol      (a claim "costlier than", e.g. MPC-20)
    kind "below":  reproduced when ours / value < 1 - tol      (a claim "smaller than")
    kind "same":   reproduced when ours == value               (a yes/no claim; no ratio)

``tol`` carries its reason (``why_tol``): integers the search returns (T*, transfer times,
counts) are exact; costs of a deterministic float64 solve are judged to the digits their source
prints; curves the paper draws without digits get 0.1 %. ``known`` is the documented reason why
ours differs, shown as the verdict's reason when it does (an empty string: no known reason, the
difference is news).

Two tables: :data:`PAPER` holds the paper's numbers (the AC-OCP paper, by table, figure or
section) and the authors' public code's (as recorded in ``docs/parameters.md``); :data:`PROJECT`
holds this project's documented measurements (the docs page and its date), so a rerun shows
whether the documented results still hold. Nothing here is read from outside the repository.
"""

from __future__ import annotations

import dataclasses

KINDS = ("equal", "above", "below", "same")

EXACT = "an integer the search returns: exact"
DOC_DIGITS = "a deterministic float64 solve, judged to the digits the page prints"
CURVE = "the paper draws the curve without digits: 0.1 %"
UNCONVERGED = ("the MuJoCo horizons stop at their iteration budget (MAX_ITERATIONS), not at a stationary point: "
               "T* and J^M of unconverged plans move by a few steps and per cent with solver details "
               "(docs/mujoco.md, docs/decisions.md)")


@dataclasses.dataclass(frozen=True)
class Reference:
    """One number to compare with: ``value`` (a float, an int or a bool claim), its ``source``, the rule.

    kind, tol: the verdict rule (module docstring); why_tol: the reason for ``tol``; known: the
    documented reason why ours differs ("" when none is known).
    """

    value: float | int | bool
    source: str
    kind: str = "equal"
    tol: float = 0.0
    why_tol: str = EXACT
    known: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"`kind` must be one of {', '.join(KINDS)}; got {self.kind!r}")
        if not self.tol >= 0:
            raise ValueError(f"`tol` must be >= 0; got {self.tol!r}")
        if self.kind != "same" and (isinstance(self.value, bool) or self.value == 0):
            raise ValueError(f"`value` of a {self.kind!r} reference must be a nonzero number (ours / value is "
                             f"its ratio); got {self.value!r}")


def _table2(case: int, policy: str, value: int) -> tuple[str, Reference]:
    return (f"mpc case {case}: {policy} transfer time (10-step grid)",
            Reference(value, f"the paper, Table II ({policy}, case {case})"))


def _converges(case: int, figure: str) -> tuple[str, Reference]:
    """Sec. V-B: J^T at a long horizon equals the reference (the curve of ``figure``)."""
    return (f"car case {case}: J_T at T = 150 / reference",
            Reference(1.0, f"the paper, Sec. V-B and Fig. 2 ({figure})", tol=1e-3, why_tol=CURVE))


_MPC_COST = "the paper, Sec. V-C and Fig. 4 (a, c)"


def _mpc_cost(case: int, policy: str, verdict: str) -> tuple[str, Reference]:
    """Sec. V-C: MPC-N's closed-loop cost over the reference, "optimal" (equal) or "suboptimal" (above)."""
    return (f"mpc case {case}: {policy} J(200) / reference",
            Reference(1.0, f"{_MPC_COST}: {verdict}", kind="above" if verdict == "suboptimal" else "equal", tol=1e-3,
                      why_tol=CURVE))


_SMALL_M_GAP = "the first hitting time is not the AC-OCP optimum at small M: the gap plateaus at about 0.027"


def _theorem1(case: int, gap: str) -> tuple[str, Reference]:
    """Theorem 1 at the smallest M swept; ``gap``: the documented gap's text after ``_SMALL_M_GAP``."""
    return (f"theory case {case}: J^M at M = 0.0003 / J* (T = 500)",
            Reference(1.0, "the paper, Theorem 1 (M -> 0)", tol=1e-3, why_tol="a limit: 0.1 % at the smallest M swept",
                      known=f"{_SMALL_M_GAP}{gap} (docs/theory.md, M -> 0)"))


_CARTPOLE = ("the authors' iLQR accepted cost increases and stopped far from a stationary point: their ~262 is "
             "not a reference value; ours wraps the pole angle as their March 2023 code did (docs/parameters.md)")

PAPER: dict[str, Reference] = {
    # Table I / Fig. 2 (b, d): the first hitting time on the authors' 10-step grid.
    "car case 1: T* (10-step grid)": Reference(80, "the paper, Table II (ours, case 1) and Fig. 2 (b)"),
    "car case 2: T* (10-step grid)": Reference(40, "the paper, Table II (ours, case 2) and Fig. 2 (d)"),
    # Sec. V-B: "for any T > T(Omega_M), the cost J^T converges to the true optimal cost".
    **dict(_converges(case, figure) for case, figure in ((1, "a"), (2, "c"))),
    **dict(_table2(c, p, v) for c, row in ((1, (80, 70, 130, 130)), (2, (40, 60, 90, 90)))
           for p, v in zip(("ours", "MPC-20", "MPC-40", "MPC-80"), row)),
    # Sec. V-C: which MPC-N converge to the optimal cost (J(T) over a long run / the reference).
    **{f"mpc case {case}: ours J(200) / reference": Reference(
        1.0, f"the paper, Fig. 4 ({'a' if case == 1 else 'c'}): ours on the reference line", tol=1e-3, why_tol=CURVE,
        known="the closed-loop score includes the car's brake after T* (50 v(T*)^2, docs/mpc.md); the paper's "
              "curve is presumably the plan's FH-OCP cost") for case in (1, 2)},
    **dict(_mpc_cost(case, policy, verdict) for policy, verdicts in (("MPC-20", ("suboptimal", "suboptimal")),
                                                                    ("MPC-40", ("suboptimal", "optimal")),
                                                                    ("MPC-80", ("optimal", "optimal")))
           for case, verdict in zip((1, 2), verdicts)),
    # Theorem 1: J^M -> J* as M -> 0 (here: at the smallest M swept).
    **dict([_theorem1(1, ""), _theorem1(2, ", 5.8e-3 of J* on case 2")]),
    # Sec. IV, final remark: a smaller beta gives a smaller region of attraction.
    "discount: starts reaching Omega_M at the smallest beta / at beta = 1": Reference(
        1.0, "the paper, Sec. IV (remark after Theorem 2: myopic policies)", kind="below", tol=0.0,
        why_tol="a strict inequality between counts"),
    # Sec. V-B: "The fish model fails to converge without a terminal cost".
    "fish case 1: iLQR converges without a terminal cost": Reference(
        False, "the paper, Sec. V-B", kind="same", why_tol="a yes/no claim",
        known="the plan without phi does end inside Omega_M (docs/mujoco.md): the paper's claim holds in the "
              "solver's sense only"),
    # The predecessor's LQR-terminal systems: the authors' recorded totals (docs/parameters.md).
    "pendulum: swing-up cost (T = 150, phi = 0)": Reference(
        96.93, "the authors' public code (docs/parameters.md)", tol=1e-3, why_tol="their 4 printed digits",
        known="the authors' iLQR accepted cost increases and stopped ~0.2 % above the optimum of the same "
              "problem (docs/parameters.md)"),
    "cartpole: swing-up cost (T = 150, phi = 0)": Reference(
        262.0, "the authors' public code (docs/parameters.md, \"~262\")", tol=1e-2, why_tol="\"~262\": 1 %",
        known=_CARTPOLE),
}

_CAR = "docs/car.md (2026-12-15)"
_MPC = "docs/mpc.md (2026-12-15)"
_THEORY = "docs/theory.md (2026-12-15)"
_THEORY_CARTPOLE = "docs/theory.md (2026-12-16, the wrapped pole angle)"
_MUJOCO = "docs/mujoco.md (2026-12-15)"
_NOISE = "disturbance case 1 (20 trials, 200 steps)"
_MPC_NOISE = "docs/mpc.md (2026-12-16)"
RESOLVE_ROUNDOFF = ("re-solves that do not reach Omega_M follow their T_max plan, which moves with round-off: "
                    "three trials differ by 0.8-1.3 between two compilations of the same arithmetic (docs/mpc.md)")


def _doc(value, source, *, tol=0.0, why_tol=EXACT, known=""):
    return Reference(value, source, tol=tol, why_tol=why_tol, known=known)


def _cost(value, source, digits: int, known=""):
    """A documented cost printed with ``digits`` significant digits: tol = half a unit of the last one."""
    return Reference(value, source, tol=0.5 * 10.0 ** (1 - digits), why_tol=DOC_DIGITS, known=known)


PROJECT: dict[str, Reference] = {
    "car case 1: T* (1-step)": _doc(77, _CAR),
    "car case 2: T* (1-step)": _doc(39, _CAR),
    "car case 1: J^M": _cost(287.2685, _CAR, 7),
    "car case 2: J^M": _cost(4.8053, _CAR, 5),
    "car case 1: J reference (T = 500, phi = 0)": _cost(287.1929, _CAR, 7),
    "car case 2: J reference (T = 500, phi = 0)": _cost(4.7302, _CAR, 5),
    "mpc case 1: ours J(200)": _cost(287.458, _MPC, 6),
    "mpc case 2: ours J(200)": _cost(5.059, _MPC, 4),
    "mpc case 1: MPC-80 J(200)": _cost(287.193, _MPC, 6),
    "mpc case 2: MPC-80 J(200)": _cost(4.730, _MPC, 4),
    "mpc case 1: ours+MPC-20 after T* J(200)": _cost(287.212, _MPC, 6),
    "mpc case 2: ours+MPC-20 after T* J(200)": _cost(4.753, _MPC, 4),
    **{f"{_NOISE} level {lv:g}: {p} J mean": _cost(v, _MPC_NOISE, 6, known=RESOLVE_ROUNDOFF if p == "ours-resolve" else "")
       for lv, p, v in (
        (0.0003, "ours", 287.512), (0.0003, "MPC-80", 287.242), (0.001, "ours", 287.854),
        (0.001, "ours-resolve", 288.063), (0.001, "MPC-80", 287.501), (0.003, "ours", 289.531),
        (0.003, "MPC-80", 288.727))},
    **{f"{_NOISE} level {lv:g}: {p} trials reaching Omega_M": _doc(v, _MPC) for lv, p, v in (
        (0.0003, "ours", 20), (0.001, "ours", 18), (0.001, "MPC-80", 16), (0.003, "ours", 13), (0.003, "MPC-80", 8))},
    "pendulum: swing-up cost (T = 150, phi = 0)": _cost(96.751340, _THEORY, 8),
    "pendulum-75deg: swing-up cost (T = 150, phi = 0)": _cost(70.579376, _THEORY, 8),
    "cartpole: swing-up cost (T = 150, phi = 0)": _cost(111.432183, _THEORY_CARTPOLE, 9),
    "pendulum: shortest T within 0.001 of the reference (T = 150)": _doc(10, _THEORY),
    "pendulum-75deg: shortest T within 0.001 of the reference (T = 150)": _doc(10, _THEORY),
    "cartpole: shortest T within 0.001 of the reference (T = 150)": _doc(60, _THEORY),
    "theory case 1: T* at M = 0.1 (cold rule)": _doc(77, _THEORY),
    "theory case 2: T* at M = 0.1 (cold rule)": _doc(39, _THEORY),
    "theory case 1: J^M at M = 0.1 (cold rule)": _cost(287.2685, _THEORY, 7),
    "theory case 2: J^M at M = 0.1 (cold rule)": _cost(4.8053, _THEORY, 5),
    **{f"discount 5x5 starts, T_max = 120, beta = {b:g}: starts reaching Omega_M": _doc(v, _THEORY)
       for b, v in ((1.0, 17), (0.999, 17), (0.99, 17), (0.97, 13), (0.95, 9))},
    "fish case 1 (grid 25, 30 iterations): T* (1-step)": _doc(142, _MUJOCO, known=UNCONVERGED),
    "fish case 1 (grid 25, 30 iterations): T* (grid)": _doc(150, _MUJOCO, known=UNCONVERGED),
    "fish case 1 (grid 25, 30 iterations): J^M": _cost(53.53, _MUJOCO, 4, known=UNCONVERGED),
    "fish case 2 (grid 50, 20 iterations): T* (1-step)": _doc(954, _MUJOCO, known=UNCONVERGED),
    "fish case 2 (grid 50, 20 iterations): T* (grid)": _doc(1000, _MUJOCO, known=UNCONVERGED),
    "fish case 2 (grid 50, 20 iterations): J^M": _cost(1045.29, _MUJOCO, 6, known=UNCONVERGED),
    "swimmer6 (grid 100, 30 iterations): T* (grid)": _doc(3000, _MUJOCO, known=UNCONVERGED),
    "swimmer6 (grid 100, 30 iterations): T* (1-step)": _doc(2901, _MUJOCO, known=UNCONVERGED),
    "fish case 1 without phi, T = 400: ends in Omega_M": Reference(True, _MUJOCO, kind="same",
                                                                   why_tol="a yes/no claim"),
    **{f"limits case 1, {name}: J^M rises or stays at every tighter limit": Reference(
        True, "freehorizon/experiments/limits.py: a tighter box cannot lower the global optimum", kind="same",
        why_tol="a yes/no claim", known="the search returns local optima, which need not be ordered as the "
                                        "global optima are (freehorizon/experiments/limits.py)")
       for name in ("steer", "accel")},
    "swimmer3 (grid 100, 30 iterations): reaches Omega_M by T = 1500": Reference(
        False, _MUJOCO, kind="same", why_tol="a yes/no claim", known=UNCONVERGED),
}


FAMILIES = ("paper", "published")  # PAPER's references, PROJECT's: what a verdict on each one says


def references(key: str) -> tuple[Reference, ...]:
    """Every number ``key`` is compared with: the paper's (when it has one), then this project's documented one."""
    return tuple(ref for _, ref in families(key))


def families(key: str) -> tuple[tuple[str, Reference], ...]:
    """(family, reference) of every number ``key`` is compared with: ``"paper"`` for :data:`PAPER`'s (does
    this reproduce the paper or the authors' code?), then ``"published"`` for :data:`PROJECT`'s (a
    regression test: does this code still give the number the project published?)."""
    return tuple((family, table[key]) for family, table in zip(FAMILIES, (PAPER, PROJECT)) if key in table)
