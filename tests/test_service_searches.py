"""``POST /searches`` (issue 29): a search through the service gives the same JSON document as
``technomap search --format json`` on the same file and seed; files outside the data root
(absolute, ``..``, a symlink out) and bad fields are refused with one-line 422s naming them;
``Idempotency-Key``, cancel and the result's 409 before it finishes."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).parent))

from test_search import noise_file, run  # noqa: E402
from test_service_hardening import _app  # noqa: E402

from mission.service.recovery import cancel_requested  # noqa: E402
from mission.service.searches import SearchQueue  # noqa: E402

BODY = {"files": ["inputs/n.h5"], "nulls": 19, "fap": 0.05, "limit": False, "seed": 3}


def _wait(http, sid, until=lambda job: job["state"] not in ("queued", "running"), tries=1200):
    """The search's record once ``until`` holds (polled every 0.1 s), or as it is after ``tries`` polls."""
    for _ in range(tries):
        job = http.get(f"/searches/{sid}").json()
        if until(job):
            break
        time.sleep(0.1)
    return job


def _service(tmp_path, start=False):
    app = _app(tmp_path)
    if start:
        app.state.searches.start()
    (tmp_path / "data" / "inputs").mkdir(parents=True, exist_ok=True)
    noise_file(tmp_path / "data" / "inputs", seed=5)
    return app, TestClient(app, base_url="http://127.0.0.1:8000")


def test_search_route_result_equals_the_cli_json(tmp_path):
    app, c = _service(tmp_path, start=True)
    try:
        r = c.post("/searches", json=BODY, headers={"Idempotency-Key": "k1"})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        again = c.post("/searches", json=BODY, headers={"Idempotency-Key": "k1"})
        assert again.status_code == 200 and again.json()["id"] == sid  # the retry gets the first record
        job = _wait(c, sid)
        assert job["state"] == "done", job
        assert job["done_points"] == job["total_points"] == 1 and job["progress"] == 1.0
        assert "finished in" in job["last_progress"], job  # the CLI's progress log, its last line
        got = c.get(f"/searches/{sid}/result").json()
        assert [j["id"] for j in c.get("/searches").json()] == [sid]
    finally:
        app.state.searches.stop()
    path = (tmp_path / "data" / "inputs" / "n.h5").resolve()
    cli = run("search", path, "--nulls", "19", "--fap", "0.05", "--no-limit", "--seed", "3", "--format", "json")
    assert cli.exit_code == 0, cli.output
    assert got == json.loads(cli.stdout)


def test_files_outside_the_data_root_are_refused_in_one_line(tmp_path):
    app, c = _service(tmp_path)
    outside = noise_file(tmp_path, name="outside.h5")
    (tmp_path / "data" / "inputs" / "link.h5").symlink_to(outside)
    for name in (str(outside), "../outside.h5", "inputs/link.h5", "inputs/missing.h5"):
        r = c.post("/searches", json=dict(BODY, files=["inputs/n.h5", name]))
        assert r.status_code == 422, (name, r.text)
        (line,) = r.json()["detail"]
        assert line.startswith("files.1: ") and repr(name) in line and "\n" not in line, line
    r = c.post("/searches", json=["inputs/n.h5"])
    assert r.status_code == 422 and r.json()["detail"][0].startswith("<root>: "), r.text
    assert c.get("/searches").json() == [] and not any((tmp_path / "data" / "searches").iterdir())


@pytest.mark.parametrize("field,value", [("nulls", 0), ("fap", 1.5), ("rotation_period", "2h..1h"),
                                         ("rotation_period", "banana"), ("sefd", "3 m"), ("files", []),
                                         ("turbo", 1)])
def test_a_bad_field_is_a_422_naming_it(tmp_path, field, value):
    _, c = _service(tmp_path)
    r = c.post("/searches", json=dict(BODY, **{field: value}))
    assert r.status_code == 422, r.text
    (line,) = r.json()["detail"]
    assert line.startswith(f"{field}: ") and "\n" not in line, line


