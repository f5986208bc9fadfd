"""A compiled fixed-step integrator for the large-angle model: one control interval per call.

The large-angle model f of :class:`flexsat.dynamics.equations.Equations` (with its effectors) is split as
y' = A y + B u + c + g(y, t): A, B, c its linear part at rest (derived from f,
:meth:`~flexsat.dynamics.equations.Equations.linear_part`: the reduced model's state space with the
effectors' linear terms and the constant forces), stepped exactly with the held input (the ZOH matrices
of :func:`flexsat.dynamics.equations.zoh_matrices`, so no mode limits the step), and g = f - A y - B u - c
the remainder (gyroscopic terms, Bortz kinematics, the rotation of the hub velocity, friction, the
time- and attitude-dependent disturbances), integrated by Krogstad's exponential RK4 (ETDRK4-B, stiff order 4;
Krogstad 2005, J. Comput. Phys. 203) over ``substeps`` equal steps of the interval, each stage at its own time and
attitude: g is approximated along the trajectory and weighted by the phi-functions of h A, so the error follows
the frequencies g itself carries (the modal rates in its gyroscopic and Coriolis terms), not the highest kept mode
(Lawson's RK4, before, integrated g in the frame rotating with exp(-A t), which oscillates at omega_max). g is
taken from the pieces of f before M_f^-1 (:meth:`~flexsat.dynamics.equations.Equations.parts`, see
:func:`_function`): its modal rows are zero by structure, so g = P r with 15 compact rows r (M_f^-1's six rigid
columns in P), the weights phi_k(h A) P are n x 15, and a substep takes two products by E_h/2. A varying mass
matrix (the turning arrays) keeps Lawson's RK4 (:func:`_lawson`).

The substeps follow the rates the run reaches (:func:`substeps_for`, :func:`rate_bound`) and the frequency its
initial modal motion gives the remainder (:func:`remainder_frequency`): a slew from rest takes 2 substeps at 10 Hz
whatever the modes kept, where an unknown rate and state need h omega_max <= ``H_OMEGA``. The rate a run reaches
counts the hub rate its initial modal motion can drive through the coupling (:func:`modal_rate`). The substeps
also follow the rate interval by interval: the step function carries a second set of flows, the rest set
(:func:`rest_substeps`: one substep, whatever the highest kept mode), which an interval
takes when its rate estimate at the start, |omega| plus the modal motion's share (:func:`interval_rate`), is at
most ``REST_RATE`` (a switch on the state, so the compiled and the interpreted step agree): the hour at rest after
a slew steps at one substep, the slew at its own count.

After the substeps the body rate is projected (:func:`_project`) so that the inertial angular momentum
equals its start value plus the impulse, dH/dt integrated alongside by the same scheme: conserved to
rounding in free motion (a 120 s tumble with the wheels spun up keeps it to 5e-15 relative; 4.2e-7 without), and
unbiased when forced (the impulse is integrated to the method's order).

Position is carried in the frame of the interval's start. The result is one function
``step(y, q_k, u, t_k) -> (y(t_k + dt), q_k+1)`` that also composes the attitude quaternion.

The model enters as data (:func:`plant_parameters`: the ZOH matrices, rows of M and M^-1, h), so one
compiled function serves every model of the same size: it is compiled to C with the system compiler and
loaded back (``casadi.external``) when a compiler exists and the run is long enough to repay the compile
(about a second, once per state size and substep capacity, :func:`capacity_for`: the count is data;
the shared library is cached under ``$XDG_CACHE_HOME/flexsat``, so a Monte Carlo campaign over
dispersed models and slew angles compiles once);
otherwise casadi's virtual machine evaluates it. Calls go through ``Function.buffer`` (~2 µs) on
preallocated float arrays.

casadi is imported here, when a stepper is first built.
"""

from __future__ import annotations

import functools
import math
import os
import platform
import shutil
from pathlib import Path

import numpy as np

from ..common.cache import cache_dir
from ..common.rotations import MATH, exp_components, hamilton, matrix_rows
from ..model.reduced import ReducedModel
from .build import compile_function, dense_product, discard, unusable, verified
from .effector import forcing_frequency
from .equations import Equations, casadi_ops, evaluate, rodrigues_components, zoh_matrices

__all__ = ["IntervalStepper", "substeps_for", "capacity_for", "rate_bound", "modal_rate", "interval_rate",
           "rate_estimate_components", "rest_substeps", "remainder_frequency"]

#: Largest h omega_max of a substep when the run's body rates are not known. The linear flow is exact, so
#: this bounds only how fast the modal momenta inside the remainder (omega x M_omega,eta eta') turn within a
#: substep; the remainder is proportional to the body rate, so with a rate bound rho the substeps may be
#: longer (:func:`substeps_for`). Measured (12 modes, 10 Hz, against DOP853 at rtol 1e-12): a free tumble
#: at 0.1 rad/s with large modal motion and the wheels spun up, 20 s, at h omega_max = 0.93 is within
#: 7.6e-7 of each signal's peak (modal), 5e-8 at 0.47; the error falls as (h omega)^4.5.
H_OMEGA = 0.93
#: The largest rotation of a substep at the run's rate bound, rad (:func:`substeps_for` with the remainder's
#: frequency): the remainder's oscillation from the modes the motion itself excites (a spin at 0.11 rad/s from rest
#: drives the first modes to 0.023 kg^1/2 m) grows as (h rate)^4 with little dependence on the kept modes. Measured
#: against DOP853 at rtol 1e-12, 20 s from rest at 0.11 rad/s, undamped, peak modal error: 12 modes, 4 substeps
#: (h rate = 2.75e-3) 8.6e-7; 48 modes, 4 substeps 3.5e-6, 8 substeps (1.4e-3) 1.1e-7; 200 modes, 4 substeps
#: 2.5e-6; the rule with omega_max took 9, and 71 (refused) at 48 modes.
H_ANGLE = 1.5e-3
#: The body rate at which h omega_max = ``H_OMEGA`` keeps the error below 1e-6 of the peak, rad/s: with a
#: rate bound rho, h omega_max <= H_OMEGA sqrt(RATE_REF / rho) (the measured error grows as rho^2
#: (h omega)^4: an all-axis bang-bang at 0.0065 rad/s is within 4.8e-7 at h omega_max = 3.7).
RATE_REF = 0.1
#: The largest h omega_max whatever the rates (the longest substep tested against DOP853: the bang-bang at 3.7).
H_OMEGA_MAX = 3.8
#: An interval whose rate estimate (:func:`interval_rate`) starts at or below this takes the rest set, rad/s: at
#: 2e-3 per rad/s (:func:`rest_substeps`) a run at this rate is within 1e-7 of the peak. The hour after a slew
#: (1e-9 to 1e-5 rad/s, the MEKF's noise included) takes it; a slew (but its first interval from rest, and an
#: interval that starts at a rate reversal: the rate they gain is alpha dt), a tumble and a ringing panel do not.
REST_RATE = 5e-5
#: The step function's flows that depend on the substep length (E_h/2, G_h/2, W_h/2, WG_h/2, Krogstad's five
#: weights, h: indices into its first fifteen parameters), given twice: for the run's substeps and for the rest set.
REST_FLOWS = (0, 1, 5, 6, 8, 9, 10, 11, 12, 13)
#: The step function's flows (E_h/2 .. h) before the substep count.
N_FLOWS = 14
#: The step function's parameters before the equations' own data (:func:`plant_parameters`).
N_PLANT = N_FLOWS + 1 + len(REST_FLOWS) + 3
#: The most substeps per interval; a stiffer model is refused for this integrator (use Radau).
MAX_SUBSTEPS = 64
#: Compile when the interpreted run would take longer than this, s (compiling takes ~1 s, once).
COMPILE_ABOVE_S = 1.0
#: h omega_f per substep for an effector's own forcing frequency (the wheels' imbalance at the wheel speed): the
#: remainder carries it, integrated by RK4 (:func:`substeps_for`). Measured: a free rigid hub under a dynamic
#: imbalance at 2870 rpm, 10 Hz, keeps the closed-form body rate to 4.1e-5 of its amplitude (DOP853: 4.8e-6).
H_FORCING = 0.5

