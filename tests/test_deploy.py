"""Every file in deploy/ parses, and its command lines are the ones the tests run locally.

The object-storage variant (``deploy/kubernetes-s3/``, issue 18) is checked for what makes
it work without a shared disk and keeps the hardening rules of issue 15: no ReadWriteMany or
host volume, the data root an ``s3://`` URL, TLS on every container, every credential from a
Secret, Postgres for the job records, and a bounded autoscaler.
"""
from __future__ import annotations

import ast
import json
import os
import re
import shlex
import shutil
import subprocess
import time
from pathlib import Path
from urllib.parse import urlparse

import pytest
import yaml

from test_service_support import API_CMD, SCHEDULER_CMD, WORKER_CMD

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
TLS = ["--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem"]
#: the scheduler speaks TLS only (issue 15: an untokened client ran code on the workers); its and
#: the workers' plain-HTTP servers (health, metrics, /info/logs) listen on loopback only
SCHED = (SCHEDULER_CMD.format(host="0.0.0.0", port=8786).split() + ["--protocol", "tls"] + TLS
         + ["--dashboard-address", "127.0.0.1:8787"])
WORKER_HTTP = ["--dashboard-address", "127.0.0.1:0"]


def worker(address, name):
    return WORKER_CMD.format(scheduler=address, name=name).split() + TLS + WORKER_HTTP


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
    assert opts == {"host": SCHED[3], "port": int(SCHED[5]), "dashboard_address": SCHED[-1]}
    assert ast.literal_eval(kw["worker_extra_args"]) == WORKER_HTTP
    assert ast.literal_eval(kw["protocol"]) == "tls://" and kw["security"].id == "security"
    adapt = [n for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "adapt"]
    assert adapt, "the SLURM path scales adaptively with --adapt"


