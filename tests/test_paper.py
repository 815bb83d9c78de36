"""`technomap paper --quick`: the report's numbers against closed forms, the figures, bad input.

Every expected value is derived here from physical inputs (R, the sidereal day, c, γ and the
paper's stated parameters), never read from the code.
"""
import json
import math
import re
import struct

import numpy as np
import pytest
from click.testing import CliRunner

from mission.cli import main

# Physical inputs (the paper's Earth: mean radius 6371 km; sidereal day; exact c; γ = 2.9°)
R = 6371.0e3  # m
P = 86164.0905  # s
C = 299_792_458.0  # m/s
OMEGA = 2 * math.pi / P
GAMMA = math.radians(2.9)
B = R * OMEGA / C
LY = 299_792_458.0 * 365.25 * 86400.0  # IAU light-year, m
JY = 1e-26
# The paper's spectrogram grid: 1200 × 600 pixels over ±2e-6 and one rotation
DU = 4e-6 / 600


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "figs"
    r = CliRunner().invoke(main, ["paper", "--out", str(out), "--quick"])
    assert r.exit_code == 0, r.output
    report = json.loads((out / "report.json").read_text())
    return out, report, r.output


def q(report, key):
    rows = {row["key"]: row for row in report["quotes"]}
    return rows[key]


def d_max_ly(eirp, sefd_jy, snr, dt, dnu):
    """Paper Eq. 17 as written: d = sqrt(EIRP/(4π SNR SEFD) · sqrt(Δt/Δν))."""
    return math.sqrt(eirp / (4 * math.pi * snr * sefd_jy * JY) * math.sqrt(dt / dnu)) / LY


def eirp_min(d_ly, sefd_jy, snr, dt, dnu):
    """Paper Eq. 17 solved for EIRP."""
    return 4 * math.pi * (d_ly * LY) ** 2 * snr * sefd_jy * JY * math.sqrt(dnu / dt)


def rising_hour(lon_deg):
    """Axis ⟂ line of sight: the rising limb sits at longitude −90° − Ω t."""
    return ((-90.0 - lon_deg) % 360.0) / 360.0 * P / 3600.0


CLOSED_FORMS = {
    # key: (expected value in the report's unit, relative tolerance)
    "equatorial_speed": (R * OMEGA, 1e-9),                              # m/s, ≈ 464.6
    "max_fractional_offset": (B, 1e-9),                                 # ≈ 1.5497e-6
    "dwell_per_crossing": (GAMMA / OMEGA / 60.0, 1e-9),                 # min, ≈ 11.57
    "rise_to_set": (P / 2 / 3600.0, 1e-9),                              # h
    "rotation_period": (P / 3600.0, 1e-12),                             # h
    "time_bin": (P / 1200, 1e-12),                                      # s, ≈ 71.80
    "pixel_lon": (2 * math.pi * R / 1200 / 1e3, 1e-9),                  # km, ≈ 33.36
    "pixel_lat_rows": (math.pi * R / 600 / 1e3, 1e-9),                  # km, ≈ 33.36
    "pixel_lat_channel_mean": (math.pi / 2 * C * DU / OMEGA / 1e3, 1e-9),  # km, ≈ 43.0 (R cancels)
    "pixel_lat_50km_latitude": (math.degrees(math.asin(C * DU / OMEGA / 50e3)), 1e-9),  # ≈ 33°
    "pixel_area": (2 * math.pi * R / 1200 * (math.pi / 2) * C * DU / OMEGA / 1e6, 1e-9),  # km²
    "limb_strip_length": (R * GAMMA / 1e3, 1e-6),                       # km, ≈ 322.5
    "limb_strip_area": (R * GAMMA / 1e3 * 50.0, 1e-6),                  # km²
    "d_max_airport_radar": (d_max_ly(1e10, 1.7, 10, 300, 10), 1e-9),    # ≈ 16.9 ly
    "stars_within_d_max": (500 * (d_max_ly(1e10, 1.7, 10, 300, 10) / 38.0) ** 3, 1e-9),
    "brightest_pixel_eirp": (eirp_min(10, 1.7, 5, 72, 10), 1e-9),       # ≈ 3.6e9 W
    "tv_equivalents": (eirp_min(10, 1.7, 5, 72, 10) / 1e6, 1e-9),
    "airport_radar_fraction": (100 * eirp_min(10, 1.7, 5, 72, 10) / 1e10, 1e-9),  # %
    "offset_90w_t0": (B, 1e-9),
    "desert_gap_offset": (B * math.cos(math.radians(20)), 1e-9),
    "tokyo_rising": (rising_hour(139.7), 1e-9),
    "india_rising": (rising_hour(77.2), 1e-9),
    "sahara_rising": (rising_hour(10.0), 1e-9),
    "brazil_rising": (rising_hour(-34.8), 1e-9),
}

