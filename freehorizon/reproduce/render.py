"""The report over the parts' results: ``report.md`` (figures linked) and ``report.html`` (figures
embedded as base64 PNG, the one file to share).

Both hold the header (the command, the machine, the time), the verdict rules
(:data:`freehorizon.reproduce.verdicts.RULES`), a summary table (rows and verdict counts per
part) and one section per part: its rows, notes, settings and code stamp, then its figures. A
skipped part's section says why.
"""

from __future__ import annotations

import base64
import datetime
import html
import json
import os
import platform
from pathlib import Path

from freehorizon.reproduce.stamps import stamp_text
from freehorizon.reproduce.steps import PartResult
from freehorizon.reproduce.verdicts import FAMILY_TEXT, RULES, Row


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.7g}"
    return str(v)


def _fmt_ratio(r) -> str:
    return "-" if r is None else f"{r:.7g}"


ROW_HEADER = ("quantity", "paper / documented", "source", "ours", "ratio", "verdict", "why")


def _row_cells(r: Row) -> tuple[str, ...]:
    return (r.quantity, _fmt(r.reference), r.source or "-", _fmt(r.ours), _fmt_ratio(r.ratio), r.verdict, r.why)


SUMMARY_HEADER = ("part", "rows", "the paper: reproduced", "the paper: differs", "published: reproduced",
                  "published: differs", "new", "seconds")
TOTAL = "all parts"
_FAMILIES = ("Two families of verdicts, counted apart: *the paper* compares with " + FAMILY_TEXT["paper"]
             + "; *published* compares with " + FAMILY_TEXT["published"] + ".")
_COUNTED = ("paper reproduced", "paper differs", "published reproduced", "published differs", "new")


def _summary(results: list[PartResult]) -> list[tuple[str, tuple[str, ...]]]:
    """(part, its summary cells after the name) per part, then the total over the parts that ran."""
    found = []
    for r in results:
        c = r.counts()
        found.append((r.name, (str(len(r.rows)), *(str(c[k]) for k in _COUNTED),
                               "skipped: " + r.skipped if r.skipped else f"{r.seconds:.0f}")))
    ran = [r for r in results if not r.skipped]
    total = {k: sum(r.counts()[k] for r in ran) for k in _COUNTED}
    found.append((TOTAL, (str(sum(len(r.rows) for r in ran)), *(str(total[k]) for k in _COUNTED),
                          f"{sum(r.seconds for r in ran):.0f}")))
    return found


def _header(results: list[PartResult], *, quick: bool, command: str, invocation: str, wall_seconds: float) -> dict:
    import freehorizon

    compute = sum(r.seconds for r in results if not r.skipped)
    return {
        "title": "freehorizon: the paper's experiments reproduced" + (" (quick run)" if quick else ""),
        "command": command,
        "invocation": invocation,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
                   f"freehorizon {freehorizon.__version__}",
        "time": f"{compute:.0f} s of compute in the parts (compilation included, summed over resumed runs); "
                f"this invocation {wall_seconds:.0f} s",
        "quick": ("Quick run: small horizons and coarse grids, for checking the report's structure; most numbers "
                  "are not comparable with the paper's.") if quick else "",
    }


