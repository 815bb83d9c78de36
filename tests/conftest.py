import importlib
import logging
import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def cluster():
    """A real scheduler and two worker processes on loopback, one set per test module."""
    from cluster import LocalProcessCluster

    c = LocalProcessCluster(n_workers=2, nanny=False)
    yield c
    c.close()


@pytest.fixture(scope="session")
def postgres_server(tmp_path_factory):
    """Admin URL of a real PostgreSQL server: ``TECHNOMAP_TEST_DATABASE_URL`` (``.ci/run`` starts one),
    else a private one started here (tests/postgres.py); skipped when neither is possible,
    unless ``TECHNOMAP_REQUIRE_POSTGRES`` is set (CI), where that fails instead."""
    from postgres import URL_VAR, PrivatePostgres, wait_ready

    if os.environ.get(URL_VAR):
        wait_ready(os.environ[URL_VAR])
        yield os.environ[URL_VAR]
        return
    from postgres import LOG_VAR
    try:
        pg = PrivatePostgres(tmp_path_factory.mktemp("postgres")).start()
    except (RuntimeError, KeyError, OSError) as exc:
        if os.environ.get("TECHNOMAP_REQUIRE_POSTGRES"):
            pytest.fail(f"PostgreSQL is required here (TECHNOMAP_REQUIRE_POSTGRES is set): {exc}")
        pytest.skip(f"no PostgreSQL server: {exc}")
    os.environ[LOG_VAR] = str(pg.dir / "log")
    try:
        wait_ready(pg.url)
        yield pg.url
    finally:
        pg.stop()


@pytest.fixture
def postgres_db(postgres_server):
    """URL of a new, empty database on that server (dropped after the test)."""
    import psycopg
    from postgres import LOG_VAR, fresh_database, log_tail

    try:
        url, drop = fresh_database(postgres_server)
    except psycopg.OperationalError as exc:  # the server died earlier: say so once, with its log
        pytest.fail(f"the test PostgreSQL server is gone ({str(exc).splitlines()[0]}); the end of its log "
                    f"({os.environ.get(LOG_VAR, 'unknown')}):\n{log_tail(os.environ.get(LOG_VAR))}")
    yield url
    drop()


@pytest.fixture(params=["sqlite", "postgres"])
def job_db(request, tmp_path):
    """The job-record database of a test, on both stores: an SQLite file or a fresh Postgres database."""
    if request.param == "sqlite":
        return tmp_path / "records" / "jobs.sqlite"
    return request.getfixturevalue("postgres_db")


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


@pytest.fixture(scope="module")
def isolated_cluster(s3_server):
    """Real ``dask scheduler`` + 2 ``dask worker`` processes, each in its own empty directory with
    only the S3 settings (tests/objectstore.py ``IsolatedCluster``)."""
    from objectstore import IsolatedCluster

    c = IsolatedCluster(s3_server.env, n_workers=2)
    c.wait()
    yield c
    c.close()


@pytest.fixture
def figures(monkeypatch):
    """Every matplotlib Figure saved during the test, drawn first so text bounding boxes are final
    (tests inspect the artists — images, masks, ticks, markers — not the pixels)."""
    from matplotlib.figure import Figure

    caught = []
    original = Figure.savefig

    def savefig(self, *a, **kw):
        self.canvas.draw()
        caught.append(self)
        return original(self, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return caught


# --- campaign stores and outside SETI tools (blimpy, turboSETI), shared by test_seti_campaign and test_cadence


def build(spec: dict, store, commit=True):
    """A campaign store written block by block without Dask (the cluster's task function), committed."""
    from mission.campaign.blocks import block_payload, block_task
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import CampaignSpec
    from mission.campaign.store import prepare_store
    from workers import campaign_store as cs
    from workers import storage

    plan = plan_campaign(CampaignSpec.model_validate(spec))
    prepare_store(plan, str(store))
    for b in plan.blocks:
        block_task(str(store), block_payload(plan, b))
    if commit:
        storage.write_commit(str(store), cs.PRODUCT, plan.spec_hash)
    return store


def outside(module: str):
    """An outside tool of the dev extra (blimpy, turbo_seti): skipped without it, except under
    TECHNOMAP_REQUIRE_BLIMPY (set by .ci/run), where a missing one fails."""
    if os.environ.get("TECHNOMAP_REQUIRE_BLIMPY"):
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=f"{module} is in the dev extra")


def waterfall(path):
    return outside("blimpy").Waterfall(str(path))


def turboseti_hits(files, out_dir):
    """Every hit FindDoppler reports on ``files``: (file, start MJD, drift Hz/s, SNR, frequency Hz)."""
    from turbo_seti.find_doppler import find_doppler as fdm

    hits = []
    for f in files:
        fd = fdm.FindDoppler(str(f), max_drift=0.5, snr=10, out_dir=str(out_dir), n_coarse_chan=1,
                             log_level_int=logging.WARNING)
        fd.search()
        tstart = float(waterfall(f).header["tstart"])
        for line in (out_dir / (f.stem + ".dat")).read_text().splitlines():
            if line.strip() and not line.startswith("#"):
                col = line.split()
                hits.append((f, tstart, float(col[1]), float(col[2]), float(col[3]) * 1e6))
    return hits


@pytest.fixture
def turboseti_numpy2(monkeypatch):
    """turbo_seti 2.3.2 (the latest release) formats its one-element hit counter with "%i" in a
    debug line, which numpy >= 2.4 refuses ("only 0-dimensional arrays can be converted"); the
    counter is given an ``__index__`` here, nothing else changes."""
    patch_turboseti(monkeypatch)


def patch_turboseti(monkeypatch):
    """The :func:`turboseti_numpy2` shim, callable outside pytest (benchmarks pass ``pytest.MonkeyPatch()``)."""
    fdm = outside("turbo_seti.find_doppler.find_doppler")

    class Counter(np.ndarray):
        def __index__(self):
            return int(np.asarray(self).reshape(-1)[0])

        __int__ = __index__

    init = fdm.max_vals.__init__

    def patched(self):
        init(self)
        self.total_n_hits = np.zeros(1, np.uint32).view(Counter)

    monkeypatch.setattr(fdm.max_vals, "__init__", patched)
