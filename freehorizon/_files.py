"""The files a run stores and reads back: atomic writes, one writer per folder, verified reads.

Checkpoints (:mod:`freehorizon.horizon.checkpoint`), the batch store
(:mod:`freehorizon.batch.store`) and the command line's results folders
(:mod:`freehorizon.commands._common`) keep their files through this module alone. Every error
names the argument that gave the path (``checkpoint_dir``, ``out``, ``--out``).

- :func:`write` writes ``data`` to a temporary file of an unpredictable name in the target's
  folder (``tempfile.mkstemp``, which never opens an existing path), fsyncs it, renames it over
  the target (``os.replace``) and fsyncs the folder: a killed write leaves the old file or the
  new one, never half of one. A symbolic link at the target is refused, never followed. A
  write the file system refuses (no space, file too large, no permission, read-only) is a
  :class:`WriteError`: one line naming the file, the reason and the free space of its file
  system; the temporary file is removed and the target keeps its old bytes.
- :func:`read` returns a file's bytes, opened with ``O_NOFOLLOW`` (a link is refused);
  :func:`read_verified` also checks them against a sha256 (:class:`Unverified` when they differ).
- :class:`Lock` is an exclusive ``fcntl.flock`` on a lock file that holds its holder's pid. A
  second live holder is refused at once (a ValueError naming the argument and that pid); the
  kernel releases a lock when its holder exits, however it exits, so the lock of a killed
  holder is taken over by the next process (which writes its own pid). :func:`holder` asks,
  without taking it, whether a live process holds a lock file.
- :func:`make_folder` creates a folder (parents too) or refuses a path that cannot be one.
- :func:`remove_temporaries` removes the temporary files a killed writer left (never renamed).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

TEMPORARY_SUFFIX = ".tmp"  # a temporary file is ".<target name>.<random>.tmp" beside its target


class WriteError(OSError, ValueError):
    """A file could not be written (no space, too large, no permission): one line naming it.

    An ``OSError`` (its ``errno`` is the file system's) and a ``ValueError``, so the command line
    prints it as ``error: <message>`` with exit code 2, as for every path it was given.
    """

    def __str__(self) -> str:  # the one line, without OSError's "[Errno N]" prefix
        return str(self.args[1]) if len(self.args) > 1 else super().__str__()


class Unverified(ValueError):
    """A file's bytes do not match the sha256 that was stored for them."""


def sha256(data: bytes) -> str:
    """The hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def refuse_link(path: Path, argument: str) -> None:
    """Refuse a symbolic link at ``path`` with a ValueError naming ``argument`` (the folder's)."""
    if Path(path).is_symlink():
        raise ValueError(f"`{argument}`: {path} is a symbolic link; a stored result is never read or written "
                         "through a link (it could point anywhere). Remove the link, or pass another folder.")


def make_folder(path: Path, argument: str) -> Path:
    """Create folder ``path`` (and its parents) unless it exists; a ValueError naming ``argument``
    when it is a file or cannot be created (a missing permission, a file system such as /proc)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"`{argument}` {path} is a file, not a folder; pass a folder (it is created when missing).")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"`{argument}` {path} cannot be created ({exc.strerror or type(exc).__name__}); pass a "
                         "folder this process can write.") from None
    return path


def _free_space(folder: Path) -> str:
    try:
        return f"{shutil.disk_usage(folder).free / 1e6:.1f} MB free on its file system"
    except OSError:
        return "free space unknown"


def write_error(exc: OSError, path: Path, argument: str) -> WriteError:
    """``exc`` (a failed write of ``path``) as the :class:`WriteError` naming ``argument``."""
    reason = exc.strerror or type(exc).__name__
    full = exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
    advice = "free space on it" if full else "make it writable"
    return WriteError(exc.errno, f"`{argument}`: cannot write {path} ({reason}; {_free_space(Path(path).parent)}); "
                                 f"nothing stored before is lost: {advice} and rerun to resume, or pass another "
                                 f"`{argument}`.")


def write(path: Path, data: bytes, argument: str, *, mode: int | None = None) -> None:
    """Replace ``path``'s bytes with ``data`` atomically (module docstring); ``mode``: the new
    file's permissions (default mkstemp's 0600). Raises :class:`WriteError` naming ``argument``."""
    path = Path(path)
    refuse_link(path, argument)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX)
        with os.fdopen(fd, "wb") as fh:
            if mode is not None:
                os.chmod(fh.fileno(), mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
        _fsync_folder(path.parent)
    except OSError as exc:
        if isinstance(exc, WriteError):
            raise
        raise write_error(exc, path, argument) from None
    finally:
        if tmp is not None and os.path.lexists(tmp):
            os.unlink(tmp)


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def read(path: Path, argument: str) -> bytes:
    """The bytes of ``path``, refusing a symbolic link (``O_NOFOLLOW``) with an error naming ``argument``.

    A missing file raises FileNotFoundError; another failure to read, an OSError.
    """
    refuse_link(path, argument)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            refuse_link(path, argument)
        raise
    with os.fdopen(fd, "rb") as fh:
        return fh.read()


def read_verified(path: Path, argument: str, expected_sha256: str | None) -> bytes:
    """:func:`read`, then :class:`Unverified` unless the bytes' sha256 is ``expected_sha256``."""
    data = read(path, argument)
    if sha256(data) != expected_sha256:
        raise Unverified(f"{path}: its bytes do not match the stored hash (edited, truncated or replaced)")
    return data


def remove_temporaries(folder: Path, names: tuple[str, ...]) -> None:
    """Remove the temporary files :func:`write` left for targets whose names start with one of
    ``names`` (a killed writer's, never renamed); call it only while holding the folder's lock."""
    for p in Path(folder).glob(f".*{TEMPORARY_SUFFIX}"):
        if p.name[1:].startswith(names):
            p.unlink(missing_ok=True)


class Lock:
    """An exclusive lock on the lock file ``path`` for the folder ``folder`` (module docstring).

    Held from construction until :meth:`release` (or the end of a ``with`` block). A second
    process is refused with a ValueError naming ``argument``, the holder's pid and what to do:
    ``writer`` (what holds it: "sweep"), ``kind`` (what it writes: "checkpoint") and ``unit``
    (what a rerun resumes from: "rows").
    """

    def __init__(self, path: Path, argument: str, folder: Path, *, writer: str, kind: str, unit: str):
        self.path = Path(path)
        refuse_link(self.path, argument)
        while True:  # a holder that removes the lock file as it releases it: lock the file at the path
            fd = self._take(argument, folder, writer, kind, unit)
            try:
                same = os.stat(self.path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd: int | None = fd

    def _take(self, argument: str, folder: Path, writer: str, kind: str, unit: str) -> int:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                refuse_link(self.path, argument)
            raise ValueError(f"`{argument}` {folder}: cannot open the lock file {self.path} "
                             f"({exc.strerror or exc}); pass a folder this process can write.") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            pid = _pid_in(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise ValueError(
                    f"`{argument}` {folder} is in use by another {writer} (process {pid} holds {self.path}). "
                    f"Two processes must not write one {kind}: wait for that {writer} to finish (then rerun to "
                    f"resume from its {unit}), or pass another `{argument}`."
                ) from None
            raise
        return fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self, *, remove: bool = False) -> None:
        """Release the lock; a second call does nothing. The lock file stays (it holds no data)
        unless ``remove``: then it is removed first, while still held (a process that opened it
        meanwhile finds the path gone and locks the new file there instead)."""
        if self._fd is not None:
            if remove:
                self.path.unlink(missing_ok=True)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "Lock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:  # a holder dropped without release (an exception) frees the folder
        if getattr(self, "_fd", None) is not None:
            try:
                self.release()
            except (OSError, TypeError):  # at interpreter exit the kernel releases it anyway
                pass


def _pid_in(fd: int) -> str:
    return os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"


def holder(path: Path) -> str | None:
    """The pid (as written) of the live process that holds the lock file ``path``, else None.

    Takes the lock for an instant when it is free; a missing lock file has no holder.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return _pid_in(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
