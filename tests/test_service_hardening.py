"""Hardening: Host allow-list, liveness-only /health without the token, CSP, token-file modes,
private data files, and CLI specs that are not UTF-8 or are nested too deeply."""
from __future__ import annotations

import json
import logging
import os
import stat
import subprocess
import sys

import pytest
from click.testing import CliRunner
from fastapi.testclient import TestClient

from mission.cli import main
from mission.service.app import create_app
from mission.service.jobs import JobStore
from mission.service.settings import Settings

TOKEN = "t0ken-for-tests-only-0123456789"


class _FakeQueue:
    def running(self):
        return ["f" * 32]

    def unrecorded(self):
        return {}


class _FakeClient:
    status = "running"
    dashboard_link = "http://10.0.0.5:8787/status"

    def scheduler_info(self, n_workers=-1):
        return {"address": "tcp://10.0.0.5:8786", "workers": {"w": {}}}


def _app(tmp_path, **kw):
    """The app with what its lifespan would set up, but no Dask and no queue threads."""
    from mission.service.guards import DataRootProbe
    from mission.service.searches import SearchQueue
    from mission.service.studies import StudyQueue

    app = create_app(Settings(data=tmp_path / "data", **kw))
    (tmp_path / "data" / "jobs").mkdir(parents=True, exist_ok=True)
    app.state.store = JobStore(tmp_path / "data" / "jobs.sqlite")
    app.state.queue, app.state.client = _FakeQueue(), _FakeClient()
    app.state.studies = StudyQueue(tmp_path / "data", None, app.state.settings)  # not started
    app.state.searches = SearchQueue(tmp_path / "data", None, app.state.settings)  # not started
    app.state.data_probe = DataRootProbe(tmp_path / "data")
    return app


def test_host_header_allow_list_blocks_dns_rebinding(tmp_path):
    c = TestClient(_app(tmp_path), base_url="http://127.0.0.1:8000")
    assert c.get("/").status_code == 200
    assert c.get("/", headers={"host": "localhost:8000"}).status_code == 200
    r = c.get("/health", headers={"host": "attacker.example:8000"})
    assert r.status_code == 400, r.text  # before: 200 with job ids and the scheduler address


