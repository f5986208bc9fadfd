"""Issue #37 (cost): the margins' frequency responses at large models from one decomposition per matrix, equal to
the dense solve at each frequency, and without an (n_z, n, n) array."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from flexsat.controllers import margins
from flexsat.controllers.design import Feedback

DT = 0.1


def _sampled_modes(rng, n_modes: int) -> np.ndarray:
    """A dense sampled plant: three ZOH double integrators (Jordan blocks at z = 1) and ``n_modes`` lightly
    damped modes (zeta 0.005, 0.5-60 Hz, some aliased), mixed by a random similarity."""
    blocks = [np.array([[1.0, DT], [0.0, 1.0]])] * 3
    for f in np.geomspace(0.5, 60.0, n_modes):
        w, zeta = 2 * np.pi * f, 0.005
        wd = w * np.sqrt(1 - zeta**2)
        r, th = np.exp(-zeta * w * DT), wd * DT
        blocks.append(r * np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]]))
    n = 2 * len(blocks)
    a = np.zeros((n, n))
    for i, blk in enumerate(blocks):
        a[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blk
    t = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n)
    return t @ a @ np.linalg.inv(t)


def _unit_circle(count: int) -> np.ndarray:
    return np.exp(1j * np.linspace(1e-3, np.pi, count))


def test_decomposed_response_equals_the_dense_solve_with_jordan_blocks():
    """c (zI - a)^-1 b from the decomposition (rigid Jordan blocks kept in the small dense block) equals the dense
    solve at each z to 1e-9 of the response's size, on a grid that passes next to the lightly damped poles."""
    rng = np.random.default_rng(37)
    a = _sampled_modes(rng, 40)  # 86 states
    assert a.shape[0] >= margins.DECOMPOSE_FROM
    parts = margins._decomposed(a)
    assert parts is not None and parts[2].shape[0] == 6  # the three double integrators' repeated 1
    b, c = rng.standard_normal((a.shape[0], 3)), rng.standard_normal((7, a.shape[0]))
    poles = np.linalg.eigvals(a)
    z = np.concatenate([_unit_circle(400), poles[np.abs(poles - 1) > 1e-3] / np.abs(poles[np.abs(poles - 1) > 1e-3])])
    got = margins._response(a, b, c, None, z)
    want = margins._dense_response(a, b, c, z)
    scale = np.max(np.abs(want), axis=(1, 2))
    assert np.max(np.max(np.abs(got - want), axis=(1, 2)) / scale) < 1e-9


def test_an_ill_conditioned_matrix_falls_back_to_the_dense_solve():
    """A non-diagonalisable block larger than the small dense block allows (a 70-state shift) is not decomposed:
    the dense solve answers, exactly as before."""
    a = np.diag(np.full(69, 0.5), -1) + 0.5 * np.eye(70)  # one Jordan block of 70 at z = 0.5
    assert margins._decompose(a) is None
    b, c = np.ones((70, 1)), np.ones((1, 70))
    z = _unit_circle(80)
    np.testing.assert_array_equal(margins._response(a, b, c, None, z), margins._dense_response(a, b, c, z))


