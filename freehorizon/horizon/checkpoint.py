"""Checkpoints of a horizon sweep: every solved horizon on disk, written atomically.

A folder holds ``sweep.json`` (``{"settings": ..., "rows": [HorizonRow.as_dict(), ...]}``) and
``us_<T>.npy`` (the controls [T, m] of each stored horizon). The settings record everything that
defines the rows: the :class:`~freehorizon.horizon.Rule`'s fields, ``stop_at_hit``, M, beta, the
iLQR options, the system's name and a hash of ``us_init``. A sweep called again with the same
settings resumes after the last stored horizon and returns the identical result (the solver is
deterministic); with other settings it is refused, never replayed. ``T_max`` alone may differ: a
horizon's solution does not depend on T_max (the padded program gives bit-identical plans at
any capacity, and capacity ladders only pad), so a sweep that did not reach Omega_M is extended
by calling it again with a larger T_max, and a smaller one replays its first rows.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from freehorizon.horizon.result import HorizonRow
from freehorizon.horizon.rule import Rule
from freehorizon.ilqr import Options


def _digest(array) -> str | None:
    return None if array is None else hashlib.sha256(np.ascontiguousarray(array, dtype=np.float64)).hexdigest()


def sweep_settings(system, rule: Rule, T_max: int, *, stop_at_hit: bool, options: Options, us_init,
                   reference=None) -> dict:
    """The settings a stored sweep must match to be resumed (``T_max`` excepted), in their JSON form."""
    settings = dict(
        rule=dataclasses.asdict(rule), T_max=T_max, stop_at_hit=stop_at_hit, M=system.M, beta=system.beta,
        options=repr(options), name=system.name, us_init=_digest(us_init),
        system_starts=[dataclasses.asdict(s) for s in system.starts] if rule.system_starts else [],
    )
    if reference is not None:  # a given reference plan changes the reference start and the check
        settings["reference"] = _digest(reference.us)
    return json.loads(json.dumps(settings))


def _without_T_max(settings: dict) -> dict:
    return {k: v for k, v in settings.items() if k != "T_max"}


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file and rename it: a killed write never leaves half a file."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class _Checkpoint:
    """The stored rows of a sweep in ``folder``, and the writer of each new one."""

    def __init__(self, folder, settings: dict):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.settings = settings
        self._rows: list[dict] = []
        path = self.folder / "sweep.json"
        if path.exists():
            saved = json.loads(path.read_text())
            if _without_T_max(saved["settings"]) != _without_T_max(settings):
                raise ValueError(
                    f"`checkpoint_dir` {self.folder} holds a sweep with other settings "
                    f"({saved['settings']}); pass an empty folder or the same arguments (T_max may differ)."
                )
            self._rows = saved["rows"]
            self.settings = dict(settings, T_max=max(settings["T_max"], saved["settings"]["T_max"]))

    def rows(self) -> dict[int, HorizonRow]:
        """The stored rows by horizon."""
        return {d["T"]: HorizonRow.from_dict(d) for d in self._rows}

    def us(self, T: int) -> np.ndarray:
        """The stored controls [T, m] of horizon T."""
        return np.load(self.folder / f"us_{T}.npy")

    def save(self, row: HorizonRow, us: np.ndarray) -> None:
        _atomic_write(self.folder / f"us_{row.T}.npy", lambda fh: np.save(fh, us))
        self._rows.append(row.as_dict())
        blob = json.dumps({"settings": self.settings, "rows": self._rows}, indent=1).encode()
        _atomic_write(self.folder / "sweep.json", lambda fh: fh.write(blob))
