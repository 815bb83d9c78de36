"""Campaign and study stores on object storage, tested against a real S3 server (moto's, on loopback).

The reference for every check is outside the code under test: the S3 server's own view of
its objects (read with a plain boto3 client, not s3fs), a local run of the same spec (bytes
compared object by object), and real ``dask scheduler`` / ``dask worker`` processes started
in empty working directories of their own (tests/objectstore.py).
"""
import json
import os
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from mission.campaign.blocks import block_payload, block_task
from mission.campaign.planner import plan_campaign
from mission.campaign.spec import CampaignSpec
from mission.campaign.store import prepare_store
from mission.cli import main
from test_store_integrity import SPEC as INTEGRITY_SPEC
from workers import storage

BUCKET = "technomap"
SPEC = {**INTEGRITY_SPEC, "name": "s3-test",  # tests/test_store_integrity.py's campaign, 4 blocks of 120 x 40
        "observation": {**INTEGRITY_SPEC["observation"], "nights": 4}}


@pytest.fixture(scope="module")
def denying_server():
    """A second moto server that checks credentials: the ones we hold are unknown to it."""
    from objectstore import MotoServer

    server = MotoServer(auth=True)
    yield server
    server.close()


@pytest.fixture(scope="module")
def plan():
    return plan_campaign(CampaignSpec.model_validate(SPEC))


def keys(server, prefix=""):
    return sorted(server.objects(BUCKET, prefix))


# --- the pre-flight check ---------------------------------------------------------------------------------

def test_probe_passes_and_leaves_no_object(s3_server):
    storage.check_storage(f"s3://{BUCKET}/probe/x.zarr")
    assert keys(s3_server, "probe") == []


def _bad(case, s3_server, denying_server, monkeypatch):
    """(URL, the setting the message must name) for one kind of bad configuration."""
    if case == "endpoint":
        from cluster import free_port

        monkeypatch.setenv("TECHNOMAP_S3_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")  # nothing listens
        return f"s3://{BUCKET}/bad/x.zarr", "TECHNOMAP_S3_ENDPOINT_URL"
    if case == "bucket":
        return "s3://no-such-bucket/bad/x.zarr", "bucket 'no-such-bucket' does not exist"
    monkeypatch.setenv("TECHNOMAP_S3_ENDPOINT_URL", denying_server.endpoint)
    return f"s3://{BUCKET}/bad/x.zarr", "AWS_ACCESS_KEY_ID"


@pytest.mark.parametrize("command", ["campaign", "study"])
@pytest.mark.parametrize("case", ["endpoint", "bucket", "credentials"])
def test_bad_storage_configuration_fails_in_one_line_before_anything_runs(case, command, s3_server, denying_server,
                                                                         monkeypatch):
    url, setting = _bad(case, s3_server, denying_server, monkeypatch)
    t0 = time.perf_counter()
    r = CliRunner().invoke(main, [command, "run", "--out", url, "--workers", "1"])
    assert r.exit_code != 0 and "Traceback" not in r.output
    err = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(err) == 1 and setting in err[0] and url in err[0], r.output
    assert "cluster" not in r.output.split("Error:")[0].split("plan")[-1], "a cluster was started first"
    assert time.perf_counter() - t0 < 30
    assert keys(s3_server, "bad") == [] and denying_server.stored_keys() == []  # nothing written anywhere


@pytest.mark.slow
def test_bad_credentials_from_a_real_cli_process(denying_server, tmp_path):
    """The installed entry point, in its own process and working directory: exit 1, one line."""
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("AWS_")}, **denying_server.env,
           "TECHNOMAP_S3_ENDPOINT_URL": denying_server.endpoint, "AWS_ACCESS_KEY_ID": "unknown-key"}
    r = subprocess.run([sys.executable, "-c", "from mission.cli import main; main()", "campaign", "run", "--out",
                        f"s3://{BUCKET}/denied/x.zarr"], env=env, cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.startswith("Error:")]
    assert len(lines) == 1 and "access denied" in lines[0] and "AWS_ACCESS_KEY_ID" in lines[0], r.stderr
    assert "Traceback" not in r.stderr and denying_server.stored_keys() == [] and list(tmp_path.iterdir()) == []


def test_credentials_in_the_url_are_refused():
    with pytest.raises(storage.StorageError, match="must not be in the URL"):
        storage.check_storage(f"s3://key:secret@{BUCKET}/x.zarr")


# --- write-once objects, the commit marker, resume ---------------------------------------------------------

