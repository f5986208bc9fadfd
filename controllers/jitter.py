"""Jitter predicted: the steady-state covariance, the power spectral density and the relative pointing error of a
stable sampled loop driven by white noise and sinusoids.

The loop x_k+1 = A x_k + sum_s B_s w_s,k (w_s,k unit white, the sources independent) has the steady-state
covariance P = sum_s P_s, each the solution of the discrete Lyapunov equation

    P_s = A P_s A' + B_s B_s'   (scipy.linalg.solve_discrete_lyapunov),

so an output y = C x has the variance C P C' and each source the share C P_s C'. The one-sided PSD of y_i,
sampled every dt, is

    S_i(f) = 2 dt sum_s |(C (z I - A)^-1 B_s)_i|^2,   z = exp(j 2 pi f dt), 0 <= f <= 1 / (2 dt),

whose integral over [0, 1 / (2 dt)] is (C P C')_ii. A sinusoidal input Re(G e^(j omega t)) is a line: its
response at the samples is the phasor Y = C (z I - A)^-1 G (z = e^(j omega dt)), variance |Y_i|^2 / 2 at f =
omega / (2 pi).

The relative pointing error over windows of length Dt (y minus its mean over the window that holds it, the
windows consecutive; the uniform-position-in-window average of the mean's removal) has

    sigma_RPE^2 = int S(f) (1 - sinc^2(pi f Dt)) df,   sinc(x) = sin(x) / x,

for a continuous error; sampled every dt, the window's mean of N = Dt / dt samples keeps (sin(pi f N dt) / (N sin(pi
f dt)))^2 instead of sinc^2 (:func:`window_sinc2`). Evaluated here as sigma^2 - int S(f) K(f) df (the Lyapunov
variance exact, only the low-passed part from the grid) plus each line's (|Y|^2 / 2) (1 - K(f_0)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["steady_covariance", "Spectrum", "modal_form", "output_spectrum", "line_response", "rpe_variance",
           "window_sinc2"]


def steady_covariance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P = A P A' + B B' (the steady-state covariance of x_k+1 = A x_k + B w_k, w_k unit white).

    Parameters
    ----------
    a : ndarray, shape (n, n)
        A stable loop (max |eig| < 1).
    b : ndarray, shape (n, m)
    """
    from scipy.linalg import solve_discrete_lyapunov

    p = solve_discrete_lyapunov(a, b @ b.T)
    return 0.5 * (p + p.T)


@dataclass(frozen=True)
class Spectrum:
    """One-sided PSDs of the outputs on a frequency grid.

    Attributes
    ----------
    frequency_hz : ndarray, shape (n_f,)
        From 0 to the Nyquist rate, Hz.
    psd : ndarray, shape (n_f, n_out)
        S_i(f), (output unit)^2 / Hz.
    """

    frequency_hz: np.ndarray
    psd: np.ndarray

    def integral(self, weight: np.ndarray | None = None) -> np.ndarray:
        """int S(f) w(f) df per output by the trapezoidal rule (w = 1 without ``weight``), shape (n_out,).

        Parameters
        ----------
        weight : ndarray, shape (n_f,), optional
        """
        y = self.psd if weight is None else self.psd * weight[:, None]
        return np.trapezoid(y, self.frequency_hz, axis=0)

    def cumulative(self) -> np.ndarray:
        """The cumulative integral int_0^f S df per output, shape (n_f, n_out) (its square root: the cumulative
        RMS)."""
        mid = 0.5 * (self.psd[1:] + self.psd[:-1]) * np.diff(self.frequency_hz)[:, None]
        return np.vstack([np.zeros((1, self.psd.shape[1])), np.cumsum(mid, axis=0)])


#: Above this condition number of A's eigenvectors (a defective A: a queue of delays is a nilpotent shift) the
#: spectrum is solved on A's Schur form instead.
MAX_MODAL_CONDITION = 1e8


def modal_form(a: np.ndarray):
    """A = V diag(lambda) V^-1, once: (lambda, V, V^-1), or None when V is ill-conditioned."""
    values, vectors = np.linalg.eig(a)
    if not np.linalg.cond(vectors) < MAX_MODAL_CONDITION:
        return None
    return values, vectors, np.linalg.inv(vectors)


