"""``technomap search`` (issue 29): the statistic against a brute-force sum, chunking, lazy reading
against blimpy, calibration of the false-alarm probability on noise and on setigen RFI, and the
recovery of an injected population's period."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mission.cli import main
from workers import search as ws

sys.path.insert(0, str(Path(__file__).parent))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def pairs_of(x):
    """Channels mirrored about the band centre of x (n_t, n_chan), an even count: (c+v, c−v)."""
    n = x.shape[1]
    a0 = n // 2
    return x[:, a0:], x[:, a0 - 1::-1]


def p_value(x, n_real, seed, **kw):
    xa, xb = pairs_of(x)
    nt, V = xa.shape
    grid = ws.make_grid(nt, 1.0, V)
    v = np.arange(1, V + 1)
    acc = ws.correlations(ws.whiten(xa, **kw), ws.whiten(xb, **kw), np.arange(nt), v, grid,
                          ws.channel_shifts(seed, n_real, v, nt))
    z, _, _ = ws.standardise(ws.statistic(acc, grid))
    return ws.false_alarm_probability(ws.grid_maxima(z))


def test_statistic_equals_a_brute_force_sum_over_pairs_lags_and_boxcars():
    rng = np.random.default_rng(3)
    nt, V = 40, 24
    ya, yb = rng.standard_normal((nt, V)), rng.standard_normal((nt, V))
    lattice = np.sort(rng.choice(50, nt, replace=False))  # gaps on the lattice
    grid = ws.make_grid(50, 2.0, V, widths=(1, 3), n_spans=3, min_pairs=4)
    acc = ws.correlations(ya, yb, lattice, np.arange(1, V + 1), grid, np.zeros((1, 2, V), int), cap=np.inf)
    got = ws.statistic(acc, grid)[0]
    La, Lb = np.zeros((50, V)), np.zeros((50, V))
    La[lattice], Lb[lattice] = ya, yb
    occ = np.zeros(50)
    occ[lattice] = 1
    for iw, w in enumerate(grid.widths):
        # Y_w(t) = sum_{i<w} X(t - i) / sqrt(w), t = 0 ... N + w - 2
        box = lambda L: np.array([L[max(0, t - w + 1):t + 1].sum(0) for t in range(50 + w - 1)]) / math.sqrt(w)  # noqa: E731
        Ba, Bb = box(La), box(Lb)
        n = Ba.shape[0]
        for isp, top in enumerate(grid.half_spans):
            for ik, k in enumerate(grid.lags):
                if k < w:
                    assert np.isnan(got[iw, isp, ik])
                    continue
                want = 0.0
                for m in range(1, 50, 2):
                    lag = m * k
                    if lag > 49:
                        break
                    pairs = float(np.sum(occ[:50 - lag] * occ[lag:]))
                    sig = math.sqrt(pairs * (2 * w * w + 1) / (3 * w))
                    if sig == 0:
                        continue
                    fwd = (Ba[:n - lag, :top] * Bb[lag:, :top]).sum()
                    back = (Bb[:n - lag, :top] * Ba[lag:, :top]).sum()
                    want += (fwd + back) / sig
                assert got[iw, isp, ik] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_null_shifts_do_not_depend_on_the_channel_blocks():
    v = np.arange(1, 1001)
    whole = ws.channel_shifts(5, 4, v, 128)
    parts = np.concatenate([ws.channel_shifts(5, 4, v[i:i + 256], 128) for i in range(0, 1000, 256)], axis=2)
    assert np.array_equal(whole, parts)
    assert not whole[0].any() and whole[1:].min() >= 1 and whole[1:].max() <= 127
    assert len(np.unique(whole[1, 0])) > 100  # not one shift for all channels


def test_fap_is_calibrated_on_gaussian_noise():
    """p-values of pure noise are uniform on {1/20, …, 1}: P(p <= 1/20) = 1/20, P(p <= 4/20) = 4/20,
    within 3 binomial sigma over 60 independent noise realisations."""
    rng = np.random.default_rng(11)
    ps = np.array([p_value(rng.standard_normal((48, 256)), 20, seed=i) for i in range(60)])
    for alpha in (0.05, 0.2, 0.5):
        k = int(np.sum(ps <= alpha + 1e-12))
        assert abs(k - 60 * alpha) <= 3 * math.sqrt(60 * alpha * (1 - alpha)), (alpha, k, np.sort(ps))


def test_drifting_tones_are_flagged_and_a_stationary_crossing_is_not():
    rng = np.random.default_rng(2)
    y = rng.standard_normal((64, 300))
    t = np.arange(64)
    y[t, 20 + 2 * t] += 4.0  # a drift of 2 channels per spectrum
    y[30:34, 250] += 4.0  # a stationary crossing
    m = ws.drifting(y)
    assert m[t, 20 + 2 * t].mean() > 0.9
    assert not m[30:34, 250].any()
    assert m.mean() < 0.05


@pytest.mark.slow
def test_fap_is_calibrated_on_setigen_rfi():
    """setigen chi-squared noise, bandpass, stationary and drifting tones and broadband bursts
    (tests/search_backgrounds.py): the fraction of p-values <= alpha matches alpha within 3
    binomial sigma at three levels, over 60 backgrounds."""
    sb = pytest.importorskip("search_backgrounds")
    pytest.importorskip("setigen")
    ps = []
    for seed in range(60):
        fr, _ = sb.frame(seed, rfi=True, shape=dict(fchans=1024, tchans=64))
        ps.append(p_value(np.asarray(fr.data), 20, seed))
    ps = np.array(ps)
    for alpha in (0.05, 0.2, 0.5):
        k = int(np.sum(ps <= alpha + 1e-12))
        assert abs(k - 60 * alpha) <= 3 * math.sqrt(60 * alpha * (1 - alpha)), (alpha, k, np.sort(ps))


def test_lazy_reader_matches_blimpy_and_is_chunked(tmp_path):
    blimpy = pytest.importorskip("blimpy")
    from mission.search.data import open_observation
    from workers import filterbank as fb

    rng = np.random.default_rng(0)
    data = rng.standard_normal((16, 1, 2048)).astype(np.float32) + 10
    h = dict(fch1=1420.0, foff=-2e-6, nchans=2048, nifs=1, nbits=32, tstart=60000.0, tsamp=10.0,
             source_name="test", src_raj=1.0, src_dej=-10.0, telescope_id=6, machine_id=0, data_type=1)
    fb.write_fbh5(tmp_path / "a.h5", h, data)
    fb.write_fil(tmp_path / "b.fil", dict(h, tstart=60000.0 + 16 * 10 / 86400), data[::-1])
    obs = open_observation([tmp_path / "b.fil", tmp_path / "a.h5"], chunk=512)
    assert obs.data.chunks[1] == (512,) * 4 and obs.data.chunks[0] == (32,)
    wa, wb = blimpy.Waterfall(str(tmp_path / "a.h5")), blimpy.Waterfall(str(tmp_path / "b.fil"))
    got = np.asarray(obs.data)
    assert np.array_equal(got[:16], wa.data[:, 0, :]) and np.array_equal(got[16:], wb.data[:, 0, :])
    idx, N = obs.lattice()
    assert N == 32 and np.array_equal(idx, np.arange(32))
    with pytest.raises(ValueError, match="foff"):
        fb.write_fbh5(tmp_path / "c.h5", dict(h, foff=-3e-6), data)
        open_observation([tmp_path / "a.h5", tmp_path / "c.h5"])


def noise_file(tmp_path, n=2048, nt=64, seed=0, inject=None, name="n.h5"):
    from workers import filterbank as fb

    rng = np.random.default_rng(seed)
    x = rng.standard_normal((nt, n))
    if inject is not None:
        x += inject
    h = dict(fch1=1420.0, foff=-2e-6, nchans=n, nifs=1, nbits=32, tstart=60000.0, tsamp=10.0,
             source_name="test", src_raj=1.0, src_dej=-10.0, telescope_id=0, machine_id=0, data_type=1)
    return fb.write_fbh5(tmp_path / name, h, (x + 10).astype(np.float32)[:, None, :])


def test_cli_json_block_size_does_not_change_the_result(tmp_path):
    f = noise_file(tmp_path)
    docs = []
    for block in (256, 1024):
        r = run("search", f, "--nulls", "19", "--fap", "0.05", "--no-limit", "--block", block, "--format", "json")
        assert r.exit_code == 0, r.output + r.stderr
        docs.append(json.loads(r.stdout))
    assert docs[0]["false_alarm_probability"] == docs[1]["false_alarm_probability"]
    assert docs[0]["candidate"] == pytest.approx(docs[1]["candidate"])
    assert "circular time shifts" in docs[0]["null_method"] and "equator-on" in docs[0]["assumptions"]


def test_cli_refuses_bad_input_in_one_line(tmp_path):
    f = noise_file(tmp_path)
    r = run("search", f, "--nulls", "9", "--fap", "0.01", "--no-limit")
    assert r.exit_code == 2 and "--nulls 99" in r.stderr and "Traceback" not in r.stderr
    r = run("search", f, "--rotation-period", "2h..1h", "--no-limit")
    assert r.exit_code == 2 and "shorter to the longer" in r.stderr
    r = run("search", f, "--rotation-period", "30h", "--no-limit")
    assert r.exit_code == 1 and "rotation_period" in r.stderr
    r = run("search", f, "--no-limit", "--eirp", "1e12W..1e9W")
    assert r.exit_code == 2 and "--eirp" in r.stderr and "LO must be below HI" in r.stderr
    r = run("search", f, "--no-limit", "--eirp", "1e9..1e12W")
    assert r.exit_code == 2 and "--eirp" in r.stderr
    r = run("search", f)  # a limit needs a distance
    assert r.exit_code == 2 and "--target" in r.stderr
    r = run("search", tmp_path / "missing.h5", "--no-limit")
    assert r.exit_code == 1 and "does not exist" in r.stderr


def test_injected_population_is_found_at_its_period(tmp_path):
    """The simulator's population (workers.spectrogram, independent of the search code) in noise:
    detected at FAP 0.05 with the injected period inside the reported interval."""
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.search.inject import population_snr, random_population

    n, nt, P = 2048, 128, 640.0
    span = 500 * 2.0 / 1.42e9  # ±500 channels of 2 Hz
    planet = Planet(radius=span * 299_792_458.0 * P / (2 * math.pi), period=P)
    lat, lon = random_population(1000, np.random.default_rng(4))
    # channel j (descending, as written) has u = (f_j - f_c)/f_c with the centre between channels 1023 and 1024
    freqs = FrequencyGrid(-n / 2 * 2.0 / 1.42e9, 2.0 / 1.42e9, n)
    s = population_snr(lat, lon, planet, TimeGrid(0.0, 10.0, nt), freqs, eirp_w=1.0, distance_m=1.0, sefd_jy=1.0,
                       dnu_hz=2.0, dt_s=10.0, n_pol=2, beam_width=math.radians(10.0))
    s *= 6.0 / s.max()  # brightest pixel 6 sigma, a crossing of 2-3 spectra: track SNR ~1.6 over 128 spectra
    f = noise_file(tmp_path, n=n, nt=nt, inject=s[:, ::-1])
    r = run("search", f, "--nulls", "19", "--fap", "0.05", "--no-limit", "--format", "json",
            "--center-frequency", f"{1420.0 - 1023.5 * 2e-6:.9f}MHz")
    assert r.exit_code == 0, r.output + r.stderr
    doc = json.loads(r.stdout)
    assert doc["detected"], doc
    lo, hi = doc["candidate"]["period_interval_s"]
    assert lo <= P <= hi, doc["candidate"]


@pytest.mark.slow
def test_search_reaches_3x_lower_eirp_than_turboseti_on_a_setigen_background(tmp_path, turboseti_numpy2):
    """The issue's bar at one point (benchmarks/search_vs_turboseti.py measures the whole ladder):
    on a setigen background with RFI, the population at EIRP E is detected by the search at FAP
    0.05, while turboSETI (SNR 3 — it reports no in-band hit at all on 20 noise-only frames —,
    max_drift 0.5 Hz/s, one coarse channel) finds no in-band hit that is not an RFI hit of the
    uninjected file at 3 E, in the same setigen-written files."""
    sb = pytest.importorskip("search_backgrounds")
    pytest.importorskip("setigen")
    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    import search_vs_turboseti as cmp

    from workers.linkbudget import min_eirp

    shape = dict(sb.SHAPE)
    e1 = float(min_eirp(cmp.DIST_PC * cmp.PC, cmp.SEFD, 1.0, shape["dt"], shape["df"], cmp.NPOL))
    f_c = shape["fch1"] - (shape["fchans"] / 2 - 0.5) * shape["df"]
    half = sb.SPAN_HZ * 1.05
    fr, bp = sb.frame(0, rfi=True)
    base = np.array(fr.data)
    fr.save_h5(str(tmp_path / "bg.h5"))
    rfi = cmp.in_band(cmp.turbo_hits(tmp_path / "bg.h5", tmp_path, 3.0), f_c, half)
    snr1 = cmp.population(0, shape)[:, ::-1] * (fr.noise_std * bp)[None, :]
    for k, (e, want_search, want_turbo) in enumerate(((2 * e1, True, None), (6 * e1, None, False))):
        fr.data = base + snr1 * e
        p = tmp_path / f"inj{k}.h5"
        fr.save_h5(str(p))
        if want_search is not None:
            assert (cmp.technomap_fap(p, 19) <= 0.05) is want_search
        if want_turbo is not None:
            assert bool(cmp.in_band(cmp.turbo_hits(p, tmp_path, 3.0), f_c, half, rfi)) is want_turbo
