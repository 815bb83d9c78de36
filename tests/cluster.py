"""Start a real Dask scheduler and workers as separate processes on loopback (for tests).

The command lines are the ones deploy/ uses: ``dask scheduler --host H --port P`` and
``dask worker tcp://H:P --nthreads 1``.
"""
from __future__ import annotations

import os
import socket
import subprocess
import time


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scheduler_cmd(port: int) -> list[str]:
    return ["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"]


def worker_cmd(address: str, name: str, nanny: bool = True) -> list[str]:
    cmd = ["dask", "worker", address, "--nthreads", "1", "--name", name, "--no-dashboard"]
    return cmd + ([] if nanny else ["--no-nanny"])


class LocalProcessCluster:
    """A scheduler plus ``n`` worker processes; ``kill_worker`` SIGKILLs one of them."""

    def __init__(self, n_workers: int = 2, nanny: bool = False):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "5",
               "DASK_DISTRIBUTED__DEPLOY__LOST_WORKER_TIMEOUT": "5s"}
        log = subprocess.DEVNULL
        self.scheduler = subprocess.Popen(scheduler_cmd(self.port), stdout=log, stderr=log, env=env)
        self.workers = [subprocess.Popen(worker_cmd(self.address, f"w{i}", nanny), stdout=log, stderr=log, env=env)
                        for i in range(n_workers)]
        self.n_workers = n_workers

    def client(self, timeout=60):
        from distributed import Client

        deadline = time.time() + timeout
        while True:
            try:
                c = Client(self.address, timeout="5s")
                c.wait_for_workers(self.n_workers, timeout=timeout)
                return c
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.5)

    def kill_worker(self, i: int = 0):
        self.workers[i].kill()

    def close(self):
        """SIGTERM everything, then SIGKILL what has not exited after 3 s in all: a worker still
        running a leftover task ignores the TERM until it ends (teardowns of 10-20 s before)."""
        for p in self.workers + [self.scheduler]:
            if p.poll() is None:
                p.terminate()
        deadline = time.monotonic() + 3.0
        for p in self.workers + [self.scheduler]:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def wait_until_settled(client, prefix: str, timeout: float = 120.0) -> None:
    """Block until no worker still runs or holds a task whose key starts with ``prefix``.

    A cancelled future stops the scheduler from caring, not the worker: a task that was already
    executing runs to the end (and writes what it writes). Reading a store right after a cancel
    races those tasks; reading it after this returns does not.
    """

    def busy(dask_worker, prefix=prefix):
        return [str(k) for k, ts in dask_worker.state.tasks.items() if str(k).startswith(prefix)
                and ts.state not in ("memory", "released", "forgotten", "error")]

    deadline = time.time() + timeout
    while any(client.run(busy).values()):
        if time.time() > deadline:
            raise TimeoutError(f"tasks {prefix}* still running after {timeout} s")
        time.sleep(0.2)
