"""Generated C compiled to a cached shared library, loaded back only when whole.

Both compiled paths use it: the stepper's interval step (:mod:`flexsat.dynamics.stepper`, loaded with
``casadi.external``) and the closed loop (:mod:`flexsat.dynamics.loop`, loaded with ctypes).

* :func:`compile_function` generates C for a casadi Function (plus any extra source, e.g. a driver
  loop), compiles it with ``-O3 -march=native`` in a temporary folder beside the cache entry, and
  moves the library and its SHA-256 (``<library>.sha256``) into place, the digest first: a process
  that finds the library finds its digest.
* :func:`vectorized` rewrites the generated body of each dense matrix-vector product named
  ``flow_product`` (the stepper's products by the flow matrices, five a substep) as a column loop the C
  compiler vectorizes: the same sums in the same order per element (few rows: in four partial sums),
  7-9x faster than casadi's unrolled scalar code (0.85 us against 0.12 us at 36 states, 1.5 us against 0.17 us at 40;
  ``benchmarks/bench_flow_product.py``, 2026-12-17). A product of at most eight rows (the forces' and
  the momentum's rigid rows, 6 x 43) is one chain of dependent multiply-adds per element, so its columns
  are split among four partial sums added at the end (the same products, summed in another order):
  the default closed loop's interval 16.2 -> 12.9 us (measured alongside, 2026-12-17). The vector x is read
  one element at a time (a ``volatile`` pointer): inside an SX Function (the stepper's remainder, four
  products a call) casadi's code stores a call's arguments into its work vector one by one just before the
  call, and a vector load of values just stored as scalars stalls on store forwarding; read element by
  element, the campaign's closed loop took ~13 % less time (9.5-10.5 ms against 10.8-12.4 ms a 135 s run,
  alternated, 2026-12-24).
* :func:`verified` is the only door to a cached library: it is whole when its bytes hash to the digest
  written after its build. A truncated or foreign file (an interrupted copy, a full disk) is removed
  and reported absent, so it is rebuilt instead of being mapped (a truncated shared object can load
  and crash on first use).
"""

from __future__ import annotations

import errno
import functools
import hashlib
import os
import re
import subprocess
import tempfile
from pathlib import Path

__all__ = ["compile_function", "verified", "discard", "unusable", "digest_path", "vectorized", "dense_product"]

#: The casadi Functions (by name) that are a dense product z = E x, E (m, n) dense, x (n,): their
#: generated bodies are replaced (:func:`vectorized`).
DENSE_PRODUCTS = ("flow_product",)

_SIGNATURE = ("static int {f}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
              "int mem) {{\n")
_COLUMN_LOOP = """  /* z = E x by columns (flexsat.dynamics.build.vectorized): per element the sum over k in order */
  const casadi_real* e = arg[0];
  const volatile casadi_real* x = arg[1];
  casadi_real acc[{m}];
  int j, k;
  for (j = 0; j < {m}; ++j) acc[j] = 0;
  if (e && x) {{
    for (k = 0; k < {n}; ++k) {{
      const casadi_real xk = x[k];
      const casadi_real* c = e + {m} * k;
      for (j = 0; j < {m}; ++j) acc[j] += c[j] * xk;
    }}
  }}
  if (res[0]) for (j = 0; j < {m}; ++j) res[0][j] = acc[j];
  return 0;
"""
#: At most this many rows (and at least 2 ``_LANES`` columns), a product is a few short columns: one chain
#: of n dependent multiply-adds per element is the product's latency, so the columns are split among
#: ``_LANES`` partial sums, added pairwise at the end (:func:`_pairwise`).
_SHORT = 8
_LANES = 4
_SPLIT_LOOP = """  /* z = E x by columns in {lanes} interleaved partial sums (flexsat.dynamics.build.vectorized) */
  const casadi_real* e = arg[0];
  const volatile casadi_real* x = arg[1];
  casadi_real acc[{lanes}][{m}];
  int i, j, k;
  for (i = 0; i < {lanes}; ++i) for (j = 0; j < {m}; ++j) acc[i][j] = 0;
  if (e && x) {{
    for (k = 0; k < {whole}; k += {lanes}) {{
      for (i = 0; i < {lanes}; ++i) {{
        const casadi_real xk = x[k + i];
        const casadi_real* c = e + {m} * (k + i);
        for (j = 0; j < {m}; ++j) acc[i][j] += c[j] * xk;
      }}
    }}
    for (i = 0; i < {rest}; ++i) {{
      const casadi_real xk = x[{whole} + i];
      const casadi_real* c = e + {m} * ({whole} + i);
      for (j = 0; j < {m}; ++j) acc[i][j] += c[j] * xk;
    }}
  }}
  if (res[0]) for (j = 0; j < {m}; ++j) res[0][j] = {total};
  return 0;
"""


def _pairwise(terms: list[str]) -> str:
    """The C sum of ``terms`` as a balanced tree: (a + b) + (c + d) for four."""
    if len(terms) == 1:
        return terms[0]
    half = len(terms) // 2
    return f"({_pairwise(terms[:half])} + {_pairwise(terms[half:])})"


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
    from ..common.inputs import MAX_CACHE_BYTES, InputFileError, read_input

    library = Path(library)
    if not os.path.lexists(library):
        return False
    try:
        stamp = read_input(digest_path(library), DIGEST_BYTES).decode("ascii", "replace").strip()
        good = stamp == hashlib.sha256(read_input(library, MAX_CACHE_BYTES)).hexdigest()
        why = "its bytes do not match its digest"
    except (OSError, InputFileError) as exc:
        good, why = False, getattr(exc, "strerror", None) or str(exc)
    if not good:
        discard(library, why)
    return good