def test_write_once_chunks_accept_a_retry_and_refuse_other_bytes(s3_server):
    import zarr

    url = f"s3://{BUCKET}/once/w.zarr"
    zarr.create_array(storage.zarr_store(url), name="p", shape=(3,), chunks=(1,), dtype="f4", fill_value=np.nan)
    arr = zarr.open_array(storage.zarr_store(url, write_once=True), path="p", mode="r+")
    arr[1] = 2.5
    first = s3_server.objects(BUCKET, "once/w.zarr/p/c/1")["once/w.zarr/p/c/1"]
    arr[1] = 2.5  # a retried deterministic task: same bytes, accepted
    with pytest.raises(storage.WriteConflict, match="other content"):
        arr[1] = 3.0
    assert s3_server.objects(BUCKET, "once/w.zarr/p/c/1")["once/w.zarr/p/c/1"] == first  # never overwritten


def test_resume_on_s3_recomputes_a_damaged_block_bitwise_and_commit_marks_completion(s3_server, plan):
    url = f"s3://{BUCKET}/resume/c.zarr"
    prepare_store(plan, url)
    for b in plan.blocks:
        block_task(url, block_payload(plan, b))
    before = s3_server.objects(BUCKET, "resume/")
    r = CliRunner().invoke(main, ["campaign", "status", url])
    assert r.exit_code == 0 and "4/4 blocks done" in r.output
    assert "is not complete (no commit marker" in r.output  # never committed: its run did not finish
    c = s3_server.client()
    key = "resume/c.zarr/power/c/3/0/0"
    c.put_object(Bucket=BUCKET, Key=key, Body=before["resume/c.zarr/power/c/0/0/0"])  # a chunk copied over another
    done, damaged = prepare_store(plan, url)
    assert set(damaged) == {3} and not done[3] and done.sum() == 3
    assert key not in s3_server.objects(BUCKET, "resume/")  # discarded, to be written once again
    block_task(url, block_payload(plan, plan.blocks[3]))
    assert s3_server.objects(BUCKET, "resume/") == before  # bitwise, every object
    storage.write_commit(url, "campaign", plan.spec_hash)
    r = CliRunner().invoke(main, ["campaign", "status", url])
    assert r.exit_code == 0 and "not complete" not in r.output
    marker = f"resume/c.zarr/{storage.COMMIT}"
    assert json.loads(s3_server.objects(BUCKET, marker)[marker])["attributes"]["hash"] == plan.spec_hash
    from mission.campaign.pipeline import begin_writing
    from mission.campaign.store import StoreMismatch

    committed = s3_server.objects(BUCKET, "resume/")
    with pytest.raises(StoreMismatch, match="refusing to overwrite"):  # another campaign's run
        begin_writing(SimpleNamespace(spec_hash="0" * 64), url)  # all the owner check reads of a plan
    assert s3_server.objects(BUCKET, "resume/") == committed  # refused before touching it: marker kept


# --- real scheduler and workers, the store only on the S3 server ---------------------------------------

@pytest.fixture(scope="module")
def isolated(s3_server):
    from objectstore import IsolatedCluster

    c = IsolatedCluster(s3_server.env, n_workers=2)
    c.wait()
    yield c
    c.close()


