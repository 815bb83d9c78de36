"""Catalog integrity: sources for every value, ranges, unique names, physical consistency."""
import csv
import math
from importlib import resources

import astropy.units as u
import pytest
from astropy.constants import G

from mission import catalogs as cat

REQUIRED_TELESCOPES = ["SKA1-Mid", "SKA2", "ngVLA", "MeerKAT", "GBT", "FAST", "Parkes", "VLA", "ATA",
                       "Effelsberg", "Arecibo", "IAR 30m", "MWA", "LOFAR"]
REQUIRED_TARGETS = ["Proxima Cen b", "Barnard's star b", "Ross 128 b", "GJ 1061 d", "Teegarden's Star b",
                    "YZ Ceti b", "GJ 273 b", "Lalande 21185 b", "Wolf 359 c", "tau Ceti e", "eps Eridani b",
                    "TRAPPIST-1 e"]


def _rows(name):
    text = resources.files("mission.catalogs").joinpath(name).read_text(encoding="utf-8")
    return list(csv.DictReader(text.splitlines()))


@pytest.mark.parametrize("filename, fields", [("telescopes.csv", cat.TELESCOPE_FIELDS),
                                              ("targets.csv", cat.TARGET_FIELDS)])
def test_every_value_has_source_or_estimate(filename, fields):
    rows = _rows(filename)
    assert rows
    for row in rows:
        for key, (_, _, optional) in fields.items():
            value, source = row[key].strip(), row[f"{key}_source"].strip()
            if value:
                assert source, f"{row['name']}: {key} has no source"
                float(value)
            else:
                assert optional, f"{row['name']}: {key} missing"
                assert source.startswith("unknown"), f"{row['name']}: empty {key} must say unknown"


def test_required_entries_present():
    assert [t.name for t in cat.telescopes()] == REQUIRED_TELESCOPES
    assert sorted(t.name for t in cat.targets()) == sorted(REQUIRED_TARGETS)


def test_names_unique_after_normalisation():
    for items in (cat.telescopes(), cat.targets()):
        seen = {}
        for it in items:
            for label in {cat.normalize_name(x) for x in (it.name, *it.aliases)}:
                assert label not in seen, f"{label} used by {seen[label]} and {it.name}"
                seen[label] = it.name


def test_telescope_ranges_and_units():
    for t in cat.telescopes():
        assert t.sefd.unit == u.Jy and 0 < t.sefd.value < 1e4
        assert 0.05 < t.sefd_freq.to_value(u.GHz) < 50
        assert -90 <= t.lat.to_value(u.deg) <= 90
        assert -180 <= t.lon.to_value(u.deg) < 360
        assert -100 < t.height.to_value(u.m) < 6000
        assert 0 <= t.min_elevation.to_value(u.deg) < 90
        assert t.channel is None or t.channel.to_value(u.Hz) > 0


def test_estimates_flagged():
    assert cat.get_telescope("SKA2").is_estimate("sefd_jy")
    assert all(t.is_estimate("rv_kms") for t in cat.targets())  # facts.md: rv_kms is E throughout
    assert not cat.get_telescope("GBT").is_estimate("sefd_jy")
    assert cat.get_telescope("GBT").channel.to_value(u.Hz) == pytest.approx(2.79)
    assert cat.get_telescope("arecibo").historical


def test_target_ranges():
    for t in cat.targets():
        assert 0 <= t.ra.to_value(u.deg) < 360
        assert -90 <= t.dec.to_value(u.deg) <= 90
        assert 1.0 < t.distance.to_value(u.pc) < 20  # all nearby stars
        assert abs(t.rv.to_value(u.km / u.s)) < 300
        assert t.period.to_value(u.day) > 0
        assert t.k is not None or (t.mp is not None and t.a is not None and t.mstar is not None)


@pytest.mark.parametrize("t", cat.targets(), ids=lambda t: t.name)
def test_kepler_third_law_and_semi_amplitude(t):
    # Independent truth: a^3 = G (M* + Mp) P^2 / (4 pi^2), and the circular-orbit reflex
    # K = (2 pi G / P)^(1/3) Mp sin i / (M* + Mp)^(2/3). Catalog values agree to a few %.
    m = (t.mstar + t.mp).to(u.kg)
    a = ((G * m * t.period**2 / (4 * math.pi**2)) ** (1 / 3)).to(u.AU)
    assert a.value == pytest.approx(t.a.to_value(u.AU), rel=0.03)
    k = ((2 * math.pi * G / t.period) ** (1 / 3) * t.mp / m ** (2 / 3)).to(u.m / u.s)
    assert k.value == pytest.approx(t.k.to_value(u.m / u.s), rel=0.05)


