"""Link-budget kernels against hand calculations and scaling identities (paper Eq. 17)."""
import math

import astropy.units as u
import numpy as np
import pytest

from workers import linkbudget as lb

JY = 1e-26  # W m^-2 Hz^-1, by definition of the jansky
LY = (1 * u.lyr).to_value(u.m)  # astropy's light-year, independent of lb.LIGHT_YEAR_M
BASE = dict(eirp_w=1e10, sefd_jy=1.7, snr=10.0, dt_s=300.0, dnu_hz=10.0)


def test_light_year_constant_matches_astropy():
    assert lb.LIGHT_YEAR_M == pytest.approx(LY, rel=1e-15)


def test_paper_d_max_hand_calculation():
    # d^2 = EIRP/(4 pi SNR SEFD) * sqrt(dt/dnu) = 1e10 / (4 pi * 10 * 1.7e-26) * sqrt(30)
    d2 = 1e10 / (4 * math.pi * 10 * 1.7e-26) * math.sqrt(30.0)
    assert d2 == pytest.approx(2.5639e34, rel=1e-4)  # written out by hand
    d = lb.max_distance(**BASE)
    assert d == pytest.approx(math.sqrt(d2), rel=1e-12)
    assert d / LY == pytest.approx(16.92, abs=0.01)


def test_paper_brightest_pixel_eirp_hand_calculation():
    # EIRP = 4 pi d^2 SNR SEFD sqrt(dnu/dt), d = 10 ly, SNR 5, dt 72 s, dnu 10 Hz
    d = 10 * LY
    expected = 4 * math.pi * d**2 * 5 * 1.7 * JY * math.sqrt(10 / 72)
    assert lb.min_eirp(d, 1.7, 5, 72, 10) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(3.563e9, rel=1e-3)


def test_paper_quotes_report_formula_not_quote():
    q = {x.name: x for x in lb.paper_quotes()}
    a = q["d_max_airport_radar"]
    assert a.paper_value == 38.0
    assert a.formula_value == pytest.approx(lb.max_distance(**BASE) / LY, rel=1e-12)
    assert a.ratio == pytest.approx(38.0 / a.formula_value)
    assert a.ratio == pytest.approx(2.245, abs=0.001)
    b = q["brightest_pixel_eirp"]
    assert b.paper_value == 7e8
    assert b.ratio == pytest.approx(7e8 / 3.563e9, rel=1e-3)
    # The quoted prefactor is equivalent to SNR ~ 2 in the formula (module docstring)
    assert lb.max_distance(1e10, 1.7, 2.0, 300, 10) / LY == pytest.approx(37.85, abs=0.05)


@pytest.mark.parametrize("name, exponent", [("eirp_w", 0.5), ("sefd_jy", -0.5), ("snr", -0.5),
                                            ("dt_s", 0.25), ("dnu_hz", -0.25)])
@pytest.mark.parametrize("factor", [0.1, 3.0, 1e4])
def test_scaling_identities(name, exponent, factor):
    d0 = lb.max_distance(**BASE)
    kw = dict(BASE)
    kw[name] *= factor
    assert lb.max_distance(**kw) / d0 == pytest.approx(factor**exponent, rel=1e-12)


@pytest.mark.parametrize("n_pol", [None, 1, 2])
def test_round_trips(n_pol):
    d = lb.max_distance(**BASE, n_pol=n_pol)
    e = lb.min_eirp(d, 1.7, 10.0, 300.0, 10.0, n_pol)
    assert e == pytest.approx(1e10, rel=1e-12)
    assert lb.max_distance(e, 1.7, 10.0, 300.0, 10.0, n_pol) == pytest.approx(d, rel=1e-12)
    assert lb.snr(1e10, d, 1.7, 300.0, 10.0, n_pol) == pytest.approx(10.0, rel=1e-12)


def test_snr_inverse_square():
    s1 = lb.snr(1e10, 1 * LY, 1.7, 300, 10)
    s3 = lb.snr(1e10, 3 * LY, 1.7, 300, 10)
    assert s1 / s3 == pytest.approx(9.0, rel=1e-12)


