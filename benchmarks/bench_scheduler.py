"""Scheduler cost per task, graph size and scheduler memory (issue 18, "Benchmarks").

Run:  python benchmarks/bench_scheduler.py [--quick]

Everything runs on a real distributed cluster: a ``dask scheduler`` process and 2
single-threaded ``dask worker`` processes on loopback (``tests/cluster.py``, the command
lines of ``deploy/``), one fresh cluster per size, warmed up by a tiny real run. For
campaigns of 10, 100 and 1,000 blocks (``run_blocks``, window 256 blocks, its default) and
studies of 100, 1,000 and 10,000 points (``run_study``, window 64 points, its default;
``--quick``: 10 and 1,000 blocks, 100 and 1,000 points) it prints, per run:

* ``keys`` submitted and the **graph size**: bytes of the pickled tasks (function + arguments,
  a dependency counted as its key) per key;
* **wall per task**, submit → done, the store template excluded (made before the clock starts);
* CPU seconds per task of the **scheduler** process, of the **workers** and of this process
  (the client: it submits, collects and, for studies, writes the metrics) — from ``psutil``
  on the processes' ids, outside the scheduler;
* the scheduler's **RSS** (``psutil``, sampled every 0.2 s in a thread, with the number of
  tasks it holds from ``client.run_on_scheduler``): before the run, peak, and the growth.

Three runs per size: **window** (the real tasks through the product's bounded submission),
then on the same cluster **trivial** (the same payloads, the same number of keys, a sliding
window of the same size, a task that returns at once: the scheduler's overhead), and, as the
baseline measured in the same run, **all at once** (window = size) on a fresh cluster of its
own, so that both RSS growths start from a freshly started, warmed scheduler (its logs are
capped, ``distributed.admin.*log-length``, but its heap's high-water mark stays). Each fresh
cluster first runs a tiny real run and 2,000 trivial tasks (a new scheduler's RSS grows by
tens of MiB over its first thousand tasks, whatever it holds). A campaign no larger than the
window has no separate all-at-once run. Payloads are deliberately small (distant observer, 1-hour blocks
of 6 × 16 samples; study points of 48 time bins, 32 channels, l ≤ 2) so that the scheduler's
share shows; a **reference** study (bench_study's quick throughput study: 240 bins,
96 channels, l ≤ 8, 24 points) gives the per-point cost of a realistic point.

The last lines are the inputs of the 10⁵-point projection in ``deploy/README.md``. The
machine may be shared: the load average is printed with each run. Stores go to a temporary
directory that is deleted at the end.
"""
from __future__ import annotations

import argparse
import datetime
import os
import shutil
import sys
import tempfile
import threading
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cloudpickle  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
sys.path.insert(0, HERE)
from cluster import LocalProcessCluster  # noqa: E402

from mission.campaign.blocks import block_payload, run_blocks  # noqa: E402
from mission.campaign.planner import plan_campaign  # noqa: E402
from mission.campaign.spec import SIDEREAL_DAY_H, CampaignSpec, example_spec  # noqa: E402
from mission.campaign.store import prepare_store  # noqa: E402
from mission.study import StudySpec, example_study, plan_study, run_study  # noqa: E402
from mission.study.run import _point_payload  # noqa: E402
from mission.study.store import prepare_study_store  # noqa: E402

BLOCK_WINDOW, POINT_WINDOW = 256, 64  # the defaults of run_blocks(batch=) and run_study(batch=)
#: trivial tasks run on each fresh cluster before measuring (a new scheduler's RSS grows by tens of
#: MiB over its first thousand tasks whatever it holds; that growth is not the window's)
WARM_TASKS = 2000
MiB = 2.0 ** 20


def campaign_spec(blocks: int) -> CampaignSpec:
    d = example_spec("distant").model_dump(mode="json")
    d["name"] = f"bench-sched-{blocks}"
    d["observation"].update(nights=blocks, block_duration=1.0, time_step=600.0, channels=16)
    return CampaignSpec.model_validate(d)


