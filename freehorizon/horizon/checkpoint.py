"""Checkpoints of a horizon sweep: every solved horizon on disk, verified when read back.

A folder holds ``sweep.json`` (``{"format": 2, "settings": ..., "rows": [row, ...]}``),
``us_<T>.npy`` (the controls [T, m] of each stored horizon, float64) and ``sweep.lock``.

**Keyed on what defines the rows.** The settings record the system's
:func:`~freehorizon.fingerprint.fingerprint` (x0, costs, weights, targets, M, beta, control
limits, the dynamics' code and captured data, a MuJoCo model's bytes), the
:class:`~freehorizon.horizon.Rule`'s fields and the code of its starts, ``stop_at_hit``, the
iLQR options, hashes of ``us_init`` and of a given reference plan, and the versions of Python,
NumPy, JAX and MuJoCo. A sweep called again with the same settings resumes after the last
stored horizon; with other settings it is refused (the message names the settings that
differ), never replayed. A system the fingerprint cannot hash is refused with
``checkpoint_dir``. ``T_max`` alone may differ: a horizon's solution does not depend on T_max
(the padded program gives bit-identical plans at any capacity, and capacity ladders only pad),
so a sweep that did not reach Omega_M is extended by calling it again with a larger T_max, and
a smaller one replays its first rows.

**Verified, never trusted.** Each row stores the sha256 of its controls file's bytes and a
checksum of the row's JSON (which includes that hash). At a resume every row is checked (its
checksum, its fields, its horizon in the rule's order); a controls file is read only when the
resume needs it (the warm start of the next horizon, the chain of a stored hit) and then
checked too (present, ``np.load(allow_pickle=False)``, float64, shape (T, m), finite, its
hash). At the first row that fails, a :class:`CheckpointWarning` names the file and that row
and every row after it are dropped and solved again. A stored hit is re-solved (the result
needs its Solution) and must reproduce its row; otherwise it is dropped the same way.

**One writer.** ``sweep.lock`` (a :class:`freehorizon._files.Lock`, naming its holder's pid) is
held from the moment the folder is opened until the sweep returns; a second process on the
folder is refused at once, and a killed holder's lock is taken over. Every file is written
atomically and read without following links (:mod:`freehorizon._files`): a killed write never
leaves half a file, a write the disk refuses is one error naming the file and the free space,
and a symbolic link at a path the checkpoint writes or reads is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import io
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from freehorizon import _files as files
from freehorizon.fingerprint import Unfingerprintable, fingerprint
from freehorizon.horizon.result import HorizonRow
from freehorizon.horizon.rule import Rule
from freehorizon.ilqr import Options

FORMAT = 2  # the layout of sweep.json this module reads and writes
SWEEP = "sweep.json"
LOCK = "sweep.lock"
ARGUMENT = "checkpoint_dir"  # the argument every error of a checkpoint names
_ROW_FIELDS = frozenset(f.name for f in dataclasses.fields(HorizonRow))


class CheckpointWarning(UserWarning):
    """A stored row or controls file failed verification; it and the rows after it are solved again."""


class BadRow(Exception):
    """Row ``index`` of a checkpoint cannot be used (``reason`` says why); raised to the search."""

    def __init__(self, index: int, reason: str):
        super().__init__(reason)
        self.index, self.reason = index, reason


def _digest(array) -> str | None:
    return None if array is None else hashlib.sha256(np.ascontiguousarray(array, dtype=np.float64)).hexdigest()


def versions() -> dict:
    """The software whose numerics a stored row depends on."""
    out = {"python": sys.version.split()[0]}
    for dist in ("numpy", "jax", "jaxlib", "mujoco"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def sweep_settings(system, rule: Rule, T_max: int, *, stop_at_hit: bool, options: Options, us_init,
                   reference=None) -> dict:
    """The settings a stored sweep must match to be resumed (``T_max`` excepted), in their JSON form.

    Raises a ValueError naming ``checkpoint_dir`` when the system (or a start of the rule)
    cannot be fingerprinted: its rows could not be told apart from another system's.
    """
    try:
        system_key = fingerprint(system, name="system")
        starts_key = fingerprint(tuple((s, type(s).controls) for s in rule.starts_for(system)), name="rule.starts")
    except Unfingerprintable as exc:
        raise ValueError(
            f"`checkpoint_dir` keys the stored rows on a fingerprint of the system, and it cannot be computed: "
            f"{exc}. Without it a stored row of another system could be replayed, so the checkpoint is refused. "
            "Pass checkpoint_dir=None, or build the system from arrays, numbers and functions the fingerprint "
            "can hash (freehorizon.fingerprint)."
        ) from exc
    settings = dict(
        rule=rule.key(), starts=starts_key, T_max=T_max, stop_at_hit=stop_at_hit, M=system.M,
        beta=system.beta, options=repr(options), name=system.name, system=system_key, us_init=_digest(us_init),
        versions=versions(),
    )
    if reference is not None:  # a given reference plan changes the reference start and the check
        settings["reference"] = _digest(reference.us)
    return json.loads(json.dumps(settings))


def _without_T_max(settings: dict) -> dict:
    return {k: v for k, v in settings.items() if k != "T_max"}


def _expected_T(rule: Rule, i: int) -> int:
    """The horizon of the i-th row of a sweep under ``rule`` (whatever its T_max)."""
    return rule.T_min + i if rule.exact else rule.grid_step * (i + 1)


def _row_checksum(d: dict) -> str:
    body = {k: v for k, v in d.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _read(path: Path) -> bytes:
    return files.read(path, ARGUMENT)


class _Checkpoint:
    """The stored rows of a sweep in ``folder`` (verified), the writer of each new one, the lock.

    ``rule`` gives the order of the horizons (each row's T is checked against it) and ``m`` the
    width of every controls file. Use as a context manager, or call :meth:`close`: the lock is
    held until then.
    """

    def __init__(self, folder, settings: dict, *, rule: Rule, m: int):
        self.folder = files.make_folder(folder, ARGUMENT)
        self.settings, self.rule, self.m = settings, rule, m
        self._lock = files.Lock(self.folder / LOCK, ARGUMENT, self.folder, writer="sweep", kind="checkpoint",
                                unit="rows")
        try:
            files.remove_temporaries(self.folder, (f"{SWEEP}.", "us_"))
            self._rows = self._load()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the lock (the lock file stays: it holds no data)."""
        if self._lock is not None:
            self._lock.release()

    def __enter__(self) -> "_Checkpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- reading
    def _corrupt(self, why: str) -> ValueError:
        return ValueError(
            f"`checkpoint_dir` {self.folder}: {self.folder / SWEEP} is corrupt ({why}), so no stored row can be "
            f"trusted. Delete {self.folder / SWEEP} (or the folder) to solve the sweep afresh, or pass another "
            "`checkpoint_dir`."
        )

    def _load(self) -> list[dict]:
        path = self.folder / SWEEP
        files.refuse_link(path, ARGUMENT)
        if not path.exists():
            return []
        try:
            saved = json.loads(_read(path).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise self._corrupt(f"not JSON: {exc}") from exc
        if not isinstance(saved, dict) or not isinstance(saved.get("settings"), dict) or not isinstance(
                saved.get("rows"), list):
            raise self._corrupt("expected an object with 'settings' and 'rows'")
        if saved.get("format") != FORMAT:
            raise ValueError(
                f"`checkpoint_dir` {self.folder} holds a sweep in checkpoint format {saved.get('format', 1)!r}; this "
                f"version reads format {FORMAT} (rows keyed on the system's fingerprint, with checksums). Delete the "
                "folder to solve the sweep afresh, or pass another `checkpoint_dir`."
            )
        old = saved["settings"]
        if _without_T_max(old) != _without_T_max(self.settings):
            differ = sorted(k for k in set(old) | set(self.settings)
                            if k != "T_max" and old.get(k) != self.settings.get(k))
            raise ValueError(
                f"`checkpoint_dir` {self.folder} holds a sweep with other settings (they differ in: "
                f"{', '.join(differ)}; `system` is the fingerprint of the system: x0, costs, M, beta, limits, "
                "dynamics). Its rows are not replayed: pass an empty folder, or the same system and arguments "
                "(T_max may differ)."
            )
        T_saved = old.get("T_max")
        if isinstance(T_saved, int):
            self.settings = dict(self.settings, T_max=max(self.settings["T_max"], T_saved))
        rows = saved["rows"]
        for i, d in enumerate(rows):
            reason = self._row_problem(i, d)
            if reason is not None:
                self._warn(i, d.get("T") if isinstance(d, dict) else None, reason, SWEEP)
                return rows[:i]
        return rows

    def _row_problem(self, i: int, d) -> str | None:
        """Why row ``i`` (its JSON ``d``) cannot be used, or None."""
        if not isinstance(d, dict) or not _ROW_FIELDS <= set(d) or not isinstance(d.get("checksum"), str):
            return "it is not a complete row"
        if d["checksum"] != _row_checksum(d):
            return "its checksum does not match (the row was edited or damaged)"
        try:
            row = HorizonRow.from_dict({k: d[k] for k in _ROW_FIELDS})
        except (KeyError, TypeError, ValueError) as exc:
            return f"its fields cannot be read ({exc})"
        if row.T != _expected_T(self.rule, i):
            return f"it holds horizon {row.T} where the rule's order has {_expected_T(self.rule, i)}"
        return None

    def _warn(self, i: int, T, reason: str, file: str) -> None:
        warnings.warn(
            f"`checkpoint_dir` {self.folder}: {self.folder / file}: row {i} (T = {T}) {reason}; that horizon and "
            "every one after it are solved again.", CheckpointWarning, stacklevel=4)

    def rows(self) -> list[HorizonRow]:
        """The verified stored rows, in the rule's order."""
        return [HorizonRow.from_dict({k: d[k] for k in _ROW_FIELDS}) for d in self._rows]

    def us(self, i: int) -> np.ndarray:
        """The controls [T, m] of stored row ``i``, verified; :class:`BadRow` when they cannot be used."""
        d = self._rows[i]
        T, name = d["T"], f"us_{d['T']}.npy"
        path = self.folder / name
        try:
            data = files.read_verified(path, ARGUMENT, d.get("us_sha256"))
        except FileNotFoundError:
            raise BadRow(i, f"needs {name}, which is missing") from None
        except files.Unverified:
            raise BadRow(i, f"needs {name}, whose bytes do not match the row's hash (edited, truncated or replaced)") \
                from None
        except (OSError, ValueError) as exc:
            raise BadRow(i, f"needs {name}, which cannot be read ({exc})") from None
        try:
            us = np.load(io.BytesIO(data), allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a bad row
            raise BadRow(i, f"needs {name}, which is not a NumPy array ({exc})") from None
        if not isinstance(us, np.ndarray) or us.dtype != np.float64 or us.shape != (T, self.m):
            raise BadRow(i, f"needs {name}, which holds {getattr(us, 'dtype', '?')} {getattr(us, 'shape', '?')} "
                            f"instead of float64 ({T}, {self.m})")
        if not np.all(np.isfinite(us)):
            raise BadRow(i, f"needs {name}, which holds NaN or inf")
        return us

    def drop(self, bad: BadRow) -> None:
        """Drop row ``bad.index`` and every row after it (warning which and why), on disk too."""
        d = self._rows[bad.index]
        self._warn(bad.index, d.get("T"), bad.reason, f"us_{d['T']}.npy" if "needs" in bad.reason else SWEEP)
        self._rows = self._rows[: bad.index]
        self._write()

    # -- writing
    def save(self, row: HorizonRow, us: np.ndarray) -> None:
        """Store horizon ``row.T``: its controls first, then the row that points at them."""
        buffer = io.BytesIO()
        np.save(buffer, np.ascontiguousarray(us, dtype=np.float64), allow_pickle=False)
        data = buffer.getvalue()
        files.write(self.folder / f"us_{row.T}.npy", data, ARGUMENT)
        d = dict(row.as_dict(), us_sha256=files.sha256(data))
        d["checksum"] = _row_checksum(d)
        self._rows.append(d)
        self._write()

    def _write(self) -> None:
        blob = json.dumps({"format": FORMAT, "settings": self.settings, "rows": self._rows}, indent=1).encode()
        files.write(self.folder / SWEEP, blob, ARGUMENT)


def stored_controls(folder, T: int, m: int) -> np.ndarray:
    """The verified controls [T, m] of horizon T stored in checkpoint ``folder`` (read-only, no lock).

    Raises a ValueError naming ``checkpoint_dir`` when the row or its file is missing or fails
    verification (see the module docstring).
    """
    folder = Path(folder)
    try:
        saved = json.loads(_read(folder / SWEEP).decode("utf-8"))
        rows = saved["rows"]
        i = next(i for i, d in enumerate(rows) if isinstance(d, dict) and d.get("T") == T)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, StopIteration) as exc:
        raise ValueError(f"`checkpoint_dir` {folder}: no stored horizon {T} can be read ({exc!r}); rerun the sweep "
                         "that writes it.") from exc
    reader = _Checkpoint.__new__(_Checkpoint)
    reader.folder, reader.m, reader._rows, reader._lock = folder, m, rows, None
    d = rows[i]
    if not isinstance(d.get("checksum"), str) or d["checksum"] != _row_checksum(d):
        raise ValueError(f"`checkpoint_dir` {folder}: the row of horizon {T} fails its checksum; rerun the sweep.")
    try:
        return reader.us(i)
    except BadRow as bad:
        raise ValueError(f"`checkpoint_dir` {folder}: horizon {T} {bad.reason}; rerun the sweep.") from None
