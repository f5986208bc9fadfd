"""Figs. 9-10: the first eight global mode shapes, with the hub's rigid motion.

Draws the total displacement (rigid + elastic, Eq. 21) of both panels for L = 8 m (Fig. 9) and
for L = 1, 4 and 32 m (Fig. 10), titled with the S/AS(m, n) label of Table 5; then, beyond the
paper, the first modes of a single 8 m wing and of an 8 m + 4 m pair, labelled R/L/RL(m, n) by
the panel that carries the deflection.

    python examples/mode_shapes.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

from flexsat import Spacecraft, solve_global_modes
from flexsat.viz.plots import plot_mode_shapes


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    out = Path(out_dir)
    lengths = (8.0,) if quick else (8.0, 1.0, 4.0, 32.0)
    mt, nt = (7, 5) if quick else (11, 7)
    written = []
    for length in lengths:
        modes = solve_global_modes(Spacecraft.table2().replace(panel_length=length), mt, nt)
        print(f"L = {length:g} m: " + ", ".join(f"{lab.name} {f:.3f} Hz" for lab, f in
                                               zip(modes.labels[:8], modes.frequency_hz[:8], strict=True)))
        path = out / f"{'fig9' if length == 8.0 else 'fig10'}_mode_shapes_L{length:g}.png"
        plot_mode_shapes(modes, path, count=8)
        written.append(path)
    for name, params in (("single_wing", {"panels": "right"}), ("unequal_8m_4m", {"panel_length_left": 4.0})):
        modes = solve_global_modes(Spacecraft.table2().replace(**params), mt, nt)
        print(f"{name}: " + ", ".join(f"{lab.name} {f:.3f} Hz ({', '.join(lab.coupled) or '-'})" for lab, f in
                                      zip(modes.labels[:4], modes.frequency_hz[:4], strict=True)))
        path = out / f"modes_{name}.png"
        plot_mode_shapes(modes, path, count=4 if quick else 8)
        written.append(path)
    return written


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
