"""Every field of the settings classes (the solver's, the search rule's and its starts', the
MuJoCo sweeps') has its own entry in the class's ``Attributes:`` section, the form the API
reference (mkdocstrings) renders as a table: a field added without one fails.

Griffe, the parser mkdocstrings uses, reads the docstring, so what is checked is what the site
shows; the entry's first sentence says what the field does and its unit or range.
"""

from __future__ import annotations

import dataclasses

import pytest

from freehorizon.experiments.mujoco import SweepConfig
from freehorizon.horizon import ConstantStart, RandomStart, ReferenceStart, Rule, ZeroStart
from freehorizon.ilqr import Options

griffe = pytest.importorskip("griffe")

SETTINGS = (Options, Rule, SweepConfig, ZeroStart, ReferenceStart, ConstantStart, RandomStart)


def documented(cls) -> dict[str, str]:
    """Attribute name -> its description, as griffe parses the class docstring (Google style)."""
    sections = griffe.Docstring(cls.__doc__, parser="google").parse()
    return {
        attr.name: attr.description
        for section in sections
        if section.kind is griffe.DocstringSectionKind.attributes
        for attr in section.value
    }


@pytest.mark.parametrize("cls", SETTINGS, ids=lambda c: c.__name__)
def test_every_field_has_an_attribute_entry(cls):
    entries = documented(cls)
    fields = [f.name for f in dataclasses.fields(cls)]
    assert [name for name in fields if not entries.get(name, "").strip()] == []
    assert sorted(set(entries) - set(fields)) == []  # no entry for a field that does not exist


def test_a_missing_entry_is_found():
    """The check itself can fail: a class with an undocumented field is caught."""

    @dataclasses.dataclass(frozen=True)
    class Settings:
        """Settings.

        Attributes:
          a: the first, in seconds.
        """

        a: float = 1.0
        b: float = 2.0

    entries = documented(Settings)
    assert entries == {"a": "the first, in seconds."}
    assert [f.name for f in dataclasses.fields(Settings) if f.name not in entries] == ["b"]
