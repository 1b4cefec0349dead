"""Process pools that end with their caller: :func:`shutdown_pool` ends a
:class:`concurrent.futures.ProcessPoolExecutor` so that no worker process outlives it.

Shut down normally, a pool waits for its queued and running tasks.  Left through an exception
(SIGTERM or SIGHUP in the CLI raise :class:`quadhzd.errors.Terminated`, Ctrl-C a
``KeyboardInterrupt``, or an error), it cancels what is queued and terminates its workers
instead of waiting for their runs (seconds to minutes of simulation): without that, a killed
command leaves its forked workers alive, reparented, blocked on the pool's queue.
"""

from contextlib import contextmanager

GRACE = 2.0  # seconds a terminated worker gets before it is killed


def shutdown_pool(pool, abort=False):
    """Shut ``pool`` down; ``abort``: cancel its queued tasks and end its worker processes now
    (SIGTERM, then SIGKILL after :data:`GRACE` s) rather than wait for the running ones."""
    if pool is None:
        return
    if abort:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(GRACE)
            if p.is_alive():
                p.kill()
                p.join(GRACE)
    # the pool sees its dead workers (a broken pool) and joins them; or waits for the runs
    pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def process_pool(*args, **kwargs):
    """A ``ProcessPoolExecutor(*args, **kwargs)`` as a context manager that ends its workers
    (:func:`shutdown_pool` with ``abort``) when its block is left through an exception."""
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(*args, **kwargs)
    try:
        yield pool
    except BaseException:
        shutdown_pool(pool, abort=True)
        raise
    shutdown_pool(pool)
