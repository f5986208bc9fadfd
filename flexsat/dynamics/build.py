"""Generated C compiled to a cached shared library, loaded back only when whole.

Both compiled paths use it: the stepper's interval step (:mod:`flexsat.dynamics.stepper`, loaded with
``casadi.external``) and the closed loop (:mod:`flexsat.dynamics.loop`, loaded with ctypes).

* :func:`compile_function` generates C for a casadi Function (plus any extra source, e.g. a driver
  loop), compiles it with ``-O3 -march=native`` in a temporary folder beside the cache entry, and
  moves the library and its SHA-256 (``<library>.sha256``) into place, the digest first: a process
  that finds the library finds its digest.
* :func:`verified` is the only door to a cached library: it is whole when its bytes hash to the digest
  written after its build. A truncated or foreign file (an interrupted copy, a full disk) is removed
  and reported absent, so it is rebuilt instead of being mapped (a truncated shared object can load
  and crash on first use).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

__all__ = ["compile_function", "verified", "digest_path"]


def digest_path(library: Path) -> Path:
    """Where the SHA-256 of ``library`` is kept: beside it, suffix ``.sha256``.

    Parameters
    ----------
    library : Path
        A shared library in the cache.
    """
    return Path(library).with_suffix(".sha256")


def verified(library: Path) -> bool:
    """True when ``library`` exists and hashes to its digest; otherwise remove it and return False.

    Parameters
    ----------
    library : Path
        A shared library in the cache.
    """
    library = Path(library)
    if not library.exists():
        return False
    try:
        good = digest_path(library).read_text().strip() == hashlib.sha256(library.read_bytes()).hexdigest()
    except OSError:
        good = False
    if not good:
        library.unlink(missing_ok=True)
    return good


def compile_function(ca, function, library: Path, compiler: str, extra_source: str = "") -> bool:
    """Generate C for ``function`` (a file named after it), append ``extra_source``, compile it to
    ``library`` with its digest (:func:`digest_path`), atomically; False when the compiler fails.

    Parameters
    ----------
    ca : module
        casadi.
    function : casadi.Function
    library : Path
        The cache entry to write.
    compiler : str
        The C compiler's path.
    extra_source : str
        C appended to the generated file (e.g. a driver calling the function).
    """
    library = Path(library)
    library.parent.mkdir(parents=True, exist_ok=True)
    name = function.name()
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        gen = ca.CodeGenerator(f"{name}.c")
        gen.add(function)
        gen.generate(tmp + os.sep)
        src = Path(tmp) / f"{name}.c"
        if extra_source:
            src.write_text(src.read_text() + extra_source)
        target = Path(tmp) / library.name
        cmd = [compiler, "-O3", "-march=native", "-fPIC", "-shared", str(src), "-o", str(target)]
        if subprocess.run(cmd, capture_output=True).returncode != 0:
            return False
        stamp = Path(tmp) / "digest"
        stamp.write_text(hashlib.sha256(target.read_bytes()).hexdigest())
        # the digest first: a process loading between the two renames (a campaign's other worker) never
        # sees the new library without its digest (it would take it for a damaged one and remove it)
        os.replace(stamp, digest_path(library))
        os.replace(target, library)
    return True
