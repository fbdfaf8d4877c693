"""The documentation: the site builds with ``mkdocs build --strict``, and no page links
outside the repository or to a file or heading that does not exist.

Pages are README.md, every ``docs/**/*.md`` and the files the site adds from elsewhere in the
repository (``docs/_hooks.py``: ``EXTRA_PAGES``). A link is a Markdown ``[text](target)`` or
``![alt](target)`` outside code; its target is a repository path relative to the page, as
GitHub reads it. An anchor ``page.md#heading`` must name a heading of that page, slugged the
way GitHub does (lowercase, punctuation dropped, spaces to ``-``).
"""

from __future__ import annotations

import importlib.util
import os
import posixpath
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXTRA_PAGES = ("benchmarks/RESULTS.md",)  # docs/_hooks.py puts these on the site too
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$", re.M)
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:|^//")
BUILD_SECONDS = 300


def pages() -> list[Path]:
    found = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), *(ROOT / p for p in EXTRA_PAGES)]
    return [p for p in found if p.exists()]


def prose(text: str) -> str:
    """The page without fenced code blocks and inline code spans (their brackets are not links)."""
    return CODE_SPAN.sub("", FENCE.sub("", text))


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lowercase, drop all but word characters, '-' and spaces, spaces to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a linked heading keeps its text
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for heading in HEADING.findall(FENCE.sub("", path.read_text())):
        s = slug(heading)
        n = seen.get(s, 0)
        out.add(s if n == 0 else f"{s}-{n}")  # GitHub numbers repeated headings
        seen[s] = n + 1
    return out


def link_problems(page: Path) -> list[str]:
    """Every link of ``page`` that leaves the repository or names a missing file or heading."""
    problems = []
    rel = page.relative_to(ROOT).as_posix()
    for target in LINK.findall(prose(page.read_text())):
        if SCHEME.match(target):
            problems.append(f"{rel}: {target} is outside the repository")
            continue
        path, _, anchor = target.partition("#")
        if not path:
            dest = page
        else:
            resolved = posixpath.normpath(posixpath.join(posixpath.dirname(rel), path))
            if resolved == ".." or resolved.startswith("../") or path.startswith("/"):
                problems.append(f"{rel}: {target} leaves the repository")
                continue
            dest = ROOT / resolved
            if not dest.exists():
                problems.append(f"{rel}: {target} names a missing file ({resolved})")
                continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{rel}: {target} names a heading that {dest.relative_to(ROOT)} does not have")
    return problems


@pytest.mark.parametrize("page", pages(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_links_stay_in_the_repository_and_resolve(page):
    assert link_problems(page) == []


def test_link_checker_catches_bad_links(tmp_path, monkeypatch):
    # the checker itself: each kind of bad link is reported, a good one is not
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "b.md").write_text("# Some `code` heading (here)\n")
    page = tmp_path / "docs" / "a.md"
    page.write_text(
        "[ok](b.md#some-code-heading-here) [web](https://example.org) [up](../../x.md) "
        "[gone](c.md) [anchor](b.md#nope) `[in code](https://example.org)`\n"
    )
    found = link_problems(page)
    assert len(found) == 4
    assert [("outside" in f, "leaves" in f, "missing file" in f, "heading" in f) for f in found] == [
        (True, False, False, False), (False, True, False, False),
        (False, False, True, False), (False, False, False, True),
    ]


def test_mkdocs_build_strict(tmp_path):
    for module, package in (("mkdocs", "mkdocs"), ("material", "mkdocs-material"),
                            ("mkdocstrings_handlers.python", "mkdocstrings[python]")):
        if importlib.util.find_spec(module.split(".")[0]) is None or importlib.util.find_spec(module) is None:
            pytest.skip(f"{package} is not installed: pip install -e \".[docs]\" builds the site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=BUILD_SECONDS,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-8000:]
    site = tmp_path / "site"
    for page in ("index.html", "tutorial/index.html", "benchmarks/index.html", "api/ilqr/index.html"):
        assert (site / page).exists(), f"{page} missing from the built site"
    # the API reference is generated from the docstrings, not empty stubs
    assert "first_hitting_time" in (site / "api" / "horizon" / "index.html").read_text()
    # the site loads nothing from outside itself and links nowhere outside (no web fonts, no footer link)
    outside = {m for page in site.rglob("*.html")
               for m in re.findall(r"(?:href|src)=\"((?:https?:)?//[^\"]*)", page.read_text())}
    assert outside == set()