#: Interpreted cost per substep and mode, s: measured at 12 modes on the 2-core machine under load,
#: 203 µs a substep (the stepper before the remainder was taken from the generalized forces: 460 µs,
#: measured alongside; it was set to 3.6e-6 then).
VM_SECONDS_PER_SUBSTEP = 1.7e-5


def substeps_for(model: ReducedModel, dt: float, rate: float | None = None, frequency: float | None = None,
                 forcing: float = 0.0) -> int:
    """Substeps per control interval (at least 2): h omega_max <= ``H_OMEGA`` without a rate bound; with one,
    h omega_g <= min(H_OMEGA_MAX, H_OMEGA sqrt(RATE_REF / rate)), omega_g the frequency the initial modal motion
    gives the remainder (``frequency``, :func:`remainder_frequency`; omega_max when not given), and with the
    frequency also h rate <= ``H_ANGLE`` (the modes the motion itself excites), or the count with omega_max if
    fewer (each rule measured sufficient against DOP853); and whatever the rates h omega_f <= ``H_FORCING`` for the
    effectors' forcing frequency omega_f (a forcing is in the remainder, which the scheme integrates: no rate bound
    relaxes it).

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    rate : float, optional
        A bound on the body rate the run reaches, rad/s (:func:`rate_bound`).
    frequency : float, optional
        The remainder's frequency, rad/s (:func:`remainder_frequency`); only with ``rate``.
    forcing : float
        The highest frequency the effectors force at by themselves, rad/s
        (:func:`flexsat.dynamics.effector.forcing_frequency`; the wheels' imbalance at their speed limit).
    """
    return max(_substeps_for(model, dt, rate, frequency), math.ceil(float(forcing) * dt / H_FORCING))


def _substeps_for(model: ReducedModel, dt: float, rate: float | None, frequency: float | None) -> int:
    """:func:`substeps_for` without the effectors' forcing."""
    omega_max = float(model.omega.max()) if model.n_modes else 0.0
    if rate is None:
        return max(2, math.ceil(omega_max * dt / H_OMEGA))
    limit = H_OMEGA_MAX if rate <= 0.0 else min(H_OMEGA_MAX, H_OMEGA * math.sqrt(RATE_REF / rate))
    bound = max(2, math.ceil(omega_max * dt / limit))  # Lawson's RK4's rule, which this scheme meets as well
    if frequency is None:
        return bound
    return min(bound, max(2, math.ceil(float(frequency) * dt / limit), math.ceil(max(rate, 0.0) * dt / H_ANGLE)))


def remainder_frequency(model: ReducedModel, eta, eta_dot) -> float:
    """The frequency the remainder carries along the run, rad/s: the fourth-power mean of the kept frequencies
    weighted by each mode's share of :func:`modal_rate` in the initial modal state, (sum s_i omega_i^4 / sum s_i)^1/4
    with s_i = c (|eta'_i| + sqrt(eta'_i^2 + omega_i^2 eta_i^2)); zero with the modes at rest.

    Krogstad's scheme approximates the remainder along the trajectory (:func:`_function`), so its error follows the
    remainder's own oscillation, the gyroscopic and Coriolis terms of the modal rates (omega x delta eta', ...), not
    omega_max: a mode ringing at omega_i with hub-rate share s_i costs ~ s_i (h omega_i)^4 (the error of the sum is
    that of one mode at omega_g). Modes excited by the run's own torques ring with the reference's rate and are
    covered by its share of the rate bound (measured: the LQR slew of 30 deg at 48 and 200 modes at 1 substep,
    h omega_max = 63 and 312, within 1e-10 of DOP853; the free tumble with four modes ringing at 0.11 rad/s is
    off by the same 9e-6 of its peak modal motion at 4 substeps with 12 and 48 modes kept, the Lawson RK4 before
    it by 1.1e-5 and 1.6e-4).

    Parameters
    ----------
    model : ReducedModel
    eta, eta_dot : array_like, shape (N,)
        The initial modal state, kg^1/2 m and kg^1/2 m/s.
    """
    eta, eta_dot = (np.asarray(v, dtype=float).ravel() for v in (eta, eta_dot))
    if not (eta.any() or eta_dot.any()):
        return 0.0
    omega = np.asarray(model.omega, dtype=float)
    share = np.abs(eta_dot) + np.sqrt(eta_dot**2 + (omega * eta) ** 2)
    return float((np.sum(share * omega**4) / np.sum(share)) ** 0.25)


def capacity_for(substeps: int) -> int:
    """The substeps a compiled step function has room for: the least power of two >= ``substeps`` (at
    least 2). The count itself is data, so models and rates whose counts share a capacity share one
    library (a campaign's dispersed stiffness and slew angle, a sweep).

    Parameters
    ----------
    substeps : int
        The substeps per interval, >= 1 (:func:`substeps_for`).

    >>> [capacity_for(n) for n in (2, 3, 4, 5, 9, 64)]
    [2, 4, 4, 8, 16, 64]
    """
    return max(2, 1 << (int(substeps) - 1).bit_length())


def rate_bound(initial_rate, reference_rate, modal: float = 0.0) -> float:
    """The body rate a run is expected to reach, rad/s: |omega(0)| + max |omega_ref(t)| (the reference's
    peak rate on top of the initial rate; the error model of :func:`substeps_for`) + the hub rate the
    initial modal motion can drive (``modal``, :func:`modal_rate`).

    Parameters
    ----------
    initial_rate : array_like, shape (3,)
        rad/s.
    reference_rate : array_like, shape (n, 3)
        The reference's body rates over the run, rad/s.
    modal : float
        :func:`modal_rate` of the initial modal state, rad/s.
    """
    ref = np.asarray(reference_rate, dtype=float).reshape(-1, 3)
    peak = float(np.linalg.norm(ref, axis=1).max()) if ref.size else 0.0
    return float(np.linalg.norm(np.asarray(initial_rate, dtype=float))) + peak + float(modal)


def modal_rate_weights(model: ReducedModel) -> np.ndarray:
    """w with :func:`modal_rate` = sqrt(sum w_2 eta'^2) + sqrt(sum w [eta; eta']^2), w = (c^2 omega_i^2 on eta_i,
    c^2 on eta'_i), where c = ||(M_rr^-1 delta)_theta||_2 is the hub rate per unit modal rate when the modes
    exchange momentum with the hub alone (M_rr nu_r + delta eta' = const, delta = M_ra Phi_A the coupling),
    shape (2 N,).

    Parameters
    ----------
    model : ReducedModel
    """
    if not model.n_modes:
        return np.zeros(0)
    gain = np.linalg.solve(model.mass[:6, :6], model.coupling)[3:6]
    c2 = float(np.linalg.norm(gain, 2)) ** 2
    return np.concatenate([c2 * np.asarray(model.omega, dtype=float) ** 2, np.full(model.n_modes, c2)])


