"""What a run does with each part's folder: compute, replay, redo, touch, or refuse it as stale.

A part folder records the settings the part ran with and the code that computed it
(:func:`freehorizon.reproduce.stamps.code_stamp`). A part whose settings match but whose stamp
differs, or that has none ("unknown code"), is *stale*: never replayed, and never resumed from its
steps, unless asked. With ``redo`` (``"stale"``, ``"all"`` or part names) it is computed afresh,
its steps and checkpoints removed; with ``touch`` its stored results are stamped with this code
and replayed (for a change known not to touch them); otherwise the run is refused before any
work, naming both.
"""

from __future__ import annotations

import enum
from typing import Sequence

from freehorizon.reproduce.parts import PARTS


class Action(enum.Enum):
    """What a run does with one part's folder (:func:`plan`)."""

    COMPUTE = "compute"  # a new folder, an unfinished run of this code (resumed), or other settings
    REPLAY = "replay"  # complete with these settings and this code: rows from the stored steps
    REDO = "redo"  # asked by `redo`: computed afresh, its stored steps and checkpoints removed
    TOUCH = "touch"  # stale, kept by `touch`: stamped with this code, then replayed (or resumed)
    STALE = "stale"  # stale and not asked about: the run is refused; `redo` recomputes, `touch` keeps


REDO_WORDS = ("stale", "all")


def _selects(selection: str | Sequence[str], name: str, stale: bool) -> bool:
    return selection == "all" or (selection == "stale" and stale) or (
        not isinstance(selection, str) and name in selection)


def _check_selection(selection, argument: str) -> None:
    if isinstance(selection, str):
        if selection not in REDO_WORDS:
            raise ValueError(f"`{argument}` must be 'stale', 'all' or part names from {', '.join(PARTS)}; "
                             f"got {selection!r}")
        return
    unknown = [v for v in selection if v not in PARTS]
    if unknown:
        raise ValueError(f"`{argument}` must be 'stale', 'all' or part names from {', '.join(PARTS)}; "
                         f"got {', '.join(map(repr, unknown))}")


def plan(name: str, stored: dict | None, settings: dict, *, complete: bool,
         redo: str | Sequence[str] = (), touch: str | Sequence[str] = ()) -> Action:
    """What to do with part ``name``'s folder (module docstring: a stale part is never replayed unasked).

    stored: the settings its folder records (``result.json``'s when ``complete``, else the
    unfinished run's; None: no run there), with its ``"code"`` stamp; settings: this run's, with
    this code's stamp. The part is *stale* when the two agree but for ``"code"``.
    redo / touch: ``"stale"``, ``"all"`` or part names; one part selected by both is a ValueError.
    """
    _check_selection(redo, "redo")
    _check_selection(touch, "touch")
    same_settings = stored is not None and (
        {k: v for k, v in stored.items() if k != "code"} == {k: v for k, v in settings.items() if k != "code"})
    stale = same_settings and stored.get("code") != settings.get("code")
    if _selects(redo, name, stale) and _selects(touch, name, stale):
        raise ValueError(f"`redo` and `touch` both select part {name!r}: recompute it or keep it, not both")
    if _selects(redo, name, stale):
        return Action.REDO
    if not stale:
        return Action.REPLAY if same_settings and complete else Action.COMPUTE
    return Action.TOUCH if _selects(touch, name, stale) else Action.STALE
