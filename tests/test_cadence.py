"""ON–OFF cadences (issue 28): the spec field, the planner's on-source fraction and coverage
cost, and the file set turboSETI's ``find_event_pipeline`` reads.

References outside our code: the cadence arithmetic written out here (whole scans laid
from each window's start), the distant observer's rotation phase in closed form
(ψ = Ω t + φ0), and turboSETI (FindDoppler, then ``find_event_pipeline`` with
filter_threshold 3) on the exported files, blimpy for reading their headers.
"""
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import build, outside, turboseti_hits, waterfall
from mission.campaign.planner import plan_campaign
from mission.campaign.spec import SIDEREAL_DAY_H, SpecError, parse_spec
from mission.cli import main

CADENCE = {"pattern": "ABACAD", "dwell": "5 min", "slew": "1 min"}


def distant(cadence=None, block_h=4.0, nights=2, step_s=60.0):
    spec = {"schema_version": 1, "name": "cadence-distant", "seed": 3,
            "target": {"orbit": "none", "planet": {"phase_at_start": "10 deg"}},
            "observer": {"kind": "distant", "sefd": "1.7 Jy"},
            "observation": {"nights": nights, "block_duration": f"{block_h} h", "time_step": f"{step_s} s",
                            "channels": 48},
            "transmitters": {"min_population": 5000000}, "noise": {"kind": "snr", "snr": 10}}
    if cadence is not None:
        spec["observation"]["cadence"] = cadence
    return spec


def scans_by_hand(window_s, pattern, dwell, slew):
    """(letter, start, end) of the whole scans laid from 0 in a window of ``window_s`` seconds."""
    out, k = [], 0
    while k * (dwell + slew) + dwell <= window_s + 1e-9:
        out.append((pattern[k % len(pattern)], k * (dwell + slew), k * (dwell + slew) + dwell))
        k += 1
    return out


