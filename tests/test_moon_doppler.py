"""Earth seen from the Moon: the simulated Doppler is the range rate astropy gives (issue 25 item 1).

Outside reference: transmitter positions from ``astropy.coordinates.EarthLocation`` (ITRS →
GCRS at each time), the Moon from ``get_body("moon", …)`` with the builtin ephemeris, both
as GCRS Cartesian vectors; the range rate ρ̇ = d|r_M − r_T|/dt by central differences, and
u = −ρ̇/c (approach positive). The project's side is the planner + block simulator of a
noise-free Moon campaign with two equatorial transmitters (a csv catalogue), one transmitter
per block simulation, and each row's power-weighted centroid in the observed frame.

Measured (49 full rows of the two transmitters, 3 days from 2027-01-15, 2-m/s channels):
before the frame's rotation entered the Doppler, slope 1.0382 and rows off by up to 4.82
channels (Earth's sidereal spin alone overstates the range rate by ≈ 1/(1 − P_sid/P_month));
after, slope 0.9998 and rows within 0.55 channel — the centroid of a tone that stays in one
channel is that channel's centre, so ±0.5 channel is the quantisation of this measurement.
"""
import math

import numpy as np
import pytest

C = 299_792_458.0
R_EARTH = 6_371_000.0
SITES = [(0.0, 0.0), (0.0, 137.0)]  # (lat, lon) deg: equatorial, far apart in longitude


def _spec(tmp_path, csv):
    from mission.campaign.spec import example_spec

    spec = example_spec("moon")
    d = spec.model_dump(mode="json")
    d["transmitters"] = {"catalog": "csv", "csv_path": str(csv)}
    d["noise"] = {"kind": "none"}
    d["observation"]["nights"] = 3
    return type(spec).model_validate(d)


def _centroids(tmp_path, site):
    """Noise-free observed-frame row centroids (u) of one transmitter, with their UTC MJDs."""
    from mission.campaign.blocks import block_payload
    from mission.campaign.planner import plan_campaign
    from workers.blocks import block_signal

    csv = tmp_path / f"site_{site[1]:g}.csv"
    csv.write_text(f"lat,lon,power\n{site[0]},{site[1]},1.0\n")
    plan = plan_campaign(_spec(tmp_path, csv))
    mjd, u, step = [], [], plan.rest.step
    for b in plan.blocks:
        p = block_payload(plan, b)
        sig = block_signal(p)[:b.n_time]
        f = b.freq_start + step * (np.arange(plan.n_chan) + 0.5)
        tot = sig.sum(axis=1)
        full = tot > 0.999 * tot.max()  # the transmitter is seen the whole bin (no partial entry/exit)
        mjd.append(b.mjd[full])
        u.append((sig[full] @ f) / tot[full])
    return np.concatenate(mjd), np.concatenate(u), step


def _astropy_range_rate_u(site, mjd, dt=5.0):
    """u = −ρ̇/c from astropy GCRS positions of the transmitter (a sphere of radius R) and the Moon."""
    import astropy.units as au
    from astropy.coordinates import EarthLocation, get_body, solar_system_ephemeris
    from astropy.time import Time

    from mission.campaign.ephemeris.offline import configure_offline

    configure_offline()
    lat, lon = np.radians(site[0]), np.radians(site[1])
    loc = EarthLocation.from_geocentric(R_EARTH * math.cos(lat) * math.cos(lon),
                                        R_EARTH * math.cos(lat) * math.sin(lon), R_EARTH * math.sin(lat), unit=au.m)

    def rng(t):
        with solar_system_ephemeris.set("builtin"):
            moon = get_body("moon", t).cartesian.xyz.to_value(au.m)
        tx = loc.get_gcrs(t).cartesian.xyz.to_value(au.m)
        return np.linalg.norm(moon - tx, axis=0)

    t = Time(mjd, format="mjd", scale="utc")
    rate = (rng(t + dt * au.s) - rng(t - dt * au.s)) / (2 * dt)
    return -rate / C


def test_moon_doppler_is_the_astropy_range_rate(tmp_path):
    """Slope 1 within 0.005 and every full row within one channel of astropy's range rate."""
    ref, sim, step = [], [], None
    for site in SITES:
        mjd, u, step = _centroids(tmp_path, site)
        assert mjd.size >= 20  # both limb crossings of each transmitter on each of 3 days
        sim.append(u)
        ref.append(_astropy_range_rate_u(site, mjd))
    sim, ref = np.concatenate(sim), np.concatenate(ref)
    assert np.ptp(ref) > 100 * step  # rising and setting rows, far apart in Doppler
    slope = np.polyfit(ref, sim, 1)[0]
    worst = float(np.max(np.abs(sim - ref)) / step)
    print(f"slope {slope:.4f}, worst row offset {worst:.2f} channels over {sim.size} rows")
    assert slope == pytest.approx(1.0, abs=0.005)
    assert worst < 1.0


def _frame_planet(frame_rate):
    from workers.geometry import Planet

    return Planet(6.371e6, 86164.0905, 0.45, -2.0, frame_rate)


