"""``technomap search``: the rotational-Doppler search of filterbank files, its FAP and EIRP limit (issue 29).

Pipeline (each step a function here; the kernels are :mod:`workers.search`):

1. :func:`plan_pairs` — the Doppler centre (``center_mhz``, default the band centre, rounded
   to a channel centre or a channel edge) and the channel pairs (c + v, c − v) it mirrors;
2. :func:`search` — channel blocks are read from the Dask array (:mod:`.data`) a few at a
   time (``workers`` threads, each holding two blocks of ``block`` channels × every spectrum),
   whitened, and turned into the cross-spectra of the data and of ``n_nulls`` circularly
   shifted nulls; the sums give S(period, width, span) for every realisation
   (:func:`workers.search.statistic`), the nulls the FAP with the look-elsewhere effect;
3. :func:`upper_limit` — the population spectrogram (:mod:`workers.search.inject`) is added
   at a ladder of EIRP per transmitter to the blocks it touches, the statistic recomputed
   (other blocks' sums reused: the statistic is a sum over blocks), and the detection
   probability at the search's FAP threshold measured over ``trials`` random populations.

Assumptions (stated in the output): the files are in the frame where the population's Doppler
centre is fixed (drift from the observer's motion removed, as after ``technomap import`` or a
de-Doppler step), the planet is seen close to equator-on (the rising and setting limbs
mirror each other half a rotation apart), and the data hold spectra half a period apart.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workers import search as ws

C_LIGHT = 299_792_458.0


@dataclass(frozen=True)
class Pairs:
    """Channel pairs a_i = a0 + i, b_i = b0 − i (i = 0 … n − 1) mirrored about the centre."""

    a0: int
    b0: int
    n: int
    center_mhz: float

    def block(self, i0, i1):
        return slice(self.a0 + i0, self.a0 + i1), slice(self.b0 - i1 + 1, self.b0 - i0 + 1)


def plan_pairs(obs, center_mhz=None) -> Pairs:
    """Pairs about ``center_mhz`` (default: the band centre), rounded to the nearest half channel."""
    n = obs.n_chan
    if center_mhz is None:
        pos2 = n - 1  # twice the middle channel position
    else:
        pos2 = int(round(2.0 * (center_mhz - obs.fch1_mhz) / obs.foff_mhz))
        lo, hi = sorted((obs.frequency_mhz(0), obs.frequency_mhz(n - 1)))
        if not 0 < pos2 < 2 * (n - 1):
            raise ValueError(f"center_frequency: {center_mhz!r} MHz is outside the files' band "
                             f"[{lo:.6f}, {hi:.6f}] MHz")
    a0 = pos2 // 2 + 1 if pos2 % 2 == 0 else (pos2 + 1) // 2
    b0 = pos2 - a0
    npairs = min(n - a0, b0 + 1)
    return Pairs(a0, b0, int(npairs), float(obs.frequency_mhz(pos2 / 2.0)))


@dataclass
class SearchResult:
    grid: ws.SearchGrid
    pairs: Pairs
    stat: np.ndarray
    z: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    maxima: np.ndarray
    fap: float
    best: dict
    block_acc: dict = field(default_factory=dict)
    acc: np.ndarray | None = None
    lattice: np.ndarray | None = None


def _block_task(xa, xb, lattice, v, grid, n_real, seed, inj_a=None, inj_b=None):
    ya = ws.whiten(np.asarray(xa), inj_a)
    yb = ws.whiten(np.asarray(xb)[:, ::-1], inj_b)
    shifts = ws.channel_shifts(seed, n_real, v, ya.shape[0])
    return ws.correlations(ya, yb, lattice, v, grid, shifts)


def _blocks(pairs: Pairs, block: int):
    return [(i0, min(i0 + block, pairs.n)) for i0 in range(0, pairs.n, block)]


def _run_blocks(obs, pairs, grid, lattice, blocks, n_real, seed, workers, on_progress=None, keep=None,
                inject=None):
    """Σ over ``blocks`` of the cross-spectra; ``keep`` (set of block indices) keeps those blocks' data rows."""
    import dask

    total = np.zeros((n_real, grid.widths.size, grid.span_edges.size - 1, grid.nfft))
    kept = {}
    step = max(1, int(workers))
    for g0 in range(0, len(blocks), step):
        tasks = []
        for bi in range(g0, min(g0 + step, len(blocks))):
            i0, i1 = blocks[bi]
            sa, sb = pairs.block(i0, i1)
            ia, ib = (None, None) if inject is None else inject(i0, i1)
            tasks.append(dask.delayed(_block_task)(obs.data[:, sa], obs.data[:, sb], lattice,
                                                   np.arange(i0, i1) + 1, grid, n_real, seed, ia, ib))
        outs = dask.compute(*tasks, scheduler="threads", num_workers=step)
        for bi, out in zip(range(g0, g0 + len(outs)), outs):
            total += out
            if keep is not None and bi in keep:
                kept[bi] = out[0].copy()
        if on_progress:
            on_progress(min(g0 + step, len(blocks)), len(blocks))
    return total, kept


