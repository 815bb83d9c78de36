"""Map outputs that say when they are wrong (issue 25 items 2, 5 and 6b).

Outside references: the truth a_lm of the city catalogue from ``scipy.special.sph_harm_y``
(tests/references.py, not the project's harmonics); the never-seen latitudes by brute force
over the rotation with numpy unit vectors (not the closed form under test); the caps'
share of |Y_lm|² by ``scipy.integrate.quad`` of ``sph_harm_y``.

A constrained set passes when it correlates ≥ 0.8 with the truth or its real components
cover (≥ 60 % within 1σ and ≥ 90 % within 2σ); an empty set passes only with a warning
saying why. Before this change (same grids, seed 3, lmax 10): tilt 85° noise-free marked 18
modes constrained correlating 0.08 (a_00 3,800× the truth, τ² = 3.7e25), 8 at SNR 50
correlating −0.03; tilt 75° 30 / 24 modes correlating −0.56 / 0.13; tilt 60° flagged a_00
constrained at 0.51 / 0.64 × the truth (z = −1.9 / −2.8).
"""
import math

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.integrate import quad
from scipy.special import sph_harm_y

from mission.cli import main
from references import catalogue_alm
from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.inversion import invert_regularized
from workers.inversion.conditioning import cap_projections, never_seen_caps, sub_observer_latitude
from workers.noise import add_noise, brightest_pixel_sigma
from workers.spectrogram import synthesize_catalog
from workers.transmitters import cities

FREQS = FrequencyGrid.symmetric(2e-6, 600)
GAMMA = math.radians(2.9)


def _lm(lmax):
    l = np.concatenate([[ll] * (2 * ll + 1) for ll in range(lmax + 1)])
    return l, np.concatenate([np.arange(-ll, ll + 1) for ll in range(lmax + 1)])


def _city_map(tilt_deg, snr, lmax=10, n_times=1200, seed=3):
    tx, model = cities(), HorizonBeam()
    planet = Planet(tilt=math.radians(tilt_deg))
    times = TimeGrid.rotations(planet.period, n_times)
    clean = synthesize_catalog(tx, model, planet, times, FREQS)
    sig = brightest_pixel_sigma(clean, snr) if snr else None
    d = add_noise(clean, sig, seed) if snr else clean
    r = invert_regularized(d, times, FREQS, planet, model, lmax, noise_sigma=sig, caps_mean=True)  # as `invert`
    return r, catalogue_alm(tx, lmax)


def _judge(r, T):
    """(n constrained, correlation over constrained l >= 1, 1σ and 2σ coverage of their real
    components, σ of one real component = alm_sigma/√2 for m > 0 as in test_inversion_high_snr)."""
    l, m = _lm(r.lmax)
    c = r.constrained & (m >= 0)
    s = np.where(m == 0, r.alm_sigma, r.alm_sigma / np.sqrt(2))
    z = np.abs(np.concatenate([((r.alm - T).real / s)[c], ((r.alm - T).imag / s)[c & (m > 0)]]))
    sel = c & (l >= 1)
    w = np.where(m == 0, 1.0, 2.0)[sel]
    a, t = r.alm[sel], T[sel]
    den = math.sqrt(np.sum(w * abs(a) ** 2) * np.sum(w * abs(t) ** 2))
    corr = float(np.sum(w * (a * np.conj(t)).real) / den) if den > 0 else float("nan")
    return int(np.count_nonzero(r.constrained)), corr, (float(np.mean(z < 1)), float(np.mean(z < 2))) if z.size else None


def _assert_trustworthy(r, T, label):
    n, corr, cover = _judge(r, T)
    if n == 0:
        assert r.info["warnings"] and "no mode is constrained" in r.info["warnings"][0], (label, r.info)
        return
    covers = cover is not None and cover[0] >= 0.6 and cover[1] >= 0.9
    assert corr >= 0.8 or covers, (label, n, corr, cover)


def test_pole_on_axis_marks_nothing_and_says_why():
    """Tilt 85°: the horizon beam only ever sees −5°…+7.9°; before, 18 modes were
    "constrained" (correlation 0.08, τ² = 3.7e25). Now τ² is held to the data's amplitudes,
    sits at that bound, and no mode is constrained, with the reason in a warning."""
    r, T = _city_map(85, None)
    assert not r.constrained.any()
    assert r.info["tau2_bounded"] and r.regularization < 1e18
    w = r.info["warnings"][0]
    assert "no mode is constrained" in w and "south of -5.0 deg" in w and "north of +7.9 deg" in w