def test_cancel_a_queued_search_and_no_result(tmp_path):
    _, c = _service(tmp_path)  # the queue is not started: the search stays queued
    sid = c.post("/searches", json=BODY).json()["id"]
    assert c.get(f"/searches/{sid}/result").status_code == 409
    r = c.post(f"/searches/{sid}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled", r.text
    assert c.get(f"/searches/{sid}").json()["state"] == "cancelled"
    assert c.get("/searches/" + "0" * 32).status_code == 404
    assert c.get("/studies").json() == []  # a search is not a study: its own records


def test_cancel_a_running_search_kills_its_process(tmp_path):
    app, c = _service(tmp_path, start=True)
    try:
        sid = c.post("/searches", json=dict(BODY, nulls=5000, fap=0.001)).json()["id"]  # minutes of work
        job = _wait(c, sid, lambda j: j["state"] == "running" and j["last_progress"], 300)
        assert job["state"] == "running", job
        proc = app.state.searches._running[sid].client.proc
        assert c.post(f"/searches/{sid}/cancel").status_code == 200
        assert proc.wait(timeout=30) != 0  # killed, not finished
        job = _wait(c, sid, lambda j: j["state"] != "running", 300)
        assert job["state"] == "cancelled", job
        assert c.get(f"/searches/{sid}/result").status_code == 409
        assert c.post(f"/searches/{sid}/cancel").json()["state"] == "cancelled"
    finally:
        app.state.searches.stop()


def test_lost_records_are_rebuilt_from_the_search_folders(tmp_path):
    """``searches.sqlite`` deleted: each folder's record comes back (a result → done, a cancel
    request → cancelled, otherwise queued), and its Idempotency-Key still names it."""
    app, c = _service(tmp_path)
    ids = [c.post("/searches", json=dict(BODY, seed=s), headers={"Idempotency-Key": f"k{s}"}).json()["id"]
           for s in range(3)]
    c.post(f"/searches/{ids[1]}/cancel")
    (tmp_path / "data" / "searches" / ids[2] / "result.json").write_text("{}")
    app.state.searches.records.close()
    (tmp_path / "data" / "searches.sqlite").unlink()
    q = app.state.searches = SearchQueue(tmp_path / "data", None, app.state.settings)
    assert sorted(q.rebuild()) == sorted(ids)
    assert [c.get(f"/searches/{i}").json()["state"] for i in ids] == ["queued", "cancelled", "done"]
    again = c.post("/searches", json=dict(BODY, seed=0), headers={"Idempotency-Key": "k0"})
    assert again.status_code == 200 and again.json()["id"] == ids[0]


def test_a_search_the_cli_refuses_fails_with_its_one_line_error(tmp_path):
    app, c = _service(tmp_path, start=True)
    try:
        sid = c.post("/searches", json=dict(BODY, limit=True, target="--no-such-target", sefd="10 Jy")).json()["id"]
        job = _wait(c, sid)
        assert job["state"] == "failed" and "--no-such-target" in job["error"] and "\n" not in job["error"], job
        assert c.get(f"/searches/{sid}/result").status_code == 409
    finally:
        app.state.searches.stop()


def test_health_reports_the_search_records(tmp_path):
    app, c = _service(tmp_path)
    assert c.get("/health").json()["search_store"]["status"] == "ok"
    (tmp_path / "data" / "searches.sqlite").unlink()
    health = c.get("/health").json()
    assert health["status"] == "degraded" and health["search_store"]["status"] == "missing", health
    r = c.post("/searches", json=BODY)
    assert r.status_code == 503 and r.json()["detail"][0].startswith("search records: missing"), r.text


@pytest.mark.slow
@pytest.mark.cluster
def test_a_real_serve_runs_a_search_and_keeps_its_record_across_a_restart(tmp_path):
    """``technomap serve`` (its lifespan starts and stops the search queue): the route's result is
    the CLI's document, and after a restart the record and result are still there."""
    from test_service_support import Service

    data = tmp_path / "data"
    (data / "inputs").mkdir(parents=True)
    noise_file(data / "inputs", seed=5)
    svc = Service(data, env={"TECHNOMAP_N_WORKERS": "1"}).start()
    try:
        with svc.http() as h:
            sid = h.post("/searches", json=BODY).json()["id"]
            job = _wait(h, sid)
            assert job["state"] == "done", job
            got = h.get(f"/searches/{sid}/result").json()
    finally:
        svc.stop()
    svc.start()
    try:
        with svc.http() as h:
            assert h.get(f"/searches/{sid}").json()["state"] == "done"
            assert h.get(f"/searches/{sid}/result").json() == got
    finally:
        svc.stop()
    cli = run("search", (data / "inputs" / "n.h5").resolve(), "--nulls", "19", "--fap", "0.05", "--no-limit",
              "--seed", "3", "--format", "json")
    assert got == json.loads(cli.stdout)


def test_a_shutdown_requeues_a_running_search_instead_of_cancelling_it(tmp_path):
    app, c = _service(tmp_path, start=True)
    q = app.state.searches
    sid = c.post("/searches", json=dict(BODY, nulls=5000, fap=0.001)).json()["id"]  # minutes of work
    job = _wait(c, sid, lambda j: j["state"] == "running", 300)
    assert job["state"] == "running", job
    proc = q._running[sid].client.proc
    q.stop()
    assert proc.poll() is not None  # the search process is gone with the service
    q2 = SearchQueue(tmp_path / "data", None, app.state.settings)  # not started: the record as a restart finds it
    try:
        assert q2.records.get(sid).state == "queued"
        assert not cancel_requested(tmp_path / "data", sid, "searches")
    finally:
        q2.records.close()
