"""The worker plugin a library build's local Dask cluster runs in every worker: it keeps one
shutdown message of Dask's out of the build's output (:class:`QuietShutdown`)."""

from __future__ import annotations

import logging

from distributed.diagnostics.plugin import WorkerPlugin

HEARTBEAT_LOST = "Failed to communicate with scheduler during heartbeat"


class _ClosedSchedulerHeartbeat(logging.Filter):
    """Drops one worker log record: the heartbeat that finds the scheduler's connection closed
    (``CommClosedError``, an ``OSError``), which is how a local cluster's worker sees the
    scheduler go first when a build is stopped (SIGTERM, Ctrl-C); under load it printed a
    traceback after ``quadhzd: terminated``.  A heartbeat that fails any other way is kept."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        closed = exc is not None and type(exc).__name__ in ("CommClosedError", "StreamClosedError")
        return not (closed and record.getMessage().startswith(HEARTBEAT_LOST))


class QuietShutdown(WorkerPlugin):
    """A Dask worker plugin (``Client.register_plugin``) installing
    :class:`_ClosedSchedulerHeartbeat` on the worker's logger in every worker of the local
    cluster a build starts (idle ones included)."""

    name = "quadhzd-quiet-shutdown"

    def setup(self, worker=None):
        log = logging.getLogger("distributed.worker")
        if not any(isinstance(f, _ClosedSchedulerHeartbeat) for f in log.filters):
            log.addFilter(_ClosedSchedulerHeartbeat())

    def teardown(self, worker=None):
        pass
