"""A real S3-compatible HTTP server on loopback for tests: moto's standalone server.

``python -m moto.server -H 127.0.0.1 -p PORT`` runs as its own process (its own empty working
directory), and the code under test reaches it over HTTP through s3fs/botocore exactly as
it would reach AWS or MinIO: only the endpoint and the credentials (environment) differ.

``MotoServer(auth=True)`` starts a server that checks credentials
(moto's ``INITIAL_NO_AUTH_ACTION_COUNT``): after the first request (the fixture's own
``create_bucket``), any access key it does not know is refused with 403, as AWS refuses
denied credentials.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MotoServer:
    """One moto S3 server process; :attr:`env` is what a client or worker needs to use it."""

    def __init__(self, auth: bool = False, buckets=("technomap",)):
        self.port = _free_port()
        self.endpoint = f"http://127.0.0.1:{self.port}"
        self.env = {"AWS_ENDPOINT_URL": self.endpoint, "AWS_ACCESS_KEY_ID": "testing",
                    "AWS_SECRET_ACCESS_KEY": "testing", "AWS_REGION": "us-east-1",
                    "AWS_DEFAULT_REGION": "us-east-1", "TECHNOMAP_S3_ENDPOINT_URL": self.endpoint}
        self.cwd = tempfile.mkdtemp(prefix="moto-")
        server_env = {k: v for k, v in os.environ.items() if not k.startswith(("AWS_", "TECHNOMAP_S3_"))}
        if auth:
            server_env["INITIAL_NO_AUTH_ACTION_COUNT"] = str(len(buckets))
        self.proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(self.port)],
                                     cwd=self.cwd, env=server_env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.time() + 30
        while True:
            try:
                urllib.request.urlopen(f"{self.endpoint}/moto-api/", timeout=2).read()
                break
            except Exception:  # noqa: BLE001 - not listening yet
                if self.proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError(f"moto server on {self.endpoint} did not start")
                time.sleep(0.2)
        for b in buckets:
            self.client().create_bucket(Bucket=b)

    def client(self):
        """A plain boto3 client (the outside view of the server, independent of s3fs)."""
        import boto3

        return boto3.client("s3", endpoint_url=self.endpoint, aws_access_key_id="testing",
                            aws_secret_access_key="testing", region_name="us-east-1")

    def objects(self, bucket: str, prefix: str = "") -> dict:
        """``{key: bytes}`` of every object under ``prefix``, read with boto3."""
        c = self.client()
        out = {}
        for page in c.get_paginator("list_objects_v2").paginate(Bucket=bucket, Prefix=prefix):
            for o in page.get("Contents", []):
                out[o["Key"]] = c.get_object(Bucket=bucket, Key=o["Key"])["Body"].read()
        return out

    def stored_keys(self) -> list[str]:
        """Every object key of every bucket, from moto's own state (``/moto-api/data.json``):
        readable even on a server that denies our credentials."""
        import json

        data = json.loads(urllib.request.urlopen(f"{self.endpoint}/moto-api/data.json", timeout=10).read())
        return sorted(f"{b['name']}/{k}" for b in data.get("s3", {}).get("FakeBucket", []) for k in b.get("keys", {}))

    def close(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        import shutil

        shutil.rmtree(self.cwd, ignore_errors=True)


from cluster import LocalProcessCluster  # noqa: E402 - tests/ is on sys.path


class IsolatedCluster(LocalProcessCluster):
    """A real ``dask scheduler`` and ``dask worker`` processes, each started in its own new, empty
    working directory with the S3 settings ``env`` and nothing else of the test: no path into
    the test's temporary directory is ever given to them, so any task that touched a local path
    (``os.path.abspath``, a temporary file, the working directory) would write into its own
    empty directory, and :meth:`stray_files` would list it.
    """

    def __init__(self, env: dict, n_workers: int = 2):  # noqa: D107 - not LocalProcessCluster's: own cwd and env
        from cluster import free_port, scheduler_cmd, worker_cmd

        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        pythonpath = os.pathsep.join(os.path.abspath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                                     if p)
        base = {k: v for k, v in os.environ.items() if not k.startswith(("AWS_", "TECHNOMAP_S3_"))}
        self.env = {**base, **env, "PYTHONPATH": pythonpath, "MPLBACKEND": "Agg",
                    "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "5",
                    "DASK_DISTRIBUTED__DEPLOY__LOST_WORKER_TIMEOUT": "5s"}
        self.dirs = [tempfile.mkdtemp(prefix="tm-sched-")] + [tempfile.mkdtemp(prefix=f"tm-w{i}-")
                                                               for i in range(n_workers)]
        log = subprocess.DEVNULL
        self.scheduler = subprocess.Popen(scheduler_cmd(self.port), cwd=self.dirs[0], env=self.env, stdout=log,
                                          stderr=log)
        self.workers = [subprocess.Popen(worker_cmd(self.address, f"w{i}", nanny=False), cwd=self.dirs[i + 1],
                                         env=self.env, stdout=log, stderr=log) for i in range(n_workers)]
        self.n_workers = n_workers

    def replace_worker(self, i: int):
        """Start a new worker ``i`` (after a kill) in a new empty directory."""
        from cluster import worker_cmd

        self.dirs.append(tempfile.mkdtemp(prefix=f"tm-w{i}b-"))
        self.workers[i] = subprocess.Popen(worker_cmd(self.address, f"w{i}b", nanny=False), cwd=self.dirs[-1],
                                           env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.wait()

    def wait(self, n: int | None = None, timeout: float = 90):
        from distributed import Client

        deadline = time.time() + timeout
        while True:
            try:
                with Client(self.address, timeout="5s") as c:
                    c.wait_for_workers(n or self.n_workers, timeout=timeout)
                    return
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.5)

    def stray_files(self) -> list[str]:
        """Files any cluster process wrote into its working directory (should be none)."""
        return [os.path.join(d, f) for top in self.dirs for d, _, files in os.walk(top) for f in files]

    def close(self):
        import shutil

        super().close()
        for d in self.dirs:
            shutil.rmtree(d, ignore_errors=True)
