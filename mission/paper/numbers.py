"""Reproduce the paper end to end: its numbers, its figures and a report (``technomap paper``).

The pipeline has three layers, kept apart:

* **Pure computation** — :func:`quoted_numbers` recomputes every number the paper quotes
  (Secs. 1, 2, 4 and the Fig. 3–4 captions) from the code's geometry, grids, beam and
  link budget, and sets it beside the paper's value with a verdict and an explanation;
  :func:`compute_products` synthesizes the spectrograms, adds the brightest-pixel noise and
  runs the inversions; :func:`accuracy_rows` and :func:`simulation_facts` score and
  describe them. None of these touch the disk.
* **Rendering** — :func:`render_markdown` turns the report dictionary into Markdown (pure).
* **Writing** — :func:`write_figures` draws the figures with :mod:`workers.plots`;
  :func:`run_paper` runs everything and writes ``report.md`` and ``report.json`` atomically.

The quoted numbers are always evaluated for the paper's configuration (Earth, sidereal
day, 1200 × 600 pixels over ±2e-6, γ = 2.9°), whatever grid the figures use; ``--quick``
only shrinks the simulations (240 × 120 pixels, lmax 8) so tests run in seconds.

Verdicts
--------
``agrees``   the code's value rounds to the paper's at the precision the paper prints
             (half a unit of its last digit, one unit for values given as "about"/"~");
``differs``  it does not: the row is flagged (⚠) and its note says why;
``info``     a derived figure the paper states without a number to compare.
"""
from __future__ import annotations

import json
import math
import os
import time
import uuid
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["PaperConfig", "Quote", "Products", "quoted_numbers", "compute_products",
           "accuracy_rows", "mode_masks", "simulation_facts", "render_markdown", "write_figures", "run_paper",
           "FIGURES"]

#: Paper Sec. 1 representative EIRPs [W]: airport radar, TV broadcast transmitter.
AIRPORT_RADAR_EIRP_W = 1e10
TV_TRANSMITTER_EIRP_W = 1e6
#: Figure files written by :func:`write_figures`, with what each shows.
FIGURES = {
    "fig1_cities.png": "Fig. 1: cities with population >= 100,000, marker area proportional to population",
    "fig2_visibility_segments.png": "Fig. 2: visibility segments, central meridians 0, 30 W, 60 W, schematic beam 20 deg",
    "fig3_spectrogram.png": "Fig. 3: spectrogram, axis perpendicular to the line of sight, cities, horizon beam 2.9 deg",
    "fig4a_tilt30_geometry.png": "Fig. 4 left: visibility segments with the axis tilted 30 deg toward the observer (20 deg beam)",
    "fig4b_tilt30_spectrogram.png": "Fig. 4 right: spectrogram with the axis tilted 30 deg",
    "fig4_tilt30.png": "Fig. 4: both panels side by side",
    "fig5_power_spectrum.png": "Fig. 5: power spectrum |P~(m Omega, df)|^2 of the Fig. 3 spectrogram",
    "fig6a_noisy_spectrogram.png": "Fig. 6 left: Fig. 3 plus Gaussian noise, brightest pixel SNR 5 (linear scale)",
    "fig6b_noisy_power_spectrum.png": "Fig. 6 right: power spectrum of the noisy spectrogram",
    "fig6_noise.png": "Fig. 6: both panels side by side",
    "fig7_map_analytic.png": "Fig. 7: map reconstructed from the noisy data, analytic recipe (paper Eqs. 13-16)",
    "fig8a_map_regularized_vs_truth.png": "Fig. 8a (beyond the paper): truth (even l+m modes) vs the regularized reconstruction of the same noisy data",
    "fig8b_tilt30_odd_modes.png": "Fig. 8b (beyond the paper): axis tilted 30 deg, SNR 5: odd l+m (m != 0) modes of the truth vs the regularized reconstruction",
    "fig8b_tilt30_full_map.png": "Fig. 8b (beyond the paper): axis tilted 30 deg, SNR 5: truth (all modes) vs the regularized map",
}


# --------------------------------------------------------------------------- configuration