def rate_estimate_components(omega, eta, eta_dot, weights, ops=MATH):
    """|omega| + c (|eta'| + sqrt(eta'^T eta' + eta^T Omega^2 eta)), rad/s, written once for floats and casadi:
    :func:`modal_rate` (omega zero), :func:`interval_rate` and the compiled step's switch to the rest set. The
    terms are summed left to right.

    Parameters
    ----------
    omega : sequence of 3 scalars
        rad/s.
    eta, eta_dot : sequences of N scalars
        kg^1/2 m and kg^1/2 m/s.
    weights : sequence of 2 N scalars
        :func:`modal_rate_weights`: c^2 omega_i^2 on eta_i, c^2 on eta'_i.
    ops : namespace
        The scalar operations: :data:`flexsat.common.rotations.MATH` (floats) or
        :func:`flexsat.dynamics.equations.casadi_ops`.
    """
    n = len(eta)
    kinetic = 0.0
    for i in range(n):
        kinetic = kinetic + weights[n + i] * eta_dot[i] * eta_dot[i]
    total = kinetic
    for i in range(n):
        total = total + weights[i] * eta[i] * eta[i]
    spin = omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]
    return ops.sqrt(spin) + ops.sqrt(kinetic) + ops.sqrt(total)


def modal_rate(model: ReducedModel, eta, eta_dot) -> float:
    """The hub rate the modal motion (eta, eta') can drive, rad/s: c (|eta'| + sqrt(eta'^T eta' + eta^T Omega^2 eta))
    (:func:`rate_estimate_components` with omega = 0). With the momentum M_rr nu_r + delta eta' fixed, the hub's
    rate changes by c |eta'(t) - eta'(0)| at most, and |eta'(t)| is at most the modal energy's
    sqrt(eta'^T eta' + eta^T Omega^2 eta) (c: :func:`modal_rate_weights`).

    Parameters
    ----------
    model : ReducedModel
    eta, eta_dot : array_like, shape (N,)
        kg^1/2 m and kg^1/2 m/s.
    """
    if not (np.any(eta) or np.any(eta_dot)):  # at rest: zero, without the weights
        return 0.0
    return interval_rate((0.0, 0.0, 0.0), eta, eta_dot, model)


def interval_rate(omega, eta, eta_dot, model: ReducedModel) -> float:
    """An interval's rate estimate, rad/s: |omega| + :func:`modal_rate` (:func:`rate_estimate_components`: what the
    step's switch to the rest set compares with ``REST_RATE``).

    Parameters
    ----------
    omega : array_like, shape (3,)
        rad/s.
    eta, eta_dot : array_like, shape (N,)
    model : ReducedModel
    """
    floats = [np.asarray(v, dtype=float).ravel().tolist() for v in (omega, eta, eta_dot)]
    return float(rate_estimate_components(*floats, modal_rate_weights(model).tolist()))


def rest_substeps(model: ReducedModel, dt: float, forcing: float = 0.0) -> int:
    """The rest set's substeps per interval: one, whatever the highest kept mode (Krogstad's scheme takes the modes
    in the exact linear flow; the all-axis bang-bang exciting every mode, every interval at one substep, is off by
    under 2e-3 of each signal's peak per rad/s of its peak rate against DOP853 at h omega_max = 7.5, 52 and 117:
    12, 48 and 96 modes at 10 Hz; Lawson's RK4 before it needed h omega_max <= 7.5), and h omega_f <= ``H_FORCING``
    for the effectors' forcing frequency (a hub at rest still feels the wheels' imbalance).

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    forcing : float
        rad/s (:func:`flexsat.dynamics.effector.forcing_frequency`).
    """
    return max(1, math.ceil(float(forcing) * dt / H_FORCING))


