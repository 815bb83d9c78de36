"""Slow clients against a real ``technomap serve`` (uvicorn as a subprocess): request headers
trickled a line at a time (slowloris) and a declared body trickled a byte at a time are cut off
(mission/service/timeouts.py), while a normal client is still answered.

The test's docstring names what the attack gave before the fix.
"""
from __future__ import annotations

import socket
import threading
import time

import pytest
from test_service_support import HOST, DaskProcesses, Service

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(600)]
N_SLOW = 100


def _closed(sock: socket.socket) -> bool:
    try:
        return sock.recv(4096) == b""
    except (ConnectionResetError, BrokenPipeError):
        return True
    except BlockingIOError:
        return False


def test_slowloris_headers_and_slow_bodies_are_cut_off(tmp_path):
    """Before: all 100 trickling connections were still open after 60 s (uvicorn only times out
    idle keep-alive connections), and a body trickled a byte every 0.3 s was never refused."""
    cluster = DaskProcesses(tmp_path / "dask", n_workers=1).start()
    svc = Service(tmp_path / "data", cluster.address,
                  env={"TECHNOMAP_HEADER_SECONDS": "2", "TECHNOMAP_BODY_SECONDS": "3"}).start()
    stop = threading.Event()
    socks = []
    try:
        for _ in range(N_SLOW):
            s = socket.create_connection((HOST, svc.port))
            s.sendall(b"POST /campaigns HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            socks.append(s)

        def trickle():  # one more header line per connection every 0.3 s: never idle, never complete
            i = 0
            while not stop.wait(0.3):
                i += 1
                for s in socks:
                    try:
                        s.sendall(f"X-Slow-{i}: x\r\n".encode())
                    except OSError:
                        pass

        threading.Thread(target=trickle, daemon=True).start()
        with svc.http() as h:
            assert h.get("/health").status_code == 200  # a normal client is answered meanwhile
        deadline = time.monotonic() + 60
        open_ = list(socks)
        while open_ and time.monotonic() < deadline:
            time.sleep(0.5)
            for s in list(open_):
                s.setblocking(False)
                if _closed(s):
                    open_.remove(s)
        assert not open_, f"{len(open_)} of {N_SLOW} slowloris connections still open after 60 s"

        body = socket.create_connection((HOST, svc.port))
        body.sendall(b"POST /campaigns/validate HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 200\r\n\r\n{")
        body.settimeout(0.3)
        reply = b""
        deadline = time.monotonic() + 60
        while b"\r\n\r\n" not in reply and time.monotonic() < deadline:
            try:
                body.sendall(b" ")
                reply += body.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                break
        assert reply.startswith(b"HTTP/1.1 408"), reply[:200]
        assert b"did not arrive within 3 s" in reply or b"\r\n\r\n" in reply
        with svc.http() as h:
            assert h.get("/health").status_code == 200
    finally:
        stop.set()
        for s in socks:
            s.close()
        svc.stop()
        cluster.stop()
