"""`technomap export` of a campaign store: one block or a time range, with the campaign's observation
(issue 27, item 5).

References outside our code: blimpy (the SETI reader) for every file read, blimpy's
observatory table for the telescope id, astropy for the target's elevation at the block start,
the pointing (AltAz) and the barycentric Doppler of the observed band, the spec itself for
f0, the channel width, the time step and the start, zarr directly for the stored spectra.
turboSETI (FindDoppler) for the search on the exported files.
"""
import json
import math
import shutil
from pathlib import Path

import astropy.units as u
import numpy as np
import pytest
import zarr
from astropy.coordinates import AltAz, EarthLocation
from astropy.time import Time
from click.testing import CliRunner

from conftest import build, outside, turboseti_hits, waterfall  # noqa: F401 - shared with test_cadence
from mission.catalogs import get_target, get_telescope
from mission.cli import main

C = 299792458.0
STEP_S, WIDTH_HZ, F0_HZ, START = 45.0, 10.0, 1.42e9, "2027-03-01T00:00:00"
LONS = np.arange(0, 360, 45)
LATS = np.array([10.0 * (-1) ** i for i in range(LONS.size)])


def ground_spec(csv):
    return {"schema_version": 1, "name": "parkes-proxima-export", "seed": 1,
            "target": {"name": "Proxima Cen b", "planet": {"tilt": "0 deg"}, "orbit": "none"},
            "transmitters": {"catalog": "csv", "csv_path": str(csv)},
            "emission": {"model": "horizon", "beam_width": "2.9 deg"},
            "observer": {"kind": "ground", "telescope": "Parkes"},
            "observation": {"start": START, "nights": 2, "time_step": f"{STEP_S} s", "channel_width": f"{WIDTH_HZ} Hz",
                            "channels": 512, "f0": "1.42 GHz"},
            "noise": {"kind": "snr", "snr": 15}, "inversion": {"lmax": 4}}


