"""Campaign-on-Dask benchmark (issue 5, "Benchmarks").

Run:  python benchmarks/bench_campaign.py [--nights 30] [--long-nights 365] [--quick]

Prints, for a ``distant`` campaign (cities, horizon beam, target-SNR noise, 1200 time bins
of a sidereal day/1200 and 600 rest channels per night unless told otherwise):

* wall time of ``run_blocks`` + ``stack_store`` for 30 nights on a 2-worker
  ``LocalCluster`` (one thread per worker process) — goal ≤ 60 s. Cluster start-up is
  excluded; template creation (inside ``run_blocks``) is included. "cold" is the first
  campaign on a freshly started cluster (workers import the kernels and load the city
  catalogue in their first task); "warm" is the best of ``--repeats`` further runs, each
  on a new store;
* the same campaign on a 1-worker cluster and the speed-up 1 → 2 workers — goal ≥ 1.7×;
* the baseline measured in the same run: a serial loop in this process, without Dask,
  over the same blocks (``compute_block`` alone, and the whole pipeline: template,
  compute + write every block, both stacks' partial sums), so the Dask overhead shows;
* peak RSS of every worker (``ru_maxrss`` of the worker process, read with
  ``client.run`` after ``run_blocks`` and again after ``stack_store``; each run gets a
  fresh cluster so the peak is that run's) for a short and a long (365-night) campaign at
  the same per-night resolution (``--long-res``), and the ratio peak(long)/peak(short) —
  goal ≈ 1.

Contention: the machine may be shared. Every timed section also measures the CPU time that
*other* processes used during it (system busy time from ``/proc/stat`` minus the CPU time of
this process and its children) and prints it with the load average; a warning is printed
when it suggests that the figures are disturbed.

Stores go to a temporary directory that is deleted at the end.
"""
from __future__ import annotations

import argparse
import logging
import os
import resource
import shutil
import tempfile
import time
import uuid

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import psutil  # noqa: E402

from mission.campaign.planner import plan_campaign  # noqa: E402
from mission.campaign.blocks import block_payload, block_task, run_blocks  # noqa: E402
from mission.campaign.stacking import add_stack_partials, stack_partial, stack_store  # noqa: E402
from mission.campaign.store import prepare_store  # noqa: E402
from mission.campaign.spec import SIDEREAL_DAY_H, CampaignSpec, example_spec  # noqa: E402
from workers.blocks import compute_block  # noqa: E402
from workers.stacking import finish  # noqa: E402

N_CORES = os.cpu_count() or 1
#: other processes using more than this fraction of all cores during a section → warning
CONTENTION_WARN = 0.10


def campaign_spec(nights: int, bins_per_day: int = 1200, channels: int = 600) -> CampaignSpec:
    """The issue-5 benchmark campaign: the distant example with the benchmark's sizes."""
    data = example_spec("distant").model_dump(mode="json")
    data["name"] = f"bench-{nights}n-{bins_per_day}x{channels}"
    data["observation"].update(nights=nights, time_step=SIDEREAL_DAY_H * 3600.0 / bins_per_day, channels=channels)
    data["transmitters"].update(catalog="cities")
    data["emission"].update(model="horizon")
    assert data["noise"]["kind"] == "snr"
    return CampaignSpec.model_validate(data)


# ---------------------------------------------------------------- contention accounting
def _our_cpu() -> float:
    """CPU seconds (user + system) of this process and all its live descendants."""
    me = psutil.Process()
    total = 0.0
    for p in [me, *me.children(recursive=True)]:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


def _main_cpu() -> float:
    """CPU seconds of this process (client, and the scheduler of a LocalCluster)."""
    t = psutil.Process().cpu_times()
    return t.user + t.system


def _system_busy() -> float:
    t = psutil.cpu_times()
    return t.user + t.nice + t.system + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0) + getattr(t, "steal", 0.0)


class Section:
    """Wall time of a block of code plus the CPU time other processes took meanwhile.

    Call :meth:`stop` while the processes being measured (e.g. the cluster's workers) are
    still alive: a process that has exited no longer reports its CPU time.
    """

    def __enter__(self):
        self.load0 = os.getloadavg()[0]
        self.busy0, self.ours0, self.main0 = _system_busy(), _our_cpu(), _main_cpu()
        self.t0 = time.perf_counter()
        return self

    def stop(self):
        self.wall = time.perf_counter() - self.t0
        self.ours = _our_cpu() - self.ours0
        self.main = _main_cpu() - self.main0
        self.others = max(0.0, (_system_busy() - self.busy0) - self.ours)
        self.load1 = os.getloadavg()[0]

    def __exit__(self, *exc):
        if not hasattr(self, "wall"):
            self.stop()

    @property
    def other_share(self) -> float:
        """Fraction of all cores' time used by other processes during the section."""
        return self.others / (self.wall * N_CORES) if self.wall > 0 else 0.0

    def note(self) -> str:
        return (f"[ours {self.ours:.1f} cpu-s (main process {self.main:.1f}), others {self.others:.1f} cpu-s = {self.other_share:.0%} of "
                f"{N_CORES} cores; load {self.load0:.2f}->{self.load1:.2f}]")


