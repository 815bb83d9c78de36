"""Run the technomap service against Dask workers submitted as SLURM jobs (dask-jobqueue).

Run it on a login node (or in a long-running allocation) with the data root on a shared
filesystem that the compute nodes mount at the same path, or on object storage (an
``s3://bucket/prefix`` URL: no shared filesystem; endpoint and keys from the standard
``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, which the SLURM jobs
inherit; the api gets the URL as its ``--data``):

    pip install dask-jobqueue
    export TECHNOMAP_TOKEN_FILE=$HOME/.technomap-token      # the api binds 0.0.0.0 below
    python deploy/slurm/technomap_slurm.py --data /shared/technomap --jobs 2 --queue normal
    python deploy/slurm/technomap_slurm.py --data s3://technomap/data --adapt 1:32 --queue normal

``--adapt MIN:MAX`` lets ``cluster.adapt`` submit and cancel worker jobs with the load (the
scheduler asks for enough workers to finish the tasks it holds in ~5 s; it holds at most the
api's submission windows, ``TECHNOMAP_MAX_JOBS`` x ``TECHNOMAP_BATCH``, so more than that many
workers never help; ``deploy/README.md``, "Adaptive scaling"). Without it, ``--jobs`` fixes the
number of workers.

The scheduler runs in this process (``dask scheduler --host 0.0.0.0 --port 8786``, as in the
other deployments); each SLURM job runs one single-threaded worker (``--nthreads 1``,
dask-jobqueue writes that command line into the job script: print it with ``--dry-run``).
The cluster speaks TLS only: ``--certs DIR`` (default ``~/.technomap-certs``, created with
``deploy/make_certs.py`` if missing) holds the CA and the certificate the scheduler, the
workers and the api present; nothing else on the network can submit work to the workers.
The scheduler's and the workers' plain-HTTP servers (health, metrics) listen on loopback only.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

#: the same command line as deploy/docker-compose.yml and the tests (tests/test_service_support.py)
API_CMD = "technomap serve --host {host} --port {port} --data {data} --scheduler {scheduler}"


def adapt_bounds(text: str) -> tuple[int, int]:
    """``"MIN:MAX"`` → ``(MIN, MAX)`` SLURM jobs, 0 <= MIN <= MAX, MAX >= 1 (one line on bad input)."""
    try:
        lo, hi = (int(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--adapt: expected MIN:MAX worker jobs, e.g. 1:32, got {text!r}") from None
    if not 0 <= lo <= hi or hi < 1:
        raise argparse.ArgumentTypeError(f"--adapt: need 0 <= MIN <= MAX and MAX >= 1, got {text!r}")
    return lo, hi


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="data root: a directory shared with the compute nodes, or an "
                                                 "s3:// (any fsspec) URL")
    p.add_argument("--jobs", type=int, default=2, help="SLURM jobs, one worker each (fixed; see --adapt)")
    p.add_argument("--adapt", type=adapt_bounds, default=None, metavar="MIN:MAX",
                   help="adaptive: between MIN and MAX worker jobs, with the load")
    p.add_argument("--queue", default=None, help="SLURM partition")
    p.add_argument("--account", default=None)
    p.add_argument("--walltime", default="08:00:00")
    p.add_argument("--memory", default="4GB")
    p.add_argument("--port", type=int, default=8000, help="api port")
    p.add_argument("--certs", type=Path, default=Path.home() / ".technomap-certs", help="TLS files (ca/cert/key.pem)")
    p.add_argument("--dry-run", action="store_true", help="print the worker job script and the api command")
    args = p.parse_args(argv)

    from dask_jobqueue import SLURMCluster
    from distributed.security import Security

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from make_certs import make_certs  # deploy/make_certs.py

    if not (args.certs / "key.pem").is_file():
        make_certs(args.certs)
    tls = {"ca": str(args.certs / "ca.pem"), "cert": str(args.certs / "cert.pem"), "key": str(args.certs / "key.pem")}
    security = Security(tls_ca_file=tls["ca"], tls_scheduler_cert=tls["cert"], tls_scheduler_key=tls["key"],
                        tls_worker_cert=tls["cert"], tls_worker_key=tls["key"], tls_client_cert=tls["cert"],
                        tls_client_key=tls["key"], require_encryption=True)

    cluster = SLURMCluster(
        cores=1, processes=1,  # one process with one thread per job: dask worker ... --nthreads 1
        memory=args.memory, walltime=args.walltime, queue=args.queue, account=args.account,
        scheduler_options={"host": "0.0.0.0", "port": 8786,  # dask scheduler --host 0.0.0.0 --port 8786
                           "dashboard_address": "127.0.0.1:8787"},  # plain HTTP: loopback only
        worker_extra_args=["--dashboard-address", "127.0.0.1:0"],
        job_extra_directives=["--output=technomap-worker-%j.log"],
        job_script_prologue=["export MPLBACKEND=Agg"],
        protocol="tls://", security=security,  # TLS only; workers present the same certificate
    )
    api = API_CMD.format(host="0.0.0.0", port=args.port, data=args.data, scheduler=cluster.scheduler_address)
    if args.dry_run:
        print(cluster.job_script())
        print(api)
        cluster.close()
        return 0
    if args.adapt:
        cluster.adapt(minimum_jobs=args.adapt[0], maximum_jobs=args.adapt[1])
    else:
        cluster.scale(jobs=args.jobs)
    try:
        env = {**os.environ, "TECHNOMAP_TLS_CA_FILE": tls["ca"], "TECHNOMAP_TLS_CERT": tls["cert"],
               "TECHNOMAP_TLS_KEY": tls["key"]}
        return subprocess.call(api.split(), env=env)
    finally:
        cluster.close()


if __name__ == "__main__":
    raise SystemExit(main())
