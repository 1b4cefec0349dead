"""The one finite-difference harness of the test suite (central differences, scaled steps)."""

import numpy as np


def central_jacobian(fun, x, rel_step=1e-6):
    """d fun / d x by central differences; the step is scaled to each coordinate's size."""
    x = np.asarray(x, dtype=float)
    f0 = np.atleast_1d(np.asarray(fun(x), dtype=float)).ravel()
    jac = np.zeros((f0.size, x.size))
    for i in range(x.size):
        h = rel_step * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        jac[:, i] = (np.ravel(fun(xp)) - np.ravel(fun(xm))) / (2 * h)
    return jac


def assert_close_rel(actual, expected, rtol, what=""):
    """max |a - e| <= rtol * max(1, max |e|): a relative test that cannot hide large errors."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    scale = max(1.0, float(np.abs(expected).max(initial=0.0)))
    err = float(np.abs(actual - expected).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: max error {err:.3e} > {rtol:.1e} * {scale:.3e}"
