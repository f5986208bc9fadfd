"""Theorems of the Rayleigh–Ritz model: definiteness, rigid modes, monotonicity, limits."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from flexsat import Spacecraft, solve_cantilever_modes, solve_global_modes
from flexsat.common.params import max_aspect_ratio
from flexsat.structure.assembly import system_matrices


def test_mass_matrix_symmetric_positive_definite(table2):
    k, m = system_matrices(table2, 11, 7).full()
    scipy.linalg.cholesky(m)  # raises if not positive definite
    assert np.linalg.eigvalsh(k).min() > -1e-9 * np.abs(k).max()  # K is positive semidefinite


def test_panel_blocks_are_the_hessians_of_T_and_U(table2):
    """Eqs. (30) and (36): for random coefficients a, a' M_77 a and a' K_77 a equal twice the plate's
    kinetic and strain energy, int rho (2H w^2 + (2H^3/3)(w_x^2 + w_y^2)) dA and
    int (2H^3/3) (Q11 (w_xx^2 + w_yy^2) + 2 Q12 w_xx w_yy + 4 Q66 w_xy^2) dA, evaluated here point by
    point on a 2-D Gauss grid, independently of the Kronecker assembly."""
    mt, nt = 7, 5
    mats = system_matrices(table2, mt, nt)
    basis, plate = mats.basis, table2.plate
    xq, wx = basis.x.quadrature(extra=4)
    yq, wy = basis.y.quadrature(extra=4)
    vx, vy = basis.x.values(xq, derivatives=2), basis.y.values(yq, derivatives=2)
    weights = np.outer(wx, wy)
    h, bend = plate.half_thickness, 2.0 / 3.0 * plate.half_thickness**3
    rng = np.random.default_rng(3)
    for _ in range(3):
        a = rng.normal(size=(mt, nt))

        def w(dx, dy, a=a):
            return vx[dx].T @ a @ vy[dy]  # d^dx/dx d^dy/dy of sum a_ij phi_i(x) psi_j(y)

        kinetic2 = plate.density * np.sum(weights * (2 * h * w(0, 0) ** 2 + bend * (w(1, 0) ** 2 + w(0, 1) ** 2)))
        strain2 = bend * np.sum(weights * (plate.q11 * (w(2, 0) ** 2 + w(0, 2) ** 2)
                                           + 2 * plate.q12 * w(2, 0) * w(0, 2) + 4 * plate.q66 * w(1, 1) ** 2))
        assert a.ravel() @ mats.panel.mass @ a.ravel() == pytest.approx(kinetic2, rel=1e-10)
        assert a.ravel() @ mats.panel.stiffness @ a.ravel() == pytest.approx(strain2, rel=1e-10)


def test_exactly_six_rigid_modes(table2):
    k, m = system_matrices(table2, 11, 7).full()
    w2 = scipy.linalg.eigh(k, m, eigvals_only=True)
    assert np.sum(w2 < 1e-13 * w2.max()) == 6
    assert w2[6] > 1.0  # the first flexible omega^2 (rad^2/s^2) is well clear of zero


def test_total_mass_and_inertia_read_off_M_equal_hand_formulas(table2):
    _, m = system_matrices(table2, 11, 7).full()
    plate = table2.plate
    r0, length, b, h = 1.0, 8.0, 1.0, plate.half_thickness
    mp = plate.density * 2 * h * length * 2 * b
    total = 150.0 + 2 * mp
    ix = 100.0 + 2 * mp * (b**2 + h**2) / 3
    iy = 100.0 + 2 * mp * ((r0 + length / 2) ** 2 + length**2 / 12 + h**2 / 3)
    iz = 100.0 + 2 * mp * ((r0 + length / 2) ** 2 + length**2 / 12 + b**2 / 3)
    assert np.allclose(np.diag(m)[:3], total, rtol=1e-12)
    assert np.allclose(np.diag(m)[3:6], [ix, iy, iz], rtol=1e-12)
    assert np.allclose(m[:6, :6], np.diag(np.diag(m[:6, :6])), atol=1e-9)  # symmetric: no products


def test_block_and_dense_solvers_agree(table2):
    a = solve_global_modes(table2, 8, 6, method="block")
    b = solve_global_modes(table2, 8, 6, method="dense")
    assert np.allclose(a.omega, b.omega, rtol=1e-9)
    assert [x.name for x in a.labels] == [x.name for x in b.labels]


def test_eigenvectors_mass_normalised_and_orthogonal(table2):
    g = solve_global_modes(table2, 7, 5)
    k, m = g.matrices.full()
    x = np.hstack([g.rigid_vectors, g.vectors])
    assert np.allclose(x.T @ m @ x, np.eye(x.shape[1]), atol=1e-9)
    assert np.allclose(g.vectors.T @ k @ g.vectors, np.diag(g.omega**2), rtol=1e-8, atol=1e-6)


spacecraft_params = st.fixed_dictionaries({
    "panel_length": st.floats(1.0, 20.0),
    "panel_width": st.floats(0.5, 4.0),
    "hub_mass": st.floats(10.0, 2000.0),
    "hub_inertia": st.floats(5.0, 5000.0),
    "poisson_ratio": st.floats(0.0, 0.45),
})


@settings(max_examples=20, deadline=None)
@given(params=spacecraft_params, mt=st.integers(2, 8), nt=st.integers(2, 6))
# CI's draw (2026-12-17): 12 modes from 1.47 to 4342 rad/s; adding a width term moved the 9th mode by
# +1.6e-10 (rounding: modes 9-12 are within the top decade of the truncation)
@example(params={"panel_length": 11.0, "panel_width": 0.5, "hub_mass": 10.0, "hub_inertia": 5.0,
                 "poisson_ratio": 0.375}, mt=2, nt=3)
def test_rayleigh_ritz_frequencies_non_increasing_as_terms_are_added(params, mt, nt):
    """Nested admissible spaces: each Ritz frequency is an upper bound that can only decrease."""
    # within the aspect ratio n_t + 1 width polynomials resolve (panel_width is 2b; params.LIMITS)
    assume(params["panel_length"] / params["panel_width"] <= max_aspect_ratio(nt + 1))
    sc = Spacecraft.from_parameters(params)
    base = solve_global_modes(sc, mt, nt).omega
    more_m = solve_global_modes(sc, mt + 1, nt).omega
    more_n = solve_global_modes(sc, mt, nt + 1).omega
    k = base.size
    # Exact in exact arithmetic. The solver keeps the low modes at full relative precision
    # (stiffness-first eigh), so the first 12 below the truncation's top decade are held to 1e-10; the modes
    # within a tenth of its highest frequency carry rounding up to ~1e-8 when the spectrum spans many decades
    # (narrow, long panels).
    low = int(np.count_nonzero(base[:12] < 0.1 * base[-1]))
    for more in (more_m, more_n):
        assert np.all(more[:low] <= base[:low] * (1 + 1e-10))
        assert np.all(more[:k] <= base * (1 + 1e-7))


def test_massive_hub_gives_cantilever_frequencies(table2):
    """Hub mass and inertia -> infinity: each cantilever mode appears twice (S and AS)."""
    heavy = table2.replace(hub_mass=1e12, hub_inertia=1e12)
    g = solve_global_modes(heavy, 9, 5).frequency_hz[:12]
    c = solve_cantilever_modes(table2, 9, 5).frequency_hz[:6]
    assert np.allclose(g, np.repeat(c, 2), rtol=1e-8)


def test_euler_bernoulli_cantilever_beam_limit():
    """nu = 0: the n = 1 cantilever mode is a beam, omega = 1.8751^2 sqrt(D / (rho t L^4)).

    The plate keeps rotary inertia (Eq. 36), which lowers omega by O((t/L)^2) ~ 1e-5.
    """
    sc = Spacecraft.table2().replace(poisson_ratio=0.0)
    plate = sc.plate
    c = solve_cantilever_modes(sc, 11, 5)
    beam = 1.875104068711961**2 * np.sqrt(plate.bending_stiffness / (plate.areal_density * 8.0**4))
    assert c.omega[0] == pytest.approx(beam, rel=2e-5)
    assert c.omega[0] < beam


def test_leissa_1973_square_cantilever_plate():
    """Square C-F-F-F plate, nu = 0.3: lambda = omega a^2 sqrt(rho t / D) = 3.492, 8.525, 21.43,
    27.33, 31.11 (Leissa, J. Sound Vib. 31 (1973), 36-term beam-function Ritz: upper bounds)."""
    sc = Spacecraft.table2().replace(panel_length=2.0, panel_width=2.0, poisson_ratio=0.3,
                                     core_height=0.002)
    plate = sc.plate
    c = solve_cantilever_modes(sc, 12, 12)
    lam = c.omega[:5] * 2.0**2 * np.sqrt(plate.areal_density / plate.bending_stiffness)
    leissa = np.array([3.492, 8.525, 21.43, 27.33, 31.11])
    assert np.all(lam <= leissa)  # a richer Ritz basis gives lower upper bounds
    assert np.allclose(lam, leissa, rtol=8e-3)