PAPER_VALUES = {
    "equatorial_speed": 470.0, "max_fractional_offset": 1.6e-6, "dwell_per_crossing": 12.0,
    "time_bin": 86400 / 1200, "pixel_lon": 33.0, "pixel_lat_rows": 50.0, "pixel_area": 33 * 50,
    "limb_strip_length": 640.0, "limb_strip_area": 640 * 50, "d_max_airport_radar": 38.0,
    "brightest_pixel_eirp": 7e8, "tv_equivalents": 7e8 / 1e6, "airport_radar_fraction": 7.0,
}

FLAGGED = {"equatorial_speed", "pixel_lat_rows", "pixel_lat_channel_mean", "pixel_area",
           "limb_strip_length", "limb_strip_area", "d_max_airport_radar", "stars_within_d_max",
           "brightest_pixel_eirp", "tv_equivalents", "airport_radar_fraction"}


@pytest.mark.parametrize("key", sorted(CLOSED_FORMS))
def test_quoted_number_matches_closed_form(run, key):
    _, report, _ = run
    expected, rel = CLOSED_FORMS[key]
    assert q(report, key)["computed"] == pytest.approx(expected, rel=rel)


def test_tilted_visible_band(run):
    """Axis tilted θ toward the observer, horizon beam [0, sin γ]: visible for θ − 90° ≤ α ≤ 90° − θ + γ."""
    _, report, _ = run
    theta = 30.0
    assert q(report, "tilt_band_south")["computed"] == pytest.approx(theta - 90.0, abs=2e-3)
    assert q(report, "tilt_band_north")["computed"] == pytest.approx(90.0 - theta + 2.9, abs=2e-3)


def test_paper_values_and_verdicts(run):
    _, report, _ = run
    for key, val in PAPER_VALUES.items():
        assert q(report, key)["paper"] == pytest.approx(val, rel=1e-12), key
    status = {row["key"]: row["status"] for row in report["quotes"]}
    assert {k for k, s in status.items() if s == "differs"} == FLAGGED
    for key in ("max_fractional_offset", "dwell_per_crossing", "time_bin", "pixel_lon", "rise_to_set",
                "offset_90w_t0", "tilt_band_south", "tilt_band_north", "india_rising"):
        assert status[key] == "agrees", key
    # every flagged row explains itself
    for row in report["quotes"]:
        if row["status"] == "differs":
            assert len(row["note"]) > 40, row["key"]
    # the ratios behind the flags: 640 km is 2Rγ, 38.0 ly is 2.245 × the formula
    assert q(report, "limb_strip_length")["ratio"] == pytest.approx(640e3 / (R * GAMMA), rel=1e-6)
    assert q(report, "d_max_airport_radar")["ratio"] == pytest.approx(38.0 / d_max_ly(1e10, 1.7, 10, 300, 10))


def test_numbers_do_not_depend_on_the_quick_grid(run):
    """The quoted numbers are evaluated for the paper's grid even in --quick runs."""
    from mission.paper import quoted_numbers

    _, report, _ = run
    assert report["config"]["quick"] and report["config"]["n_times"] == 240
    direct = {x.key: x.computed for x in quoted_numbers()}
    for row in report["quotes"]:
        assert row["computed"] == pytest.approx(direct[row["key"]], rel=1e-12), row["key"]


def test_simulation_facts_against_geometry(run):
    _, report, _ = run
    sim = report["simulation"]
    g = sim["grid"]
    assert (g["n_times"], g["n_channels"]) == (240, 120)
    assert g["time_bin_s"] == pytest.approx(P / 240, rel=1e-12)
    du = 4e-6 / 120
    assert g["channel_width"] == pytest.approx(du, rel=1e-12)
    lo, hi = sim["observed_max_channel"]
    assert lo <= B <= hi and hi - lo == pytest.approx(du, rel=1e-9)
    bp = sim["brightest_pixel"]
    assert sim["noise_sigma"] == pytest.approx(bp["value"] / 5.0, rel=1e-12)
    # |latitude| of the pixel: u = B cos α at the limb (axis ⟂ line of sight)
    assert B * math.cos(math.radians(bp["abs_latitude_deg"])) == pytest.approx(abs(bp["offset"]), rel=1e-9)
    # limb longitude −(±90°) − Ω t, wrapped
    limb = -math.copysign(90.0, bp["offset"]) - 360.0 * bp["time_h"] * 3600.0 / P
    assert ((bp["limb_longitude_deg"] - limb + 180.0) % 360.0) - 180.0 == pytest.approx(0.0, abs=1e-9)
    # the top contributor sits in that pixel: latitude within the channel, longitude within the arc
    top = bp["top_cities"][0]
    alpha = math.radians(abs(top["lat_deg"]))
    assert abs(B * math.cos(alpha) - abs(bp["offset"])) <= du / 2 + 1e-15
    arc = math.degrees(math.asin(math.sin(GAMMA) / math.cos(alpha)))
    half_bin = 180.0 * g["time_bin_s"] / P
    dlon = ((top["lon_deg"] - bp["limb_longitude_deg"] + 180.0) % 360.0) - 180.0
    sign = 1.0 if bp["offset"] > 0 else -1.0  # rising arc lies east of the limb, setting arc west
    assert -half_bin - 1e-9 <= sign * dlon <= arc + half_bin + 1e-9
    assert 0 < sum(c["share"] for c in bp["top_cities"]) <= 1 + 1e-9


