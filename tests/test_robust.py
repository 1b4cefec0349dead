"""The l2-gain certificate and the robust BMI steps (stability.core.bmi) against the
frequency response: the bounded-real lemma's gain at rate r is the largest singular value of
C (zI - A)^-1 B on the circle |z| = r, computed here by a sweep that knows nothing of LMIs."""

import numpy as np
import pytest

from quadhzd.stability.core.bmi import certified_gain, gain_bound, least_feedback, robust_stabilize, robust_step


def sweep_gain(A, B, r=1.0, C=None, samples=4000):
    n = A.shape[0]
    C = np.eye(n) if C is None else C
    zs = r * np.exp(1j * np.linspace(0.0, np.pi, samples))
    return max(np.linalg.svd(C @ np.linalg.solve(z * np.eye(n) - A, B), compute_uv=False)[0]
               for z in zs)


def random_system(seed, n=6, m=2, rho=0.8):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= rho / max(abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m))


@pytest.mark.parametrize("rate", [1.0, 0.9])
def test_gain_bound_is_the_frequency_response_peak(rate):
    A, B = random_system(1)
    gamma, P = gain_bound(A, B, rate, solver="CLARABEL")
    peak = sweep_gain(A, B, rate)
    assert P is not None and np.all(np.linalg.eigvalsh(P) > 0)
    assert gamma >= peak * (1 - 1e-3)  # a certificate never claims less than the truth
    assert gamma <= peak * 1.02  # and the SDP finds the tight one
    assert certified_gain(A, B, P, rate) == pytest.approx(gamma)


def test_gain_bound_refuses_a_rate_below_the_spectral_radius():
    A, B = random_system(2, rho=0.95)
    gamma, P = gain_bound(A, B, 0.9, solver="CLARABEL")
    assert gamma == np.inf and P is None
    assert certified_gain(A, B, np.eye(6), 0.5) == np.inf


def test_one_certificate_for_two_maps_bounds_both():
    A1, B = random_system(3, rho=0.7)
    A2 = A1 + 0.1 * np.random.default_rng(4).standard_normal(A1.shape)
    gamma, P = gain_bound(np.stack([A1, A2]), np.stack([B, B]), 1.0, solver="CLARABEL")
    assert gamma >= max(sweep_gain(A1, B), sweep_gain(A2, B)) * (1 - 1e-3)
    assert gamma == pytest.approx(max(certified_gain(A1, B, P, 1.0),
                                      certified_gain(A2, B, P, 1.0)))


def linear_family(seed, n=6, m=2, p=4):
    rng = np.random.default_rng(seed)
    A0, B0 = random_system(seed, n, m, rho=0.75)
    dA = 0.1 * rng.standard_normal((p, n, n))
    dB = 0.3 * rng.standard_normal((p, n, m))

    def evaluate(xi, sensitivities=True):
        xi = np.asarray(xi, float)
        A = A0 + np.tensordot(xi, dA, axes=1)
        B = B0 + np.tensordot(xi, dB, axes=1)
        return A, (dA if sensitivities else None), B, (dB if sensitivities else None)
    return evaluate, p


def test_robust_step_lowers_the_gain_of_the_linear_model():
    evaluate, p = linear_family(5)
    A, dA, B, dB = evaluate(np.zeros(p))
    g0, P = gain_bound(A, B, 1.0, solver="CLARABEL")
    step = robust_step(A, dA, B, dB, P, radius=0.5, rate=1.0, solver="CLARABEL")
    assert 0 < np.linalg.norm(step.delta) <= 0.5 + 1e-12
    assert step.gain_model < 0.95 * g0
    A1, _, B1, _ = evaluate(step.delta, False)  # the family is linear: the model is the truth
    assert sweep_gain(A1, B1) <= step.gain_model * (1 + 1e-6)