def test_health_without_token_is_liveness_only(tmp_path):
    c = TestClient(_app(tmp_path, token=TOKEN), base_url="http://127.0.0.1:8000")
    anon = c.get("/health").json()
    assert set(anon) == {"status", "version"}, anon  # before: dask address and running job ids
    full = c.get("/health", headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert full["dask"]["scheduler"] == "tcp://10.0.0.5:8786" and full["running"] == ["f" * 32]
    assert full["job_store"]["status"] == "ok"


def test_pages_carry_a_content_security_policy(tmp_path):
    """The dashboard and /docs: scripts and styles from this origin only, nothing inline."""
    c = TestClient(_app(tmp_path), base_url="http://127.0.0.1:8000")
    csp = c.get("/").headers["content-security-policy"]
    directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
    assert directives["script-src"] == "'self'" and directives["frame-ancestors"] == "'none'"
    assert c.get("/static/app.js").headers["x-content-type-options"] == "nosniff"
    docs = c.get("/docs")  # before: script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net
    assert docs.headers["content-security-policy"] == csp, docs.headers["content-security-policy"]
    assert "<script>" not in docs.text and "https://" not in docs.text and "style=" not in docs.text


@pytest.mark.parametrize("mode, outcome", [(0o600, "ok"), (0o640, "warn"), (0o644, "warn"), (0o666, "refuse")])
def test_token_file_modes(tmp_path, caplog, mode, outcome):
    path = tmp_path / "token"
    path.write_text(TOKEN)
    os.chmod(path, mode)
    with caplog.at_level(logging.WARNING, logger="technomap.service"):
        if outcome == "refuse":
            with pytest.raises(ValueError, match="writable by group or others"):
                Settings(token_file=path)
            return
        s = Settings(token_file=path)
    assert s.token_value == TOKEN
    assert ("readable by group or others" in caplog.text) == (outcome == "warn")


def test_job_database_is_private(tmp_path):
    store = JobStore(tmp_path / "data" / "jobs.sqlite")
    store.add("a" * 32, "x", {}, "h", 1, 1)
    for name in ("jobs.sqlite", "jobs.sqlite-wal"):
        assert stat.S_IMODE(os.stat(tmp_path / "data" / name).st_mode) == 0o600, name  # before: 0644
    assert stat.S_IMODE(os.stat(tmp_path / "data").st_mode) == 0o700


SPECS = {
    "utf16.yaml": "name: x\n".encode("utf-16"),
    "latin1.yaml": "name: café\n".encode("latin-1"),
    "deep.yaml": b"a: " + b"[" * 4000 + b"]" * 4000 + b"\n",
    "deep.json": b'{"a": ' + b"[" * 5000 + b"]" * 5000 + b"}",
}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_cli_bad_spec_files_give_one_line(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(SPECS[name])
    r = CliRunner().invoke(main, ["campaign", "validate", str(path)])
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output  # before: UnicodeDecodeError / RecursionError
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: <file>: "), lines


def test_cli_bad_spec_real_process(tmp_path):
    path = tmp_path / "utf16.yaml"
    path.write_bytes(SPECS["utf16.yaml"])
    r = subprocess.run([sys.executable, "-c", "from mission.cli import main; main()", "campaign", "run", str(path)],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "not UTF-8 text at byte 0" in r.stderr


def test_oversize_bodies_get_413_with_a_detail_list_declared_or_chunked(tmp_path):
    c = TestClient(_app(tmp_path, token=TOKEN), base_url="http://127.0.0.1:8000")
    big = b"{" + b" " * 1_100_000 + b"}"

    def chunks():
        for i in range(0, len(big), 65536):
            yield big[i:i + 65536]

    for kw in ({"content": big}, {"content": chunks()}):  # Content-Length, then Transfer-Encoding: chunked
        r = c.post("/campaigns", headers={"content-type": "application/json"}, **kw)
        assert r.status_code == 413, (r.status_code, r.text)  # before: 400 for the chunked body
        assert r.json()["detail"] == ["<body>: request body larger than 1000000 bytes"]  # before: a plain string


@pytest.mark.parametrize("section, field, value, expected", [
    ("observation", "nights", True, "observation: nights: expected a number or string, got the boolean true"),
    ("noise", "snr", float("inf"), "noise.snr: Input should be a finite number"),
    ("noise", "snr", float("nan"), "noise.snr: Input should be a finite number"),
])
def test_spec_numbers_are_strict(section, field, value, expected):
    import json

    from mission.campaign.spec import SpecError, dump_spec, example_spec, parse_spec

    spec = json.loads(dump_spec(example_spec("distant"), "json"))
    spec[section][field] = value
    if section == "noise":
        spec["noise"]["kind"] = "snr"
    with pytest.raises(SpecError) as err:  # before: accepted (nights=1; noise silently off)
        parse_spec(json.loads(json.dumps(spec)), "request")
    assert expected in err.value.lines


def test_idempotency_key_returns_the_first_job(tmp_path):
    """Before: a client retry created a duplicate job (the header was ignored)."""
    from mission.service.queue import JobQueue
    from test_service_support import small_spec

    app = _app(tmp_path)
    app.state.queue = JobQueue(app.state.store, tmp_path / "data", None, app.state.settings)  # not started
    c = TestClient(app, base_url="http://127.0.0.1:8000")
    first = c.post("/campaigns", json=small_spec(nights=1), headers={"Idempotency-Key": "retry-1"})
    again = c.post("/campaigns", json=small_spec(nights=1), headers={"Idempotency-Key": "retry-1"})
    assert (first.status_code, again.status_code) == (201, 200), (first.text, again.text)
    assert again.json()["id"] == first.json()["id"] and again.json()["existing"] is True
    other = c.post("/campaigns", json=small_spec(nights=2), headers={"Idempotency-Key": "retry-1"})
    assert other.status_code == 422 and other.json()["detail"][0].startswith("Idempotency-Key: 'retry-1' was used")
    fresh = c.post("/campaigns", json=small_spec(nights=1))
    assert fresh.status_code == 201 and fresh.json()["id"] != first.json()["id"]
    assert len(list((tmp_path / "data" / "jobs").iterdir())) == 2


@pytest.mark.parametrize("ylm, expected", [
    ("+".join(["2,1"] * 65), "transmitters: ylm: more than 64 terms"),
    ("95,3", "transmitters: ylm: degree L = 95 is above the limit of 90"),
    ("1,0," + "1" * 41_000, "transmitters.ylm: String should have at most 2000 characters"),
])
def test_ylm_catalogue_strings_are_bounded(ylm, expected):
    """Before: a 41 KB ylm string was accepted and took 14 s to admit."""
    import json

    from mission.campaign.spec import SpecError, dump_spec, example_spec, parse_spec

    spec = json.loads(dump_spec(example_spec("distant"), "json"))
    spec["transmitters"] = {"catalog": "ylm", "ylm": ylm}
    with pytest.raises(SpecError) as err:
        parse_spec(spec, "request")
    assert any(line.startswith(expected) for line in err.value.lines), err.value.lines


@pytest.mark.parametrize("name, found", [("bad\x00name", "U+0000"), ("tab\there", "U+0009"), ("esc\x1b[31m", "U+001B"),
                                         ("c1\x85", "U+0085")])
def test_names_products_cannot_carry_are_refused_at_the_spec(tmp_path, name, found):
    """Before: a NUL in a campaign name was accepted and its ``stack.nc`` was a permanent 409
    ("being written; retry"). Campaigns and studies, over the API and the CLI, get one line."""
    c = TestClient(_app(tmp_path, token=TOKEN), base_url="http://127.0.0.1:8000")
    auth = {"Authorization": f"Bearer {TOKEN}"}
    line = f"name: control characters are not allowed (found {found}); use 1-200 printable characters"
    r = c.post("/campaigns/validate", json={"name": name}, headers=auth)
    assert r.status_code == 422 and r.json()["detail"] == [line], (r.status_code, r.text)
    # POST /campaigns and /studies validate with the same models (queue.admit, StudyQueue.submit)
    from pydantic import ValidationError

    from mission.campaign.spec import CampaignSpec, format_errors
    from mission.study.spec import StudySpec

    for model, body in ((CampaignSpec, {"name": name}), (StudySpec, {"name": name, "base": {}}),
                        (CampaignSpec, {"observer": {"kind": "ground", "telescope": {
                            "name": name, "sefd": 10, "lat": 0, "lon": 0}}})):
        with pytest.raises(ValidationError) as err:
            model.model_validate(body)
        assert any(e.endswith(line) for e in format_errors(err.value)), format_errors(err.value)
    spec = tmp_path / "c.json"
    spec.write_text(json.dumps({"name": name}))
    r = CliRunner().invoke(main, ["campaign", "validate", str(spec)])
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert r.output.strip().splitlines() == [f"{spec}: {line}"]


def test_study_size_limit_comes_before_any_per_value_work(tmp_path):
    """Before (issue 26): a 10,000-value axis cost 107 s of API CPU (per-value quantity parsing,
    an O(n²) duplicate check) before its 413. Values that would each fail validation prove the
    order: the answer is the size 413, not 10,000 value errors."""
    from mission.service.studies import Rejected, admit_study  # what POST /studies runs first

    body = {"name": "big", "base": {}, "axes": {"distance": ["not a distance"] * 10_000}}
    with pytest.raises(Rejected) as rejected:
        admit_study(body, None)
    assert rejected.value.status == 413
    assert rejected.value.lines == ["axes: the study has 10000 grid points, more than this service's limit of 5000; "
                                    "sweep fewer values or split it (the CLI runs larger studies)"]
    from pydantic import ValidationError

    from mission.campaign.spec import format_errors
    from mission.study.spec import MAX_POINTS, StudySpec

    with pytest.raises(ValidationError) as err:  # the CLI's own (larger) limit, also before the values
        StudySpec.model_validate({"base": {}, "axes": {"distance": ["x"] * 1000, "nights": list(range(1, 1001))},
                                  "replicates": 2})
    assert format_errors(err.value) == [f"axes: the grid has 2000000 points > {MAX_POINTS}; sweep fewer values "
                                        "or split the study"]


def test_job_routes_answer_503_with_a_reason_while_the_job_store_is_gone(tmp_path):
    """Before (issue 26): GET /jobs, /jobs/{id}, the products and cancel answered 500 while the
    job database was deleted. Now 503, the reason in one line, and Retry-After."""
    app = _app(tmp_path, token=TOKEN)
    c = TestClient(app, base_url="http://127.0.0.1:8000", raise_server_exceptions=False)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    assert c.get("/jobs", headers=auth).status_code == 200
    (tmp_path / "data" / "jobs.sqlite").unlink()
    job = "a" * 32
    for method, route in (("get", "/jobs"), ("get", f"/jobs/{job}"), ("get", f"/jobs/{job}/products"),
                          ("get", f"/jobs/{job}/products/map.nc"), ("post", f"/jobs/{job}/cancel"),
                          ("get", f"/jobs/{job}/details")):
        r = getattr(c, method)(route, headers=auth)
        assert r.status_code == 503, (route, r.status_code, r.text)
        assert r.headers["retry-after"] == "5"
        (line,) = r.json()["detail"]
        assert "jobs.sqlite was deleted or replaced while the service ran" in line and line.endswith("retry later")
    assert c.get("/health", headers=auth).json()["status"] == "degraded"


def test_idempotency_key_survives_a_rebuilt_job_database(tmp_path):
    """Before (issue 26): the keys were not rebuilt with the job records, so a retry after
    ``jobs.sqlite`` was lost and rebuilt from the job folders queued a duplicate job. The key
    now lives in the job's folder too (``idempotency_key.json``) and comes back with its record."""
    from mission.service.jobs import JobStore
    from mission.service.queue import JobQueue
    from test_service_support import small_spec

    app = _app(tmp_path)
    app.state.queue = JobQueue(app.state.store, tmp_path / "data", None, app.state.settings)  # not started
    c = TestClient(app, base_url="http://127.0.0.1:8000")
    first = c.post("/campaigns", json=small_spec(nights=1), headers={"Idempotency-Key": "retry-rebuilt"})
    assert first.status_code == 201, first.text
    app.state.store.close()
    for p in (tmp_path / "data").glob("jobs.sqlite*"):
        p.unlink()
    store = JobStore(tmp_path / "data" / "jobs.sqlite")  # a fresh, empty database: the records are lost
    queue = JobQueue(store, tmp_path / "data", None, app.state.settings)
    assert store.ids() == set() and queue.rebuild() == [first.json()["id"]]
    app.state.store, app.state.queue = store, queue
    again = c.post("/campaigns", json=small_spec(nights=1), headers={"Idempotency-Key": "retry-rebuilt"})
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"], again.text
    assert len(list((tmp_path / "data" / "jobs").iterdir())) == 1  # no duplicate folder either
