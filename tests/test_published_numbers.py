"""The numbers README.md and the docs publish from running code are the stored report's.

The stored report is ``docs/report/report.md``, written by ``freehorizon reproduce``: each part's
table gives every quantity's value ("ours", 7 significant digits). :data:`PUBLISHED` is the map,
small and explicit: a page, a pattern that finds the published numbers in its text (whitespace
and line breaks read as one space) and, per number, the report quantity it is (or a function of
the report's values, for a ratio the page prints). A published number must equal the report's
value written with the same digits: a number edited by hand, or left stale after the report was
rerun, fails here, naming the page, the text and the report's value.

Numbers that come from a benchmark (speed, the peers) are benchmarks/RESULTS.md's and are not
listed here; neither are wall times, which depend on the machine.
"""

from __future__ import annotations

import re
from decimal import Decimal
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / "docs" / "report" / "report.md"
ROW_HEADER = ("quantity", "paper / documented", "source", "ours", "ratio", "verdict", "why")
CELL = re.compile(r"(?<!\\)\|")  # a cell border: a pipe the report did not escape
NOT_REACHED = "-"  # the report's cell for a value the run did not obtain


def report_rows(text: str) -> list[dict[str, str]]:
    """Every row of every part table of a report.md, as {column: cell}."""
    rows, columns = [], None
    for line in text.splitlines():
        if not line.startswith("|"):
            columns = None
            continue
        cells = tuple(c.strip().replace("\\|", "|") for c in CELL.split(line.strip())[1:-1])
        if cells == ROW_HEADER:
            columns = cells
        elif columns and not set(cells[0]) <= {"-"}:
            rows.append(dict(zip(columns, cells)))
    return rows


PAPER_SOURCES = ("the paper", "the authors' public code")  # how the paper's references name their source


def report_values(text: str) -> dict[str, str]:
    """quantity -> the report's "ours" cell; and ``"#paper reproduced"``, ``"#published differs"``, ...:
    how many rows compare with the paper (or the authors' code) or with this project's published numbers,
    per verdict."""
    rows = report_rows(text)
    values = {r["quantity"]: r["ours"] for r in rows}
    values |= {f"#{family} {verdict}": "0" for family in ("paper", "published")
               for verdict in ("reproduced", "differs")}
    for r in rows:
        if r["verdict"] != "new":
            family = "paper" if r["source"].startswith(PAPER_SOURCES) else "published"
            key = f"#{family} {r['verdict']}"
            values[key] = str(int(values[key]) + 1)
    return values


def _pct_above(quantity: str, reference: str):
    """100 (ours / reference - 1), the page's "+x %" above a reference."""
    return lambda v: 100 * (float(v[quantity]) / float(v[reference]) - 1)


def _car(case: int) -> tuple:
    return (f"car case {case}: T* (1-step)", f"car case {case}: T* (10-step grid)", f"car case {case}: J^M")


def _limits(name: str, bounds: tuple[str, ...]) -> tuple:
    return tuple(f"limits case 1, |{name}| <= {b}: {q}" for b in bounds for q in ("T*", "J^M"))


FISH_BOX = "fish case 1, box limits (grid 25, 100 iterations)"
MAP = "map car 11x11 starts at rest, heading 0, T_max = 150"
STEER = ("none", "0.04", "0.03", "0.02")
ACCEL = ("none", "4", "3", "2", "1.5", "1", "0.5")
N = r"([-+]?\d+(?:\.\d+)?)"  # one published number