def test_tilt_60_mean_not_constrained_at_a_wrong_value():
    """Tilt 60°, SNR 50: 48 % of the sphere is never seen (south of −30°, north of +32.9°).
    Before: a_00 constrained at 0.64 × the truth, z = −2.8. Now the caps' unknown mean
    brightness is in the zonal modes' σ: a_00 is unconstrained and within 2σ."""
    r, T = _city_map(60, 50)
    assert not r.constrained[0]
    assert abs(r.alm[0].real - T[0].real) < 2 * r.alm_sigma[0]
    assert r.info["unseen_fraction"] == pytest.approx(0.478, abs=0.002)
    _assert_trustworthy(r, T, "tilt 60, SNR 50")


@pytest.mark.parametrize("tilt_deg, azimuth_deg", [(30, 0), (60, 0), (85, 0), (150, 180), (20, 120)])
def test_never_seen_caps_match_brute_force(tilt_deg, azimuth_deg):
    """Closed form (conditioning.never_seen_caps) against a scan of the rotation: a latitude is
    seen when ξ = n·ô enters the horizon beam's [0, sin γ] at some rotation phase."""
    tilt, az = math.radians(tilt_deg), math.radians(azimuth_deg)
    s = sub_observer_latitude(tilt, az)
    caps = never_seen_caps(s, HorizonBeam().support)
    lats = np.radians(np.arange(-89.75, 90, 0.5))
    psi = np.linspace(0, 2 * np.pi, 7201)
    # observer direction at sub-observer latitude s; sources rotate in longitude
    obs = np.array([math.cos(s), 0.0, math.sin(s)])
    n = np.stack([np.cos(lats)[:, None] * np.cos(psi), np.cos(lats)[:, None] * np.sin(psi),
                  np.broadcast_to(np.sin(lats)[:, None], (lats.size, psi.size))])
    xi = np.tensordot(obs, n, axes=1)
    seen = np.any((xi >= 0) & (xi <= math.sin(GAMMA)), axis=1)
    in_cap = np.zeros(lats.size, bool)
    for b0, b1, _ in caps:
        in_cap |= (lats > b0) & (lats < b1)
    assert np.array_equal(~seen, in_cap), np.degrees(lats[~seen ^ in_cap])


def test_cap_projections_against_quad():
    """u_lm = ∫_caps |Y_lm|² dΩ and ∫_caps Y_l0 dΩ against scipy quad of sph_harm_y (tilt 60°)."""
    caps = never_seen_caps(math.radians(60), HorizonBeam().support)
    u, y0 = cap_projections(6, caps)
    for l, m in [(0, 0), (2, 0), (3, 2), (6, 6), (5, 1)]:
        ref = sum(2 * math.pi * quad(lambda b: abs(sph_harm_y(l, m, math.pi / 2 - b, 0.0)) ** 2 * math.cos(b),
                                     b0, b1)[0] for b0, b1, _ in caps)
        assert u[l * l + l + m] == pytest.approx(ref, abs=1e-10)
    for l in range(7):
        ref = sum(2 * math.pi * quad(lambda b: sph_harm_y(l, 0, math.pi / 2 - b, 0.0).real * math.cos(b), b0, b1)[0]
                  for b0, b1, _ in caps)
        assert y0[l] == pytest.approx(ref, abs=1e-10)


