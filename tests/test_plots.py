"""Figures of paper Figs. 1, 2, 4 (left), 5 and 7, and the coastline data behind them."""
import struct

import numpy as np
import pytest

from workers.geometry import los_coordinate, sub_observer_latitude
from workers.plots import coastlines
from workers.plots.globe import (plot_visibility_globe, project, sub_observer_phase,
                                 visibility_segments)
from workers.plots.maps import map_correlation, plot_city_map, plot_map, plot_map_comparison
from workers.plots.power_spectrum import plot_power_spectrum


def png_size(path):
    """(width, height) from the IHDR chunk; fails unless the file is a PNG."""
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def red_pixels(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    return int(np.sum((img[..., 0] > 0.9) & (img[..., 1] < 0.15) & (img[..., 2] < 0.15)))


# ---------------------------------------------------------------- coastlines / land mask

LAND = [(23, 10, "Sahara"), (40, -100, "Kansas"), (-25, 135, "central Australia"),
        (-80, 0, "Antarctica"), (60, 100, "Siberia"), (-10, -55, "Amazonia"), (75, -40, "Greenland")]
SEA = [(0, -140, "central Pacific"), (30, -40, "North Atlantic"), (-30, 80, "Indian Ocean"),
       (-55, 0, "Southern Ocean"), (88, 0, "Arctic Ocean"), (-23, 10, "off Namibia")]


def test_known_land_and_sea_points():
    lat = [p[0] for p in LAND + SEA]
    lon = [p[1] for p in LAND + SEA]
    got = coastlines.is_land(lat, lon)
    assert got.shape == (len(lat),)
    expected = [True] * len(LAND) + [False] * len(SEA)
    wrong = [p[2] for p, g, e in zip(LAND + SEA, got, expected) if g != e]
    assert not wrong, f"misclassified: {wrong}"
    assert coastlines.is_land(23.0, 10.0) is True  # scalar in, bool out
    # longitude wraps: 190° E is 170° W (central Pacific)
    assert coastlines.is_land(0.0, 220.0) is False


def test_land_fraction_is_earths():
    lat, lon, frac = coastlines.land_fraction(1.0)
    assert frac.shape == (180, 360) and np.all(np.diff(lat) > 0) and np.all(np.diff(lon) > 0)
    w = np.cos(np.radians(lat))[:, None]
    area_fraction = float(np.sum(w * frac) / np.sum(w * np.ones_like(frac)))
    assert 0.28 < area_fraction < 0.30  # 29 % of the Earth's surface is land
    # coarser grids are block averages of finer ones
    _, _, f05 = coastlines.land_fraction(0.5)
    np.testing.assert_allclose(f05.reshape(180, 2, 360, 2).mean(axis=(1, 3)), frac, atol=1e-12)


def test_coastlines_lie_on_land_sea_boundaries():
    segs = coastlines.coastline_segments(0.5)
    assert len(segs) > 50
    pts = np.concatenate(segs)[::10]
    assert np.all(np.abs(pts[:, 1]) <= 90) and np.all(np.abs(pts[:, 0]) <= 180.5)
    # within ±0.8° of every sampled vertex, the 0.05° mask has both land and sea
    d = np.arange(-0.8, 0.80001, 0.05)
    dlon, dlat = np.meshgrid(d, d)
    lat = np.clip(pts[:, 1, None] + dlat.ravel(), -90, 90)
    lon = pts[:, 0, None] + dlon.ravel()
    land = coastlines.is_land(lat, lon)
    both = land.any(axis=1) & (~land).any(axis=1)
    assert both.all(), f"{np.sum(~both)} of {both.size} coastline vertices are far from a coast"
    # and the interior of continents / oceans carries no coastline
    assert not np.any(np.hypot(pts[:, 1] - 23, pts[:, 0] - 10) < 5)  # Sahara
    assert not np.any(np.hypot(pts[:, 1] - 0, pts[:, 0] + 140) < 5)  # Pacific


def test_coastlines_cached_and_read_only():
    a, b = coastlines.coastline_segments(0.5), coastlines.coastline_segments(0.5)
    assert a is not b and all(x is y for x, y in zip(a, b))
    with pytest.raises(ValueError):
        a[0][0, 0] = 1.0


@pytest.mark.parametrize("bad", [0.33, 0.0, -0.5, 7.0, 0.07])
def test_resolution_validated(bad):
    with pytest.raises(ValueError, match="resolution_deg"):
        coastlines.land_fraction(bad)


def test_is_land_rejects_bad_latitude():
    with pytest.raises(ValueError, match="lat"):
        coastlines.is_land(91.0, 0.0)


# ---------------------------------------------------------------- visibility geometry

@pytest.mark.parametrize("tilt,azimuth", [(0, 0), (30, 0), (20, 40), (60, -120)])
@pytest.mark.parametrize("cm", [0.0, -30.0, -60.0, 150.0])
def test_central_meridian_faces_observer(cm, tilt, azimuth):
    phase = sub_observer_phase(cm, tilt, azimuth)
    lat0 = sub_observer_latitude(np.radians(tilt), np.radians(azimuth))
    assert los_coordinate(lat0, np.radians(cm), phase, np.radians(tilt), np.radians(azimuth)) == pytest.approx(1.0)
    if tilt == 0 and azimuth == 0:
        assert phase == pytest.approx(-np.radians(cm))  # README: sub-observer lon = −Ωt


@pytest.mark.parametrize("cm", [0.0, -30.0, -60.0])
def test_segments_sit_at_the_limb_inside_the_beam(cm):
    gamma = 20.0
    arcs = visibility_segments(cm, gamma)
    sin_g = np.sin(np.radians(gamma))
    assert arcs
    for arc in arcs:
        xi = los_coordinate(np.radians(arc.lat_deg), np.radians(arc.lon_deg), np.radians(-cm))
        np.testing.assert_allclose(xi, arc.xi, atol=1e-12)
        assert xi.min() > -1e-9 and xi.max() < sin_g + 1e-9
        assert abs(xi).min() < 1e-6  # every arc touches the limb (ξ = 0)
        if arc.side != "both":  # 90° from the central meridian, on its own side
            limb = cm - 90.0 if arc.side == "rising" else cm + 90.0
            assert np.min(np.abs(arc.lon_deg - limb)) < 1e-6
            y, _ = project(arc.lat_deg, arc.lon_deg, cm)
            assert np.all(np.sign(y) == (-1 if arc.side == "rising" else 1))  # west limb left


def test_arcs_lengthen_with_latitude():
    gamma = 20.0
    arcs = visibility_segments(-30.0, gamma, lat_step_deg=10.0)
    rising = {a.lat_deg: a for a in arcs if a.side == "rising"}
    setting = {a.lat_deg: a for a in arcs if a.side == "setting"}
    lats = sorted(l for l in rising if 0 <= l <= 60)
    spans = [rising[l].span_deg for l in lats]
    lengths = [rising[l].length_rad for l in lats]
    assert np.all(np.diff(spans) > 0) and np.all(np.diff(lengths) > 0)  # paper Fig. 2 caption
    for l in lats:  # analytic: cos α cos ψ ∈ [0, sin γ] → Δψ = asin(sin γ / cos α)
        expect = np.degrees(np.arcsin(np.sin(np.radians(gamma)) / np.cos(np.radians(l))))
        assert rising[l].span_deg == pytest.approx(expect, abs=1e-3)
        assert setting[l].span_deg == pytest.approx(expect, abs=1e-3)
        assert rising[-l].span_deg == pytest.approx(expect, abs=1e-3)  # N–S symmetric
    # at 80° (cos α < sin γ) the whole near half of the parallel is in the beam
    assert [a.side for a in arcs if a.lat_deg == 80.0] == ["both"]
    assert [a.span_deg for a in arcs if a.lat_deg == 80.0] == [pytest.approx(180.0, abs=1e-3)]


def test_narrow_beam_scales_arcs():
    wide = {a.lat_deg: a.span_deg for a in visibility_segments(0, 20.0) if a.side == "rising"}
    narrow = {a.lat_deg: a.span_deg for a in visibility_segments(0, 2.9) if a.side == "rising"}
    assert narrow[0.0] == pytest.approx(2.9, abs=1e-3) and wide[0.0] == pytest.approx(20.0, abs=1e-3)


def test_tilt_toward_observer_hides_the_far_south():
    arcs = visibility_segments(0.0, 20.0, tilt_deg=30.0)
    lats = {a.lat_deg for a in arcs}
    assert min(lats) >= -60.0  # poleward of 60° S never faces the observer
    assert {60.0, 70.0} <= lats  # high northern latitudes graze the limb (20° schematic beam)
    for arc in arcs:
        assert arc.xi.min() > -1e-9 and arc.xi.max() < np.sin(np.radians(20)) + 1e-9
    # the north pole is on the visible disk, 30° from the top of the limb
    y, z = project(90.0, 0.0, 0.0, 30.0)
    assert y == pytest.approx(0.0, abs=1e-12) and z == pytest.approx(np.cos(np.radians(30)))


def test_project_hides_far_side():
    y, z = project([0, 0, 0], [0, 180, 90], 0.0)
    assert np.isfinite(y[0]) and np.isnan(y[1]) and y[2] == pytest.approx(1.0)


def test_visibility_rejects_bad_beam():
    with pytest.raises(ValueError, match="beam_width_deg"):
        visibility_segments(0.0, 0.0)


# ---------------------------------------------------------------- figures

def test_visibility_globe_figure(tmp_path):
    out = plot_visibility_globe(tmp_path / "fig2.png")
    assert out == tmp_path / "fig2.png"
    assert png_size(out) == (1638, 533)
    assert red_pixels(out) > 1000  # the segments were drawn
    one = plot_visibility_globe(tmp_path / "fig4.png", central_meridians=(0.0,), tilt_deg=30.0)
    assert png_size(one) == (650, 637)


def test_city_map_figure(tmp_path):
    rng = np.random.default_rng(0)
    lat, lon = rng.uniform(-60, 70, 300), rng.uniform(-180, 180, 300)
    pop = rng.uniform(1e5, 2e7, 300)
    out = plot_city_map(lat, lon, pop, tmp_path / "fig1.png")
    assert png_size(out) == (1320, 708)
    with pytest.raises(ValueError, match="equal"):
        plot_city_map(lat, lon[:-1], pop, tmp_path / "bad.png")


def test_map_figures(tmp_path):
    lat = np.linspace(-89, 89, 90)
    lon = np.linspace(1, 359, 180)  # 0–360 longitudes are wrapped
    la, lo = np.meshgrid(np.radians(lat), np.radians(lon), indexing="ij")
    truth = np.cos(la) ** 2 * (1 + np.cos(lo))
    out = plot_map(lat, lon, truth, tmp_path / "m.png", title="map", units="sr⁻¹")
    assert png_size(out) == (1152, 588)
    out2 = plot_map(lat, lon, truth, tmp_path / "ms.png", title="map", units="sr⁻¹",
                    sigma=0.1 + 0 * truth)
    assert png_size(out2) == (1152, 1176)
    out3 = plot_map_comparison(truth, truth[::-1], lat, lon, tmp_path / "c.png", units="sr⁻¹")
    assert png_size(out3) == (1760, 473)
    with pytest.raises(ValueError, match="n_lat, n_lon"):
        plot_map(lat, lon, truth.T, tmp_path / "bad.png", title="x", units="")


def test_map_correlation():
    lat = np.linspace(-80, 80, 9)
    a = np.random.default_rng(1).normal(size=(9, 12))
    assert map_correlation(a, a, lat) == pytest.approx(1.0)
    assert map_correlation(a, -2 * a + 3, lat) == pytest.approx(-1.0)


def drawn_mesh(monkeypatch, draw):
    """Run ``draw()`` with ``plt.close`` disabled; return the figure's one QuadMesh (the plotted array)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import QuadMesh

    before = set(plt.get_fignums())
    with monkeypatch.context() as mp:
        mp.setattr(plt, "close", lambda *a, **k: None)
        draw()
    (num,) = set(plt.get_fignums()) - before
    fig = plt.figure(num)
    meshes = [c for c in fig.axes[0].collections if isinstance(c, QuadMesh)]  # axes[1] is the colour bar
    plt.close(fig)
    assert len(meshes) == 1
    return meshes[0]


def test_power_spectrum_figure(tmp_path, monkeypatch):
    """Outside reference: a single Y_32 (+ its m = −2 partner) seen by the θ = 0 delta model,
    whose spectrogram is paper Eq. 12 typed in with scipy's lpmv (test_inversion_analytic), so
    |P̃(mΩ, u)|² is |a_32 K_32(u)|²/(W Δu)² on the m = 2 row and 0 on every other row. The
    test reads the array and the cell edges the figure actually draws, not numpy's FFT."""
    from test_inversion_analytic import eq12_spectrogram, k_lm_channels
    from workers.emission import DeltaModel
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.harmonics import lm_index, n_coeffs
    from workers.inversion.analytic import power_spectrum

    planet, lmax, W = Planet(), 4, DeltaModel().equivalent_width
    freqs = FrequencyGrid.symmetric(2e-6, 120)
    times = TimeGrid.rotations(planet.period, 48)
    alm = np.zeros(n_coeffs(lmax), complex)
    a = 0.4 + 0.3j
    alm[lm_index(3, 2)], alm[lm_index(3, -2)] = a, np.conj(a)
    d = eq12_spectrogram(alm, lmax, planet, W, times, freqs)
    expect = np.zeros((lmax + 1, freqs.n))
    expect[2] = np.abs(a * k_lm_channels(3, 2, planet.doppler_span, freqs, W)) ** 2 / (W * freqs.step) ** 2
    ps = power_spectrum(d, times, freqs, planet, DeltaModel(), lmax)
    m = np.arange(lmax + 1)
    out = tmp_path / "fig5.png"
    mesh = drawn_mesh(monkeypatch, lambda: plot_power_spectrum(ps, m, freqs.centers, out))
    assert png_size(out) == (920, 690)
    drawn = np.asarray(mesh.get_array()).reshape(lmax + 1, freqs.n)
    floor = expect.max() * 1e-6  # the log scale shows 6 decades below the peak
    np.testing.assert_allclose(drawn, np.maximum(expect, floor), rtol=1e-7, atol=1e-6 * floor)
    xy = mesh.get_coordinates()
    np.testing.assert_allclose(xy[0, :, 0], freqs.edges / 1e-6, rtol=1e-9, atol=1e-12)  # columns: Δf/f0 in 1e-6
    np.testing.assert_allclose(xy[:, 0, 1], np.arange(lmax + 2) - 0.5)  # rows: m = 0..lmax
    # complex P̃ straight from numpy's ifft (all m, negative ones included, unsorted, channels
    # descending): squared, m < 0 and m > m_max dropped, rows sorted; time bins attenuate row m by sinc(m/48)
    p_tilde = np.fft.ifft(d, axis=0)[:, ::-1] / (W * freqs.step)
    mm = np.fft.fftfreq(times.n, 1.0 / times.n).astype(int)
    mesh = drawn_mesh(monkeypatch, lambda: plot_power_spectrum(p_tilde, mm, freqs.centers[::-1], tmp_path / "lin.png",
                                                              log=False, m_max=3))
    sinc2 = np.sinc(np.arange(4) / times.n)[:, None] ** 2
    np.testing.assert_allclose(np.asarray(mesh.get_array()).reshape(4, freqs.n), expect[:4] * sinc2,
                               rtol=1e-7, atol=1e-9 * expect.max())
    power = np.abs(p_tilde) ** 2
    with pytest.raises(ValueError, match="n_harmonic, n_frequency"):
        plot_power_spectrum(power.T, mm, freqs.centers, tmp_path / "bad.png")
    with pytest.raises(ValueError, match="non-negative"):
        plot_power_spectrum(-power, mm, freqs.centers, tmp_path / "bad.png")