# (page, pattern with one group per number, what each group is: a report quantity or a function of the values)
PUBLISHED = (
    ("README.md", rf"the report compares {N} numbers with the paper or the authors' code \({N} reproduced, {N} "
                  rf"differ\) and {N} with this project's published numbers \({N} reproduced, {N} differ\)",
     (lambda v: int(v["#paper reproduced"]) + int(v["#paper differs"]), "#paper reproduced", "#paper differs",
      lambda v: int(v["#published reproduced"]) + int(v["#published differs"]), "#published reproduced",
      "#published differs")),
    ("README.md", rf"case 1 T\* = \*\*{N}\*\* \(paper's 10-step grid: \*\*{N}\*\*, paper 80\), J\^M = {N}, {N} % "
                  r"above the T = 500 reference",
     (*_car(1), _pct_above("car case 1: J^M", "car case 1: J reference (T = 500, phi = 0)"))),
    ("README.md", rf"case 2 T\* = \*\*{N}\*\* \(grid \*\*{N}\*\*, paper 40\), J\^M = {N}, \+{N} %",
     (*_car(2), _pct_above("car case 2: J^M", "car case 2: J reference (T = 500, phi = 0)"))),
    ("README.md", rf"MPC-20/40/80 enter Omega_M at {N}/{N}/{N} \(case 1\) and {N}/{N}/{N} \(case 2\)",
     tuple(f"mpc case {c}: MPC-{n} transfer time (10-step grid)" for c in (1, 2) for n in (20, 40, 80))),
    ("README.md", r"\| T\* / J\^M \| " + r" \| ".join([rf"{N} / {N}"] * len(STEER))
     + r" \| (not reached) by T = 300 \|",
     (*_limits("steer", STEER), lambda v: "not reached" if v["limits case 1, |steer| <= 0.015: T*"] == NOT_REACHED
      else v["limits case 1, |steer| <= 0.015: T*"])),
    ("README.md", r"\| T\* / J\^M \| " + r" \| ".join([rf"{N} / {N}"] * len(ACCEL)) + r" \|",
     _limits("accel", ACCEL)),
    ("README.md", rf"\| fish case 1 \| \*\*{N}\*\* \(grid {N}\) \| {N} \| {N} m \| {N} of the exact pass's {N}, "
                  rf"T\* (among them|not among them) \| {N} \|",
     (f"{FISH_BOX}: T* (1-step)", f"{FISH_BOX}: T* (grid)", f"{FISH_BOX}: J^M",
      f"{FISH_BOX}: torso's distance to the target at T* (m)", f"{FISH_BOX}: converged horizons of the exact pass",
      f"{FISH_BOX}: horizons of the exact pass",
      lambda v: "among them" if v[f"{FISH_BOX}: the plan at T* converged"] == "yes" else "not among them",
      f"{FISH_BOX}: iLQR iterations, both passes")),
    ("docs/mujoco.md", rf"exact pass converges on {N} of its {N} horizons \(the reproduce report's `fish-box` part: "
                       rf"T\* = {N}, grid {N}, J\^M = {N}, {N} iterations\); the horizon at T\* = {N} (is|is not) "
                       r"among them",
     (f"{FISH_BOX}: converged horizons of the exact pass", f"{FISH_BOX}: horizons of the exact pass",
      f"{FISH_BOX}: T* (1-step)", f"{FISH_BOX}: T* (grid)", f"{FISH_BOX}: J^M",
      f"{FISH_BOX}: iLQR iterations, both passes", f"{FISH_BOX}: T* (1-step)",
      lambda v: "is" if v[f"{FISH_BOX}: the plan at T* converged"] == "yes" else "is not")),
    ("README.md", rf"over \[0, 20\] x \[-10, 15\] m; {N} of {N} reached",
     (f"{MAP}: starts reaching Omega_M (of 121)", lambda v: 121)),
    ("docs/car.md", rf"\| 1 \| \(6, -6, pi/3, 10\) \| \*\*{N}\*\* \| \*\*{N}\*\* \(80\) \| {N} \| [\d.]+ \| {N} \| "
                    rf"\+{N} % \|",
     (*_car(1), "car case 1: J reference (T = 500, phi = 0)",
      _pct_above("car case 1: J^M", "car case 1: J reference (T = 500, phi = 0)"))),
    ("docs/car.md", rf"\| 2 \| \([^)]*\) \| \*\*{N}\*\* \| \*\*{N}\*\* \(40\) \| {N} \| [\d.]+ \| {N} \| \+{N} % \|",
     (*_car(2), "car case 2: J reference (T = 500, phi = 0)",
      _pct_above("car case 2: J^M", "car case 2: J reference (T = 500, phi = 0)"))),
    *(("docs/mpc.md", rf"\| MPC-{n} \| \d+ \| \*\*{N}\*\* / \d+ / \d+ \| \d+ \| \*\*{N}\*\* / \d+ / \d+ \|",
       tuple(f"mpc case {c}: MPC-{n} transfer time (10-step grid)" for c in (1, 2))) for n in (20, 40, 80)),
)


def _shown(expected, published: str) -> str | None:
    """``expected`` written as ``published`` is: with its decimals (0 for an integer), or as a word."""
    if expected is None or isinstance(expected, str):
        return expected
    return f"{expected:.{max(0, -Decimal(published).as_tuple().exponent)}f}"


def _expected(what, values: dict[str, str]):
    """The report's value of ``what`` (a quantity or a function of the values); None where the run did not
    obtain it."""
    if callable(what):
        return what(values)
    assert what in values, f"the report has no quantity {what!r}: rerun its part, or fix PUBLISHED"
    cell = values[what]
    return None if cell == NOT_REACHED else float(cell)


def mismatches(pages: dict[str, str], report: str) -> list[str]:
    """Every published number of :data:`PUBLISHED` that is not the report's, as 'page: text: why'."""
    values = report_values(report)
    found = []
    for page, pattern, quantities in PUBLISHED:
        text = " ".join(pages[page].split())
        match = re.search(pattern, text)
        if match is None:
            found.append(f"{page}: no text matches {pattern!r}: the page changed; update PUBLISHED with it")
            continue
        assert len(match.groups()) == len(quantities), pattern
        for published, what in zip(match.groups(), quantities):
            shown = _shown(_expected(what, values), published)
            if shown != published and (shown is None or not _numbers(shown, published)
                                       or Decimal(shown) != Decimal(published)):
                name = what if isinstance(what, str) else "a value derived from the report's"
                found.append(f"{page}: {match.group(0)!r}: {published} is not the report's {name} ({shown})")
    return found


def _numbers(*texts: str) -> bool:
    return all(re.fullmatch(N, t) for t in texts)


def _pages() -> dict[str, str]:
    return {page: (ROOT / page).read_text() for page in {p for p, _, _ in PUBLISHED}}


def test_the_report_has_a_value_for_every_quantity_it_prints():
    values = report_values(REPORT.read_text())
    assert values["car case 1: T* (1-step)"] == "77" and values["car case 2: T* (10-step grid)"] == "40"
    assert len(values) > 100  # every part's rows, not only the first table's


def test_published_numbers_are_the_reports():
    assert mismatches(_pages(), REPORT.read_text()) == []


@pytest.mark.parametrize("page, old, new", [
    ("README.md", "J^M = 287.2685", "J^M = 287.2684"),  # a cost edited by hand
    ("README.md", "60/90/90 (case 2)", "60/90/80 (case 2)"),  # a transfer time left stale
    ("docs/car.md", "| 287.1929 | +0.026 % |", "| 287.1929 | +0.027 % |"),  # a ratio recomputed wrongly
])
def test_a_stale_number_fails(page, old, new):
    pages = _pages()
    assert old in pages[page]
    pages[page] = pages[page].replace(old, new, 1)
    (problem,) = mismatches(pages, REPORT.read_text())
    assert problem.startswith(f"{page}: ") and "is not the report's" in problem
