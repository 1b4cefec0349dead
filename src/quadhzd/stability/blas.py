"""One BLAS thread for the numeric cores that make many small matrix products.

The Poincare layer evaluates Jacobians and sensitivities as thousands of products and solves of
36 x 36 matrices (batched ``matmul`` of ``(p, 36, 36)`` stacks, LU solves with 36-72 right-hand
sides).  The OpenBLAS builds that numpy and scipy ship start one thread per core; for these sizes
the threads cost more than they give, and when another process holds a core (a second test
worker, a parallel region estimate, a shared machine) they spin against it.

:func:`single_threaded` limits every loaded BLAS to one thread (``threadpoolctl``) for the
duration of a call and restores the previous counts afterwards.  The results do not depend on the
thread count beyond the last bits of a floating-point reduction.  The limit is process-wide: two
threads of one process that run the stability layer at once share it (the first to finish
restores the count while the other still runs); run such work in processes instead, as the
library builds do (one thread per worker).
"""

from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits

__all__ = ["single_threaded"]


def single_threaded(fn):
    """Decorator: run ``fn`` with one BLAS thread (see module docstring)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper
