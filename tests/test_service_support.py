"""Helpers for the service tests: real Dask scheduler/worker processes and a real ``technomap serve``.

The command lines below are the canonical ones: ``deploy/`` uses exactly these (with its
own host, port and addresses), and ``tests/test_deploy.py`` checks that it does.
No tests live here.
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

#: the commands the tests run locally and deploy/ runs in containers / on nodes
SCHEDULER_CMD = "dask scheduler --host {host} --port {port}"
WORKER_CMD = "dask worker {scheduler} --nthreads 1 --name {name}"
API_CMD = "technomap serve --host {host} --port {port} --data {data} --scheduler {scheduler}"
HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _env(extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TECHNOMAP_") and k != "DASK_SCHEDULER_ADDRESS"}
    env["MPLBACKEND"] = "Agg"
    env.update(extra or {})
    return env


class DaskProcesses:
    """``dask scheduler`` plus ``n`` single-threaded ``dask worker`` processes on loopback."""

    def __init__(self, workdir: Path, n_workers: int = 2):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.address = f"tcp://{HOST}:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        self.n_workers = n_workers

    def _spawn(self, cmd: str, log: str) -> subprocess.Popen:
        out = open(self.workdir / log, "wb")
        # own session: SIGSTOP/SIGCONT/SIGKILL reach the nanny and its worker process together
        p = subprocess.Popen(cmd.split(), cwd=self.workdir, env=_env(), stdout=out, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def start(self) -> "DaskProcesses":
        self._spawn(SCHEDULER_CMD.format(host=HOST, port=self.port), "scheduler.log")
        for i in range(self.n_workers):
            self.workers.append(self._spawn(WORKER_CMD.format(scheduler=self.address, name=f"worker-{i}"),
                                            f"worker-{i}.log"))
        from distributed import Client

        with Client(self.address, timeout="60s") as c:
            c.wait_for_workers(self.n_workers, timeout=90)
        return self

    def signal_workers(self, sig) -> None:
        for p in self.workers:
            os.killpg(p.pid, sig)

    def idle(self) -> bool:
        from distributed import Client

        with Client(self.address, timeout="30s") as c:
            return not any(c.processing().values())

    def stop(self) -> None:
        for p in reversed(self.procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGCONT)
                os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 3.0  # teardown: what still runs a leftover task is killed
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)


class Service:
    """A real ``technomap serve`` process on loopback."""

    def __init__(self, data: Path, scheduler: str | None = None, env: dict | None = None, port: int | None = None,
                 token: str | None = None, extra_args: tuple = (), name: str | None = None,
                 data_url: str | None = None):
        self.data, self.scheduler, self.token = Path(data), scheduler, token
        self.data_url = data_url  # --data on object storage (self.data then only holds the logs)
        self.name = name or self.data.name  # of the log files: two replicas may share one data root
        self.port = port or free_port()
        self.url = f"http://{HOST}:{self.port}"
        self.env = _env(env)
        if token:
            self.env["TECHNOMAP_TOKEN"] = token
        self.extra_args = tuple(extra_args)
        self.proc: subprocess.Popen | None = None
        self.starts = 0

    def command(self) -> list[str]:
        data = self.data_url or self.data
        if self.scheduler:
            cmd = API_CMD.format(host=HOST, port=self.port, data=data, scheduler=self.scheduler).split()
        else:
            cmd = ["technomap", "serve", "--host", HOST, "--port", str(self.port), "--data", str(data)]
        return cmd + list(self.extra_args)

    def start(self, timeout: float = 90) -> "Service":
        self.data.mkdir(parents=True, exist_ok=True)
        self.starts += 1
        log = open(self.data.parent / f"{self.name}-serve-{self.starts}.log", "wb")
        self.proc = subprocess.Popen(self.command(), env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"technomap serve exited with {self.proc.returncode}:\n{self.log()}")
            try:
                if httpx.get(self.url + "/health", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"technomap serve did not come up in {timeout} s:\n{self.log()}")

    def log(self) -> str:
        path = self.data.parent / f"{self.name}-serve-{self.starts}.log"
        return path.read_text(errors="replace")[-4000:] if path.exists() else ""

    def http(self, token: str | None = "default") -> httpx.Client:
        tok = self.token if token == "default" else token
        headers = {"Authorization": f"Bearer {tok}"} if tok else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60)

    def kill(self) -> None:
        """SIGKILL, no cleanup (the embedded-cluster case would also lose its workers)."""
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        os.kill(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        # an embedded LocalCluster's processes share the session; make sure none outlive the test
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)


def db_env(job_db) -> dict:
    """The service environment for the ``job_db`` fixture: nothing for SQLite, the URL for Postgres."""
    return {"TECHNOMAP_DATABASE_URL": job_db} if isinstance(job_db, str) else {}


def submit_until_blocks(http: httpx.Client, spec: dict, blocks: int = 3, timeout: float = 300) -> dict:
    """POST ``spec`` and poll until ``blocks`` of its blocks are done; the job record then."""
    job_id = http.post("/campaigns", json=spec).json()["id"]
    deadline = time.monotonic() + timeout
    while (job := http.get(f"/jobs/{job_id}").json())["done_blocks"] < blocks:
        assert time.monotonic() < deadline, job
        time.sleep(0.02)
    return job


def settle_done(read_done, timeout: float = 90, quiet: float = 3.0):
    """The indices of the done flags once they stop changing for ``quiet`` s: after a SIGKILL of the
    service, tasks the scheduler forgot with the dead client may still be finishing in a worker
    thread (Dask does not interrupt running tasks). ``read_done()`` gives the flags."""
    import numpy as np

    done, since, deadline = None, time.monotonic(), time.monotonic() + timeout
    while time.monotonic() - since < quiet:
        now = np.flatnonzero(read_done())
        if done is None or not np.array_equal(now, done):
            done, since = now, time.monotonic()
        assert time.monotonic() < deadline, "done flags still changing"
        time.sleep(0.2)
    return done


def small_spec(nights: int = 3, channels: int = 100, seed: int = 0, **observation) -> dict:
    """The dashboard's example spec (distant observer), made smaller/larger for tests."""
    from mission.campaign.spec import dump_spec, example_spec
    import json

    spec = json.loads(dump_spec(example_spec("distant"), "json"))
    spec["observation"].update({"nights": nights, "channels": channels, **observation})
    spec["seed"] = seed
    spec["inversion"]["lmax"] = 4
    return spec


def submit_concurrently(service: "Service", n: int, threads: int, seed0: int, **spec) -> list[str]:
    """``n`` POST /campaigns from ``threads`` threads (each its own connection); the job ids."""
    import concurrent.futures

    def submit(i):
        with service.http() as h:
            r = h.post("/campaigns", json=small_spec(seed=seed0 + i, **spec))
            assert r.status_code == 201, r.text
            return r.json()["id"]

    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        return list(pool.map(submit, range(n)))


def wait_job(http: httpx.Client, job_id: str, states=("done", "failed", "cancelled"), timeout: float = 180) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = http.get(f"/jobs/{job_id}").json()
        if job["state"] in states:
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} still {job['state']} after {timeout} s: {job}")


def read_group(store: Path, group: str | None, name: str):
    import numpy as np
    import zarr

    g = zarr.open_group(str(store), mode="r", zarr_format=3)
    arr = g[name] if group is None else g[group][name]
    return np.asarray(arr[...])


PYTHON = sys.executable