@pytest.mark.parametrize("block_h, pattern, dwell, slew", [
    (4.0, "ABACAD", 300.0, 60.0),  # 40 scans fill 14340 s of 14400: a 60-s tail unused
    (4.0, "ABACAD", 420.0, 90.0),  # 28 scans, a partial set (the last ON of 'ABAC' taken)
    (3.0, "BABA", 600.0, 0.0),  # OFF first, no slews
    (2.5, "AAB", 1200.0, 30.0),  # consecutive ONs (a complex cadence)
])
def test_on_source_fraction_is_the_cadence_arithmetic(block_h, pattern, dwell, slew):
    cad = {"pattern": pattern, "dwell": f"{dwell} s", "slew": f"{slew} s"}
    plan = plan_campaign(parse_spec(distant(cad, block_h)))
    n_on = n_scans = 0
    for _ in range(2):  # two windows of block_h hours each
        scans = scans_by_hand(block_h * 3600.0, pattern, dwell, slew)
        n_scans += len(scans)
        n_on += sum(s[0] == "A" for s in scans)
    n_slews = n_scans - 2  # no slew after a window's last scan
    expected = n_on * dwell / (n_scans * dwell + n_slews * slew)
    c = plan.cadence
    assert c.on_source_fraction == pytest.approx(expected, rel=1e-12)
    assert c.unused_s == pytest.approx(2 * block_h * 3600.0 - (n_scans * dwell + n_slews * slew), abs=1e-6)
    assert plan.n_blocks == n_on  # one block per ON scan
    # every sample lies in an ON scan of its window, none in an OFF scan or a slew
    for b in plan.blocks:
        w = int(b.time_s[0] // (block_h * 3600.0))
        rel = b.time_s - w * block_h * 3600.0
        k = np.floor(rel / (dwell + slew)).astype(int)
        assert all(pattern[i % len(pattern)] == "A" for i in k)
        assert np.all(rel - k * (dwell + slew) < dwell)
    assert all(b.n_time == int(dwell // 60.0) for b in plan.blocks)  # whole 60-s bins per scan


def test_no_cadence_is_todays_plan():
    a = plan_campaign(parse_spec(distant()))
    b = plan_campaign(parse_spec({**distant(), "observation": {**distant()["observation"], "cadence": None}}))
    assert a.cadence is None and a.spec_hash == b.spec_hash and a.n_blocks == b.n_blocks == 2
    for x, y in zip(a.blocks, b.blocks):
        assert np.array_equal(x.time_s, y.time_s) and np.array_equal(x.psi, y.psi)


def covered_by_hand(intervals, step, phase0, period_s, n_phase=72):
    """Fraction of 5-degree phase bins reached by the bin centres of ``intervals`` (ψ = Ω t + φ0)."""
    bins = set()
    for a, b in intervals:
        n = int(math.floor((b - a) / step + 1e-9))
        t = a + step * (np.arange(n) + 0.5)
        ph = (2 * math.pi * t / period_s + phase0) % (2 * math.pi)
        bins |= set(((ph / (2 * math.pi)) * n_phase).astype(int) % n_phase)
    return len(bins) / n_phase


@pytest.mark.parametrize("pattern, dwell, slew", [("ABACAD", 300.0, 60.0), ("AB", 7200.0, 0.0),
                                                  ("ABACAD", 3600.0, 600.0)])
def test_coverage_cost_against_the_closed_form_phase(pattern, dwell, slew):
    """A distant observer's fold phase is Ω t + φ0 (t the bin centre): the coverage with the
    cadence and without it are counted here from the ON scans and the whole windows."""
    block_h, step = SIDEREAL_DAY_H, 60.0
    cad = {"pattern": pattern, "dwell": f"{dwell} s", "slew": f"{slew} s"}
    plan = plan_campaign(parse_spec(distant(cad, block_h, nights=1, step_s=step)))
    period = SIDEREAL_DAY_H * 3600.0
    on = [(s0, s1) for letter, s0, s1 in scans_by_hand(block_h * 3600.0, pattern, dwell, slew) if letter == "A"]
    phase0 = math.radians(10.0)
    assert plan.cadence.coverage_with == pytest.approx(covered_by_hand(on, step, phase0, period))
    assert plan.cadence.coverage_without == pytest.approx(covered_by_hand([(0.0, block_h * 3600.0)], step, phase0,
                                                                          period))
    without = plan_campaign(parse_spec(distant(None, block_h, nights=1, step_s=step))).coverage()
    assert plan.cadence.coverage_without == pytest.approx(np.count_nonzero(without) / without.size)
    n = round(period / step)  # the stack's phase bins
    assert plan.cadence.stack_bins == n
    assert plan.cadence.stack_coverage_with == pytest.approx(covered_by_hand(on, step, phase0, period, n))
    assert plan.cadence.stack_coverage_without == pytest.approx(covered_by_hand([(0.0, block_h * 3600.0)], step,
                                                                                phase0, period, n))
    if dwell >= 3600.0:
        assert plan.cadence.coverage_cost > 0.3  # hour-long OFFs leave longitudes unseen


@pytest.mark.parametrize("cadence, field, words", [
    ({"pattern": "AAAA", "dwell": "5 min"}, "observation.cadence.pattern", "one OFF"),
    ({"pattern": "BCD", "dwell": "5 min"}, "observation.cadence.pattern", "ON scan 'A'"),
    ({"pattern": "abac", "dwell": "5 min"}, "observation.cadence.pattern", "capital letters A-Z"),
    ({"pattern": "A-B", "dwell": "5 min"}, "observation.cadence.pattern", "'-'"),
    ({"pattern": "A", "dwell": "5 min"}, "observation.cadence.pattern", "at least 2"),
    ({"pattern": "ABACAD", "dwell": "-5 min"}, "observation.cadence.dwell", "greater than 0"),
    ({"pattern": "ABACAD", "dwell": "5 min", "slew": "-30 s"}, "observation.cadence.slew",
     "greater than or equal to 0"),
    ({"pattern": "ABACAD", "dwell": "5 kg"}, "observation.cadence.dwell", "expected time"),
    ({"pattern": "ABACAD"}, "observation.cadence.dwell", "required"),
    ({"pattern": "ABACAD", "dwell": "5 min", "dwel": 3}, "observation.cadence.dwel", "did you mean 'dwell'"),
])
def test_bad_cadences_are_one_line_naming_the_field(tmp_path, cadence, field, words):
    with pytest.raises(SpecError) as err:
        parse_spec(distant(cadence))
    assert len(err.value.lines) == 1
    line = err.value.lines[0]
    assert line.startswith(f"{field}: ") and words in line, line
    path = tmp_path / "c.json"
    path.write_text(json.dumps(distant(cadence)))
    r = CliRunner().invoke(main, ["campaign", "validate", str(path)])
    assert r.exit_code != 0 and "Traceback" not in r.output and field in r.output


def test_a_dwell_shorter_than_a_time_bin_is_refused_naming_the_dwell():
    from mission.campaign.planner import PlanError

    with pytest.raises(PlanError, match=r"^observation\.cadence: .*dwell 30 s.*time_step 60 s"):
        plan_campaign(parse_spec(distant({"pattern": "AB", "dwell": "30 s"})))


# --- the file set of turboSETI's find_event_pipeline ------------------------------------------

F0_HZ, WIDTH_HZ, TSAMP, NSPEC, NCHAN = 1.42e9, 10.0, 45.0, 16, 256


def tone_cadence(pattern, signal_in_offs, seed=5):
    """Scans of ``pattern`` (16 spectra of 45 s, 60-s slews) with unit Gaussian noise and a
    continuous tone drifting 0.1 Hz/s through the whole cadence (5 sigma per pixel) in the ON
    scans, and in the OFF scans too when ``signal_in_offs``."""
    from mission.campaign.export import CadenceScanData
    from workers.grids import FrequencyGrid, TimeGrid

    freqs = FrequencyGrid(-NCHAN / 2 * WIDTH_HZ / F0_HZ, WIDTH_HZ / F0_HZ, NCHAN)
    f_chan = F0_HZ * (1 + freqs.centers)
    rng = np.random.default_rng(seed)
    f_start, drift, amp = F0_HZ - 600.0, 0.1, 5.0
    scans, t0_mjd = [], 61200.0
    for k, letter in enumerate(pattern):
        start = k * (NSPEC * TSAMP + 60.0)
        times = TimeGrid(start, TSAMP, NSPEC)
        power = rng.standard_normal((NSPEC, NCHAN))
        if letter == "A" or signal_in_offs:
            f_sig = f_start + drift * times.centers  # the tone at each spectrum's centre
            j = np.argmin(np.abs(f_chan[None, :] - f_sig[:, None]), axis=1)
            power[np.arange(NSPEC), j] += amp
        scans.append(CadenceScanData(letter, times, t0_mjd + start / 86400.0, power))
    return scans, freqs, (f_start, drift)


def write_and_search(tmp_path, scans, freqs):
    from mission.campaign.export import write_cadence_files

    doc = write_cadence_files(str(tmp_path / "set.h5"), scans, freqs, F0_HZ, source_name="GJ 551",
                              ra_deg=217.4, dec_deg=-62.7, off_offset_deg=0.5, baseline=100.0)
    hits = turboseti_hits([tmp_path / f["path"].rsplit("/", 1)[-1] for f in doc["files"]], tmp_path)
    return doc, hits


def run_pipeline(doc, tmp_path):
    fep = outside("turbo_seti.find_event.find_event_pipeline")
    return fep.find_event_pipeline(doc["lists"]["dat"], doc["lists"]["h5"], filter_threshold=3,
                                   saving=True, csv_name=str(tmp_path / "events.csv"), **doc["find_event_pipeline"])


@pytest.mark.slow
def test_find_event_pipeline_reports_a_tone_in_the_ons_only(tmp_path, turboseti_numpy2):
    scans, freqs, (f_start, drift) = tone_cadence("ABACAD", signal_in_offs=False)
    doc, hits = write_and_search(tmp_path, scans, freqs)
    # the set as the pipeline needs it: cadence order by tstart, one frequency range, ON/OFF names
    heads = [waterfall(f["path"]).header for f in doc["files"]]
    assert [float(h["tstart"]) for h in heads] == sorted(float(h["tstart"]) for h in heads)
    assert len({(round(float(h["fch1"]), 9), float(h["foff"]), int(h["nchans"])) for h in heads}) == 1
    assert [h["source_name"] for h in heads] == ["GJ 551", "GJ 551_OFF_B", "GJ 551", "GJ 551_OFF_C", "GJ 551",
                                                 "GJ 551_OFF_D"]
    assert doc["find_event_pipeline"] == {"number_in_cadence": 6, "on_off_first": "ON",
                                          "on_source_complex_cadence": False}
    on_files = {f["path"].rsplit("/", 1)[-1].removesuffix(".h5") for f in doc["files"] if f["on"]}
    assert {h[0].stem for h in hits} == on_files  # FindDoppler: hits in the ONs, none in the noise-only OFFs
    for h in hits:  # FindDoppler's hit in each ON is the tone at the file's start (within two channels)
        t = (h[1] - scans[0].tstart_mjd) * 86400.0
        assert abs(h[4] - (f_start + drift * t)) <= 2 * WIDTH_HZ and h[2] == pytest.approx(drift, abs=0.02), h
    events = run_pipeline(doc, tmp_path)
    # one filter-3 event: the first ON's hit, followed into both later ONs (in_n_ons = number of ONs - 1);
    # turboSETI keeps one row per TopHitNum, and each file's only hit is its number 1
    assert events is not None and len(events) == 1, events
    ev = events.iloc[0]
    assert ev["status"] == "on_table_1" and int(ev["in_n_ons"]) == 2 and int(ev["RFI_in_range"]) == 0, ev
    assert ev["FileID"] == "set_0A_ON.h5" and abs(ev["Freq"] * 1e6 - f_start) <= 2 * WIDTH_HZ, ev


@pytest.mark.slow
def test_find_event_pipeline_rejects_a_tone_also_in_the_offs(tmp_path, turboseti_numpy2):
    """Negative control: the same tone in every scan is what RFI looks like; no filter-3 event."""
    scans, freqs, _ = tone_cadence("ABACAD", signal_in_offs=True)
    doc, hits = write_and_search(tmp_path, scans, freqs)
    assert len({h[0].stem for h in hits}) == 6  # FindDoppler finds the tone in every file
    assert run_pipeline(doc, tmp_path) is None


# --- `technomap export --cadence-set` from a campaign store -------------------------------------

STORE_CADENCE = {"pattern": "ABACAD", "dwell": "16 min", "slew": "1 min", "off_offset": "30 arcmin"}


@pytest.fixture(scope="module")
def cadence_store(tmp_path_factory):
    spec = distant(STORE_CADENCE, block_h=2.0, nights=1)
    return build(spec, tmp_path_factory.mktemp("cadence") / "c.zarr"), spec


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_export_cadence_set_writes_the_scans_in_cadence_order(cadence_store, tmp_path):
    import zarr
    from astropy.time import Time

    store, spec = cadence_store
    r = run("export", store, "--cadence-set", "0", "--ra", "217.4deg", "--dec", "-62.7deg", "--telescope", "fake",
            "--baseline", "none", "--out", tmp_path / "s.h5", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    files = doc["files"]
    assert [f["letter"] for f in files] == list("ABACAD")
    scans = scans_by_hand(2 * 3600.0, "ABACAD", 960.0, 60.0)[:6]
    t0 = Time(parse_spec(spec).observation.start, scale="utc").mjd
    g = zarr.open_group(str(store), mode="r")
    heads = [waterfall(f["path"]) for f in files]
    for k, ((letter, s0, _), f, wf) in enumerate(zip(scans, files, heads)):
        h = wf.header
        assert float(h["tstart"]) == pytest.approx(t0 + s0 / 86400.0, abs=1e-9)  # the scan's own start
        assert wf.data.shape == (16, 1, 48) and float(h["tsamp"]) == 60.0
        on = letter == "A"
        assert h["source_name"] == ("cadence-distant" if on else f"cadence-distant_OFF_{letter}")
        assert float(getattr(h["src_dej"], "deg", h["src_dej"])) == pytest.approx(-62.7 if on else -62.2)  # OFF 30' N
        data = np.asarray(wf.data[:, 0, ::-1], float)  # descending in the file
        if on:  # the stored block, channel for channel (read with zarr directly)
            b = k // 2
            assert float(g["time"][b, 0]) == pytest.approx(s0 + 30.0)  # first bin centre
            np.testing.assert_allclose(data, np.asarray(g["power"][b, :16], float), rtol=1e-6, atol=1e-6)
        else:  # radiometer noise only: zero mean, the blocks' sigma
            sigma = float(g["noise_sigma"][0])
            assert abs(data.mean()) < 4 * sigma / math.sqrt(data.size) and data.std() == pytest.approx(sigma, rel=0.1)
    assert len({(float(w.header["fch1"]), float(w.header["foff"]), int(w.header["nchans"])) for w in heads}) == 1
    h5 = (tmp_path / "s_h5.lst").read_text().split()
    assert h5 == [str((tmp_path / f["path"].rsplit("/", 1)[-1]).resolve()) for f in files]
    assert (tmp_path / "s_dat.lst").read_text().split() == [p[:-3] + ".dat" for p in h5]
    assert doc["find_event_pipeline"] == {"number_in_cadence": 6, "on_off_first": "ON",
                                          "on_source_complex_cadence": False}


@pytest.mark.parametrize("args, option, words", [
    (["--cadence-set", "9"], "--cadence-set", "sets 0 to 0"),
    (["--cadence-set", "0", "--block", "1"], "--block", "--cadence-set alone"),
    (["--cadence-set", "0", "--split", "4"], "--split", "--cadence-set alone"),
])
def test_bad_cadence_exports_are_one_line_naming_the_option(cadence_store, tmp_path, args, option, words):
    r = run("export", cadence_store[0], *args, "--ra", "10deg", "--dec", "10deg", "--out", tmp_path / "x.h5")
    assert r.exit_code == 2 and "Traceback" not in r.output
    line = r.output.strip().splitlines()[-1]
    assert option in line and words in line, line
    assert not list(tmp_path.iterdir())


def test_a_store_without_a_cadence_says_so(tmp_path):
    store = build(distant(None, block_h=1.0, nights=1), tmp_path / "plain.zarr")
    r = run("export", store, "--cadence-set", "0", "--ra", "10deg", "--dec", "10deg", "--out", tmp_path / "x.h5")
    assert r.exit_code == 2 and "observation.cadence" in r.output.strip().splitlines()[-1]


@pytest.mark.slow
def test_find_event_pipeline_on_a_simulated_campaigns_cadence(tmp_path, turboseti_numpy2):
    """The whole route: a campaign with observation.cadence (one transmitter seen over the whole
    visible hemisphere: a 90-degree box beam, near the sub-observer meridian during the set),
    its store, `export --cadence-set 0`, FindDoppler on each file, find_event_pipeline. Truth:
    a point on a sphere rotating at Ω seen edge-on from afar moves at ΩR sin(ψ) along the line
    of sight, so its line sits f0 ΩR/c |sin ψ| from f0 and drifts f0 Ω²R/c |cos ψ|."""
    csv = tmp_path / "tx.csv"
    csv.write_text("lat,lon,power\n0,0,1\n")
    spec = {"schema_version": 1, "name": "cadence-e2e", "seed": 4,
            "target": {"orbit": "none", "planet": {"phase_at_start": "-10 deg"}},
            "transmitters": {"catalog": "csv", "csv_path": str(csv)},
            "emission": {"model": "horizon", "beam_width": "90 deg"},
            "observer": {"kind": "distant", "sefd": "1.7 Jy"},
            "observation": {"nights": 1, "block_duration": "80 min", "time_step": "45 s", "channels": 512,
                            "channel_width": "10 Hz", "f0": "1.42 GHz",
                            "cadence": {"pattern": "ABACAD", "dwell": "12 min", "slew": "1 min"}},
            "noise": {"kind": "snr", "snr": 20}}
    store = build(spec, tmp_path / "e2e.zarr")
    r = run("export", store, "--cadence-set", "0", "--ra", "217.4deg", "--dec", "-62.7deg", "--telescope", "fake",
            "--out", tmp_path / "e.h5", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    files = [tmp_path / f["path"].rsplit("/", 1)[-1] for f in doc["files"]]
    hits = turboseti_hits(files, tmp_path)
    assert {h[0].name for h in hits} == {f.name for f, d in zip(files, doc["files"]) if d["on"]}, hits
    omega, radius, c, f0 = 2 * math.pi / (SIDEREAL_DAY_H * 3600.0), 6371e3, 299792458.0, 1.42e9
    for f, t_mjd, drift, _, freq in hits:
        start = next(d["time_start_s"] for d in doc["files"] if d["path"].endswith(f.name))
        psi = omega * start + math.radians(-10.0)
        assert abs(abs(freq - f0) - f0 * omega * radius / c * abs(math.sin(psi))) <= 2 * 10.0, (f, freq, psi)
        assert abs(abs(drift) - f0 * omega ** 2 * radius / c * abs(math.cos(psi))) <= 0.02, (f, drift)
    events = run_pipeline(doc, tmp_path)
    assert events is not None and len(events) == 1, events
    assert int(events.iloc[0]["in_n_ons"]) == 2 and events.iloc[0]["FileID"] == "e_0A_ON.h5"


@pytest.mark.slow
def test_a_ground_cadence_set_points_each_file_where_astropy_says(tmp_path):
    """Parkes on Proxima Cen b with ABACAD: each file's az/za is astropy's AltAz of its own
    position (the target, or 30 arcmin north of it for an OFF) at its own tstart, and the
    scans are one dwell + slew apart."""
    import astropy.units as u
    from astropy.coordinates import AltAz, EarthLocation, SkyCoord
    from astropy.time import Time

    from mission.catalogs import get_telescope

    spec = {"schema_version": 1, "name": "parkes-cadence", "seed": 1,
            "target": {"name": "Proxima Cen b", "orbit": "none"},
            "transmitters": {"min_population": 5000000},
            "observer": {"kind": "ground", "telescope": "Parkes"},
            "observation": {"start": "2027-03-01T00:00:00", "nights": 1, "time_step": "60 s",
                            "channel_width": "10 Hz", "channels": 64, "f0": "1.42 GHz",
                            "cadence": {"pattern": "ABACAD", "dwell": "4 min", "slew": "1 min"}},
            "noise": {"kind": "snr", "snr": 10}}
    store = build(spec, tmp_path / "g.zarr")
    r = run("export", store, "--cadence-set", "1", "--out", tmp_path / "g.h5", "--format", "json")
    assert r.exit_code == 0, r.output
    files = json.loads(r.stdout)["files"]
    site = get_telescope("Parkes")
    loc = EarthLocation.from_geodetic(site.lon, site.lat, site.height)
    ra, dec = 217.4289, -62.6795  # Proxima's ICRS J2000 position (SIMBAD), to 1e-4 deg
    tstarts = [f["tstart_mjd"] for f in files]
    assert np.allclose(np.diff(tstarts) * 86400.0, 300.0, atol=1e-3)
    for f in files:
        wf = waterfall(f["path"])
        assert float(wf.header["tstart"]) == pytest.approx(f["tstart_mjd"], abs=1e-9)
        d = dec if f["on"] else dec + 0.5
        aa = SkyCoord(ra * u.deg, d * u.deg).transform_to(AltAz(obstime=Time(f["tstart_mjd"], format="mjd"),
                                                                location=loc))
        assert float(wf.header["za_start"]) == pytest.approx(90.0 - aa.alt.deg, abs=0.01)  # proper motion: < 1'
        assert float(wf.header["az_start"]) == pytest.approx(aa.az.deg, abs=0.02)
        assert wf.header["source_name"] == ("Proxima Cen b" if f["on"] else f"Proxima Cen b_OFF_{f['letter']}")
