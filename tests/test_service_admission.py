"""Admission work is bounded (issue 15, defect 6), against a real ``technomap serve`` (uvicorn).

* the whole campaign's size is estimated (every night, ``nights x 24 h / time_step x
  channels`` for a ground observer) and an over-size one is refused with 413 before any
  ephemeris work;
* planning runs in a separate process with a time budget (``TECHNOMAP_PLAN_SECONDS``): over
  budget it is killed and the request gets 413 with a ``path: message`` line;
* a client that disconnects while its campaign is planned leaves no job.

Before the fix the 400-night ground spec took ~13 s of planning in the request handler (131 s
before the planner was sped up), the 2-night 0.1 s spec planned for minutes (one night only
was estimated), and a disconnected client's job was queued anyway.
"""
from __future__ import annotations

import json
import time

import httpx
import pytest

from test_service_support import Service, small_spec, wait_job

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(300)]
BUDGET = 3.0


def ground_spec(nights: int, **observation) -> dict:
    from mission.campaign.spec import dump_spec, example_spec

    spec = json.loads(dump_spec(example_spec("ground"), "json"))
    spec["observation"].update({"nights": nights, **observation})
    return spec


def _service(tmp_path_factory, name: str, budget: float):
    s = Service(tmp_path_factory.mktemp(name) / "data",
                env={"TECHNOMAP_N_WORKERS": "1", "TECHNOMAP_PLAN_SECONDS": str(budget)}).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from _service(tmp_path_factory, "admission", BUDGET)


#: a budget no ground plan meets (worker hand-off and ephemeris alone take longer), so the
#: over-budget path is tested whatever the planner's speed (a 400-night plan now fits in 3 s)
TIGHT_BUDGET = 0.05


@pytest.fixture(scope="module")
def tight_service(tmp_path_factory):
    yield from _service(tmp_path_factory, "admission-tight", TIGHT_BUDGET)


def _no_jobs_left(service, http):
    assert http.get("/jobs").json() == []
    assert list((service.data / "jobs").iterdir()) == []


def test_campaign_over_the_planning_budget_is_refused_in_time(tight_service):
    """A ground campaign whose estimate passes but whose planning does not finish in the budget:
    refused at the deadline with one line, the planner stopped, no job left."""
    service, BUDGET = tight_service, TIGHT_BUDGET  # noqa: N806
    spec = ground_spec(30)
    assert len(json.dumps(spec)) < 1000
    with service.http() as h:
        r = h.post("/campaigns", json=spec, timeout=60)  # a hang guard, not a timing claim
        assert r.status_code == 413, r.text
        lines = r.json()["detail"]
        assert isinstance(lines, list) and len(lines) == 1, lines
        assert lines[0].startswith("observation.nights: planning this campaign takes longer than"), lines
        assert f"{BUDGET:g} s" in lines[0] and "TECHNOMAP_PLAN_SECONDS" in lines[0]
        # (before: ~13 s of planning in the request handler; the line above is only written when
        # the budget's deadline stopped the planner, which is what this checks, not a wall clock)
        r = h.post("/campaigns/validate", content=json.dumps(spec), headers={"content-type": "application/json"})
        assert r.status_code == 413 and "planning this campaign" in r.json()["detail"][0], r.text
        _no_jobs_left(service, h)


def test_whole_campaign_is_estimated_before_planning(service):
    """2 nights at 0.1 s: 2 x 864,000 samples x 400 channels, refused by the estimate at once."""
    with service.http() as h:
        # refused by the estimate, which names the pixel count; the planner never ran (before: it
        # was still planning at 150 s). The timeout guards a hang; it is not a timing claim.
        r = h.post("/campaigns", json=ground_spec(2, time_step="0.1 s"), timeout=60)
        assert r.status_code == 413, r.text
        lines = r.json()["detail"]
        assert lines[0].startswith("observation: campaign has an estimated 6.91e+08 pixels"), lines
        # every night counts: 3 nights at 10 s x 400 channels pass one night's bound but not three
        r = h.post("/campaigns", json=ground_spec(60, time_step="10 s", channels=1000), timeout=20)
        assert r.status_code == 413 and "estimated 5.18e+08 pixels" in r.json()["detail"][0], r.text
        _no_jobs_left(service, h)


def test_client_that_disconnects_while_planning_leaves_no_job(service):
    spec = ground_spec(150)  # ~1 s of planning (> the 0.3 s the client waits), inside the budget
    with pytest.raises(httpx.TimeoutException):
        with service.http() as h:
            h.post("/campaigns", json=spec, timeout=0.3)
    time.sleep(BUDGET + 3)  # the plan would be done by now
    with service.http() as h:
        _no_jobs_left(service, h)


def test_normal_campaign_still_goes_through(service):
    with service.http() as h:
        r = h.post("/campaigns", json=small_spec(nights=1))
        assert r.status_code == 201, r.text
        assert wait_job(h, r.json()["id"])["state"] == "done"
        r = h.post("/campaigns", json=ground_spec(2))  # a ground campaign well inside the budget
        assert r.status_code == 201, r.text
        h.post(f"/jobs/{r.json()['id']}/cancel")


@pytest.mark.slow
def test_slow_planning_specs_do_not_delay_a_normal_post(service):
    """Six large ground specs, each planning up to the budget, are submitted at once; a normal
    small campaign submitted after them is admitted while most of them are still planning.
    Before (issue 26): it waited behind all six (one planner slot, and asyncio's default
    executor, 6 threads on 2 cores, all held by them): it came back after the others. The order
    of completions is what is checked, not a wall clock."""
    import threading

    done, lock = [], threading.Lock()

    def slow(i):
        with service.http() as h:
            r = h.post("/campaigns/validate", json=ground_spec(400 + i), timeout=300)
        with lock:
            done.append(("slow", r.status_code))

    threads = [threading.Thread(target=slow, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    while not done:  # the first slow one has come back: the other five are queued for a planner by now
        time.sleep(0.1)
    with service.http() as h:
        r = h.post("/campaigns/validate", json=small_spec(nights=1), timeout=300)
        seconds = r.elapsed.total_seconds()  # reported, not asserted
    with lock:
        pending = 6 - len(done)
    for t in threads:
        t.join(300)
    print(f"normal spec admitted in {seconds:.1f} s with {pending} of 6 slow specs still planning; slow results {done}")
    assert r.status_code == 200, r.text
    assert pending >= 3, f"only {pending} of 6 slow specs were still planning when the normal one was admitted"
    assert {code for _, code in done} <= {200, 413}, done


def ground_study(nights: list[int]) -> dict:
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    spec = json.loads(dump_spec(example_study("ground"), "json"))
    spec["axes"] = {"nights": nights}
    return spec


def test_study_over_the_planning_budget_is_refused_in_time(tight_service):
    """``POST /studies`` plans in the same killable process as campaigns, within the same budget.
    Before: the study was planned in the request thread with no budget (201 after the plan)."""
    service, BUDGET = tight_service, TIGHT_BUDGET  # noqa: N806
    with service.http() as h:
        r = h.post("/studies", json=ground_study([20, 30]), timeout=120)
        assert r.status_code == 413, r.text
        lines = r.json()["detail"]
        assert len(lines) == 1 and lines[0].startswith("axes: planning this study takes longer than"), lines
        assert f"{BUDGET:g} s" in lines[0] and "TECHNOMAP_PLAN_SECONDS" in lines[0]
        assert h.get("/studies").json() == []
