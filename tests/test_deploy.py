"""Every file in deploy/ parses, and its command lines are the ones the tests run locally."""
from __future__ import annotations

import ast
import json
import re
import shlex
from pathlib import Path

import pytest
import yaml

from test_service_support import API_CMD, SCHEDULER_CMD, WORKER_CMD

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
TLS = ["--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem"]
#: the scheduler speaks TLS only (issue 15: an untokened client ran code on the workers)
SCHED = SCHEDULER_CMD.format(host="0.0.0.0", port=8786).split() + ["--protocol", "tls"] + TLS


def worker(address, name):
    return WORKER_CMD.format(scheduler=address, name=name).split() + TLS


def api(address):
    return API_CMD.format(host="0.0.0.0", port=8000, data="/data", scheduler=address).split()


def _yaml(name):
    return list(yaml.safe_load_all((DEPLOY / name).read_text()))


def test_every_yaml_file_parses():
    files = sorted(DEPLOY.rglob("*.y*ml"))
    assert {f.name for f in files} >= {"docker-compose.yml", "daskcluster.yaml", "api.yaml"}
    for f in files:
        docs = list(yaml.safe_load_all(f.read_text()))
        assert docs and all(isinstance(d, dict) for d in docs), f


def test_dockerfile():
    lines = [l.strip() for l in (DEPLOY / "Dockerfile").read_text().splitlines()]
    instructions = [l for l in lines if l and not l.startswith("#")]
    known = {"FROM", "ENV", "WORKDIR", "COPY", "RUN", "USER", "VOLUME", "EXPOSE", "CMD"}
    assert all(l.split()[0] in known for l in instructions), instructions
    assert instructions[0].startswith("FROM python:3.11")
    assert any(l.startswith("RUN pip install") and "-e ." in l for l in instructions)
    expose = [l for l in instructions if l.startswith("EXPOSE")][0].split()[1:]
    assert set(expose) == {"8000", "8786"}
    cmd = json.loads([l for l in instructions if l.startswith("CMD")][0][3:])
    assert cmd == api("tls://scheduler:8786")
    assert "USER technomap" in instructions  # not root


def test_compose_commands_and_shared_volume():
    (doc,) = _yaml("docker-compose.yml")
    svc = doc["services"]
    assert shlex.split(svc["scheduler"]["command"]) == SCHED
    workers = [n for n in svc if n.startswith("worker")]
    assert len(workers) == 2
    for n in workers:
        assert shlex.split(svc[n]["command"]) == worker("tls://scheduler:8786", n)
    assert shlex.split(svc["api"]["command"]) == api("tls://scheduler:8786")
    for n in workers + ["api"]:
        assert "data:/data" in svc[n]["volumes"]
    for n in workers + ["api", "scheduler"]:
        assert "certs:/certs:ro" in svc[n]["volumes"]
        assert svc[n]["environment"]["DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION"] == "True"
    assert shlex.split(svc["certs"]["command"])[:3] == ["python", "deploy/make_certs.py", "/certs"]
    assert svc["scheduler"]["depends_on"]["certs"]["condition"] == "service_completed_successfully"
    env = svc["api"]["environment"]
    assert (env["TECHNOMAP_TLS_CA_FILE"], env["TECHNOMAP_TLS_CERT"], env["TECHNOMAP_TLS_KEY"]) == tuple(TLS[1::2])
    assert "data" in doc["volumes"]
    assert svc["api"]["environment"]["TECHNOMAP_TOKEN_FILE"].startswith("/run/secrets/")
    assert all(p.startswith("127.0.0.1:") for p in svc["api"]["ports"])  # published on loopback only
    assert all(s.get("image") == "technomap:latest" for s in svc.values())


def test_kubernetes_daskcluster_and_api():
    (cluster,) = _yaml("kubernetes/daskcluster.yaml")
    assert cluster["apiVersion"] == "kubernetes.dask.org/v1" and cluster["kind"] == "DaskCluster"
    name = cluster["metadata"]["name"]
    address = f"tls://{name}-scheduler:8786"  # the Service the operator creates
    sched = cluster["spec"]["scheduler"]
    assert sched["spec"]["containers"][0]["args"] == SCHED
    assert {p["port"] for p in sched["service"]["ports"]} == {8786}
    wk = cluster["spec"]["worker"]
    assert wk["replicas"] == 2
    assert wk["spec"]["containers"][0]["args"] == worker(address, "$(DASK_WORKER_NAME)")
    kinds = {d["kind"]: d for d in _yaml("kubernetes/api.yaml")}
    assert set(kinds) == {"PersistentVolumeClaim", "Deployment", "Service"}
    dep = kinds["Deployment"]
    pod = dep["spec"]["template"]["spec"]
    assert pod["containers"][0]["args"] == api(address)
    assert dep["spec"]["replicas"] == 1 and dep["spec"]["strategy"]["type"] == "Recreate"
    assert kinds["Service"]["spec"]["selector"] == dep["spec"]["selector"]["matchLabels"]
    for container in (sched["spec"]["containers"][0], wk["spec"]["containers"][0]):
        assert {"name": "DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION", "value": "True"} in container["env"]
        assert {"name": "tls", "mountPath": "/certs", "readOnly": True} in container["volumeMounts"]
    api_env = {e["name"]: e["value"] for e in pod["containers"][0]["env"]}
    assert (api_env["TECHNOMAP_TLS_CA_FILE"], api_env["TECHNOMAP_TLS_CERT"], api_env["TECHNOMAP_TLS_KEY"]) == tuple(TLS[1::2])
    claim = kinds["PersistentVolumeClaim"]["metadata"]["name"]
    for spec in (pod, wk["spec"]):
        assert {"name": "data", "persistentVolumeClaim": {"claimName": claim}} in spec["volumes"]
        assert {"name": "data", "mountPath": "/data"} in spec["containers"][0]["volumeMounts"]


def test_slurm_example():
    path = DEPLOY / "slurm" / "technomap_slurm.py"
    tree = ast.parse(path.read_text())
    consts = {n.targets[0].id: n.value.value for n in tree.body
              if isinstance(n, ast.Assign) and isinstance(n.value, ast.Constant)}
    assert consts["API_CMD"] == API_CMD
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "SLURMCluster"]
    kw = {k.arg: k.value for k in calls[0].keywords}
    assert ast.literal_eval(kw["cores"]) == 1 and ast.literal_eval(kw["processes"]) == 1  # --nthreads 1
    opts = ast.literal_eval(kw["scheduler_options"])
    assert opts == {"host": SCHED[3], "port": int(SCHED[5])}
    assert ast.literal_eval(kw["protocol"]) == "tls://" and kw["security"].id == "security"


def test_slurm_job_script_runs_a_single_threaded_worker():
    jobqueue = pytest.importorskip("dask_jobqueue")
    cluster = jobqueue.SLURMCluster(cores=1, processes=1, memory="1GB", scheduler_options={"host": "127.0.0.1"})
    try:
        script = cluster.job_script()
        assert re.search(r"distributed\.cli\.dask_worker tcp://\S+ --name \S+ --nthreads 1", script), script
    finally:
        cluster.close()


def test_readme_explains_each_file():
    text = (DEPLOY / "README.md").read_text()
    for f in ("Dockerfile", "docker-compose.yml", "kubernetes/daskcluster.yaml", "kubernetes/api.yaml",
              "slurm/technomap_slurm.py"):
        assert f"`{f}`" in text
    for cmd in (" ".join(SCHED), "technomap serve --host 0.0.0.0 --port 8000 --data /data"):
        assert cmd in text
