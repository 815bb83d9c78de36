"""Dask client construction for the CLI and the service (library code takes a client in).

TLS (the network boundary, ``deploy/README.md``): a scheduler started with
``--tls-ca-file CA --tls-cert CERT --tls-key KEY`` and ``require-encryption`` accepts only
peers holding a certificate signed by that CA, so nobody without one can submit code to the
workers (which can read and write every job's files). The client here presents its own
certificate when ``TECHNOMAP_TLS_CA_FILE``, ``TECHNOMAP_TLS_CERT`` and ``TECHNOMAP_TLS_KEY``
(or the ``tls`` argument) name the files; dask's own ``distributed.comm.tls.*`` configuration
works too. A ``tls://`` scheduler address without certificates is refused here with a
one-line error, before any connection is tried.

The embedded ``LocalCluster`` (the default of the CLI and of ``technomap serve``) is closed
the same way: its scheduler, nanny and worker listeners speak TLS with
``Security.temporary()``, a CA and certificate made in memory for this process alone and
handed to the worker processes it starts, with encryption required. Loopback is not a
boundary on a shared login node: before this, any local user could connect an untokened
client to the embedded scheduler and run code as the service (issue 26: it read the job
database, planted a PNG the API served and zeroed a finished map).
"""
from __future__ import annotations

import contextlib
import os

TLS_ENV = ("TECHNOMAP_TLS_CA_FILE", "TECHNOMAP_TLS_CERT", "TECHNOMAP_TLS_KEY")


def cluster_security(tls: tuple | None = None):
    """A ``distributed.security.Security`` requiring encryption, or None (no TLS configured).

    ``tls`` is ``(ca_file, cert_file, key_file)``; by default from :data:`TLS_ENV`. Giving
    some but not all three files is an error (a half-configured client would fall back to
    plain TCP or fail obscurely).
    """
    from distributed.security import Security

    files = tuple(tls) if tls is not None else tuple(os.environ.get(k) or None for k in TLS_ENV)
    if not any(files):
        return None
    if not all(files):
        missing = [name for name, f in zip(TLS_ENV, files) if not f]
        raise ValueError(f"tls: set all of {', '.join(TLS_ENV)} (missing {', '.join(missing)})")
    for name, f in zip(TLS_ENV, files):
        if not os.path.isfile(f):
            raise ValueError(f"tls: {name}={f} is not a readable file")
    ca, cert, key = files
    return Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, require_encryption=True)


def check_tls(scheduler: str | None, tls: tuple | None) -> None:
    """Refuse a TLS configuration that cannot work, in one line (``ValueError``), before any
    connection: some but not all files, files that are not PEM certificates and keys, or
    certificates given with no ``tls://`` scheduler to present them to (the embedded cluster
    makes its own). Before: a bad file ended ``technomap serve`` with an ``ssl.SSLError``
    traceback at start-up, and certificates without a scheduler were silently ignored."""
    import ssl

    if tls is None or not any(tls):
        return
    security = cluster_security(tls)
    if not scheduler:
        raise ValueError("tls: the certificates are for a remote scheduler; give --scheduler tls://HOST:PORT "
                         "(the embedded cluster makes its own temporary credentials)")
    if not scheduler.startswith("tls://"):
        raise ValueError(f"tls: certificates are configured, so the scheduler address must be tls:// (got {scheduler})")
    try:
        security.get_connection_args("client")  # builds the SSL context: reads and checks every file
    except (ssl.SSLError, OSError) as exc:
        raise ValueError(f"tls: the CA file, certificate or key is not usable PEM ({exc.__class__.__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})") from None


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, n_workers: int = 2, quiet: bool = False, tls: tuple | None = None):
    """Yield a ``distributed.Client``: to ``scheduler`` (or ``$DASK_SCHEDULER_ADDRESS``),
    else to an embedded ``LocalCluster`` of ``n_workers`` single-threaded processes bound to
    127.0.0.1. The same code path runs on both. A remote scheduler is reached over TLS with
    the client certificate of :func:`cluster_security` when one is configured.
    """
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        security = cluster_security(tls)
        if address.startswith("tls://") and security is None and not dask.config.get("distributed.comm.tls.ca-file",
                                                                                        None):
            raise ValueError(f"scheduler {address}: a TLS scheduler needs a client certificate; set "
                             f"{', '.join(TLS_ENV)}")
        if security is not None and not address.startswith("tls://"):
            raise ValueError(f"scheduler {address}: TLS certificates are configured, so the address must be tls://")
        kw = {"security": security} if security is not None else {}
        with Client(address, timeout="30s", **kw) as client:
            yield client
        return
    # a dead worker's finished tasks rerun; allow a few deaths before a task is declared failed
    with dask.config.set({"distributed.scheduler.allowed-failures": 5}):
        with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address="127.0.0.1:0", silence_logs=40, protocol="tls://",
                          security=embedded_security()) as cluster, \
                Client(cluster, security=cluster.security) as client:
            yield client


def embedded_security():
    """Credentials no other process holds, for the embedded cluster: an in-memory CA and
    certificate (``distributed.security.Security.temporary``), encryption required."""
    from distributed.security import Security

    return Security.temporary()
