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