def _function(ca, eq: Equations, capacity: int):
    """The interval step as a casadi Function of (y, R_k, u, t_k, *plant_parameters): y(t_k + dt) and
    R_k+1 by n substeps of Krogstad's exponential RK4 (n <= ``capacity`` is data, :func:`plant_parameters`; see
    :func:`capacity_for`) of y' = A y + [B c] [u; 1] + g(y, t), then the momentum
    projection (:func:`_project`). n and the flows are the run's, or the rest set's (:func:`rest_substeps`)
    when the interval's rate estimate at its start (:func:`interval_rate`) is at most ``REST_RATE``.

    The remainder g = f - A y - [B c] [u; 1] is taken from the pieces of the one right-hand side
    (:meth:`flexsat.dynamics.equations.Equations.parts`) where it is not structurally zero:

    * coordinate rows (A's are q' = nu): r~' - V = exp([phi]x) V - V, phi' - omega (Bortz), eta' - eta' = 0;
    * rate rows: M_f nu' = Q(y, u, t), so nu' - A_nu y - ... = M_f^-1 (Q - Q_lin) with Q_lin = G [y; u; 1]
      Q's linear part at rest; Q's modal rows -C eta' - K eta are linear in y with the linear part's
      own data, so Q - Q_lin is zero there (checked structurally here) and only M_f^-1's first six
      columns are applied to the six rigid rows;
    * effector rows: their rates at the full nu' = M_f^-1 Q minus their rows of the linear part.

    With an effector whose mass changes with its states (``Equations.varying_mass``: the turning arrays) M_f
    depends on y and the effector adds modal forces, so the rate rows' remainder is nu' (solved at the stage's
    mass matrix) minus the rate rows of [A B c], and dH/dt is taken along f directly (:func:`_momentum_rate`).
    """
    ns, ni = eq.n_states, eq.n_inputs
    ne = ns - eq.layout.reduced.stop
    x = ca.SX.sym("x", ns)
    v = ca.SX.sym("u", ni)
    tt = ca.SX.sym("t")
    qq = ca.SX.sym("q", 4)
    e2, g2 = ca.SX.sym("e2", ns, ns), ca.SX.sym("g2", ns, ni + 1)
    varying = eq.varying_mass
    # Q's rigid rows at rest [G_y G_u G_c]; with a varying mass matrix the rate rows of [A B c]
    lin6 = ca.SX.sym("lin6", 6 + eq.n if varying else 6, ns + ni + 1)
    lin_e = ca.SX.sym("lin_e", ne, ns + ni + 1)  # the effector rows of [A B c]
    rate_map = ca.SX.sym("P", 6, 6 + eq.n)  # d[p; h]/dt = P Q + (the terms without nu')
    w2, wg2 = ca.SX.sym("w2", 3, ns), ca.SX.sym("wg2", 3, ni + 1)  # the momentum rows of the half flow
    hlin = ca.SX.sym("hlin", 3, ns + ni + 1)  # dH/dt's linear part at rest [C_H D_H e_H]
    hx = ca.SX.sym("H", 3)
    hh = ca.SX.sym("h")
    data = [ca.SX.sym(f"d{i}", *shape) for i, shape in enumerate(eq.shapes)]
    va = ca.vertcat(v, 1.0)

    z0 = ca.SX.sym("z", ns)
    t_s = ca.SX.sym("ts")
    parts = eq.parts(ca, z0, v, t_s, qq, data)
    lay = eq.layout
    zva = ca.vertcat(z0, va)
    if varying:  # M_f(y) nu' = Q: the rate rows' remainder is nu' minus their linear part
        nu_g = parts.acceleration() - dense_product(ca, lin6, zva)
    else:
        _check_modal_rows_linear(ca, eq, parts.forces, z0, v, t_s, qq, data)
        nu_g = parts.forces[:6] - dense_product(ca, lin6, zva)  # M_f^-1's rigid columns: in the weights
    # the remainder's compact rows r (g = P r, :func:`_remainder_map`): the kinematic rows, the rigid forces' rows
    # before M_f^-1 (or, with a varying mass, the rate rows), the effector rows; the modal coordinate rows are zero
    rows = [parts.position_rate - z0[lay.velocity], parts.attitude_rate - z0[lay.body_rate], nu_g]
    if ne:
        rows.append(parts.effector_rates(parts.acceleration()) - dense_product(ca, lin_e, zva))
    hdot = _momentum_rate(ca, eq, parts, z0, qq, data, rate_map) - dense_product(ca, hlin, zva)
    remainder = ca.Function("g", [z0, v, t_s, qq, lin6, lin_e, rate_map, hlin, *data], [ca.vertcat(*rows, hdot)],
                           {"cse": True})

    # the substep as an MX graph calling SX functions: the remainder (common subexpressions shared) and
    # the products by the flow matrices (one SX graph unrolled every product: ~24k lines of C and 10-20 s of
    # compile); each product a call of flow_product, which the build writes as a vectorized column loop
    # (flexsat.dynamics.build.vectorized: 7x casadi's unrolled code)
    symbolic = qq, data  # the SX symbols, for the functions built below
    nr = _n_remainder(eq)
    x, hx, v, tt, qq = (ca.MX.sym(f"s{i}", *s.shape) for i, s in enumerate((x, hx, v, tt, qq)))
    e2, g2, lin6, lin_e, rate_map, w2, wg2, hlin = (ca.MX.sym(f"f{i}", *s.shape) for i, s in
                                                    enumerate((e2, g2, lin6, lin_e, rate_map, w2, wg2, hlin)))
    a1, a2, c1, c2, c3 = (ca.MX.sym(f"phi{i}", ns + 3, nr) for i in range(5))
    hh = ca.MX.sym("h")
    data = [ca.MX.sym(f"d{i}", *d.shape) for i, d in enumerate(data)]
    va = ca.vertcat(v, 1.0)

    def g(z, time):
        return remainder(z, v, time, qq, lin6, lin_e, rate_map, hlin, *data)

    # one substep of Krogstad's exponential Runge-Kutta (ETDRK4-B, stiff order 4 in the remainder): the linear
    # flow with the held input exact (E_h = E_h/2^2: two products by E_h/2 a substep), the remainder [r; dH/dt]
    # approximated along the trajectory and weighted by the phi-functions of [y; H]'s linear part applied to
    # the remainder's map (the n x (12 + effectors) matrices a1 .. c3 of :func:`_etd_weights`), so the substep
    # does not follow the highest kept mode; the inertial momentum H (in the frame of R_k) carried along as
    # three more states, H' = dH/dt, for the projection
    half = dense_product(ca, g2, va)
    half_h = dense_product(ca, wg2, va)
    ex2 = dense_product(ca, e2, x) + half  # exp(A h/2) x with the held input
    if varying:
        nxt, h_next = _lawson(ca, eq, g, x, hx, tt, hh, e2, w2, ex2, half, half_h)
    else:
        nxt, h_next = _krogstad(ca, ns, g, x, hx, tt, hh, e2, w2, ex2, half, half_h, (a1, a2, c1, c2, c3))
    flows = [e2, g2, lin6, lin_e, rate_map, w2, wg2, hlin, a1, a2, c1, c2, c3, hh]
    substep = ca.Function("substep", [x, hx, v, tt, qq, *flows, *data], [nxt, h_next])
    # past the count (data): the switch's default, the state passed through
    skip = ca.Function("skip", [x, hx, v, tt, qq, *flows, *data], [x, hx])
    maybe = ca.Function.conditional("maybe_substep", [substep], skip)
    qq, data = symbolic
    y = ca.MX.sym("y", ns)
    q = ca.MX.sym("q", 4)  # R_k as a scalar-last unit quaternion
    u = ca.MX.sym("u", ni)
    t0 = ca.MX.sym("t0")
    mx = [ca.MX.sym(f"p{i}", *shape) for i, shape in enumerate(_shapes(eq))]
    nf = len(flows)
    own = mx[N_PLANT:]  # the equations' data
    rot = _matrix(ca, q)
    z = ca.vertcat(ca.mtimes(rot.T, y[0:3]), y[3:])  # position in the frame of R_k
    momentum = ca.Function("momentum", [z0, qq, *data], [eq.local_momentum(ca, z0, qq, data)],
                           {"cse": True})
    target = momentum(z, q, *own)

    def substeps(name, flow, count):
        """The interval's substeps with the flows ``flow`` and the count ``count`` (data): ``capacity``
        calls of one function, those past the count skipped (a switch, so one library serves every count
        up to its capacity: a campaign's dispersed models and rates compile once)."""
        zs, hs, ts = ca.MX.sym("z", ns), ca.MX.sym("H", 3), ca.MX.sym("tk")
        za, ha = zs, hs
        for j in range(capacity):  # calls of one substep function: the code does not grow with them
            za, ha = maybe(float(j) >= count, za, ha, u, ts + j * flow[nf - 1], q, *flow, *own)
        return ca.Function(name, [zs, hs, ts, u, q, *mx], [za, ha])

    # two sets of substeps (p0-p9 the run's, p10-p15 the rest set's, :func:`plant_parameters`): an interval
    # whose rate estimate (interval_rate: |omega| + the modal motion's share, weights p17) is at most p16 takes
    # the rest set, the others the run's (a switch)
    rest_flow = list(mx[:nf])
    for i, j in enumerate(REST_FLOWS):
        rest_flow[j] = mx[nf + 1 + i]
    fast = substeps("substeps", mx[:nf], mx[nf])
    rest = substeps("substeps_rest", rest_flow, mx[nf + 1 + len(REST_FLOWS)])
    by_rate = ca.Function.conditional("substeps_by_rate", [fast], rest)
    estimate = _rate_estimate(ca, eq)(z, mx[N_PLANT - 1])  # weights: modal_rate_weights
    at_rest = estimate <= mx[N_PLANT - 2]
    z, target = by_rate(at_rest, z, target, t0, u, q, *mx)
    z = _project(ca, eq)(z, q, target, *own)
    q_next = _compose(ca, q, z[3:6])  # R_k+1 = R_k exp([phi]x), renormalised
    z = ca.vertcat(ca.mtimes(rot, z[0:3]), ca.MX.zeros(3), z[6:])  # phi restarts at zero
    return ca.Function("flexsat_step", [y, q, u, t0, *mx], [z, q_next])


def _krogstad(ca, ns, g, x, hx, tt, hh, e2, w2, ex2, half, half_h, weights):
    """One substep of Krogstad's ETDRK4-B on [y; H] (:func:`_function`): ``g`` the compact remainder [r; dH/dt],
    ``weights`` (h/2) phi_1(A h/2) P, h phi_2(A h/2) P, h phi_1(A h) P, h phi_2(A h) P, h phi_3(A h) P
    (:func:`_etd_weights`), ``ex2`` = exp(A h/2) x with the held input (``half``, ``half_h``: the held input's
    flow over h/2)."""
    a1, a2, c1, c2, c3 = weights
    ex1 = dense_product(ca, e2, ex2) + half  # exp(A h) x
    lin2 = ca.vertcat(ex2, hx + dense_product(ca, w2, x) + half_h)  # [y; H] along the linear flow
    lin1 = ca.vertcat(ex1, lin2[ns:] + dense_product(ca, w2, ex2) + half_h)
    r0 = g(x, tt)
    ya = lin2 + dense_product(ca, a1, r0)
    ra = g(ya[:ns], tt + 0.5 * hh)
    yb = ya + dense_product(ca, a2, ra - r0)
    rb = g(yb[:ns], tt + 0.5 * hh)
    base = lin1 + dense_product(ca, c1, r0)
    yc = base + dense_product(ca, c2, 2.0 * (rb - r0))
    rc = g(yc[:ns], tt + hh)
    out = base + dense_product(ca, c2, 2.0 * (ra + rb) - 3.0 * r0 - rc) \
        + dense_product(ca, c3, 4.0 * (r0 + rc - ra - rb))
    return out[:ns], out[ns:]