@pytest.fixture(scope="module")
def quick_products():
    """The simulations and inversions behind ``--quick`` (seeded: the very arrays the CLI scored)."""
    from mission.paper.config import PaperConfig
    from mission.paper.simulate import compute_products

    return compute_products(PaperConfig.quick_run())


def test_accuracy_rows(run, quick_products):
    """Outside reference: the catalogue a_lm computed here with ``scipy.special.sph_harm_y``
    (tests/references.py), not the code's truth_alm. Every row's mode correlation and rms error
    is recomputed against it with numpy; then each reconstruction has a floor to reach:
    noise-free ≥ 0.999 (even modes) and ≥ 0.9 (odd modes at tilt); noisy: the errors inside the
    reported σ (mean |â − a|²/σ² in [0.4, 2]; the single-seed spread of the analytic recipe is
    1.00 ± 0.25 over 10 seeds) and a correlation within 0.1 of the radiometer limit √(S/(S+N)),
    S = Σ|a|² and N = Σσ² of the analytic recipe over l ≥ 1 (measured 0.80 against 0.85)."""
    from references import catalogue_alm, correlation
    from workers.harmonics import lm_arrays

    _, report, _ = run
    p = quick_products
    L = report["config"]["lmax"]
    assert L == 8 and p.truth.size == (L + 1) ** 2
    l, m = lm_arrays(L)
    even, odd_m = (l + m) % 2 == 0, ((l + m) % 2 == 1) & (m != 0)
    n_even = (L + 1) * (L + 2) // 2  # per l: l + 1 values of m with l + m even
    n_odd_m = L * (L + 1) // 2 - (L + 1) // 2  # per l: l odd ones, minus m = 0 for odd l
    assert even.sum() == n_even and odd_m.sum() == n_odd_m
    truth = catalogue_alm(p.tx, L)

    def corr(alm, sel):
        sel = sel & (l >= 1) & np.isfinite(alm)
        return correlation(alm[sel], truth[sel])

    def rms(alm, sel):
        return float(np.sqrt(np.sum(np.abs(alm[sel] - truth[sel]) ** 2) / np.sum(np.abs(truth[sel]) ** 2)))

    def z2(res, sel):
        return float(np.mean(np.abs(res.alm[sel] - truth[sel]) ** 2 / res.alm_sigma[sel] ** 2))

    r = p.results
    rows = {"fig7_analytic_even": (r["analytic_noisy"], even), "fig8a_regularized_even": (r["regularized_noisy"], even),
            "ref_analytic_clean_even": (r["analytic_clean"], even), "fig8b_tilt_odd": (r["regularized_tilt_noisy"], odd_m),
            "fig8b_tilt_odd_constrained": (r["regularized_tilt_noisy"], odd_m & r["regularized_tilt_noisy"].constrained),
            "fig8b_tilt_even": (r["regularized_tilt_noisy"], even), "ref_tilt_clean_odd": (r["regularized_tilt_clean"], odd_m)}
    acc = {a["key"]: a for a in report["accuracy"]}
    for key, (res, sel) in rows.items():
        assert acc[key]["n_modes"] == int(sel.sum()), key
        if not sel.any():  # an empty mode set is reported as "no number", not as a number
            assert acc[key]["mode_correlation"] is None and acc[key]["rms_rel_error"] is None, key
            continue
        assert acc[key]["mode_correlation"] == pytest.approx(corr(res.alm, sel), rel=1e-9), key
        assert acc[key]["rms_rel_error"] == pytest.approx(rms(res.alm, sel), rel=1e-9), key
    # noise-free: the analytic recipe is exact up to lmax truncation; the tilted axis reveals odd modes
    assert corr(r["analytic_clean"].alm, even) > 0.999 and rms(r["analytic_clean"].alm, even) < 0.03
    assert corr(r["regularized_tilt_clean"].alm, odd_m) > 0.9
    # noisy (brightest-pixel SNR 5): the radiometer limit of the linear recipe, and honest intervals
    sel = even & (l >= 1)
    S, N = np.sum(np.abs(truth[sel]) ** 2), np.sum(r["analytic_noisy"].alm_sigma[sel] ** 2)
    limit = math.sqrt(S / (S + N))
    for key in ("fig7_analytic_even", "fig8a_regularized_even", "fig8b_tilt_even"):
        res, sel = rows[key]
        assert limit - 0.1 < corr(res.alm, sel) <= 1.0, (key, corr(res.alm, sel), limit)
        assert 0.4 < z2(res, sel) < 2.0, (key, z2(res, sel))
    # the tilted axis reveals odd l+m, m != 0 modes, with honest sigma over all of them: the map is
    # fitted above lmax (issue 14), so at SNR 5 their posterior variance stays above half the prior
    # (none "constrained" in the quick run; 8 of 32 before) but the recovery and z^2 are unchanged
    tilt = r["regularized_tilt_noisy"]
    odd1 = odd_m & (l >= 1)
    assert 0.4 < z2(tilt, odd1) < 2.0, z2(tilt, odd1)  # measured 1.63 (quick run; fixed degree: 1.41)
    assert corr(tilt.alm, odd_m) > 0.5  # measured 0.66 (fixed degree: 0.68)
    if (odd_m & tilt.constrained).any():
        assert corr(tilt.alm, odd_m & tilt.constrained) >= corr(tilt.alm, odd_m) - 0.05
    # a tilted axis breaks the north-south mirror: the full map correlates better
    assert acc["fig8b_tilt_even"]["full_map_correlation"] > acc["fig8a_regularized_even"]["full_map_correlation"]


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    return struct.unpack(">II", head[16:24])


