"""The output folder of a batch: one NumPy file per chunk and a JSON index, verified when read back.

A folder ``out`` of :func:`freehorizon.batch.first_hitting_times` holds

    index.json          {"format": 1, "key": ..., "settings": ..., "chunks": {"<i>": entry, ...}}
    chunk_<i>.npz       chunk i's arrays: T_star, J_M, phi_T_star, status, iterations [k],
                        its starts x0s [k, n], the key, and with plans plan_T [k] (-1: none)
                        and plan_us [sum T, m]
    batch.lock          held while a batch writes the folder

**Keyed on what defines the map.** ``settings`` holds the
:func:`~freehorizon.fingerprint.fingerprint` of the system, of the Rule and of the iLQR
Options, T_max, the chunking (chunk size, number of starts), the sha256 of the starts' bytes,
``keep_plans`` and the versions of Python, NumPy, JAX and MuJoCo; ``key`` is the fingerprint
of the settings. A folder of another key is refused (the message names the settings that
differ), never mixed into the map. A system the fingerprint cannot hash is refused with
``out``.

**Atomic, verified, never trusted.** A chunk's file is written to a temporary file of an
unpredictable name in the folder, fsynced, and renamed over its path (``os.replace``), then
the index gains the chunk's entry (its rows and the sha256 of the file's bytes) the same way:
a killed write leaves the old file or the new one, never half of one. At a resume each stored
chunk is read back and checked (its bytes' hash, ``np.load(allow_pickle=False)``, the key,
dtypes and shapes, its starts equal to the chunk's rows bit for bit); a chunk that fails is
solved again (a :class:`BatchStoreWarning` names the file and why). The store trusts only what
it indexed: a chunk file the index does not list (a run killed between the two renames, or a
file put there by hand) is never read; a warning names it and the chunk is solved again and
written over it. So a killed run loses at most the chunks in flight, and the assembled map is
the one an uninterrupted run gives (each chunk's numbers depend on the chunk alone).

**One writer.** ``batch.lock`` is held (``fcntl.flock``) from opening to closing; a second
process on the folder is refused at once. Results come back to the process that opened the
folder and only it writes (a Dask worker may run on another machine's disk).
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings

import numpy as np

from freehorizon import _files as files
from freehorizon.batch.result import BatchResult
from freehorizon.fingerprint import Unfingerprintable, fingerprint
from freehorizon.horizon.checkpoint import versions

FORMAT = 1  # the layout of index.json this module reads and writes
INDEX = "index.json"
LOCK = "batch.lock"
ARGUMENT = "out"  # the argument every error of the store names
ARRAYS = ("T_star", "J_M", "phi_T_star", "status", "iterations")
DTYPES = {"T_star": np.int64, "J_M": np.float64, "phi_T_star": np.float64, "status": np.int64,
          "iterations": np.int64}


class BatchStoreWarning(UserWarning):
    """A stored chunk failed verification; it is solved again."""


def chunk_name(i: int) -> str:
    return f"chunk_{i:06d}.npz"


def batch_settings(system, x0s: np.ndarray, T_max: int, *, rule, options, chunk_size: int,
                   keep_plans: bool) -> dict:
    """The settings a stored map must match to be resumed, in their JSON form (``key`` included).

    Raises a ValueError naming ``out`` when the system cannot be fingerprinted.
    """
    try:
        system_key = fingerprint(system, name="system")
        rule_key = fingerprint(rule, name="rule")
        options_key = fingerprint(options, name="options")
    except Unfingerprintable as exc:
        raise ValueError(
            f"`out` keys the stored chunks on a fingerprint of the system, rule and options, and it cannot be "
            f"computed: {exc}. Without it a stored chunk of another problem could be mixed into the map, so the "
            "folder is refused. Pass out=None, or build the system from arrays, numbers and functions the "
            "fingerprint can hash (freehorizon.fingerprint)."
        ) from exc
    x0s = np.ascontiguousarray(x0s, dtype=np.float64)
    settings = dict(
        name=getattr(system, "name", type(system).__name__), system=system_key, rule=rule_key, options=options_key,
        options_repr=repr(options), T_max=int(T_max), M=float(system.M), beta=float(system.beta),
        chunk_size=int(chunk_size), starts_count=int(x0s.shape[0]), state_dim=int(x0s.shape[1]),
        starts=hashlib.sha256(x0s.tobytes()).hexdigest(), keep_plans=bool(keep_plans), versions=versions(),
    )
    settings = json.loads(json.dumps(settings))
    return dict(settings, key=fingerprint(settings, name="settings"))


def _encode(result: BatchResult, x0s: np.ndarray, key: str, keep_plans: bool) -> bytes:
    arrays = {name: np.ascontiguousarray(getattr(result, name), dtype=DTYPES[name]) for name in ARRAYS}
    arrays["x0s"] = np.ascontiguousarray(x0s, dtype=np.float64)
    arrays["key"] = np.array(key)
    if keep_plans:
        plans = result.plans if result.plans is not None else (None,) * len(result)
        arrays["plan_T"] = np.array([-1 if p is None else np.shape(p)[0] for p in plans], dtype=np.int64)
        stored = [np.asarray(p, dtype=np.float64) for p in plans if p is not None]
        m = stored[0].shape[1] if stored else 0
        arrays["plan_us"] = np.concatenate(stored, axis=0) if stored else np.zeros((0, m))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


class ChunkStore:
    """The stored chunks of a map in ``folder`` (verified), the writer of each new one, the lock.

    ``settings`` from :func:`batch_settings`; ``bounds[i]`` = (start, stop): the rows of chunk i.
    Use as a context manager, or call :meth:`close`: the lock is held until then.
    """

    def __init__(self, folder, settings: dict, x0s: np.ndarray, bounds: list[tuple[int, int]]):
        self.folder = files.make_folder(folder, ARGUMENT)
        self.settings, self.key, self.x0s, self.bounds = settings, settings["key"], x0s, bounds
        self.keep_plans = bool(settings["keep_plans"])
        self._lock = files.Lock(self.folder / LOCK, ARGUMENT, self.folder, writer="batch", kind="map", unit="chunks")
        try:
            files.remove_temporaries(self.folder, (f"{INDEX}.", "chunk_"))
            self._entries = self._load_index()
            self._write_index()  # a new folder records its settings before any chunk
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the lock (the lock file stays: it holds no data)."""
        self._lock.release()

    def __enter__(self) -> "ChunkStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the index
    def _corrupt(self, why: str) -> ValueError:
        return ValueError(f"`out` {self.folder}: {self.folder / INDEX} is corrupt ({why}), so no stored chunk can be "
                          f"trusted. Delete {self.folder / INDEX} (or the folder) to solve the map afresh, or pass "
                          "another `out`.")

    def _load_index(self) -> dict[int, dict]:
        path = self.folder / INDEX
        files.refuse_link(path, ARGUMENT)
        if not path.exists():
            if any(self.folder.glob("chunk_*.npz")):
                raise self._corrupt("it is missing while chunk files are present")
            return {}
        try:
            saved = json.loads(files.read(path, ARGUMENT).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise self._corrupt(f"not JSON: {exc}") from exc
        if not isinstance(saved, dict) or not isinstance(saved.get("settings"), dict) or not isinstance(
                saved.get("chunks"), dict):
            raise self._corrupt("expected an object with 'settings' and 'chunks'")
        if saved.get("format") != FORMAT:
            raise ValueError(f"`out` {self.folder} holds a map in format {saved.get('format')!r}; this version reads "
                             f"format {FORMAT}. Delete the folder to solve the map afresh, or pass another `out`.")
        old = saved["settings"]
        if old.get("key") != self.key:
            differ = sorted(k for k in set(old) | set(self.settings) if k != "key"
                            and old.get(k) != self.settings.get(k))
            raise ValueError(
                f"`out` {self.folder} holds a map of other settings (they differ in: {', '.join(differ) or 'key'}; "
                "`system` is the fingerprint of the system, `starts` the hash of x0s). Its chunks are not mixed "
                "in: pass an empty folder, or the same system, starts and arguments."
            )
        entries = {}
        for name, entry in saved["chunks"].items():
            try:
                entries[int(name)] = entry
            except ValueError:
                raise self._corrupt(f"chunk name {name!r} is not an int") from None
        return entries

    def _write_index(self) -> None:
        blob = json.dumps({"format": FORMAT, "key": self.key, "settings": self.settings,
                           "chunks": {str(i): self._entries[i] for i in sorted(self._entries)}}, indent=1).encode()
        files.write(self.folder / INDEX, blob, ARGUMENT)

    # -- chunks
    def stored(self, i: int) -> BatchResult | None:
        """Chunk i's result when the index lists it and it passes every check (else None, warning why).

        A chunk file the index does not list is never read: nothing vouches for its bytes (a run
        killed between the two renames leaves one, and so does an edit), so it is solved again.
        """
        entry = self._entries.get(i)
        path = self.folder / chunk_name(i)
        if entry is None:
            if path.exists() or path.is_symlink():
                return self._bad(i, "is not listed in the index (nothing vouches for its bytes)")
            return None
        try:
            data = files.read_verified(path, ARGUMENT, entry.get("sha256"))
        except FileNotFoundError:
            return self._bad(i, "is listed in the index but missing")
        except files.Unverified:
            return self._bad(i, "has bytes that do not match the index's hash (edited, truncated or replaced)")
        except (OSError, ValueError) as exc:
            return self._bad(i, f"cannot be read ({exc})")
        try:
            return self._decode(i, data)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a bad chunk
            return self._bad(i, f"fails its checks ({exc})")

    def _bad(self, i: int, reason: str) -> None:
        warnings.warn(f"`out` {self.folder}: {self.folder / chunk_name(i)} {reason}; that chunk is solved again.",
                      BatchStoreWarning, stacklevel=3)
        self._entries.pop(i, None)
        return None

    def _decode(self, i: int, data: bytes) -> BatchResult:
        start, stop = self.bounds[i]
        k = stop - start
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {name: z[name] for name in z.files}
        if str(arrays.get("key")) != self.key:
            raise ValueError("its key is not this map's")
        x0s = arrays["x0s"]
        if x0s.dtype != np.float64 or x0s.shape != (k, self.x0s.shape[1]) or x0s.tobytes() != np.ascontiguousarray(
                self.x0s[start:stop]).tobytes():
            raise ValueError(f"its starts are not rows {start}:{stop} of x0s")
        for name in ARRAYS:
            a = arrays[name]
            if a.dtype != DTYPES[name] or a.shape != (k,):
                raise ValueError(f"{name} is {a.dtype} {a.shape}, not {np.dtype(DTYPES[name])} ({k},)")
        plans = None
        if self.keep_plans:
            lengths, us = arrays["plan_T"], arrays["plan_us"]
            if lengths.shape != (k,) or us.ndim != 2 or int(lengths[lengths >= 0].sum()) != us.shape[0]:
                raise ValueError("its plans do not match their lengths")
            offsets = np.concatenate([[0], np.cumsum(np.maximum(lengths, 0))])
            plans = tuple(None if T < 0 else us[offsets[j]:offsets[j + 1]] for j, T in enumerate(lengths))
        s = self.settings
        return BatchResult(x0s, arrays["T_star"], arrays["J_M"], arrays["phi_T_star"], arrays["status"],
                           arrays["iterations"], T_max=s["T_max"], M=s["M"], beta=s["beta"], plans=plans)

    def save(self, i: int, result: BatchResult) -> None:
        """Store chunk i: its file first (atomically), then the index entry that lists it."""
        start, stop = self.bounds[i]
        data = _encode(result, self.x0s[start:stop], self.key, self.keep_plans)
        files.write(self.folder / chunk_name(i), data, ARGUMENT)
        self._record(i, files.sha256(data))

    def _record(self, i: int, digest: str) -> None:  # the index lists chunk i from now on
        start, stop = self.bounds[i]
        self._entries[i] = {"file": chunk_name(i), "start": start, "stop": stop, "sha256": digest}
        self._write_index()