def _lawson(ca, eq: Equations, g, x, hx, tt, hh, e2, w2, ex2, half, half_h):
    """One substep of Lawson's RK4 on [y; H], for a varying mass matrix (the turning arrays): their remainder holds
    the mass matrix's change with the angle turned, a term linear in the modal state at the modal frequencies, which
    the rotating frame takes better (the sun-tracking slew of test_one_definition_rk4t, peak modal error against
    DOP853: Lawson 8.5e-8, Krogstad 2.7e-7). The compact remainder's rows are spread to the state's (P = I but on
    the modal coordinates, :func:`_remainder_map`); five products by E_h/2 a substep (E_h = E_h/2^2)."""
    lay, ns = eq.layout, eq.n_states

    def full(z, time):
        r = g(z, time)
        nu = lay.nu.stop - lay.nu.start
        rows = ca.vertcat(r[:6], ca.MX.zeros(eq.n), r[6: 6 + nu], r[6 + nu: 6 + nu + ns - lay.reduced.stop])
        return rows, r[r.shape[0] - 3:]

    k1, d1 = full(x, tt)
    ek1 = dense_product(ca, e2, k1)
    k2, d2 = full(ex2 + 0.5 * hh * ek1, tt + 0.5 * hh)
    k3, d3 = full(ex2 + 0.5 * hh * k2, tt + 0.5 * hh)
    ex1 = dense_product(ca, e2, ex2) + half  # exp(A h) x
    k4, d4 = full(ex1 + hh * dense_product(ca, e2, k3), tt + hh)
    inner = (hh / 6.0) * (ek1 + 2.0 * (k2 + k3))
    nxt = ex1 + dense_product(ca, e2, inner) + (hh / 6.0) * k4
    h_ex1 = hx + dense_product(ca, w2, x + ex2) + 2.0 * half_h  # the flow's momentum rows, twice
    h_inner = (hh / 6.0) * (dense_product(ca, w2, k1) + d1 + 2.0 * (d2 + d3))
    return nxt, h_ex1 + dense_product(ca, w2, inner) + h_inner + (hh / 6.0) * d4


def _rate_estimate(ca, eq: Equations):
    """The interval's rate estimate (:func:`rate_estimate_components`) as an SX Function of (z, weights)."""
    lay = eq.layout
    z, w = ca.SX.sym("z", eq.n_states), ca.SX.sym("w", 2 * eq.n)
    parts = [[z[i] for i in range(s.start, s.stop)] for s in (lay.body_rate, lay.modal, lay.modal_rate)]
    out = rate_estimate_components(*parts, [w[i] for i in range(2 * eq.n)], casadi_ops(ca))
    return ca.Function("rate_estimate", [z, w], [out])


def _momentum_rate(ca, eq: Equations, parts, z, q, data, rate_map):
    """dH/dt (in the frame of R_k) = (dH/dy) f by the chain rule on
    :meth:`~flexsat.dynamics.equations.Equations.local_momentum`, H = exp([phi]x) K with
    K = h_b + rho x p_b the momentum about the origin in body axes, rho = exp(-[phi]x) r~:
    d/dt exp([phi]x) = exp([phi]x) [omega x] (Bortz's equation) and r~' = exp([phi]x) V give

        dH/dt = exp([phi]x) (K' + omega x K),  K' = h_b' + (V - omega x rho) x p_b + rho x p_b',

    with [p_b; h_b]' = P Q (P = D M_f^-1, :func:`_momenta_rate_map`, so that M_f^-1 is never applied in
    full) plus the effectors' own rates at nu' = 0; with a varying mass matrix (``Equations.varying_mass``)
    [p_b; h_b]' = (d[p_b; h_b]/dy) f (``rate_map`` unused)."""
    from ..common.rotations import cross

    lay = eq.layout
    ops = casadi_ops(ca)
    phi = [z[3 + i] for i in range(3)]
    pm = parts.momenta
    if eq.varying_mass:  # d[p; h]/dt along f: the momenta's rate is not P Q with a constant P
        acc = parts.acceleration()
        rates = ca.vertcat(parts.position_rate, parts.attitude_rate, parts.modal_rate, acc, parts.effector_rates(acc))
        dpm = ca.jtimes(pm, z, rates)
    else:
        dpm = dense_product(ca, rate_map, parts.forces)
    if lay.size > lay.reduced.stop and not eq.varying_mass:  # the effectors' states' own rates (nu' = 0)
        acc0 = ca.SX.zeros(6 + eq.n)
        direction = ca.vertcat(ca.SX.zeros(lay.reduced.stop), parts.effector_rates(acc0))
        dpm = dpm + ca.jtimes(pm, z, direction)
    w = [z[lay.body_rate][i] for i in range(3)]
    vel = [z[lay.velocity][i] for i in range(3)]
    p, h = [pm[i] for i in range(3)], [pm[3 + i] for i in range(3)]
    dp, dh = [dpm[i] for i in range(3)], [dpm[3 + i] for i in range(3)]
    rho = rodrigues_components([-a for a in phi], [z[i] for i in range(3)], ops)
    wr = cross(w, rho)
    rho_dot = [vel[i] - wr[i] for i in range(3)]
    rp, rdp, rdotp = cross(rho, p), cross(rho, dp), cross(rho_dot, p)
    k = [h[i] + rp[i] for i in range(3)]
    wk = cross(w, k)
    body = [dh[i] + rdotp[i] + rdp[i] + wk[i] for i in range(3)]
    return ca.vertcat(*rodrigues_components(phi, body, ops))


def _momentum_rate_linear(eq: Equations, rate_map: np.ndarray) -> np.ndarray:
    """[C_H D_H e_H]: dH/dt (:func:`_momentum_rate`) ~ C_H y + D_H u + e_H at rest, the time-varying
    effectors left out and the others with their ``linear_data`` (as :meth:`Equations.linear_part`),
    C_H on the effectors' states only, shape (3, n_states + n_inputs + 1)."""
    import casadi as ca

    def build():
        y, u, t, q, data = eq.symbols(ca)
        steady = [e for e in eq.effectors if not e.time_varying]
        pmap = ca.SX.sym("P", 6, 6 + eq.n)
        hd = _momentum_rate(ca, eq, eq.parts(ca, y, u, t, q, data, steady), y, q, data, pmap)
        at = ca.vertcat(y, u, q, t)
        rest = ca.vertcat(ca.DM.zeros(eq.n_states + eq.n_inputs), ca.DM([0, 0, 0, 1]), 0.0)
        outs = [ca.substitute(expr, at, rest) for expr in (ca.jacobian(hd, y), ca.jacobian(hd, u), hd)]
        return ca.Function("hlin", [pmap, *data], outs)

    cy, cu, ce = evaluate(eq.shared("hlin", build), rate_map, *eq.rest_data())
    # on the reduced model's states dH/dt is only the rotation of the forces (zero in free motion): left to
    # the remainder, so a constant torque split as an effector (c) or as an input (u) steps alike
    cy[:, : eq.layout.reduced.stop] = 0.0
    return np.column_stack([cy, cu, ce])