def _slurm_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("technomap_slurm", DEPLOY / "slurm" / "technomap_slurm.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("text", ["4", "a:b", "5:2", "0:0", "-1:3"])
def test_slurm_adapt_bounds_refuse_bad_input_in_one_line(text):
    import argparse

    with pytest.raises(argparse.ArgumentTypeError) as err:
        _slurm_module().adapt_bounds(text)
    assert "--adapt" in str(err.value) and "\n" not in str(err.value)
    assert _slurm_module().adapt_bounds("1:32") == (1, 32)


def test_slurm_job_script_runs_a_single_threaded_worker():
    jobqueue = pytest.importorskip("dask_jobqueue")
    cluster = jobqueue.SLURMCluster(cores=1, processes=1, memory="1GB", scheduler_options={"host": "127.0.0.1"})
    try:
        script = cluster.job_script()
        assert re.search(r"distributed\.cli\.dask_worker tcp://\S+ --name \S+ --nthreads 1", script), script
    finally:
        cluster.close()
    cluster = jobqueue.SLURMCluster(cores=1, processes=1, memory="1GB", scheduler_options={"host": "127.0.0.1"},
                                    worker_extra_args=WORKER_HTTP)
    try:
        assert " ".join(WORKER_HTTP) in cluster.job_script()
    finally:
        cluster.close()


def test_readme_explains_each_file():
    text = (DEPLOY / "README.md").read_text()
    for f in ("Dockerfile", "docker-compose.yml", "kubernetes/daskcluster.yaml", "kubernetes/api.yaml",
              "slurm/technomap_slurm.py", *(f"kubernetes-s3/{p.name}" for p in (DEPLOY / "kubernetes-s3").glob("*.yaml"))):
        assert f"`{f}`" in text
    for cmd in (" ".join(SCHED), "technomap serve --host 0.0.0.0 --port 8000 --data /data"):
        assert cmd in text


# --- the object-storage variant (issue 18) ---------------------------------------------------

S3 = DEPLOY / "kubernetes-s3"
#: env vars that hold credentials: never a literal value in a manifest
CREDENTIALS = {"AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "TECHNOMAP_DATABASE_URL", "TECHNOMAP_TOKEN",
               "POSTGRES_PASSWORD", "MINIO_ROOT_USER", "MINIO_ROOT_PASSWORD"}


def _s3_docs():
    return [(f.name, d) for f in sorted(S3.glob("*.yaml")) for d in yaml.safe_load_all(f.read_text())]


def _pods(docs):
    """(owner kind/name, pod spec) of every pod template in the manifests."""
    for _, d in docs:
        spec = d.get("spec", {})
        if d["kind"] == "DaskCluster":
            yield "DaskCluster/worker", spec["worker"]["spec"]
            yield "DaskCluster/scheduler", spec["scheduler"]["spec"]
        elif "template" in spec:
            yield f"{d['kind']}/{d['metadata']['name']}", spec["template"]["spec"]


def _env(container):
    return {e["name"]: e for e in container.get("env", [])}


def _walk(node):
    if isinstance(node, dict):
        yield node
        for v in node.values():
            yield from _walk(v)
    elif isinstance(node, list):
        for v in node:
            yield from _walk(v)


def test_object_storage_variant_has_no_shared_or_host_volume():
    docs = _s3_docs()
    assert {d["kind"] for _, d in docs} >= {"DaskCluster", "DaskAutoscaler", "Deployment", "StatefulSet"}
    assert "PersistentVolumeClaim" not in {d["kind"] for _, d in docs}
    for name, d in docs:
        for node in _walk(d):
            if "accessModes" in node:  # only the StatefulSets' own volumes: one pod each
                assert node["accessModes"] == ["ReadWriteOnce"], (name, node)
            assert not {"hostPath", "nfs", "cephfs", "glusterfs"} & set(node), (name, node)
    for owner, pod in _pods(docs):
        if owner.startswith("DaskCluster") or owner == "Deployment/technomap-api":
            kinds = {k for v in pod.get("volumes", []) for k in v if k != "name"}
            assert kinds <= {"secret"}, (owner, kinds)  # no data volume: the stores are URLs


def test_object_storage_variant_keeps_tls_everywhere():
    docs = _s3_docs()
    owners = dict(_pods(docs))
    assert set(owners) == {"DaskCluster/worker", "DaskCluster/scheduler", "Deployment/technomap-api",
                           "StatefulSet/technomap-minio", "StatefulSet/technomap-postgres",
                           "Job/technomap-minio-bucket"}
    cluster = next(d for _, d in docs if d["kind"] == "DaskCluster")
    address = f"tls://{cluster['metadata']['name']}-scheduler:8786"
    sched, wk = owners["DaskCluster/scheduler"]["containers"][0], owners["DaskCluster/worker"]["containers"][0]
    assert sched["args"] == SCHED[:-2] + ["--no-dashboard", "--dashboard-address", ":8787"]  # the autoscaler's API
    assert wk["args"] == worker(address, "$(DASK_WORKER_NAME)")
    for c in (sched, wk):
        assert _env(c)["DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION"]["value"] == "True"
        assert {"name": "tls", "mountPath": "/certs", "readOnly": True} in c["volumeMounts"]
    api = owners["Deployment/technomap-api"]["containers"][0]
    env = _env(api)
    assert tuple(env[k]["value"] for k in ("TECHNOMAP_TLS_CA_FILE", "TECHNOMAP_TLS_CERT", "TECHNOMAP_TLS_KEY")) == \
        tuple(TLS[1::2])
    data = api["args"][api["args"].index("--data") + 1]
    assert api["args"] == API_CMD.format(host="0.0.0.0", port=8000, data=data, scheduler=address).split()
    for c in (api, wk):  # S3 over HTTPS, trusting the cluster's CA
        assert urlparse(_env(c)["AWS_ENDPOINT_URL"]["value"]).scheme == "https"
        assert _env(c)["AWS_CA_BUNDLE"]["value"] == "/certs/ca.pem"
    minio = owners["StatefulSet/technomap-minio"]
    args = minio["containers"][0]["args"]
    certs = args[args.index("--certs-dir") + 1]
    mount = next(m for m in minio["containers"][0]["volumeMounts"] if m["mountPath"] == certs)
    items = {i["path"] for v in minio["volumes"] if v["name"] == mount["name"] for i in v["secret"]["items"]}
    assert items >= {"public.crt", "private.key"}  # MinIO serves HTTPS only when both are there
    console = args[args.index("--console-address") + 1]
    assert console.startswith("127.0.0.1:")
    assert all(p["httpGet"]["scheme"] == "HTTPS" for p in (minio["containers"][0]["readinessProbe"],
                                                           minio["containers"][0]["livenessProbe"]))
    pg = owners["StatefulSet/technomap-postgres"]["containers"][0]["args"]
    opts = dict(pg[i + 1].split("=", 1) for i in range(0, len(pg), 2) if pg[i] == "-c")
    assert opts["ssl"] == "on" and opts["ssl_key_file"].startswith("/certs/")
    hba = next(d for _, d in docs if d["kind"] == "ConfigMap")["data"]["pg_hba.conf"]
    lines = [l.split() for l in hba.splitlines() if l.strip() and not l.startswith("#")]
    assert {l[0] for l in lines} == {"local", "hostssl"}  # no "host": a plaintext TCP session is refused
    assert all(l[-1] == "scram-sha-256" for l in lines if l[0] == "hostssl")
    job = owners["Job/technomap-minio-bucket"]["containers"][0]
    assert "https://technomap-minio:9000" in job["args"][0]


def test_object_storage_variant_takes_every_credential_from_a_secret():
    docs = _s3_docs()
    for owner, pod in _pods(docs):
        for c in pod["containers"]:
            for name, e in _env(c).items():
                if name in CREDENTIALS:
                    assert "value" not in e and e["valueFrom"]["secretKeyRef"]["name"], (owner, name)
    api = dict(_pods(docs))["Deployment/technomap-api"]
    c = api["containers"][0]
    env = _env(c)
    assert env["TECHNOMAP_DATABASE_URL"]["valueFrom"]["secretKeyRef"] == {"name": "technomap-db", "key": "url"}
    token = Path(env["TECHNOMAP_TOKEN_FILE"]["value"])
    mount = next(m for m in c["volumeMounts"] if Path(m["mountPath"]) == token.parent)
    volume = next(v for v in api["volumes"] if v["name"] == mount["name"])
    assert volume["secret"]["secretName"] == "technomap-token" and volume["secret"]["defaultMode"] == 0o400
    assert "TECHNOMAP_TOKEN" not in env
    for owner, pod in _pods(docs):
        for v in pod.get("volumes", []):
            if v.get("secret", {}).get("secretName") == "technomap-dask-tls" and "items" not in v["secret"]:
                assert v["secret"]["defaultMode"] in (0o400, 0o440), owner  # key.pem: not world-readable


def test_object_storage_variant_data_root_is_a_url_and_api_replicas_share_postgres():
    docs = _s3_docs()
    dep = next(d for _, d in docs if d["kind"] == "Deployment")
    args = dep["spec"]["template"]["spec"]["containers"][0]["args"]
    env = _env(dep["spec"]["template"]["spec"]["containers"][0])
    url = urlparse(args[args.index("--data") + 1])
    assert url.scheme == "s3" and url.netloc and url.path.strip("/")
    assert "TECHNOMAP_DATA" not in env  # one source for the data root
    assert dep["spec"]["replicas"] >= 2 and dep["spec"]["strategy"]["type"] == "RollingUpdate"
    bucket = next(d for _, d in docs if d["kind"] == "Job")["spec"]["template"]["spec"]["containers"][0]["args"][0]
    assert f"tm/{url.netloc}" in bucket  # the Job creates the api's bucket
    services = {d["metadata"]["name"]: d for _, d in docs if d["kind"] == "Service"}
    endpoint = urlparse(env["AWS_ENDPOINT_URL"]["value"])
    assert endpoint.hostname in services and endpoint.port in {p["port"] for p in services[endpoint.hostname]["spec"]["ports"]}


def test_object_storage_variant_scales_workers_within_stated_bounds():
    from mission.service.settings import Settings

    docs = _s3_docs()
    cluster = next(d for _, d in docs if d["kind"] == "DaskCluster")
    (auto,) = [d for _, d in docs if d["kind"] == "DaskAutoscaler"]
    assert auto["apiVersion"] == "kubernetes.dask.org/v1" and auto["spec"]["cluster"] == cluster["metadata"]["name"]
    lo, hi = auto["spec"]["minimum"], auto["spec"]["maximum"]
    assert 1 <= lo <= cluster["spec"]["worker"]["replicas"] <= hi
    fields = Settings.model_fields  # the scheduler never holds more than the api's windows
    assert hi <= fields["max_jobs"].default * fields["batch"].default
    text = (S3 / "daskcluster.yaml").read_text()
    assert f"minimum {lo} " in text and f"maximum {hi} " in text  # each bound says why


def test_the_only_plain_port_is_the_autoscaler_api_admitted_from_the_operator_only():
    docs = _s3_docs()
    owners = dict(_pods(docs))
    sched = owners["DaskCluster/scheduler"]["containers"][0]
    plain = {p["containerPort"] for p in sched["ports"]} - {8786}
    assert plain == {int(sched["args"][-1].rsplit(":", 1)[1])}
    routes = json.loads(_env(sched)["DASK_DISTRIBUTED__SCHEDULER__HTTP__ROUTES"]["value"])
    assert routes == ["distributed.http.scheduler.api", "distributed.http.health"]  # no logs, info, metrics
    (policy,) = [d for _, d in docs if d["kind"] == "NetworkPolicy" and d["metadata"]["name"] == "technomap-scheduler"]
    rules = {p["port"]: r["from"] for r in policy["spec"]["ingress"] for p in r["ports"]}
    assert set(rules) == {8786} | plain
    assert rules[8787] == [{"namespaceSelector": {"matchLabels": {"kubernetes.io/metadata.name": "dask-operator"}}}]
    for owner, pod in owners.items():  # every other container port speaks TLS (checked above) or is none
        for c in pod["containers"]:
            for p in c.get("ports", []):
                assert (owner, p["containerPort"]) in {("DaskCluster/scheduler", 8786), ("DaskCluster/scheduler", 8787),
                                                       ("Deployment/technomap-api", 8000),
                                                       ("StatefulSet/technomap-minio", 9000),
                                                       ("StatefulSet/technomap-postgres", 5432)}, (owner, p)


def test_compose_config_is_valid():
    """``docker compose config`` when the plugin is installed; the YAML checks above otherwise."""
    docker = shutil.which("docker")
    if not docker or subprocess.run([docker, "compose", "version"], capture_output=True).returncode:
        pytest.skip("docker compose is not installed (the compose file is checked by parsing above)")
    token = DEPLOY / "token.txt"
    made = not token.exists()
    if made:
        token.write_text("x" * 32)
    try:
        r = subprocess.run([docker, "compose", "-f", str(DEPLOY / "docker-compose.yml"), "config", "-q"],
                           capture_output=True, text=True)
    finally:
        if made:
            token.unlink()
    assert r.returncode == 0, r.stderr


def _listening(pid):
    import psutil

    procs = [psutil.Process(pid)] + psutil.Process(pid).children(recursive=True)
    return {(c.laddr.ip, c.laddr.port) for p in procs for c in p.net_connections() if c.status == psutil.CONN_LISTEN}


def _speaks_tls(ip, port, certs):
    """True if a TLS handshake with the cluster's certificate succeeds on ``ip:port``."""
    import socket
    import ssl

    ctx = ssl.create_default_context(cafile=certs["ca"])
    ctx.check_hostname = False
    ctx.load_cert_chain(certs["cert"], certs["key"])
    host = "127.0.0.1" if ip in ("0.0.0.0", "::") else ip
    try:
        with socket.create_connection((host, port), timeout=5) as raw, ctx.wrap_socket(raw) as tls:
            return tls.version() is not None
    except (ssl.SSLError, OSError):
        return False


@pytest.mark.slow
def test_deployed_scheduler_and_worker_listen_plainly_on_loopback_only(tmp_path):
    """The compose command lines, run for real: the only non-loopback socket is the TLS port."""
    pytest.importorskip("cryptography")
    from distributed import Client
    from distributed.security import Security

    from cluster import free_port
    from test_cluster_tls import make_certs

    certs = make_certs(tmp_path / "certs")
    port, http = free_port(), free_port()
    (doc,) = _yaml("docker-compose.yml")
    sub = {"/certs/ca.pem": certs["ca"], "/certs/cert.pem": certs["cert"], "/certs/key.pem": certs["key"],
           "8786": str(port), "127.0.0.1:8787": f"127.0.0.1:{http}", "tls://scheduler:8786": f"tls://127.0.0.1:{port}"}
    def cmd(name):
        return [sub.get(a, a) for a in shlex.split(doc["services"][name]["command"])]
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION": "True"}
    procs = []
    try:
        for name in ("scheduler", "worker-1"):
            d = tmp_path / name
            d.mkdir()
            procs.append(subprocess.Popen(cmd(name), cwd=d, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            if name == "scheduler":
                time.sleep(1)
        sec = Security(tls_ca_file=certs["ca"], tls_client_cert=certs["cert"], tls_client_key=certs["key"],
                       require_encryption=True)
        with Client(f"tls://127.0.0.1:{port}", security=sec, timeout="60s") as client:
            client.wait_for_workers(1, timeout=60)
        found = {name: _listening(p.pid) for name, p in zip(("scheduler", "worker-1"), procs)}
        for name, socks in found.items():
            beyond = {(ip, p) for ip, p in socks if not ip.startswith("127.") and ip != "::1"}
            assert beyond, name  # the cluster's TLS ports
            plain = {(ip, p) for ip, p in beyond if not _speaks_tls(ip, p, certs)}
            assert not plain, f"{name} listens beyond loopback without TLS on {plain}"
        assert ("0.0.0.0", port) in found["scheduler"] and ("127.0.0.1", http) in found["scheduler"]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_autoscaler_http_api_serves_adaptive_target_and_nothing_else(tmp_path):
    """The kubernetes-s3 scheduler, run for real: its plain-HTTP port answers what the
    DaskAutoscaler reads, and none of the default routes (logs, worker info, metrics)."""
    pytest.importorskip("cryptography")
    import urllib.error
    import urllib.request

    from cluster import free_port
    from test_cluster_tls import make_certs

    certs = make_certs(tmp_path / "certs")
    docs = _s3_docs()
    sched = dict(_pods(docs))["DaskCluster/scheduler"]["containers"][0]
    port, http = free_port(), free_port()
    sub = {"/certs/ca.pem": certs["ca"], "/certs/cert.pem": certs["cert"], "/certs/key.pem": certs["key"],
           "8786": str(port), ":8787": f"127.0.0.1:{http}", "0.0.0.0": "127.0.0.1"}
    env = {**os.environ, **{e["name"]: e["value"] for e in sched["env"]}}
    proc = subprocess.Popen([sub.get(a, a) for a in sched["args"]], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def get(path):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{http}{path}", timeout=5) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, b""

    try:
        deadline = time.time() + 60
        while True:
            try:
                status, body = get("/api/v1/adaptive_target")
                break
            except OSError:
                if time.time() > deadline or proc.poll() is not None:
                    raise
                time.sleep(0.5)
        assert status == 200 and json.loads(body) == {"workers": 0}  # no work held: no worker wanted
        assert get("/health")[0] == 200
        for path in ("/status", "/info/main/logs.html", "/info/main/workers.html", "/metrics", "/json/identity.json",
                     "/statics/css/base.css", "/proxy/8788/127.0.0.1/status"):
            assert get(path)[0] == 404, path
        status, body = get("/sitemap.json")  # built into distributed's HTTP server: a list of paths at most
        if status == 200:
            assert all(p.startswith(("/api/v1", "/health", "/sitemap")) for p in json.loads(body)["paths"]), body
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
