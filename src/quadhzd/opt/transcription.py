"""Collocation transcriptions behind one interface (swap them to compare discretizations).

A transcription places the decision points of a domain of duration T split into N intervals,
gives their quadrature weights, and writes the integration defects of x' = f given the states
X[k] and derivatives F[k] at those points.  States are (q, dq) and derivatives (dq, ddq), with
ddq a decision variable at every point, so the defects are linear in the variables for a fixed
duration.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Transcription:
    name = "base"
    order = 0

    def n_points(self, n_intervals: int) -> int:
        raise NotImplementedError

    def taus(self, n_intervals: int) -> np.ndarray:
        """Phase tau in [0, 1] of each decision point."""
        return np.linspace(0.0, 1.0, self.n_points(n_intervals))

    def weights(self, n_intervals: int) -> np.ndarray:
        """Quadrature weights w (sum 1): integral of g over the domain ~ T * sum(w * g(points))."""
        raise NotImplementedError

    def defects(self, X, F, T):
        """Defect matrix (must vanish) for states X and derivatives F, one column per point."""
        raise NotImplementedError


class Trapezoidal(Transcription):
    """x[k+1] - x[k] = h/2 (f[k] + f[k+1]); second-order accurate."""

    name = "trapezoidal"
    order = 2

    def n_points(self, n):
        return n + 1

    def weights(self, n):
        w = np.full(n + 1, 1.0 / n)
        w[[0, -1]] *= 0.5
        return w

    def defects(self, X, F, T):
        n = X.shape[1] - 1
        h = T / n
        return X[:, 1:] - X[:, :-1] - 0.5 * h * (F[:, 1:] + F[:, :-1])


class HermiteSimpson(Transcription):
    """Separated Hermite-Simpson: points 0, 1/2, 1, ... (2N+1); fourth-order accurate.

    x[m] = (x[k] + x[k+1])/2 + h/8 (f[k] - f[k+1]),  x[k+1] - x[k] = h/6 (f[k] + 4 f[m] + f[k+1]).
    """

    name = "hermite_simpson"
    order = 4

    def n_points(self, n):
        return 2 * n + 1

    def weights(self, n):
        w = np.zeros(2 * n + 1)
        for k in range(n):
            w[2 * k] += 1.0
            w[2 * k + 1] += 4.0
            w[2 * k + 2] += 1.0
        return w / (6.0 * n)

    def defects(self, X, F, T):
        n = (X.shape[1] - 1) // 2
        h = T / n
        a, m, b = slice(0, 2 * n - 1, 2), slice(1, 2 * n, 2), slice(2, 2 * n + 1, 2)
        mid = X[:, m] - 0.5 * (X[:, a] + X[:, b]) - h / 8.0 * (F[:, a] - F[:, b])
        simpson = X[:, b] - X[:, a] - h / 6.0 * (F[:, a] + 4.0 * F[:, m] + F[:, b])
        return ca.vertcat(mid, simpson)


TRANSCRIPTIONS = {"hermite_simpson": HermiteSimpson, "trapezoidal": Trapezoidal}


def get_transcription(name) -> Transcription:
    if isinstance(name, Transcription):
        return name
    if name not in TRANSCRIPTIONS:
        raise ValueError(f"transcription: unknown '{name}' (expected one of {', '.join(TRANSCRIPTIONS)})")
    return TRANSCRIPTIONS[name]()
