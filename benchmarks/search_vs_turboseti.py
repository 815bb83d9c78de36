"""Minimum detectable total EIRP of a rotating population: ``technomap search`` against turboSETI (issue 29).

Run:  python benchmarks/search_vs_turboseti.py [--seeds 0 1 2 3] [--nulls 19]

For each seed, a setigen background (tests/search_backgrounds.py: chi-squared noise, bandpass,
stationary and drifting tones, broadband bursts; 2048 channels of 2 Hz × 128 spectra of 10 s)
receives the simulator's population (1000 transmitters uniform on the sphere, equal EIRP,
horizon beam 10°, a 640-s rotator seen equator-on with a ±1.2 kHz Doppler span) at a ladder of
EIRP per transmitter, through the link budget (GBT SEFD 10 Jy, 2 polarisations, Proxima Cen b
at 1.3012 pc). Every injected file is written once by setigen and searched by both tools:

* ``technomap search`` (19 nulls, 4032 grid cells): detected when FAP <= 0.05;
* turboSETI 2.3.2 ``FindDoppler`` (max_drift 0.5 Hz/s — the largest RFI drift —, n_coarse_chan
  1, blank_dc on): detected when a hit with SNR above T lies in the population's band and is
  not a hit of the uninjected background (the RFI, removed as an OFF scan would). T is set on
  noise-only setigen frames so that turboSETI's FAP is 0.05 too: the 95th percentile of the
  largest in-band hit SNR over ``--calibration`` frames (with snr=3 in FindDoppler).

The minimum detectable EIRP is the lowest ladder step from which every higher step is detected.
Total EIRP = 1000 × EIRP per transmitter. Prints one row per seed and the ratio.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402

N_TX, BEAM_DEG, SEFD, NPOL, DIST_PC = 1000, 10.0, 10.0, 2, 1.3012
PC = 3.0857e16


def population(seed, shape):
    import search_backgrounds as sb

    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.search.inject import population_snr, random_population

    n, nt, df, dt, f0 = shape["fchans"], shape["tchans"], shape["df"], shape["dt"], shape["fch1"]
    planet = Planet(radius=sb.radius_m(f0), period=sb.PERIOD_S)
    lat, lon = random_population(N_TX, np.random.default_rng(1000 + seed))
    freqs = FrequencyGrid(-n / 2 * df / f0, df / f0, n)
    return population_snr(lat, lon, planet, TimeGrid(0.0, dt, nt), freqs, eirp_w=1.0, distance_m=DIST_PC * PC,
                          sefd_jy=SEFD, dnu_hz=df, dt_s=dt, n_pol=NPOL, beam_width=math.radians(BEAM_DEG),
                          phase0=float(np.random.default_rng(seed).uniform(0, 2 * np.pi)))


def turbo_hits(path, out_dir, snr):
    from turbo_seti.find_doppler import find_doppler as fdm

    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):  # turboSETI prints its header and parameters
        fd = fdm.FindDoppler(str(path), max_drift=0.5, snr=snr, out_dir=str(out_dir), n_coarse_chan=1,
                             log_level_int=logging.WARNING)
        fd.search()
    hits = []
    for line in (Path(out_dir) / (Path(path).stem + ".dat")).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            col = line.split()
            hits.append((float(col[1]), float(col[2]), float(col[3]) * 1e6))  # drift, SNR, frequency Hz
    return hits


def in_band(hits, f_c, half, rfi=(), df=2.0):
    out = [h for h in hits if abs(h[2] - f_c) <= half]
    return [h for h in out if all(abs(h[2] - r[2]) > 3 * df for r in rfi)]


def technomap_fap(path, nulls):
    from mission.search.data import open_observation
    from mission.search.run import search

    return search(open_observation([path], chunk=1024), n_nulls=nulls, block=1024).fap


def main():
    import pytest
    import search_backgrounds as sb
    from conftest import patch_turboseti

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--nulls", type=int, default=19)
    ap.add_argument("--calibration", type=int, default=20)
    ap.add_argument("--ladder", type=float, nargs=3, default=[0.25, 64.0, 17],
                    help="first and last EIRP in units of the one-transmitter pixel-SNR-1 EIRP, steps")
    a = ap.parse_args()
    patch_turboseti(pytest.MonkeyPatch())
    logging.getLogger("blimpy").setLevel(logging.ERROR)
    logging.getLogger("hdf5plugin").setLevel(logging.ERROR)
    logging.getLogger("data_handler").setLevel(logging.ERROR)
    from workers.linkbudget import min_eirp

    shape = dict(sb.SHAPE)
    f_c = shape["fch1"] - (shape["fchans"] / 2 - 0.5) * shape["df"]  # band centre (frame is descending)
    half = sb.SPAN_HZ * 1.05
    e1 = float(min_eirp(DIST_PC * PC, SEFD, 1.0, shape["dt"], shape["df"], NPOL))
    ladder = e1 * np.geomspace(a.ladder[0], a.ladder[1], int(a.ladder[2]))
    tmp = Path(tempfile.mkdtemp(prefix="search_vs_turboseti_"))
    t0 = time.time()
    # turboSETI's threshold at FAP 0.05 from noise-only setigen frames
    best = []
    for i in range(a.calibration):
        fr, _ = sb.frame(10_000 + i, rfi=False)
        p = tmp / f"cal{i}.h5"
        fr.save_h5(str(p))
        hb = in_band(turbo_hits(p, tmp, 3.0), f_c, half)
        best.append(max([h[1] for h in hb], default=3.0))
    T = float(np.quantile(best, 0.95))
    n_hit = sum(b > 3.0 for b in best)
    print(f"turboSETI threshold at FAP 0.05: SNR {T:.2f} (95th percentile of the largest in-band hit over "
          f"{a.calibration} noise-only frames, 3 = FindDoppler's floor here; {n_hit} of them had any in-band hit "
          f"above SNR 3)", flush=True)
    print(f"{'seed':>4} {'technomap min total EIRP [W]':>28} {'turboSETI min total EIRP [W]':>28} {'ratio':>6}")
    ratios = []
    for seed in a.seeds:
        fr, bp = sb.frame(seed, rfi=True)
        base = np.array(fr.data)
        p0 = tmp / f"bg{seed}.h5"
        fr.save_h5(str(p0))
        rfi = in_band(turbo_hits(p0, tmp, T), f_c, half)
        snr1 = population(seed, shape)[:, ::-1] * (fr.noise_std * bp)[None, :]  # frame order, σ units → counts
        det_t, det_s = [], []
        for k, e in enumerate(ladder):
            fr.data = base + snr1 * e
            p = tmp / f"s{seed}_{k}.h5"
            fr.save_h5(str(p))
            det_t.append(technomap_fap(p, a.nulls) <= 0.05)
            det_s.append(bool(in_band(turbo_hits(p, tmp, T), f_c, half, rfi)))
            p.unlink()
            if all(det_t[-2:]) and all(det_s[-2:]) and len(det_t) > 1:
                break

        def first(det):
            for i in range(len(det)):
                if all(det[i:]):
                    return ladder[i] * N_TX
            return None

        mt, ms = first(det_t), first(det_s)
        r = None if (mt is None or ms is None) else ms / mt
        ratios.append(r)
        print(f"{seed:>4} {mt if mt else float('nan'):>28.3g} "
              f"{ms if ms else float('nan'):>28.3g} {r if r else float('nan'):>6.2f}", flush=True)
    ok = [r for r in ratios if r]
    print(f"median ratio turboSETI / technomap: {np.median(ok) if ok else float('nan'):.2f} over {len(ok)} seeds "
          f"({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
