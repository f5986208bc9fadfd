"""The controllers' laws, each written once on an array namespace (:mod:`flexsat.hardware.arrays`: numpy or
casadi symbols): the controller's ``__call__`` evaluates a law on :data:`~flexsat.hardware.arrays.NUMPY` (the
Python loop), its compiled stage (:mod:`flexsat.controllers.stages`) on
:func:`~flexsat.hardware.arrays.casadi_arrays` (the compiled loop), so the two loops compute one formula.

Vectors are numpy 1-d arrays or casadi column vectors, matrices numpy 2-d arrays or casadi matrices (SX).

>>> import numpy as np
>>> from flexsat.hardware.arrays import NUMPY
>>> pd_feedback(NUMPY, np.eye(3), 2.0 * np.eye(3), np.array([0.1, 0.0, 0.0]), np.zeros(3)).tolist()
[-0.1, -0.0, -0.0]
"""

from __future__ import annotations

__all__ = ["pd_feedback"]


def pd_feedback(ops, kp, kd, error, rate_error):
    """The PD's feedback torque v = -(K_p e + K_d (omega - omega_ref)), N m:
    :meth:`flexsat.controllers.pd.RigidPD.__call__` evaluates it on numpy, its compiled stage
    (:class:`flexsat.controllers.stages.PDStage`) on casadi symbols.

    Parameters
    ----------
    ops : namespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`flexsat.hardware.arrays.casadi_arrays`.
    kp, kd : array, shape (3, 3)
        K_p = I omega_n^2 (N m/rad) and K_d = I 2 zeta omega_n (N m s/rad)
        (:attr:`flexsat.controllers.pd.RigidPD.gains`).
    error : array, shape (3,)
        The attitude error e (rotation vector of q_ref^-1 q), rad.
    rate_error : array, shape (3,)
        omega - omega_ref, rad/s.
    """
    return -(ops.mtimes(kp, error) + ops.mtimes(kd, rate_error))