def test_every_figure_written(run):
    from mission.paper import FIGURES

    out, report, output = run
    assert set(report["figures"]) == set(FIGURES)
    for name in FIGURES:
        w, h = _png_size(out / name)
        assert w > 300 and h > 200, name
    # composites hold both panels side by side
    w4, h4 = _png_size(out / "fig4_tilt30.png")
    assert w4 > 1.8 * h4  # two roughly square panels side by side
    assert "report.md" in output and "flagged" in output
    # progress as it goes (issue 17): every phase with its duration, and each figure as it is written
    from mission.cli.paper import PAPER_PHASES

    for k, phase in enumerate(PAPER_PHASES, 1):
        assert f"[{k}/{len(PAPER_PHASES)}] {phase} done in" in output, output
    for name in FIGURES:
        assert f"wrote {name} (" in output


def _md_table(md, heading):
    block = md.split(heading, 1)[1].split("\n## ", 1)[0].split("\n### ", 1)[0]
    return [ln for ln in block.splitlines() if ln.startswith("| ") and not ln.startswith("| ---")][1:]


def _num(cell):
    return float(cell.replace(",", "").strip())


def test_markdown_table_matches_json(run):
    out, report, _ = run
    md = (out / "report.md").read_text()
    rows = _md_table(md, "## 1. Numbers the paper quotes")
    assert len(rows) == len(report["quotes"])
    for line, row in zip(rows, report["quotes"]):
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        assert f"`{row['key']}`" in cells[1]
        assert _num(cells[4]) == pytest.approx(row["computed"], rel=5e-3, abs=1e-3 * abs(row["computed"]))
        assert ("⚠" in cells[7]) == (row["status"] == "differs")
    for name in report["figures"]:
        assert f"]({name})" in md
    assert "## 3. Reconstruction accuracy" in md and "fig8b_tilt_odd" in md


def test_bad_output_paths(tmp_path):
    r = CliRunner().invoke(main, ["paper"])
    assert r.exit_code == 2 and "--out" in r.output
    f = tmp_path / "file.txt"
    f.write_text("x")
    r = CliRunner().invoke(main, ["paper", "--out", str(f), "--quick"])
    assert r.exit_code != 0 and "Traceback" not in r.output
    from mission.paper import run_paper

    with pytest.raises(ValueError, match="not a directory"):
        run_paper(f)


def test_config_validation():
    from mission.paper import PaperConfig

    with pytest.raises(ValueError, match="lmax"):
        PaperConfig(lmax=900)
    with pytest.raises(ValueError, match="tilt_deg"):
        PaperConfig(tilt_deg=0.0)
    assert PaperConfig.quick_run().n_times == 240 and PaperConfig().n_times == 1200
    assert np.isfinite(PaperConfig().snr)