def report_markdown(results: list[PartResult], folder: Path, *, quick: bool, command: str, invocation: str,
                    wall_seconds: float) -> str:
    """``report.md``: the header, the verdict rules, a summary table, then one section per part.

    ``command`` completes every part; ``invocation`` is the command that wrote this report.
    Figures are linked relative to ``folder``, the report's own (``report.md`` sits in it).
    """
    h = _header(results, quick=quick, command=command, invocation=invocation, wall_seconds=wall_seconds)
    lines = [f"# {h['title']}", "", f"Command: `{h['command']}` (this report: `{h['invocation']}`)  ",
             f"Run: {h['date']}; {h['machine']}  ", f"Time: {h['time']}", ""]
    if h["quick"]:
        lines += [f"**{h['quick']}**", ""]
    lines += ["Verdicts:", ""] + [f"- {rule}" for rule in RULES] + [""] + [_FAMILIES, ""]
    lines += ["| " + " | ".join(SUMMARY_HEADER) + " |", "|" + "---|" * len(SUMMARY_HEADER)]
    for name, cells in _summary(results):
        link = f"[{name}](#{name})" if name != TOTAL else f"**{name}**"
        lines.append("| " + " | ".join((link, *cells)) + " |")
    for r in results:
        lines += ["", f"## {r.name}", "", f"**{r.title}**", ""]
        if r.skipped:
            lines += [f"Skipped: {r.skipped}"]
            continue
        lines += ["| " + " | ".join(ROW_HEADER) + " |", "|" + "---|" * len(ROW_HEADER)]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in _row_cells(row)) + " |" for row in r.rows]
        lines += [""] + [f"{note}" for note in r.notes] + ["", f"Settings: `{json.dumps(r.config)}`  ",
                                                           f"Code: {stamp_text(r.code)}"]
        lines += [""] + [f"![{Path(f).stem}]({f})" for f in r.figures]
    return "\n".join(lines) + "\n"


_CSS = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}table{border-collapse:collapse;"
        "margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;font-size:90%;vertical-align:top}"
        ".reproduced{background:#e6f4e6}.differs{background:#fbe9e0}.new{background:#eef}img{max-width:560px;"
        "margin:4px}")


def report_html(results: list[PartResult], folder: Path, *, quick: bool, command: str, invocation: str,
                wall_seconds: float) -> str:
    """``report.html``: the same content with every figure (read from ``folder``) embedded as a base64 PNG."""
    e = html.escape
    h = _header(results, quick=quick, command=command, invocation=invocation, wall_seconds=wall_seconds)
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(h['title'])}</title>"
           f"<style>{_CSS}</style></head><body>", f"<h1>{e(h['title'])}</h1>",
           f"<p>Command: <code>{e(h['command'])}</code> (this report: <code>{e(h['invocation'])}</code>)<br>"
           f"Run: {e(h['date'])}; {e(h['machine'])}<br>"
           f"Time: {e(h['time'])}</p>"]
    if h["quick"]:
        out.append(f"<p><b>{e(h['quick'])}</b></p>")
    out.append("<p>Verdicts:</p><ul>" + "".join(f"<li>{e(rule)}</li>" for rule in RULES) + "</ul>")
    out.append(f"<p>{e(_FAMILIES)}</p>")
    out.append("<table><tr>" + "".join(f"<th>{e(c)}</th>" for c in SUMMARY_HEADER) + "</tr>")
    for name, cells in _summary(results):
        link = f"<a href='#{e(name)}'>{e(name)}</a>" if name != TOTAL else f"<b>{e(name)}</b>"
        out.append(f"<tr><td>{link}</td>" + "".join(f"<td>{e(c)}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    for r in results:
        out.append(f"<section id='{e(r.name)}'><h2>{e(r.name)}</h2><p><b>{e(r.title)}</b></p>")
        if r.skipped:
            out.append(f"<p>Skipped: {e(r.skipped)}</p></section>")
            continue
        out.append("<table><tr>" + "".join(f"<th>{e(c)}</th>" for c in ROW_HEADER) + "</tr>")
        for row in r.rows:
            out.append(f"<tr class='{e(row.verdict)}'>" + "".join(f"<td>{e(c)}</td>" for c in _row_cells(row))
                       + "</tr>")
        out.append("</table>" + "".join(f"<p>{e(note)}</p>" for note in r.notes)
                   + f"<p>Settings: <code>{e(json.dumps(r.config))}</code><br>Code: {e(stamp_text(r.code))}</p>")
        for f in r.figures:
            data = base64.b64encode((folder / f).read_bytes()).decode("ascii")
            out.append(f"<img alt='{e(Path(f).stem)}' src='data:image/png;base64,{data}'>")
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
