"""``technomap search`` on a 10⁶-channel × 256-spectrum file with bounded memory (issue 29).

Run:  python benchmarks/bench_search.py [--channels 1048576] [--spectra 256] [--nulls 9] [--no-turboseti]

Writes, in a temporary directory (deleted afterwards), an FBH5 file of ``--channels`` fine
channels (2.79 Hz, the Breakthrough Listen GBT product) × ``--spectra`` spectra (18.25 s):
chi-squared noise (4 degrees of freedom) written 16 spectra at a time, so the generator never
holds the file (1.07 GB as float32 for the default). Then, each in its own process so their
peak resident memory is their own:

* ``technomap search FILE --no-limit`` (``--nulls`` nulls, blocks of 4096 channel pairs, 2 Dask
  threads): wall time and peak RSS (the child's own ``ru_maxrss``);
* turboSETI 2.3.2 ``FindDoppler`` on the same file (max_drift 4 Hz/s, snr 10, n_coarse_chan 1):
  wall time and peak RSS — the baseline, in the same run.

Prints both and the ratio of wall times (technomap / turboSETI) and of peak RSS to the file size.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: the child reports its own peak RSS (ru_maxrss of RUSAGE_SELF, kB on Linux) as its last stderr line
RSS = "\nimport resource, sys\nsys.stderr.write('\\nRSS_KB %d\\n' % resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
SEARCH = "import sys\ntry:\n    from mission.cli import main\n    main()\nexcept SystemExit as e:\n    code = e.code\nelse:\n    code = 0\n"
TURBO = r"""
import logging, sys, contextlib, io
sys.path.insert(0, {tests!r})
import pytest
from conftest import patch_turboseti
patch_turboseti(pytest.MonkeyPatch())
from turbo_seti.find_doppler import find_doppler as fdm
with contextlib.redirect_stdout(io.StringIO()):
    fdm.FindDoppler({path!r}, max_drift=4.0, snr=10, out_dir={out!r}, n_coarse_chan=1,
                    log_level_int=logging.WARNING).search()
"""


def write_file(path, n_chan, n_t):
    import h5py

    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        f.attrs["CLASS"] = "FILTERBANK"
        f.attrs["VERSION"] = "1.0"
        ds = f.create_dataset("data", shape=(n_t, 1, n_chan), dtype="f4")
        for k, v in dict(fch1=1420.0, foff=-2.7939677238464355e-06, nchans=n_chan, nifs=1, nbits=32,
                         tstart=60000.0, tsamp=18.253611008, telescope_id=6, machine_id=0, data_type=1,
                         src_raj=14.4966, src_dej=-62.679, nbeams=1, ibeam=1, nfpc=n_chan).items():
            ds.attrs[k] = v
        ds.attrs["source_name"] = np.bytes_(b"bench")
        ds.attrs["rawdatafile"] = np.bytes_(b"bench")
        for t0 in range(0, n_t, 16):
            n = min(16, n_t - t0)
            ds[t0:t0 + n, 0, :] = (rng.chisquare(4, (n, n_chan)) * 2.5).astype("f4")


def child(code, args=(), env=None):
    """Run python ``code`` with ``args``; (wall s, the child's own peak RSS [MB], stdout)."""
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code + RSS, *args], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("RSS_KB ")]
    if r.returncode != 0 or not lines:
        sys.exit(f"child failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
    return wall, int(lines[-1].split()[1]) / 1024.0, r.stdout


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--channels", type=int, default=2 ** 20)
    ap.add_argument("--spectra", type=int, default=256)
    ap.add_argument("--nulls", type=int, default=9)
    ap.add_argument("--no-turboseti", action="store_true")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_search_"))
    try:
        f = tmp / "big.h5"
        t = time.perf_counter()
        write_file(f, a.channels, a.spectra)
        size_mb = f.stat().st_size / 2 ** 20
        print(f"file: {a.channels} channels x {a.spectra} spectra, {size_mb:.0f} MB (written in "
              f"{time.perf_counter() - t:.1f} s)", flush=True)
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg",
                   PYTHONPATH=str(ROOT))
        args = ["search", str(f), "--no-limit", "--nulls", str(a.nulls), "--fap", str(max(0.01, 1.0 / (a.nulls + 1))),
                "--format", "json", "--workers", "2", "--block", "4096"]
        wall, rss, out = child(SEARCH, args, env)
        doc = json.loads(out)
        print(f"technomap search: {wall:.1f} s wall, peak RSS {rss:.0f} MB ({rss / size_mb:.2f} x the file), "
              f"{doc['grid']['n_cells']} cells, {a.nulls} nulls, FAP {doc['false_alarm_probability']:.3g}", flush=True)
        if not a.no_turboseti:
            code = TURBO.format(tests=str(ROOT / "tests"), path=str(f), out=str(tmp))
            tw, trss, _ = child(code, (), env)
            print(f"turboSETI FindDoppler: {tw:.1f} s wall, peak RSS {trss:.0f} MB ({trss / size_mb:.2f} x the file)")
            print(f"ratio of wall times technomap / turboSETI: {wall / tw:.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
