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

    def close(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        import shutil

        shutil.rmtree(self.cwd, ignore_errors=True)
