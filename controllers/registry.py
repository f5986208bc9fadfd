"""Controller types a scenario's ``[controller] type`` may name, with their own keys."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flexsat.interface import Controller
from flexsat.scenario import Field, int_range, non_negative, positive

from .lqr import LQR, LQRWeights
from .open_loop import OpenLoop
from .pd import RigidPD
from .shaping import SHAPERS, ShapedPD

__all__ = ["CONTROLLER_TYPES", "controller_fields", "build_controller"]


@dataclass(frozen=True)
class ControllerType:
    doc: str
    fields: dict[str, Field]
    build: Callable[[dict[str, Any]], Controller]


WEIGHT_FIELDS = {
    "attitude_weight": Field("float", LQRWeights.attitude, "LQR weight on attitude error, 1/rad^2", non_negative),
    "rate_weight": Field("float", LQRWeights.rate, "weight on rate error, s^2/rad^2", non_negative),
    "modal_weight": Field("float", LQRWeights.modal, "weight on modal coordinates (vibration)", non_negative),
    "modal_rate_weight": Field("float", LQRWeights.modal_rate, "weight on modal rates", non_negative),
    "torque_weight": Field("float", LQRWeights.torque, "weight on torque, 1/(N m)^2", positive),
}


def _weights(p: dict[str, Any]) -> LQRWeights:
    return LQRWeights(attitude=p["attitude_weight"], rate=p["rate_weight"], modal=p["modal_weight"],
                      modal_rate=p["modal_rate_weight"], torque=p["torque_weight"],
                      integral=p.get("integral_weight", 0.0))


def _build_mpc(p: dict[str, Any]) -> Controller:
    from .mpc import MPC  # casadi is imported only when an MPC is asked for

    return MPC(_weights(p), horizon=p["horizon"], torque_rate_limit=p["torque_rate_limit"],
               tip_bound=p["tip_bound"], solver=p["solver"])


def _rows5(value) -> str | None:
    return None if all(len(r) == 5 for r in value) else "each row must be [t_start, t_end, Tx, Ty, Tz]"


PD_FIELDS = {
    "bandwidth": Field("float", 0.5, "closed-loop bandwidth omega_n of the rigid design, rad/s", positive),
    "damping_ratio": Field("float", 0.7, "closed-loop damping ratio of the rigid design", positive),
}

CONTROLLER_TYPES: dict[str, ControllerType] = {
    "lqr": ControllerType(
        doc="LQR on the reduced model with feed-forward (python-control dlqr)",
        fields={**WEIGHT_FIELDS,
                "integral": Field("bool", False, "add attitude-error integral action"),
                "integral_weight": Field("float", 1e2, "weight on the attitude-error integral, 1/(rad s)^2",
                                         non_negative),
                "estimator": Field("str", "none", "state source", choices=("none", "kalman")),
                "measure_tip": Field("bool", False, "Kalman filter also measures the tip deflections"),
                "attitude_noise": Field("float", 1e-5, "attitude sensor noise (Kalman design), rad", positive),
                "rate_noise": Field("float", 1e-6, "rate sensor noise (Kalman design), rad/s", positive),
                "tip_noise": Field("float", 1e-4, "tip sensor noise (Kalman design), m", positive),
                "torque_noise": Field("float", 1e-2, "torque disturbance (Kalman design), N m", positive),
                "noise_seed": Field("int", None, "add seeded sensor noise of those levels (Kalman only)")},
        build=lambda p: LQR(_weights(p), integral=p["integral"], estimator=p["estimator"],
                            measure_tip=p["measure_tip"], attitude_noise=p["attitude_noise"],
                            rate_noise=p["rate_noise"], tip_noise=p["tip_noise"], torque_noise=p["torque_noise"],
                            noise_seed=p["noise_seed"]),
    ),
    "mpc": ControllerType(
        doc="linear MPC, condensed QP re-solved each step (casadi)",
        fields={**WEIGHT_FIELDS,
                "horizon": Field("int", 40, "prediction horizon, control steps", int_range(1, 500)),
                "torque_rate_limit": Field("float", None, "torque-rate limit per axis, N m/s", positive),
                "tip_bound": Field("float", None, "bound on |tip deflection|, m", positive),
                "solver": Field("str", "daqp", "casadi QP solver", choices=("daqp", "qpoases", "osqp"))},
        build=_build_mpc,
    ),
    "pd": ControllerType(doc="rigid-body PD baseline (ignores flexibility)", fields=PD_FIELDS,
                         build=lambda p: RigidPD(p["bandwidth"], p["damping_ratio"])),
    "shaped": ControllerType(
        doc="rigid PD tracking a ZV/ZVD input-shaped reference (first coupled mode)",
        fields={**PD_FIELDS, "shaper": Field("str", "ZVD", "input shaper", choices=SHAPERS)},
        build=lambda p: ShapedPD(p["shaper"], p["bandwidth"], p["damping_ratio"]),
    ),
    "open-loop": ControllerType(
        doc="piecewise-constant torque profile",
        fields={"torque_profile": Field("rows", None, "[[t_start, t_end, Tx, Ty, Tz], ...] in s and N m "
                                        "(default: rigid-body bang-bang at the torque limit)", _rows5)},
        build=lambda p: OpenLoop(p["torque_profile"]),
    ),
}


def controller_fields(name: str) -> dict[str, Field]:
    if name not in CONTROLLER_TYPES:
        raise KeyError(f"unknown controller type; must be one of {', '.join(CONTROLLER_TYPES)}")
    return CONTROLLER_TYPES[name].fields


def build_controller(name: str, params: dict[str, Any]) -> Controller:
    """A fresh controller of type ``name`` from validated ``params``."""
    return CONTROLLER_TYPES[name].build(params)