def _momenta_rate_map(eq: Equations) -> np.ndarray:
    """P = D M_f^-1, D the constant map from nu' to d[p; h]/dt (the body momenta are linear in nu and in
    the effectors' states, whose rates are affine in nu'; checked), shape (6, 6 + N)."""
    import casadi as ca

    def build():
        y, u, t, q, data = eq.symbols(ca)
        acc = ca.SX.sym("acc", 6 + eq.n)
        parts = eq.parts(ca, y, u, t, q, data)
        direction = ca.vertcat(ca.SX.zeros(eq.layout.nu.start), acc, parts.effector_rates(acc))
        d = ca.jacobian(ca.jtimes(eq.body_momenta(ca, y, q, data), y, direction), acc)
        if ca.depends_on(d, ca.vertcat(y, u, t, q)):
            raise ValueError("the body momenta's rate is not linear in nu' with constant coefficients: an effector's "
                             "momentum or rates do not fit the stepper's projection")
        return ca.Function("D", data, [d])

    return evaluate(eq.shared("D", build), *eq.data)[0] @ np.asarray(eq.data[1])  # data[1] is M_f^-1


def _shapes(eq: Equations) -> list[tuple[int, int]]:
    """The shapes of :func:`plant_parameters`' arrays."""
    ns, ni = eq.n_states, eq.n_inputs
    ne = ns - eq.layout.reduced.stop
    rows6 = 6 + eq.n if eq.varying_mass else 6  # lin6: Q's rigid rows, or the rate rows of [A B c]
    nr = _n_remainder(eq)
    run = [(ns, ns), (ns, ni + 1), (rows6, ns + ni + 1), (ne, ns + ni + 1), (6, 6 + eq.n), (3, ns), (3, ni + 1),
           (3, ns + ni + 1), *[(ns + 3, nr)] * 5, (1, 1), (1, 1)]
    return [*run, *(run[i] for i in REST_FLOWS), (1, 1), (1, 1), (2 * eq.n, 1), *eq.shapes]


def _check_modal_rows_linear(ca, eq: Equations, forces, z, v, t, q, data) -> None:
    """The modal rows of the generalized forces are affine in (y, u) and free of the time, the attitude
    and the effectors' data (so equal to their linear part at rest): the remainder drops them."""
    modal = forces[6:]
    jac = ca.jacobian(modal, ca.vertcat(z, v))
    second = ca.jacobian(ca.vec(jac), ca.vertcat(z, v))
    extra = ca.vertcat(t, q, *[ca.vec(d) for d in data[4:]])
    if second.nnz() or (modal.numel() and ca.depends_on(modal, extra)):
        raise ValueError("the modal rows of the generalized forces are not linear at rest: an effector adds a "
                         "modal force (the stepper's remainder assumes -C eta' - K eta)")


def _project(ca, eq: Equations):
    """The momentum projection (Hairer, Lubich & Wanner, Geometric Numerical Integration, IV.4): after the
    substeps, the body rate omega is corrected by one Newton step so that the inertial angular momentum
    (in the frame of R_k, :meth:`flexsat.dynamics.equations.Equations.local_momentum`) equals the target
    H carried along the substeps as three more states, H' = dH/dt (:func:`_momentum_rate`), by the same
    exponential RK4 (its linear part at rest exact with the flow: a held torque, a linear effector state such
    as the sinusoid's phase). In free motion dH/dt is zero, so H is kept to rounding; when forced the
    target has the method's order, so the order stays. H is affine in omega, so the Newton step is exact."""
    ns = eq.n_states
    z = ca.SX.sym("z", ns)
    q = ca.SX.sym("q", 4)
    target = ca.SX.sym("H", 3)
    data = [ca.SX.sym(f"d{i}", *shape) for i, shape in enumerate(eq.shapes)]
    hloc = eq.local_momentum(ca, z, q, data)
    w = eq.layout.body_rate
    jac = ca.jacobian(hloc, z[w])
    delta = ca.solve(jac, target - hloc)
    out = ca.vertcat(z[: w.start], z[w] + delta, z[w.stop :])
    return ca.Function("project", [z, q, target, *data], [out], {"cse": True})


def _matrix(ca, q):
    """The rotation matrix of a scalar-last unit quaternion (:func:`flexsat.common.rotations.matrix_rows`)."""
    return ca.vertcat(*[ca.horzcat(*row) for row in matrix_rows([q[i] for i in range(4)])])


def _compose(ca, q, phi):
    """q * exp(phi), normalised (:func:`flexsat.common.rotations.hamilton` of ``exp_components``)."""
    ops = casadi_ops(ca)
    out = ca.vertcat(*hamilton([q[i] for i in range(4)], exp_components([phi[i] for i in range(3)], ops)))
    return out / ca.norm_2(out)


def plant_parameters(eq: Equations, dt: float, substeps: int) -> list[np.ndarray]:
    """The data of the step function (:func:`_plant_parameters`), read from the artefact cache
    (:func:`flexsat.common.cache.memoized`) when a run of the same model, effectors, interval and substeps
    computed them already (they take casadi's linear part and expm: ~0.2 s a run).

    Parameters
    ----------
    eq : Equations
    dt : float
        Control interval, s.
    substeps : int
    """
    from ..common.cache import memoized

    linear = [np.atleast_2d(np.asarray(d, dtype=float)) for e in eq.effectors for d in e.linear_data()]
    inputs = (eq.tag, [type(e).__qualname__ for e in eq.effectors], list(eq.data), linear, float(dt), int(substeps))
    files = tuple(str(f) for f in generating_files(eq.effectors))
    out = memoized("plant_parameters", inputs,
                   lambda: {f"p{i}": a for i, a in enumerate(_plant_parameters(eq, dt, substeps)[:N_PLANT])},
                   files, ("casadi", "scipy"))
    return [np.asarray(out[f"p{i}"]) for i in range(N_PLANT)] + list(eq.data)


def _half_flow(a: np.ndarray, b: np.ndarray, hlin: np.ndarray, tau: float) -> np.ndarray:
    """The exact flow over ``tau`` (s) of [y; H] under [A B c] and dH/dt's linear part, with the held input
    as states: [[E, G], [0, I]] = expm([[A_aug, B_aug], [0, 0]] tau) (:func:`zoh_matrices`), shape
    (n + 3 + m, n + 3 + m)."""
    ns = a.shape[0]
    a_aug = np.block([[a, np.zeros((ns, 3))], [hlin[:, :ns], np.zeros((3, 3))]])
    b_aug = np.vstack([b, hlin[:, ns:]])
    e, g = zoh_matrices(a_aug, b_aug, tau)  # [y; H], H' = C_H y + [D_H e_H] [u; 1] + ...
    m = b_aug.shape[1]
    return np.block([[e, g], [np.zeros((m, e.shape[1])), np.eye(m)]])


def _n_remainder(eq: Equations) -> int:
    """The remainder's compact rows [r; dH/dt] (:func:`_remainder_map`): 6 kinematic, 6 rigid forces (6 + N rate
    rows with a varying mass matrix), the effectors' and 3 of the momentum's."""
    ne = eq.n_states - eq.layout.reduced.stop
    return 6 + (6 + eq.n if eq.varying_mass else 6) + ne + 3


