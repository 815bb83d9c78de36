"""The dashboard in headless Chromium (Debian's ``chromium``) against a real service.

The page's ``?autosubmit=1`` hook submits the prefilled form (the example spec) through
the form's own submit handler; the test then waits for the job and loads its page, checking
the DOM for the job's images (loaded, via the API with the page's own fetches) and taking a
screenshot. Skipped when ``/usr/bin/chromium`` is absent (``apt-get install -y chromium``).
"""
from __future__ import annotations

import re
import os
import shutil
import subprocess

import numpy as np
import pytest

from test_service_support import Service, wait_job

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if shutil.os.path.exists("/usr/bin/chromium") else None)
pytestmark = [pytest.mark.cluster, pytest.mark.timeout(600),
              pytest.mark.skipif(CHROMIUM is None and not os.environ.get("TECHNOMAP_REQUIRE_CHROMIUM"),
                                 reason="chromium not installed (apt-get install -y chromium)")]
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]


def chromium(profile, url, *extra, budget_ms=8000):
    cmd = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}", *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_dashboard_submit_wait_and_show_images(tmp_path):
    assert CHROMIUM, "chromium is required here (TECHNOMAP_REQUIRE_CHROMIUM is set): apt-get install -y chromium"
    svc = Service(tmp_path / "data", env={"TECHNOMAP_N_WORKERS": "1"}).start()
    try:
        dom = chromium(tmp_path / "profile", svc.url + "/?autosubmit=1", "--dump-dom").stdout
        ids = re.findall(r'<code id="job-id">([0-9a-f]{32})</code>', dom)
        assert ids, dom[-3000:]
        with svc.http() as h:
            jobs = h.get("/jobs").json()
            assert [j["id"] for j in jobs] == ids  # the one job, submitted by the form
            assert h.get(f"/jobs/{ids[0]}").json()["name"] == "distant-earth-twin"  # the prefilled example
            job = wait_job(h, ids[0], timeout=300)
            assert job["state"] == "done", job
            pngs = [p["name"] for p in h.get(f"/jobs/{ids[0]}/products").json() if p["kind"] == "png"]
        page = svc.url + f"/?job={ids[0]}"
        dom = chromium(tmp_path / "profile", page, "--dump-dom").stdout
        assert 'data-job-state="done"' in dom
        loaded = re.findall(r'<img[^>]*data-product="([^"]+)"[^>]*data-loaded="1"', dom)
        assert {"campaign_stack.png", "campaign_stack_uncorrected.png"} <= set(loaded) and set(loaded) == set(pngs)
        for name in ("stack.nc", "stack_uncorrected.nc"):
            assert f'data-product="{name}"' in dom
        shot = tmp_path / "dashboard.png"
        chromium(tmp_path / "profile", page, f"--screenshot={shot}", "--window-size=1200,1500")
        import matplotlib.image

        img = matplotlib.image.imread(shot)
        assert img.shape[:2] == (1500, 1200)
        assert np.std(img[400:1400, :, :3]) > 0.05  # the plots are there, not a blank page
        shutil.copy(shot, tmp_path.parent / "technomap-dashboard-last.png")
    finally:
        svc.stop()
