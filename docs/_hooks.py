"""MkDocs hooks: the pages' links are repository paths; this maps them onto the site.

A page's link is written as GitHub reads it, relative to the page's file in the repository
(``../benchmarks/RESULTS.md`` from ``docs/solver.md``). The site holds ``docs/`` plus the
files of ``EXTRA_PAGES`` under their own names, so each link is rewritten to the site path
of the same file. A link that leaves the repository (an ``http:`` address or a ``../``
above the root) or names a repository file the site does not hold is a warning, which
``mkdocs build --strict`` turns into a failure.

Python-Markdown also reads the ``*`` of ``T*`` as emphasis (``[T*+1, n], us [T*, m]`` would
print "+1, n], us [T" in italics; GitHub's CommonMark does not), so :func:`escape_stars`
escapes a ``*`` that ends a word outside code; the API's docstrings get the same treatment
(docs/_griffe.py).
"""

from __future__ import annotations

import logging
import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

log = logging.getLogger("mkdocs.plugins.freehorizon")

REPO = Path(__file__).resolve().parent.parent
EXTRA_PAGES = {"benchmarks/RESULTS.md": "benchmarks.md"}  # repository path -> site path
LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)(\))")
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
FENCE = re.compile(r"^ *(```|~~~)")
CODE_SPAN = re.compile(r"(`+).+?\1")
EMPHASIS = re.compile(r"(?<![\w*\\])\*(?=[^\s*]).+?(?<=[^\s*\\])\*(?![\w*])")
WORD_STAR = re.compile(r"(?<=[\w)\]}'])\*(?!\*)")


def _escape_prose(text: str) -> str:
    """Escape each word-ending ``*`` of ``text`` (no code in it) that does not close an *emphasis*."""
    out, last = [], 0
    for m in EMPHASIS.finditer(text):
        out += [WORD_STAR.sub(r"\\*", text[last:m.start()]), m.group(0)]
        last = m.end()
    return "".join(out + [WORD_STAR.sub(r"\\*", text[last:])])


def escape_stars(markdown: str) -> str:
    """``markdown`` with the ``*`` of ``T*``, ``J*(x0)`` escaped outside code blocks and code spans.

    A line is code inside a fence, or when indented by 4 or more spaces after a blank line or
    another code line (an indented block cannot interrupt a paragraph).
    """
    lines, fenced, code, blank = [], False, False, True
    for line in markdown.split("\n"):
        if FENCE.match(line):
            fenced = not fenced
            lines.append(line)
            continue
        if not line.strip():
            blank = True
            lines.append(line)
            continue
        code = not fenced and len(line) - len(line.lstrip(" ")) >= 4 and (blank or code)
        blank = False
        if fenced or code:
            lines.append(line)
            continue
        parts, last = [], 0
        for m in CODE_SPAN.finditer(line):
            parts += [_escape_prose(line[last:m.start()]), m.group(0)]
            last = m.end()
        lines.append("".join(parts + [_escape_prose(line[last:])]))
    return "\n".join(lines)


def _repo_path(src_uri: str) -> str:
    for repo_path, site_path in EXTRA_PAGES.items():
        if site_path == src_uri:
            return repo_path
    return "docs/" + src_uri


def on_files(files, config):
    for repo_path, site_path in EXTRA_PAGES.items():
        files.append(File.generated(config, site_path, abs_src_path=str(REPO / repo_path)))
    return files


def site_link(href: str, src_uri: str) -> str | None:
    """The site link for ``href`` written in the page ``src_uri``; None (and a warning) if there is none."""
    if href.startswith("#"):
        return href
    if SCHEME.match(href) or href.startswith("//"):
        log.warning("%s links outside the repository: %s", src_uri, href)
        return None
    path, _, anchor = href.partition("#")
    target = posixpath.normpath(posixpath.join(posixpath.dirname(_repo_path(src_uri)), path))
    if target.startswith("../") or target == "..":
        log.warning("%s links above the repository root: %s", src_uri, href)
        return None
    if target in EXTRA_PAGES:
        site_target = EXTRA_PAGES[target]
    elif target.startswith("docs/"):
        site_target = target[len("docs/"):]
    else:
        log.warning("%s links to %s, a repository file that is not on the site", src_uri, target)
        return None
    out = posixpath.relpath(site_target, posixpath.dirname(src_uri) or ".")
    return out + ("#" + anchor if anchor else "")


def on_page_markdown(markdown, page, config, files):
    src_uri = page.file.src_uri

    def rewrite(match):
        new = site_link(match.group(2), src_uri)
        return match.group(0) if new is None else match.group(1) + new + match.group(3)

    return LINK.sub(rewrite, escape_stars(markdown))