def _best(z0, grid, stat0):
    zz = np.where(np.isfinite(z0), z0, -np.inf)
    iw, isp, ik = np.unravel_index(int(np.argmax(zz)), zz.shape)
    prof = zz[iw, isp]
    zb = prof[ik]
    # period interval: the contiguous lags around the peak where z stays above half of it, widened
    lo = hi = ik
    while lo > 0 and prof[lo - 1] >= 0.5 * zb:
        lo -= 1
    while hi < prof.size - 1 and prof[hi + 1] >= 0.5 * zb:
        hi += 1
    P = grid.periods
    # a crossing lasting w steps smears the lag by ±w steps, the period by ±2wΔt
    pad = 2 * int(grid.widths[iw]) * grid.step
    return {"index": (int(iw), int(isp), int(ik)), "z": float(zb), "period_s": float(P[ik]),
            "period_interval_s": [float(P[lo] - pad), float(P[hi] + pad)],
            "width_steps": int(grid.widths[iw]), "half_span_channels": int(grid.half_spans[isp]),
            "statistic": float(stat0[iw, isp, ik])}


def search(obs, *, period_range_s=None, center_mhz=None, n_nulls: int = 99, seed: int = 0, block: int = 4096,
           workers: int = 2, widths=(1, 2, 4, 8), n_spans: int = 8, on_progress=None, keep_band=None) -> SearchResult:
    """The search (module notes, step 2). ``keep_band`` (max pair index) keeps the data cross-spectra of
    the blocks below it, for :func:`upper_limit`."""
    if n_nulls < 1:
        raise ValueError(f"nulls: must be >= 1, got {n_nulls!r}")
    block = max(256, int(block) // 256 * 256)
    pairs = plan_pairs(obs, center_mhz)
    lattice, N = obs.lattice()
    lag_range = None
    if period_range_s is not None:
        lag_range = (period_range_s[0] / (2 * obs.tsamp_s), period_range_s[1] / (2 * obs.tsamp_s))
    grid = ws.make_grid(N, obs.tsamp_s, pairs.n, lag_range=lag_range, widths=widths, n_spans=n_spans)
    blocks = _blocks(pairs, block)
    keep = None if keep_band is None else {i for i, (i0, _) in enumerate(blocks) if i0 < keep_band}
    acc, kept = _run_blocks(obs, pairs, grid, lattice, blocks, n_nulls + 1, seed, workers, on_progress, keep)
    stat = ws.statistic(acc, grid)
    z, mean, std = ws.standardise(stat)
    maxima = ws.grid_maxima(z)
    return SearchResult(grid, pairs, stat, z, mean, std, maxima, ws.false_alarm_probability(maxima),
                        _best(z[0], grid, stat[0]), kept, acc[0].copy(), lattice)


@dataclass(frozen=True)
class PopulationModel:
    """Injected population (README "Searching your own observation"): see :mod:`workers.search.inject`."""

    n_transmitters: int = 1000
    period_s: float = 86164.0905
    radius_m: float = 6_371_000.0
    beam_width_deg: float = 5.0
    n_pol: int = 2

    def describe(self) -> str:
        return (f"{self.n_transmitters} transmitters uniform on the sphere, equal EIRP, horizon beam "
                f"{self.beam_width_deg:g} deg, planet radius {self.radius_m / 1e3:g} km, period "
                f"{self.period_s / 3600:.4g} h, seen equator-on, tones at the Doppler centre, {self.n_pol} "
                f"polarisations summed")


def upper_limit(obs, res: SearchResult, model: PopulationModel, *, sefd_jy, distance_m, fap=0.01, trials=10,
                eirp_ladder=None, seed=0, block=4096, workers=2, on_progress=None, data_blocks=None):
    """EIRP per transmitter at which the detection probability reaches 90 % at FAP ``fap`` (module step 3).

    Returns a dict (ladder, detection probability, eirp_90_w, total_eirp_90_w, threshold, assumptions).
    """
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.linkbudget import min_eirp
    from workers.search.inject import population_snr, random_population

    thr = ws.threshold(res.maxima, fap)
    grid, pairs = res.grid, res.pairs
    block = max(256, int(block) // 256 * 256)
    f_c = res.pairs.center_mhz * 1e6
    dnu = abs(obs.foff_mhz) * 1e6
    planet = Planet(radius=model.radius_m, period=model.period_s)
    B = planet.doppler_span
    n_span = int(math.ceil(1.05 * B * f_c / dnu)) + 2  # pairs the population can reach
    if n_span > pairs.n:
        raise ValueError(f"radius: the population's Doppler span ±{B * f_c:.4g} Hz is wider than the band "
                         f"around the centre (±{pairs.n * dnu:.4g} Hz)")
    blocks = [b for b in _blocks(pairs, block) if b[0] < n_span]
    if not set(range(len(blocks))) <= set(res.block_acc):
        raise ValueError("search: run search(..., keep_band=...) covering the population's span first")
    base = res.acc - sum(res.block_acc[i] for i in range(len(blocks)))
    if eirp_ladder is None:  # around the EIRP that gives one pixel SNR 1
        e1 = float(min_eirp(distance_m, sefd_jy, 1.0, obs.tsamp_s, dnu, model.n_pol))
        eirp_ladder = e1 * np.geomspace(0.05, 5.0, 11)
    eirp_ladder = np.asarray(eirp_ladder, float)
    N = grid.n_lattice
    times = TimeGrid(0.0, obs.tsamp_s, N)
    top = blocks[-1][1]
    # ascending fractional offsets of the pair channels: a side and b side (u = (f - f_c)/f_c)
    ua = (obs.frequency_mhz(pairs.a0 + np.arange(top)) * 1e6 - f_c) / f_c
    ub = (obs.frequency_mhz(pairs.b0 - np.arange(top)) * 1e6 - f_c) / f_c
    step = dnu / f_c
    lo = min(ua.min(), ub.min()) - step / 2
    freqs = FrequencyGrid(lo, step, int(round((max(ua.max(), ub.max()) + step / 2 - lo) / step)))
    col_a = np.clip(np.rint((ua - lo) / step - 0.5).astype(int), 0, freqs.n - 1)
    col_b = np.clip(np.rint((ub - lo) / step - 0.5).astype(int), 0, freqs.n - 1)
    rng = np.random.default_rng(seed)
    detected = np.zeros((eirp_ladder.size, int(trials)), bool)
    period_ok = np.zeros_like(detected)
    lattice = res.lattice
    done, total = 0, eirp_ladder.size * int(trials)
    for t in range(int(trials)):
        lat, lon = random_population(model.n_transmitters, rng)
        snr1 = population_snr(lat, lon, planet, times, freqs, eirp_w=1.0, distance_m=distance_m, sefd_jy=sefd_jy,
                              dnu_hz=dnu, dt_s=obs.tsamp_s, n_pol=model.n_pol,
                              beam_width=math.radians(model.beam_width_deg),
                              phase0=float(rng.uniform(0, 2 * np.pi)))[lattice]
        for e_i, eirp in enumerate(eirp_ladder):
            s = snr1 * eirp

            def inject(i0, i1, s=s):
                return s[:, col_a[i0:i1]], s[:, col_b[i0:i1]]  # both in pair order (b side reversed)

            acc, _ = _run_blocks(obs, pairs, grid, lattice, blocks, 1, seed, workers, inject=inject)
            stat = ws.statistic(base[None] + acc, grid)
            z, _, _ = ws.standardise(stat, res.mean, res.std)
            zmax = ws.grid_maxima(z)[0]
            detected[e_i, t] = zmax > thr
            if detected[e_i, t]:
                b = _best(z[0], grid, stat[0])
                lo_p, hi_p = b["period_interval_s"]
                period_ok[e_i, t] = lo_p <= model.period_s <= hi_p
            done += 1
            if on_progress:
                on_progress(done, total)
    pd = detected.mean(1)
    e90 = _crossing(eirp_ladder, pd, 0.9)
    return {"fap": float(fap), "threshold_z": thr, "eirp_ladder_w": eirp_ladder.tolist(),
            "detection_probability": pd.tolist(),
            "period_recovered_fraction": [float(period_ok[i][detected[i]].mean()) if detected[i].any() else None
                                          for i in range(pd.size)],
            "trials": int(trials), "eirp_90_w": e90,
            "total_eirp_90_w": None if e90 is None else e90 * model.n_transmitters,
            "population": model.describe(), "sefd_jy": float(sefd_jy), "distance_m": float(distance_m),
            "channel_width_hz": dnu, "time_step_s": obs.tsamp_s}


def _crossing(x, p, level):
    """Smallest x where p reaches ``level`` (log-linear interpolation); None if it never does."""
    idx = np.flatnonzero(np.asarray(p) >= level)
    if idx.size == 0:
        return None
    i = int(idx[0])
    if i == 0:
        return float(x[0])
    lx = np.log(x[i - 1]) + (level - p[i - 1]) / (p[i] - p[i - 1]) * (np.log(x[i]) - np.log(x[i - 1]))
    return float(np.exp(lx))
