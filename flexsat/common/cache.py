"""A disk cache of computed artefacts (eigensolutions, ZOH matrices, designs, margins), so that a run
does not recompute, or import the library that computes, what an earlier run with the same inputs
already computed.

Each entry is one ``.npz`` file (read with ``allow_pickle=False``) under
``$XDG_CACHE_HOME/flexsat/artefacts/<kind>/`` (the folder of the compiled libraries,
:func:`cache_dir`), named by the sha256 of

* the kind (the computation's name),
* a code tag (:func:`code_tag`): flexsat's version, the libraries' versions and the bytes of the
  source files that compute it, so an entry made by other code is never read, and
* exactly its inputs (:func:`digest`): each array's dtype, shape and bytes, each scalar's type and
  ``repr`` (exact for floats), each dataclass's type and fields, in order.

An entry holds the arrays by name and its other values (numbers, strings, None, lists, dicts) as
one JSON text (key ``__json__``; floats round-trip exactly through ``repr``), and its own key
(``__key__``), checked on reading. It is written atomically (a temporary file beside it, then
``os.replace``), so two processes writing the same entry leave one whole entry; an entry that cannot
be read (truncated, corrupt, another key, not a regular file of at most
:data:`~flexsat.common.inputs.MAX_CACHE_BYTES`) is a miss: recomputed and overwritten, never an error (one
``note:`` line); a cache that cannot be written (read-only, full) is a ``note:`` line, and the run goes on.
``FLEXSAT_CACHE=off`` (or ``0``, ``no``, ``false``) disables reading and writing; inside
:func:`unsaved` (a campaign's runs) entries are read but none of the given kinds is written. Each kind keeps
at most about :data:`MAX_ENTRIES` entries: a hit refreshes its entry's time, and about one write in 64
removes the least recently used beyond the bound (:func:`prune`: it lists and stats the folder, ~12 ms at
1000 entries, so a campaign writing ~4 entries a run paid ~3 ms a run at one in 16), so a campaign over
dispersed models cannot fill the disk.

A value is returned as the entry decodes, hit or miss (and with the cache off): arrays contiguous,
numbers Python floats and ints, so a run that computed a value and a run that read it back are the
same run to the last digit. A process keeps the last :data:`RECENT_KEPT` entries it read or wrote
decoded, each with its file's inode and size: a hit on the same file is served from memory (a copy;
reading an ``.npz`` costs ~3 ms, ~15 ms of a campaign run's setup), a rewritten, truncated or removed
one is read again.

>>> import numpy as np
>>> a = np.arange(3.0)
>>> digest(a) == digest(a.copy()) != digest(a.astype(np.float32))
True
"""

from __future__ import annotations

import contextlib
import contextvars
import copy
import dataclasses
import functools
import hashlib
import io
import json
import os
import tempfile
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["cache_dir", "enabled", "digest", "code_tag", "installed_version", "memoized", "entry_path", "prune",
           "unsaved"]

#: Values of ``FLEXSAT_CACHE`` that turn the cache off.
OFF = ("off", "0", "no", "false")
#: The most entries kept of each kind (the least recently used beyond are removed).
MAX_ENTRIES = 1000
#: The most decoded entries a process keeps in memory (:func:`memoized`).
RECENT_KEPT = 64
#: path -> ((inode, size), values) of the entries this process read or wrote last, oldest first.
_RECENT: OrderedDict = OrderedDict()
_RECENT_LOCK = threading.Lock()
#: The kinds :func:`unsaved` keeps from the disk in this context ("*": every kind): a miss is computed and
#: not written (a campaign run's dispersed entries).
_UNSAVED: contextvars.ContextVar[frozenset] = contextvars.ContextVar("flexsat_cache_unsaved", default=frozenset())


def enabled() -> bool:
    """False when the environment variable ``FLEXSAT_CACHE`` is ``off`` (or ``0``, ``no``, ``false``)."""
    return os.environ.get("FLEXSAT_CACHE", "on").strip().lower() not in OFF


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/flexsat`` (default ``~/.cache/flexsat``): the compiled libraries and the artefacts."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "flexsat"