def output_spectrum(a: np.ndarray, inputs: list[np.ndarray], c: np.ndarray, dt: float, omega: np.ndarray,
                    modal=()) -> Spectrum:
    """The one-sided PSDs of y = C x (the module docstring) at the frequencies ``omega`` (rad/s, in [0, pi / dt]),
    each input's summed: through A's eigenvectors (O(n) per frequency after one O(n^3) decomposition), or, when
    they are ill-conditioned (cond > :data:`MAX_MODAL_CONDITION`), by a triangular solve on A's complex Schur form
    per frequency (O(n^2)).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    inputs : list of ndarray
        Each B_s, shape (n, m_s).
    c : ndarray, shape (n_out, n)
    dt : float
        s.
    omega : ndarray
        rad/s.
    modal : tuple or None, optional
        :func:`modal_form` of ``a``, made already (None: use the Schur form).
    """
    modal = modal_form(a) if modal == () else modal
    z = np.exp(1j * np.asarray(omega, dtype=float) * dt)
    b = np.hstack(inputs)
    psd = np.zeros((z.size, c.shape[0]))
    if modal is not None:
        values, vectors, inverse = modal
        cv, wb = c @ vectors, inverse @ b
        resolvent = 1.0 / (z[:, None] - values[None, :])  # (n_f, n)
        for j in range(wb.shape[1]):
            psd += np.abs((resolvent * wb[:, j][None, :]) @ cv.T) ** 2
    else:
        from scipy.linalg import schur, solve_triangular

        t, q = schur(a.astype(complex), output="complex")
        qb, cq = q.conj().T @ b, c @ q
        eye = np.eye(a.shape[0])
        for i, zi in enumerate(z):
            x = solve_triangular(zi * eye - t, qb)
            psd[i] = np.sum(np.abs(cq @ x) ** 2, axis=1)
    return Spectrum(np.asarray(omega, dtype=float) / (2 * np.pi), 2.0 * dt * psd)


def line_response(a: np.ndarray, g: np.ndarray, c: np.ndarray, omega: float, dt: float) -> np.ndarray:
    """The phasor Y = C (z I - A)^-1 G at z = exp(j omega dt) of a sinusoidal input Re(G e^(j omega t)) sampled
    every dt, shape (n_out,) per column of G summed (the columns are one sinusoid's components).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    g : ndarray, shape (n, m), complex
    c : ndarray, shape (n_out, n)
    omega : float
        rad/s.
    dt : float
        s.
    """
    z = np.exp(1j * float(omega) * dt)
    x = np.linalg.solve(z * np.eye(a.shape[0]) - a, g.sum(axis=1))
    return c @ x


def window_sinc2(frequency_hz, window_s: float, dt: float | None = None):
    """The share of a component at f that the mean over windows of Dt keeps (averaged over the position in the
    window): sinc^2(pi f Dt), sinc(x) = sin(x) / x, for a continuous error; for one sampled every dt, the mean of
    N = Dt / dt samples, (sin(pi f N dt) / (N sin(pi f dt)))^2 (the Fejer kernel: what the run's windowed means
    keep; sinc^2 overstates a 2-sample window's RPE of white-ish noise by ~10 %, and tends to it as N grows),
    evaluated at f's alias in [-1 / (2 dt), 1 / (2 dt)] (the same for a whole N; 1 at multiples of the sample rate).

    Parameters
    ----------
    frequency_hz : float or ndarray
    window_s : float
        Dt, s.
    dt : float, optional
        The sample interval, s (None: continuous).
    """
    f = np.asarray(frequency_hz, dtype=float)
    if dt is None:
        return np.sinc(f * float(window_s)) ** 2  # numpy's sinc(x) = sin(pi x) / (pi x)
    alias = f - np.round(f * float(dt)) / float(dt)  # the samples' frequency, |f_a| <= 1 / (2 dt): no 0 / 0
    return (np.sinc(alias * float(window_s)) / np.sinc(alias * float(dt))) ** 2


def rpe_variance(variance: np.ndarray, spectrum: Spectrum, window_s: float, dt: float | None = None) -> np.ndarray:
    """sigma_RPE^2 = sigma^2 - int S(f) K(f) df per output (the module docstring; K = :func:`window_sinc2`, sampled
    every ``dt`` when given), >= 0.

    Parameters
    ----------
    variance : ndarray, shape (n_out,)
        sigma^2 (the Lyapunov equation's), whose PSD is ``spectrum``.
    spectrum : Spectrum
    window_s : float
        Dt, s.
    dt : float, optional
        The sample interval of the error whose windowed means are removed, s (None: continuous).
    """
    kept = spectrum.integral(window_sinc2(spectrum.frequency_hz, window_s, dt))
    return np.maximum(np.asarray(variance, dtype=float) - kept, 0.0)
