"""The dashboard in headless Chromium (Debian's ``chromium``) against a real service.

The page's URL hooks press its own buttons through their handlers: ``?autosubmit=1``
submits the prefilled form, ``?autovalidate=1`` presses "Validate only", and
``?example=...&syntax=yaml`` preselect the example. The tests read the DOM Chromium built
(``--dump-dom``), check it against the JSON API, and inspect screenshots pixel by pixel.
Skipped when ``/usr/bin/chromium`` is absent (``apt-get install -y chromium``).
"""
from __future__ import annotations

import html
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from test_service_support import Service, small_spec, wait_job

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)
pytestmark = [pytest.mark.cluster, pytest.mark.timeout(600),
              pytest.mark.skipif(CHROMIUM is None and not os.environ.get("TECHNOMAP_REQUIRE_CHROMIUM"),
                                 reason="chromium not installed (apt-get install -y chromium)")]
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]
TEAL = (42, 157, 143)  # the progress bar (style.css)
HATCH = ((176, 176, 176), (208, 208, 208))  # a cancelled job's bar


def chromium(profile, url, *extra, budget_ms=8000):
    cmd = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}", *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def dom(profile, url):
    return chromium(profile, url, "--dump-dom").stdout


def screenshot(profile, url, path, size=(1200, 1500)):
    import matplotlib.image

    chromium(profile, url, f"--screenshot={path}", f"--window-size={size[0]},{size[1]}")
    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (size[1], size[0])
    return np.round(img[..., :3] * 255).astype(int)


def keep(tmp_path):
    """Where screenshots are kept for people to look at ($TECHNOMAP_SCREENSHOTS, else beside the test's tmp)."""
    where = os.environ.get("TECHNOMAP_SCREENSHOTS")
    if where:
        os.makedirs(where, exist_ok=True)
    return Path(where) if where else tmp_path.parent


def bar_widths(img, colours, tol=3):
    """Per screen row, the pixels of ``colours``; returns (widest row's count, its index)."""
    hit = np.zeros(img.shape[:2], bool)
    for c in colours:
        hit |= np.all(np.abs(img - np.array(c)) <= tol, axis=-1)
    counts = hit.sum(axis=1)
    return int(counts.max()), int(counts.argmax())


def element(page, elem_id) -> str:
    m = re.search(rf'<[a-z0-9]+ id="{elem_id}"([^>]*)>(.*?)</', page, re.S)
    assert m, f"no #{elem_id}"
    return m.group(1) + "|" + html.unescape(m.group(2))


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("browser") / "data", env={"TECHNOMAP_N_WORKERS": "1"}).start()
    yield svc
    svc.stop()


def test_dashboard_submit_wait_and_show_job(service, tmp_path):
    assert CHROMIUM, "chromium is required here (TECHNOMAP_REQUIRE_CHROMIUM is set): apt-get install -y chromium"
    profile = tmp_path / "profile"
    with service.http() as h:
        assert h.get("/jobs").json() == []
        first = dom(profile, service.url + "/")
        assert 'data-jobs="0"' in first and "hidden" not in element(first, "no-jobs").split("|")[0]
        link = h.get("/health").json()["dask"]["dashboard"]
        assert f'id="dask-link" href="{link}"' in first or f'href="{link}"' in element(first, "dask-link")

        page = dom(profile, service.url + "/?autosubmit=1")
        ids = re.findall(r'<code id="job-id">([0-9a-f]{32})</code>', page)
        assert ids, page[-3000:]
        assert [j["id"] for j in h.get("/jobs").json()] == ids  # the one job, submitted by the form
        assert h.get(f"/jobs/{ids[0]}").json()["name"] == "distant-earth-twin"  # the prefilled example
        job = wait_job(h, ids[0], timeout=300)
        assert job["state"] == "done", job
        pngs = [p["name"] for p in h.get(f"/jobs/{ids[0]}/products").json() if p["kind"] == "png"]
        details = h.get(f"/jobs/{ids[0]}/details").json()
    url = service.url + f"/?job={ids[0]}"
    page = dom(profile, url)
    assert 'data-job-state="done"' in page and 'data-progress="1.000"' in page
    loaded = re.findall(r'<img[^>]*data-product="([^"]+)"[^>]*data-loaded="1"', page)
    assert {"campaign_stack.png", "campaign_stack_uncorrected.png"} <= set(loaded) and set(loaded) == set(pngs)
    for name in ("stack.nc", "stack_uncorrected.nc", "map.nc"):
        assert f'data-product="{name}"' in page
    # the map's summary, as the store holds it
    m = details["map"]
    summary = element(page, "map-summary")
    assert f"{m['n_constrained']} of {m['n_modes']} modes constrained" in summary
    assert f"{m['truth_mode_correlation']:.3f} (modes)" in summary and "null space" in summary
    # the store path (a real directory on this machine) and the job's spec
    store = element(page, "job-store").split("|")[1]
    assert os.path.isdir(os.path.join(store, "map")), store
    assert '"name": "distant-earth-twin"' in element(page, "job-spec")
    assert re.findall(r'data-phase="(\w+)" class="(\w+)"', page) == [
        (p, "done") for p in ("queued", "starting", "blocks", "stack", "products", "done")]
    img = screenshot(profile, url, tmp_path / "done.png")
    shutil.copy(tmp_path / "done.png", keep(tmp_path) / "technomap-dashboard-last.png")
    assert np.std(img[400:1400]) > 12  # the plots are there, not a blank page
    teal, row = bar_widths(img[:400], [TEAL])
    assert 470 <= teal <= 482, (teal, row)  # the 480-px bar, full
    assert bar_widths(img[row - 2:row + 3], HATCH)[0] == 0  # not hatched


