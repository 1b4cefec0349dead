"""Bezier polynomials for time-based virtual constraints (the desired outputs B_v(t) of paper eq. 3).

``B(tau) = sum_k alpha[:, k] * C(M, k) * tau**k * (1 - tau)**(M - k)`` with ``alpha`` of shape
``(n_outputs, M + 1)`` and the phase ``tau = (t - t_v) / T_v`` in [0, 1].  The functions work on
numpy arrays and on CasADi symbols alike (they only use arithmetic), so the optimizer and the
numeric controller share one definition.
"""

from math import comb

import numpy as np


def _basis(tau, degree):
    return [comb(degree, k) * tau**k * (1 - tau) ** (degree - k) for k in range(degree + 1)]


def bezier(alpha, tau):
    """Value of the Bezier polynomial with coefficients ``alpha`` (n, M+1) at phase ``tau``."""
    degree = alpha.shape[1] - 1
    b = _basis(tau, degree)
    out = alpha[:, 0] * b[0]
    for k in range(1, degree + 1):
        out = out + alpha[:, k] * b[k]
    return out


def derivative_coefficients(alpha):
    """Coefficients (n, M) of dB/dtau, itself a Bezier polynomial of degree M - 1."""
    degree = alpha.shape[1] - 1
    if degree == 0:
        return alpha[:, :1] * 0
    return degree * (alpha[:, 1:] - alpha[:, :-1])


def bezier_dtau(alpha, tau, order=1):
    """``order``-th derivative of the Bezier polynomial with respect to the phase ``tau``."""
    for _ in range(order):
        alpha = derivative_coefficients(alpha)
    return bezier(alpha, tau)


def bezier_time(alpha, t, duration):
    """(B, dB/dt, d2B/dt2) at local time ``t`` of a domain of length ``duration``."""
    tau = t / duration
    return (
        bezier(alpha, tau),
        bezier_dtau(alpha, tau, 1) / duration,
        bezier_dtau(alpha, tau, 2) / duration**2,
    )


def basis_matrix(tau, degree, order=0):
    """(N, degree+1) matrix whose row i times the coefficients gives d^order B/dtau^order at tau[i].

    Vectorized over phases; used wherever many phases share one set of coefficients (the
    collocation points of the NLP, a playback reference).
    """
    tau = np.atleast_1d(np.asarray(tau, dtype=float))[:, None]
    n = degree - order
    if n < 0:
        return np.zeros((tau.shape[0], degree + 1))
    k = np.arange(n + 1)
    b = np.array([comb(n, i) for i in k], dtype=float) * tau**k * (1 - tau) ** (n - k)
    zero = np.zeros((tau.shape[0], 1))
    for _ in range(order):  # d/dtau sum c_k b_k^(n) = n sum (c_{k+1} - c_k) b_k^(n-1)
        b = np.hstack([zero, b]) - np.hstack([b, zero])
    return b * float(np.prod(np.arange(degree, degree - order, -1)))


def fit_bezier(tau, values, degree):
    """Least-squares Bezier coefficients (n, degree+1) through samples ``values`` (K, n) at ``tau``."""
    tau = np.asarray(tau, dtype=float)
    basis = np.stack(_basis(tau, degree), axis=1)  # (K, M+1)
    coef, *_ = np.linalg.lstsq(basis, np.asarray(values, dtype=float), rcond=None)
    return coef.T