def technomap(args, env, cwd, **kw):
    return subprocess.Popen([sys.executable, "-c", "from mission.cli import main; main()", *args], env=env, cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def local_objects(top) -> dict:
    """``{relative key: bytes}`` of every file under ``top`` (a local run's store and PNGs)."""
    out = {}
    for d, _, files in os.walk(top):
        for f in files:
            path = os.path.join(d, f)
            out[os.path.relpath(path, top).replace(os.sep, "/")] = open(path, "rb").read()
    return out


#: what legitimately differs between two runs of one spec: the CF ``history`` attribute (the UTC
#: time of the run and its command line, which names --out) of the root group and of the map
#: group, in their own zarr.json and in the root's consolidated copy of them. Only that attribute
#: is dropped; every other byte of those zarr.json objects (all array and group metadata) and
#: every other object (chunks, PNGs, commit marker) is compared as stored.
TIME_OR_PATH = ("history",)


def comparable(key: str, data: bytes) -> bytes:
    if not key.endswith("zarr.json"):
        return data
    doc = json.loads(data)
    nodes = [doc, *doc.get("consolidated_metadata", {}).get("metadata", {}).values()]
    for node in nodes:
        for k in TIME_OR_PATH:
            node.get("attributes", {}).pop(k, None)
    return json.dumps(doc, sort_keys=True).encode()


def assert_same_objects(remote: dict, local: dict):
    assert sorted(remote) == sorted(local)
    differ = [k for k in sorted(local) if comparable(k, remote[k]) != comparable(k, local[k])]
    assert differ == [], f"{len(differ)} of {len(local)} objects differ: {differ[:5]}"
    assert any(k.endswith(".png") for k in local) and any(k.endswith(storage.COMMIT) for k in local)


@pytest.mark.slow
@pytest.mark.cluster
def test_example_campaign_on_s3_with_a_killed_worker_is_bitwise_a_local_run(s3_server, isolated, tmp_path):
    """`technomap campaign run` (the embedded example) against the isolated cluster, store on S3 only;
    worker 0 is SIGKILLed after the first block is done: every object equals a local run's."""
    local = tmp_path / "local"
    local.mkdir()
    ref = technomap(["campaign", "run", "--out", str(local / "example.zarr"), "--workers", "2"], isolated.env, local)
    out, err = ref.communicate(timeout=900)
    assert ref.returncode == 0, err
    client_cwd = tmp_path / "client"
    client_cwd.mkdir()
    url = f"s3://{BUCKET}/example/example.zarr"
    run = technomap(["campaign", "run", "--out", url, "--scheduler", isolated.address], isolated.env, client_cwd)
    c, done_at_kill, deadline = s3_server.client(), None, time.time() + 600
    while run.poll() is None and done_at_kill is None and time.time() < deadline:
        listed = c.list_objects_v2(Bucket=BUCKET, Prefix="example/example.zarr/done/c/").get("KeyCount", 0)
        if listed >= 1:
            isolated.workers[0].kill()  # SIGKILL, mid-run
            done_at_kill = listed
        time.sleep(0.1)
    out, err = run.communicate(timeout=900)
    isolated.replace_worker(0)
    assert run.returncode == 0, err
    assert done_at_kill is not None and done_at_kill < 6, f"kill came too late ({done_at_kill} blocks done)"
    assert "blocks: 6 computed, 0 already done" in out
    remote = {k[len("example/"):]: v for k, v in s3_server.objects(BUCKET, "example/").items()}
    assert_same_objects(remote, local_objects(local))
    assert isolated.stray_files() == [] and list(client_cwd.iterdir()) == []  # nothing on any local disk


STUDY = {"name": "s3-study", "axes": {"nights": [1, 2]}, "replicates": 2, "outputs": {"maps": True, "map_lat": 12}}


@pytest.mark.slow
@pytest.mark.cluster
def test_small_study_on_s3_equals_a_local_run_and_reports_beside_the_store(s3_server, isolated, tmp_path):
    from mission.study import example_study

    base = example_study().base.model_dump(mode="json")
    base["target"]["distance"] = 10.0
    base["noise"]["eirp_per_person"] = 1000.0
    spec = tmp_path / "spec" / "study.json"
    spec.parent.mkdir()
    spec.write_text(json.dumps({**STUDY, "base": base}))
    local = tmp_path / "local"
    local.mkdir()
    ref = technomap(["study", "run", str(spec), "--out", str(local / "s.zarr"), "--scheduler", isolated.address],
                    isolated.env, local)
    assert ref.wait(timeout=900) == 0, ref.stderr.read()
    client_cwd = tmp_path / "client"
    client_cwd.mkdir()
    url = f"s3://{BUCKET}/study/s.zarr"
    run = technomap(["study", "run", str(spec), "--out", url, "--scheduler", isolated.address], isolated.env,
                    client_cwd)
    assert run.wait(timeout=900) == 0, run.stderr.read()
    remote = s3_server.objects(BUCKET, "study/")
    rep = technomap(["study", "report", url, "--format", "text"], isolated.env, client_cwd)
    assert rep.wait(timeout=300) == 0, rep.stderr.read()
    assert "not complete" not in rep.stderr.read()
    pngs = sorted(k for k in s3_server.objects(BUCKET, "study/") if k.endswith(".png"))
    assert pngs == ["study/s_quality_vs_nights.png"], pngs
    remote = {k[len("study/"):]: v for k, v in remote.items()}
    got = local_objects(local)
    assert sorted(remote) == sorted(got)
    assert [k for k in sorted(got) if comparable(k, remote[k]) != comparable(k, got[k])] == []
    assert isolated.stray_files() == [] and list(client_cwd.iterdir()) == []
