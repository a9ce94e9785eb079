"""Dask worker plugins of the study's local cluster (imported only where ``distributed`` is)."""
from __future__ import annotations

import signal
import threading

from distributed.diagnostics.plugin import WorkerPlugin


class IgnoreSigint(WorkerPlugin):
    """The worker process ignores SIGINT.

    A terminal's Ctrl-C reaches the whole process group, the local cluster's worker
    processes too; without this each prints a KeyboardInterrupt traceback. The study's
    client stops its workers itself when it closes the cluster.
    """

    name = "casmbs-ignore-sigint"

    def setup(self, worker):
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
