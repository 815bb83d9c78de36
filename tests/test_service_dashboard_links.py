"""The Dask dashboard works and is linked (bokeh installed), and ``/docs`` needs no internet.

Checked against real processes: a ``LocalCluster``'s own dashboard server, and a real
``technomap serve`` under uvicorn fetched with httpx.
"""
from __future__ import annotations

import re

import httpx
import pytest

from test_service_support import Service

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(300)]
TOKEN = "t0ken-for-tests-only-0123456789"


def test_local_cluster_dashboard_status_page_answers():
    from mission.cluster import dask_client

    with dask_client(n_workers=1) as client:
        link = client.dashboard_link
        r = httpx.get(link, timeout=30)
    assert link.endswith("/status")
    assert r.status_code == 200, r.text[:300]  # without bokeh: "Dask needs bokeh>=3.1.0"
    assert "bokeh" in r.text.lower() and "needs bokeh" not in r.text.lower()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("svc") / "data", env={"TECHNOMAP_N_WORKERS": "1"}, token=TOKEN).start()
    yield s
    s.stop()


def test_docs_load_their_assets_from_the_service(service):
    with service.http() as h:
        page = h.get("/docs")
        assert page.status_code == 200
        urls = re.findall(r"""(?:src|href)=["']([^"']+)["']""", page.text)
        js = [u for u in urls if u.endswith(".js")]
        css = [u for u in urls if u.endswith(".css")]
        assert js and css and all(u.startswith("/") for u in urls), urls  # nothing from a CDN
        for u in urls:
            r = h.get(u)
            assert r.status_code == 200 and len(r.content) > 500, u
        assert "SwaggerUIBundle" in h.get(js[0]).text
        assert h.get("/openapi.json").json()["openapi"].startswith("3.")


def test_health_links_the_dask_dashboard_behind_the_token(service):
    with service.http() as ok, service.http(token=None) as anon:
        link = ok.get("/health").json()["dask"]["dashboard"]
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/status", link), link
        assert httpx.get(link, timeout=30).status_code == 200
        assert "dashboard" not in anon.get("/health").json().get("dask", {})
    assert "dask dashboard: http://127.0.0.1:" in service.log()  # serve prints it at start-up
