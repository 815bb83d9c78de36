import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def cluster():
    """A real scheduler and two worker processes on loopback, one set per test module."""
    from cluster import LocalProcessCluster

    c = LocalProcessCluster(n_workers=2, nanny=False)
    yield c
    c.close()


@pytest.fixture(scope="module")
def s3_server():
    """A moto S3 server process on loopback (bucket ``technomap``), its settings in this process's
    environment for the module (tests/objectstore.py); the server's env dict is ``s3_server.env``."""
    import fsspec.config

    from objectstore import MotoServer

    server = MotoServer()
    mp = pytest.MonkeyPatch()
    for k, v in server.env.items():
        mp.setenv(k, v)
    yield server
    mp.undo()
    fsspec.config.conf.pop("s3", None)  # workers.storage.configure registered the endpoint
    server.close()
