"""Issue 26, item 5, on real processes: while the job and study records' PostgreSQL server is
down, every record route of a real ``technomap serve`` answers 503 with the reason in one line
and ``Retry-After`` (before: 500), ``/health`` says degraded, and once the server is back the
same routes answer 200 with the records intact.

The server here is a private one (tests/postgres.py), not the suite's shared one: the test
stops it with ``pg_ctl -m immediate`` (the crash a lost database host looks like) and starts it
again on the same data directory and port."""
from __future__ import annotations

import os
import time

import pytest

from test_service_support import Service, small_spec

pytestmark = [pytest.mark.cluster, pytest.mark.slow, pytest.mark.timeout(600)]


@pytest.fixture
def private_postgres(tmp_path):
    from postgres import PrivatePostgres, fresh_database, wait_ready

    try:
        pg = PrivatePostgres(tmp_path / "pgroot").start()
    except (RuntimeError, KeyError, OSError) as exc:
        if os.environ.get("TECHNOMAP_REQUIRE_POSTGRES"):
            pytest.fail(f"PostgreSQL is required here (TECHNOMAP_REQUIRE_POSTGRES is set): {exc}")
        pytest.skip(f"no PostgreSQL server: {exc}")
    try:
        wait_ready(pg.url)
        url, _drop = fresh_database(pg.url)
        yield pg, url
    finally:
        pg.stop()


def _restart(pg) -> None:
    """``pg_ctl start`` on the stopped server's own data directory and port."""
    opts = f"-p {pg.port} -k {pg.dir} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
    pg._run(str(pg.bin / "pg_ctl"), "-D", str(pg.dir / "data"), "-o", opts, "-l", str(pg.dir / "log"),
            "-w", "-t", "60", "start")


def test_record_routes_answer_503_while_postgres_is_down_and_recover(private_postgres, tmp_path):
    from postgres import wait_ready

    pg, url = private_postgres
    service = Service(tmp_path / "data", env={"TECHNOMAP_DATABASE_URL": url}).start()
    try:
        with service.http() as http:
            r = http.post("/campaigns", json={**small_spec(nights=1), "name": "outage"})
            assert r.status_code == 201, r.text
            job = r.json()["id"]
            study = "b" * 32
            routes = [("get", "/jobs"), ("get", f"/jobs/{job}"), ("get", f"/jobs/{job}/products"),
                      ("post", f"/jobs/{job}/cancel"), ("get", "/studies"), ("get", f"/studies/{study}")]
            pg.stop()
            for method, route in routes:
                r = getattr(http, method)(route)
                assert r.status_code == 503, (route, r.status_code, r.text[:400])
                assert r.headers.get("retry-after"), (route, dict(r.headers))
                detail = r.json()["detail"]
                assert isinstance(detail, list) and len(detail) == 1 and "\n" not in detail[0], (route, detail)
            assert http.get("/health").json()["status"] == "degraded"
            _restart(pg)
            wait_ready(url)
            deadline = time.monotonic() + 60
            while (r := http.get(f"/jobs/{job}")).status_code != 200:
                assert time.monotonic() < deadline, (r.status_code, r.text[:400])
                time.sleep(0.5)
            assert r.json()["id"] == job and r.json()["name"] == "outage"
            assert any(j["id"] == job for j in http.get("/jobs").json())
            assert http.get("/studies").status_code == 200
    finally:
        service.stop()
