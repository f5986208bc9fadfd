"""Modal momentum identities and the inertia-fraction truncation criterion (Hablani).

For a free (global) mode X_k = (r_k, a_k) the first six rows of Eq. (27) give momentum
conservation, M_rr r_k + M_rA a_k = 0, so the modal momentum coefficient (row z) and the modal
angular-momentum coefficients (rows theta_x, theta_y) of mode k's elastic part are

    delta_k = M_rA a_k = -M_rr r_k          (kg^1/2, kg^1/2 m).

The share of the panels' mass and inertia that the first k elastic shapes capture is the
projection of the panels' rigid motion onto their span in the M_AA inner product,

    captured_k = diag(Delta_k' (Phi_k' M_AA Phi_k)^-1 Delta_k) / diag(M_panels),

computed for every k at once through a Cholesky factor (Gram–Schmidt in frequency order). As the
truncation grows this tends to 1 for the z mass and the x and y inertias. The out-of-plane panel
model has no elastic motion along x, y or about z, so those coordinates are not counted.

Drive angle: with both panels at one beta the coefficients are taken in the panels' own axes
(delta rotated back by B(beta)', :func:`flexsat.structure.assembly.drive_block`), where the out-of-plane
model again couples with z, theta_x and theta_y only; the panels at different angles share no such
axes and are refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError
from .assembly import drive_block
from .modes import GlobalModes

__all__ = ["ModalIdentities", "modal_identities", "select_by_inertia_fraction"]

#: The rigid coordinates the panels' elastic motion couples with: z, theta_x, theta_y.
CAPTURED_AXES = (2, 3, 4)


@dataclass(frozen=True)
class ModalIdentities:
    """Per-mode momentum coefficients and captured mass/inertia fractions.

    Attributes
    ----------
    momentum : ndarray, shape (n_modes,)
        Modal momentum coefficient along z, kg^1/2.
    angular_momentum : ndarray, shape (n_modes, 2)
        Modal angular-momentum coefficients about x and y, kg^1/2 m.
    effective_fraction : ndarray, shape (n_modes, 3)
        Share of the panels' z mass, x inertia and y inertia each mode adds (frequency order).
    cumulative_fraction : ndarray, shape (n_modes, 3)
        Share captured by the first k modes.
    panel_mass_and_inertia : ndarray, shape (3,)
        The panels' mass (kg) and inertias about the hub's x and y axes (kg m^2).
    """

    momentum: np.ndarray
    angular_momentum: np.ndarray
    effective_fraction: np.ndarray
    cumulative_fraction: np.ndarray
    panel_mass_and_inertia: np.ndarray


def modal_identities(modes: GlobalModes) -> ModalIdentities:
    """Hablani's modal momentum coefficients and the captured fractions of every global mode.

    Parameters
    ----------
    modes : GlobalModes
    """
    mats = modes.matrices
    _, m_full = mats.full()
    phi = modes.vectors[6:]
    angles = set(mats.drive_angles[: 1 + (mats.left_panel is not None)])
    if len(angles) > 1:
        raise ParameterError("drive_angle_left_deg", modes.spacecraft.drive_angle_left_deg,
                             "the modal identities need both panels at one drive angle (no common panel axes)")
    delta = (drive_block(angles.pop()).T @ m_full[:6, 6:] @ phi).T  # (n_modes, 6), panel axes
    gram = phi.T @ m_full[6:, 6:] @ phi
    chol = np.linalg.cholesky(0.5 * (gram + gram.T))
    g = np.linalg.solve(chol, delta[:, CAPTURED_AXES])  # rows: Gram–Schmidt components
    hub = modes.spacecraft.hub
    hub_diag = np.array([hub.mass, hub.inertia[0], hub.inertia[1]])
    rigid = mats.hub_mass
    for part in mats.panel_rigid:  # M_rr with the panels in their own axes (= rigid_mass at beta = 0)
        rigid = rigid + part
    panels = np.diag(rigid)[list(CAPTURED_AXES)] - hub_diag
    eff = g**2 / panels
    return ModalIdentities(
        momentum=delta[:, 2].copy(),
        angular_momentum=delta[:, 3:5].copy(),
        effective_fraction=eff,
        cumulative_fraction=np.cumsum(eff, axis=0),
        panel_mass_and_inertia=panels,
    )


def select_by_inertia_fraction(modes: GlobalModes, fraction: float) -> int:
    """Fewest lowest modes capturing ``fraction`` of the panels' inertia about the x and y axes.

    (The z-mass share is reported by :func:`modal_identities` but converges slowly and is not
    part of the criterion; about z the out-of-plane model has no elastic motion.)

    Parameters
    ----------
    modes : GlobalModes
    fraction : float
        In (0, 1).
    """
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction < 1:
        raise ValueError(f"inertia_fraction={fraction!r}: must be a fraction in (0, 1), e.g. 0.9")
    cum = modal_identities(modes).cumulative_fraction
    inertia = cum[:, 1:]  # about x and y
    ok = np.flatnonzero(np.all(inertia >= fraction, axis=1))
    if ok.size == 0:
        best = inertia[-1].min()
        raise ValueError(
            f"inertia_fraction={fraction!r}: all {cum.shape[0]} modes of this truncation capture only "
            f"{best:.4%} on the worst axis; use at most {np.floor(best * 1e4) / 1e4:g} or raise mt/nt")
    return int(ok[0]) + 1