def _queued_controller(rng, nr: int) -> Feedback:
    """A controller of ``nr`` states and a one-slot command queue (fb.queue's shift), 7 measurements."""
    ar = _sampled_modes(rng, (nr - 6) // 2)[:nr, :nr] * 0.9
    n = nr + 3
    a = np.zeros((n, n))
    a[:nr, :nr] = ar
    a[:nr, nr:] = rng.standard_normal((nr, 3))
    b = np.zeros((n, 7))
    b[:nr] = rng.standard_normal((nr, 7))
    c = np.zeros((3, n))
    c[:, :nr] = rng.standard_normal((3, nr)) / nr
    d = rng.standard_normal((3, 7))
    a[nr:] = c
    b[nr:] = d
    return Feedback(a, b, c, d, queue=(nr, 1))


def test_controller_response_at_a_large_controller_equals_the_solve_at_each_z(monkeypatch):
    """controller_response of a 100-state controller with a command queue: decomposed, equal to the solve of the
    n_r states at each z (DECOMPOSE_FROM raised: the code of before) to 1e-9."""
    rng = np.random.default_rng(5)
    fb = _queued_controller(rng, 100)
    z = _unit_circle(300)
    got = margins.controller_response(fb, z)
    monkeypatch.setattr(margins, "DECOMPOSE_FROM", 10**9)
    want = margins.controller_response(fb, z)
    assert np.max(np.abs(got - want)) / np.max(np.abs(want)) < 1e-9


@pytest.mark.parametrize("states", [40, 100])
def test_controller_response_holds_no_array_of_a_matrix_per_frequency(states):
    """At 12000 frequencies a controller of 40 (solved densely, in chunks) or 100 states (decomposed) keeps its
    peak below 160 MB (one (n_z, n_r, n_r) complex array: 307 MB at 40 states, 1.9 GB at 100)."""
    rng = np.random.default_rng(1)
    fb = _queued_controller(rng, states)
    z = _unit_circle(12000)
    margins.controller_response(fb, z[:100])  # the decomposition outside the measurement
    tracemalloc.start()
    try:
        margins.controller_response(fb, z)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 160e6


def test_momentum_energy_in_chunks_equals_one_map_over_the_run():
    """Equations.momentum_energy mapped in chunks of MOMENTUM_CHUNK (the last padded) gives the numbers of one
    map over all the samples, bit for bit (70 samples: two whole chunks and a padded one)."""
    import casadi as ca

    from flexsat import Spacecraft, solve_global_modes
    from flexsat.dynamics import equations
    from flexsat.model.reduced import reduced_model

    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 6)
    eq = equations.Equations(model, [])
    rng = np.random.default_rng(3)
    count, n = 70, 2 * (6 + model.n_modes)
    states = 1e-2 * rng.standard_normal((count, n))
    states[:, :3] = 0.0  # phi = 0: the attitude in the quaternions
    quats = rng.standard_normal((count, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    h, e = eq.momentum_energy(states, quats)
    fn = eq.function(ca, "system").map(count)
    h_all, e_all = fn(states.T, quats.T, model.mass, *[np.asarray(d) for d in eq.data])
    assert equations.MOMENTUM_CHUNK < count
    np.testing.assert_array_equal(h, np.array(h_all).T)
    np.testing.assert_array_equal(e, np.array(e_all).ravel())


def test_delay_split_from_the_decomposition_equals_the_expm_of_split_zoh(monkeypatch):
    """At 30 modes (66 design states, decomposed) the delay margin's split of the hold at a fraction f of the
    interval equals flexsat.model.reduced.split_zoh's (two expm of the augmented matrix) to 1e-9, without
    calling it (its ~700 calls were 14 of the 26 s of the margins at 96 modes)."""
    from flexsat.controllers.design import design_model

    from flexsat import Spacecraft, solve_global_modes
    from flexsat.model import reduced as reduced_module
    from flexsat.model.reduced import reduced_model, split_zoh

    dm = design_model(reduced_model(solve_global_modes(Spacecraft.table2(), 13, 9), 30), DT)
    assert dm.n_states >= margins.DECOMPOSE_FROM
    fractions = (0.013, 0.5, 0.97)
    want = [split_zoh(dm.a, dm.b, dm.dt, f)[1:] for f in fractions]

    def refused(*args, **kwargs):
        raise AssertionError("split_zoh called")

    monkeypatch.setattr(reduced_module, "split_zoh", refused)
    for f, (early, late) in zip(fractions, want, strict=True):
        d, got_late, got_early = margins.delay_split(dm, (2 + f) * DT)
        assert d == 2
        np.testing.assert_allclose(got_early, early, rtol=0, atol=1e-9 * np.abs(early).max())
        np.testing.assert_allclose(got_late, late, rtol=0, atol=1e-9 * np.abs(late).max())
