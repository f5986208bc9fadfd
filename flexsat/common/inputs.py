"""Files flexsat did not write (a scenario, a table profile, a cache entry, a compiled library): read only when
they are a regular file of bounded size; a cache that cannot be used is a ``note:`` line, never a failed run.

:func:`read_input` is the one door: it opens without blocking (a FIFO would wait for a writer forever),
checks the open file with ``os.fstat`` (a FIFO, a device such as ``/dev/zero``, a directory or a socket is
refused, and what is checked is what is read), and reads at most the bound (a file growing while read is
refused too). The bounds are generous for what flexsat writes and what a user writes by hand, and keep a
wrong path from filling the memory:

>>> import os, tempfile
>>> with tempfile.TemporaryDirectory() as d:
...     fifo = os.path.join(d, "pipe")
...     os.mkfifo(fifo)
...     try:
...         read_input(fifo, MAX_TABLE_BYTES)
...     except InputFileError as exc:
...         print(exc)
not a regular file (a FIFO)
"""

from __future__ import annotations

import os
import stat
import sys

__all__ = ["InputFileError", "read_input", "note_once", "MAX_SCENARIO_BYTES", "MAX_TABLE_BYTES",
           "MAX_CACHE_BYTES"]

#: The largest scenario TOML read, bytes: 1 MiB (a shipped scenario is ~2 kB, its description at most
#: 10,000 characters).
MAX_SCENARIO_BYTES = 1 << 20
#: The largest table profile read, bytes: 64 MiB, the file and (an NPZ) its arrays uncompressed (a CSV of
#: ~500,000 samples of eight columns).
MAX_TABLE_BYTES = 64 << 20
#: The largest cache entry (:mod:`flexsat.common.cache`) or compiled library (:mod:`flexsat.dynamics.build`)
#: read, bytes: 256 MiB (an entry of a 40-mode model is ~1 MB, a closed loop's library ~0.5 MB).
MAX_CACHE_BYTES = 256 << 20
#: Bytes read at a time.
_CHUNK = 1 << 20

_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISDIR, "a directory"), (stat.S_ISSOCK, "a socket"))
_SAID: set = set()  # the once-per-process notes already printed


class InputFileError(ValueError):
    """An input file that is not a regular file or is larger than its bound; the message is the reason
    (the caller names the file and the key)."""


def read_input(path: str | os.PathLike, limit: int) -> bytes:
    """The bytes of ``path`` when it is a regular file of at most ``limit`` bytes.

    Parameters
    ----------
    path : str or path-like
    limit : int
        The most bytes read (e.g. :data:`MAX_TABLE_BYTES`).

    Raises
    ------
    InputFileError
        Not a regular file (a FIFO, a device, a directory, a socket), or larger than ``limit``.
    OSError
        It cannot be opened or read (missing, no permission).
    """
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    try:
        mode = os.fstat(fd)
        if not stat.S_ISREG(mode.st_mode):
            kind = next((name for test, name in _KINDS if test(mode.st_mode)), "not a file")
            raise InputFileError(f"not a regular file ({kind})")
        if mode.st_size > limit:
            raise InputFileError(f"{mode.st_size} bytes: larger than the {limit} bytes read")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(_CHUNK, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise InputFileError(f"grew past the {limit} bytes read while being read")
        return b"".join(chunks)
    finally:
        os.close(fd)


def note_once(text: str, said: set | None = None) -> None:
    """Print ``text`` (a ``note:`` line: a degraded path, e.g. a cache that cannot be used) on stderr, once
    per process (per set ``said`` of texts already printed).

    Parameters
    ----------
    text : str
        One line, starting with ``note:``.
    said : set, optional
        The texts printed already (default: this module's).
    """
    said = _SAID if said is None else said
    if text not in said:
        said.add(text)
        print(text, file=sys.stderr)
