"""A TLS Dask cluster on loopback: real ``dask scheduler``/``dask worker`` processes with
``--tls-ca-file/--tls-cert/--tls-key`` and ``require-encryption``. Without a certificate from
the cluster's CA nobody reaches the workers; the service's client (mission.cluster) does."""
from __future__ import annotations

import os
import subprocess
import time

import numpy as np
import pytest
from cluster import LocalProcessCluster
from test_service_support import free_port


def _load_make_certs():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "deploy" / "make_certs.py"
    spec = importlib.util.spec_from_file_location("deploy_make_certs", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.make_certs


make_certs = _load_make_certs()

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(300)]


class TLSCluster(LocalProcessCluster):
    """:class:`cluster.LocalProcessCluster` (its ``close``), with TLS and require-encryption."""

    def __init__(self, folder, n_workers=2):  # noqa: D107 - not calling super(): other command lines
        self.certs = make_certs(folder / "certs")
        self.port = free_port()
        self.address = f"tls://127.0.0.1:{self.port}"
        tls = ["--tls-ca-file", self.certs["ca"], "--tls-cert", self.certs["cert"], "--tls-key", self.certs["key"]]
        env = {**os.environ, "DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION": "True",
               "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "5"}
        env.pop("DASK_SCHEDULER_ADDRESS", None)
        log = open(folder / "tls-cluster.log", "wb")  # noqa: SIM115 - held by the processes
        self.scheduler = subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                           "--protocol", "tls", "--no-dashboard", *tls], env=env, stdout=log, stderr=log)
        self.workers = [subprocess.Popen(["dask", "worker", self.address, "--nthreads", "1", "--name", f"tls-{i}",
                                          "--no-dashboard", "--no-nanny", *tls], env=env, stdout=log, stderr=log)
                        for i in range(n_workers)]
        self.tls = (self.certs["ca"], self.certs["cert"], self.certs["key"])


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory):
    c = TLSCluster(tmp_path_factory.mktemp("tls"))
    from mission.cluster import dask_client

    try:  # a failed start must not leak the processes
        deadline = time.time() + 90
        while True:
            try:
                with dask_client(c.address, tls=c.tls) as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except OSError:
                assert time.time() < deadline, "TLS cluster did not come up"
                time.sleep(0.5)
        yield c
    finally:
        c.close()


def _refused(address, **kw) -> bool:
    from distributed import Client

    try:
        with Client(address, timeout="4s", **kw) as c:
            c.submit(os.getpid).result(timeout=5)
    except Exception:  # noqa: BLE001 - refused in the handshake, or timed out: either way no code ran
        return True
    return False


def test_clients_without_the_clusters_certificate_are_refused(tls_cluster, tmp_path):
    from distributed.security import Security

    port = tls_cluster.port
    ca, cert, key = tls_cluster.tls
    assert not _refused(tls_cluster.address, security=Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key,
                                                                require_encryption=True))  # the probe itself works
    assert _refused(f"tcp://127.0.0.1:{port}")  # plain TCP to the TLS port
    rogue = make_certs(tmp_path / "rogue", "rogue")  # a certificate from another CA
    sec = Security(tls_ca_file=rogue["ca"], tls_client_cert=rogue["cert"], tls_client_key=rogue["key"],
                   require_encryption=True)
    assert _refused(f"tls://127.0.0.1:{port}", security=sec)
    # trusting the cluster's CA is not enough: the scheduler requires a client certificate it signed
    sec = Security(tls_ca_file=tls_cluster.certs["ca"], tls_client_cert=rogue["cert"], tls_client_key=rogue["key"],
                   require_encryption=True)
    assert _refused(f"tls://127.0.0.1:{port}", security=sec)


def test_service_client_reaches_the_tls_cluster(tls_cluster):
    from mission.cluster import dask_client

    with dask_client(tls_cluster.address, tls=tls_cluster.tls) as client:  # before: no TLS support at all
        assert client.submit(sum, [1, 2, 3]).result(timeout=30) == 6
        assert client.scheduler_info()["address"].startswith("tls://")


