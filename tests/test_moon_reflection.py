"""Earth's leakage reflected by the Moon into a ground telescope (issue 31), against truth from outside our code.

(a) the two-leg range rate: astropy positions (``get_body_barycentric`` of the Moon and Earth
    with the builtin ephemeris, ``EarthLocation.get_gcrs`` of the transmitter and the telescope)
    at t ± dt, distances differenced in this file; the simulated rows' centroids follow it;
(b) the lunar Doppler spread: a brute-force sum over a grid of lunar surface points fixed in
    the Moon's body frame, turned by the IAU rotation model typed here (Archinal et al. 2011,
    Table 2), each point's bistatic range differenced in time;
(c) the link budget: the bistatic radar equation typed here.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

C = 299_792_458.0
K_B = 1.380649e-23
R_EARTH = 6_371_000.0
R_MOON = 1_737_400.0
SITES = [(0.0, 20.0), (0.0, -160.0)]  # (lat, lon) deg: on the limb seen from the Moon while it is up at FAST


def _spec(csv=None, **obs):
    from mission.campaign.spec import example_spec

    d = example_spec("moon_reflection").model_dump(mode="json")
    if csv is not None:
        d["transmitters"] = {"catalog": "csv", "csv_path": str(csv)}
        d["noise"] = {"kind": "none"}
    d["observation"].update(obs)
    from mission.campaign.spec import CampaignSpec

    return CampaignSpec.model_validate(d)


def _moon_gcrs(t):
    import astropy.units as u
    from astropy.coordinates import get_body_barycentric, solar_system_ephemeris

    with solar_system_ephemeris.set("builtin"):
        return (get_body_barycentric("moon", t) - get_body_barycentric("earth", t)).xyz.to_value(u.m).T


def _two_leg_u(site, telescope, mjd, dt=5.0):
    """u = −(ρ̇₁ + ρ̇₂)/c at the reflection time t − 1.28 s: transmitter (sphere of radius R⊕) → Moon → telescope."""
    import astropy.units as u
    from astropy.coordinates import EarthLocation
    from astropy.time import Time

    lat, lon = np.radians(site[0]), np.radians(site[1])
    tx = EarthLocation.from_geocentric(R_EARTH * math.cos(lat) * math.cos(lon), R_EARTH * math.cos(lat) * math.sin(lon),
                                       R_EARTH * math.sin(lat), unit=u.m)

    def legs(t):
        m = _moon_gcrs(t)
        a = tx.get_gcrs(t).cartesian.xyz.to_value(u.m).T
        b = telescope.location.get_gcrs(t).cartesian.xyz.to_value(u.m).T
        return np.linalg.norm(m - a, axis=1) + np.linalg.norm(m - b, axis=1)

    t = Time(mjd, format="mjd", scale="utc") - 1.28 * u.s
    return -(legs(t + dt * u.s) - legs(t - dt * u.s)) / (2 * dt) / C


def _row_centroids(plan, power_rows, freq_rows, n_times):
    mjd, u = [], []
    for b, sig, f, n in zip(plan.blocks, power_rows, freq_rows, n_times):
        sig = np.nan_to_num(np.asarray(sig[:n], float))
        tot = sig.sum(axis=1)
        if tot.max() <= 0:
            continue
        full = tot > 0.999 * tot.max()  # the transmitter in the beam the whole bin
        mjd.append(b.mjd[:n][full])
        u.append((sig[full] @ f) / tot[full])
    return np.concatenate(mjd), np.concatenate(u)


@pytest.mark.slow
def test_two_leg_doppler_is_the_astropy_range_rate(tmp_path):
    """Simulated rows (the block task's own kernel) of a single equatorial transmitter at a time: slope 1
    within 0.005 against astropy's two-leg range rate, every full row within one channel."""
    from mission.campaign.blocks import block_payload
    from mission.campaign.planner import plan_campaign
    from workers.blocks import block_signal

    sim, ref, step = [], [], None
    for site in SITES:
        csv = tmp_path / f"tx{site[1]:g}.csv"
        csv.write_text(f"lat,lon,power\n{site[0]},{site[1]},1.0\n")
        plan = plan_campaign(_spec(csv, nights=3))
        step = plan.rest.step
        rows = [block_signal(block_payload(plan, b)) for b in plan.blocks]
        freqs = [b.freq_start + step * (np.arange(plan.n_chan) + 0.5) for b in plan.blocks]
        mjd, u = _row_centroids(plan, rows, freqs, [b.n_time for b in plan.blocks])
        sim.append(u)
        ref.append(_two_leg_u(site, plan.spec.observer.resolved_telescope(), mjd))
    sim, ref = np.concatenate(sim), np.concatenate(ref)
    assert sim.size >= 8 and np.ptp(ref) > 100 * step
    slope = np.polyfit(ref, sim, 1)[0]
    worst = float(np.max(np.abs(sim - ref)) / step)
    print(f"slope {slope:.5f}, worst row {worst:.2f} channels over {sim.size} rows")
    assert slope == pytest.approx(1.0, abs=0.005)
    assert worst < 1.0


def _moon_body_to_icrf(t):
    """IAU WGCCRE 2009 (Archinal et al. 2011, Celest. Mech. 109, 101, Table 2) Moon orientation, typed here:
    pole (α₀, δ₀) and prime meridian W; returns the body → ICRF matrices (N, 3, 3) built from the pole, the
    node Q = ẑ × pole and W measured from Q."""
    tdb = t.tdb
    d = (tdb.jd1 - 2451545.0) + tdb.jd2
    T = d / 36525.0
    rad = np.radians
    E1, E2, E3, E4 = rad(125.045 - 0.0529921 * d), rad(250.089 - 0.1059842 * d), rad(260.008 + 13.0120009 * d), \
        rad(176.625 + 13.3407154 * d)
    E5, E6, E7, E8 = rad(357.529 + 0.9856003 * d), rad(311.589 + 26.4057084 * d), rad(134.963 + 13.0649930 * d), \
        rad(276.617 + 0.3287146 * d)
    E9, E10, E11, E12 = rad(34.226 + 1.7484877 * d), rad(15.134 - 0.1589763 * d), rad(119.743 + 0.0036096 * d), \
        rad(239.961 + 0.1643573 * d)
    E13 = rad(25.053 + 12.9590088 * d)
    s, c = np.sin, np.cos
    a0 = rad(269.9949 + 0.0031 * T - 3.8787 * s(E1) - 0.1204 * s(E2) + 0.0700 * s(E3) - 0.0172 * s(E4)
             + 0.0072 * s(E6) - 0.0052 * s(E10) + 0.0043 * s(E13))
    d0 = rad(66.5392 + 0.0130 * T + 1.5419 * c(E1) + 0.0239 * c(E2) - 0.0278 * c(E3) + 0.0068 * c(E4)
             - 0.0029 * c(E6) + 0.0009 * c(E7) + 0.0008 * c(E10) - 0.0009 * c(E13))
    W = rad(38.3213 + 13.17635815 * d - 1.4e-12 * d * d + 3.5610 * s(E1) + 0.1208 * s(E2) - 0.0642 * s(E3)
            + 0.0158 * s(E4) + 0.0252 * s(E5) - 0.0066 * s(E6) - 0.0047 * s(E7) - 0.0046 * s(E8) + 0.0028 * s(E9)
            + 0.0052 * s(E10) + 0.0040 * s(E11) + 0.0019 * s(E12) - 0.0044 * s(E13))
    pole = np.stack([c(d0) * c(a0), c(d0) * s(a0), s(d0)], -1)
    q = np.stack([-s(a0), c(a0), np.zeros_like(a0)], -1)  # ascending node of the lunar equator on the ICRF equator
    qp = np.cross(pole, q)
    x = c(W)[:, None] * q + s(W)[:, None] * qp  # the prime meridian on the lunar equator
    y = np.cross(pole, x)
    return np.stack([x, y, pole], -1)  # columns: body axes in ICRF


def _brute_force_spread_ms(telescope, t, n_lat=90, n_lon=180, dt=10.0):
    """RMS (m/s) over the lunar disk of each surface point's two-leg range rate (Earth's centre → point →
    telescope), each point weighted by its projected area toward Earth (cos i, facing Earth only)."""
    import astropy.units as u

    mu = np.linspace(-1, 1, n_lat + 1)
    lat = np.arcsin(0.5 * (mu[1:] + mu[:-1]))  # equal-area rings
    lon = (np.arange(n_lon) + 0.5) * 2 * np.pi / n_lon
    LAT, LON = np.meshgrid(lat, lon, indexing="ij")
    n_body = np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], -1).reshape(-1, 3)
    out = []
    for tt in t:
        ranges, normal = [], None
        for off in (-dt, dt):
            ti = (tt + off * u.s).reshape((1,))
            m = _moon_gcrs(ti)[0]
            rot = _moon_body_to_icrf(ti)[0]
            nw = n_body @ rot.T
            p = m + R_MOON * nw
            rx = telescope.location.get_gcrs(ti).cartesian.xyz.to_value(u.m)[:, 0]
            ranges.append(np.linalg.norm(p, axis=1) + np.linalg.norm(p - rx, axis=1))
            normal = nw
            e = -m / np.linalg.norm(m)
        rate = (ranges[1] - ranges[0]) / (2 * dt)
        w = np.clip(normal @ e, 0, None)
        mean = np.sum(w * rate) / w.sum()
        out.append(math.sqrt(np.sum(w * (rate - mean) ** 2) / w.sum()))
    return np.array(out)