def unusable(folder: Path, exc: OSError) -> None:
    """One ``note:`` line (once per process): the compile cache ``folder`` cannot be used (read-only, full, not
    a folder), so the run takes the Python loop and the interpreted step.

    Parameters
    ----------
    folder : Path
    exc : OSError
        Why.
    """
    from ..common.inputs import note_once

    where = str(folder).replace(os.path.expanduser("~"), "~", 1)
    note_once(f"note: the compile cache {where} cannot be used ({exc.strerror or exc}): running the Python loop, "
              "interpreted")


#: The most bytes of a digest file read (64 hex digits).
DIGEST_BYTES = 4096


def discard(library: Path, why: str) -> None:
    """Remove the damaged cached ``library``, saying so in one ``note:`` line; a cache that cannot be changed
    (read-only) is said too, never an error.

    Parameters
    ----------
    library : Path
    why : str
        What is wrong with it.
    """
    from ..common.inputs import note_once

    where = str(library).replace(os.path.expanduser("~"), "~", 1)
    try:
        Path(library).unlink(missing_ok=True)
        note_once(f"note: the cached library {where} is damaged ({why}): removed, rebuilt when compiled")
    except OSError as exc:
        note_once(f"note: the cached library {where} is damaged ({why}) and cannot be removed "
                  f"({exc.strerror or exc}): not used")


def dense_product(ca, a, x):
    """a @ x for a dense data matrix ``a`` (SX or MX, shape (m, n)) and ``x`` (n,), as a call of the
    Function ``flow_product`` of that shape, which :func:`compile_function` writes as a vectorized
    column loop (:func:`vectorized`). Inside an SX graph the call stays a call with casadi >= 3.8
    (``never_inline``); older casadi inlines it: the same products, unrolled.

    Parameters
    ----------
    ca : module
        casadi.
    a : SX or MX, shape (m, n)
    x : SX or MX, shape (n, 1)
    """
    m, n = a.shape
    if m == 0 or n == 0:
        return ca.mtimes(a, x)
    return _product_function(m, n)(a, x)


@functools.cache
def _product_function(m: int, n: int):
    """The Function ``flow_product`` of a dense (m, n) matrix and an (n,) vector (one per shape, so a
    generated file has one copy of each)."""
    import casadi as ca

    sa, sx = ca.SX.sym("a", m, n), ca.SX.sym("x", n)
    return ca.Function("flow_product", [sa, sx], [ca.mtimes(sa, sx)], {"never_inline": True})


def vectorized(source: str, names=DENSE_PRODUCTS) -> tuple[str, int]:
    """``source`` with the body of each generated dense product z = E x named in ``names`` replaced by a
    column loop, and how many were replaced.

    casadi generates such a product (an SX Function of a dense (m, n) symbol and an (n,) one) as m
    chains of n dependent scalar multiply-adds, which the C compiler may not reorder; the column loop
    adds the same products in the same order per element (k = 0 .. n-1; a fused multiply-add may round
    differently, as in casadi's code compiled with -march=native), m elements at a time. A product of at
    most ``_SHORT`` rows and at least 2 ``_LANES`` columns adds them in ``_LANES`` partial sums (columns
    k = i mod 4), added pairwise at the end: the same products in another order, so it rounds
    differently (to ~1e-16 relative). x is read through a ``volatile`` pointer, one element a load (the
    module docstring: its elements were often just stored one by one).

    Parameters
    ----------
    source : str
        C generated by ``casadi.CodeGenerator``.
    names : sequence of str
        The Functions' names (each must be a dense product, checked from casadi's signature comment).
    """
    count = 0
    for name in names:
        pattern = re.compile(r"/\* " + re.escape(name) + r":\(i0\[(\d+)x(\d+)\],i1\[(\d+)\]\)->\(o0\[(\d+)\]\) \*/\n"
                             r"static int (\w+)\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, "
                             r"casadi_real\* w, int mem\) \{\n.*?\n\}\n", re.DOTALL)

        def body(m):
            nonlocal count
            rows, cols, size_x, size_z = (int(g) for g in m.groups()[:4])
            if size_x != cols or size_z != rows or not rows or not cols:  # not z = E x: casadi's code stays
                return m.group(0)
            count += 1
            head = m.group(0).split("\n", 1)[0] + "\n"
            loop = _SPLIT_LOOP if rows <= _SHORT and cols >= 2 * _LANES else _COLUMN_LOOP
            total = _pairwise([f"acc[{i}][j]" for i in range(_LANES)])
            code = loop.format(m=rows, n=cols, lanes=_LANES, whole=cols - cols % _LANES, rest=cols % _LANES,
                               total=total)
            return head + _SIGNATURE.format(f=m.group(5)) + code + "}\n"

        source = pattern.sub(body, source)
    return source, count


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
        src.write_text(vectorized(src.read_text())[0] + extra_source)
        target = Path(tmp) / library.name
        cmd = [compiler, "-O3", "-march=native", "-fPIC", "-shared", str(src), "-o", str(target)]
        done = subprocess.run(cmd, capture_output=True)
        if done.returncode != 0:
            if b"No space left on device" in done.stderr:  # the cache's disk is full, not the code wrong
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(library.parent))
            return False
        stamp = Path(tmp) / "digest"
        stamp.write_text(hashlib.sha256(target.read_bytes()).hexdigest())
        # the digest first: a process loading between the two renames (a campaign's other worker) never
        # sees the new library without its digest (it would take it for a damaged one and remove it)
        os.replace(stamp, digest_path(library))
        os.replace(target, library)
    return True
