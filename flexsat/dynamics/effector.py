"""Effectors: what a piece of hardware or an environment adds to the equations of motion.

Modelled on Basilisk's ``stateEffector`` (mass properties, momentum and energy contributions,
derivatives): an effector adds, to the reduced model's equations of
:mod:`flexsat.dynamics.equations`,

* its own states (``state_names``, appended to the state after [r_o, phi, eta, V, omega, eta'], in
  the order of the plant's effector list) and inputs (``input_names``, appended to u = [T, F]);
* a constant contribution to the mass matrix of the accelerations (``mass``, numeric: the free-wheel
  M - J A A^T is the wheels' -J A A^T on the omega block);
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
* ``inactive``: rules ``(keys, why(sections))`` as :data:`flexsat.app.scenario.INACTIVE`'s, the keys of
  its section it makes ineffective (a file giving one while ``why`` returns a reason is refused);
* ``drivers``: the keys whose size drives the state (named when an integration fails);
* :meth:`Effector.example`: a typical instance, on which a test checks every registered effector.

Whether its force is constant over an interval (the compiled linear loop holds it with the input) is
derived from its symbolic ``force``, never declared (:class:`Forces`): a force that depends on nothing
but the effector's data is constant; any other keeps the run off the compiled linear loop.

The registry of the effectors by name is :data:`flexsat.hardware.effectors.EFFECTORS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Effector", "Terms", "Forces", "reference_to_body"]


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
        """Its states at time t (s) for a plant that does not integrate them (the linear and turning-array plants
        hold the external torque at the control instants): an effector whose states are a function of the time
        alone gives them here; the default is its initial state when it has none, else a ValueError.

        Parameters
        ----------
        t : float
            s.
        """
        if self.state_names():
            raise ValueError(f"effector {self.name!r}: its states {', '.join(self.state_names())} are not a "
                             "function of the time alone (no state_at): the linear and turning-array plants cannot "
                             "hold its torque; use method = 'nonlinear' with still arrays")
        return self.initial_state()

    def state_names(self) -> tuple[str, ...]:
        """Names of its states, in order (appended to the plant's state)."""
        return ()

    def input_names(self) -> tuple[str, ...]:
        """Names of its inputs, in order (appended to u = [T, F])."""
        return ()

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
    """R^T v (a 3-tuple) for R given by its ``rows`` (:func:`flexsat.common.rotations.matrix_rows`), a
    reference-frame 3-vector ``v`` in body axes; generic over floats and casadi."""
    return tuple(rows[0][i] * v[0] + rows[1][i] * v[1] + rows[2][i] * v[2] for i in range(3))


#: (N, each external effector's type, tag and sizes) -> (Function, constant, has_force), built once per process.
_FORCES: dict = {}


class Forces:
    """The summed body force and torque of effectors on the hub, generated from their symbolic ``force`` (the
    one definition: no numpy twin), evaluated on numpy at a time, an attitude and a motion; and which of
    them is constant (its force depends on nothing but its data).

    Effectors with inputs (actuators: the reaction wheels) are left out: the rest are the external forces.

    Parameters
    ----------
    effectors : sequence of Effector
    n_modes : int
        N, the modal coordinates the Terms carry.

    Attributes
    ----------
    effectors : list of Effector
        The external effectors, in order.
    constant : list of bool
        Per effector: its force depends on nothing but its data (not on t, the attitude, the motion or its states).
    has_force : list of bool
        Per effector: it gives a body force (not only a torque) on the hub.
    """

    def __init__(self, effectors, n_modes: int = 0) -> None:
        self.effectors = [e for e in effectors if not e.input_names()]
        self.n_modes = int(n_modes)
        self.data = [np.atleast_2d(np.asarray(d, dtype=float)) for e in self.effectors for d in e.data()]
        key = (self.n_modes, tuple((type(e).__module__, type(e).__qualname__, e.tag(), len(e.state_names()),
                                    tuple(np.atleast_2d(d).shape for d in e.data())) for e in self.effectors))
        if key not in _FORCES:
            if len(_FORCES) >= 64:
                _FORCES.clear()
            _FORCES[key] = self._build()
        self.function, self.constant, self.has_force = _FORCES[key]

    def _build(self):
        """(Function, constant, has_force) of this structure (the numbers are data)."""
        import casadi as ca

        from ..common.rotations import matrix_rows
        from .equations import casadi_ops

        ops, sx = casadi_ops(ca), ca.SX.sym
        t, q, v, w = sx("t"), sx("q", 4), sx("V", 3), sx("omega", 3)
        eta, eta_rate = sx("eta", self.n_modes), sx("eta_rate", self.n_modes)
        rows = matrix_rows([q[i] for i in range(4)])
        states, data, constant, has_force = [], [], [], []
        force, torque = ca.SX.zeros(3), ca.SX.zeros(3)
        for k, e in enumerate(self.effectors):
            x = sx(f"x{k}", len(e.state_names()))
            own = [sx(f"p{k}_{i}", *np.atleast_2d(d).shape) for i, d in enumerate(e.data())]
            states.append(x)
            data += own
            terms = Terms(ca, ops, t, v, w, eta, eta_rate, x, ca.SX(0, 1), own, lambda r: reference_to_body(rows, r))
            f_e, t_e = e.force(terms) or (None, None)
            has_force.append(f_e is not None)
            f_e = ca.SX.zeros(3) if f_e is None else ca.SX(f_e)
            t_e = ca.SX.zeros(3) if t_e is None else ca.SX(t_e)
            constant.append(not ca.depends_on(ca.vertcat(f_e, t_e), ca.vertcat(t, q, v, w, eta, eta_rate, x)))
            force, torque = force + f_e, torque + t_e
        function = ca.Function("external_forces", [t, q, v, w, eta, eta_rate, ca.vertcat(*states), *data],
                               [force, torque])
        return function, constant, has_force

    @property
    def all_constant(self) -> bool:
        """True when every external force is constant (none, too)."""
        return all(self.constant)

    def __call__(self, t: float, quaternion, motion=None) -> tuple[np.ndarray, np.ndarray]:
        """(F, T): the summed body force (N) and torque (N m) at time t, the attitude ``quaternion`` and the
        ``motion`` (anything with ``velocity``, ``body_rate``, ``modal``, ``modal_rate``, e.g. a Measurement;
        None: at rest), each effector's states at t from :meth:`Effector.state_at`.

        Parameters
        ----------
        t : float
            s.
        quaternion : ndarray, shape (4,)
        motion : object, optional
        """
        from .equations import evaluate

        n = self.n_modes
        if motion is None:
            v, w, eta, eta_rate = np.zeros(3), np.zeros(3), np.zeros(n), np.zeros(n)
        else:
            v, w, eta, eta_rate = motion.velocity, motion.body_rate, motion.modal, motion.modal_rate
        x = np.concatenate([np.zeros(0), *[np.asarray(e.state_at(t), dtype=float) for e in self.effectors]])
        f, tq = evaluate(self.function, t, quaternion, v, w, eta, eta_rate, x, *self.data)
        return f.ravel(), tq.ravel()