@dataclass(frozen=True)
class PaperConfig:
    """What to simulate. Defaults are the paper's; :meth:`quick` is the reduced test run.

    Attributes
    ----------
    n_times, n_channels : int
        Spectrogram pixels of the simulated figures (paper: 1200 × 600 over one rotation).
    half_span : float
        Band half-width as a fractional offset (paper: 2e-6).
    lmax : int
        Largest degree of the reconstructions (paper Fig. 7: 20).
    snr : float
        Brightest-pixel SNR of the noisy data (paper Sec. 4: 5).
    seed : int
        Noise seed (the two noise realisations are spawned from it).
    tilt_deg : float
        Axis tilt toward the observer for Figs. 4 and 8b [deg] (paper: 30).
    beam_width_deg, schematic_beam_deg : float
        Vertical beam γ of the simulations (2.9°) and of the schematic globes (20°).
    central_meridians : tuple of float
        Fig. 2 panels [deg east] (0°, 30° W, 60° W).
    min_population : int
        City threshold (paper Fig. 1: 100,000).
    mmax_spectrum : int
        Largest harmonic drawn in the power-spectrum figures.
    map_grid : (int, int)
        n_lat × n_lon of the map figures and map correlations.
    quick : bool
        Marks the reduced run in the report.
    """

    n_times: int = 1200
    n_channels: int = 600
    half_span: float = 2e-6
    lmax: int = 20
    snr: float = 5.0
    seed: int = 0
    tilt_deg: float = 30.0
    beam_width_deg: float = 2.9
    schematic_beam_deg: float = 20.0
    central_meridians: tuple = (0.0, -30.0, -60.0)
    min_population: int = 100_000
    mmax_spectrum: int = 100
    map_grid: tuple = (181, 360)
    quick: bool = False

    @classmethod
    def quick_run(cls, **kw) -> "PaperConfig":
        """The reduced run: 240 × 120 pixels, lmax 8, coarse map grid."""
        base = dict(n_times=240, n_channels=120, lmax=8, mmax_spectrum=40, map_grid=(61, 120), quick=True)
        base.update(kw)
        return cls(**base)

    def __post_init__(self):
        if not (isinstance(self.n_times, int) and self.n_times >= 16):
            raise ValueError(f"n_times: must be an integer >= 16, got {self.n_times!r}")
        if not (isinstance(self.n_channels, int) and self.n_channels >= 16):
            raise ValueError(f"n_channels: must be an integer >= 16, got {self.n_channels!r}")
        if not (isinstance(self.lmax, int) and 1 <= self.lmax < self.n_times // 2):
            raise ValueError(f"lmax: must be an integer in [1, {self.n_times // 2 - 1}], got {self.lmax!r}")
        if not (np.isfinite(self.snr) and self.snr > 0):
            raise ValueError(f"snr: must be > 0, got {self.snr!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if not (0.0 < self.tilt_deg < 90.0):
            raise ValueError(f"tilt_deg: the tilted case needs 0 < tilt < 90 deg, got {self.tilt_deg!r}")


# --------------------------------------------------------------------------- quoted numbers

@dataclass(frozen=True)
class Quote:
    """One number the paper quotes, recomputed by technomap.

    Attributes
    ----------
    key : str
        Stable identifier (report.json, tests).
    quantity : str
        What it is.
    where : str
        Where the paper quotes it.
    paper_text : str
        The value as printed.
    paper : float or None
        The printed value in ``unit`` (None: nothing numeric to compare).
    computed : float
        technomap's value in ``unit``.
    unit : str
    status : str
        ``"agrees"``, ``"differs"`` or ``"info"`` (module notes).
    method : str
        How technomap computed it (which code path).
    note : str
        Explanation; for ``differs`` rows, why.
    tolerance : float
        Relative tolerance of the verdict (the paper's printed precision).
    abs_tolerance : float or None
        Absolute tolerance used instead, when set (e.g. "60° + O(γ)").
    """

    key: str
    quantity: str
    where: str
    paper_text: str
    paper: float | None
    computed: float
    unit: str
    status: str
    method: str
    note: str = ""
    tolerance: float = float("nan")
    abs_tolerance: float | None = None

    @property
    def ratio(self) -> float:
        """paper / computed (NaN without a paper value)."""
        if self.paper is None or self.computed == 0:
            return float("nan")
        return float(self.paper) / float(self.computed)


def _quote(key, quantity, where, paper_text, paper, computed, unit, tol, method, note="", *,
           abs_tol=None, status=None) -> Quote:
    """Build a :class:`Quote`; the verdict compares computed with paper within ``tol`` (relative)."""
    computed = float(computed)
    if status is None:
        if paper is None:
            status = "info"
        elif abs_tol is not None:
            status = "agrees" if abs(computed - paper) <= abs_tol else "differs"
        else:
            status = "agrees" if abs(computed / paper - 1.0) <= tol * (1 + 1e-9) else "differs"
    return Quote(key, quantity, where, paper_text, None if paper is None else float(paper), computed,
                 unit, status, method, note, float(tol), None if abs_tol is None else float(abs_tol))


def _rising_time_h(lat_deg, lon_deg, planet, model_delta, rotation):
    """Time [h] at which a point source crosses the rising (blueshifted) limb, from the truth code."""
    from workers.truth import limb_crossings

    cr = limb_crossings(np.radians([lat_deg]), np.radians([lon_deg]), model_delta, planet, rotation)
    t = cr["t_start_s"][cr["u_start"] > 0]
    return float(t[0]) / 3600.0 if t.size else float("nan")


def quoted_numbers(*, beam_width_deg: float = 2.9, tilt_deg: float = 30.0, n_times: int = 1200,
                   n_channels: int = 600, half_span: float = 2e-6,
                   observed_max_offset: float | None = None) -> list[Quote]:
    """Every number the paper quotes, recomputed for the paper's configuration (pure).

    Parameters
    ----------
    beam_width_deg : float
        Vertical beam width γ [deg] (paper: 2.9).
    tilt_deg : float
        Tilt of the Fig. 4 case [deg] (paper: 30).
    n_times, n_channels, half_span
        The paper's spectrogram grid (1200 × 600 over ±2e-6 and one rotation).
    observed_max_offset : float, optional
        Centre of the outermost non-empty channel of a simulated spectrogram, quoted in the
        note of the maximum-offset row (from :func:`simulation_facts`).

    Returns
    -------
    list of Quote
        In the order the report prints them.

    Notes
    -----
    Code paths used: :class:`workers.geometry.Planet` (R, Ω, B = RΩ/c),
    :class:`workers.grids.TimeGrid`/``FrequencyGrid`` (bin widths),
    :func:`workers.truth.limb_crossings` (dwell per crossing, rise/set and rising times),
    :func:`workers.plots.globe.visibility_segments` (the limb strip drawn in Fig. 2),
    :func:`workers.geometry.track` (visible latitudes at a tilt),
    :func:`workers.linkbudget.paper_quotes` (paper Eq. 17 as written).
    """
    from workers.emission import DeltaModel, HorizonBeam
    from workers.geometry import Planet, fractional_offset, track
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.linkbudget import paper_quotes
    from workers.plots.globe import visibility_segments
    from workers.truth import limb_crossings

    gamma = math.radians(beam_width_deg)
    planet = Planet()
    R, omega, b = planet.radius, planet.omega, planet.doppler_span
    times = TimeGrid.rotations(planet.period, n_times)
    freqs = FrequencyGrid.symmetric(half_span, n_channels)
    beam = HorizonBeam(beam_width=gamma)
    rot = TimeGrid(0.0, planet.period, 1)
    out: list[Quote] = []

    # ---- Sec. 1 / Sec. 5: equatorial speed and maximum fractional offset
    v_eq = R * omega
    out.append(_quote(
        "equatorial_speed", "Earth's equatorial rotation speed", "Secs. 1 and 5", "470 m/s", 470.0, v_eq,
        "m/s", 5 / 470, "R Ω with R = 6371 km (Planet.radius, IUGG mean radius) and the sidereal day",
        "470 m/s is 1.2% high: R Ω is 464.6 m/s for the mean radius and 465.1 m/s for the equatorial "
        "radius 6378.137 km (463.3 m/s with a 24 h day); 470 m/s would need R ≈ 6445 km. The slip "
        "carries into B: 470 m/s / c = 1.568e-6."))
    note_b = ("B = R Ω / c. The paper's '~1.6e-6' is 470 m/s / c = 1.568e-6 rounded; the correct "
              "1.550e-6 is 3% lower, within the '~' of the quote.")
    if observed_max_offset is not None:
        note_b += (f" In this run's simulated Fig. 3 spectrogram the outermost channel holding signal "
                   f"is centred at {observed_max_offset:.4g} (it contains B).")
    out.append(_quote(
        "max_fractional_offset", "maximum fractional frequency offset B/f0", "Secs. 1, 2 and 5",
        "~1.6e-6", 1.6e-6, b, "1", 0.1 / 1.6, "Planet.doppler_span = R Ω / c", note_b))

    # ---- Sec. 2: dwell per crossing, rise-to-set interval, rotation period
    cr = limb_crossings(np.array([0.0]), np.array([0.0]), beam, planet, rot)
    dwell = float(np.mean(cr["t_end_s"] - cr["t_start_s"])) / 60.0
    out.append(_quote(
        "dwell_per_crossing", "visibility per limb crossing (equator, axis ⟂ line of sight)", "Sec. 2",
        "approximately 12 minutes", 12.0, dwell, "min", 1 / 12,
        "truth.limb_crossings of an equatorial source, horizon beam 0 ≤ elevation ≤ γ: t_end − t_start",
        "γ/Ω = (2.9°/360°) × 23.934 h. A source at latitude α stays ≈ γ/(Ω cos α)."))
    crd = limb_crossings(np.array([0.0]), np.array([0.0]), DeltaModel(beam_width=gamma), planet,
                         TimeGrid(0.0, planet.period, 2))
    t_rise = crd["t_start_s"][crd["u_start"] > 0]
    t_set = crd["t_start_s"][crd["u_start"] < 0]
    t_set = t_set[t_set > t_rise[0]]
    out.append(_quote(
        "rise_to_set", "rising (blueshifted) to setting (redshifted) limb crossing", "Sec. 2",
        "approximately 12 hours", 12.0, (t_set[0] - t_rise[0]) / 3600.0, "h", 1 / 12,
        "truth.limb_crossings, delta beam, equatorial source: setting − rising time",
        "Half a sidereal rotation, P/2 = 11.97 h; the paper rounds the rotation to 24 h."))
    out.append(_quote(
        "rotation_period", "rotation period spanned by the spectrogram", "Secs. 2 and 4", "24 h", 24.0,
        planet.period / 3600.0, "h", 1 / 24, "Planet.period (IERS sidereal day 86164.0905 s)",
        "The paper uses 24 h; the rotational signal repeats with the sidereal day (23.934 h)."))

    # ---- Sec. 4: grid and surface pixels
    out.append(_quote(
        "time_bin", "time bin of the 1200 × 600 spectrogram", "Sec. 4", "72 sec", 72.0, times.step, "s",
        0.5 / 72, "TimeGrid.rotations(sidereal day, 1200).step",
        "The paper divides 24 h by 1200 (72 s exactly); one sidereal rotation gives 71.80 s."))
    lon_km = R * omega * times.step / 1e3
    out.append(_quote(
        "pixel_lon", "surface pixel in longitude (equator)", "Sec. 4", "33 km", 33.0, lon_km, "km",
        0.5 / 33, "R Ω Δt: the distance the equator turns in one time bin (= 2πR/1200)",
        "At latitude α the longitude pixel is 33.4 cos α km."))
    rows_km = math.pi * R / n_channels / 1e3
    n_half = b / freqs.step  # channels between u = 0 and u = B
    mean_km = (math.pi / 2) * R / n_half / 1e3
    lat50 = math.degrees(math.asin(min(1.0, R * freqs.step / (b * 50e3))))
    per_km = R * freqs.step / b / 1e3  # c Δu / Ω: a channel's latitude extent at 90° [km]
    lat_note = (f"No construction available from the {n_times} × {n_channels} grid gives 50 km. (a) The "
                f"{n_channels} frequency pixels read as latitude rows over 180°: πR/{n_channels} = "
                f"{rows_km:.1f} km, the same as the longitude pixel. (b) The true latitude extent of one "
                f"channel, R Δu/(B sin α) = c Δu/(Ω sin α) = {per_km:.1f} km / sin α, averages "
                f"(π/2) c Δu / Ω = {mean_km:.1f} km over 0–90° ({n_half:.1f} channels between 0 and B) "
                f"and equals 50 km only at |α| ≈ {lat50:.0f}°. (c) πR/400 = {math.pi * R / 400 / 1e3:.1f} km "
                "would need 400 latitude rows. The 50 km is flagged as unexplained; the area 1650 km² is "
                "simply 33 km × 50 km.")
    out.append(_quote(
        "pixel_lat_rows", "surface pixel in latitude: 600 rows over 180°", "Sec. 4", "50 km", 50.0,
        rows_km, "km", 0.5 / 50, "π R / n_channels", lat_note))
    out.append(_quote(
        "pixel_lat_channel_mean", "surface pixel in latitude: mean latitude extent of one channel",
        "Sec. 4", "50 km", 50.0, mean_km, "km", 0.5 / 50,
        "(π/2) R / (B/Δu), Δu = FrequencyGrid.symmetric(2e-6, 600).step",
        f"The physical reading of the paper's latitude pixel: 90° of latitude spread over the "
        f"{n_half:.1f} channels between u = 0 and B gives {mean_km:.1f} km on average, "
        f"{100 * (1 - mean_km / 50):.0f}% below 50 km (the constructions tried are listed in the row above)."))
    out.append(_quote(
        "pixel_lat_50km_latitude", "latitude at which one channel spans 50 km", "Sec. 4", "—", None,
        lat50, "deg", float("nan"), "asin(R Δu / (B × 50 km))",
        "Where the paper's 50 km would hold for the true channel extent."))
    out.append(_quote(
        "pixel_area", "surface pixel area (longitude pixel × mean channel latitude extent)", "Sec. 4",
        "1650 km²", 1650.0, lon_km * mean_km, "km²", 50 / 1650,
        "pixel_lon × pixel_lat_channel_mean",
        "The paper's 1650 km² is 33 km × 50 km; it inherits the unexplained 50 km."))
    eq = [a for a in visibility_segments(0.0, beam_width_deg, lat_step_deg=10.0) if a.lat_deg == 0.0]
    strip_km = R * float(np.mean([a.length_rad for a in eq])) / 1e3
    out.append(_quote(
        "limb_strip_length", "instantaneous visible limb segment (equator, in longitude)", "Sec. 4",
        "640 km", 640.0, strip_km, "km", 5 / 640,
        "workers.plots.globe.visibility_segments (the red arcs of Fig. 2) at γ = 2.9°, equator: R × arc",
        "The horizon beam 0 ≤ x ≤ R sin γ gives an arc of γ in longitude, R γ = 322 km (at any "
        "latitude the arc is ≈ γ/cos α in longitude, so ≈ R γ in length). The paper's 640 km is "
        "2 R γ = 645 km: what its visibility condition 'x ≤ R γ' gives when read as |x| ≤ R γ, a band "
        "straddling the limb (like its Gaussian beam of Eq. 5, centred on x = 0) that counts sources "
        "up to γ behind the limb, whose signal the planet blocks. That reading contradicts the "
        "paper's own 12-minute dwell (it would give 23 min); R γ is consistent with it."))
    out.append(_quote(
        "limb_strip_area", "limb strip summed in one pixel (strip length × 50 km)", "Sec. 4",
        "32,000 km²", 32000.0, strip_km * 50.0, "km²", 500 / 32000,
        "limb_strip_length × the paper's 50 km latitude pixel",
        f"Half the paper's value because the strip is R γ = {strip_km:.0f} km, not 2 R γ. With the "
        f"channel's mean latitude extent ({mean_km:.1f} km) instead of 50 km: {strip_km * mean_km:,.0f} km²."))

    # ---- Sec. 4: link budget (paper Eq. 17)
    q = {x.name: x for x in paper_quotes()}
    d = q["d_max_airport_radar"]
    e = q["brightest_pixel_eirp"]
    lb_note = ("Paper Eq. 17 evaluated exactly as written (workers.linkbudget). The printed prefactor "
               "38.0 ly is 2.245 × the formula (5.04 × in d²). The two quotes are consistent with each "
               "other (the paper's own scaling law with 38.0 ly gives 9.95 ly for 7e8 W), so one slip "
               "in the prefactor propagated to both. It is not the polarisation count (n_pol = 2 "
               "gives 20.1 ly) nor a dropped 4π (60.0 ly); SNR 2 in place of 10 (37.9 ly), or an "
               "SEFD of 0.34 Jy, would reproduce it. The cause cannot be confirmed; technomap uses "
               "the formula.")
    out.append(_quote(
        "d_max_airport_radar", "d_max, EIRP 1e10 W, SEFD 1.7 Jy, SNR 10, Δt 300 s, Δν 10 Hz",
        "Sec. 4, Eq. 17", "38.0 ly", 38.0, d.formula_value, "ly", 0.05 / 38,
        "linkbudget.max_distance via paper_quotes()", lb_note))
    out.append(_quote(
        "stars_within_d_max", "stars within d_max (scaled from the paper's ~500 within 38 ly)", "Sec. 4",
        "about 500 nearest stars", 500.0, 500.0 * (d.formula_value / 38.0) ** 3, "stars", 100 / 500,
        "500 × (d_max / 38 ly)³ (uniform stellar density; technomap has no star catalogue)",
        "A consequence of the d_max slip: with the formula's reach, a volume-limited sample holds "
        "(16.9/38)³ ≈ 9% as many stars as the paper says."))
    out.append(_quote(
        "brightest_pixel_eirp", "brightest-pixel EIRP, d 10 ly, SEFD 1.7 Jy, SNR 5, Δt 72 s, Δν 10 Hz",
        "Sec. 4", "≈ 7e8 W", 7e8, e.formula_value, "W", 1 / 7,
        "linkbudget.min_eirp via paper_quotes()", "Same slip as d_max: quote/formula = 0.196 ≈ 1/5.04."))
    out.append(_quote(
        "tv_equivalents", "brightest-pixel EIRP in TV broadcast transmitters (1e6 W each)", "Sec. 4",
        "about 700", 700.0, e.formula_value / TV_TRANSMITTER_EIRP_W, "transmitters", 100 / 700,
        "brightest_pixel_eirp / 1e6 W (paper Sec. 1 TV EIRP)",
        "Recomputed with the formula's EIRP: ~3,600 TV-class transmitters; the paper's 700 follows "
        "from its 7e8 W."))
    out.append(_quote(
        "airport_radar_fraction", "brightest-pixel EIRP as a fraction of an airport radar (1e10 W)",
        "Sec. 4", "about 7%", 7.0, 100.0 * e.formula_value / AIRPORT_RADAR_EIRP_W, "%", 1 / 7,
        "100 × brightest_pixel_eirp / 1e10 W (paper Sec. 1 airport-radar EIRP)",
        "Recomputed with the formula's EIRP: ~36% of an airport radar; the paper's 7% follows from "
        "its 7e8 W."))

    # ---- Fig. 3 caption: where features sit in time and offset
    u90w = float(fractional_offset(0.0, math.radians(-90.0), 0.0, 0.0, 0.0, b))
    u90e = float(fractional_offset(0.0, math.radians(90.0), 0.0, 0.0, 0.0, b))
    out.append(_quote(
        "offset_90w_t0", "offset of an equatorial source at 90° W at t = 0", "Fig. 3 caption",
        "positive (blueshift)", None, u90w, "1", float("nan"),
        "geometry.fractional_offset(lat 0, lon −90°, t = 0)",
        f"Positive, +B, as the caption says; 90° E gives {u90e:+.3g} (negative).",
        status="agrees" if (u90w > 0 > u90e) else "differs"))
    out.append(_quote(
        "desert_gap_offset", "offset of a 20° latitude source at the limb (desert gap)", "Fig. 3 caption",
        "about 1.4e-6", 1.4e-6, b * math.cos(math.radians(20.0)), "1", 0.1 / 1.4,
        "B cos 20° (Planet.doppler_span)",
        "The Sahara spans ≈ 15–30° N: B cos 15°…cos 30° = 1.50e-6…1.34e-6."))
    delta = DeltaModel(beam_width=gamma)
    features = [
        ("tokyo_rising", "Japan (Tokyo 35.7° N, 139.7° E) at the rising limb", 35.7, 139.7,
         "around 08:00", 8.0, 1.0),
        ("india_rising", "India (Delhi 28.6° N, 77.2° E) at the rising limb", 28.6, 77.2,
         "near 13:00", 13.0, 0.5),
        ("sahara_rising", "Sahara centre (20° N, 10° E) at the rising limb", 20.0, 10.0,
         "between ~17:00 and 19:00", 18.0, 1.0),
        ("brazil_rising", "eastern tip of South America (7.2° S, 34.8° W) at the rising limb", -7.2, -34.8,
         "by ~20:00", 20.0, 1.0),
    ]
    for key, what, la, lo, txt, val, tol_h in features:
        t_h = _rising_time_h(la, lo, planet, delta, rot)
        out.append(_quote(
            key, what, "Fig. 3 caption", txt, val, t_h, "h", tol_h / val,
            "truth.limb_crossings (delta beam): time of the blueshifted crossing",
            "Rising limb at longitude −90° − Ω t: t = ((−90° − lon) mod 360°) / 360° × P.",
            abs_tol=tol_h))

    # ---- Sec. 2 / Fig. 4: visible latitudes at the tilt
    tilt = math.radians(tilt_deg)
    lat = np.radians(np.linspace(-90.0, 90.0, 180_001))
    tr = track(lat, tilt, 0.0)
    lo, hi = beam.support
    vis = (tr.amplitude > 1e-12) & (tr.offset + tr.amplitude >= lo) & (tr.offset - tr.amplitude <= hi)
    lat_vis = np.degrees(lat[vis])
    south, north = float(lat_vis.min()), float(lat_vis.max())
    note_band = (f"Latitudes whose track ξ = A cos χ + C enters the horizon beam [0, sin γ] "
                 f"(geometry.track, 0.001° scan). Geometric limits ∓(90° − θ) = ∓{90 - tilt_deg:g}°; the "
                 f"beam extends the northern one by γ to 90° − θ + γ, as the paper says ('broadens this "
                 f"boundary by O(γ)').")
    out.append(_quote(
        "tilt_band_south", f"southernmost visible latitude, axis tilted {tilt_deg:g}°", "Sec. 2, Fig. 4",
        f"{90 - tilt_deg:g}° S", -(90.0 - tilt_deg), south, "deg", beam_width_deg / (90 - tilt_deg),
        "geometry.track over latitudes", note_band, abs_tol=beam_width_deg * 1.001))
    out.append(_quote(
        "tilt_band_north", f"northernmost visible latitude, axis tilted {tilt_deg:g}°", "Sec. 2, Fig. 4",
        f"{90 - tilt_deg:g}° N (+O(γ))", 90.0 - tilt_deg, north, "deg", beam_width_deg / (90 - tilt_deg),
        "geometry.track over latitudes", note_band, abs_tol=beam_width_deg * 1.001))
    return out


# --------------------------------------------------------------------------- simulations

@dataclass
class Products:
    """Everything the figures and the accuracy table need (arrays in memory).

    Attributes
    ----------
    planet, planet_tilt : Planet
        Axis ⟂ line of sight, and tilted by ``config.tilt_deg`` toward the observer.
    model : HorizonBeam
    times, freqs : TimeGrid, FrequencyGrid
    tx : Transmitters
        The city catalogue.
    signal, signal_tilt : ndarray (n_t, n_chan)
        Noise-free spectrograms (Fig. 3, Fig. 4 right) [population].
    noisy, noisy_tilt : ndarray
        Signal plus Gaussian noise of σ = brightest pixel / SNR (Fig. 6; Fig. 8b).
    sigma, sigma_tilt : float
        Those σ [population].
    spectrum, spectrum_noisy : ndarray (mmax+1, n_chan)
        |P̃(mΩ, u)|² of ``signal`` and ``noisy`` (Figs. 5, 6 right).
    truth : ndarray, complex
        Catalogue a_lm up to lmax (:func:`workers.inversion.truth_alm`).
    results : dict of InversionResult
        ``analytic_noisy`` (Fig. 7), ``analytic_clean``, ``regularized_noisy`` (Fig. 8a),
        ``regularized_tilt_noisy`` (Fig. 8b), ``regularized_tilt_clean``.
    timings : dict
        Seconds per step.
    """

    planet: object
    planet_tilt: object
    model: object
    times: object
    freqs: object
    tx: object
    signal: np.ndarray
    signal_tilt: np.ndarray
    noisy: np.ndarray
    noisy_tilt: np.ndarray
    sigma: float
    sigma_tilt: float
    spectrum: np.ndarray
    spectrum_noisy: np.ndarray
    truth: np.ndarray
    results: dict
    timings: dict = field(default_factory=dict)


def compute_products(config: PaperConfig, tx=None) -> Products:
    """Synthesize, add noise and invert (pure: no files; paper Secs. 2–4 and beyond).

    Parameters
    ----------
    config : PaperConfig
    tx : Transmitters, optional
        Catalogue (default: :func:`workers.transmitters.cities` at ``config.min_population``).

    Returns
    -------
    Products

    Notes
    -----
    Noise: σ = max(signal)/SNR (:func:`workers.noise.brightest_pixel_sigma`, paper Sec. 4),
    Gaussian, seeded by two children of ``SeedSequence(config.seed)`` (tilt 0, tilted).
    The analytic recipe is run as the paper does (θ = 0, whole rotation, l + m even); the
    regularized solver gets the true σ. The tilted inversion is regularized only (the
    analytic recipe needs θ = 0).
    """
    from workers.emission import HorizonBeam
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import invert_analytic, invert_regularized, power_spectrum, truth_alm
    from workers.noise import add_noise, brightest_pixel_sigma
    from workers.spectrogram import synthesize_catalog
    from workers.transmitters import cities

    timings = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    if tx is None:
        tx = cities(config.min_population)
    lap("catalogue")
    planet = Planet()
    planet_tilt = Planet(tilt=math.radians(config.tilt_deg))
    model = HorizonBeam(beam_width=math.radians(config.beam_width_deg))
    times = TimeGrid.rotations(planet.period, config.n_times)
    freqs = FrequencyGrid.symmetric(config.half_span, config.n_channels)
    signal = synthesize_catalog(tx, model, planet, times, freqs)
    signal_tilt = synthesize_catalog(tx, model, planet_tilt, times, freqs)
    lap("synthesis")
    seeds = np.random.SeedSequence(config.seed).spawn(2)
    sigma = brightest_pixel_sigma(signal, config.snr)
    sigma_tilt = brightest_pixel_sigma(signal_tilt, config.snr)
    noisy = add_noise(signal, sigma, seeds[0])
    noisy_tilt = add_noise(signal_tilt, sigma_tilt, seeds[1])
    mmax = min(config.mmax_spectrum, (config.n_times - 1) // 2)
    spectrum = power_spectrum(signal, times, freqs, planet, model, mmax)
    spectrum_noisy = power_spectrum(noisy, times, freqs, planet, model, mmax)
    lap("noise_and_spectra")
    lmax = config.lmax
    truth = truth_alm(tx, lmax)
    results = {
        "analytic_noisy": invert_analytic(noisy, times, freqs, planet, model, lmax, noise_sigma=sigma),
        "analytic_clean": invert_analytic(signal, times, freqs, planet, model, lmax),
    }
    lap("inversion_analytic")
    results["regularized_noisy"] = invert_regularized(noisy, times, freqs, planet, model, lmax,
                                                      noise_sigma=sigma)
    lap("inversion_regularized")
    results["regularized_tilt_noisy"] = invert_regularized(noisy_tilt, times, freqs, planet_tilt, model,
                                                           lmax, noise_sigma=sigma_tilt)
    results["regularized_tilt_clean"] = invert_regularized(signal_tilt, times, freqs, planet_tilt, model,
                                                           lmax)
    lap("inversion_tilted")
    return Products(planet, planet_tilt, model, times, freqs, tx, signal, signal_tilt, noisy, noisy_tilt,
                    float(sigma), float(sigma_tilt), spectrum, spectrum_noisy, truth, results, timings)


def mode_masks(lmax: int) -> dict:
    """Boolean masks over the packed (l, m): ``even`` (l + m even), ``odd_m`` (l + m odd, m ≠ 0), ``all``."""
    from workers.harmonics import lm_arrays

    l, m = lm_arrays(lmax)
    return {"even": (l + m) % 2 == 0, "odd_m": ((l + m) % 2 == 1) & (m != 0),
            "all": np.ones(l.size, bool)}


def _metrics(result, truth, mask, lmax, grid):
    from workers.inversion import map_correlation, mode_correlation, mode_errors

    alm = np.where(np.isfinite(result.alm), result.alm, 0.0)
    n = int(np.count_nonzero(mask & np.isfinite(result.alm)))
    everything = np.ones(mask.size, bool)
    return {
        "mode_correlation": mode_correlation(result.alm, truth, mask, lmax=lmax, l_min=1),
        "map_correlation": map_correlation(result.alm, truth, mask, lmax=lmax, n_lat=grid[0], n_lon=grid[1]),
        "rms_rel_error": mode_errors(result.alm, truth, mask, lmax=lmax)["rms_rel"],
        "n_modes": n,
        "full_map_correlation": map_correlation(alm, truth, everything, lmax=lmax, n_lat=grid[0], n_lon=grid[1]),
    }


def accuracy_rows(products: Products, config: PaperConfig) -> list[dict]:
    """Correlations of each reconstruction with the catalogue truth (pure).

    Each row: ``key``, ``figure``, ``data``, ``method``, ``modes`` (the mode set scored) and
    the metrics ``mode_correlation`` (Σ a t*/√(Σ|a|²Σ|t|²) over the set, l ≥ 1),
    ``map_correlation`` (area-weighted Pearson of the maps made from the set),
    ``rms_rel_error``, ``n_modes`` and ``full_map_correlation`` (the recovered map, all of its
    finite modes, against the *full* truth map l ≤ lmax: what a reader sees in the figure).
    """
    lmax, grid = config.lmax, config.map_grid
    masks = mode_masks(lmax)
    r = products.results
    snr = f"SNR {config.snr:g}"
    tilt = f"tilt {config.tilt_deg:g}°"
    cases = [
        ("fig7_analytic_even", "Fig. 7", f"tilt 0, {snr}", "analytic (paper Eqs. 13–16)", "l+m even",
         r["analytic_noisy"], masks["even"]),
        ("fig8a_regularized_even", "Fig. 8a", f"tilt 0, {snr}", "regularized", "l+m even",
         r["regularized_noisy"], masks["even"]),
        ("fig8a_regularized_constrained", "Fig. 8a", f"tilt 0, {snr}", "regularized",
         "modes it constrains", r["regularized_noisy"], r["regularized_noisy"].constrained),
        ("ref_analytic_clean_even", "reference", "tilt 0, noise-free", "analytic", "l+m even",
         r["analytic_clean"], masks["even"]),
        ("fig8b_tilt_odd", "Fig. 8b", f"{tilt}, {snr}", "regularized", "l+m odd, m ≠ 0",
         r["regularized_tilt_noisy"], masks["odd_m"]),
        ("fig8b_tilt_odd_constrained", "Fig. 8b", f"{tilt}, {snr}", "regularized",
         "l+m odd, m ≠ 0, constrained", r["regularized_tilt_noisy"],
         masks["odd_m"] & r["regularized_tilt_noisy"].constrained),
        ("fig8b_tilt_even", "Fig. 8b", f"{tilt}, {snr}", "regularized", "l+m even",
         r["regularized_tilt_noisy"], masks["even"]),
        ("ref_tilt_clean_odd", "reference", f"{tilt}, noise-free", "regularized", "l+m odd, m ≠ 0",
         r["regularized_tilt_clean"], masks["odd_m"]),
    ]
    rows = []
    for key, fig, data, method, modes, res, mask in cases:
        row = {"key": key, "figure": fig, "data": data, "method": method, "modes": modes}
        row.update(_metrics(res, products.truth, np.asarray(mask, bool), lmax, grid))
        row["n_constrained_total"] = int(np.count_nonzero(res.constrained))
        rows.append(row)
    return rows


def _spectrum_contrast(products: Products, harmonics=(1, 5, 20)) -> dict:
    """Median |P̃_m|² of the noise-free signal over the populated band (0.8e-6 < |u| < B) divided by
    the noisy spectrum's median where there is no signal (|u| < 0.5e-6): the per-pixel contrast of Fig. 6 right."""
    u = np.abs(products.freqs.centers)
    band = (u > 0.8e-6) & (u < products.planet.doppler_span)
    empty = u < 0.5e-6
    out = {}
    for m in harmonics:
        if m < products.spectrum.shape[0] and band.any() and empty.any():
            out[f"m{m}"] = float(np.median(products.spectrum[m, band]) / np.median(products.spectrum_noisy[m, empty]))
    return out


def simulation_facts(products: Products, config: PaperConfig, n_top: int = 3) -> dict:
    """Numbers read off the simulated spectrograms (pure): band edge, brightest pixel, σ.

    Returns
    -------
    dict
        ``grid`` (pixels, bin widths), ``observed_max_offset`` (centre of the outermost
        channel with signal) and its channel edges, ``doppler_span`` B, ``brightest_pixel``
        (value [population], time [h], offset, |latitude| = acos(|u|/B), the limb longitude
        and the cities contributing most), ``noise_sigma`` and ``noise_sigma_tilt``.
    """
    from workers.spectrogram import pixel_deposits

    p, times, freqs, planet = products.signal, products.times, products.freqs, products.planet
    b = planet.doppler_span
    nz = np.flatnonzero((p.max(axis=0) > 0) & (freqs.centers > 0))
    j_out = int(nz[np.argmax(freqs.centers[nz])])
    k, j = np.unravel_index(int(np.argmax(p)), p.shape)
    t_h = float(times.centers[k]) / 3600.0
    u = float(freqs.centers[j])
    lat = math.degrees(math.acos(min(1.0, abs(u) / b)))
    # limb longitude: rising limb at −90° − Ωt (u > 0), setting limb at +90° − Ωt (u < 0)
    lon = math.degrees(-math.copysign(math.pi / 2, u) - planet.omega * times.centers[k])
    lon = (lon + 180.0) % 360.0 - 180.0
    tx = products.tx
    src, flat, w = pixel_deposits(tx.lat, tx.lon, tx.power, products.model, planet, times, freqs)
    sel = flat == k * freqs.n + j
    contrib = np.bincount(src[sel], w[sel], minlength=len(tx))
    top = np.argsort(-contrib)[:n_top]
    names = tx.names or tuple(str(i) for i in range(len(tx)))
    return {
        "grid": {"n_times": times.n, "n_channels": freqs.n, "time_bin_s": times.step,
                 "channel_width": freqs.step, "half_span": config.half_span},
        "doppler_span": b,
        "observed_max_offset": float(freqs.centers[j_out]),
        "observed_max_channel": [float(freqs.edges[j_out]), float(freqs.edges[j_out + 1])],
        "brightest_pixel": {
            "value": float(p[k, j]), "time_h": t_h, "offset": u, "abs_latitude_deg": lat,
            "limb_longitude_deg": lon,
            "top_cities": [{"name": names[i], "lat_deg": math.degrees(tx.lat[i]),
                            "lon_deg": math.degrees(tx.lon[i]), "share": float(contrib[i] / p[k, j])}
                           for i in top if contrib[i] > 0]},
        "spectrum_signal_to_noise": _spectrum_contrast(products),
        "noise_sigma": products.sigma,
        "noise_sigma_tilt": products.sigma_tilt,
        "snr": config.snr,
    }


# --------------------------------------------------------------------------- rendering

_STATUS = {"agrees": "✅ agrees", "differs": "⚠ differs", "info": "ℹ info"}


def _fmt(v, unit="") -> str:
    """Compact human formatting for the report tables."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    v = float(v)
    a = abs(v)
    if a != 0 and (a < 1e-2 or a >= 1e6):
        s = f"{v:.4g}"
        mant, _, exp = s.partition("e")
        return f"{mant}e{int(exp)}" if exp else s
    if a >= 1000:
        return f"{v:,.0f}"
    if a >= 100:
        return f"{v:.1f}"
    return f"{v:.4g}" if a >= 1 else f"{v:.3f}"


def _cell(text) -> str:
    """A Markdown table cell: pipes escaped, newlines flattened."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(report: dict) -> str:
    """The report dictionary (as written to report.json) as Markdown (pure)."""
    cfg, sim = report["config"], report["simulation"]
    L = []
    L.append("# technomap paper: numbers and figures reproduced")
    L.append("")
    L.append("Paper: *Rotational Doppler Cartography of Technosignatures on Unresolved Planets* "
             "(Takahashi). Every number below is computed by technomap and set beside the paper's.")
    L.append("")
    run = report["run"]
    L.append(f"Run: {'**reduced (--quick)**, ' if cfg['quick'] else ''}{cfg['n_times']} × {cfg['n_channels']} "
             f"pixels over ±{cfg['half_span']:g}, lmax {cfg['lmax']}, SNR {cfg['snr']:g}, seed {cfg['seed']}, "
             f"{report['catalogue']['n_sources']:,} cities ≥ {cfg['min_population']:,}; "
             f"technomap {run['software_version']}; total {run['total_s']:.1f} s.")
    L.append("")
    L.append("## 1. Numbers the paper quotes")
    L.append("")
    L.append("Evaluated for the paper's configuration (Earth R = 6371 km, sidereal day, 1200 × 600 "
             "pixels over ±2e-6, horizon beam γ = 2.9°, tilt 30° for Fig. 4), independently of the "
             "run's grid. ✅: the code's value rounds to the paper's at the precision the paper prints; "
             "⚠: it does not (explained below the table).")
    L.append("")
    L.append("| # | quantity | where | paper | technomap | unit | paper/technomap | verdict |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for i, q in enumerate(report["quotes"], 1):
        L.append(f"| {i} | {_cell(q['quantity'])} `{q['key']}` | {_cell(q['where'])} | {_cell(q['paper_text'])} | "
                 f"{_fmt(q['computed'])} | {_cell(q['unit'])} | {_fmt(q['ratio'])} | {_STATUS[q['status']]} |")
    L.append("")
    L.append("### How each number was computed, and the disagreements")
    L.append("")
    for i, q in enumerate(report["quotes"], 1):
        flag = "⚠ " if q["status"] == "differs" else ""
        L.append(f"{i}. {flag}**{q['quantity']}** — {q['method']}." + (f" {q['note']}" if q["note"] else ""))
    L.append("")
    L.append("## 2. Read off the simulated spectrograms")
    L.append("")
    bp = sim["brightest_pixel"]
    g = sim["grid"]
    L.append(f"* Grid of this run: {g['n_times']} × {g['n_channels']}, time bin {g['time_bin_s']:.2f} s, "
             f"channel width Δu = {g['channel_width']:.4g}.")
    L.append(f"* Outermost channel with signal (Fig. 3): [{sim['observed_max_channel'][0]:.5g}, "
             f"{sim['observed_max_channel'][1]:.5g}], containing B = {sim['doppler_span']:.5g}.")
    cities_txt = ", ".join(f"{c['name']} ({100 * c['share']:.0f}%)" for c in bp["top_cities"])
    L.append(f"* Brightest pixel (Fig. 3): {bp['value']:.4g} people at t = {bp['time_h']:.2f} h, "
             f"u = {bp['offset']:.4g} (|latitude| ≈ {bp['abs_latitude_deg']:.0f}°, limb longitude "
             f"{bp['limb_longitude_deg']:.0f}°); largest contributions: {cities_txt}.")
    L.append(f"* Noise (Fig. 6): Gaussian, σ = brightest pixel / {sim['snr']:g} = {sim['noise_sigma']:.4g} "
             f"people per pixel; tilted case (Fig. 8b) σ = {sim['noise_sigma_tilt']:.4g}.")
    con = sim.get("spectrum_signal_to_noise") or {}
    if con:
        txt = ", ".join(f"m = {k[1:]}: {v:.3g}" for k, v in con.items())
        L.append(f"* Power spectrum contrast (Fig. 6 right): median signal |P̃_m|² over 0.8e-6 < |u| < B "
                 f"divided by the noise floor: {txt}. Per (m, channel) pixel the signal is below the noise "
                 "at SNR 5; it emerges only after the Legendre projection sums over channels (Figs. 7, 8).")
    L.append("")
    L.append("## 3. Reconstruction accuracy (correlation with the catalogue truth)")
    L.append("")
    L.append("Truth a_lm = Σ p_i conj(Y_lm(city_i)) straight from the catalogue, l ≤ lmax. *mode corr.*: "
             "Re Σ a t* / √(Σ|a|² Σ|t|²) over the mode set (l ≥ 1); *map corr.*: area-weighted Pearson "
             "correlation of the maps built from that set; *full-map corr.*: the recovered map against the "
             "complete truth map (all modes, what the figure shows against Fig. 1).")
    L.append("")
    L.append("| figure | data | method | modes scored | n modes | mode corr. | map corr. | rms rel. error | full-map corr. |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for a in report["accuracy"]:
        L.append(f"| {a['figure']} `{a['key']}` | {_cell(a['data'])} | {_cell(a['method'])} | {_cell(a['modes'])} | {a['n_modes']} | "
                 f"{a['mode_correlation']:.3f} | {a['map_correlation']:.3f} | {a['rms_rel_error']:.3f} | "
                 f"{a['full_map_correlation']:.3f} |")
    L.append("")
    L.append("At tilt 0 no method can see odd l + m (the two equal-Doppler limb points are mirror images "
             "in the equator: the paper's north–south degeneracy), so the maps of Figs. 7 and 8a are "
             "symmetric about the equator. With the axis tilted the degeneracy is lifted except for the "
             "odd zonal modes (m = 0, l odd), and the regularized solver recovers odd l + m, m ≠ 0 modes "
             "(Fig. 8b).")
    L.append("")
    L.append("## 4. Figures")
    L.append("")
    L.append("| file | shows | seconds |")
    L.append("| --- | --- | --- |")
    for name, info in report["figures"].items():
        L.append(f"| [{name}]({name}) | {_cell(info['caption'])} | {info['seconds']:.2f} |")
    L.append("")
    L.append("## 5. Timings")
    L.append("")
    L.append("| step | seconds |")
    L.append("| --- | --- |")
    for k, v in run["timings_s"].items():
        L.append(f"| {k} | {v:.2f} |")
    L.append(f"| **total** | **{run['total_s']:.2f}** |")
    L.append("")
    return "\n".join(L)


# --------------------------------------------------------------------------- figures (I/O)

def _compose(paths, out, title=None):
    """Place PNG panels side by side at equal height in one PNG (for two-panel paper figures)."""
    import matplotlib.image as mpimg
    from workers.plots import _pyplot

    plt = _pyplot()
    imgs = [mpimg.imread(p) for p in paths]
    widths = [im.shape[1] / im.shape[0] for im in imgs]
    h = 5.5
    fig, axes = plt.subplots(1, len(imgs), figsize=(h * sum(widths), h + (0.4 if title else 0)), dpi=110,
                             gridspec_kw={"width_ratios": widths})
    for ax, im in zip(np.atleast_1d(axes), imgs):
        ax.imshow(im, interpolation="lanczos")
        ax.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.005, right=0.995, bottom=0.005, top=0.93 if title else 0.995, wspace=0.01)
    fig.savefig(out)
    plt.close(fig)
    return out


def _map_grid(grid):
    n_lat, n_lon = grid
    lat = -90.0 + 180.0 * (np.arange(n_lat) + 0.5) / n_lat
    lon = -180.0 + 360.0 * (np.arange(n_lon) + 0.5) / n_lon
    return lat, lon


def write_figures(out_dir, products: Products, config: PaperConfig, accuracy: list[dict]) -> dict:
    """Draw every figure into ``out_dir``; returns {file: {"caption", "seconds"}}.

    Uses :mod:`workers.plots` for every panel; two-panel paper figures (4 and 6) are also
    composed into one image.
    """
    from workers.harmonics import synthesize_map
    from workers.plots.globe import plot_visibility_globe
    from workers.plots.maps import plot_city_map, plot_map, plot_map_comparison
    from workers.plots.power_spectrum import plot_power_spectrum
    from workers.plots.spectrogram import plot_spectrogram
    from workers.products import spectrogram_dataset

    out = {}
    acc = {a["key"]: a for a in accuracy}
    P = lambda name: os.path.join(out_dir, name)  # noqa: E731

    def timed(name, fn):
        t = time.perf_counter()
        fn(P(name))
        out[name] = {"caption": FIGURES[name], "seconds": time.perf_counter() - t}

    tx, times, freqs, model = products.tx, products.times, products.freqs, products.model
    units = tx.power_unit

    def ds(power, planet, signal=None):
        return spectrogram_dataset(power, times, freqs, planet=planet, model=model, power_unit=units,
                                   signal=signal)

    timed("fig1_cities.png", lambda p: plot_city_map(np.degrees(tx.lat), np.degrees(tx.lon), tx.power, p,
                                                     min_population=config.min_population))
    timed("fig2_visibility_segments.png", lambda p: plot_visibility_globe(
        p, central_meridians=config.central_meridians, beam_width_deg=config.schematic_beam_deg, tilt_deg=0.0))
    timed("fig3_spectrogram.png", lambda p: plot_spectrogram(
        ds(products.signal, products.planet), p,
        title=f"Fig. 3: axis perpendicular to the line of sight, γ = {config.beam_width_deg:g}°"))
    timed("fig4a_tilt30_geometry.png", lambda p: plot_visibility_globe(
        p, central_meridians=(0.0,), beam_width_deg=config.schematic_beam_deg, tilt_deg=config.tilt_deg))
    timed("fig4b_tilt30_spectrogram.png", lambda p: plot_spectrogram(
        ds(products.signal_tilt, products.planet_tilt), p,
        title=f"Fig. 4 (right): axis tilted {config.tilt_deg:g}° toward the observer"))
    timed("fig4_tilt30.png", lambda p: _compose([P("fig4a_tilt30_geometry.png"), P("fig4b_tilt30_spectrogram.png")],
                                                p, f"Fig. 4: rotation axis tilted {config.tilt_deg:g}°"))
    m = np.arange(products.spectrum.shape[0])
    timed("fig5_power_spectrum.png", lambda p: plot_power_spectrum(
        products.spectrum, m, freqs.centers, p, units=f"{units}²",
        title="Fig. 5: power spectrum |P̃(mΩ, Δf)|² of the Fig. 3 spectrogram"))
    timed("fig6a_noisy_spectrogram.png", lambda p: plot_spectrogram(
        ds(products.noisy, products.planet, signal=products.signal), p, log=False,
        title=f"Fig. 6 (left): Fig. 3 + noise, brightest pixel SNR {config.snr:g}"))
    timed("fig6b_noisy_power_spectrum.png", lambda p: plot_power_spectrum(
        products.spectrum_noisy, m, freqs.centers, p, units=f"{units}²",
        title=f"Fig. 6 (right): power spectrum of the noisy spectrogram (SNR {config.snr:g})"))
    timed("fig6_noise.png", lambda p: _compose([P("fig6a_noisy_spectrogram.png"), P("fig6b_noisy_power_spectrum.png")],
                                               p, f"Fig. 6: noisy spectrogram (SNR {config.snr:g}) and its power spectrum"))
    lat, lon = _map_grid(config.map_grid)
    latr, lonr = np.radians(lat), np.radians(lon)
    lmax = config.lmax
    r = products.results
    map_units = f"{units} sr⁻¹"
    masks = mode_masks(lmax)
    truth = products.truth

    def tmap(mask):
        return synthesize_map(np.where(mask, truth, 0.0), lmax, latr, lonr).real

    def rmap(res, mask=None):
        a = np.where(np.isfinite(res.alm), res.alm, 0.0)
        if mask is not None:
            a = np.where(mask, a, 0.0)
        return synthesize_map(a, lmax, latr, lonr).real

    a7 = acc["fig7_analytic_even"]
    timed("fig7_map_analytic.png", lambda p: plot_map(
        lat, lon, rmap(r["analytic_noisy"]), p, units=map_units,
        title=(f"Fig. 7: analytic reconstruction, l ≤ {lmax}, SNR {config.snr:g} "
               f"(corr. with truth on l+m even: {a7['mode_correlation']:.3f})")))
    a8 = acc["fig8a_regularized_even"]
    timed("fig8a_map_regularized_vs_truth.png", lambda p: plot_map_comparison(
        tmap(masks["even"]), rmap(r["regularized_noisy"]), lat, lon, p, units=map_units,
        titles=(f"truth, l ≤ {lmax}, l+m even modes", f"regularized reconstruction, SNR {config.snr:g}"),
        suptitle=(f"Fig. 8a: tilt 0, regularized vs truth on l+m even: mode corr. {a8['mode_correlation']:.3f}, "
                  f"map corr. {a8['map_correlation']:.3f} (analytic, Fig. 7: {a7['mode_correlation']:.3f})")))
    ao, aoc = acc["fig8b_tilt_odd"], acc["fig8b_tilt_odd_constrained"]
    timed("fig8b_tilt30_odd_modes.png", lambda p: plot_map_comparison(
        tmap(masks["odd_m"]), rmap(r["regularized_tilt_noisy"], masks["odd_m"]), lat, lon, p, units=map_units,
        titles=(f"truth, l ≤ {lmax}, odd l+m, m ≠ 0 (invisible at tilt 0)",
                f"regularized, tilt {config.tilt_deg:g}°, SNR {config.snr:g}: same modes"),
        suptitle=(f"Fig. 8b: odd l+m (m ≠ 0) modes recovered with the axis tilted {config.tilt_deg:g}°: "
                  f"mode corr. {ao['mode_correlation']:.3f} over all {ao['n_modes']} such modes, "
                  f"{aoc['mode_correlation']:.3f} over the {aoc['n_modes']} constrained ones")))
    af = acc["fig8b_tilt_even"]
    timed("fig8b_tilt30_full_map.png", lambda p: plot_map_comparison(
        tmap(masks["all"]), rmap(r["regularized_tilt_noisy"]), lat, lon, p, units=map_units,
        titles=(f"truth, l ≤ {lmax}, all modes", f"regularized, tilt {config.tilt_deg:g}°, SNR {config.snr:g}"),
        suptitle=(f"Fig. 8b: full map, tilt {config.tilt_deg:g}°: corr. with the full truth map "
                  f"{af['full_map_correlation']:.3f} (tilt 0, Fig. 8a: {a8['full_map_correlation']:.3f})")))
    return out


# --------------------------------------------------------------------------- orchestration (I/O)

def _atomic_write(path, text):
    tmp = f"{path}.tmp-{uuid.uuid4().hex[:8]}"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.generic,)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def run_paper(out_dir, config: PaperConfig | None = None, *, log=None) -> dict:
    """Regenerate every figure and write ``report.md`` and ``report.json`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or path-like
        Directory (created if missing; must not be a file).
    config : PaperConfig, optional
        Default: the paper's configuration.
    log : callable, optional
        Called with one progress line per step (the CLI passes ``click.echo``).

    Returns
    -------
    dict
        The report (what report.json holds).
    """
    from workers.products import software_version

    config = config or PaperConfig()
    out_dir = os.fspath(out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"out: {out_dir!r} exists and is not a directory; give a directory path")
    os.makedirs(out_dir, exist_ok=True)
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    products = compute_products(config)
    say(f"simulated and inverted in {time.perf_counter() - t0:.1f} s "
        f"({products.times.n} x {products.freqs.n} pixels, lmax {config.lmax})")
    t = time.perf_counter()
    sim = simulation_facts(products, config)
    quotes = quoted_numbers(beam_width_deg=config.beam_width_deg, tilt_deg=config.tilt_deg,
                            observed_max_offset=sim["observed_max_offset"])
    acc = accuracy_rows(products, config)
    t_numbers = time.perf_counter() - t
    t = time.perf_counter()
    figures = write_figures(out_dir, products, config, acc)
    t_fig = time.perf_counter() - t
    say(f"wrote {len(figures)} figures in {t_fig:.1f} s")
    timings = dict(products.timings)
    timings["numbers_and_scores"] = t_numbers
    timings["figures"] = t_fig
    report = {
        "config": asdict(config),
        "catalogue": dict(products.tx.provenance, n_sources=len(products.tx)),
        "quotes": [dict(asdict(q), ratio=q.ratio) for q in quotes],
        "simulation": sim,
        "accuracy": acc,
        "figures": figures,
        "run": {"software_version": software_version(), "timings_s": timings,
                "total_s": time.perf_counter() - t0},
    }
    report = _jsonable(report)
    _atomic_write(os.path.join(out_dir, "report.json"), json.dumps(report, indent=2, ensure_ascii=False) + "\n")
    _atomic_write(os.path.join(out_dir, "report.md"), render_markdown(report))
    flagged = [q.key for q in quotes if q.status == "differs"]
    say(f"wrote {os.path.join(out_dir, 'report.md')} and report.json: {len(quotes)} quoted numbers, "
        f"{len(flagged)} flagged ({', '.join(flagged)})")
    return report