def study_spec(points: int) -> StudySpec:
    base = example_study().base.model_dump(mode="json")
    base["observation"].update(time_step=SIDEREAL_DAY_H * 3600 / 48, channels=32, nights=1)
    base["inversion"]["lmax"] = 2
    n_eirp = 10
    return StudySpec.model_validate({"name": f"bench-sched-{points}", "base": base, "axes": {
        "eirp_per_person": [float(x) for x in np.geomspace(1e2, 1e5, n_eirp)],
        "seed": list(range(max(1, points // n_eirp)))}})


class Recorder:
    """A Client proxy counting submitted keys and the pickled bytes of each task."""

    def __init__(self, client):
        from distributed import Future

        self._client, self._future = client, Future
        self.keys = 0
        self.bytes = 0

    def submit(self, fn, *args, **kw):
        self.keys += 1
        self.bytes += len(cloudpickle.dumps((fn, tuple(a.key if isinstance(a, self._future) else a for a in args))))
        return self._client.submit(fn, *args, **kw)

    def __getattr__(self, name):
        return getattr(self._client, name)


def _n_tasks(dask_scheduler=None):
    return len(dask_scheduler.tasks)


class Probe:
    """Scheduler RSS and task count over time, and CPU time of scheduler/workers/client."""

    def __init__(self, client, cluster, period=0.2):
        self.client, self.period = client, period
        self.sched = psutil.Process(cluster.scheduler.pid)
        self.workers = [psutil.Process(w.pid) for w in cluster.workers]
        self.me = psutil.Process()
        self.samples = []
        self._stop = threading.Event()

    @staticmethod
    def _cpu(p):
        t = p.cpu_times()
        return t.user + t.system

    def __enter__(self):
        self.rss0 = self.sched.memory_info().rss
        self.cpu0 = (self._cpu(self.sched), sum(map(self._cpu, self.workers)), self._cpu(self.me))
        self.t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.wait(self.period):
            self.samples.append((time.perf_counter() - self.t0, self.sched.memory_info().rss,
                                 self.client.run_on_scheduler(_n_tasks)))

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t0
        self._stop.set()
        self._thread.join()
        cpu = (self._cpu(self.sched), sum(map(self._cpu, self.workers)), self._cpu(self.me))
        self.cpu = [b - a for a, b in zip(self.cpu0, cpu)]
        self.samples.append((self.wall, self.sched.memory_info().rss, self.client.run_on_scheduler(_n_tasks)))
        self.peak = max(r for _, r, _ in self.samples)
        self.held = max(n for _, _, n in self.samples)


def _noop(*args):
    return 0


def drive_trivial(client, calls, window):
    """Submit ``_noop(*call)`` for every call through a sliding window of ``window`` tasks."""
    from distributed import as_completed

    it = iter(calls)
    ac = as_completed()
    for call in (next(it, None) for _ in range(window)):
        if call is not None:
            ac.add(client.submit(_noop, *call, pure=False))
    for fut in ac:
        fut.result()
        call = next(it, None)
        if call is not None:
            ac.add(client.submit(_noop, *call, pure=False))


def report(kind, size, mode, rec, probe, tasks):
    """Print one run's line; return its figures."""
    sched, work, me = (c / tasks for c in probe.cpu)
    row = {"kind": kind, "size": size, "mode": mode, "keys": rec.keys, "bytes_per_key": rec.bytes / max(rec.keys, 1),
           "wall": probe.wall, "wall_per_task": probe.wall / tasks, "sched_cpu": sched, "worker_cpu": work,
           "client_cpu": me, "rss0": probe.rss0, "peak": probe.peak, "growth": probe.peak - probe.rss0,
           "held": probe.held}
    print(f"  {mode:11s} {rec.keys:6d} keys {row['bytes_per_key']:6.0f} B/key | wall {probe.wall:6.1f} s = "
          f"{1e3 * row['wall_per_task']:6.2f} ms/task | cpu ms/task: scheduler {1e3 * sched:5.2f} workers "
          f"{1e3 * work:6.2f} client {1e3 * me:5.2f} | scheduler RSS {probe.rss0 / MiB:5.0f} -> peak "
          f"{probe.peak / MiB:5.0f} MiB (+{row['growth'] / MiB:5.1f}), held <= {probe.held:5d} tasks  [{load()}]")
    return row


def load() -> str:
    return "load {:.2f}".format(os.getloadavg()[0])


def warm_campaign(client, tmp):
    run_blocks(plan_campaign(campaign_spec(2)), os.path.join(tmp, "warm-c.zarr"), client)  # imports, catalogue


def warm_study(client, tmp):
    run_study(study_spec(10), os.path.join(tmp, "warm-s.zarr"), client)


def _campaign_calls(store, plan):
    return [(store, block_payload(plan, b)) for b in plan.blocks]


def _study_calls(store, plan):
    return [(store, _point_payload(plan, p), "forward-key") for p in plan.points]


#: kind -> (warm-up, template, run, size of a plan, trivial calls, trivial window)
KINDS = {"campaign": (warm_campaign, prepare_store, run_blocks, lambda plan: plan.n_blocks, _campaign_calls,
                      BLOCK_WINDOW),
         "study": (warm_study, prepare_study_store, run_study, lambda plan: plan.n_points, _study_calls,
                   POINT_WINDOW)}


def run_real(cluster, client, tmp, kind, plan, mode, window):
    """One measured run on a fresh, warmed cluster; for ``window``, the trivial run follows on it."""
    warm, prepare, run, size, make_calls, trivial_window = KINDS[kind]
    warm(client, tmp)
    drive_trivial(client, [("warm", {"pad": "x" * 700})] * WARM_TASKS, POINT_WINDOW)  # the heap's first growth
    n = size(plan)
    store = os.path.join(tmp, f"{kind}-{n}-{window}.zarr")
    prepare(plan, store)  # the template is not the scheduler's cost
    rec = Recorder(client)
    with Probe(client, cluster) as pr:
        res = run(plan, store, rec, batch=window)
    assert len(res.computed) == n
    rows = [report(kind, n, mode, rec, pr, n)]
    shutil.rmtree(store, ignore_errors=True)
    if mode == "window":
        rows.insert(0, trivial(cluster, client, kind, make_calls(store, plan), trivial_window))
    return rows


def trivial(cluster, client, kind, calls, window):
    rec = Recorder(client)
    rec.keys, rec.bytes = len(calls), sum(len(cloudpickle.dumps((_noop, c))) for c in calls)
    with Probe(client, cluster) as pr:
        drive_trivial(client, calls, window)
    return report(kind, len(calls), "trivial", rec, pr, len(calls))


def bench_campaign(tmp, blocks):
    plan = plan_campaign(campaign_spec(blocks))
    print(f"campaign of {plan.n_blocks} blocks ({plan.n_time} x {plan.n_chan} samples each):")
    rows = with_cluster(run_real, tmp, "campaign", plan, "window", BLOCK_WINDOW)
    if plan.n_blocks > BLOCK_WINDOW:
        rows += with_cluster(run_real, tmp, "campaign", plan, "all at once", plan.n_blocks)
    return rows


def bench_study(tmp, points):
    t0 = time.perf_counter()
    plan = plan_study(study_spec(points))
    print(f"study of {plan.n_points} points ({len(plan.geometries)} forward product; planned in "
          f"{time.perf_counter() - t0:.1f} s):")
    return (with_cluster(run_real, tmp, "study", plan, "window", POINT_WINDOW)
            + with_cluster(run_real, tmp, "study", plan, "all at once", plan.n_points))


def run_reference(cluster, client, tmp):
    from bench_study import throughput_study

    plan = plan_study(throughput_study(quick=True))
    run_study(plan, os.path.join(tmp, "warm-r.zarr"), client, batch=8)  # workers warm for this resolution
    store = os.path.join(tmp, "ref.zarr")
    prepare_study_store(plan, store)
    rec = Recorder(client)
    print(f"reference study: {plan.n_points} realistic points (240 bins, 96 channels, l <= 8), window 8:")
    with Probe(client, cluster) as pr:
        run_study(plan, store, rec, batch=8)
    return report("reference", plan.n_points, "window", rec, pr, plan.n_points)


def with_cluster(fn, *args):
    cluster = LocalProcessCluster(n_workers=2, nanny=False)
    client = cluster.client()
    try:
        return fn(cluster, client, *args)
    finally:
        client.close()
        cluster.close()


def summary(rows, ref):
    def get(kind, size, mode):
        return next((r for r in rows if (r["kind"], r["size"], r["mode"]) == (kind, size, mode)), None)

    print("\nratios (same run; a new scheduler's heap also grows in steps of 30-40 MiB that do not depend on the "
          "tasks it holds, so compare RSS at 10,000 points):")
    for kind in ("campaign", "study"):
        for size in sorted({r["size"] for r in rows if r["kind"] == kind}):
            triv, win, alls = get(kind, size, "trivial"), get(kind, size, "window"), get(kind, size, "all at once")
            line = (f"  {kind} {size:6d}: scheduler overhead (trivial wall/task) / real wall/task = "
                    f"{triv['wall_per_task'] / win['wall_per_task']:.2f}; scheduler cpu/task trivial "
                    f"{1e3 * triv['sched_cpu']:.2f} ms vs real {1e3 * win['sched_cpu']:.2f} ms")
            if alls:
                line += (f"; tasks held window {win['held']} vs all at once {alls['held']} "
                         f"(x{alls['held'] / max(win['held'], 1):.1f}), RSS growth +{win['growth'] / MiB:.1f} vs "
                         f"+{alls['growth'] / MiB:.1f} MiB")
            print(line)
    big = max((r for r in rows if r["kind"] == "study" and r["mode"] == "all at once"), key=lambda r: r["size"])
    win = get("study", big["size"], "window")
    triv = get("study", big["size"], "trivial")
    per_task_mem = (big["growth"] - win["growth"]) / max(big["held"] - win["held"], 1)
    print("\nprojection inputs (deploy/README.md, 'A 1e5-point study on 100 workers'):")
    print(f"  date {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, {load()}")
    print(f"  scheduler cpu per task: trivial {1e3 * triv['sched_cpu']:.2f} ms, real point {1e3 * win['sched_cpu']:.2f}"
          f" ms -> one scheduler core sustains ~{1 / win['sched_cpu']:.0f} point tasks/s")
    print(f"  worker cpu per point: tiny {1e3 * win['worker_cpu']:.1f} ms, reference {1e3 * ref['worker_cpu']:.0f} ms; "
          f"client cpu per point: tiny {1e3 * win['client_cpu']:.2f} ms, reference {1e3 * ref['client_cpu']:.2f} ms")
    print(f"  keys per point {win['keys'] / big['size']:.3f}, {win['bytes_per_key']:.0f} B/key; scheduler memory per "
          f"held task {per_task_mem / 1024:.1f} KiB (RSS growth all at once minus window, over the extra tasks held, "
          f"{big['size']} points)")
    for name, point in (("tiny", win), ("reference", ref)):
        demand = 100 / point["worker_cpu"]  # points/s that 100 busy workers ask of the scheduler
        supply = 1 / point["sched_cpu"]
        wall = 1e5 / min(demand, supply, 1 / max(point["client_cpu"], 1e-9))
        print(f"  1e5 {name} points on 100 workers: workers ask {demand:.0f} points/s, the scheduler gives "
              f"~{supply:.0f}/s, the client ~{1 / point['client_cpu']:.0f}/s -> {wall / 60:.1f} min, "
              f"{'scheduler' if supply < demand and supply < 1 / point['client_cpu'] else 'client' if 1 / point['client_cpu'] < demand else 'workers'}-bound")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="campaigns of 10 and 1,000 blocks, studies of 100 and 1,000 points")
    a = ap.parse_args(argv)
    blocks = (10, 1000) if a.quick else (10, 100, 1000)
    points = (100, 1000) if a.quick else (100, 1000, 10000)
    tmp = tempfile.mkdtemp(prefix="bench-sched-")
    t0 = time.perf_counter()
    print(f"scheduler benchmark: a dask scheduler process + 2 single-thread worker processes per size; "
          f"{os.cpu_count()} cores")
    try:
        rows = []
        for n in blocks:
            rows += bench_campaign(tmp, n)
        for n in points:
            rows += bench_study(tmp, n)
        ref = with_cluster(run_reference, tmp)
        summary(rows, ref)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