def _remainder_map(eq: Equations) -> np.ndarray:
    """P with [g; dH/dt] = P [r; dH/dt], r the remainder's compact rows (:func:`_function`): the kinematic rows
    (position, attitude) as they are, M_f^-1's six rigid columns on the rigid forces' remainder (the rate rows
    themselves with a varying mass matrix), the effector rows and dH/dt as they are, shape
    (n_states + 3, :func:`_n_remainder`)."""
    lay, ns = eq.layout, eq.n_states
    out = np.zeros((ns + 3, _n_remainder(eq)))
    kin = lay.attitude.stop  # the kinematic rows (position, attitude), first
    out[:kin, :kin] = np.eye(kin)
    if eq.varying_mass:
        rates = lay.nu.stop - lay.nu.start
        out[lay.nu, kin: kin + rates] = np.eye(rates)
    else:
        rates = lay.body_rate.stop - lay.velocity.start  # the six rigid columns of data[1], M_f^-1
        out[lay.nu, kin: kin + rates] = np.asarray(eq.data[1], dtype=float)[:, :rates]
    col = kin + rates
    rest = ns - lay.reduced.stop + 3  # the effector rows, then dH/dt
    out[lay.reduced.stop:, col: col + rest] = np.eye(rest)
    return out


def _etd_weights(a_aug: np.ndarray, remainder_map: np.ndarray, h: float) -> list[np.ndarray]:
    """The weights of Krogstad's scheme (:func:`_function`) on the remainder's compact rows: (h/2) phi_1(A h/2) P,
    h phi_2(A h/2) P, h phi_1(A h) P, h phi_2(A h) P, h phi_3(A h) P, with A = ``a_aug`` the linear part of
    [y; H] and P = ``remainder_map`` (:func:`_remainder_map`); phi_k(X) P from one exponential each of
    [[X, P, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0] (its first block row: e^X, phi_1(X) P, phi_2(X) P, phi_3(X) P;
    Al-Mohy & Higham 2011, Sec. 2), h in s."""
    from scipy.linalg import expm

    rows, m = remainder_map.shape
    out = []
    for tau, orders in ((0.5 * h, (1, 2)), (h, (1, 2, 3))):
        big = np.zeros((rows + 3 * m, rows + 3 * m))
        big[:rows, :rows] = a_aug * tau
        big[:rows, rows: rows + m] = remainder_map
        big[rows: rows + m, rows + m: rows + 2 * m] = np.eye(m)
        big[rows + m: rows + 2 * m, rows + 2 * m:] = np.eye(m)
        top = expm(big)[:rows]
        scale = {1: tau, 2: h, 3: h}  # (h/2) phi_1(A h/2); h phi_2(A h/2); h phi_k(A h)
        out += [np.ascontiguousarray(scale[k] * top[:, rows + (k - 1) * m: rows + k * m]) for k in orders]
    return out


def _flows(full: np.ndarray, ns: int, h: float, a_aug: np.ndarray, remainder_map: np.ndarray) -> list:
    """E_h/2, G_h/2, W_h/2, WG_h/2 from the half-substep flow ``full`` (:func:`_half_flow`), the weights of
    :func:`_etd_weights` and h (s)."""
    n = ns + 3
    e2, g2 = full[:n, :n], full[:n, n:]
    return [np.ascontiguousarray(x) for x in (e2[:ns, :ns], g2[:ns], e2[ns:, :ns], g2[ns:])] + \
        _etd_weights(a_aug, remainder_map, h) + [np.array([[h]])]


def _plant_parameters(eq: Equations, dt: float, substeps: int) -> list[np.ndarray]:
    """The data of the step function: E_h/2, G_h/2 (the exact half-substep flow of the linear part
    A y + [B c] [u; 1], :meth:`flexsat.dynamics.equations.Equations.linear_part`), the generalized forces'
    rigid rows at rest [G_y G_u G_c] (6 rows, :meth:`~flexsat.dynamics.equations.Equations.forces_linear_part`),
    the effector rows of [A B c], the momenta's rate map P (:func:`_momenta_rate_map`), the momentum rows
    of the half flow of [y; H] (W_h/2, WG_h/2) and dH/dt's linear part [C_H D_H e_H]
    (:func:`_momentum_rate_linear`), h = dt / substeps (s), the substep count; then the rest set (E_h/2,
    G_h/2, W_h/2, WG_h/2, h and the count of :func:`rest_substeps`), the rate estimate at or below which an
    interval takes it, rad/s (``REST_RATE``; -1 when the rest set is the run's) and the estimate's weights
    (:func:`modal_rate_weights`, (2 N, 1)); then the equations' data.

    Parameters
    ----------
    eq : Equations
    dt : float
        Control interval, s.
    substeps : int
    """
    a, b, c = eq.linear_part()
    b = np.column_stack([b, c])
    nd = eq.layout.nu.start
    kinematic = np.zeros((nd, a.shape[1]))
    kinematic[:, eq.layout.nu] = np.eye(nd)
    if not (np.array_equal(a[:nd], kinematic) and not b[:nd].any()):  # _function relies on it
        raise ValueError("the linear part's coordinate rows are not q' = nu: an effector adds a force to a "
                         "coordinate rate")
    ab = np.column_stack([a, b])
    if eq.varying_mass:  # the rate rows of [A B c] (_function); dH/dt along f, no rate map
        lin6, rate_map = ab[eq.layout.nu], np.zeros((6, 6 + eq.n))
    else:
        gy, gu, gc = eq.forces_linear_part()
        lin6 = np.column_stack([gy[:6], gu[:6], gc[:6]])
        rate_map = _momenta_rate_map(eq)
    lin_e = ab[eq.layout.reduced.stop :]
    hlin = _momentum_rate_linear(eq, rate_map)
    ns = a.shape[0]
    a_aug = np.block([[a, np.zeros((ns, 3))], [hlin[:, :ns], np.zeros((3, 3))]])
    pmap = _remainder_map(eq)
    full = _half_flow(a, b, hlin, 0.5 * dt / substeps)
    e2, g2, w2, wg2, *weights_h, h = flow = _flows(full, ns, dt / substeps, a_aug, pmap)
    fewest = rest_substeps(eq.model, dt, forcing_frequency(eq.effectors))
    rest, rho = flow, -1.0
    if fewest < substeps and not eq.varying_mass:  # the rest set's rate estimate does not see a varying mass
        k, r = divmod(substeps, fewest)  # e^{A k tau} = (e^{A tau})^k: the rest set's flow without a second expm
        longer = np.linalg.matrix_power(full, k) if r == 0 else _half_flow(a, b, hlin, 0.5 * dt / fewest)
        rest, rho = _flows(longer, ns, dt / fewest, a_aug, pmap), REST_RATE
    weights = modal_rate_weights(eq.model).reshape(-1, 1)
    return [e2, g2, lin6, lin_e, rate_map, w2, wg2, hlin, *weights_h, h, np.array([[float(substeps)]]),
            *rest, np.array([[float(min(fewest, substeps))]]), np.array([[rho]]), weights, *eq.data]


def _host(effectors=()) -> str:
    """This machine and this code, for the cache name: -march=native builds must not be shared across
    CPUs (a home folder shared by a cluster's nodes), and a library generated by another version of
    the equations (the modules that build them, :func:`generating_files`) or of casadi must never be loaded."""
    node = "".join(c if c.isalnum() else "-" for c in platform.node())[:40] or "host"
    return f"{node}_{_code_tag(effectors)}"