def test_site_matches_evn_geocentric_position():
    # GBT's geocentric position in the EVN planner catalogue (the cited source).
    loc = cat.get_telescope("GBT").location
    x, y, z = (c.to_value(u.m) for c in loc.geocentric)
    assert math.dist((x, y, z), (882589.4102, -4924872.3416, 3943729.4062)) < 20  # 4-decimal rounding


@pytest.mark.parametrize("query, name", [("ska1 mid", "SKA1-Mid"), ("SKA1-MID", "SKA1-Mid"), ("murriyang", "Parkes"),
                                         ("green-bank", "GBT"), ("proxima-cen-b", "Proxima Cen b"),
                                         ("BARNARDS STAR B", "Barnard's star b"), ("trappist1e", "TRAPPIST-1 e"),
                                         ("Wolf 359", "Wolf 359 c")])
def test_lookup_is_insensitive(query, name):
    getter = cat.get_telescope if name in REQUIRED_TELESCOPES else cat.get_target
    assert getter(query).name == name


def test_unknown_name_lists_known():
    with pytest.raises(cat.UnknownNameError) as e:
        cat.get_telescope("Jodrell")
    assert isinstance(e.value, KeyError)
    assert "unknown telescope 'Jodrell'" in str(e.value) and "SKA1-Mid" in str(e.value) and "Arecibo" in str(e.value)
    with pytest.raises(KeyError, match="Proxima Cen b"):
        cat.get_target("Kepler-442 b")


def test_user_defined_telescope_round_trip():
    d = dict(name="My dish", sefd_jy=120.0, sefd_freq_ghz=1.42, lat_deg=52.0, lon_deg=-2.3, height_m=80.0,
             min_elevation_deg=10.0, channel_hz=1.0)
    t = cat.Telescope.from_dict(d)
    assert t.sefd == 120 * u.Jy and t.channel == 1 * u.Hz
    assert t.sources["sefd_jy"] == "user-defined"
    back = t.to_dict()
    assert {k: back[k] for k in d} == d
    assert cat.get_telescope(t) is t
    q = cat.Telescope.from_dict({**d, "sefd_jy": 0.12 * u.kJy, "height_m": "0.08 km"})
    assert q.sefd.to_value(u.Jy) == pytest.approx(120) and q.height.to_value(u.m) == pytest.approx(80)
    assert cat.Telescope.from_dict({**d, "channel_hz": None}).channel is None


@pytest.mark.parametrize("key, bad, match", [
    ("sefd_jy", -1.0, r"^sefd_jy: must be a positive finite flux density Jy, got -1.0 Jy"),
    ("sefd_jy", float("nan"), "^sefd_jy"), ("lat_deg", 95.0, r"^lat_deg: must be a latitude in \[-90, 90\]"),
    ("min_elevation_deg", 90.0, "^min_elevation_deg"), ("sefd_jy", "1.7 Hz", "^sefd_jy"),
    ("channel_hz", 0.0, "^channel_hz"),
])
def test_user_defined_telescope_bad_values(key, bad, match):
    d = dict(name="x", sefd_jy=1.0, sefd_freq_ghz=1.4, lat_deg=0, lon_deg=0, height_m=0, min_elevation_deg=5)
    d[key] = bad
    with pytest.raises(ValueError, match=match):
        cat.Telescope.from_dict(d)


def test_user_defined_telescope_missing_and_unknown_fields():
    with pytest.raises(ValueError, match="^lat_deg: is required"):
        cat.Telescope.from_dict(dict(name="x", sefd_jy=1.0, sefd_freq_ghz=1.4, lon_deg=0, height_m=0,
                                     min_elevation_deg=5))
    with pytest.raises(ValueError, match="^sefd: unknown telescope field"):
        cat.Telescope.from_dict(dict(name="x", sefd=1.0))


def test_visibility_geometry():
    ska = cat.get_telescope("SKA1-Mid")
    # culmination elevation 90 - |lat - dec|: a source at the site latitude passes the zenith
    assert ska.max_elevation(ska.lat).to_value(u.deg) == pytest.approx(90)
    assert ska.can_observe(cat.get_target("Proxima Cen b").dec)
    assert not cat.get_telescope("ngVLA").can_observe(cat.get_target("Proxima Cen b").dec)  # 90-96.8 < 0
    assert not cat.get_telescope("Arecibo").can_observe(-30 * u.deg)  # needs |18.3 - dec| <= 19.7


def test_dataclasses_frozen():
    t = cat.get_telescope("GBT")
    with pytest.raises(AttributeError):
        t.sefd = 1 * u.Jy
    with pytest.raises(TypeError):
        t.sources["sefd_jy"] = "x"
