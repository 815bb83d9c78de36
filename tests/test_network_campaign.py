"""Ground networks (issue 28): several sites in one campaign, each with its own windows, band,
SEFD, elevation limit and operating hours; and the planet longitudes each site covers.

Outside truths: the windows are root-found here on astropy's own AltAz altitude
(``astropy.coordinates`` directly: an EarthLocation per site, the target's SkyCoord moved by
its proper motion, ``brentq`` on the elevation-limit crossings); the longitudes are counted
here from those windows with the rotation phase written out (ψ = Ω t + ψ0, sub-observer
longitude −ψ); the map is scored against the catalogue a_lm from ``scipy.special.sph_harm_y``
(tests/references.py).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mission.campaign.spec import SpecError, dump_spec, example_spec, parse_spec

SITES = ("SKA1-Mid", "Parkes", "IAR 30m")  # 21° E, 148° E, 58° W: all see Proxima (dec −62.7°)
#: Parkes observes only 18:00-06:00 local time (UTC+10) here: its windows are cut to those hours
PARKES_HOURS = {"utc_offset": "10 h", "windows": ["18:00-06:00"]}


def network_dict(sites=SITES, noise=None, **observer) -> dict:
    """The ground example (SKA1-Mid, Proxima Cen b, 2 nights) with ``observer.network`` instead."""
    d = json.loads(dump_spec(example_spec("ground"), "json"))
    d["observer"] = {"kind": "ground", "network": [s if isinstance(s, dict) else {"telescope": s} for s in sites],
                     **observer}
    if noise is not None:
        d["noise"] = noise
    return d


@pytest.fixture(scope="module")
def network_plan():
    from mission.campaign.planner import plan_campaign

    sites = [{"telescope": "SKA1-Mid"}, {"telescope": "Parkes", **PARKES_HOURS}, {"telescope": "IAR 30m"}]
    return plan_campaign(parse_spec(network_dict(sites, noise={"kind": "snr", "snr": 10.0})))


def _astropy_windows(name: str, start: str, span_s: float) -> list[tuple[float, float]]:
    """Intervals [s since start] with Proxima above the site's elevation limit, from astropy AltAz
    (geometric, parallax and proper motion included; astropy's ERFA interpolator at 300 s, 3e-8″
    from the exact transform): each crossing is bracketed on a 600-s grid (no window here is shorter),
    narrowed on a 5-s and then a 0.05-s grid, and interpolated linearly between the two samples that
    straddle the limit (the altitude's curvature over 0.05 s is < 1e-9 deg)."""
    import astropy.units as u
    from astropy.coordinates import AltAz, EarthLocation, SkyCoord
    from astropy.coordinates.erfa_astrom import ErfaAstromInterpolator, erfa_astrom
    from astropy.time import Time

    from mission.campaign.ephemeris import configure_offline
    from mission.catalogs import get_target, get_telescope

    configure_offline()  # no IERS download in a test
    tel, tgt = get_telescope(name), get_target("Proxima Cen b")
    site = EarthLocation.from_geodetic(lon=tel.lon, lat=tel.lat, height=tel.height)
    star = SkyCoord(ra=tgt.ra, dec=tgt.dec, distance=tgt.distance, pm_ra_cosdec=tgt.pmra, pm_dec=tgt.pmdec,
                    radial_velocity=tgt.rv, obstime=Time("J2000.0", scale="tt"), frame="icrs")
    t0, limit = Time(start, scale="utc"), tel.min_elevation.to_value("deg")

    def margin(x):
        t = t0 + np.asarray(x, float).ravel() * u.s
        moved = star.apply_space_motion(new_obstime=t)
        with erfa_astrom.set(ErfaAstromInterpolator(300 * u.s)):
            alt = moved.transform_to(AltAz(obstime=t, location=site)).alt.to_value("deg")
        return alt.reshape(np.shape(x)) - limit

    def bracket(grid, f):  # the left sample of the first sign change in each row
        return np.array([row[int(np.flatnonzero(np.sign(r[:-1]) != np.sign(r[1:]))[0])] for row, r in zip(grid, f)])

    x = np.arange(0.0, span_s + 1.0, 600.0)
    m = margin(x)
    lo = x[np.flatnonzero(np.sign(m[:-1]) != np.sign(m[1:]))]
    for width, step in ((600.0, 5.0), (5.0, 0.05)):
        grid = lo[:, None] + np.arange(0.0, width + step / 2, step)[None, :]
        f = margin(grid)
        lo = bracket(grid, f)
    grid = lo[:, None] + np.array([0.0, 0.05])[None, :]
    f = margin(grid)
    edges = list(grid[:, 0] + f[:, 0] / (f[:, 0] - f[:, 1]) * 0.05)
    bounds = ([0.0] if m[0] > 0 else []) + [float(e) for e in edges] + ([span_s] if m[-1] > 0 else [])
    return list(zip(bounds[::2], bounds[1::2]))


def _local_hours(a_h, b_h, utc_offset_h, start_utc_h, span_s):
    """Local operating hours [a, b) (b > a; past 24 = after midnight) as UTC seconds since the start."""
    out = []
    for day in range(-1, int(span_s // 86400) + 2):
        lo = (day * 24 + a_h - utc_offset_h - start_utc_h) * 3600.0
        hi = (day * 24 + b_h - utc_offset_h - start_utc_h) * 3600.0
        lo, hi = max(lo, 0.0), min(hi, span_s)
        if hi > lo:
            out.append((lo, hi))
    return out


def _intersect(a, b):
    return sorted((max(p, r), min(q, s)) for p, q in a for r, s in b if min(q, s) > max(p, r))


@pytest.fixture(scope="module")
def astropy_windows(network_plan):
    span = network_plan.spec.observation.nights * 86400.0
    start = network_plan.spec.observation.start
    out = {name: _astropy_windows(name, start, span) for name in SITES}
    out["Parkes"] = _intersect(out["Parkes"], _local_hours(18.0, 30.0, 10.0, 0.0, span))  # start is 00:00 UTC
    return out


def test_three_site_windows_match_astropy_altaz(network_plan, astropy_windows):
    """Done-when 1: every site's windows are astropy's, edge by edge, within 1 s (Parkes' cut to
    its local operating hours, 18:00-06:00 at UTC+10)."""
    assert [s.name for s in network_plan.sites] == list(SITES)
    for k, name in enumerate(SITES):
        got = [(a, b) for s, a, b in network_plan.windows if s == k]
        want = astropy_windows[name]
        assert len(got) == len(want) and want, (name, got, want)
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1.0, err_msg=name)
    # overlapping windows of different sites are separate blocks, each at its own site
    assert sorted({b.site for b in network_plan.blocks}) == [0, 1, 2]
    for b in network_plan.blocks:
        s, a, e = next(w for w in network_plan.windows if w[0] == b.site and w[1] <= b.t0 + 1e-6 <= w[2])
        assert b.t0 + b.n_time * network_plan.time_step <= e + 1e-6


def test_combined_longitude_coverage_from_astropy_windows(network_plan, astropy_windows):
    """The coverage arithmetic against a count made here: each site's samples (bin centres every
    time step inside its astropy windows) at sub-observer longitude −(Ω t + ψ0), 5-degree bins.
    One site covers about 68 %, the three together >= 95 %."""
    from mission.campaign.network import longitude_coverage

    plan, n = network_plan, 72
    omega = 2 * math.pi / plan.planet.period
    psi0 = math.radians(plan.spec.target.planet.phase_at_start)
    seen = {}
    for k, name in enumerate(SITES):
        counts = np.zeros(n)
        for a, b in astropy_windows[name]:
            t = a + plan.time_step * (np.arange(int(np.floor((b - a) / plan.time_step + 1e-9))) + 0.5)
            lon = np.degrees(-(omega * t + psi0))
            np.add.at(counts, (np.floor((lon + 180.0) % 360.0 / 5.0)).astype(int) % n, 1)
        seen[name] = counts
    cov = longitude_coverage(plan, n)
    for k, name in enumerate(SITES):
        # light-time and TDB move a sample by < 20 s (0.08 deg): only a bin at a window's edge can differ
        assert abs(np.count_nonzero(cov.snr[k]) - np.count_nonzero(seen[name])) <= 2, name
        # snr kind: every block has SNR 10, so a bin's co-added SNR is 10 sqrt(samples in it)
        # (a sample within 0.08 deg of a bin edge may fall on either side: one per night and edge)
        inner = (seen[name] > 2) & (cov.snr[k] > 0)
        np.testing.assert_allclose((cov.snr[k][inner] / 10.0) ** 2, seen[name][inner], atol=2.01)
        assert np.sum((cov.snr[k] / 10.0) ** 2) == pytest.approx(seen[name].sum(), abs=len(astropy_windows[name]))
    one = np.count_nonzero(seen["SKA1-Mid"]) / n
    combined = np.count_nonzero(sum(seen.values())) / n
    assert 0.64 <= one <= 0.72 and cov.fraction(0) == pytest.approx(one, abs=2 / n)
    assert combined >= 0.95 and cov.fraction() >= 0.95
    assert cov.fraction() == pytest.approx(np.count_nonzero(plan.coverage(n)) / n)  # the printed phase coverage
    np.testing.assert_allclose(cov.combined ** 2, np.sum(cov.snr ** 2, axis=0))


def test_link_budget_weights_each_block_by_its_sites_sefd():
    """Radiometer equation: a block's per-pixel σ is proportional to its site's SEFD (1.7, 40 and
    1000 Jy from the catalogue here; a 'sefd' override replaces the band's), so the stack's
    inverse-variance weights 1/σ² follow each block's own site; the store records both."""
    from mission.campaign.planner import plan_campaign
    from mission.campaign.store import template_dataset

    plan = plan_campaign(parse_spec(network_dict([{"telescope": "SKA1-Mid"}, {"telescope": "Parkes"},
                                                  {"telescope": "IAR 30m", "sefd": "250 Jy"}])))
    sefd = {0: 1.7, 1: 40.0, 2: 250.0}
    ref = next(b for b in plan.blocks if b.site == 0).noise_sigma
    for b in plan.blocks:
        assert b.noise_sigma == pytest.approx(ref * sefd[b.site] / sefd[0], rel=1e-12)
    assert plan.sefd_jy is None and [s.band for s in plan.sites] == ["L", "L", "L"]
    ds = template_dataset(plan)
    assert ds["site"].attrs["units"] == "1" and ds["sefd"].attrs["units"] == "Jy"
    np.testing.assert_array_equal(ds["site"].values, [b.site for b in plan.blocks])
    np.testing.assert_allclose(ds["sefd"].values, [sefd[b.site] for b in plan.blocks])
    assert [s["name"] for s in json.loads(ds.attrs["sites"])] == list(SITES)


def test_one_telescope_is_a_network_of_one():
    """Backward compatible: ``telescope: X`` and ``network: [{telescope: X}]`` plan the same blocks."""
    from mission.campaign.planner import plan_campaign

    old = example_spec("ground")
    assert [s.telescope for s in old.observer.sites()] == ["SKA1-Mid"]
    a = plan_campaign(old)
    b = plan_campaign(parse_spec(network_dict(["SKA1-Mid"])))
    assert a.n_blocks == b.n_blocks and a.sefd_jy == b.sefd_jy == 1.7 and a.telescope == b.telescope
    for x, y in zip(a.blocks, b.blocks):
        for name in ("time_s", "beta", "psi", "fold_phase", "t_emit", "light_time_s"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)
        assert x.noise_sigma == y.noise_sigma and x.site == y.site == 0


@pytest.mark.parametrize("observer, line", [
    ({"telescope": "SKA1-Mid"}, "observer: give either 'telescope' (one site) or 'network' (several), not both"),
    ({"kind": "distant", "network": [{"telescope": "GBT"}]}, "observer.network: only a ground observer"),
])
def test_bad_networks_are_one_line_errors(observer, line):
    d = network_dict(**observer)
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert len(e.value.lines) == 1 and line in e.value.lines[0], e.value.lines


@pytest.mark.parametrize("site, where", [
    ({"telescope": "Nonesuch"}, "observer.network.1: unknown telescope 'Nonesuch'"),
    ({"telescope": "Parkes", "windows": ["25:00-06:00"]}, "observer.network.1.windows"),
    ({"telescope": "Parkes", "band": "S"}, "observer.network.1"),
    ({"telescope": "Parkes", "min_elevation": "95 deg"}, "observer.network.1.min_elevation"),
    ({"telescope": "Parkes", "utc_offset": "20 h"}, "observer.network.1.utc_offset"),
])
def test_bad_site_fields_name_their_path(site, where):
    with pytest.raises(SpecError) as e:
        parse_spec(network_dict(["SKA1-Mid", site]))
    assert len(e.value.lines) == 1 and e.value.lines[0].startswith(where), e.value.lines


def test_a_site_that_never_sees_the_target_is_named():
    from mission.campaign.planner import PlanError, plan_campaign

    with pytest.raises(PlanError, match="never rises above the minimum elevation 6 deg at GBT"):
        plan_campaign(parse_spec(network_dict(["SKA1-Mid", "GBT"])))


def test_iar_position_is_the_evn_planner_geocentric_one():
    """The added catalogue site: its geodetic lat/lon/height give back the EVN planner station
    catalogue's geocentric position (2765430.41, -4449689.81, -3625736.71) m within 5 m."""
    from astropy.coordinates import EarthLocation

    from mission.catalogs import get_telescope

    t = get_telescope("IAR 30m")
    xyz = EarthLocation.from_geodetic(lon=t.lon, lat=t.lat, height=t.height).to_geocentric()
    np.testing.assert_allclose([q.to_value("m") for q in xyz], [2765430.41, -4449689.81, -3625736.71], atol=5.0)


def test_plan_prints_and_plots_longitudes_per_site(tmp_path):
    from click.testing import CliRunner

    from mission.cli import main

    path = tmp_path / "spec.json"
    path.write_text(json.dumps(network_dict(noise={"kind": "snr", "snr": 10.0})))
    r = CliRunner().invoke(main, ["campaign", "plan", str(path), "--plot", str(tmp_path / "c.png")])
    assert r.exit_code == 0, r.output
    assert "longitudes covered at the rotation period 23.93 h" in r.output
    for name in SITES:
        assert f"  {name}: " in r.output and f"site {name}" in r.output
    assert "  combined: 100%" in r.output and "never seen: 0%" in r.output
    assert (tmp_path / "c.png").stat().st_size > 0
    r = CliRunner().invoke(main, ["campaign", "plan", str(path), "--format", "json"])
    doc = json.loads(r.output)
    assert [s["site"] for s in doc["longitude_coverage"]["sites"]] == list(SITES)
    assert doc["longitude_coverage"]["combined"]["fraction"] == 1.0 and doc["sites"][1]["sefd_jy"] == 40.0
    r = CliRunner().invoke(main, ["campaign", "plan", "ground"])
    assert "never seen: 32% of longitudes" in r.output, r.output


def test_service_validates_a_network_spec(tmp_path):
    """POST /campaigns/validate (the dashboard's "Validate only") takes a network; the schema too."""
    from fastapi.testclient import TestClient

    from mission.schemas import schemas
    from mission.service.app import create_app
    from mission.service.jobs import JobStore
    from mission.service.settings import Settings

    app = create_app(Settings(data=tmp_path / "data"))
    app.state.store = JobStore(tmp_path / "data" / "jobs.sqlite")
    c = TestClient(app, base_url="http://127.0.0.1:8000")
    r = c.post("/campaigns/validate", json=network_dict())
    assert r.status_code == 200, r.text
    assert [s["telescope"] for s in r.json()["spec"]["observer"]["network"]] == list(SITES)
    r = c.post("/campaigns/validate", json=network_dict(telescope="SKA1-Mid"))
    assert r.status_code == 422 and "not both" in r.text
    site = schemas()["campaign.schema.json"]["$defs"]["SiteSpec"]
    assert {"telescope", "sefd", "band", "min_elevation", "utc_offset", "windows"} == set(site["properties"])



def test_service_size_bound_counts_every_site():
    """The service's pre-planning bound (every night a full 24 h) holds for each site of a network."""
    from mission.service.security import estimate_size

    one = estimate_size(example_spec("ground"))
    three = estimate_size(parse_spec(network_dict()))
    assert three == (3 * one[0], 3 * one[1])


#: per-block brightest-pixel SNR of the end-to-end comparison (noise kind 'snr')
E2E_SNR = 10.0


@pytest.fixture(scope="module")
def dask_client():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as c:
        yield c


def _lm(lmax):
    return np.array([(l, m) for l in range(lmax + 1) for m in range(-l, l + 1)])


def _truth(spec, lmax):
    from references import catalogue_alm

    from workers.blocks import cached_catalog

    return catalogue_alm(cached_catalog(spec.transmitters.catalog_spec(), spec.transmitters.min_population), lmax)


def _run_map(sites, tmp_path, client):
    """Run the ground example on ``sites`` end to end at E2E_SNR; (full-map correlation with the
    sph_harm_y catalogue a_lm over every mode 1 <= l <= lmax, the same over the even l+m modes,
    the map product's attrs)."""
    import xarray as xr

    from references import correlation

    from mission.campaign.pipeline import run_campaign
    from mission.campaign.planner import plan_campaign

    spec = parse_spec(network_dict(sites, noise={"kind": "snr", "snr": E2E_SNR}))
    store = str(tmp_path / f"{len(sites)}.zarr")
    run_campaign(plan_campaign(spec), store, client, plots=False)
    ds = xr.open_zarr(store, group="map", consolidated=False).load()
    lm = _lm(int(ds.attrs["lmax"]))
    alm = np.array([ds.alm.sel(l=l, m=m).item() for l, m in lm])
    alm = np.where(np.isfinite(alm), alm, 0)
    truth = _truth(spec, int(ds.attrs["lmax"]))
    keep, even = lm[:, 0] >= 1, (lm[:, 0] >= 1) & ((lm[:, 0] + lm[:, 1]) % 2 == 0)
    # Parseval: Σ a t* over the modes l >= 1 is the integral of the product of the two mean-free maps
    return correlation(alm[keep], truth[keep]), correlation(alm[even], truth[even]), ds.attrs


@pytest.mark.slow
def test_full_map_of_the_ground_example_is_mirror_limited_not_coverage_limited(tmp_path, dask_client):
    """Done-when 2, measured (SNR 10 per block): the ground example's axis is perpendicular to the
    line of sight (tilt 0), so every odd l+m mode is invisible (the north-south mirror) whatever
    the coverage. Its full-map correlation is then capped at √(Σ_even |t|² / Σ |t|²) of the
    sph_harm_y truth (0.671 for l <= 8: the issue's 0.671 for one site is this cap, not the 68 %
    coverage). One site (68 %) and three (100 %) both sit at the cap (measured 0.655 and 0.663);
    the network raises the visible modes' correlation (0.976 -> 0.988) but cannot reach 0.9."""
    spec = example_spec("ground")
    lm, truth = _lm(spec.inversion.lmax), _truth(spec, spec.inversion.lmax)
    keep, even = lm[:, 0] >= 1, (lm[:, 0] >= 1) & ((lm[:, 0] + lm[:, 1]) % 2 == 0)
    cap = math.sqrt(np.sum(np.abs(truth[even]) ** 2) / np.sum(np.abs(truth[keep]) ** 2))
    assert 0.66 < cap < 0.68
    full1, even1, attrs1 = _run_map(["SKA1-Mid"], tmp_path, dask_client)
    full3, even3, attrs3 = _run_map(list(SITES), tmp_path, dask_client)
    for full, vis in ((full1, even1), (full3, even3)):
        assert cap - 0.03 < full <= cap + 1e-6 and full == pytest.approx(cap * vis, abs=0.01)
    assert even3 > even1 > 0.95
    assert attrs1["unseen_longitude_fraction"] == pytest.approx(0.32, abs=0.02)
    assert attrs3["unseen_longitude_fraction"] == 0.0 and attrs3["unseen_longitudes_deg"] == "none"
    for a, c in ((attrs1, full1), (attrs3, full3)):  # the product's own full-map score agrees
        assert a["truth_full_map_correlation"] == pytest.approx(c, abs=0.01)
    # an exported block names its own site's telescope (the filterbank header's telescope_id)
    from mission.campaign.export import campaign_span
    from mission.campaign.store import plan_from_store

    store = str(tmp_path / "3.zarr")
    plan = plan_from_store(store)
    assert [campaign_span(store, block=b.index).attrs["telescope"] for b in plan.blocks] == \
        [SITES[b.site] for b in plan.blocks]
