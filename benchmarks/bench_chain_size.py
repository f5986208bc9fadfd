"""The compiled closed loop's generated C against the mode count, as JSON (nothing is compiled).

For each mode count the default scenario (LQG, nonlinear, 10 Hz; ``[model] modes``, m_t, n_t as :data:`BASIS`) runs
``flexsat simulate`` in-process up to the loop's build, which is captured: the interval Function's C is generated
as :func:`flexsat.dynamics.build.compile_function` writes it (the dense products vectorized) and counted per
function. ``chain_lines`` is the controller/hardware chain's (``flexsat_chain``), ``chain_work`` its computing
instructions (casadi's, less the reads of whole inputs a product call takes as a pointer); the peer in the same
run is the plant's side (every other function of the file: the exp-rk4 step, its substeps, the momentum), so
``chain_share`` = chain_lines / c_lines. Both grow about linearly with the modes (an n^2 product written out
made the chain 339k lines at 200 modes). Run: ``python benchmarks/bench_chain_size.py [--modes 24,48,96,200]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
import time
from pathlib import Path

#: The Ritz basis (m_t, n_t) per mode count.
BASIS = {12: (11, 7), 24: (11, 7), 48: (15, 11), 96: (25, 19), 200: (36, 26)}


def _lines(source: str) -> dict[str, int]:
    """Lines of each generated function (from its ``/* name:(...) */`` heading to the next)."""
    lines = source.splitlines()
    heads = [(i, s[3: s.index(":(")]) for i, s in enumerate(lines) if s.startswith("/* ") and ":(" in s]
    out: dict[str, int] = {}
    for (i, name), (j, _) in zip(heads, [*heads[1:], (len(lines), "")], strict=True):
        out[name] = out.get(name, 0) + j - i
    return out


def row(n: int) -> dict:
    import casadi as ca

    from flexsat.cli.main import main
    from flexsat.dynamics.build import vectorized
    from flexsat.dynamics.loop import CompiledLoop

    seen = []
    CompiledLoop._load = lambda self: None
    CompiledLoop._build = lambda self, compiler: seen.append(self) or False
    mt, nt = BASIS[n]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.toml"
        path.write_text(f"[model]\nmodes = {n}\nmt = {mt}\nnt = {nt}\n"
                        "[simulation]\nt_final = 0.3\ncompile = 'always'\n")
        with open(os.devnull, "w") as null:
            with contextlib.redirect_stderr(null):
                main(["simulate", str(path), "--out", str(Path(tmp) / "out")])
        start = time.perf_counter()
        interval = seen[0].function(ca)
        chain = interval.find_function("flexsat_chain")
        gen = ca.CodeGenerator("interval.c")
        gen.add(interval)
        gen.generate(tmp + os.sep)
        source = vectorized((Path(tmp) / "interval.c").read_text())[0]
        generate_s = time.perf_counter() - start
    per = _lines(source)
    work = sum(chain.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT) for k in range(chain.n_instructions()))
    total = len(source.splitlines())
    return {"modes": n, "plant_states": seen[0].ns, "chain_work": work, "chain_lines": per.get("flexsat_chain", 0),
            "c_lines": total, "chain_share": round(per.get("flexsat_chain", 0) / total, 3),
            "generate_s": round(generate_s, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", default="24,48,96", help="comma-separated mode counts (of BASIS)")
    args = parser.parse_args()
    rows = [row(int(n)) for n in args.modes.split(",")]
    print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
