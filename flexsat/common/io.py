"""Atomic file output: a result is written completely or not at all."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["write_atomic", "write_json", "StagedOutputs", "inside", "fd_redirected"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    ``suffix`` (default: the target's) is kept so that writers that append or check extensions
    (``numpy.savez``, ``matplotlib``) behave.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix if suffix is not None else target.suffix,
                               dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except OSError as exc:  # name the target, never the temporary file
        if not exc.filename or str(exc.filename) == str(tmp_path):
            raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from None
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def fd_redirected(fd: int, target: int | None = None) -> Iterator[None]:
    """File descriptor ``fd`` (1 or 2: what C code and child processes write to) pointed at the open
    descriptor ``target`` for the block, or at ``/dev/null`` when None, and restored after.

    Parameters
    ----------
    fd : int
        The descriptor to redirect.
    target : int, optional
        An open descriptor (e.g. a temporary file's ``fileno()``); None: ``/dev/null``.
    """
    saved = os.dup(fd)
    null = os.open(os.devnull, os.O_WRONLY) if target is None else None
    try:
        os.dup2(null if target is None else target, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        if null is not None:
            os.close(null)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, writer: Callable[[Path], None]) -> Path:
    """Call ``writer(tmp_path)`` and move the file into place only if it returns."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)


def write_json(path: str | os.PathLike, data: object) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"  # strict JSON: no NaN or Infinity
    return write_atomic(path, lambda p: p.write_text(text))


def inside(name: str | os.PathLike) -> Path:
    """``name`` as a relative path that stays inside the folder it is joined to.

    Refuses an empty name, an absolute path, ``..``, a NUL byte and a component longer than
    :data:`MAX_NAME` characters (most file systems' limit is 255 bytes), naming the offending text.

    >>> inside("run_1/summary.json").as_posix()
    'run_1/summary.json'
    >>> inside("../escape")
    Traceback (most recent call last):
    ...
    ValueError: '../escape': a file name inside the output folder may not contain '..'
    """
    text = os.fspath(name)
    if not text or text.strip() != text or "\0" in text:
        raise ValueError(f"{text!r}: not a usable file name (empty, blank-padded or with a NUL byte)")
    path = Path(text)
    if path.is_absolute():
        raise ValueError(f"{text!r}: a file name inside the output folder must be relative")
    if ".." in path.parts:
        raise ValueError(f"{text!r}: a file name inside the output folder may not contain '..'")
    if any(len(part.encode()) > MAX_NAME for part in path.parts):
        raise ValueError(f"{text!r}: a file name component is longer than {MAX_NAME} bytes")
    return path


#: The longest file or folder name flexsat writes, bytes (file systems allow 255; staging adds a prefix).
MAX_NAME = 100

#: Files that say a run is complete: moved into place last.
INDEX_FILES = ("summary.json", "comparison.json", "sweep.json", "convergence.json")


class StagedOutputs:
    """A folder of results written as one unit, completely or not at all.

    Write every file under ``staged / "name"`` (a hidden folder beside the target, on the same file
    system) and, for a file outside the folder, at ``staged.file(path)``; on leaving the ``with``
    block without an error, every file is moved into place with SIGINT and SIGTERM held (a signal
    waits for the moves to finish), the folder's index file (``summary.json``, ...) last. On an
    error or an interrupt nothing is moved and earlier results stay as they were; error messages
    name the target, not the staging path.

    Parameters
    ----------
    out_dir : str or path-like
        The results folder (created if needed).
    """

    def __init__(self, out_dir: str | os.PathLike) -> None:
        self.out = Path(out_dir)
        if self.out.exists() and not self.out.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "not a folder", str(self.out))
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.dir = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.partial-", dir=self.out.parent))
        self.extra: list[tuple[Path, Path]] = []

    def __truediv__(self, name: str) -> Path:
        path = self.dir / inside(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def file(self, target: str | os.PathLike) -> Path:
        """A staging path for ``target`` outside the folder (e.g. a recording elsewhere)."""
        target = Path(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix, dir=target.parent)
        os.close(fd)
        self.extra.append((target, Path(tmp)))
        return Path(tmp)

    def _moves(self) -> list[tuple[Path, Path]]:
        files = sorted((p for p in self.dir.rglob("*") if p.is_file()),
                       key=lambda p: (p.name in INDEX_FILES, len(p.parts), str(p)))
        moves = self.extra + [(self.out / p.relative_to(self.dir), p) for p in files]
        return sorted(moves, key=lambda m: m[0].name in INDEX_FILES)

    def commit(self) -> None:
        """Move every staged file into place (checked first: a target that is a folder stops all)."""
        moves = self._moves()
        for target, _ in moves:
            if target.is_dir():
                raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(target))
        held = {signal.SIGINT, signal.SIGTERM}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            for target, staged in moves:
                target.parent.mkdir(parents=True, exist_ok=True)
                os.chmod(staged, 0o666 & ~_umask())
                os.replace(staged, target)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def discard(self) -> None:
        """Remove everything staged."""
        shutil.rmtree(self.dir, ignore_errors=True)
        for _, staged in self.extra:
            staged.unlink(missing_ok=True)

    def __enter__(self) -> StagedOutputs:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        try:
            if kind is None:
                self.commit()
        except BaseException:
            self.discard()
            raise
        self.discard()
        if exc is None:
            return
        names = [(str(staged), str(target)) for target, staged in self.extra] + [(str(self.dir), str(self.out))]
        if isinstance(exc, OSError):
            name = str(exc.filename) if exc.filename else ""
            for staged, target in names:
                if name.startswith(staged):
                    raise OSError(exc.errno, exc.strerror or str(exc), target + name[len(staged):]) from None
            if not name:  # no file named at all ("No space left on device"): the folder being written
                raise OSError(exc.errno, exc.strerror or str(exc), str(self.out)) from None
            return
        text = str(exc)
        for staged, target in names:  # never show a hidden staging name
            text = text.replace(staged, target)
        if text != str(exc):
            try:
                replaced = type(exc)(text)
            except Exception:  # an exception type that takes other arguments: keep it as it is
                return
            raise replaced from None