def test_invert_says_plainly_when_nothing_is_constrained(tmp_path):
    """SNR 1: the report said "mode correlation nan" beside an effective rank of 116. Now a
    warning says what is (not) constrained, and neither the text, the JSON nor the attrs hold NaN."""
    import json

    import xarray as xr

    s = tmp_path / "s.zarr"
    r = CliRunner().invoke(main, ["simulate", "--out", str(s), "--snr", "1", "--seed", "3", "--tilt", "30deg",
                                  "--times", "240", "--channels", "200"])
    assert r.exit_code == 0, r.output
    out = tmp_path / "m.zarr"
    r = CliRunner().invoke(main, ["invert", str(s), "--lmax", "10", "--out", str(out), "--grid", "19x36",
                                  "--format", "json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    text = "\n".join(doc["report"])
    assert "nan" not in text.lower()
    assert doc["warnings"] and ("no mode is constrained" in doc["warnings"][0]
                                or "only the mean brightness a_00 is constrained" in doc["warnings"][0])
    ds = xr.open_zarr(out, consolidated=False)
    assert ds.attrs["warning"] == "; ".join(doc["warnings"])
    assert not any(isinstance(v, float) and math.isnan(v) for v in ds.attrs.values())


@pytest.mark.slow
@pytest.mark.parametrize("snr", [None, 50], ids=["noise-free", "snr50"])
def test_tilt_sweep_constrained_sets_are_right_or_flagged(snr):
    """tilt ∈ {0, 30, 60, 75, 85, 150, 180}° (150/180 retrograde), lmax 10, seed 3. Measured
    after (noise-free / SNR 50; n constrained, correlation, 1σ / 2σ coverage): 0°: 66, 1.00 /
    0.999; 30°: 114, 0.989; 60°: 42 / 40, 0.90 / 0.97; 75°, 85°: none, flagged; 150° as 30°;
    180° as 0°."""
    for tilt in (0, 30, 60, 75, 85, 150, 180):
        r, T = _city_map(tilt, snr)
        _assert_trustworthy(r, T, f"tilt {tilt}, snr {snr}")
        if tilt in (75, 85):
            assert not r.constrained.any()


@pytest.mark.slow
@pytest.mark.parametrize("snr", [None, 200], ids=["noise-free", "snr200"])
def test_structure_above_the_fit_degree_is_in_sigma(snr):
    """Tilt 30°, lmax 20 (fitted at L = 48): the structure above L was left out of σ, and the
    constrained components covered 59 / 80 % (noise-free) and 60 / 80 % (SNR 200) within 1σ / 2σ.
    With the geometric tail of :func:`workers.inversion.fit_degree.truncation_tail`: 67 / 89 %
    and 66 / 89 %."""
    r, T = _city_map(30, snr, lmax=20)
    n, corr, (c1, c2) = _judge(r, T)
    assert n > 300 and corr > 0.95
    assert 0.60 <= c1 <= 0.78 and c2 >= 0.87, (c1, c2)
    assert r.info["sigma_tail_factor"] > 1


def test_long_time_bins_warn_that_sigma_under_covers():
    """1-h bins (24 per rotation, longer than the 11.6-min limb crossing): 34 / 59 % within
    1σ / 2σ at tilt 30°, lmax 10; the map says so (a warning and ``coverage_notes``)."""
    r, _ = _city_map(30, None, n_times=24)
    notes = r.info["coverage_notes"]
    long_bins = [n for n in notes if "longer than a limb crossing" in n]
    assert long_bins and long_bins[0] in r.info["warnings"]


def test_low_snr_shrinkage_warns_and_snr_50_does_not():
    """Validation matrix (issue 25): at SNR 5 the prior still holds the constrained modes (median
    posterior/prior variance ≈ 0.36) and σ under-covers the city map against the sph_harm_y truth
    (55 % / 88 % at tilt 0 on 600 bins); the map says so. At SNR 50 it covers and stays silent."""
    r, T = _city_map(0, 5, n_times=600)
    cov = _judge(r, T)[2]
    assert cov[1] < 0.9  # the flag is earned: the outside truth shows the under-coverage
    assert any("prior still holds" in w for w in r.info["warnings"]), r.info["warnings"]
    assert r.info["median_variance_ratio"] >= 0.2
    r, T = _city_map(0, 50, n_times=600)
    assert _judge(r, T)[2][1] >= 0.9
    assert not any("prior still holds" in w for w in r.info["warnings"])


def test_channels_limiting_the_internal_degree_warn():
    """16 channels over ±2e-6 (6 inside ±B/2 per side): the internal degree stops at 11, the
    evidence takes all of it, and σ under-covers (44 % / 70 % at SNR 50, sph_harm_y truth); the
    map says so, and the default grid (internal degree 48) does not."""
    tx, model = cities(), HorizonBeam()
    planet = Planet()
    times = TimeGrid.rotations(planet.period, 600)
    coarse = FrequencyGrid.symmetric(2e-6, 16)
    clean = synthesize_catalog(tx, model, planet, times, coarse)
    sig = brightest_pixel_sigma(clean, 50)
    r = invert_regularized(add_noise(clean, sig, 3), times, coarse, planet, model, 10, noise_sigma=sig)
    assert r.info["fit_lmax"] == 11
    assert _judge(r, catalogue_alm(tx, 10))[2][1] < 0.9
    assert any("the most its time bins and channels resolve" in w for w in r.info["warnings"])
    r, _ = _city_map(0, 50, n_times=600)
    assert not any("the most its time bins and channels resolve" in w for w in r.info["warnings"])
