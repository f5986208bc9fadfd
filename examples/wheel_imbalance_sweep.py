"""Reaction-wheel imbalance micro-vibration: the pointing jitter against the wheel speed.

The Table 2 spacecraft (4 kept modes, free: an open-loop zero command, so only the wheel acts) carries three
orthogonal wheels; the one spinning about body x has a dynamic imbalance U_d (Basilisk's ``JitterSimple``
model, ``[actuators] dynamic_imbalance_kg_m2``): the torque U_d Omega^2 turning in the body y-z plane at the
wheel speed Omega. For each wheel speed of the sweep the jitter is the RMS of the body rate about y minus its
mean over the second half of the run; it peaks where the wheel harmonic Omega / (2 pi) meets a mode that the
y torque excites. Writes the sweep's table (CSV) and its plot (PNG, the modes marked).

    python examples/wheel_imbalance_sweep.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.app.controller_types import CONTROLLERS
from flexsat.common.io import write_atomic
from flexsat.hardware.actuators import Actuators
from flexsat.sim.plants import InitialState

#: The imbalanced wheel's dynamic imbalance, kg m^2.
DYNAMIC_IMBALANCE = 1e-4
#: The kept modes.
MODES = 4
#: The wheel speed limit, rpm (a bound on the forcing frequency: the exp-rk4 substeps resolve it).
MAX_SPEED_RPM = 240.0


def model():
    """The Table 2 spacecraft's reduced model with :data:`MODES` modes."""
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), MODES)


def jitter(rate_y: np.ndarray, t: np.ndarray, start: float) -> float:
    """RMS of omega_y minus its mean over t >= start, rad/s.

    Parameters
    ----------
    rate_y : ndarray, shape (n,)
        rad/s.
    t : ndarray, shape (n,)
        s.
    start : float
        s.
    """
    window = rate_y[t >= start]
    return float(np.sqrt(np.mean((window - window.mean()) ** 2)))


def sweep(reduced, harmonics_hz, t_final: float = 60.0) -> np.ndarray:
    """The jitter (rad/s, :func:`jitter` over the run's second half) at each wheel harmonic (Hz), shape (n,).

    Parameters
    ----------
    reduced : ReducedModel
    harmonics_hz : sequence of float
        Omega / (2 pi) of the imbalanced wheel, Hz.
    t_final : float
        s.
    """
    quiet = CONTROLLERS["open-loop"](torque_profile=((0.0, 0.001, 0.0, 0.0, 0.0),))
    actuators = Actuators(type="reaction_wheels", axes=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                          max_speed_rpm=MAX_SPEED_RPM, dynamic_imbalance_kg_m2=(DYNAMIC_IMBALANCE, 0.0, 0.0))
    out = []
    for f in harmonics_hz:
        opts = RunOptions(simulation=SimulationOptions(t_final=t_final, method="nonlinear", compile="always"),
                          loop=ControlLoop(rate_hz=10.0), actuators=actuators,
                          initial=InitialState(wheel_speed_rpm=(60.0 * f, 0.0, 0.0)))
        res = simulate(reduced, quiet, None, opts)
        out.append(jitter(res.body_rate[:, 1], res.t, t_final / 2))
    return np.array(out)


def _plot(path: Path, harmonics, values, modes_hz) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.semilogy(harmonics, 1e6 * values, "o-", ms=3)
    for f in modes_hz:
        if harmonics[0] <= f <= harmonics[-1]:
            ax.axvline(f, color="0.6", ls="--", lw=0.8)
    ax.set_xlabel("wheel harmonic Omega / 2 pi, Hz (dashed: the kept modes)")
    ax.set_ylabel("jitter: RMS omega_y - mean, urad/s")
    ax.set_title(f"Dynamic imbalance U_d = {DYNAMIC_IMBALANCE:g} kg m^2, free spacecraft")
    fig.tight_layout()
    write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    reduced = model()
    modes_hz = reduced.omega / (2 * np.pi)
    harmonics = np.round(np.arange(2.0, 3.01, 0.02) if quick else np.arange(0.5, 3.51, 0.05), 4)
    values = sweep(reduced, harmonics, t_final=40.0 if quick else 60.0)
    for f, v in zip(harmonics, values, strict=True):
        print(f"wheel {60 * f:7.1f} rpm  harmonic {f:5.2f} Hz  jitter {1e6 * v:10.4f} urad/s")
    k = int(np.argmax(values))
    print(f"peak at {harmonics[k]:.2f} Hz ({60 * harmonics[k]:.1f} rpm), {1e6 * values[k]:.4g} urad/s; "
          f"kept modes {', '.join(f'{f:.3f}' for f in modes_hz)} Hz")
    table = out / "wheel_imbalance_sweep.csv"
    rows = "".join(f"{60 * f:.2f},{f:.4f},{v:.9e}\n" for f, v in zip(harmonics, values, strict=True))
    write_atomic(table, lambda tmp: tmp.write_text("wheel_speed_rpm,harmonic_hz,jitter_rad_s\n" + rows))
    figure = out / "wheel_imbalance_sweep.png"
    _plot(figure, harmonics, values, modes_hz)
    return [table, figure]


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