DISTURBED: list[str] = []


def _check(label: str, sec: Section) -> None:
    if sec.other_share > CONTENTION_WARN:
        DISTURBED.append(f"{label}: other processes used {sec.other_share:.0%} of the {N_CORES} cores "
                         f"(load average {sec.load0:.2f}->{sec.load1:.2f})")


# ---------------------------------------------------------------- cluster helpers
class Cluster:
    def __init__(self, n_workers: int):
        self.n = n_workers

    def __enter__(self):
        from distributed import Client, LocalCluster

        self.cluster = LocalCluster(n_workers=self.n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                    silence_logs=logging.ERROR)
        self.client = Client(self.cluster)
        self.client.wait_for_workers(self.n)
        return self.client

    def __exit__(self, *exc):
        self.client.close()
        self.cluster.close()


def _store(tmp: str) -> str:
    return os.path.join(tmp, f"campaign-{uuid.uuid4().hex[:8]}.zarr")


def timed_campaign(plan, client, tmp: str, label: str) -> Section:
    """``run_blocks`` + ``stack_store`` on a new store (template creation included)."""
    store = _store(tmp)
    try:
        with Section() as sec:
            res = run_blocks(plan, store, client)
            stack_store(plan, store, client)
            sec.stop()
        assert len(res.computed) == plan.n_blocks, (len(res.computed), plan.n_blocks)
    finally:
        shutil.rmtree(store, ignore_errors=True)
    _check(label, sec)
    return sec


def dask_runs(plan, n_workers: int, repeats: int, tmp: str) -> tuple[Section, Section | None]:
    """(cold run, best warm run) of the campaign on a fresh ``n_workers`` cluster."""
    with Cluster(n_workers) as client:
        cold = timed_campaign(plan, client, tmp, f"{n_workers} worker(s), cold")
        warm = [timed_campaign(plan, client, tmp, f"{n_workers} worker(s), warm") for _ in range(repeats)]
    return cold, (min(warm, key=lambda s: s.wall) if warm else None)


def _worker_rss():
    import psutil as _ps

    return _ps.Process().memory_info().rss


