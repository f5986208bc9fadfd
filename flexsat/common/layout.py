"""The named state layout of a plant (python-control's named signals and ``find_state`` are the model).

The state of the large-angle plant is the reduced model's [q, q'] with the rigid coordinates split
and the effectors' states appended:

    y = [r_o (3), phi (3), eta (N), V (3), omega (3), eta' (N), block_1, block_2, ...]

(r_o the hub position, m; phi the attitude, rad; eta the modal coordinates; V and omega the hub
velocity and body rate, body axes; then each effector's block of states, e.g. ``wheel_speed``, rad/s,
or the arrays' ``drive_angle``, rad). Every offset into a state vector is taken from here: the rates
nu = q' of the equations of motion (:class:`RatesLayout`), the controllers' design state
(:class:`AttitudeLayout`) and the named blocks of a compiled stage's memory or sequence
(:class:`MemoryLayout`) too.

>>> lay = StateLayout(2)
>>> lay.body_rate, lay.find("omega_y"), lay.size
(slice(11, 14, None), 12, 16)
>>> lay.names[6:8]
('eta_1', 'eta_2')
"""

from __future__ import annotations

__all__ = ["StateLayout", "AttitudeLayout", "RatesLayout", "MemoryLayout"]


class StateLayout:
    """Slices and names of a plant's state.

    Parameters
    ----------
    n_modes : int
        N, the kept modes.
    effectors : sequence of Effector
        Their blocks follow the reduced model's states, in order (``Effector.blocks`` names each effector's).
    extra : sequence of (str, tuple of str)
        Further blocks (name, state names) after the effectors' (e.g. the arrays' drive angles).
    """

    def __init__(self, n_modes: int, effectors=(), extra=()) -> None:
        n = int(n_modes)
        self.n_modes = n
        self.position = slice(0, 3)
        self.attitude = slice(3, 6)
        self.modal = slice(6, 6 + n)
        self.velocity = slice(6 + n, 9 + n)
        self.body_rate = slice(9 + n, 12 + n)
        self.modal_rate = slice(12 + n, 12 + 2 * n)
        #: q = [r_o, phi, eta] and nu = q' = [V, omega, eta'].
        self.coordinates = slice(0, 6 + n)
        self.nu = slice(6 + n, 12 + 2 * n)
        #: The reduced model's [q, q'] (what the linear plant and the design models carry).
        self.reduced = slice(0, 12 + 2 * n)
        axes = ("x", "y", "z")
        names = ([f"r_{a}" for a in axes] + [f"phi_{a}" for a in axes] + [f"eta_{k + 1}" for k in range(n)]
                 + [f"v_{a}" for a in axes] + [f"omega_{a}" for a in axes] + [f"eta_dot_{k + 1}" for k in range(n)])
        self._blocks: dict[str, slice] = {}
        self._by_effector: dict[int, slice] = {}
        start = len(names)
        owned = [(e.blocks(), e) for e in effectors] + [(((b, tuple(s)),), None) for b, s in extra]
        for parts, owner in owned:
            first = start
            for block, states in parts:
                if block in self._blocks:
                    raise ValueError(f"state block {block!r} appears twice (two effectors of one kind)")
                self._blocks[block] = slice(start, start + len(states))
                names += list(states)
                start += len(states)
            if owner is not None:
                self._by_effector[id(owner)] = slice(first, start)
        self.names: tuple[str, ...] = tuple(names)
        self.size = len(names)

    def block(self, name: str) -> slice:
        """The slice of a block of effector states by name; an empty slice at the end when absent.

        Parameters
        ----------
        name : str
            The block's name (an effector's ``block``, e.g. "wheel_speed").
        """
        return self._blocks.get(name, slice(self.size, self.size))

    def effector(self, effector) -> slice:
        """The slice of one effector's states.

        Parameters
        ----------
        effector : Effector
            One of the layout's effectors.
        """
        return self._by_effector[id(effector)]

    @property
    def wheel_speed(self) -> slice:
        """The reaction wheels' speeds (rad/s, relative to the body), empty without wheels."""
        return self.block("wheel_speed")

    @property
    def drive_angle(self) -> slice:
        """The arrays' drive angles (rad), empty when they do not turn."""
        return self.block("drive_angle")

    def find(self, name: str) -> int:
        """The index of the state called ``name`` (``names``); ValueError naming the choices if none.

        Parameters
        ----------
        name : str
            A state's name, e.g. "omega_y".
        """
        return _find(self.names, name)

    def __repr__(self) -> str:
        return f"StateLayout(n_modes={self.n_modes}, states={self.size})"


