"""Figs. 11-13: frequencies against hub inertia and against panel length, veering/crossing marked.

Fig. 11-12: J_R = J_x = J_y = J_z from 1 to 1000 kg m^2 for L = 8 m, the hub mass scaled as a
solid cube of fixed size (Table 2's hub is such a cube: 100 kg m^2 and 150 kg). Fig. 13: L from
4 to 14 m and 14 to 32 m with J_R = 100 kg m^2. Curves keep their S/AS(m, n) identity by MAC.

    python examples/parameter_studies.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flexsat import Spacecraft
from flexsat.structure.sweep import sweep
from flexsat.viz.plots import plot_sweep


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    out = Path(out_dir)
    sc = Spacecraft.table2()
    n = 12 if quick else 200
    mt, nt = (7, 5) if quick else (11, 7)
    studies = (
        ("fig11_12_hub_inertia", "hub-inertia", np.geomspace(1.0, 1000.0, n), True),
        ("fig13a_length_4_14", "length", np.linspace(4.0, 14.0, n), False),
        ("fig13c_length_14_32", "length", np.linspace(14.0, 32.0, n), False),
    )
    written = []
    for name, parameter, values, scale in studies:
        result = sweep(sc, parameter, values, count=8, mt=mt, nt=nt, scale_hub_mass=scale)
        for e in result.events:
            print(f"{name}: {e.kind} {e.curves[0]} / {e.curves[1]} at {e.value:.3g} ({e.frequency_hz:.3f} Hz)")
        path = out / f"{name}.png"
        plot_sweep(result, path)
        written.append(path)
    return written


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