DISTANT = {"schema_version": 1, "name": "distant-export", "seed": 2,
           "target": {"planet": {"tilt": "20 deg"},
                      "orbit": {"period": "10 d", "k_planet": "1 km/s", "t_periastron": 61420.0}},
           "observer": {"kind": "distant", "sefd": "1.7 Jy"},
           "observation": {"start": "2027-01-15T00:00:00", "nights": 3, "block_duration": "4 h",
                           "time_step": "240 s", "channels": 48},
           "transmitters": {"min_population": 5000000}, "noise": {"kind": "snr", "snr": 10}}


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def ground(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    csv = d / "tx.csv"
    csv.write_text("lat,lon,power\n" + "".join(f"{a},{o},1\n" for a, o in zip(LATS, LONS)))
    return build(ground_spec(csv), d / "g.zarr")


@pytest.fixture(scope="module")
def distant(tmp_path_factory):
    return build(DISTANT, tmp_path_factory.mktemp("distant") / "d.zarr")


def parkes():
    site = get_telescope("Parkes")
    return site, EarthLocation.from_geodetic(site.lon, site.lat, site.height)


def proxima(mjd):
    """Proxima's ICRS position at ``mjd`` (its proper motion applied), from the target catalogue."""
    c = get_target("Proxima Cen b").skycoord
    return c.apply_space_motion(new_obstime=Time(mjd, format="mjd", scale="utc")) if c.pm_ra_cosdec is not None else c


def stored(store, block):
    g = zarr.open_group(str(store), mode="r")
    n = int(g["n_valid"][block])
    return np.asarray(g["power"][block, :n], float), float(g["noise_sigma"][block])


@pytest.mark.parametrize("suffix", [".h5", ".fil"])
def test_block_export_carries_the_campaigns_observation(ground, tmp_path, suffix):
    Observatory = outside("blimpy.ephemeris").Observatory
    out = tmp_path / f"b1{suffix}"
    r = run("export", ground, "--block", "1", "--out", out)
    assert r.exit_code == 0, r.output
    wf = waterfall(out)
    h = wf.header
    t = get_target("Proxima Cen b")
    assert Observatory(telescope_id=int(h["telescope_id"])).get_telescope_name() == "PARKES"
    assert h["source_name"] == "Proxima Cen b"
    assert float(h["src_raj"].to_value(u.hourangle)) == pytest.approx(t.ra.to_value(u.hourangle), abs=1e-6)
    assert float(h["src_dej"].to_value(u.deg)) == pytest.approx(t.dec.to_value(u.deg), abs=1e-5)
    assert float(h["tsamp"]) == STEP_S
    assert float(h["foff"]) * 1e6 == pytest.approx(-WIDTH_HZ, rel=1e-12)  # the spec's channel width, descending
    # tstart: the second night's window opens when Proxima rises through Parkes's 30.5 deg limit
    site, loc = parkes()
    tstart = float(h["tstart"])
    assert tstart > Time(START, scale="utc").mjd + 1.0
    aa = proxima(tstart).transform_to(AltAz(obstime=Time(tstart, format="mjd", scale="utc"), location=loc))
    assert aa.alt.to_value(u.deg) == pytest.approx(site.min_elevation.to_value(u.deg), abs=0.02)
    assert float(h["za_start"]) == pytest.approx(90 - aa.alt.to_value(u.deg), abs=1e-3)
    assert float(h["az_start"]) == pytest.approx(aa.az.to_value(u.deg), abs=1e-3)
    # the band: the observed (barycentric-Doppler-shifted) image of the rest band ±(n/2) channels, over the night
    power, sigma = stored(ground, 1)
    n_t, nchans = power.shape[0], int(h["nchans"])
    times = Time(tstart + STEP_S * (np.arange(n_t) + 0.5) / 86400, format="mjd", scale="utc")
    rvc = proxima(tstart).radial_velocity_correction(kind="barycentric", obstime=times, location=loc).to_value("m/s")
    rest_lo, rest_hi = F0_HZ - 256 * WIDTH_HZ, F0_HZ + 256 * WIDTH_HZ
    low_edge = float(h["fch1"]) * 1e6 - (nchans - 0.5) * WIDTH_HZ
    high_edge = float(h["fch1"]) * 1e6 + 0.5 * WIDTH_HZ
    assert low_edge <= rest_lo * (1 + rvc.min() / C) < low_edge + WIDTH_HZ + 0.01
    assert high_edge >= rest_hi * (1 + rvc.max() / C) - 0.01
    # data: the stored spectra, channel order reversed, plus the radiometer baseline S = σ √(Δν Δt)
    base = sigma * math.sqrt(WIDTH_HZ * STEP_S)
    assert wf.data.shape == (n_t, 1, nchans)
    np.testing.assert_allclose(wf.data[:, 0, ::-1].astype(float) - base, power.astype(np.float32), rtol=0,
                               atol=base * 1e-6)


def test_time_range_export_starts_at_the_requested_spectrum(ground, tmp_path):
    r = run("export", ground, "--block", "0", "--out", tmp_path / "b0.h5")
    assert r.exit_code == 0, r.output
    t_block = float(waterfall(tmp_path / "b0.h5").header["tstart"])
    t0_h = (t_block - Time(START, scale="utc").mjd) * 24.0  # the block's first edge, hours since the spec's start
    a, b = t0_h + 10 * STEP_S / 3600, t0_h + 42 * STEP_S / 3600
    r = run("export", ground, "--time-range", f"{a * 60:.9f}min", f"{b * 3600:.6f}s", "--out", tmp_path / "r.fil")
    assert r.exit_code == 0, r.output
    wf = waterfall(tmp_path / "r.fil")
    assert float(wf.header["tstart"]) == pytest.approx(t_block + 10 * STEP_S / 86400, abs=1e-8)
    power, sigma = stored(ground, 0)
    base = sigma * math.sqrt(WIDTH_HZ * STEP_S)
    assert wf.data.shape[0] == 32
    np.testing.assert_allclose(wf.data[:, 0, ::-1] - base, power[10:42].astype(np.float32), atol=base * 1e-6)


def test_time_range_across_contiguous_blocks_keeps_their_common_channels(distant, tmp_path):
    g = zarr.open_group(str(distant), mode="r")
    step, width = float(g.attrs["time_step_s"]), float(g.attrs["channel_width"])
    shift = np.round((g["freq_start"][:] - g["freq_start"][0]) / width).astype(int)
    assert len(set(shift[:2])) == 2  # the orbit moves the band between blocks 0 and 1
    r = run("export", distant, "--time-range", "3h", "5h", "--ra", "10deg", "--dec", "-5deg", "--out", tmp_path / "x.h5",
            "--baseline", "none")
    assert r.exit_code == 0, r.output
    assert "telescope_id = 0" in r.output and "channels all of them cover" in r.output
    wf = waterfall(tmp_path / "x.h5")
    assert wf.data.shape[0] == 30 and int(wf.header["telescope_id"]) == 0
    lo, hi = shift[:2].max(), shift[:2].min() + g["power"].shape[2]
    want = np.concatenate([g["power"][0, 45:60, lo - shift[0]:hi - shift[0]],
                           g["power"][1, 0:15, lo - shift[1]:hi - shift[1]]])
    np.testing.assert_array_equal(wf.data[:, 0, ::-1], want)
    start = Time("2027-01-15T00:00:00", scale="utc").mjd
    assert float(wf.header["tstart"]) == pytest.approx(start + 3 / 24, abs=1e-9)
    assert float(wf.header["fch1"]) * 1e6 == pytest.approx(
        1e9 * (1 + g["freq_start"][0] + (hi - 0.5) * width), abs=1e-6)
    assert step == 240.0


@pytest.mark.parametrize("args, option, words", [
    (["--block", "2"], "--block", "0 to 1"),
    (["--block", "-1"], "--block", "0 to 1"),
    ([], "--block", "--time-range"),
    (["--time-range", "1h", "2h"], "--time-range", "outside the data"),
    (["--time-range", "13h", "40h"], "--time-range", "crosses a gap"),
    (["--time-range", "20h", "19h"], "--time-range", "before END"),
    (["--time-range", "20h", "20.001h"], "--time-range", "no whole spectrum"),
    (["--block", "0", "--time-range", "20h", "21h"], "--time-range", "not both"),
    (["--block", "0", "--tstart", "61000 MJD"], "--tstart", "campaign"),
    (["--block", "0", "--variable", "signal"], "--variable", "power"),
])
def test_bad_selections_get_one_line_naming_the_option(ground, tmp_path, args, option, words):
    r = run("export", ground, *args, "--out", tmp_path / "x.h5")
    assert r.exit_code == 2 and "Traceback" not in r.output
    line = r.output.strip().splitlines()[-1]
    assert option in line and words in line, line
    if args[:1] == ["--time-range"] and words == "outside the data":
        assert "12.2" in line and "47.7" in line, line  # the range the store holds, in hours
    assert not (tmp_path / "x.h5").exists()


def test_incomplete_store_and_options_for_products_are_refused(ground, tmp_path):
    from workers import storage

    part = tmp_path / "part.zarr"
    shutil.copytree(ground, part)
    storage.drop_commit(str(part))
    r = run("export", part, "--block", "0", "--out", tmp_path / "x.h5")
    assert r.exit_code == 1 and "not complete" in r.output and len(r.output.strip().splitlines()) == 1
    s = tmp_path / "s.zarr"
    assert run("simulate", "--out", s, "--times", "32", "--channels", "16", "--min-population", "2000000").exit_code == 0
    r = run("export", s, "--block", "0", "--out", tmp_path / "y.h5")
    assert r.exit_code == 2 and "--block" in r.output and "campaign store" in r.output


def test_distant_campaign_asks_for_a_sky_position(distant, tmp_path):
    r = run("export", distant, "--block", "0", "--out", tmp_path / "x.h5")
    assert r.exit_code == 2
    line = r.output.strip().splitlines()[-1]
    assert "--ra" in line and "--dec" in line and "--telescope" not in line and "campaign spec" in line


def test_turboseti_finds_the_limb_crossings_of_a_campaign_block(ground, tmp_path, turboseti_numpy2):
    from workers.emission import HorizonBeam
    from workers.geometry import Planet
    from workers.grids import TimeGrid
    from workers.truth import limb_crossings

    r = run("export", ground, "--block", "0", "--split", "16", "--out", tmp_path / "g.h5", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    files = [Path(f["path"]) for f in doc["files"]]
    hits = turboseti_hits(files, tmp_path)
    # the crossings in the block: rest-frame offsets from the geometry, observed through astropy's barycentric Doppler
    t_mjd0 = Time(START, scale="utc").mjd
    block_start_s = (doc["files"][0]["tstart_mjd"] - t_mjd0) * 86400.0
    times = TimeGrid(block_start_s, STEP_S, 16 * len(files))
    planet = Planet(6371e3, 23.9344696 * 3600, 0.0, 0.0)
    cr = limb_crossings(np.radians(LATS), np.radians(LONS), HorizonBeam(beam_width=math.radians(2.9)), planet, times)
    _, loc = parkes()
    whole = (cr["t_start_s"] >= times.start) & (cr["t_end_s"] <= times.end)
    assert whole.sum() >= 4
    span_s = 16 * STEP_S

    def on_crossing(hit, k):
        """The hit's straight line passes within one channel of crossing k where the two overlap in time."""
        _, t0, drift, _, freq = hit
        t_file = (t0 - t_mjd0) * 86400.0
        a, b = max(cr["t_start_s"][k], t_file), min(cr["t_end_s"][k], t_file + span_s)
        if a > b:
            return False
        t = 0.5 * (a + b)
        mjd = Time(t_mjd0 + t / 86400.0, format="mjd", scale="utc")
        rvc = proxima(mjd.mjd).radial_velocity_correction(kind="barycentric", obstime=mjd, location=loc).to_value("m/s")
        res = freq + drift * (t - t_file) - F0_HZ * (1 + cr["u_mean"][k]) * (1 + rvc / C)
        return abs(res) <= WIDTH_HZ  # measured: within 0.7 channel

    matched = {k: [i for i, h in enumerate(hits) if on_crossing(h, k)] for k in range(cr["t_start_s"].size)}
    assert all(matched[k] for k in np.flatnonzero(whole)), (matched, hits)  # every whole crossing is found
    assert set(range(len(hits))) == set().union(*matched.values()), hits  # and every hit lies on a crossing


def test_export_help_is_true():
    """Before: "bitshuffle needs `pip install hdf5plugin`", though hdf5plugin is a dependency
    (tests/test_seti_exports.py checks pyproject) and --compression bitshuffle works as installed."""
    import hdf5plugin  # noqa: F401 - installed with technomap itself

    r = run("export", "--help")
    assert r.exit_code == 0
    text = " ".join(r.output.split())
    assert "pip install" not in text and "hdf5plugin dependency" in text
    assert "--block" in text and "--time-range" in text and "campaign store" in text


@pytest.mark.slow
def test_a_store_from_campaign_run_exports_and_turboseti_finds_its_crossings(tmp_path, turboseti_numpy2):
    """The whole route as a user takes it: `technomap campaign run` (Dask, stack, map, commit
    marker), then `export --block`, then FindDoppler. The fixture store above is written by the
    same block tasks without Dask; this checks the real pipeline's store exports the same way."""
    csv = tmp_path / "tx.csv"
    csv.write_text("lat,lon,power\n" + "".join(f"{a},{o},1\n" for a, o in zip(LATS, LONS)))
    spec = ground_spec(csv)
    spec["observation"]["nights"] = 1
    (tmp_path / "c.json").write_text(json.dumps(spec))
    r = run("campaign", "run", tmp_path / "c.json", "--out", tmp_path / "c.zarr", "--workers", "1", "--no-plots")
    assert r.exit_code == 0, r.output
    r = run("export", tmp_path / "c.zarr", "--block", "0", "--split", "16", "--out", tmp_path / "e.h5", "--format", "json")
    assert r.exit_code == 0, r.output
    files = [Path(f["path"]) for f in json.loads(r.stdout)["files"]]
    power, _ = stored(tmp_path / "c.zarr", 0)
    wf = waterfall(files[0])
    assert wf.header["source_name"] == "Proxima Cen b" and int(wf.header["telescope_id"]) == 4
    assert wf.data.shape[0] == 16 and wf.data.shape[2] == power.shape[1]
    hits = turboseti_hits(files, tmp_path)
    assert len({h[0] for h in hits}) >= 4, hits  # crossings in several files of the night