@pytest.mark.parametrize("start", ["2027-01-20T00:00:00", "2027-01-24T00:00:00"])
def test_lunar_spread_matches_a_brute_force_sum_over_the_disk(start):
    """Per block (first and last sample and the block mean), the plan's RMS spread 2σ/c·c/2 against the
    brute-force disk sum within 10 %; it changes through the block and through the month."""
    from astropy.time import Time

    from mission.campaign.planner import plan_campaign

    plan = plan_campaign(_spec(start=start, nights=1))
    tel = plan.spec.observer.resolved_telescope()
    b = plan.blocks[0]
    idx = np.array([0, b.n_time // 2, b.n_time - 1])
    ours = 0.5 * b.spread[idx] * C  # half-width → RMS, m/s
    truth = _brute_force_spread_ms(tel, Time(b.mjd[idx], format="mjd", scale="utc"))
    print(start, "ours", ours, "brute force", truth)
    assert ours == pytest.approx(truth, rel=0.10)
    assert np.ptp(0.5 * b.spread * C) > 0.05 * np.mean(truth)  # not a constant


def test_link_budget_is_the_bistatic_radar_equation():
    """Each block's σ is the radar equation's: F = EIRP/(4π d1²)·σ_M/(4π d2²), σ_M = 0.07 πR², noise of the
    SEFD plus the Moon (225 K, Rayleigh–Jeans, capped at 2kT/A_eff of the beam) over sqrt(Δν Δt)."""
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import NoiseSpec
    from mission.catalogs import get_aperture
    from workers.moon_bounce import bounce_flux

    spec = _spec().model_copy(update={"noise": NoiseSpec(kind="link_budget", eirp_per_person=0.01)})
    plan = plan_campaign(spec)
    sigma_moon = 0.07 * math.pi * R_MOON**2
    lam = C / plan.f0_hz
    area = get_aperture("FAST")
    assert area == pytest.approx(44200)
    dnu, dt = plan.rest.step * plan.f0_hz, plan.time_step
    for b in plan.blocks:
        d1, d2 = np.mean(b.distance_m), np.mean(b.d2_m)
        s_moon = 2 * K_B * 225.0 * math.pi * (R_MOON / d2) ** 2 / lam**2 / 1e-26
        sefd = 1.95 + min(s_moon, 2 * K_B * 225.0 / area / 1e-26)
        flux_per_unit = 0.01 * sigma_moon / ((4 * math.pi) ** 2 * d1**2 * d2**2)  # W m⁻² per person
        noise = sefd * 1e-26 * dnu / math.sqrt(dnu * dt)
        assert b.noise_sigma == pytest.approx(noise / flux_per_unit, rel=1e-9)
    assert bounce_flux(1e6, 3.8e8, 3.7e8) == pytest.approx(1e6 * sigma_moon / ((4 * math.pi) ** 2 * 3.8e8**2 * 3.7e8**2))
    lines = "\n".join(__import__("mission.campaign.planner", fromlist=["describe"]).describe(plan))
    assert "expected peak SNR" in lines and "lunar spread rms" in lines


def test_moon_windows_are_when_the_moon_is_above_the_limit():
    """Every block sample has the Moon above FAST's 50° limit by astropy's AltAz (no refraction), and
    the minutes just outside each window are below it."""
    import astropy.units as u
    from astropy.coordinates import AltAz, get_body, solar_system_ephemeris
    from astropy.time import Time

    from mission.campaign.planner import plan_campaign

    plan = plan_campaign(_spec(nights=2))
    tel = plan.spec.observer.resolved_telescope()
    for b in plan.blocks:
        t = Time(b.mjd, format="mjd", scale="utc")
        with solar_system_ephemeris.set("builtin"):
            alt = get_body("moon", t, tel.location).transform_to(AltAz(obstime=t, location=tel.location,
                                                                      pressure=0 * u.hPa)).alt.deg
            edge = Time([b.start_mjd - 3 / 1440, b.mjd[-1] + 4 / 1440], format="mjd", scale="utc")
            alt_out = get_body("moon", edge, tel.location).transform_to(
                AltAz(obstime=edge, location=tel.location, pressure=0 * u.hPa)).alt.deg
        assert np.all(alt > 49.9) and np.all(alt_out < 50.1), (alt.min(), alt_out)


def test_bad_moon_reflection_specs_are_one_line_errors():
    from mission.campaign.spec import SpecError, parse_spec

    with pytest.raises(SpecError, match="observer: .*needs 'telescope'"):
        parse_spec({"observer": {"kind": "moon_reflection"}})
    with pytest.raises(SpecError, match="leave 'target.name' empty"):
        parse_spec({"observer": {"kind": "moon_reflection", "telescope": "GBT"}, "target": {"name": "Proxima Cen b"}})
    with pytest.raises(SpecError, match="observation.f0: 0.1 GHz is outside every receiver band of LOFAR"):
        parse_spec({"observer": {"kind": "moon_reflection", "telescope": "LOFAR"}, "observation": {"f0": "100 MHz"}})


def test_new_telescopes_have_fm_bands_and_sources():
    from mission.catalogs import get_telescope
    from mission.catalogs.bands import FM_BAND_GHZ

    mwa = get_telescope("Murchison Widefield Array")
    assert mwa.band_at(0.1).name == "FM" and mwa.band_at(FM_BAND_GHZ[0]).name == "FM"
    lofar = get_telescope("LOFAR")
    assert lofar.band_at(0.15).name == "HBA"
    for t in (mwa, lofar):
        for key in ("sefd_jy", "bands", "lat_deg", "lon_deg", "height_m", "min_elevation_deg"):
            assert t.sources[key].strip(), (t.name, key)


@pytest.mark.slow
def test_service_validates_a_moon_reflection_spec(tmp_path):
    """POST /campaigns/validate takes the kind (the route the dashboard's "Validate only" uses)."""
    from fastapi.testclient import TestClient

    from mission.service.app import create_app
    from mission.service.jobs import JobStore
    from mission.service.settings import Settings

    app = create_app(Settings(data=tmp_path / "data"))
    app.state.store = JobStore(tmp_path / "data" / "jobs.sqlite")
    c = TestClient(app, base_url="http://127.0.0.1:8000")
    r = c.post("/campaigns/validate", json=_spec().model_dump(mode="json"))
    assert r.status_code == 200, r.text
    r = c.post("/campaigns/validate", json={"observer": {"kind": "moon_reflection"}})
    assert r.status_code == 422 and "needs 'telescope'" in r.text


@pytest.mark.slow
def test_campaign_run_cli_rows_follow_the_two_leg_range_rate(tmp_path):
    """``technomap campaign run`` on a moon_reflection spec with two equatorial transmitters on opposite limbs
    at different times (20° E and 160° E); each stored observed-frame row (``power`` and ``frequency`` of the
    store) with one transmitter fully in its beam follows astropy's two-leg range rate of the transmitter that
    has the Moon on its horizon (astropy vectors), slope 1 ± 0.005, every row within one channel."""
    import astropy.units as u
    import xarray as xr
    import yaml
    from astropy.coordinates import EarthLocation
    from astropy.time import Time
    from click.testing import CliRunner

    from mission.campaign.planner import plan_campaign
    from mission.cli import main

    sites = [(0.0, 20.0), (0.0, 160.0)]
    csv = tmp_path / "tx.csv"
    csv.write_text("lat,lon,power\n" + "".join(f"{a},{b},1.0\n" for a, b in sites))
    spec = _spec(csv, nights=3)
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec.model_dump(mode="json")))
    store = tmp_path / "mr.zarr"
    r = CliRunner().invoke(main, ["campaign", "run", str(path), "--out", str(store), "--workers", "1", "--no-plots"])
    assert r.exit_code == 0, r.output
    ds = xr.open_zarr(store, consolidated=False)
    plan = plan_campaign(spec)
    n = [int(np.sum(np.isfinite(ds["time"].values[i]))) for i in range(ds.sizes["block"])]
    mjd, got = _row_centroids(plan, ds["power"].values, ds["frequency"].values, n)
    t = Time(mjd, format="mjd", scale="utc")
    m = _moon_gcrs(t)
    horizon = []
    for lat, lon in sites:  # sin(elevation) of the Moon at each transmitter (a sphere of radius R⊕)
        la, lo = math.radians(lat), math.radians(lon)
        loc = EarthLocation.from_geocentric(R_EARTH * math.cos(la) * math.cos(lo), R_EARTH * math.cos(la) * math.sin(lo),
                                            R_EARTH * math.sin(la), unit=u.m)
        x = loc.get_gcrs(t).cartesian.xyz.to_value(u.m).T
        horizon.append(np.abs(np.sum((m - x) * x, 1) / np.linalg.norm(m - x, axis=1) / np.linalg.norm(x, axis=1)))
    which = np.argmin(np.stack(horizon), axis=0)
    tel = plan.spec.observer.resolved_telescope()
    ref = np.where(which == 0, _two_leg_u(sites[0], tel, mjd), _two_leg_u(sites[1], tel, mjd))
    slope = np.polyfit(ref, got, 1)[0]
    worst = float(np.max(np.abs(got - ref)) / plan.rest.step)
    print(f"stored rows: slope {slope:.5f}, worst {worst:.2f} channels over {got.size} rows, both limbs: "
          f"{np.bincount(which, minlength=2)}")
    assert np.all(np.bincount(which, minlength=2) >= 3) and np.ptp(ref) > 100 * plan.rest.step
    assert slope == pytest.approx(1.0, abs=0.005)
    assert worst < 1.0
    assert ds["v_receiver"].attrs["units"] == "m/s" and ds["lunar_spread"].attrs["units"] == "1"