def test_half_configured_tls_is_a_clear_error(tls_cluster, monkeypatch):
    from mission.cluster import dask_client

    for k in ("TECHNOMAP_TLS_CA_FILE", "TECHNOMAP_TLS_CERT", "TECHNOMAP_TLS_KEY"):
        monkeypatch.delenv(k, raising=False)
    with pytest.raises(ValueError, match="needs a client certificate"), dask_client(tls_cluster.address):
        pass
    with pytest.raises(ValueError, match="missing TECHNOMAP_TLS_KEY"), \
            dask_client(tls_cluster.address, tls=(tls_cluster.tls[0], tls_cluster.tls[1], None)):
        pass


@pytest.mark.slow
def test_worker_killed_with_tls_on_campaign_still_completes_bitwise(tls_cluster, tmp_path):
    from mission.campaign.blocks import block_payload, block_task, run_blocks
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import CampaignSpec
    from mission.campaign.store import prepare_store, store_status
    from mission.cluster import dask_client

    spec = CampaignSpec.model_validate({
        "name": "tls-kill", "seed": 5, "target": {"orbit": "none", "planet": {"tilt": 15}},
        "observer": {"kind": "distant", "sefd": 1.7},
        "observation": {"nights": 6, "time_step": 23.9344696 * 3600 / 240, "channels": 100},
        "noise": {"kind": "snr", "snr": 5}})
    plan = plan_campaign(spec)
    ref = str(tmp_path / "ref.zarr")  # reference: every block computed in this process, no Dask
    prepare_store(plan, ref)
    for b in plan.blocks:
        block_task(ref, block_payload(plan, b))
    killed = {}

    def progress(done, total):
        if done >= 1 and not killed:
            tls_cluster.workers[0].kill()
            killed["at"] = done

    out = str(tmp_path / "tls.zarr")
    with dask_client(tls_cluster.address, tls=tls_cluster.tls) as client:
        run_blocks(plan, out, client, on_progress=progress)
    import zarr

    assert killed and store_status(out) == (6, 6)
    np.testing.assert_array_equal(zarr.open_group(out, mode="r")["power"][:], zarr.open_group(ref, mode="r")["power"][:])


@pytest.mark.parametrize("args, expected", [
    (["--tls-ca-file", "{ca}"], "tls: set all of TECHNOMAP_TLS_CA_FILE, TECHNOMAP_TLS_CERT, TECHNOMAP_TLS_KEY "
                                "(missing TECHNOMAP_TLS_CERT, TECHNOMAP_TLS_KEY)"),
    (["--tls-ca-file", "{ca}", "--tls-cert", "{cert}", "--tls-key", "{key}"],
     "tls: the certificates are for a remote scheduler; give --scheduler tls://HOST:PORT"),
    (["--tls-ca-file", "{ca}", "--tls-cert", "{cert}", "--tls-key", "{key}", "--scheduler", "tcp://127.0.0.1:1"],
     "tls: certificates are configured, so the scheduler address must be tls:// (got tcp://127.0.0.1:1)"),
    (["--tls-ca-file", "{junk}", "--tls-cert", "{cert}", "--tls-key", "{key}", "--scheduler", "tls://127.0.0.1:1"],
     "tls: the CA file, certificate or key is not usable PEM (SSLError:"),
    (["--tls-ca-file", "{ca}", "--tls-cert", "{key}", "--tls-key", "{cert}", "--scheduler", "tls://127.0.0.1:1"],
     "tls: the CA file, certificate or key is not usable PEM (SSLError:"),
])
def test_misconfigured_serve_tls_is_one_line(tmp_path, args, expected):
    """A real ``technomap serve`` process: before, a bad file ended it with an ssl.SSLError
    traceback at start-up, and certificates without a scheduler were silently ignored."""
    certs = make_certs(tmp_path / "certs")
    junk = tmp_path / "junk.pem"
    junk.write_text("not a certificate\n")
    argv = [a.format(ca=certs["ca"], cert=certs["cert"], key=certs["key"], junk=junk) for a in args]
    r = subprocess.run(["technomap", "serve", "--port", "0", "--data", str(tmp_path / "data"), *argv],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"technomap serve: {expected}"), lines
