"""Ground networks: the sites of a campaign, their local operating hours, and the planet
longitudes each site covers (per site and combined).

A campaign names one telescope (``observer.telescope``, a network of one) or several
(``observer.network``). Each :class:`Site` carries its own receiver band and SEFD, elevation
limit, time zone and local operating windows; the planner schedules every site's windows
separately, so windows of different sites that overlap in time are separate blocks
(independent data, each weighted by its own noise in the stack and the map).

Longitudes (:func:`longitude_coverage`): the sub-observer longitude of a sample is
λ = −ψ_fold (mod 360°) in the planet's frame, east positive, in [−180°, 180°): ψ_fold is the
rotation phase the stack folds on (the prime meridian's angle from the sub-observer meridian,
paper Section 2, ``workers.geometry``), so a transmitter at longitude δ faces the observer
when Ω t + δ = 0. Bins are the planner's phase bins (:meth:`CampaignPlan.coverage`, 5° by
default), so the fractions here equal the printed phase coverage.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: default width of a longitude (phase) bin [deg]
BIN_DEG = 5.0


@dataclass(frozen=True)
class Site:
    """One resolved site of a campaign.

    ``telescope`` is the :class:`mission.catalogs.Telescope` (its ``min_elevation`` is the
    site's limit, the spec's override applied); ``sefd_jy`` [Jy] of receiver band ``band`` at
    observation.f0 (or the spec's override); ``utc_offset_h`` [h]: local time = UTC +
    offset; ``windows_h``: local operating windows as (start, end) hours, end > start (an
    end past 24 runs past midnight); empty = all day.
    """

    index: int
    name: str
    telescope: object
    band: str
    sefd_jy: float
    min_elevation_deg: float
    utc_offset_h: float
    windows_h: tuple = ()

    def describe(self) -> str:
        hours = (", ".join(f"{a % 24:05.2f}-{b % 24:05.2f}" for a, b in self.windows_h) if self.windows_h
                 else "all day")
        t = self.telescope
        return (f"site {self.index} {self.name}: lat {t.lat.to_value('deg'):+.3f} deg, lon "
                f"{t.lon.to_value('deg'):+.3f} deg, band {self.band} (SEFD {self.sefd_jy:g} Jy), elevation >= "
                f"{self.min_elevation_deg:g} deg, UTC{self.utc_offset_h:+g} h, operating {hours} local")


def resolve_sites(spec) -> list[Site]:
    """The campaign's sites (``observer.sites()``) resolved against the catalogue, in spec order.

    Two sites with the same telescope name are told apart as ``name #2``, ``name #3``.
    """
    import dataclasses

    import astropy.units as u

    from .spec import parse_window

    out, seen = [], {}
    for i, s in enumerate(spec.observer.sites()):
        tel = s.resolved_telescope()
        band, sefd = s.receiver(spec.observation.f0)
        el = float(s.min_elevation) if s.min_elevation is not None else float(tel.min_elevation.to_value("deg"))
        if s.min_elevation is not None:
            tel = dataclasses.replace(tel, min_elevation=el * u.deg)
        offset = float(s.utc_offset) if s.utc_offset is not None else float(tel.lon.to_value("deg")) / 15.0
        wins = []
        for w in s.windows or ():
            a, b = parse_window(w)
            wins.append((a, b if b > a else b + 24.0))
        seen[tel.name] = seen.get(tel.name, 0) + 1
        name = tel.name if seen[tel.name] == 1 else f"{tel.name} #{seen[tel.name]}"
        out.append(Site(i, name, tel, band, sefd, el, offset, tuple(wins)))
    return out


def site_records(sites) -> list[dict]:
    """The sites as plain records (units in the keys), for store attributes and JSON plans."""
    return [{"site": s.index, "name": s.name, "lat_deg": float(s.telescope.lat.to_value("deg")),
             "lon_deg": float(s.telescope.lon.to_value("deg")), "height_m": float(s.telescope.height.to_value("m")),
             "band": s.band, "sefd_jy": s.sefd_jy, "min_elevation_deg": s.min_elevation_deg,
             "utc_offset_h": s.utc_offset_h, "windows_local_h": [list(w) for w in s.windows_h]} for s in sites]


def operating_intervals(site: Site, start, span_s: float) -> np.ndarray:
    """The site's local operating windows as UTC intervals, (n, 2) seconds since ``start``,
    clipped to [0, ``span_s``]; one interval [0, span_s] when it operates all day.

    Local time is UTC + ``utc_offset_h`` (a fixed offset: no daylight-saving changes); the
    seconds are UTC seconds since ``start`` (a leap second inside the span shifts later
    edges by 1 s).
    """
    if not site.windows_h:
        return np.array([[0.0, span_s]])
    dt = start.utc.to_datetime()
    local0_h = (dt.hour + dt.minute / 60 + (dt.second + dt.microsecond / 1e6) / 3600 + site.utc_offset_h) % 24.0
    out = []
    for day in range(-1, int(math.ceil(span_s / 86400.0)) + 2):
        midnight = (day * 24.0 - local0_h) * 3600.0  # local midnight of that day, s since start
        for a, b in site.windows_h:
            lo, hi = max(0.0, midnight + a * 3600.0), min(span_s, midnight + b * 3600.0)
            if hi > lo:
                out.append((lo, hi))
    return merge(np.array(out, float).reshape(-1, 2))


def merge(iv: np.ndarray) -> np.ndarray:
    """Sorted union of intervals (n, 2) (touching ones joined)."""
    iv = np.asarray(iv, float).reshape(-1, 2)
    if not iv.size:
        return iv
    iv = iv[np.argsort(iv[:, 0])]
    out = [list(iv[0])]
    for a, b in iv[1:]:
        if a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return np.array(out, float)


def intersect(a, b) -> list[tuple[float, float]]:
    """Intersection of two interval lists (each sorted and disjoint), as (start, end) pairs."""
    out, i, j = [], 0, 0
    a, b = list(map(tuple, np.asarray(a, float).reshape(-1, 2))), list(map(tuple, np.asarray(b, float).reshape(-1, 2)))
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if hi > lo:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


@dataclass
class Coverage:
    """Longitudes covered at the planet's rotation (fold) period, per site and combined.

    ``lon_edges`` [deg] (n + 1) are the bin edges in [−180, 180]; ``snr`` (n_sites, n) is the
    co-added brightest-pixel SNR per longitude bin, peak·√(Σ 1/σ²) over every sample of the
    site in that bin (σ the block's per-pixel noise, peak the brightest pixel of one
    noise-free rotation, :func:`mission.campaign.planner.reference_peak`); 0 where the site
    never looks, inf without noise. ``combined`` co-adds all sites: √(Σ_sites SNR²).
    """

    sites: list
    lon_edges: np.ndarray
    snr: np.ndarray
    combined: np.ndarray
    period_s: float

    @property
    def bin_deg(self) -> float:
        return float(self.lon_edges[1] - self.lon_edges[0])

    def fraction(self, site: int | None = None) -> float:
        seen = (self.combined if site is None else self.snr[site]) > 0
        return float(np.count_nonzero(seen) / seen.size)

    def ranges(self, site: int | None = None, seen: bool = True) -> list[tuple[float, float]]:
        """Contiguous longitude ranges (lo, hi) [deg] covered (``seen``) or never seen, lo < hi in
        [−180, 180] (a run across ±180° is two ranges)."""
        mask = (self.combined if site is None else self.snr[site]) > 0
        return runs(mask if seen else ~mask, self.lon_edges)

    def doc(self) -> dict:
        """JSON form (units in the keys)."""
        def one(k):
            s = self.snr[k] if k is not None else self.combined
            good = s[s > 0]
            return {"fraction": self.fraction(k), "ranges_deg": [list(r) for r in self.ranges(k)],
                    "snr_min": float(good.min()) if good.size else 0.0,
                    "snr_median": float(np.median(good)) if good.size else 0.0,
                    "snr_per_bin": [float(x) if np.isfinite(x) else None for x in s]}

        return {"period_h": self.period_s / 3600.0, "bin_deg": self.bin_deg,
                "lon_centers_deg": [float(x) for x in 0.5 * (self.lon_edges[1:] + self.lon_edges[:-1])],
                "sites": [{"site": n, **one(k)} for k, n in enumerate(self.sites)],
                "combined": one(None), "unseen_fraction": 1.0 - self.fraction(),
                "unseen_ranges_deg": [list(r) for r in self.ranges(seen=False)]}


def runs(mask: np.ndarray, edges: np.ndarray) -> list[tuple[float, float]]:
    """(lo, hi) of every contiguous True run of ``mask`` on the circle of bins ``edges``, sorted;
    a run through the last and first bins is split at the ends."""
    mask = np.asarray(mask, bool)
    n = mask.size
    if mask.all():
        return [(float(edges[0]), float(edges[-1]))]
    if not mask.any():
        return []
    out, k = [], int(np.flatnonzero(~mask)[0])  # start just after an unset bin: no run is cut in two
    order = [(k + 1 + i) % n for i in range(n)]
    cur = None
    for j in order:
        if mask[j]:
            cur = [j, j] if cur is None else [cur[0], j]
        elif cur is not None:
            out.append(cur)
            cur = None
    if cur is not None:
        out.append(cur)
    res = []
    for a, b in out:  # a run across ±180° is given as its two pieces
        if b >= a:
            res.append((float(edges[a]), float(edges[b + 1])))
        else:
            res += [(float(edges[a]), float(edges[-1])), (float(edges[0]), float(edges[b + 1]))]
    return sorted(res)


def phase_bin_longitudes(n_phase: int) -> np.ndarray:
    """For phase bin k (ψ_fold ∈ [k, k+1)·360°/n), the index of its longitude bin
    (λ = −ψ_fold ∈ [−180, 180) in bins of 360°/n from −180°); ``n_phase`` even."""
    k = np.arange(n_phase)
    return (n_phase // 2 - k - 1) % n_phase


def longitude_coverage(plan, n_phase: int = 72, peak: float | None = None) -> Coverage:
    """Per-site and combined longitude coverage of ``plan`` at its fold (rotation) period.

    Sample i of a block at site s falls in phase bin ⌊(ψ_fold mod 2π)/2π·n⌋ (as
    :meth:`CampaignPlan.coverage`) and adds 1/σ_block² to that site's bin; SNR = peak·√Σ.
    ``peak`` defaults to the plan's reference peak (computed once when the noise is not
    'snr'; a noise-free plan reports inf where a site looks).
    """
    if n_phase % 2:
        raise ValueError(f"n_phase: must be even, got {n_phase}")
    names = [s.name for s in plan.sites] or [plan.telescope or plan.spec.observer.kind]
    inv_var = np.zeros((len(names), n_phase))
    count = np.zeros((len(names), n_phase))
    for b in plan.blocks:
        k = np.floor((b.fold_phase % (2 * math.pi)) / (2 * math.pi) * n_phase).astype(int) % n_phase
        s = getattr(b, "site", 0)
        np.add.at(count[s], k, 1.0)
        if b.noise_sigma > 0:
            np.add.at(inv_var[s], k, 1.0 / b.noise_sigma ** 2)
    noisy = plan.noise_convention != "none" and inv_var.any()
    if noisy:
        if peak is None:
            peak = plan.peak_power if getattr(plan, "peak_power", None) else _peak(plan)
        snr = peak * np.sqrt(inv_var)
    else:
        snr = np.where(count > 0, np.inf, 0.0)
    lon = phase_bin_longitudes(n_phase)
    out = np.zeros_like(snr)
    out[:, lon] = snr
    edges = -180.0 + 360.0 * np.arange(n_phase + 1) / n_phase
    return Coverage(names, edges, out, np.sqrt(np.sum(out ** 2, axis=0)), plan.fold_period_s)


def _peak(plan) -> float:
    from .reference import reference_peak

    plan.peak_power = reference_peak(plan)
    return plan.peak_power


def coverage_lines(cov: Coverage) -> list[str]:
    """What ``campaign plan`` prints about the longitudes: per site, combined, never seen."""
    def fmt_ranges(rs):
        return ", ".join(f"{a:+.0f}..{b:+.0f}" for a, b in rs) or "none"

    def fmt_snr(s):
        good = s[s > 0]
        if not good.size:
            return "no data"
        if np.isinf(good).all():
            return "noise-free"
        return f"SNR {good.min():.3g}..{good.max():.3g} (median {np.median(good):.3g})"

    lines = [f"longitudes covered at the rotation period {cov.period_s / 3600:.4g} h (sub-observer longitude, "
             f"{cov.bin_deg:g}-degree bins; SNR = brightest pixel co-added over the samples in a bin):"]
    for k, name in enumerate(cov.sites):
        lines.append(f"  {name}: {cov.fraction(k):.0%}, longitudes {fmt_ranges(cov.ranges(k))} deg, "
                     f"{fmt_snr(cov.snr[k])}")
    if len(cov.sites) > 1:
        lines.append(f"  combined: {cov.fraction():.0%}, {fmt_snr(cov.combined)}")
    unseen = cov.ranges(seen=False)
    lines.append(f"  never seen: {1 - cov.fraction():.0%} of longitudes" +
                 (f" ({fmt_ranges(unseen)} deg)" if unseen else ""))
    return lines


def unseen_attrs(cov: Coverage) -> dict:
    """Map-product attributes naming the longitudes never seen (fraction and ranges)."""
    rs = cov.ranges(seen=False)
    return {"unseen_longitude_fraction": 1.0 - cov.fraction(),
            "unseen_longitudes_deg": "; ".join(f"{a:g} to {b:g}" for a, b in rs) or "none",
            "longitude_bin_deg": cov.bin_deg}
