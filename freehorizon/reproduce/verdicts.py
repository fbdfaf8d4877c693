"""Every compared number as a :class:`Row`: ours, the reference, their ratio and a verdict.

``quantity`` names a number (the keys of :mod:`freehorizon.reproduce.references`, settings that
change its meaning in the name, e.g. ``J(200)``), ``ours`` is this run's value, and each
:class:`~freehorizon.reproduce.references.Reference` it has (the paper's, then this project's
documented one) gives one row with

    ratio   = ours / reference                   (None for a yes/no claim)
    verdict = "reproduced"  the reference's rule holds (|ratio - 1| <= tol, ratio > 1 + tol, ...)
              "differs"     it does not; ``why`` is the documented reason, or says there is none
              "new"         no reference exists: a measurement of this run

and a ``family``, what its verdict is about: ``"paper"`` (the reference is the paper's or the
authors' code's: does this reproduce the paper?) or ``"published"`` (this project's own published
number: a regression test of this code against its docs); ``""`` for a new row.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from freehorizon.reproduce.references import FAMILIES, Reference, families
from freehorizon.report.serialize import to_jsonable

VERDICTS = ("reproduced", "differs", "new")

RULES = (
    "reproduced: the reference's rule holds; for a number, |ours / reference - 1| <= tol, with tol given per number "
    "and its reason (T*, transfer times and counts exact; documented costs to the digits their page prints; curves "
    "the paper draws without digits 0.1 %); for a claim 'costlier than' ours / reference > 1 + tol; for a yes/no "
    "claim, the same answer.",
    "differs: the rule fails; 'why' gives the documented reason (docs/car.md, docs/theory.md, docs/mujoco.md, "
    "docs/parameters.md) or says there is none.",
    "new: no published or documented value exists; the number is a measurement of this run.",
)
FAMILY_TEXT = {"paper": "the paper or the authors' code (does this reproduce the paper?)",
               "published": "this project's published numbers (a regression test of this code against its docs)"}
QUICK_NEW = "not comparable at --quick settings: measured by this run"


@dataclasses.dataclass(frozen=True)
class Row:
    """One compared number: ``ours`` against ``reference`` (None for a new measurement).

    source: where the reference comes from; rule: the verdict rule as text; ratio: ours / reference
    (None for yes/no claims, a missing value or no reference); verdict: one of :data:`VERDICTS`;
    why: the rule that held, or the documented reason for a difference; family: one of
    :data:`~freehorizon.reproduce.references.FAMILIES`, "" for a new row (module docstring).
    """

    quantity: str
    ours: Any
    reference: Any
    source: str
    rule: str
    ratio: float | None
    verdict: str
    why: str
    family: str = ""


def _rule(ref: Reference) -> str:
    if ref.kind == "same" or (ref.kind == "equal" and ref.tol == 0):
        return "ours = reference"
    if ref.kind == "equal":
        return f"|ours / reference - 1| <= {ref.tol:g}"
    if ref.kind == "above":
        return f"ours / reference > {1 + ref.tol:g}"
    return f"ours / reference < {1 - ref.tol:g}"


def _holds(ref: Reference, ours, ratio: float | None) -> bool:
    if ref.kind == "same":
        return ours == ref.value
    if ratio is None or not math.isfinite(ratio):
        return False
    if ref.kind == "equal":
        return abs(ratio - 1.0) <= ref.tol
    return ratio > 1.0 + ref.tol if ref.kind == "above" else ratio < 1.0 - ref.tol


def compare(quantity: str, ours) -> tuple[Row, ...]:
    """The rows of ``quantity``: one per reference it has (paper first), or one "new" row (module docstring).

    ``ours`` None means the run did not produce the value (e.g. Omega_M not reached by T_max).
    """
    ours = to_jsonable(ours)
    refs = families(quantity)
    if not refs:
        return (Row(quantity, ours, None, "", "", None, "new",
                    "no published or documented value: measured by this run"),)
    rows = []
    for family, ref in refs:
        ratio = None
        if ref.kind != "same" and isinstance(ours, (int, float)) and not isinstance(ours, bool):
            ratio = float(ours) / float(ref.value)
        rule = _rule(ref)
        if _holds(ref, ours, ratio):
            verdict, why = "reproduced", f"{rule} ({ref.why_tol})"
        else:
            missing = "ours: not obtained by this run; " if ours is None else ""
            verdict = "differs"
            why = missing + (f"known: {ref.known}" if ref.known else f"no documented reason ({rule} fails)")
        rows.append(Row(quantity, ours, to_jsonable(ref.value), ref.source, rule, ratio, verdict, why, family))
    return tuple(rows)


def counts(rows) -> dict[str, int]:
    """How many rows of each family reproduced and differ (``"paper reproduced"``, ``"published differs"``,
    ...) and how many are new."""
    found = {f"{family} {verdict}": sum(r.family == family and r.verdict == verdict for r in rows)
             for family in FAMILIES for verdict in ("reproduced", "differs")}
    return found | {"new": sum(r.verdict == "new" for r in rows)}


def compared(*pairs) -> list[Row]:
    """compare() over (quantity, ours) pairs, flattened."""
    return [row for quantity, ours in pairs for row in compare(quantity, ours)]


def quotient(a, b):
    """a / b, None when either is missing or b is 0."""
    return None if a is None or b is None or b == 0 else a / b
