"""Structural filters on the controller's torque command: ``[controller] filters``.

A cascade of discrete filters F, the same on each of the three axes, applied by default to the whole
torque command T_k = T_ff,k + v_k the controller issues (feed-forward and feedback together: one place,
for every controller type, open loop included): T_k = F(T_ff,k + v_k). With ``[controller] filter_on =
"feedback"`` it acts on the feedback v_k only and the feed-forward bypasses it (a two-degree-of-freedom
structure): T_k = T_ff,k + F(v_k) (:meth:`flexsat.controllers.base.Controller.commanded`; refused for the
open loop, which has no feedback). The command so formed is what the actuators get, what the Kalman
filter's prior and the Smith predictor are fed (the torque really commanded, so the estimator's
prediction stays that of the plant) and what the margins see in series with the law
(:meth:`flexsat.controllers.design.Observer.feedback`, :func:`series`): the same law for both
placements, as the feed-forward is exogenous to the loop.

Each filter is defined in continuous time, at f = ``frequency_hz`` (omega = 2 pi f, rad/s):

notch (``width_hz``, ``depth_db``)
    H(s) = (s^2 + 2 zeta_z omega s + omega^2) / (s^2 + 2 zeta_p omega s + omega^2),
    zeta_p = width_hz / (2 frequency_hz), zeta_z = zeta_p 10^(-depth_db / 20):
    |H(j omega)| = zeta_z / zeta_p, an attenuation of ``depth_db`` dB (> 0) at f, H(0) = H(inf) = 1;
    ``width_hz`` is the distance between the two frequencies where |H| = 1 / sqrt 2 for an infinitely
    deep notch (zeta_z = 0: omega_2 - omega_1 = 2 zeta_p omega exactly); a finite depth narrows that.
lowpass, ``order`` 1
    H(s) = omega / (s + omega): -3.0103 dB (|H| = 1 / sqrt 2) at f.
lowpass, ``order`` 2 (``damping`` zeta, default 1 / sqrt 2: Butterworth)
    H(s) = omega^2 / (s^2 + 2 zeta omega s + omega^2): |H(j omega)| = 1 / (2 zeta) at f.

Each is discretised by the bilinear (Tustin) transform prewarped at f,
s = (omega / tan(omega dt / 2)) (z - 1) / (z + 1), so that H_d(exp(j omega dt)) = H(j omega) exactly:
the notch's depth and the lowpass's gain at f hold in the sampled loop (other frequencies are warped,
omega_a = (2 / dt) tan(omega_d dt / 2) scaled to meet at f). Frequencies at or above the Nyquist rate
1 / (2 dt) are refused.

The spec (keys, checks, :meth:`~flexsat.sim.command_filters.FilterSpec.continuous` and
:meth:`~flexsat.sim.command_filters.FilterSpec.discrete`) is :mod:`flexsat.sim.command_filters`, beside the
loop keys that hold it. The cascade is one discrete state space per axis (:class:`CommandFilter`):

    x_f,k+1 = A_f x_f,k + B_f T_k,   T_f,k = C_f x_f,k + D_f T_k,

its state (m per axis, 3 m in all, axis-major: [x's m, y's m, z's m]) part of the controller's memory,
zero at the run's start. The step is written once (:func:`filter_step`) on an array namespace
(:mod:`flexsat.hardware.arrays`): the Python loop's controllers call it on numpy, the compiled stages
(:mod:`flexsat.controllers.stages`) on casadi symbols.

>>> f = CommandFilter.build((FilterSpec("notch", 2.0, width_hz=0.5, depth_db=20.0),), 0.1)
>>> round(float(20 * np.log10(abs(f.response(np.array([2 * np.pi * 2.0]))[0]))), 9)
-20.0
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexsat.sim.command_filters import FILTER_ON, FILTER_TYPES, FilterSpec, parse_filters

__all__ = ["FilterSpec", "CommandFilter", "parse_filters", "filter_step", "placed_step", "series", "FILTER_TYPES"]


def _siso(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of one biquad (or first-order section: b2 = a2 = 0) in controllable canonical form."""
    order = 2 if (a[2] != 0.0 or b[2] != 0.0) else 1  # a first-order section has b2 = a2 = 0 exactly
    d = np.array([[b[0]]])
    if order == 1:
        return np.array([[-a[1]]]), np.array([[1.0]]), np.array([[b[1] - a[1] * b[0]]]), d
    return (np.array([[-a[1], -a[2]], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
            np.array([[b[1] - a[1] * b[0], b[2] - a[2] * b[0]]]), d)


def _cascade(first: tuple[np.ndarray, ...], second: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """The series connection: ``first``'s output into ``second``'s input."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))
    a[:n1, :n1], a[n1:, :n1], a[n1:, n1:] = a1, b2 @ c1, a2
    return a, np.vstack([b1, b2 @ d1]), np.hstack([d2 @ c1, c2]), d2 @ d1


def filter_step(ops, a, b, c, d, x, u):
    """One step of the filter cascade on the array namespace ``ops`` (:mod:`flexsat.hardware.arrays`):
    (T_f,k = C_f x_f,k + D_f T_k, x_f,k+1 = A_f x_f,k + B_f T_k), the one definition both loops use.

    Parameters
    ----------
    ops : SimpleNamespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`flexsat.hardware.arrays.casadi_arrays`.
    a, b, c, d : matrix
        The cascade's (A_f, B_f, C_f, D_f) on three axes.
    x : vector
        Its state x_f,k.
    u : vector, shape (3,)
        The command T_k, N m.
    """
    return ops.mtimes(c, x) + ops.mtimes(d, u), ops.mtimes(a, x) + ops.mtimes(b, u)



def placed_step(ops, filter_on, a, b, c, d, x, feedforward, feedback):
    """One step of the cascade placed as ``[controller] filter_on`` says, on the array namespace ``ops``:
    (T_k, x_f,k+1) with T_k = F(T_ff,k + v_k) ("command") or T_ff,k + F(v_k) ("feedback"), F :func:`filter_step`;
    the one definition of the placement both loops use.

    Parameters
    ----------
    ops : SimpleNamespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`flexsat.hardware.arrays.casadi_arrays`.
    filter_on : {"command", "feedback"}
    a, b, c, d : matrix
        The cascade's (A_f, B_f, C_f, D_f) on three axes.
    x : vector
        Its state x_f,k.
    feedforward, feedback : vector, shape (3,)
        T_ff,k and v_k, N m.
    """
    if filter_on == "feedback":
        out, nxt = filter_step(ops, a, b, c, d, x, feedback)
        return feedforward + out, nxt
    return filter_step(ops, a, b, c, d, x, feedforward + feedback)

@dataclass
class CommandFilter:
    """The cascade on three axes (the module docstring): its matrices, its specs and its state.

    Attributes
    ----------
    a, b, c, d : ndarray
        A_f (3 m, 3 m), B_f (3 m, 3), C_f (3, 3 m), D_f (3, 3): kron(I_3, the single-axis cascade).
    dt : float
        The control interval it was discretised for, s.
    specs : tuple of FilterSpec
    state : ndarray, shape (3 m,)
        x_f,k, axis-major.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float
    specs: tuple = ()
    state: np.ndarray = field(default_factory=lambda: np.zeros(0))
    filter_on: str = "command"

    @classmethod
    def build(cls, specs, dt: float, filter_on: str = "command") -> CommandFilter | None:
        """The cascade of ``specs`` (in order) at the interval ``dt``; None for no filter.

        Parameters
        ----------
        specs : sequence of FilterSpec
        dt : float
            s.
        filter_on : str
            Where the controller places it (:data:`flexsat.sim.command_filters.FILTER_ON`): what
            :meth:`summary` says; the cascade is the same.
        """
        specs = tuple(specs or ())
        if not specs:
            return None
        siso = None
        for spec in specs:
            part = _siso(*spec.discrete(dt))
            siso = part if siso is None else _cascade(siso, part)
        eye = np.eye(3)
        a, b, c, d = (np.kron(eye, m) for m in siso)
        return cls(a, b, c, d, float(dt), specs, np.zeros(a.shape[0]), filter_on)

    @property
    def order(self) -> int:
        """m, the states per axis."""
        return self.a.shape[0] // 3

    def reset(self) -> None:
        """Zero state (a run's start)."""
        self.state = np.zeros(self.a.shape[0])

    def step(self, torque: np.ndarray) -> np.ndarray:
        """The filtered command T_f,k of the command ``torque`` (N m), the state advanced to k + 1."""
        from flexsat.hardware.arrays import NUMPY

        out, self.state = filter_step(NUMPY, self.a, self.b, self.c, self.d, self.state, np.asarray(torque, float))
        return out

    def response(self, omega: np.ndarray) -> np.ndarray:
        """The single-axis H_d(exp(j omega dt)) at each omega (rad/s), complex, shape (n,)."""
        z = np.exp(1j * np.asarray(omega, dtype=float) * self.dt)
        m = self.order
        a, b, c, d = self.a[:m, :m], self.b[:m, :1], self.c[:1, :m], self.d[0, 0]
        return np.array([(c @ np.linalg.solve(zk * np.eye(m) - a, b))[0, 0] + d for zk in z])

    def to_statespace(self):
        """The cascade as a discrete python-control ``StateSpace`` (dt), inputs ``T_cmd_x, T_cmd_y, T_cmd_z``
        (the controller's command, N m), outputs ``T_x, T_y, T_z`` (the plant's inputs, as
        ``ReducedModel.to_statespace`` names them), states ``filter_<axis>_<j>``: for
        ``control.interconnect`` with the plant by name."""
        import control

        states = [f"filter_{ax}_{j}" for ax in "xyz" for j in range(self.order)]
        return control.ss(self.a, self.b, self.c, self.d, self.dt, inputs=[f"T_cmd_{ax}" for ax in "xyz"],
                          outputs=[f"T_{ax}" for ax in "xyz"], states=states, name="structural_filter")

    def summary(self) -> dict:
        """What ``summary.json`` and ``margins`` record: the specs, states per axis, and where the filter acts
        (``filter_on`` and its text, :data:`flexsat.sim.command_filters.FILTER_ON`)."""
        return {"filters": [s.to_dict() for s in self.specs], "states_per_axis": self.order,
                "filter_on": self.filter_on, "applied_to": FILTER_ON[self.filter_on]}


def series(fb, filt: CommandFilter | None):
    """A :class:`flexsat.controllers.design.Feedback` with the filter in series at its output (v_f = F v):
    for a law without an estimator (the PD); the observer's law puts the filter inside
    (:meth:`flexsat.controllers.design.Observer.feedback`), as it feeds its estimator the filtered command.

    Parameters
    ----------
    fb : Feedback
    filt : CommandFilter or None
    """
    import dataclasses

    if filt is None:
        return fb
    nc, nf = fb.a.shape[0], filt.a.shape[0]
    a = np.zeros((nc + nf, nc + nf))
    a[:nc, :nc] = fb.a
    a[nc:, :nc] = filt.b @ fb.c
    a[nc:, nc:] = filt.a
    b = np.vstack([fb.b, filt.b @ fb.d])
    c = np.hstack([filt.d @ fb.c, filt.c])
    return dataclasses.replace(fb, a=a, b=b, c=c, d=filt.d @ fb.d)