def test_robust_stabilize_descends_to_a_lower_true_gain():
    evaluate, p = linear_family(6)
    A, _, B, _ = evaluate(np.zeros(p), False)
    res = robust_stabilize(evaluate, np.zeros(p), 1.0, max_iter=4, radius0=0.3,
                           solver="CLARABEL")
    assert res.success and res.gain < 0.9 * res.gain_initial
    assert res.gain_initial == pytest.approx(sweep_gain(A, B), rel=0.02)
    A1, _, B1, _ = evaluate(res.xi, False)
    assert sweep_gain(A1, B1) <= res.gain * (1 + 1e-3)
    assert all(a >= b for a, b in zip(res.gain_history, res.gain_history[1:]))


def test_robust_stabilize_says_when_the_rate_is_not_certified():
    evaluate, p = linear_family(7)
    res = robust_stabilize(evaluate, np.zeros(p), 0.5, solver="CLARABEL")
    assert not res.success and res.gain == np.inf and "lower the spectral radius" in res.message


# ----------------------------------------------------------------------------- least feedback
def test_least_feedback_finds_the_smallest_parameters_that_keep_the_rate():
    """Two diagonal maps that share two parameters: their common rate is the largest |entry|,
    so the smallest parameters with every entry within the goal rate are known in closed form
    (a brute-force grid agrees); the descent finds them from a far larger stabilizing start."""
    a = np.array([[1.5, 0.4], [0.3, 1.2]])  # map k: diag(a[k] - xi)

    def evaluate(xi):
        xi = np.asarray(xi, float)
        A = np.stack([np.diag(a[k] - xi) for k in range(2)])
        dA = np.stack([np.stack([-np.diag(np.eye(2)[j]) for j in range(2)]) for _ in range(2)])
        return A, dA

    target, goal = 0.9, 0.97
    r = goal * target
    expected = np.maximum(a.max(axis=0) - r, 0.0)  # 1.5 - r, 1.2 - r
    g = np.linspace(0.0, 1.5, 301)
    X1, X2 = np.meshgrid(g, g)
    ok = np.maximum.reduce([np.abs(a[k, 0] - X1) for k in range(2)]
                           + [np.abs(a[k, 1] - X2) for k in range(2)]) <= r + 1e-12
    best = np.argmin(np.where(ok, X1**2 + X2**2, np.inf))
    assert np.allclose([X1.flat[best], X2.flat[best]], expected, atol=0.006)
    res = least_feedback(evaluate, [1.1, 1.0], target, goal_factor=goal, solver="CLARABEL")
    assert res.success and res.rate < target
    assert np.allclose(res.xi, expected, atol=2e-3)
    assert res.norm_history[0] > res.norm_history[-1]


def test_least_feedback_accepts_only_steps_the_true_map_certifies():
    """A map whose linear model is optimistic (a quadratic term it does not see): every accepted
    iterate is certified by the true map below the target, and the norm never grows."""
    def evaluate(xi):
        x = float(np.asarray(xi).reshape(-1)[0])
        A = np.array([[1.6 - x + 0.8 * (1.2 - x) ** 2, 0.3], [0.0, 0.5]])
        dA = np.array([[[-1.0 - 1.6 * (1.2 - x), 0.0], [0.0, 0.0]]])
        return A, dA

    res = least_feedback(evaluate, [1.2], 0.9, solver="CLARABEL")
    assert res.success
    assert all(e["rate_true"] < 0.9 for e in res.log if e["accepted"])
    assert np.all(np.diff(res.norm_history) < 0)
    assert max(abs(np.linalg.eigvals(evaluate(res.xi)[0]))) < 0.9


def test_least_feedback_refuses_a_start_that_is_not_certified():
    def evaluate(xi):
        return np.array([[1.5 - float(np.asarray(xi)[0])]]), np.array([[[-1.0]]])

    res = least_feedback(evaluate, [0.2], 0.9, solver="CLARABEL")
    assert not res.success and "not below the target" in res.message
    assert np.allclose(res.xi, [0.2])