class AttitudeLayout:
    """Slices of the controllers' design state [theta (3), eta (N), omega (3), eta' (N)] (the attitude
    block of the reduced model, the translation condensed out; ``flexsat.controllers.design``).

    >>> AttitudeLayout(2).body_rate
    slice(5, 8, None)

    Parameters
    ----------
    n_modes : int
        N, the kept modes.
    """

    def __init__(self, n_modes: int) -> None:
        n = int(n_modes)
        self.n_modes = n
        self.attitude = slice(0, 3)
        self.modal = slice(3, 3 + n)
        self.body_rate = slice(3 + n, 6 + n)
        self.modal_rate = slice(6 + n, 6 + 2 * n)
        self.size = 6 + 2 * n
        self.names = (("theta_x", "theta_y", "theta_z") + tuple(f"eta_{k + 1}" for k in range(n))
                      + ("omega_x", "omega_y", "omega_z") + tuple(f"eta_dot_{k + 1}" for k in range(n)))

    def find(self, name: str) -> int:
        """The index of the state called ``name`` (``names``); ValueError naming the choices if none.

        Parameters
        ----------
        name : str
            A state's name, e.g. "eta_dot_2".
        """
        return _find(self.names, name)

    def indices(self, other: AttitudeLayout) -> list[int]:
        """The indices in this layout of the states of ``other`` (by name: a design state of fewer modes
        picked out of a truth's).

        Parameters
        ----------
        other : AttitudeLayout
            A layout whose states this one holds (N no larger).
        """
        return [self.find(s) for s in other.names]


def _find(names: tuple[str, ...], name: str) -> int:
    try:
        return names.index(name)
    except ValueError:
        raise ValueError(f"state {name!r}: not in this layout; the states are {', '.join(names)}") from None


class RatesLayout:
    """Slices of the rates nu = q' = [V (3), omega (3), eta' (N)] of the equations of motion (m/s, rad/s, the
    modal rates; body axes), the ``nu`` block of :class:`StateLayout`. The coordinates q = [r_o, phi, eta]
    have the same shape: ``rigid`` is their hub part, ``modal`` (= ``modal_rate``) their modal one.

    >>> lay = RatesLayout(2)
    >>> lay.body_rate, lay.modal_rate, lay.size
    (slice(3, 6, None), slice(6, 8, None), 8)

    Parameters
    ----------
    n_modes : int
        N, the kept modes.
    """

    def __init__(self, n_modes: int) -> None:
        n = int(n_modes)
        self.n_modes = n
        self.velocity = slice(0, 3)
        self.body_rate = slice(3, 6)
        #: The hub's six (V, omega; r_o, phi of q).
        self.rigid = slice(0, 6)
        self.modal_rate = slice(6, 6 + n)
        #: The modal block of q (eta), where the same vector shape holds the coordinates.
        self.modal = self.modal_rate
        self.size = 6 + n


class MemoryLayout:
    """Named blocks of a flat vector: a compiled stage's memory, or a row of its sequence
    (:class:`flexsat.dynamics.loop.Stage`), one offset per name instead of literals.

    >>> lay = MemoryLayout([("x_hat", 4), ("started", 1), ("history", 6)])
    >>> lay["history"], lay.index("started"), lay.span("started", "history"), lay.size
    (slice(5, 11, None), 4, slice(4, 11, None), 11)

    Parameters
    ----------
    blocks : sequence of (str, int)
        Each block's name and length, in order.
    """

    def __init__(self, blocks) -> None:
        self._blocks: dict[str, slice] = {}
        start = 0
        for name, size in blocks:
            if name in self._blocks:
                raise ValueError(f"memory block {name!r} appears twice")
            self._blocks[name] = slice(start, start + int(size))
            start += int(size)
        self.size = start

    def __getitem__(self, name: str) -> slice:
        try:
            return self._blocks[name]
        except KeyError:
            raise KeyError(f"block {name!r}: not in this layout; the blocks are {', '.join(self._blocks)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._blocks

    def span(self, first: str, last: str) -> slice:
        """The blocks ``first`` to ``last`` (both included) as one slice.

        Parameters
        ----------
        first, last : str
            Blocks' names, ``first`` not after ``last``.
        """
        return slice(self[first].start, self[last].stop)

    def index(self, name: str) -> int:
        """The offset of the block ``name`` (its one element, for a block of length 1).

        Parameters
        ----------
        name : str
            A block's name.
        """
        return self[name].start

    def __repr__(self) -> str:
        return "MemoryLayout(" + ", ".join(f"{k}={v.stop - v.start}" for k, v in self._blocks.items()) + ")"