@pytest.mark.slow
def test_service_runner_maps_the_moon_bounce(tmp_path):
    """The runner the service's queue calls (``run_campaign``) on the example spec writes a map."""
    import xarray as xr
    from distributed import Client, LocalCluster

    from mission.campaign.pipeline import run_campaign
    from mission.campaign.planner import plan_campaign

    plan = plan_campaign(_spec())
    store = str(tmp_path / "mr.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_campaign(plan, store, client, plots=False)
    ds = xr.open_zarr(store, group="map", consolidated=False)
    assert -1.0 <= ds.attrs["truth_full_map_correlation"] <= 1.0
    assert xr.open_zarr(store, consolidated=False)["lunar_spread"].max() > 0


@pytest.mark.slow
def test_budget_moon_bounce_is_the_radar_equation():
    """``technomap budget --moon-bounce --format json``: the SNR of a million people in one pixel equals the
    bistatic radar equation typed here, with the distances and the SEFD (plus the Moon) it reports."""
    import json

    from click.testing import CliRunner

    from mission.cli import main

    r = CliRunner().invoke(main, ["budget", "--moon-bounce", "--eirp-per-person", "1uW", "--telescope", "MWA",
                                  "--f0", "98MHz", "--dt", "144s", "--channel-width", "1Hz", "--format", "json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    res, d1, d2 = out["result"], out["result"]["d1_m"], out["result"]["d2_m"]
    assert out["inputs"]["band"] == "FM" and out["inputs"]["sefd_jy"] == 1050
    lam = C / 98e6
    s_moon = 2 * K_B * 225.0 * math.pi * (R_MOON / d2) ** 2 / lam**2 / 1e-26
    assert res["sefd_with_moon_jy"] == pytest.approx(1050 + min(s_moon, 2 * K_B * 225.0 / 2752 / 1e-26), rel=1e-9)
    flux = 1e6 * 1e-6 * 0.07 * math.pi * R_MOON**2 / ((4 * math.pi) ** 2 * d1**2 * d2**2)
    noise = res["sefd_with_moon_jy"] * 1e-26 * 1.0 / math.sqrt(1.0 * 144.0)
    assert res["snr_per_million_people_in_a_pixel"] == pytest.approx(flux / noise, rel=1e-6)
    assert 3.5e8 < d1 < 4.1e8 and 3.5e8 < d2 < 4.1e8
    r = CliRunner().invoke(main, ["budget", "--moon-bounce", "--telescope", "MWA", "--f0", "98MHz"])
    assert r.exit_code != 0 and "needs --eirp-per-person" in r.output


def test_spread_kernel_is_the_semicircle():
    """Closed form: a uniformly bright disk with a linear velocity gradient gives the semicircle
    w(x) ∝ sqrt(1 − x²/a²), variance a²/4; the kernel's moments on a fine lattice match, the
    convolution keeps a line's power and centroid, and a zero width is the identity."""
    from workers.moon_bounce import apply_spread, spread_kernel

    a, step = 7.3, 0.05
    w = spread_kernel(a, step)
    x = (np.arange(w.size) - w.size // 2) * step
    assert w.sum() == pytest.approx(1.0) and np.sum(w * x) == pytest.approx(0.0, abs=1e-12)
    assert np.sum(w * x * x) == pytest.approx(a * a / 4, rel=1e-3)
    grid = np.linspace(-a, a, 200001)
    assert np.sum(w * x**4) == pytest.approx(np.trapezoid(grid**4 * np.sqrt(1 - (grid / a) ** 2), grid)
                                             / (np.pi * a / 2), rel=1e-3)  # the shape, not only σ
    row = np.zeros((1, 1001))
    row[0, 500] = 3.0
    out = apply_spread(row, [a * step], step * step)[0]
    assert out.sum() == pytest.approx(3.0) and np.sum(out * np.arange(1001)) / 3.0 == pytest.approx(500.0)
    assert np.array_equal(apply_spread(row, [0.0], 1.0), row)
