"""Object storage failing under a real ``technomap campaign run`` (a subprocess with its embedded
Dask cluster) against a real moto S3 server (tests/objectstore.py): the S3 server killed mid-run
ends the run in one line naming the endpoint, never a traceback (issue 26 item 4).

The test's docstring names what the attack gave before the fix.
"""
from __future__ import annotations

import json
import subprocess
import time

import pytest
from test_service_support import _env, small_spec

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(900)]
BUCKET = "technomap"


@pytest.mark.slow
def test_s3_server_killed_mid_run_ends_in_one_line(tmp_path):
    """Before: the run ended with a Python traceback when the S3 server went away mid-run (its
    last line ``botocore.exceptions.EndpointConnectionError: Could not connect to the endpoint
    URL: ...``, raised in the stack stage)."""
    from objectstore import MotoServer

    s3 = MotoServer()
    try:
        spec = tmp_path / "spec.json"
        spec.write_text(json.dumps(small_spec(nights=24, channels=300, time_step=60.0, seed=73)))
        out = f"s3://{BUCKET}/midrun.zarr"
        proc = subprocess.Popen(["technomap", "campaign", "run", str(spec), "--out", out, "--workers", "1",
                                 "--no-plots"], env=_env(s3.env), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                cwd=tmp_path, text=True)
        c = s3.client()
        deadline = time.monotonic() + 400
        while time.monotonic() < deadline and proc.poll() is None:  # some blocks written: the run is mid-way
            if c.list_objects_v2(Bucket=BUCKET, Prefix="midrun.zarr/power/c/", MaxKeys=1).get("KeyCount"):
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        s3.close()  # the object store goes away mid-run
        _, err = proc.communicate(timeout=600)
        lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
        assert proc.returncode != 0
        assert "Traceback (most recent call last)" not in err, err[-3000:]  # (the workers' own log lines stay)
        last = lines[-1]
        assert last.startswith("Error: storage: ") and s3.endpoint.split("//")[1] in last, err[-2000:]
    finally:
        s3.close()


@pytest.mark.slow
def test_store_wiped_mid_run_status_and_run_agree_and_run_starts_over(tmp_path):
    """A run is SIGKILLed mid-way and its store's metadata objects are deleted, leaving only the
    chunk objects that writes still in flight would leave. Before: ``status`` said "no store
    there" while ``run`` refused with "exists and is not a campaign store" (exit 1), so the store
    could be neither resumed nor reset. Now both call it no store, and ``run`` starts it over."""
    import os
    import signal

    from objectstore import MotoServer

    s3 = MotoServer()
    env = _env(s3.env)
    try:
        spec = tmp_path / "spec.json"
        spec.write_text(json.dumps(small_spec(nights=6, channels=100, seed=74)))
        out = f"s3://{BUCKET}/wiped.zarr"
        cmd = ["technomap", "campaign", "run", str(spec), "--out", out, "--workers", "1", "--no-plots"]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
                                start_new_session=True)
        deadline = time.monotonic() + 400
        while time.monotonic() < deadline and proc.poll() is None:
            if any(k.startswith(f"{BUCKET}/wiped.zarr/power/c/") for k in s3.stored_keys()):
                break
            time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
        c = s3.client()
        keys = [k for k in s3.objects(BUCKET, "wiped.zarr/")]
        chunks = [k for k in keys if "/c/" in k]
        assert chunks, keys
        for k in keys:
            if k not in chunks:
                c.delete_object(Bucket=BUCKET, Key=k)
        status = subprocess.run(["technomap", "campaign", "status", out], env=env, capture_output=True, text=True,
                                cwd=tmp_path, timeout=300)
        assert status.returncode != 0 and "no store there" in status.stderr and "starts it over" in status.stderr, \
            status.stderr
        again = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tmp_path, timeout=600)
        assert again.returncode == 0, again.stderr[-2000:]
        status = subprocess.run(["technomap", "campaign", "status", out], env=env, capture_output=True, text=True,
                                cwd=tmp_path, timeout=300)
        assert status.returncode == 0 and "6/6 blocks done" in status.stdout, (status.stdout, status.stderr)
    finally:
        s3.close()


def test_only_object_store_client_errors_become_a_storage_line(monkeypatch):
    """The one-line mapping is narrow: botocore's own connection error (also as the cause of
    another exception, as Dask re-raises it) becomes a ``storage:`` line naming the endpoint
    setting; any other exception is left alone (re-raised, so a bug still shows its traceback)."""
    from botocore.exceptions import EndpointConnectionError

    from workers.storage import storage_failure

    monkeypatch.setenv("TECHNOMAP_S3_ENDPOINT_URL", "http://127.0.0.1:9")
    err = EndpointConnectionError(endpoint_url="http://127.0.0.1:9/b/x.zarr/zarr.json")
    line = storage_failure(err, "s3://b/x.zarr")
    assert line.startswith("storage: s3://b/x.zarr: cannot reach the S3 endpoint http://127.0.0.1:9")
    assert "TECHNOMAP_S3_ENDPOINT_URL" in line and "\n" not in line
    try:
        try:
            raise err
        except EndpointConnectionError as inner:
            raise RuntimeError("stack stage failed") from inner
    except RuntimeError as outer:
        assert storage_failure(outer, "s3://b/x.zarr") == line
    assert storage_failure(ZeroDivisionError("a bug"), "s3://b/x.zarr") is None
    assert storage_failure(KeyError("power"), "s3://b/x.zarr") is None
