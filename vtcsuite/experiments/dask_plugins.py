"""Dask plugins of the suite's local cluster (imported only where a cluster starts: Dask is heavy)."""

from __future__ import annotations

import logging
import signal
import threading

from distributed.diagnostics.plugin import WorkerPlugin


class QuietWorkers(WorkerPlugin):
    """How the local cluster's workers take a stop, so that a user who pressed Ctrl-C reads one line:

    - SIGINT is ignored. A Ctrl-C in a terminal goes to the whole process group, and each worker process
      printed a 25-line ``KeyboardInterrupt`` traceback while the job, which got the same signal, was already
      stopping them (as the engine's own workers do, :func:`vtcsuite.render.job._worker_init`).
    - The worker's state machine logs, as a warning, each task cancelled while it ran ("Async instruction ...
      ended with CancelledError", that logger's only warning): what a stopping study or set does to the frames
      in flight, rendered again on the next run. Its errors still print.
    """

    name = "vtcsuite-quiet-workers"

    def setup(self, worker):
        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