def test_validate_only_yaml_examples_for_ground_and_moon(service, tmp_path):
    profile = tmp_path / "profile"
    with service.http() as h:
        before = len(h.get("/jobs").json())
        for observer, name in (("moon", "earth-from-the-moon"), ("ground", "ska-proxima-b")):
            page = dom(profile, service.url + f"/?example={observer}&syntax=yaml&autovalidate=1")
            spec = element(page, "spec").split("|")[1]
            assert f"name: {name}" in spec and "{" not in spec.splitlines()[0], spec[:200]  # YAML, not JSON
            # the label names the command that prints this example (it stayed on "distant" before)
            assert element(page, "example-command").split("|")[1] == f"technomap campaign example --observer {observer}"
            assert 'data-validated="valid"' in page, element(page, "submit-errors")
            assert f"valid: {name}" in element(page, "validate-result")
        assert len(h.get("/jobs").json()) == before  # validating queues nothing
        r = h.post("/campaigns/validate", content=b"observation:\n  nightz: 2\n",
                   headers={"Content-Type": "application/yaml"})
        assert r.status_code == 422 and r.json()["detail"] == ["observation.nightz: unknown field; did you mean 'nights'?"]
        # a YAML spec submitted by the form becomes a job
        page = dom(profile, service.url + "/?example=moon&syntax=yaml&autosubmit=1")
        ids = re.findall(r'<code id="job-id">([0-9a-f]{32})</code>', page)
        assert ids and h.get(f"/jobs/{ids[0]}").json()["name"] == "earth-from-the-moon"
        h.post(f"/jobs/{ids[0]}/cancel")
        wait_job(h, ids[0])


def test_job_cancelled_during_products_shows_it_was_cancelled(service, tmp_path):
    profile = tmp_path / "profile"
    with service.http() as h:
        for attempt in range(3):  # the products phase lasts seconds; catch it in one of three tries
            job = h.post("/campaigns", json=small_spec(nights=2, channels=200, seed=attempt,
                                                       time_step="120 s")).json()
            deadline = time.monotonic() + 240
            while time.monotonic() < deadline:
                j = h.get(f"/jobs/{job['id']}").json()
                if j["phase"] == "products" or j["state"] in ("done", "failed", "cancelled"):
                    break
                time.sleep(0.05)
            if j["phase"] == "products" and h.post(f"/jobs/{job['id']}/cancel").status_code == 200:
                j = wait_job(h, job["id"])
                if j["state"] == "cancelled":
                    break
        assert j["state"] == "cancelled", j
        assert j["error"] == "cancelled during its products phase"
    url = service.url + f"/?job={job['id']}"
    page = dom(profile, url)
    assert 'data-job-state="cancelled"' in page and 'data-phase="products"' in page
    assert 'data-progress="0.800"' in page  # blocks and stack done, products cut: not a full bar
    note = element(page, "products-note")
    assert "hidden" not in note.split("|")[0] and "cancelled during its products phase" in note
    assert re.search(r'data-phase="products" class="stopped"', page)
    img = screenshot(profile, url, tmp_path / "cancelled.png")
    shutil.copy(tmp_path / "cancelled.png", keep(tmp_path) / "technomap-dashboard-cancelled-last.png")
    hatched, row = bar_widths(img[:400], HATCH, tol=8)
    assert 0.7 * 480 <= hatched <= 0.85 * 480, (hatched, row)  # 80% of the bar, hatched grey
    assert bar_widths(img[row - 2:row + 3], [TEAL])[0] < 5  # no teal ("running"/"done") fill


def test_docs_render_offline(service, tmp_path):
    """Every host but loopback unresolvable: /docs must still draw the operations, under the
    dashboard's CSP (script-src 'self', no inline script, no CDN)."""
    run = chromium(tmp_path / "profile", service.url + "/docs", "--dump-dom", "--enable-logging=stderr", "--v=0",
                   "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1")
    page = run.stdout
    assert "Content Security Policy" not in run.stderr, run.stderr[-2000:]  # the strict CSP blocks nothing
    assert "swagger-ui" in page
    ops = set(re.findall(r'data-path="([^"]+)"', page))
    assert {"/campaigns", "/campaigns/validate", "/jobs/{job_id}/details"} <= ops, sorted(ops)
