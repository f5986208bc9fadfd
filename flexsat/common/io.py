"""Atomic file output: a result is written completely or not at all."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["write_atomic", "write_json", "StagedOutputs", "inside", "fd_redirected", "output_problem", "check_output",
           "renamed", "private_folder"]


#: Characters of a target's name kept in its staging folder's name (a 255-byte name would overflow with the prefix).
STAGING_NAME_CHARS = 40


def output_problem(path: str | os.PathLike, folder: bool = False) -> str | None:
    """Why ``path`` may not be written as an output, or None: it is a new name, or an existing regular file
    (``folder``: an existing folder). Its last component is not followed: a symbolic link is refused whatever it
    points at, and so are a FIFO, a socket, a device, a folder where a file is meant and a file where a folder is.

    >>> output_problem("no/such/file.png") is None
    True
    """
    try:
        mode = os.lstat(path).st_mode
    except (OSError, ValueError):  # absent (or unreachable: the writer reports that, naming the path)
        return None
    if stat.S_ISDIR(mode) and folder or stat.S_ISREG(mode) and not folder:
        return None
    kinds = ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISREG, "a file"),
             (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
             (stat.S_ISBLK, "a block device"))
    kind = next((name for test, name in kinds if test(mode)), "not a regular file")
    want = "a folder" if folder else "a regular file"
    return f"is {kind}, not {want}: give {want} or a new name"


def check_output(path: str | os.PathLike, folder: bool = False) -> None:
    """Raise an ``OSError`` naming ``path`` if it may not be written (:func:`output_problem`)."""
    problem = output_problem(path, folder)
    if problem is not None:
        code = errno.ENOTDIR if folder else errno.EISDIR if os.path.isdir(path) else errno.EEXIST
        raise OSError(code, problem, str(path))


def renamed(exc: BaseException, names: list[tuple[str, str]], default: str | None = None) -> BaseException | None:
    """``exc`` naming each target instead of its staging path (``names``: (staging path, target) pairs), or None
    when it names none. An ``OSError`` that names no file at all names ``default`` (if given); the text of any other
    exception has its staging paths replaced (kept as it is when its type takes other arguments than a message)."""
    pairs = sorted(((str(a), str(b)) for a, b in names), key=lambda p: -len(p[0]))  # a file before its folder

    def swap(text):
        if not isinstance(text, str):
            return text
        for staged, target in pairs:
            text = text.replace(staged, target)
        return text

    if isinstance(exc, OSError):
        first, second = swap(exc.filename), swap(exc.filename2)
        if not exc.filename and default is not None:
            first = default
        if (first, second) == (exc.filename, exc.filename2):
            return None
        return OSError(exc.errno, swap(exc.strerror) or str(exc), first, None, second)
    text = str(exc)
    if swap(text) == text:
        return None
    try:
        return type(exc)(swap(text))
    except Exception:  # an exception type that takes other arguments: keep it as it is
        return None


def private_folder(target: Path, tag: str) -> Path:
    """A new folder beside ``target`` for its creator alone to stage in and remove (``tempfile.mkdtemp``: a fresh
    name, mode 0700), named ``.NAME.TAG`` and random characters (``NAME`` cut to :data:`STAGING_NAME_CHARS`). An
    ``OSError`` names ``target``, never the staging folder's random name."""
    try:
        return Path(tempfile.mkdtemp(prefix=f".{target.name[:STAGING_NAME_CHARS]}.{tag}", dir=target.parent))
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(target)) from None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a staging path for ``path``; on success it replaces ``path``, on error nothing is replaced.

    ``path`` must be a regular file or a new name (:func:`output_problem`; checked on entry and again just before
    the replace, which never replaces a FIFO, a device, a socket, a link or a folder). The staging path is
    ``path``'s own name (or its stem with ``suffix``) in a private folder beside it, created here and removed here
    with whatever a writer left in it (``numpy.savez`` and ``matplotlib`` append or check extensions). Errors name
    ``path``, never the staging path.
    """
    target = Path(path)
    check_output(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        folder = private_folder(target, "")
    except OSError as exc:
        raise renamed(exc, [], str(target)) or exc from None
    tmp_path = folder / (target.name if suffix is None else f"{Path(target.name).stem}{suffix}")
    try:
        yield tmp_path
        check_output(target)
        os.replace(tmp_path, target)
    except Exception as exc:  # name the target, never the staging path
        better = renamed(exc, [(tmp_path, target), (folder, target.parent)], str(target))
        if better is None:
            raise
        raise better from None
    finally:
        shutil.rmtree(folder, ignore_errors=True)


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
        check_output(self.out, folder=True)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.dir = private_folder(self.out, "partial-")
        self.extra: list[tuple[Path, Path]] = []
        self.folders: list[Path] = []  # the private folders of the files outside the folder
        self.removed: list[Path] = []  # the folder's files these results supersede

    def __truediv__(self, name: str) -> Path:
        path = self.dir / inside(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def file(self, target: str | os.PathLike) -> Path:
        """A staging path for ``target`` outside the folder (e.g. a recording elsewhere): its own name in a
        private folder beside it. ``target`` must be a regular file or a new name (:func:`output_problem`)."""
        target = Path(target)
        check_output(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        folder = private_folder(target, "")
        self.folders.append(folder)
        self.extra.append((target, folder / target.name))
        return folder / target.name

    def remove(self, name: str) -> None:
        """Remove the folder's file ``name`` with the commit (an earlier result these supersede and do not
        rewrite, e.g. a plot this run could not draw); nothing is removed on an error or an interrupt.

        Parameters
        ----------
        name : str
            A path inside the folder.
        """
        self.removed.append(self.out / inside(name))

    def _moves(self) -> list[tuple[Path, Path]]:
        files = sorted((p for p in self.dir.rglob("*") if p.is_file()),
                       key=lambda p: (p.name in INDEX_FILES, len(p.parts), str(p)))
        moves = self.extra + [(self.out / p.relative_to(self.dir), p) for p in files]
        return sorted(moves, key=lambda m: m[0].name in INDEX_FILES)

    def commit(self) -> None:
        """Move every staged file into place. Every target is checked first (:func:`output_problem`: a regular
        file or a new name, inside the folder under folders that are no links): one that is not stops all."""
        moves = self._moves()
        check_output(self.out, folder=True)
        for target, _ in moves:
            if self.out in target.parents:
                for folder in reversed(target.relative_to(self.out).parents[:-1]):
                    check_output(self.out / folder, folder=True)
            check_output(target)
        for target in self.removed:
            check_output(target)
        held = {signal.SIGINT, signal.SIGTERM}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            for target in self.removed:
                target.unlink(missing_ok=True)
            for target, staged in moves:
                target.parent.mkdir(parents=True, exist_ok=True)
                os.chmod(staged, 0o666 & ~_umask())
                os.replace(staged, target)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def discard(self) -> None:
        """Remove everything staged (the folders this object created, nothing else)."""
        for folder in [self.dir, *self.folders]:
            shutil.rmtree(folder, ignore_errors=True)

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
        names = [(staged, target) for target, staged in self.extra] + [(self.dir, self.out)]
        names += [(staged.parent, target.parent) for target, staged in self.extra]
        # an OSError naming no file at all ("No space left on device"): the folder being written
        better = renamed(exc, names, str(self.out))
        if better is not None:
            raise better from None
