"""Table 3 and Figs. 7-8: convergence of the global-mode frequencies with the number of terms.

Prints the first eight frequencies of the Table 2 spacecraft (L = 8 m) for the paper's seven
truncations beside its ANSYS column, and draws the relative-tolerance surfaces Rt(m_t, n_t) of
Eq. (38) for the 2nd and 8th frequencies at L = 2 m (Fig. 7) and L = 8 m (Fig. 8).

    python examples/table3_convergence.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

from flexsat import Spacecraft, solve_global_modes
from flexsat.structure.convergence import convergence_study
from flexsat.viz.plots import plot_convergence

#: Table 3, ANSYS column (Hz), Liu, Cao & Tan.
ANSYS = (0.363, 0.912, 2.161, 2.653, 2.676, 2.823, 5.973, 6.264)
TRUNCATIONS = ((5, 3), (7, 3), (9, 3), (11, 3), (11, 5), (11, 7))


def table3() -> str:
    sc = Spacecraft.table2()
    cols = [solve_global_modes(sc, mt, nt).frequency_hz[:8] for mt, nt in TRUNCATIONS]
    head = "order  ANSYS  " + "  ".join(f"{mt}x{nt:<3}" for mt, nt in TRUNCATIONS) + "  Rt(11x7) %"
    lines = [head]
    for i in range(8):
        rt = (cols[-1][i] - ANSYS[i]) / ANSYS[i] * 100
        lines.append(f"{i + 1:>5}  {ANSYS[i]:.3f}  " + "  ".join(f"{c[i]:.3f}" for c in cols) + f"  {rt:+.2f}")
    return "\n".join(lines)


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    out = Path(out_dir)
    print(table3())
    grid = tuple(range(3, 7)) if quick else tuple(range(3, 14))
    ref = (7, 7) if quick else (13, 13)
    written = []
    for fig, length in (("fig7", 2.0), ("fig8", 8.0)):
        result = convergence_study(Spacecraft.table2().replace(panel_length=length), orders=(2, 8),
                                   mt_values=grid, nt_values=grid, reference=ref)
        path = out / f"{fig}_convergence_L{length:g}.png"
        plot_convergence(result, path)
        written.append(path)
    return written


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
