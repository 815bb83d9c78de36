"""Service benchmark (issue 6): submission overhead and job throughput.

Run:  python benchmarks/bench_service.py [--n 20] [--baseline scheduler|embedded]

Starts a real cluster (``dask scheduler`` + 2 single-threaded ``dask worker`` processes on
127.0.0.1) and a real ``technomap serve`` on it, then prints

* **submission overhead per job**: latency of ``POST /campaigns`` (validate + police + plan +
  record; median and max over the n submissions) and the time a job waits from
  submission to start when a slot is free (one job submitted alone);
* **throughput**: n small campaigns (distant example, 2 blocks x 600 x 100, lmax 4, with
  plots) submitted at once, wall time until all are done;
* the **baseline** measured in the same run: the same n campaigns one after another through
  ``technomap campaign run`` (each a new process: imports, planning, a new Client, blocks,
  stack, map, plots) against the same scheduler (``--baseline scheduler``, default) or each with its
  own embedded LocalCluster (``--baseline embedded``, what a user without a cluster runs);
  and the ratio baseline / service.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def spec(seed: int) -> dict:
    from mission.campaign.spec import dump_spec, example_spec

    s = json.loads(dump_spec(example_spec("distant"), "json"))
    s["observation"].update({"nights": 2, "channels": 100})
    s["inversion"]["lmax"] = 4
    s["seed"] = seed
    s["name"] = f"bench-{seed}"
    return s


def wait_all(http, ids, timeout=1800):
    t_end = time.monotonic() + timeout
    pending = set(ids)
    while pending:
        assert time.monotonic() < t_end, f"{len(pending)} jobs not done"
        for i in list(pending):
            j = http.get(f"/jobs/{i}").json()
            if j["state"] in ("done", "failed", "cancelled"):
                assert j["state"] == "done", j
                pending.discard(i)
        time.sleep(0.1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--baseline", choices=["scheduler", "embedded"], default="scheduler")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-service-"))
    env = {k: v for k, v in os.environ.items() if not k.startswith("TECHNOMAP_")}
    env["MPLBACKEND"] = "Agg"
    port = free_port()
    address = f"tcp://{HOST}:{port}"
    procs = [subprocess.Popen(f"dask scheduler --host {HOST} --port {port}".split(), cwd=tmp, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    procs += [subprocess.Popen(f"dask worker {address} --nthreads 1 --name worker-{i}".split(), cwd=tmp, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
              for i in range(2)]
    api_port = free_port()
    try:
        from distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        log = open(tmp / "serve.log", "wb")
        procs.append(subprocess.Popen(f"technomap serve --host {HOST} --port {api_port} --data {tmp / 'data'} "
                                      f"--scheduler {address}".split(), env=env, stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True))
        url = f"http://{HOST}:{api_port}"
        for _ in range(300):
            try:
                if httpx.get(url + "/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        http = httpx.Client(base_url=url, timeout=120)
        # warm-up job (imports in the workers and the api)
        first = http.post("/campaigns", json=spec(999)).json()
        wait_all(http, [first["id"]])
        # queue wait of a lone job
        job = http.post("/campaigns", json=spec(998)).json()
        while (j := http.get(f"/jobs/{job['id']}").json())["started_at"] is None:
            time.sleep(0.01)
        queue_wait = j["started_at"] - j["submitted_at"]
        wait_all(http, [job["id"]])
        # throughput: n at once
        latencies, ids = [], []
        t0 = time.perf_counter()
        for i in range(args.n):
            t = time.perf_counter()
            r = http.post("/campaigns", json=spec(i))
            latencies.append(time.perf_counter() - t)
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])
        wait_all(http, ids)
        service_s = time.perf_counter() - t0
        jobs = [http.get(f"/jobs/{i}").json() for i in ids]
        per_job = statistics.median(j["seconds"] for j in jobs)
        print(f"submission: POST /campaigns median {1e3 * statistics.median(latencies):.0f} ms, "
              f"max {1e3 * max(latencies):.0f} ms (validate + plan + record); queue wait of a lone job "
              f"{1e3 * queue_wait:.1f} ms")
        print(f"service: {args.n} campaigns (2 blocks x 600 x 100, lmax 4, plots) in {service_s:.1f} s "
              f"({args.n / service_s * 60:.1f} jobs/min; median job run {per_job:.1f} s, max_jobs 2)")
        # baseline: one by one through the CLI
        t0 = time.perf_counter()
        for i in range(args.n):
            path = tmp / f"cli-{i}.json"
            path.write_text(json.dumps(spec(i)))
            cmd = ["technomap", "campaign", "run", str(path), "--out", str(tmp / f"cli-{i}.zarr")]
            if args.baseline == "scheduler":
                cmd += ["--scheduler", address]
            subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cli_s = time.perf_counter() - t0
        print(f"baseline: {args.n} x technomap campaign run ({args.baseline}) one by one in {cli_s:.1f} s "
              f"({cli_s / args.n:.1f} s each)")
        print(f"ratio: CLI one by one / service = {cli_s / service_s:.2f}x")
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


if __name__ == "__main__":
    sys.exit(main())
