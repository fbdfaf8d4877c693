"""The persistent compilation cache: XLA's compiled solver programs on disk, verified on every read.

JAX keeps compiled programs in a folder (``jax_compilation_cache_dir``) and trusts what it
reads there: a truncated entry is skipped but never replaced (JAX does not overwrite an
existing key), and an entry holding another program's bytes (two files swapped, a copy gone
wrong) is deserialized and run, which raises inside JAX on every run, or, where the two
programs take the same shapes, silently runs the wrong program. :func:`enable` therefore puts
:class:`VerifiedCache` in the place of JAX's file cache. Each entry is one file
``<key>.fh`` holding ``MAGIC + sha256(key + value) + value``, written through a temporary
name in the folder and renamed, so a reader sees a whole entry or none. A read whose magic or
digest does not match (truncated, corrupt, swapped, renamed) deletes the file and reports a
miss: JAX compiles the program again and writes a fresh entry. The ``.fh`` files never collide
with plain JAX's ``<key>-cache`` files, so a folder shared with other JAX code stays usable by
both.

An entry is native code that is loaded and run, and its digest detects damage, not tampering:
whoever can write the folder can run code as the user. So the folder is trusted only when the
user owns it and neither group nor others may write it (created ``0o700``), and an entry is read
only from a file the user owns. A folder that fails this, or cannot be used (a path under
``/proc``, an existing file, no permission), turns the cache off with one :class:`CacheWarning`
naming the folder and the fix; nothing else depends on the cache, so every command still runs,
only slower. The same happens when the installed JAX lacks the internals this module replaces
(``jax._src.compilation_cache._cache``).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import jax

from freehorizon import _files

MAGIC = b"FHC1"
DIGEST_BYTES = 32
SUFFIX = ".fh"
MIN_COMPILE_SECONDS = 0.5  # programs that compile faster than this are not worth a disk entry


class CacheWarning(UserWarning):
    """The compilation cache was turned off; the message says why and what to set."""


def default_folder() -> str | None:
    """``$FREEHORIZON_CACHE_DIR`` (empty: None, the cache off), else ``$XDG_CACHE_HOME/freehorizon/jax``."""
    path = os.environ.get("FREEHORIZON_CACHE_DIR")
    if path is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        path = os.path.join(base, "freehorizon", "jax")
    return path or None


def _digest(key: str, value: bytes) -> bytes:
    return hashlib.sha256(key.encode() + b"\0" + value).digest()


class VerifiedCache:
    """JAX's cache interface (``get``, ``put``) over ``folder``, each entry checked by its SHA-256.

    ``get(key)`` returns the stored bytes only when the file is the user's, starts with
    :data:`MAGIC` and the digest of ``key`` and the bytes matches; otherwise it deletes the file and returns None (a
    miss, so JAX recompiles and calls ``put``). ``put`` writes a temporary file in the folder
    and renames it over ``<key>.fh``.
    """

    def __init__(self, folder: str):
        self.folder = os.fspath(folder)
        self._path = self.folder  # JAX's reset_cache() logs the cache's ``_path``
        self.dropped: list[str] = []  # keys of entries found bad and deleted in this process

    def _file(self, key: str) -> str:
        if not key or os.sep in key or key.startswith("."):
            raise ValueError(f"`key` must be a plain file name; got {key!r}")
        return os.path.join(self.folder, key + SUFFIX)

    def get(self, key: str) -> bytes | None:
        path = self._file(key)
        try:
            with open(path, "rb") as fh:
                data = fh.read()
                ours = os.fstat(fh.fileno()).st_uid == os.geteuid()  # another user's file is never run
        except FileNotFoundError:
            return None
        head = len(MAGIC) + DIGEST_BYTES
        value = data[head:]
        if ours and data[:len(MAGIC)] == MAGIC and len(data) > head and data[len(MAGIC):head] == _digest(key, value):
            return value
        self.dropped.append(key)
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        return None

    def put(self, key: str, value: bytes) -> None:
        _files.write(Path(self._file(key)), MAGIC + _digest(key, value) + value, "compilation cache folder")

    def clear(self) -> None:
        """JAX's interface: nothing is held in memory."""


def _jax_cache_module():
    """``jax._src.compilation_cache`` when it has the internals :func:`enable` replaces, else None."""
    try:
        from jax._src import compilation_cache as cc
    except ImportError:
        return None
    needed = ("_cache", "_cache_initialized", "_cache_initialized_mutex", "reset_cache")
    return cc if all(hasattr(cc, name) for name in needed) else None


def _unusable(path: str, source: str) -> str | None:
    """Why ``path`` cannot hold the cache and what to do (``source`` names the setting), or None
    when the user owns it, only the user can write it, and a file can be written in it."""
    fix = f"set `{source}` to a writable folder, or to '' to turn the cache off"
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.stat(path)
        if st.st_uid != os.geteuid():
            return (f"it is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()}), and its entries are "
                    f"native code that would be run; set `{source}` to a folder you own")
        if st.st_mode & 0o022:
            return (f"its mode {st.st_mode & 0o777:#o} lets group or others write entries, native code that would be "
                    f"run; run `chmod go-w {path}`, or set `{source}` to a folder only you can write")
        fd, probe = tempfile.mkstemp(dir=path, prefix=".probe-", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return f"{exc.strerror or type(exc).__name__}; {fix}"
    return None


def enable(path=None, *, source: str = "path") -> str | None:
    """Keep compiled programs in ``path`` (default :func:`default_folder`), verified on read.

    Returns the folder used, or None when the cache is off: ``path`` empty, or unusable (then
    one :class:`CacheWarning` says why; ``source`` names where the path came from in it).
    """
    if path is None:
        path, source = default_folder(), "FREEHORIZON_CACHE_DIR"
    if not path:
        return None
    path = os.path.abspath(os.fspath(path))
    reason = _unusable(path, source)
    cc = _jax_cache_module()
    if reason is None and cc is None:
        reason = (f"JAX {jax.__version__} lacks the cache internals freehorizon verifies; "
                  f"set `{source}` to '' to turn the cache off")
    if reason is not None:
        warnings.warn(f"compilation cache off: `{source}` {path!r} cannot be used: {reason}",
                      CacheWarning, stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    cc.reset_cache()
    with cc._cache_initialized_mutex:
        cc._cache = VerifiedCache(path)
        cc._cache_initialized = True
    return path


def disable() -> None:
    """Stop reading and writing compiled programs on disk in this process."""
    jax.config.update("jax_compilation_cache_dir", None)
    cc = _jax_cache_module()
    if cc is not None:
        cc.reset_cache()


def active() -> VerifiedCache | None:
    """The cache this process reads and writes, when :func:`enable` installed it."""
    cc = _jax_cache_module()
    cache = None if cc is None else cc._cache
    return cache if isinstance(cache, VerifiedCache) else None