def test_kernels_follow_the_simulator_in_a_rotating_frame():
    """response_kernel with ``Planet.frame_rate`` against the point-source simulator on a fine grid of
    a low-degree map (frame rate 5× the Moon's so the term is large): they agree to the grid's
    sampling error, which the fixed-frame kernel misses by ~50×."""
    from workers.emission import make_model
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.harmonics import lm_arrays, synthesize_map
    from workers.inversion import response_kernel
    from workers.spectrogram import synthesize

    lmax, model = 3, make_model("horizon", beam_width=math.radians(2.9), line_sigma=0.0)
    planet = _frame_planet(5 * 2.66e-6)
    b = planet.doppler_span
    freqs, times = FrequencyGrid(-1.1 * b, 2.2 * b / 60, 60), TimeGrid(0.0, 144.0, 40)
    l, m = lm_arrays(lmax)
    alm = np.zeros(l.size, complex)
    alm[0], alm[9 + 3 + 2], alm[9 + 3 - 2] = 1.0, 0.2, 0.2
    alm[l * l + l + 1], alm[l * l + l - 1] = 0.3 + 0.2j, -(0.3 - 0.2j)
    n_lat, n_lon = 360, 720
    lat = np.arcsin(np.linspace(-1, 1, n_lat + 1)[:-1] + 1 / n_lat)  # equal-area rings
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    LAT, LON = np.meshgrid(lat, lon, indexing="ij")
    power = synthesize_map(alm, lmax, lat, lon).real * 4 * np.pi / (n_lat * n_lon)
    sim = synthesize(LAT.ravel(), LON.ravel(), power.ravel(), model, planet, times, freqs)
    err = [np.linalg.norm(sim - response_kernel(lmax, p, model, freqs).predict(alm, times)) / np.linalg.norm(sim)
           for p in (planet, _frame_planet(0.0))]
    assert err[0] < 0.03 and err[1] > 20 * err[0]


def test_infer_kernel_family_matches_response_kernel_in_a_rotating_frame():
    """The evidence's KernelFamily at (b·G, δ) (workers.inference) equals response_kernel with the frame."""
    import dataclasses

    from workers.emission import make_model
    from workers.grids import FrequencyGrid
    from workers.harmonics import lm_arrays
    from workers.inference import KernelFamily
    from workers.inference.evidence import FRAME_PHASE_MARGIN
    from workers.inversion import response_kernel
    from workers.inversion.kernels import _kernel_pos, frame_doppler

    lmax, model = 8, make_model("horizon", beam_width=math.radians(2.9), line_sigma=0.0)
    planet = _frame_planet(2.66e-6)
    b = planet.doppler_span
    freqs = FrequencyGrid(-1.1 * b, 2.2 * b / 120, 120)
    _, m = lm_arrays(lmax)
    beta = math.atan2(math.sin(planet.azimuth), math.cos(planet.tilt) * math.cos(planet.azimuth))
    k = response_kernel(lmax, planet, model, freqs)
    KR, KI = _kernel_pos(dataclasses.replace(k, values=k.values * np.exp(1j * m * beta)[:, None]))
    gain, delta = frame_doppler(planet)
    assert gain == pytest.approx(0.966, abs=1e-3) and abs(delta) > 0.01  # a 3.4 % smaller Doppler, turned
    lat = math.asin(math.sin(planet.tilt) * math.cos(planet.azimuth))
    FR, FI = KernelFamily(lmax, lat, model, freqs, margin=FRAME_PHASE_MARGIN)(b * gain, delta)
    scale = np.abs(KR).max()
    assert np.abs(FR - KR).max() < 1e-5 * scale and np.abs(FI - KI).max() < 1e-5 * scale


def test_frame_rate_is_the_moon_direction_rate():
    """MoonView.frame_rate_rad_s against astropy: |r × ṙ|/|r|² of get_body("moon") in GCRS, ṙ by central
    differences (1e-4: astropy's apparent, light-time corrected position against the geometric one);
    the splined view equals the direct one."""
    import astropy.units as au
    from astropy.coordinates import get_body, solar_system_ephemeris
    from astropy.time import Time

    from mission.campaign.ephemeris import moon_view_interpolated, moon_view_of_earth

    t = Time("2027-01-15T00:00:00", scale="utc") + np.linspace(0, 20, 7) * au.day
    view = moon_view_of_earth(t)
    with solar_system_ephemeris.set("builtin"):
        r, rp, rm = (get_body("moon", t + d * au.s).cartesian.xyz.to_value(au.m).T for d in (0.0, 30.0, -30.0))
    w = np.linalg.norm(np.cross(r, (rp - rm) / 60.0), axis=1) / np.sum(r * r, axis=1)
    assert view.frame_rate_rad_s == pytest.approx(w, rel=1e-4)
    assert np.all((view.frame_rate_rad_s > 2.2e-6) & (view.frame_rate_rad_s < 3.2e-6))  # 2.39–3.08e-6 here
    assert moon_view_interpolated(t).frame_rate_rad_s == pytest.approx(view.frame_rate_rad_s, rel=1e-8)


def test_moon_store_from_before_the_frame_term_is_refused(tmp_path):
    """A Moon store without ``frame_rate`` holds blocks of the old (sidereal-spin-only) Doppler: resuming
    it would mix two models, so it is refused with the cause; a new one records ω_f in rad/s."""
    import xarray as xr

    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import example_spec
    from mission.campaign.store import StoreMismatch, check_owner, prepare_store, template_dataset
    from workers import campaign_store as cs

    plan = plan_campaign(example_spec("moon"))
    new = str(tmp_path / "new.zarr")
    prepare_store(plan, new)
    fr = xr.open_zarr(new, consolidated=False)["frame_rate"]
    assert fr.attrs["units"] == "rad/s" and 2.2e-6 < float(fr[0, 0]) < 3.2e-6
    old = str(tmp_path / "old.zarr")
    cs.create_template(old, template_dataset(plan).drop_vars("frame_rate"), plan.n_time, plan.n_chan)
    with pytest.raises(StoreMismatch, match="frame's rotation"):
        check_owner(plan, old)
