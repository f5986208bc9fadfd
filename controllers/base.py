"""The base class of flexsat's controllers, and the contract a new controller implements.

A controller class declares

``name``
    Its ``[controller] type`` in the table of controller types (``flexsat.app.controller_types``).
``Params``
    A frozen dataclass of :func:`flexsat.common.params.param` fields whose ``__post_init__`` calls
    :func:`flexsat.common.params.validate` (and any cross-field check). Its fields *are* the
    controller's scenario keys: the schema, defaults, units and range checks are read from it.
``reset(context)``
    Design for the run (:class:`flexsat.model.interface.ControlContext`: model, interval, torque limit,
    maneuver) and clear the state of any previous run; raise ``ValueError`` if no valid design
    exists.
``__call__(t, measurement, reference)``
    Return the :class:`flexsat.model.interface.ControlOutput` for the interval starting at ``t`` (s).
``design_summary()`` (optional)
    The design as JSON-ready data: gain shape, the sampled closed loop's spectral radius and slowest
    controllable time constant (:func:`flexsat.controllers.design.loop_summary`). A feedback controller
    verifies its sampled loop in ``reset`` and refuses an unstable one with a ``ValueError``.
``feedback()`` (a feedback controller)
    Its linear law about the reference as a :class:`flexsat.controllers.design.Feedback` (from its
    measurement vector to its feedback torque): what the loop margins are computed on
    (:mod:`flexsat.controllers.margins`).
``reset_filter(context)`` / ``commanded(T_ff, v)`` / ``filtered(torque)`` (provided)
    The structural filters of ``context.filters`` (:mod:`flexsat.controllers.filters`) on the torque
    command: ``reset`` calls ``reset_filter`` first, ``__call__`` returns ``commanded(T_ff, v)``, the
    filter placed as ``context.filter_on`` says (F(T_ff + v) or T_ff + F(v)), and feeds any estimator that
    command; ``feedback()`` includes the filter in series (the same for both placements). A controller
    without feedback sets ``has_feedback = False``: ``filter_on = "feedback"`` is refused for it.
``reads_modal_state`` (optional, default False)
    True only for a law that reads the truth model's modal coordinates; every other controller is
    shown NaN for them, as a flight computer measures none.

and is constructed either from a ``Params`` object or from its fields as keywords:

>>> from flexsat.controllers.pd import RigidPD
>>> RigidPD(bandwidth=0.3).params.bandwidth
0.3
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flexsat.common.params import validate

__all__ = ["Controller"]


@dataclass(frozen=True)
class NoParams:
    """The parameters of a controller that has none."""

    def __post_init__(self) -> None:
        validate(self)


class Controller:
    """Base class: stores the validated ``Params`` (see the module docstring for the contract).

    Parameters
    ----------
    params : Params, optional
        The controller's parameters; or give its fields as keywords.
    **fields
        Fields of ``Params`` (when ``params`` is not given).
    """

    name: str = ""
    Params: type = NoParams
    #: The structural filter cascade on the torque command (None: no filter), built by :meth:`reset_filter`.
    command_filter = None
    #: Where it acts (``[controller] filter_on``, :data:`flexsat.sim.command_filters.FILTER_ON`).
    filter_on = "command"
    #: False for a law with no feedback (its command all feed-forward): ``filter_on = "feedback"`` is refused.
    has_feedback = True

    def __init__(self, params: Any = None, **fields: Any) -> None:
        if params is not None and fields:
            raise TypeError(f"{type(self).__name__}: give a {self.Params.__name__} or its fields, not both")
        if params is None:
            params = self.Params(**fields)
        if not isinstance(params, self.Params):
            raise TypeError(f"{type(self).__name__}: params must be a {self.Params.__name__}, "
                            f"got {type(params).__name__}")
        self.params = params

    def design_summary(self) -> dict:
        """What ``summary.json`` records of the design (gains, closed-loop poles); empty by default."""
        return {}

    def reset_filter(self, context: Any) -> None:
        """Build ``context.filters`` (:class:`flexsat.controllers.filters.CommandFilter`) at the control
        interval, state zero; None without filters.

        Parameters
        ----------
        context : ControlContext
        """
        from .filters import CommandFilter

        filter_on = getattr(context, "filter_on", "command")
        self.check_filter_on(filter_on)
        self.filter_on = filter_on
        self.command_filter = CommandFilter.build(getattr(context, "filters", ()), context.dt, filter_on)

    @classmethod
    def check_filter_on(cls, filter_on: str) -> None:
        """A ``ParameterError`` naming ``filter_on`` for "feedback" on a controller without feedback
        (``has_feedback`` False), the one refusal the scenario's ``[controller]`` and :meth:`reset_filter` raise.

        Parameters
        ----------
        filter_on : str
            "command" or "feedback".
        """
        from flexsat.common.params import ParameterError

        if filter_on == "feedback" and not cls.has_feedback:
            raise ParameterError("filter_on", filter_on, f"type = {cls.name!r} has no feedback (its command is all "
                                 "feed-forward) for the structural filters to act on; use filter_on = 'command'")

    def filtered(self, torque: Any) -> Any:
        """The command the filter puts out for the command ``torque``, its state advanced one interval;
        ``torque`` itself without filters.

        Parameters
        ----------
        torque : array_like, shape (3,)
            The law's command, N m.
        """
        return torque if self.command_filter is None else self.command_filter.step(torque)

    def commanded(self, feedforward: Any, feedback: Any) -> Any:
        """The torque commanded for the feed-forward T_ff,k and the feedback v_k (N m, shape (3,)), the filter
        placed as ``filter_on`` says: F(T_ff,k + v_k) ("command"), T_ff,k + F(v_k) ("feedback"), T_ff,k + v_k
        without filters; the filter's state advanced one interval.

        Parameters
        ----------
        feedforward, feedback : array_like, shape (3,)
            N m.
        """
        if self.command_filter is None:
            return feedforward + feedback
        import numpy as np

        from flexsat.hardware.arrays import NUMPY

        from .filters import placed_step

        f = self.command_filter
        out, f.state = placed_step(NUMPY, self.filter_on, f.a, f.b, f.c, f.d, f.state,
                                   np.asarray(feedforward, float), np.asarray(feedback, float))
        return out

    def filter_summary(self) -> dict:
        """``{"structural_filter": ...}`` for ``design_summary`` (empty without filters)."""
        return {} if self.command_filter is None else {"structural_filter": self.command_filter.summary()}
