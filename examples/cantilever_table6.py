"""Table 6: global-mode frequencies against the hub-fixed (cantilever) panel's, L = 8 m.

The AS(1,2) mode couples with no rigid motion, so its frequency equals the cantilever (1,2) one;
every coupled global mode lies above its cantilever mode (the assumed-mode model misses that).

    python examples/cantilever_table6.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flexsat import Spacecraft, solve_cantilever_modes, solve_global_modes
from flexsat.viz.plots import save_figure

PAIRS = ((1, 1), (2, 1), (1, 2), (3, 1))


def table6(mt: int = 11, nt: int = 7) -> list[tuple[str, float, float, float]]:
    sc = Spacecraft.table2()
    g = solve_global_modes(sc, mt, nt)
    c = solve_cantilever_modes(sc, mt, nt)
    by_label = {lab.name: f for lab, f in zip(g.labels, g.frequency_hz, strict=True)}
    return [(f"({m},{n})", c.frequency_of(m, n), by_label[f"S({m},{n})"], by_label[f"AS({m},{n})"])
            for m, n in PAIRS]


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    rows = table6(*((7, 5) if quick else (11, 7)))
    print("(m, n)   cantilever   S        AS")
    for name, c, s, a in rows:
        print(f"{name:<8} {c:9.3f}  {s:7.3f}  {a:7.3f}")
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    x = np.arange(len(rows))
    for k, (label, col) in enumerate((("cantilever", 1), ("S", 2), ("AS", 3))):
        ax.bar(x + (k - 1) * 0.27, [r[col] for r in rows], 0.27, label=label)
    ax.set_xticks(x, [r[0] for r in rows])
    ax.set_ylabel("frequency (Hz)")
    ax.set_title("Table 6: global vs hub-fixed panel modes (L = 8 m)")
    ax.legend()
    path = Path(out_dir) / "table6_cantilever.png"
    save_figure(fig, path)
    return [path]


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
