"""Trade studies through the service, end to end: a real ``technomap serve`` (uvicorn) and a real
Dask cluster (scheduler + two worker processes). POST /studies, progress over grid points, the
report and requirements as JSON, plots as products; bad input; cancel; SIGKILL and restart resume."""
from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest
import yaml

from test_service_support import DaskProcesses, Service, read_group

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(600)]
TOKEN = "t0ken-for-studies-only-0123456789"


def study_spec(seed: int = 1, nights=(1, 3), eirp=("300 W", "3000 W"), replicates: int = 2) -> dict:
    """GBT at 10 lyr (distant observer, SEFD only), nights × EIRP × replicates."""
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    d = json.loads(dump_spec(example_study(), "json"))
    d["name"] = f"svc-study-{seed}"
    d["base"]["seed"] = seed
    d["axes"] = {"telescope": ["GBT"], "distance": ["10 lyr"], "nights": list(nights), "eirp_per_person": list(eirp)}
    d["replicates"] = replicates
    return d


def wait_study(http, study_id, states=("done", "failed", "cancelled"), timeout=240, until=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = http.get(f"/studies/{study_id}").json()
        if s["state"] in states or (until is not None and until(s)):
            return s
        time.sleep(0.1)
    raise AssertionError(f"study {study_id} still {s['state']} after {timeout} s: {s}")


@pytest.fixture(scope="module")
def dask_procs(tmp_path_factory):
    """``dask scheduler`` + two ``dask worker`` processes (conftest's ``cluster`` cannot SIGSTOP them)."""
    procs = DaskProcesses(tmp_path_factory.mktemp("dask")).start()
    try:
        yield procs
    finally:
        procs.stop()


@pytest.fixture(scope="module")
def service(dask_procs, tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("svc") / "data", dask_procs.address, token=TOKEN).start()
    yield s
    s.stop()


def test_post_study_progress_report_and_plots(service):
    from mission.study import answer, open_study

    with service.http() as http, service.http(token=None) as anon:
        assert anon.post("/studies", json=study_spec()).status_code == 401  # the campaigns' token rules
        r = http.post("/studies", content=yaml.safe_dump(study_spec()), headers={"content-type": "application/yaml"})
        assert r.status_code == 201, r.text  # a YAML body, as the CLI reads (before: 422 "valid dictionary")
        job = r.json()
        assert job["total_points"] == 8 and job["forward_products"] == 2 and job["state"] in ("queued", "running")
        seen = set()
        done = wait_study(http, job["id"], until=lambda s: seen.add(s["done_points"]) and False)
        assert done["state"] == "done", done
        assert done["done_points"] == done["total_points"] == done["computed_points"] == 8 and done["attempts"] == 1
        assert max(seen) <= 8 and len(seen) >= 2  # progress moved over grid points while it ran
        rep = http.get(f"/studies/{job['id']}/report", params={"threshold": 0.9}).json()
        store = str(service.data / "studies" / job["id"] / "study.zarr")
        ds = open_study(store)
        assert len(rep["rows"]) == 4
        for row in rep["rows"]:  # the rows are the store's replicate means
            sel = {"nights": row["nights"], "eirp_per_person": row["eirp_per_person"]}
            assert row["map_correlation_mean"] == pytest.approx(
                float(ds["map_correlation_mean"].sel(sel).squeeze()), rel=1e-12)
            assert row["distance"] == 10.0  # in the spec's unit ("10 lyr"), not the store's pc
        # every column's unit, as the CSV report's header gives it (distance [lyr], eirp_per_person [W], ...)
        units = rep["units"]
        assert set(units) == set(rep["rows"][0])
        assert (units["distance"], units["eirp_per_person"], units["sefd_jy"], units["telescope"]) == ("lyr", "W", "Jy", None)
        assert units["nights"] == "blocks" and units["map_correlation_mean"] == "1" and units["n_done"] == "replicates"
        assert units["noise_sigma"] == ds["noise_sigma"].attrs["units"]
        assert rep["requirements"] == json.loads(json.dumps(answer(ds, "full_map_correlation", 0.9, store)))
        (g,) = rep["requirements"]["groups"]
        assert g["labels"]["distance"] == "10 lyr" and {r["requirement"]["bound"] for r in g["min_eirp"]} <= {
            "at_most", "interpolated", "more_than", "above_ceiling"}
        products = {p["name"]: p for p in http.get(f"/studies/{job['id']}/products").json()}
        assert set(products) == {"quality_vs_nights.png", "requirements.png"}
        for p in products.values():
            r = http.get(p["url"])
            assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
            assert anon.get(p["url"]).status_code == 401
        assert http.get(f"/studies/{job['id']}/products/study.zarr").status_code == 404
        assert http.get(f"/studies/{job['id']}/products/..%2Fspec.json").status_code == 404
        assert http.post(f"/studies/{job['id']}/cancel").status_code == 409
        assert any(s["id"] == job["id"] for s in http.get("/studies").json())
        assert http.get("/studies/" + "0" * 32).status_code == 404 and http.get("/studies/nope").status_code == 404
        # a byte flipped on disk in a stored array (issue 26): the report is refused, naming the array
        # (before, open_study, which the route reads, answered from the damaged value); the array's one
        # chunk file, found on disk
        import glob
        import os

        (chunk,) = [f for f in glob.glob(f"{store}/full_map_correlation_mean/c/**", recursive=True)
                    if os.path.isfile(f)]
        data = bytearray(open(chunk, "rb").read())
        data[len(data) // 2] ^= 0x5A
        open(chunk, "wb").write(data)
        r = http.get(f"/studies/{job['id']}/report")
        assert r.status_code == 409 and "full_map_correlation_mean" in r.json()["detail"], r.text


@pytest.mark.parametrize("change, status, expected", [
    ({"axes": {"telescope": ["GBT", "Nonesuch"]}}, 422, "axes.telescope.1: 'Nonesuch' gives an invalid campaign"),
    ({"axes": {"nights": [0]}}, 422, "axes.nights.0: Input should be greater than or equal to 1"),
    ({"replicates": 0}, 422, "replicates: Input should be greater than or equal to 1"),
    ({"base": {"transmitters": {"catalog": "csv", "csv_path": "/etc/passwd"}}}, 422, "transmitters.catalog: 'csv'"),
    ({"axes": {"nights": [1, 3000]}}, 413, "observation.nights: campaign has an estimated 3000 blocks"),
    ({"replicates": 2000}, 413, "axes: the study has 8000 grid points"),
])
def test_bad_studies_get_the_campaigns_errors(service, change, status, expected):
    spec = study_spec()
    for k, v in change.items():
        if isinstance(v, dict) and k in spec:
            for kk, vv in v.items():
                spec[k][kk] = vv
        else:
            spec[k] = v
    with service.http() as http:
        r = http.post("/studies", json=spec)
    assert r.status_code == status, r.text
    assert any(line.startswith(expected) for line in r.json()["detail"]), r.json()


def test_validate_study_takes_yaml_and_queues_nothing(service):
    with service.http() as http:
        before = len(http.get("/studies").json())
        text = yaml.safe_dump(study_spec(seed=7))
        r = http.post("/studies/validate", content=text, headers={"content-type": "text/yaml"})
        assert r.status_code == 200, r.text
        assert r.json()["valid"] and r.json()["points"] == 8 and r.json()["spec"]["axes"]["nights"] == [1, 3]
        same = http.post("/studies/validate", json=study_spec(seed=7)).json()
        assert same["spec"] == r.json()["spec"]  # JSON and YAML: one spec
        r = http.post("/studies/validate", content=b"axes:\n  nights: [0]\n", headers={"content-type": "application/yaml"})
        assert r.status_code == 422 and r.json()["detail"] == [
            "base: Field required", "axes.nights.0: Input should be greater than or equal to 1"], r.text
        r = http.post("/studies", content=b"- a\n", headers={"content-type": "application/yaml"})
        assert r.status_code == 422 and r.json()["detail"][0].startswith("<root>: Input should be a valid dictionary")
        assert len(http.get("/studies").json()) == before


def test_cancel_keeps_finished_points(service):
    with service.http() as http:
        job = http.post("/studies", json=study_spec(seed=5, nights=(1, 2, 4), eirp=("300 W", "1 kW", "3 kW", "10 kW"),
                                                    replicates=3)).json()
        wait_study(http, job["id"], until=lambda s: s["done_points"] >= 4)
        r = http.post(f"/studies/{job['id']}/cancel")
        assert r.status_code == 200, r.text
        end = wait_study(http, job["id"])
        assert end["state"] == "cancelled", end
        store = service.data / "studies" / job["id"] / "study.zarr"
        done = read_group(store, None, "done").astype(bool)
        assert 4 <= done.sum() < done.size == end["total_points"] == 36
        assert np.isfinite(read_group(store, None, "map_correlation")[done]).all()
        assert http.get(f"/studies/{job['id']}/report").status_code == 200  # the finished points are reported


def test_sigkill_mid_study_then_restart_resumes(dask_procs, tmp_path):
    """SIGKILL the service mid-study (workers frozen so it lands mid-run), restart it: the study
    resumes from the store's done flags, and its metrics equal an uninterrupted run's."""
    spec = study_spec(seed=9, nights=(1, 2, 4), eirp=("300 W", "1 kW", "3 kW", "10 kW"), replicates=3)
    svc = Service(tmp_path / "data", dask_procs.address).start()
    try:
        with svc.http() as h:
            job = h.post("/studies", json=spec).json()
            wait_study(h, job["id"], until=lambda s: s["done_points"] >= 4, timeout=180)
            dask_procs.signal_workers(signal.SIGSTOP)
        svc.kill()
    finally:
        dask_procs.signal_workers(signal.SIGCONT)
    deadline = time.monotonic() + 60
    while not dask_procs.idle():  # tasks that were running when the service died finish on their own
        assert time.monotonic() < deadline
        time.sleep(0.2)
    store = svc.data / "studies" / job["id"] / "study.zarr"
    done_before = read_group(store, None, "done").astype(bool)
    before = read_group(store, None, "map_correlation")
    assert 4 <= done_before.sum() < done_before.size, done_before.sum()
    svc.start()
    try:
        with svc.http() as h:
            end = wait_study(h, job["id"])
            assert end["state"] == "done" and end["attempts"] == 2, end
            assert end["resumed_points"] == done_before.sum() and end["done_points"] == 36
            ref = wait_study(h, h.post("/studies", json=spec).json()["id"])
            assert ref["state"] == "done" and ref["resumed_points"] == 0
        after = read_group(store, None, "map_correlation")
        np.testing.assert_array_equal(after[done_before], before[done_before])  # finished points kept, not redone
        ref_store = svc.data / "studies" / ref["id"] / "study.zarr"
        # the points redone after the restart agree with a fresh run to rounding, not bitwise: since
        # issue 28 every point's solve shares the forward product's eigen-decompositions, which a
        # resumed run recomputes from the stored H on another worker process (measured: 1.4e-12
        # relative on 1 of 36 points under load, which failed the old rtol of 1e-12)
        np.testing.assert_allclose(after, read_group(ref_store, None, "map_correlation"), rtol=1e-10, atol=0)
    finally:
        svc.stop()


@pytest.mark.skipif(not __import__("shutil").which("chromium"), reason="chromium not installed (apt-get install -y chromium)")
def test_dashboard_studies_section_shows_progress_requirements_and_plots(dask_procs, tmp_path):
    import re
    import subprocess

    svc = Service(tmp_path / "data", dask_procs.address).start()
    try:
        with svc.http() as h:
            job = h.post("/studies", json=study_spec(seed=3)).json()
            assert wait_study(h, job["id"])["state"] == "done"
        cmd = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-sync",
               f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=8000", "--dump-dom",
               f"{svc.url}/#study-{job['id']}"]
        dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
        assert f'data-study="{job["id"]}"' in dom  # the list row
        assert re.search(r'id="study-detail"[^>]*data-state="done"', dom), dom[-3000:]
        bounds = re.findall(r'<tr data-bound="([a-z_]+)"', dom)
        assert len(bounds) == 2 and set(bounds) <= {"at_most", "interpolated", "more_than", "above_ceiling"}
        assert "10 lyr" in dom and "minimum nights [blocks]" in dom
        loaded = set(re.findall(r'<img[^>]*data-product="([^"]+)"[^>]*data-loaded="1"', dom))
        assert loaded == {"quality_vs_nights.png", "requirements.png"}, loaded
    finally:
        svc.stop()
