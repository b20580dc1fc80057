"""Dask plugins of the suite's local cluster (imported only where a cluster starts: Dask is heavy)."""

from __future__ import annotations

import logging

from distributed.diagnostics.plugin import WorkerPlugin


class QuietCancellations(WorkerPlugin):
    """The worker's state machine logs, as a warning, each task cancelled while it ran ("Async instruction ...
    ended with CancelledError", that logger's only warning): what a stopping study or set does to the frames
    in flight, so that on a Ctrl-C the user saw one such line per worker about frames that are rendered again
    on the next run. Its errors still print."""

    name = "vtcsuite-quiet-cancellations"

    def setup(self, worker):
        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
