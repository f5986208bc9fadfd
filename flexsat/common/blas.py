"""BLAS on one thread: flexsat's matrices are small (a few hundred rows at most), where BLAS threads only
add contention (a 100-point sweep on two busy cores: 3.2 s threaded, 0.42 s on one thread), and an idle
OpenBLAS thread spins for a while after each call: a campaign worker beside another on two cores ran at
half speed while its own BLAS threads took the other core.

A process has more than one BLAS: numpy's OpenBLAS loads with numpy, scipy's own (a second library) only when
``scipy.linalg`` is first imported, which flexsat defers to the run that needs it. threadpoolctl limits
only the libraries loaded when it is called, so :func:`one_blas_thread` also sets each BLAS's thread
variable for the block: a library that loads inside it starts with one thread.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import threading
from collections.abc import Iterator

__all__ = ["one_blas_thread", "ENV", "restore_environ"]

#: The variables the BLAS libraries threadpoolctl limits as "blas" read when they load.
ENV = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS", "FLEXIBLAS_NUM_THREADS")


def _controller():
    """This process's threadpoolctl controller, found again only when a module was imported since (finding
    the libraries costs ~4 ms, a campaign run's worth of set-up; a BLAS loads with the module that imports
    it, so a campaign's later runs reuse the first one's)."""
    return _found(len(sys.modules))


@functools.lru_cache(maxsize=1)
def _found(modules: int):
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


#: The blocks open in this process (threads may overlap them: the first sets, the last restores).
_OPEN = {"depth": 0, "saved": {}, "limit": None}
_OPEN_LOCK = threading.Lock()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every BLAS on one thread: those loaded already limited (threadpoolctl), one that
    loads inside the block started with one thread (:data:`ENV` set for the block, restored after it;
    such a library keeps its one thread afterwards). The limit and the variables are the process's: blocks
    may nest or overlap in threads, the first to open sets them and the last to close restores them."""
    with _OPEN_LOCK:
        if _OPEN["depth"] == 0:
            _OPEN["saved"] = {name: os.environ.get(name) for name in ENV}
            os.environ.update(dict.fromkeys(ENV, "1"))
            limit = _controller().limit(limits=1, user_api="blas")
            _OPEN["limit"] = limit
        _OPEN["depth"] += 1
    try:
        yield
    finally:
        with _OPEN_LOCK:
            _OPEN["depth"] -= 1
            if _OPEN["depth"] == 0:
                _OPEN["limit"].restore_original_limits()
                restore_environ(_OPEN["saved"])
                _OPEN["limit"], _OPEN["saved"] = None, {}


def restore_environ(saved: dict[str, str | None]) -> None:
    """Put environment variables back as ``saved`` holds them (name -> value; None: the variable was unset).

    Parameters
    ----------
    saved : dict of str to str or None
        ``{name: os.environ.get(name)}`` taken before they were changed.
    """
    for name, value in saved.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