def test_conventions():
    paper = lb.max_distance(**BASE)
    assert lb.max_distance(**BASE, convention="paper") == paper
    assert lb.max_distance(**BASE, n_pol=1) == pytest.approx(paper, rel=1e-15)
    # n_pol = 2 doubles the noise samples: SNR x sqrt(2), d x 2^(1/4), EIRP_min / sqrt(2)
    assert lb.max_distance(**BASE, n_pol=2, convention="enriquez2017") / paper == pytest.approx(2**0.25)
    assert lb.min_eirp(LY, 1.7, 5, 72, 10, 2) / lb.min_eirp(LY, 1.7, 5, 72, 10) == pytest.approx(2**-0.5)
    with pytest.raises(ValueError, match="n_pol"):
        lb.max_distance(**BASE, convention="enriquez2017")
    with pytest.raises(ValueError, match="n_pol"):
        lb.max_distance(**BASE, n_pol=2, convention="paper")
    with pytest.raises(ValueError, match="convention"):
        lb.max_distance(**BASE, convention="seti")
    with pytest.raises(ValueError, match="n_pol"):
        lb.max_distance(**BASE, n_pol=3)


def test_broadcasting():
    eirps = np.array([1e8, 1e10])[None, :]
    sefds = np.array([1.7, 10.0])[:, None]
    d = lb.max_distance(eirps, sefds, 10, 300, 10)
    assert d.shape == (2, 2)
    assert d[1, 1] == pytest.approx(lb.max_distance(1e10, 10.0, 10, 300, 10))


def test_quantity_round_trip_units():
    # astropy does the unit algebra independently: EIRP/(SEFD) * sqrt(s/Hz) must be an area.
    eirp, sefd = u.Quantity("1e10W"), u.Quantity("1.7Jy")
    dt, dnu = u.Quantity("300s"), u.Quantity("10Hz")
    d2 = eirp / (4 * np.pi * 10 * sefd) * np.sqrt(dt / dnu)
    d_astropy = np.sqrt(d2).to(u.lyr)
    d = lb.max_distance(eirp.to_value(u.W), sefd.to_value(u.Jy), 10, dt.to_value(u.s), dnu.to_value(u.Hz))
    assert (d * u.m).to_value(u.lyr) == pytest.approx(d_astropy.value, rel=1e-12)
    assert (d * u.m).to_value(u.pc) == pytest.approx(5.189, abs=0.001)


def test_pixel_noise_sigma_matches_snr():
    # Independent derivation: a single pixel holding P power units is a channel-integrated
    # flux F = P * scale / (4 pi d^2); the noise on F is SEFD * dnu / sqrt(n_pol dnu dt).
    sefd, d, scale, dnu, dt = 1.7, 10 * LY, 1.0, 10.0, 72.0
    for n_pol in (1, 2):
        sigma_f = sefd * JY * dnu / math.sqrt(n_pol * dnu * dt)
        expected = sigma_f * 4 * math.pi * d**2 / scale
        sig = lb.pixel_noise_sigma(sefd, d, scale, dnu, dt, n_pol)
        assert sig == pytest.approx(expected, rel=1e-12)
        eirp = 3.3e9
        pixel = eirp / scale  # source of EIRP E occupying one pixel
        assert pixel / sig == pytest.approx(lb.snr(eirp, d, sefd, dt, dnu, n_pol), rel=1e-12)


def test_eirp_scale_for_snr_gives_brightest_pixel_sigma():
    peak, snr = 2.5e7, 5.0  # e.g. persons in the brightest pixel
    scale = lb.eirp_scale_for_snr(peak, snr, 1.7, 10 * LY, 72, 10)
    assert lb.pixel_noise_sigma(1.7, 10 * LY, scale, 10, 72) == pytest.approx(peak / snr, rel=1e-12)
    assert scale * peak == pytest.approx(lb.min_eirp(10 * LY, 1.7, 5, 72, 10), rel=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "abc", [1.0, -2.0]])
def test_bad_input_names_argument(bad):
    with pytest.raises(ValueError, match=r"^sefd_jy: must be a positive finite flux density in Jy"):
        lb.max_distance(1e10, bad, 10, 300, 10)
    with pytest.raises(ValueError, match=r"^distance_m:"):
        lb.min_eirp(bad, 1.7, 10, 300, 10)
    with pytest.raises(ValueError, match=r"^power_unit_eirp_w:"):
        lb.pixel_noise_sigma(1.7, LY, bad, 10, 72)
