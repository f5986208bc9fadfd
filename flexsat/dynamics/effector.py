"""Effectors: what a piece of hardware or an environment adds to the equations of motion.

Modelled on Basilisk's ``stateEffector`` (mass properties, momentum and energy contributions,
derivatives): an effector adds, to the reduced model's equations of
:mod:`flexsat.dynamics.equations`,

* its own states (``state_names``, appended to the state after [r_o, phi, eta, V, omega, eta'], in
  the order of the plant's effector list; ``blocks`` names their consecutive blocks, by default one,
  ``block``) and inputs (``input_names``, appended to u = [T, F]);
* a constant contribution to the mass matrix of the accelerations (``mass``, numeric: the free-wheel
  M - J A A^T is the wheels' -J A A^T on the omega block);
* a contribution to the mass matrix that depends on its states (``mass_change``, symbolic: the turning arrays'
  M(beta) - M(beta_0); zero on the modal block) and the generalized forces of its changing mass
  (``velocity_forces``: -dM/dt nu's share, on every row [F, T, modal]); with one, nu' solves the state's
  mass matrix, and every effector's Terms carry the whole spacecraft's inertia change about its centre of
  mass (``inertia_change``: what the gravity gradient adds to its inertia);
* body momentum (``momentum``: added to p and h in the gyroscopic terms and the inertial momentum),
  kinetic energy (``energy``), generalized forces (``force``: a body force and torque on the hub)
  and its states' derivatives (``rates``, given the accelerations nu');

all but ``mass`` as casadi SX expressions of a :class:`Terms` (the state, the input, the time and the
attitude R = R_k exp([phi]x) inside the integrator). The effector's numbers enter as data
(``data``), so one compiled function serves every effector of the same sizes (``tag``).

An effector that depends on the time or the attitude (``time_varying``) stays out of the linear part
of the exponential-split stepper; the others' linearization at rest (with ``linear_data``) is part of it.

An effector also declares where a run's settings switch it on (class attributes, read by the scenario
and the run by walking the registry :func:`flexsat.hardware.effectors.registered`):

* ``section``: the scenario section its keys are in (e.g. "disturbances");
* ``Settings``: a frozen dataclass of :func:`flexsat.common.params.param` fields (unit, doc, range), its
  own keys of that section; or None when it reads keys of the section's own dataclass, listed in ``keys``;
* :meth:`Effector.from_settings`: the effector a run's settings ask for, or None while it is off;
* ``inactive``: rules ``(keys, why(sections))`` as the ``inactive`` rules of :data:`flexsat.sim.rules.RULES`,
  the keys of its section it makes ineffective (a file giving one while ``why`` returns a reason is refused);
* ``drivers``: the keys whose size drives the state (named when an integration fails);
* :meth:`Effector.example`: a typical instance, on which a test checks every registered effector.

Whether its force is constant over an interval (the compiled linear loop holds it with the input) is
derived from its symbolic ``force``, never declared (:class:`flexsat.dynamics.equations.Forces`): a
force that depends on nothing but the effector's data is constant; any other keeps the run off the compiled linear loop.

An effector whose force oscillates at a frequency of its own (the wheels' imbalance at the wheel speed) declares a
bound on it (``forcing_frequency``, rad/s): the exp-rk4 stepper's substeps resolve it as they resolve the highest
mode (:func:`forcing_frequency` of the plant's effectors, :func:`flexsat.dynamics.stepper.substeps_for`).

The registry of the effectors by name is :data:`flexsat.hardware.effectors.EFFECTORS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Effector", "Terms", "reference_to_body", "forcing_frequency"]


@dataclass
class Terms:
    """The symbols an effector's expressions are written in (casadi SX), inside one evaluation of f.

    Attributes
    ----------
    ca : module
        casadi.
    ops : namespace
        The scalar operations of the generic formulas (:func:`flexsat.dynamics.equations.casadi_ops`).
    t : SX
        Time, s.
    velocity, body_rate : SX, shape (3,)
        V (m/s) and omega (rad/s), body axes.
    modal, modal_rate : SX, shape (N,)
        eta, eta'.
    x, u : SX
        The effector's own states and inputs.
    p : list of SX
        The effector's data, shaped as ``Effector.data()``.
    to_body : callable
        ``to_body(v)``: R^T v, a reference-frame 3-vector (sequence of scalars) in body axes (a 3-tuple),
        R = R_k exp([phi]x) the attitude now.
    inertia_change : SX, shape (3, 3), or None
        The change of the whole spacecraft's inertia about its centre of mass that the effectors' state-dependent
        mass makes (``Effector.mass_change``; kg m^2), None when no effector changes the mass.
    """

    ca: object
    ops: object
    t: object
    velocity: object
    body_rate: object
    modal: object
    modal_rate: object
    x: object
    u: object
    p: list
    to_body: object
    inertia_change: object = None


class Effector:
    """The base class: an effector that adds nothing (see the module docstring for the contract).

    A subclass overrides what it contributes; every method's default is "nothing".
    """

    #: Its registry name (:data:`flexsat.hardware.effectors.EFFECTORS`).
    name = "effector"
    #: The name of its block of states in :class:`flexsat.dynamics.layout.StateLayout` (e.g. "wheel_speed").
    block = "effector"
    #: True when its terms depend on the time or the attitude (then not in the stepper's linear part).
    time_varying = False
    #: The scenario section its keys are in (None: no settings, e.g. an effector built by hand).
    section: str | None = None
    #: Its own keys of ``section``: a frozen dataclass of ``param`` fields (None: it reads ``keys`` of the
    #: section's own dataclass).
    Settings: type | None = None
    #: The keys of ``section`` it reads (with ``Settings``: its fields, :meth:`settings_keys`).
    keys: tuple[str, ...] = ()
    #: The keys of ``section`` it makes ineffective: ``(keys, why(sections) -> reason or None)``; ``sections``
    #: maps each scenario section to its object and each registered effector with ``Settings`` to its own.
    inactive: tuple = ()
    #: The keys of ``section`` whose size drives the state (named when an integration fails).
    drivers: tuple[str, ...] = ()

    @classmethod
    def settings_keys(cls) -> tuple[str, ...]:
        """The keys of its section it reads: ``Settings``' fields, or ``keys``."""
        if cls.Settings is not None:
            from ..common.params import field_names

            return field_names(cls.Settings)
        return tuple(cls.keys)

    @classmethod
    def from_settings(cls, settings, sections, inertia) -> Effector | None:
        """The effector a run's settings ask for, or None while it is off (the default: never built).

        Parameters
        ----------
        settings : object
            Its ``Settings`` (when it declares them), else its section's object (e.g. ``Disturbances``).
        sections : mapping
            Every section by name (e.g. ``sections["disturbances"]``).
        inertia : ndarray, shape (3, 3)
            The whole spacecraft's inertia about its centre of mass, kg m^2.
        """
        return None

    @classmethod
    def example(cls) -> Effector:
        """A typical instance: the effector-contract test (tests/test_one_definition_eff.py) checks every registered
        effector on it."""
        raise NotImplementedError(f"effector {cls.name!r}: declare example(), the contract test's instance")

    def state_at(self, t: float) -> np.ndarray:
        """Its states at time t (s) where they are not integrated (:class:`flexsat.dynamics.equations.Forces`: the
        recorded external torque, a time-varying effector on the linear plant): an effector whose states are a
        function of the time alone gives them here; the default is its initial state when it has none, else a
        ValueError.

        Parameters
        ----------
        t : float
            s.
        """
        if self.state_names():
            raise ValueError(f"effector {self.name!r}: its states {', '.join(self.state_names())} are not a "
                             "function of the time alone (no state_at): its force cannot be evaluated "
                             "outside the integrator")
        return self.initial_state()

    def state_names(self) -> tuple[str, ...]:
        """Names of its states, in order (appended to the plant's state)."""
        return ()

    def input_names(self) -> tuple[str, ...]:
        """Names of its inputs, in order (appended to u = [T, F])."""
        return ()

    def blocks(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        """Its states as consecutive named blocks ((block name, state names), ...): by default one, ``block``
        (:class:`flexsat.common.layout.StateLayout` names each)."""
        return ((self.block, tuple(self.state_names())),)

    def forcing_frequency(self) -> float:
        """A bound on the angular frequency at which its force oscillates by itself (rad/s; default 0: none), which
        the exp-rk4 stepper's substeps resolve (:func:`flexsat.dynamics.stepper.substeps_for`)."""
        return 0.0

    def initial_state(self) -> np.ndarray:
        """Its states at t = 0 (default zeros; the plant may set them from the run's initial state)."""
        return np.zeros(len(self.state_names()))

    def data(self) -> list[np.ndarray]:
        """Its numbers (2-D float arrays), the compiled code's data."""
        return []

    def linear_data(self) -> list[np.ndarray]:
        """Its data for the stepper's linear part at rest (default ``data()``): an effector whose
        linearization at rest is a poor guide away from rest (the wheels' Coulomb friction) zeroes those
        terms here, and the remainder keeps them whole."""
        return self.data()

    def tag(self) -> str:
        """What the compiled code depends on: the name and the sizes (not the values)."""
        return f"{self.name}{len(self.state_names())}"

    def mass(self, n_dof: int) -> np.ndarray | None:
        """Its contribution to the mass matrix of the accelerations, shape (6 + N, 6 + N), or None.

        Parameters
        ----------
        n_dof : int
            6 + N, the reduced model's degrees of freedom.
        """
        return None

    def mass_change(self, s: Terms):
        """Its contribution to the mass matrix of the accelerations that depends on its states (SX, shape
        (6 + N, 6 + N), zero on the modal block [6:, 6:]), or None (the default: ``mass`` alone).

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        return None

    def velocity_forces(self, s: Terms):
        """The generalized forces its state-dependent mass adds on every row [F, T, modal] (SX, shape (6 + N,)):
        the part of d/dt of the momenta that is not M nu', or None.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        return None

    def momentum(self, s: Terms):
        """(dp, dh): its body linear (kg m/s) and angular (kg m^2/s, about the hub centre) momentum, or None.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        return None

    def force(self, s: Terms):
        """(F, T): the body force (N) and torque (N m) it puts on the hub (either may be None), or None.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        return None

    def rates(self, s: Terms, acceleration):
        """Its states' derivatives given nu' (SX, shape (6 + N,)); an empty column without states.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        acceleration : SX, shape (6 + N,)
            nu' = [V', omega', eta''].
        """
        return s.ca.SX(0, 1)

    def energy(self, s: Terms):
        """Its kinetic energy beyond nu' M nu / 2, J, or None.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        return None


def reference_to_body(rows, v) -> tuple:
    """R^T v (a 3-tuple): a reference-frame 3-vector in body axes; generic over floats and casadi.

    Parameters
    ----------
    rows : sequence of 3 sequences
        R by its rows (:func:`flexsat.common.rotations.matrix_rows`).
    v : sequence of 3 scalars
        In the reference frame.
    """
    return tuple(rows[0][i] * v[0] + rows[1][i] * v[1] + rows[2][i] * v[2] for i in range(3))


def forcing_frequency(effectors) -> float:
    """The highest :meth:`Effector.forcing_frequency` of ``effectors``, rad/s (0 without any).

    Parameters
    ----------
    effectors : sequence of Effector
    """
    return max((float(e.forcing_frequency()) for e in effectors), default=0.0)