def _worker_maxrss():
    import resource as _res

    return _res.getrusage(_res.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def memory_run(plan, tmp: str) -> tuple[dict, dict, dict, Section]:
    """Per-worker RSS before the run, peak RSS after ``run_blocks`` and after ``stack_store``
    (fresh 2-worker cluster, so each peak belongs to this run)."""
    store = _store(tmp)
    with Cluster(2) as client:
        before = client.run(_worker_rss)
        try:
            with Section() as sec:
                run_blocks(plan, store, client)
                peak_run = client.run(_worker_maxrss)
                stack_store(plan, store, client)
                sec.stop()
        finally:
            shutil.rmtree(store, ignore_errors=True)
        peak = client.run(_worker_maxrss)
    _check(f"memory run, {plan.n_blocks} nights", sec)
    return before, peak_run, peak, sec


# ---------------------------------------------------------------- serial baseline
def serial_baseline(plan, tmp: str) -> tuple[Section, Section]:
    """(compute_block alone, whole pipeline) in this process, no Dask; warmed up first."""
    payloads = [block_payload(plan, b) for b in plan.blocks]
    compute_block(payloads[0])  # warm-up: imports and the memoised city catalogue
    with Section() as only:
        for p in payloads:
            compute_block(p)
        only.stop()
    _check("serial compute_block", only)
    store = _store(tmp)
    rest_args = (plan.rest.start, plan.rest.step, plan.rest.n)
    n_phase = max(8, int(round(plan.fold_period_s / plan.time_step)))
    try:
        with Section() as full:
            prepare_store(plan, store)
            for b in plan.blocks:
                block_task(store, block_payload(plan, b))
            acc = None
            for b in plan.blocks:  # one read per block gives both the corrected and uncorrected partials
                part = stack_partial(store, b.index, n_phase, rest_args)
                acc = part if acc is None else add_stack_partials(acc, part)
            for group in acc:
                finish(acc[group])
            full.stop()
    finally:
        shutil.rmtree(store, ignore_errors=True)
    _check("serial pipeline", full)
    return only, full


# ---------------------------------------------------------------- main
def _res(text: str) -> tuple[int, int]:
    a, b = text.lower().split("x")
    return int(a), int(b)


def _mb(nbytes: float) -> str:
    return f"{nbytes / 2**20:.0f} MB"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nights", type=int, default=30, help="nights of the timed campaign (default 30)")
    ap.add_argument("--short-nights", type=int, default=10, help="short campaign of the memory check (default 10)")
    ap.add_argument("--long-nights", type=int, default=365, help="long campaign of the memory check (default 365)")
    ap.add_argument("--long-res", default="1200x600",
                    help="time bins per night x channels of both memory-check campaigns (default 1200x600)")
    ap.add_argument("--repeats", type=int, default=2, help="warm repeats per cluster size (default 2)")
    ap.add_argument("--quick", action="store_true", help="smoke check: 6 nights, 6/60-night memory runs, 1 repeat")
    args = ap.parse_args()
    if args.quick:
        args.nights, args.short_nights, args.long_nights, args.repeats = 6, 6, 60, 1
    mem_bins, mem_chan = _res(args.long_res)

    load = os.getloadavg()
    print(f"machine: {N_CORES} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at start"
          + (" (other processes are running: figures may be disturbed)" if load[0] > 0.5 else ""))

    tmp = tempfile.mkdtemp(prefix="bench-campaign-")
    try:
        t = time.perf_counter()
        plan = plan_campaign(campaign_spec(args.nights))
        t_plan = time.perf_counter() - t
        print(f"campaign: {plan.n_blocks} nights x {plan.n_time} x {plan.n_chan} (distant, {plan.spec.transmitters.catalog}, "
              f"{plan.spec.emission.model} beam, noise snr={plan.spec.noise.snr:g}); "
              f"planning {t_plan:.2f} s (not timed below)")

        only, full = serial_baseline(plan, tmp)
        print(f"serial baseline, no Dask: compute_block x{plan.n_blocks} {only.wall:.2f} s "
              f"({only.wall / plan.n_blocks * 1e3:.0f} ms/block); whole pipeline (template, compute+write, "
              f"2 stacks) {full.wall:.2f} s  {full.note()}")

        cold2, warm2 = dask_runs(plan, 2, args.repeats, tmp)
        cold1, warm1 = dask_runs(plan, 1, args.repeats, tmp)
        for n, cold, warm in ((2, cold2, warm2), (1, cold1, warm1)):
            line = f"{plan.n_blocks} nights on {n} worker(s): cold {cold.wall:.2f} s {cold.note()}"
            if warm is not None:
                line += f"; warm best of {args.repeats} {warm.wall:.2f} s {warm.note()}"
            if n == 2:
                line += "  (goal <= 60 s)"
            print(line)
        ref1, ref2 = (warm1, warm2) if warm2 is not None else (cold1, cold2)
        print(f"scaling 1 -> 2 workers: {ref1.wall / ref2.wall:.2f}x {'warm' if warm2 is not None else 'cold'}, "
              f"{cold1.wall / cold2.wall:.2f}x cold  (goal >= 1.7x)")
        print(f"Dask overhead vs serial pipeline: 1 worker {ref1.wall / full.wall:.2f}x the serial time "
              f"({ref1.wall - full.wall:+.2f} s); 2 workers {full.wall / ref2.wall:.2f}x faster than serial")

        mem = {}
        for nights in (args.short_nights, args.long_nights):
            p = plan_campaign(campaign_spec(nights, mem_bins, mem_chan))
            before, peak_run, peak, sec = memory_run(p, tmp)
            mem[nights] = peak, peak_run
            per = ", ".join(f"worker {i}: {_mb(peak[a])} (start {_mb(before[a])}, after run_blocks {_mb(peak_run[a])})"
                            for i, a in enumerate(sorted(peak)))
            cube = p.n_blocks * p.n_time * p.n_chan * 4
            print(f"peak RSS, {p.n_blocks} nights x {p.n_time} x {p.n_chan} (cube {_mb(cube)}): {per}; "
                  f"run {sec.wall:.1f} s {sec.note()}")
        if (mem_bins, mem_chan) != (1200, 600):
            print(f"  (memory runs at {mem_bins} bins x {mem_chan} channels per night, coarser than the timed "
                  "campaign, to keep the long run short)")
        (hi, hi_run), (lo, lo_run) = mem[args.long_nights], mem[args.short_nights]
        print(f"peak RSS per worker, {args.long_nights} / {args.short_nights} nights: "
              f"{max(hi.values()) / max(lo.values()):.2f}  (goal ~ 1); "
              f"run_blocks alone {max(hi_run.values()) / max(lo_run.values()):.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    if DISTURBED:
        print("WARNING: other processes competed for the CPU; re-run on an idle machine for clean figures:")
        for line in DISTURBED:
            print(f"  {line}")
    print(f"benchmark process peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
