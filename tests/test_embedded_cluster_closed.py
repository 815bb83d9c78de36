"""The embedded Dask cluster of a default ``technomap serve`` runs no code for a stranger
(issue 26, item 1).

Before the fix, a local process with no token and no certificate found the embedded
``LocalCluster`` scheduler among the service's loopback listeners and ran code as the service
(it read ``jobs.sqlite``, planted a PNG the API served, zeroed a finished map). Here a real
``technomap serve`` process is started with its defaults; every TCP listener of its process
tree is attacked by a separate process holding a plain client and, separately, a client with a
certificate of its own (foreign) CA. The attack's payload writes a file; the file must never
appear. The same attack against an open cluster is the control: it must run, or the test
would prove nothing.
"""
from __future__ import annotations

import subprocess
import sys

import pytest
from test_service_support import Service

pytestmark = [pytest.mark.slow, pytest.mark.cluster, pytest.mark.timeout(600)]

#: a stranger's attempt: connect, then run a payload on the scheduler and on every worker
ATTACK = r"""
import pathlib, sys
from distributed import Client
from distributed.security import Security
addr, marker = sys.argv[1], sys.argv[2]
kw = {"security": Security.temporary()} if addr.startswith("tls://") else {}
def payload(path=marker):
    pathlib.Path(path).write_text("ran")
    return "ran"
c = Client(addr, timeout="5s", **kw)
c.run_on_scheduler(payload)
c.run(payload)
print("RAN")
"""


def _listeners(pid: int) -> set[int]:
    import psutil

    procs = [psutil.Process(pid)] + psutil.Process(pid).children(recursive=True)
    return {c.laddr.port for p in procs for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN}


def _attack(addresses: list[str], folder) -> dict[str, bool]:
    """{address: whether the payload ran} for concurrent attacks from separate processes."""
    runs = {}
    for i, addr in enumerate(addresses):
        marker = folder / f"ran-{i}"
        runs[addr] = (marker, subprocess.Popen([sys.executable, "-c", ATTACK, addr, str(marker)],
                                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True))
    result = {}
    for addr, (marker, proc) in runs.items():
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:  # a listener that never answers (an HTTP dashboard) ran nothing
            proc.kill()
            out, _ = proc.communicate()
        result[addr] = marker.exists() or "RAN" in (out or "")
    return result


def test_the_attack_runs_code_on_an_open_cluster(tmp_path):
    """Control: the attack is real (an embedded cluster without TLS, as before the fix)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", silence_logs=40) as cluster:
        ran = _attack([cluster.scheduler_address], tmp_path)
    assert ran == {cluster.scheduler_address: True}


def test_no_listener_of_a_default_serve_runs_a_strangers_code(tmp_path):
    service = Service(tmp_path / "data", token="t" * 32).start(timeout=180)
    try:
        ports = _listeners(service.proc.pid)
        # the API, the scheduler, and each worker's nanny and worker listeners at least
        assert len(ports) >= 5, ports
        addresses = [f"{proto}://127.0.0.1:{port}" for port in sorted(ports) for proto in ("tcp", "tls")]
        ran = _attack(addresses, tmp_path)
        assert service.proc.poll() is None, service.log()
        # the service still works for its own client (the embedded cluster is up, over TLS)
        with service.http() as http:
            health = http.get("/health").json()
    finally:
        service.stop()
    assert not any(ran.values()), {a: r for a, r in ran.items() if r}
    assert not list(tmp_path.glob("ran-*"))
    assert "tls://" in str(health), health
