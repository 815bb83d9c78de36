"""Dask client construction for the CLI and the service (library code takes a client in)."""
from __future__ import annotations

import contextlib
import os


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, n_workers: int = 2, quiet: bool = False):
    """Yield a ``distributed.Client``: to ``scheduler`` (or ``$DASK_SCHEDULER_ADDRESS``),
    else to an embedded ``LocalCluster`` of ``n_workers`` single-threaded processes bound to
    127.0.0.1. The same code path runs on both.
    """
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        with Client(address, timeout="30s") as client:
            yield client
        return
    # a dead worker's finished tasks rerun; allow a few deaths before a task is declared failed
    with dask.config.set({"distributed.scheduler.allowed-failures": 5}):
        with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address="127.0.0.1:0", silence_logs=40) as cluster, Client(cluster) as client:
            yield client