def _feed(h, obj) -> None:
    """Hash ``obj`` unambiguously: a type tag, then its content (see the module docstring)."""
    if isinstance(obj, (np.ndarray, np.generic)):
        a = np.ascontiguousarray(obj)
        if a.dtype.hasobject:
            raise TypeError("cache key: object arrays have no stable bytes")
        h.update(f"A{a.dtype.str}{a.shape}|".encode())
        h.update(a.tobytes())
    elif obj is None or isinstance(obj, (bool, int, float, complex, str)):
        h.update(f"{type(obj).__name__}:{obj!r}|".encode())
    elif isinstance(obj, (tuple, list)):
        h.update(f"{type(obj).__name__}{len(obj)}[".encode())
        for item in obj:
            _feed(h, item)
        h.update(b"]")
    elif isinstance(obj, Mapping):
        h.update(f"M{len(obj)}{{".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
        h.update(b"}")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(f"D{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        for f in dataclasses.fields(obj):
            h.update(f"{f.name}=".encode())
            _feed(h, getattr(obj, f.name))
        h.update(b")")
    else:
        raise TypeError(f"cache key: cannot hash a {type(obj).__name__}")


def digest(*parts) -> str:
    """The sha256 (hex) of ``parts``: arrays, scalars, strings, None, tuples, lists, dicts, dataclasses.

    Parameters
    ----------
    *parts
        What to hash; anything else raises ``TypeError``.
    """
    h = hashlib.sha256()
    _feed(h, parts)
    return h.hexdigest()


@functools.lru_cache(maxsize=64)
def code_tag(files: tuple[str, ...], libraries: tuple[str, ...] = ()) -> str:
    """A digest of flexsat's version, the ``libraries``' installed versions and the bytes of ``files``
    (the source that computes an artefact); memoised per process.

    Parameters
    ----------
    files : tuple of str
        Source files (``__file__`` of the modules that compute the artefact).
    libraries : tuple of str
        Distributions whose version enters (e.g. ``("scipy",)``).
    """
    h = hashlib.sha256()
    for name in ("flexsat", *libraries):
        h.update(f"{name}={installed_version(name)};".encode())
    for path in (__file__, *files):  # this module too: it defines the entries' format
        h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=64)
def installed_version(name: str) -> str:
    """The installed version of distribution ``name`` ("?" if none): from the name of its
    ``<name>-<version>.dist-info`` folder on ``sys.path`` (what ``importlib.metadata.version`` would
    parse the metadata file for, at ~10 ms a call), else from ``importlib.metadata``.

    Parameters
    ----------
    name : str
    """
    import re
    import sys

    wanted = re.sub(r"[-_.]+", "_", name).lower()
    for folder in sys.path:
        try:
            entries = os.listdir(folder or ".")
        except OSError:
            continue
        for entry in entries:
            if entry.endswith(".dist-info") and "-" in entry:
                dist, _, ver = entry[: -len(".dist-info")].partition("-")
                if re.sub(r"[-_.]+", "_", dist).lower() == wanted:
                    return ver
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "?"


def entry_path(kind: str, key: str) -> Path:
    """Where the entry of ``kind`` with ``key`` lives.

    Parameters
    ----------
    kind : str
        The computation's name.
    key : str
        The entry's digest (:func:`digest` of the kind, the code tag and the inputs).
    """
    return cache_dir() / "artefacts" / kind / f"{key}.npz"


def _encode(key: str, value: Mapping) -> bytes:
    arrays, other = {}, {}
    for name, v in value.items():
        if name.startswith("__"):
            raise ValueError(f"cache value {name!r}: names starting with '__' are reserved")
        if isinstance(v, np.ndarray):
            if v.dtype.hasobject:
                raise TypeError(f"cache value {name!r}: object arrays cannot be stored")
            arrays[name] = v
        else:
            other[name] = v
    buf = io.BytesIO()
    np.savez(buf, __key__=np.array(key), __json__=np.array(json.dumps(other, default=_plain)), **arrays)
    return buf.getvalue()


def _plain(obj):
    """JSON for numpy scalars (a float64 is stored as the float it is)."""
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cache value: cannot store a {type(obj).__name__}")


def _decode(data: bytes | Path, key: str) -> dict | None:
    """The entry's values, or None when it is unreadable (not a regular file of at most
    :data:`~flexsat.common.inputs.MAX_CACHE_BYTES`, truncated, corrupt) or holds another key."""
    from .inputs import MAX_CACHE_BYTES, read_input

    try:
        if not isinstance(data, bytes):
            data = read_input(data, MAX_CACHE_BYTES)
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if str(z["__key__"]) != key:
                return None
            out = json.loads(str(z["__json__"]))
            for name in z.files:
                if not name.startswith("__"):
                    out[name] = z[name]
        return out
    except Exception:  # noqa: BLE001 - a truncated or corrupt entry of any kind is a miss, never an error
        return None


def _write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; a cache that cannot be written (read-only, full, not a folder) is
    skipped with one ``note:`` line per folder and reason."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError as exc:
        from .inputs import note_once

        note_once(f"note: the artefact cache {_shown(path.parent.parent)} cannot be written "
                  f"({exc.strerror or exc}): computing without it")


def _shown(folder: Path) -> str:
    """``folder`` with the home folder as ``~``."""
    return str(folder).replace(os.path.expanduser("~"), "~", 1)


def prune(kind: str, keep: int = MAX_ENTRIES) -> int:
    """Remove the least recently used entries of ``kind`` beyond ``keep``; returns how many went.

    Parameters
    ----------
    kind : str
        The computation's name.
    keep : int
        Entries to keep.
    """
    try:
        entries = [e for e in os.scandir(cache_dir() / "artefacts" / kind) if e.name.endswith(".npz")]
        if len(entries) <= keep:
            return 0
        entries.sort(key=lambda e: e.stat().st_mtime)  # oldest first
    except OSError:  # e.g. another process pruning at the same time
        return 0
    removed = 0
    for entry in entries[: len(entries) - keep]:
        try:
            os.unlink(entry.path)
            removed += 1
        except OSError:
            pass
    return removed


def memoized(kind: str, inputs: tuple, compute: Callable[[], Mapping], files: tuple[str, ...],
             libraries: tuple[str, ...] = ()) -> dict:
    """``compute()`` (a mapping of names to arrays and JSON values), read from the cache when an
    earlier call with the same ``kind``, code and ``inputs`` stored it, else computed and stored.

    Parameters
    ----------
    kind : str
        The computation's name (a folder of the cache).
    inputs : tuple
        Exactly what the computation depends on (hashed by :func:`digest`).
    compute : callable
        Returns the values; an exception it raises propagates, nothing stored.
    files, libraries : tuple of str
        The code that computes it (:func:`code_tag`).

    Returns
    -------
    dict
        The values as an entry decodes (hit or miss alike; see the module docstring).
    """
    key = digest(kind, code_tag(tuple(files), tuple(libraries)), inputs)
    use = enabled()
    path = entry_path(kind, key)
    if use and path.is_file():
        found = _remembered(path)
        if found is None:
            found = _decode(path, key)
            if found is not None:
                _remember(path, found)
            else:
                from .inputs import note_once

                note_once(f"note: the artefact cache entry {_shown(path)} cannot be read (damaged, or not a "
                          "regular file): recomputed")
        if found is not None:
            with contextlib.suppress(OSError):
                os.utime(path)  # recently used: the last to be pruned
            return _copy(found)
    value = compute()
    found = _as_decoded(value)
    unsaved_kinds = _UNSAVED.get()
    if use and kind not in unsaved_kinds and "*" not in unsaved_kinds:
        _write(path, _encode(key, value))
        _remember(path, found)
        if key[:2] < "04":  # about one write in 64 (the digest is uniform)
            prune(kind)
        return _copy(found)
    return found  # neither written nor remembered: the caller's own copy already


@contextlib.contextmanager
def unsaved(kinds=None):
    """Inside the block (this thread or task: a context variable) :func:`memoized` reads the cache but writes no
    new entry of ``kinds`` (default: any kind). A campaign run keeps what it computes for its own dispersed
    truth (its modes, plant data, ZOH matrices, mode assignment: read by no other run when the draws touch
    the model; encoding and writing them cost ~5 ms of a ~40 ms run) from the disk, and writes the nominal
    design's entries (LQR, Kalman filter, margins), which every later campaign's workers then read instead of
    importing python-control (~1.8 s a worker). The values returned are the same as when written
    (:func:`_as_decoded`).

    Parameters
    ----------
    kinds : sequence of str, optional
        The kinds (the first argument of :func:`memoized`) not to write.
    """
    token = _UNSAVED.set(_UNSAVED.get() | frozenset(("*",) if kinds is None else kinds))
    try:
        yield
    finally:
        _UNSAVED.reset(token)


def _as_decoded(value: Mapping) -> dict:
    """``value`` as :func:`_decode` reads it back from :func:`_encode` (without the ~3 ms of reading an
    ``.npz``): each array a copy in the layout ``np.save`` writes (Fortran order kept, anything else
    C-contiguous), the other values through the same JSON text."""
    arrays, other = {}, {}
    for name, v in value.items():
        if isinstance(v, np.ndarray):
            fortran = v.flags.f_contiguous and not v.flags.c_contiguous
            arrays[name] = np.array(v, order="F" if fortran else "C", copy=True)
        else:
            other[name] = v
    out = json.loads(json.dumps(other, default=_plain))
    out.update(arrays)
    return out


def _stamp(path: Path) -> tuple[int, int] | None:
    """The file's inode and size: an entry is written whole under a new inode (:func:`_write`), and a hit
    changes only its times (another process's hit must not make this one's memory stale). An entry is
    named by its content's digest, so a file that keeps both (an in-place rewrite of the same size, a
    reused inode) holds the same values."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_size


def _remembered(path: Path) -> dict | None:
    """The values this process decoded for ``path``, when its file is unchanged since, else None."""
    stamp = _stamp(path)
    with _RECENT_LOCK:  # a threaded scheduler's tasks share the memory
        item = _RECENT.get(path)
        if item is None or item[0] != stamp:
            return None
        _RECENT.move_to_end(path)
        return item[1]


def _remember(path: Path, values: dict) -> None:
    stamp = _stamp(path)
    with _RECENT_LOCK:
        if stamp is None:
            _RECENT.pop(path, None)
            return
        _RECENT[path] = (stamp, values)
        _RECENT.move_to_end(path)
        while len(_RECENT) > RECENT_KEPT:
            _RECENT.popitem(last=False)


def _copy(values: dict) -> dict:
    """A copy the caller may change (arrays copied in their layout, as ``np.load`` gives them: Fortran order
    kept; other values deep-copied)."""
    return {k: v.copy(order="K") if isinstance(v, np.ndarray) else copy.deepcopy(v) for k, v in values.items()}


#: What :func:`remembered` keeps: id(owner) -> {"owner": weak reference, key: value, ...}.
_OWNED: dict[int, dict] = {}
_OWNED_LOCK = threading.RLock()  # a value dropped under it may be an owner: its callback re-enters


def remembered(owner, key, compute: Callable[[], Any]):
    """``compute()``, computed once for ``owner`` and ``key`` in this process and kept while ``owner``
    lives: what a campaign's runs derive again and again from the one nominal model they design on
    (its design model, LQR gain, Kalman filter, the loop's check), ~10 ms a run.

    ``owner`` is an immutable object (a frozen dataclass: a :class:`~flexsat.model.reduced.ReducedModel`, a
    design model) known by identity, so nothing is hashed; ``key`` (hashable) names the computation and
    its other inputs. The value is shared by every caller, so its arrays (and those of a dataclass or
    tuple of them) are made read-only. An exception from ``compute`` propagates; nothing is kept.

    Parameters
    ----------
    owner : object
        Weakly referenceable.
    key : hashable
    compute : callable
    """
    oid = id(owner)
    stale = None  # a replaced memo is dropped after the lock is released
    with _OWNED_LOCK:
        memo = _OWNED.get(oid)
        if memo is None or memo["owner"]() is not owner:
            stale, memo = memo, {"owner": weakref.ref(owner, lambda _, oid=oid: _forget(oid))}
            _OWNED[oid] = memo
        if key in memo:
            return memo[key]
    del stale
    value = compute()
    _read_only(value)
    with _OWNED_LOCK:
        return memo.setdefault(key, value)  # two callers computing at once: the first one's is shared


def _forget(oid: int) -> None:
    with _OWNED_LOCK:
        memo = _OWNED.get(oid)
        if memo is not None and memo["owner"]() is None:
            del _OWNED[oid]
    del memo  # its values (owners themselves, maybe) go after the lock


def _read_only(value) -> None:
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif isinstance(value, (tuple, list)):
        for v in value:
            _read_only(v)
    elif isinstance(value, Mapping):
        for v in value.values():
            _read_only(v)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            _read_only(getattr(value, f.name))