#: The layers whose code generates the compiled functions: every module of these folders (below flexsat/) and of
#: the controllers package (``flexsat.controllers``), whatever it imports from where (a stage's formulas live in
#: the filters, sensors, estimator, actuators, feed-forward ... modules: a fixed list of files missed the ones a
#: stage reached only through them, and a library generated by older code was loaded). Not the application, CLI,
#: structure or viewer layers: editing those never recompiles. Each effector's own module is added by
#: :func:`generating_files` (a third-party effector lives outside these folders).
GENERATING = ("common", "dynamics", "hardware", "model", "sim")


def generating_files(effectors=()) -> list[Path]:
    """The source files the compiled code of a plant with ``effectors`` (and of any closed loop over it) is
    generated from: every ``.py`` file of :data:`GENERATING` and of ``flexsat.controllers``, sorted, then each
    effector's module not among them."""
    return list(_generating_files(tuple(type(e) for e in effectors)))


@functools.lru_cache(maxsize=64)
def _generating_files(types: tuple[type, ...]) -> tuple[Path, ...]:
    """:func:`generating_files` per tuple of effector classes (memoised: listing the folders once a process)."""
    import importlib.util
    import inspect

    here = Path(__file__).resolve().parent.parent
    controllers = Path(importlib.util.find_spec("flexsat.controllers").origin).resolve().parent
    files = sorted(f for folder in [here / name for name in GENERATING] + [controllers]
                   for f in folder.rglob("*.py"))
    for kind in types:
        path = Path(inspect.getfile(kind)).resolve()
        if path not in files:
            files.append(path)
    return tuple(files)


def _code_tag(effectors=()) -> str:
    """A digest of casadi's version and of the files that generate the compiled functions (memoised per
    process and set of files, as :func:`flexsat.common.cache.code_tag`: hashing them took ~1.5 ms a run)."""
    return _files_tag(tuple(str(p) for p in generating_files(effectors)))


@functools.lru_cache(maxsize=64)
def _files_tag(files: tuple[str, ...]) -> str:
    import hashlib

    from ..common.cache import installed_version as version  # no importlib.metadata (~50 ms) on a warm run

    digest = hashlib.sha256(version("casadi").encode())
    for path in files:
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()[:12]


def _compiler() -> str | None:
    """The C compiler: ``$CC`` (default ``cc``), else gcc, else clang on ``$PATH``, or None; looked up once per
    process and ($CC, $PATH) (a campaign run searched the path eight times)."""
    return _find_compiler(os.environ.get("CC", "cc"), os.environ.get("PATH"))


@functools.lru_cache(maxsize=8)
def _find_compiler(cc: str, path: str | None) -> str | None:
    return shutil.which(cc, path=path) or shutil.which("gcc", path=path) or shutil.which("clang", path=path)


class IntervalStepper:
    """y(t_k + dt) from y(t_k) with the input held, Krogstad's exponential RK4 over equal substeps, the angular
    momentum projected (the module docstring).

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    expected_steps : int
        How many intervals the run takes (decides whether compiling pays).
    compile : {"auto", "always", "never"}
        "auto": compile when a compiler exists and the interpreted run would exceed 1 s, or the
        library is cached already.
    effectors : sequence of Effector
        The plant's effectors (:mod:`flexsat.dynamics.effector`): reaction wheels append their speeds to
        the state and their motor torques to the input; disturbances act inside the substeps.
    rate : float, optional
        A bound on the run's body rate, rad/s (:func:`rate_bound`): fewer substeps (:func:`substeps_for`).
    substeps : int, optional
        The substeps over ``dt`` (default :func:`substeps_for`): a piece of a split control interval (a
        transport delay's fraction, :class:`flexsat.sim.plants.NonlinearPlant`) takes the whole interval's.
    frequency : float, optional
        The remainder's frequency with ``rate``, rad/s (:func:`remainder_frequency`; default omega_max).
    """

    def __init__(self, model: ReducedModel, dt: float, expected_steps: int = 0, compile: str = "auto",
                 effectors=(), rate: float | None = None, substeps: int | None = None,
                 frequency: float | None = None) -> None:
        import casadi as ca

        eq = Equations(model, effectors)
        self.equations, self.layout = eq, eq.layout
        self.n_states = ns = eq.n_states
        self.substeps = substeps_for(model, dt, rate, frequency, forcing_frequency(eq.effectors)) \
            if substeps is None else int(substeps)
        # the model enters as data, so one compiled function serves every model of this size
        params = plant_parameters(eq, dt, self.substeps)
        self._params = [np.asfortranarray(m, dtype=float).ravel(order="F") for m in params]
        tag = f"_{eq.tag}" if eq.tag else ""
        capacity = capacity_for(self.substeps)
        library = cache_dir() / f"step_v6_{_host(eq.effectors)}{tag}_n{ns}_m{model.n_modes}_c{capacity}.so"
        interpreted = expected_steps * self.substeps * VM_SECONDS_PER_SUBSTEP * max(model.n_modes, 1)
        cached = compile != "never" and verified(library)  # whole (its SHA-256), else removed
        want = compile == "always" or (compile == "auto" and (cached or interpreted > COMPILE_ABOVE_S))
        function = None
        if want and cached:  # load it, no graph to build
            self.compiled = True
        else:
            function = _function(ca, eq, capacity)
            compiler = _compiler() if want else None
            try:
                self.compiled = bool(compiler and compile_function(ca, function, library, compiler))
            except OSError as exc:  # a cache that cannot be used (read-only, full): a note, the interpreted step
                unusable(library.parent, exc)
                self.compiled = False
        if self.compiled:
            try:
                self.function = ca.external("flexsat_step", str(library))
            except RuntimeError as exc:  # a library that passed its digest and does not load
                discard(library, f"it does not load: {(str(exc).strip().splitlines() or [''])[-1]}")
                self.compiled = False
        if not self.compiled:
            self.function = function if function is not None else _function(ca, eq, capacity)
        self._y = np.zeros(self.n_states)
        self._q = np.zeros(4)
        self._u = np.zeros(eq.n_inputs)
        self._t = np.zeros(1)
        self._out = np.zeros(self.n_states)
        self._q_out = np.zeros(4)
        self._buffer, self._trigger = self.function.buffer()
        for i, arr in enumerate([self._y, self._q, self._u, self._t, *self._params]):
            self._buffer.set_arg(i, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._out))
        self._buffer.set_res(1, memoryview(self._q_out))

    def step(self, y: np.ndarray, quaternion: np.ndarray, u: np.ndarray,
             t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """One control interval from t_k = ``t``.

        Parameters
        ----------
        y : ndarray, shape (n_states,)
            State at t_k (phi = 0), in the layout ``self.layout``.
        quaternion : ndarray, shape (4,)
            R_k, scalar-last.
        u : ndarray, shape (6 + effector inputs,)
            [T (N m), F (N)], body axes, held (then the effectors' inputs, e.g. motor torques, N m).
        t : float
            t_k, s (the time-varying effectors' clock).

        Returns
        -------
        y : ndarray, shape (n_states,)
            At t_k + dt, phi = 0 again (new arrays).
        quaternion : ndarray, shape (4,)
            R_k+1 = R_k exp([phi]x), unit.
        """
        self._y[:] = y
        self._q[:] = quaternion
        self._u[:] = u
        self._t[0] = t
        self._trigger()
        return self._out.copy(), self._q_out.copy()
