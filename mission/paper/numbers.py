"""Every number the paper quotes, as a table: each row the quote and how technomap recomputes it (pure).

:data:`QUOTES` holds one :class:`QuoteRow` per number the paper prints — Secs. 1 and 5 (the
equatorial speed and B), Sec. 2 (dwell per crossing, rise-to-set, the visible band at a tilt,
with Fig. 4), Sec. 4 (grid and surface pixels, the limb strip of Fig. 2, the link budget of
paper Eq. 17) and the Fig. 3 caption (where features sit in time and offset). A row gives the
quote as printed, where it stands, its value and unit, the precision it is judged at, and a
small function of :class:`PaperSetup` that recomputes it. :func:`quoted_numbers` evaluates
the table into :class:`~mission.paper.quote.Quote` rows with their verdicts.

The numbers are always evaluated for the paper's configuration (Earth, sidereal day,
1200 × 600 pixels over ±2e-6, γ = 2.9°, tilt 30°), whatever grid the figures use.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .quote import Quote, make_quote

__all__ = ["QUOTES", "PaperSetup", "QuoteRow", "quoted_numbers"]

#: Paper Sec. 1 representative EIRPs [W]: airport radar, TV broadcast transmitter.
AIRPORT_RADAR_EIRP_W = 1e10
TV_TRANSMITTER_EIRP_W = 1e6


# --------------------------------------------------------------------------- the paper's setup

class PaperSetup:
    """The configuration the quotes are evaluated for, and the values several rows share.

    ``planet`` (R, Ω, B = RΩ/c), the spectrogram grids ``times``/``freqs``, the horizon
    ``beam`` and ``delta`` model of width γ, and ``rot`` (one rotation in one bin); the shared
    derived values are computed once, on first use.
    """

    def __init__(self, beam_width_deg=2.9, tilt_deg=30.0, n_times=1200, n_channels=600, half_span=2e-6,
                 observed_max_offset=None):
        from workers.emission import DeltaModel, HorizonBeam
        from workers.geometry import Planet
        from workers.grids import FrequencyGrid, TimeGrid

        self.beam_width_deg, self.tilt_deg = beam_width_deg, tilt_deg
        self.n_times, self.n_channels = n_times, n_channels
        self.observed_max_offset = observed_max_offset
        self.gamma = math.radians(beam_width_deg)
        self.planet = planet = Planet()
        self.R, self.omega, self.b = planet.radius, planet.omega, planet.doppler_span
        self.times = TimeGrid.rotations(planet.period, n_times)
        self.freqs = FrequencyGrid.symmetric(half_span, n_channels)
        self.beam = HorizonBeam(beam_width=self.gamma)
        self.delta = DeltaModel(beam_width=self.gamma)
        self.rot = TimeGrid(0.0, planet.period, 1)

    @cached_property
    def lon_km(self):
        """Surface pixel in longitude at the equator, R Ω Δt [km]."""
        return self.R * self.omega * self.times.step / 1e3

    @cached_property
    def rows_km(self):
        """π R / n_channels [km]: the channels read as latitude rows over 180°."""
        return math.pi * self.R / self.n_channels / 1e3

    @cached_property
    def n_half(self):
        """Channels between u = 0 and u = B."""
        return self.b / self.freqs.step

    @cached_property
    def mean_km(self):
        """Mean latitude extent of one channel over 0–90°, (π/2) R / (B/Δu) [km]."""
        return (math.pi / 2) * self.R / self.n_half / 1e3

    @cached_property
    def lat50(self):
        """Latitude [deg] at which one channel spans 50 km."""
        return math.degrees(math.asin(min(1.0, self.R * self.freqs.step / (self.b * 50e3))))

    @cached_property
    def per_km(self):
        """c Δu / Ω: a channel's latitude extent at 90° [km]."""
        return self.R * self.freqs.step / self.b / 1e3

    @cached_property
    def strip_km(self):
        """Length of the red equatorial arc of Fig. 2 (workers.plots.globe.visibility_segments) [km]."""
        from workers.plots.globe import visibility_segments

        eq = [a for a in visibility_segments(0.0, self.beam_width_deg, lat_step_deg=10.0) if a.lat_deg == 0.0]
        return self.R * float(np.mean([a.length_rad for a in eq])) / 1e3

    @cached_property
    def link(self):
        """Paper Eq. 17 as written: :func:`workers.linkbudget.paper_quotes` by name."""
        from workers.linkbudget import paper_quotes

        return {x.name: x for x in paper_quotes()}

    def offset_at_t0(self, lon_deg):
        """Fractional offset of an equatorial source at ``lon_deg`` at t = 0."""
        from workers.geometry import fractional_offset

        return float(fractional_offset(0.0, math.radians(lon_deg), 0.0, 0.0, 0.0, self.b))

    @cached_property
    def tilt_band(self):
        """(southernmost, northernmost) visible latitude [deg] at ``tilt_deg`` (geometry.track, 0.001° scan)."""
        from workers.geometry import track

        lat = np.radians(np.linspace(-90.0, 90.0, 180_001))
        tr = track(lat, math.radians(self.tilt_deg), 0.0)
        lo, hi = self.beam.support
        vis = (tr.amplitude > 1e-12) & (tr.offset + tr.amplitude >= lo) & (tr.offset - tr.amplitude <= hi)
        lat_vis = np.degrees(lat[vis])
        return float(lat_vis.min()), float(lat_vis.max())


def _dwell_min(s):
    """truth.limb_crossings of an equatorial source in the horizon beam: t_end − t_start [min]."""
    from workers.truth import limb_crossings

    cr = limb_crossings(np.array([0.0]), np.array([0.0]), s.beam, s.planet, s.rot)
    return float(np.mean(cr["t_end_s"] - cr["t_start_s"])) / 60.0


def _rise_to_set_h(s):
    """truth.limb_crossings, delta beam, equatorial source: setting − rising time [h]."""
    from workers.grids import TimeGrid
    from workers.truth import limb_crossings

    crd = limb_crossings(np.array([0.0]), np.array([0.0]), s.delta, s.planet, TimeGrid(0.0, s.planet.period, 2))
    t_rise = crd["t_start_s"][crd["u_start"] > 0]
    t_set = crd["t_start_s"][crd["u_start"] < 0]
    t_set = t_set[t_set > t_rise[0]]
    return (t_set[0] - t_rise[0]) / 3600.0


def _rising_time_h(lat_deg, lon_deg, planet, model_delta, rotation):
    """Time [h] at which a point source crosses the rising (blueshifted) limb, from the truth code."""
    from workers.truth import limb_crossings

    cr = limb_crossings(np.radians([lat_deg]), np.radians([lon_deg]), model_delta, planet, rotation)
    t = cr["t_start_s"][cr["u_start"] > 0]
    return float(t[0]) / 3600.0 if t.size else float("nan")


# --------------------------------------------------------------------------- notes built from the setup

def _note_b(s):
    note = ("B = R Ω / c. The paper's '~1.6e-6' is 470 m/s / c = 1.568e-6 rounded; the correct "
            "1.550e-6 is 3% lower, within the '~' of the quote.")
    if s.observed_max_offset is not None:
        note += (f" In this run's simulated Fig. 3 spectrogram the outermost channel holding signal "
                 f"is centred at {s.observed_max_offset:.4g} (it contains B).")
    return note


def _note_lat_rows(s):
    return (f"No construction available from the {s.n_times} × {s.n_channels} grid gives 50 km. (a) The "
            f"{s.n_channels} frequency pixels read as latitude rows over 180°: πR/{s.n_channels} = "
            f"{s.rows_km:.1f} km, the same as the longitude pixel. (b) The true latitude extent of one "
            f"channel, R Δu/(B sin α) = c Δu/(Ω sin α) = {s.per_km:.1f} km / sin α, averages "
            f"(π/2) c Δu / Ω = {s.mean_km:.1f} km over 0–90° ({s.n_half:.1f} channels between 0 and B) "
            f"and equals 50 km only at |α| ≈ {s.lat50:.0f}°. (c) πR/400 = {math.pi * s.R / 400 / 1e3:.1f} km "
            "would need 400 latitude rows. The 50 km is flagged as unexplained; the area 1650 km² is "
            "simply 33 km × 50 km.")


def _note_tilt_band(s):
    return (f"Latitudes whose track ξ = A cos χ + C enters the horizon beam [0, sin γ] "
            f"(geometry.track, 0.001° scan). Geometric limits ∓(90° − θ) = ∓{90 - s.tilt_deg:g}°; the "
            f"beam extends the northern one by γ to 90° − θ + γ, as the paper says ('broadens this "
            f"boundary by O(γ)').")


_LINK_BUDGET_NOTE = (
    "Paper Eq. 17 evaluated exactly as written (workers.linkbudget). The printed prefactor "
    "38.0 ly is 2.245 × the formula (5.04 × in d²). The two quotes are consistent with each "
    "other (the paper's own scaling law with 38.0 ly gives 9.95 ly for 7e8 W), so one slip "
    "in the prefactor propagated to both. It is not the polarisation count (n_pol = 2 "
    "gives 20.1 ly) nor a dropped 4π (60.0 ly); SNR 2 in place of 10 (37.9 ly), or an "
    "SEFD of 0.34 Jy, would reproduce it. The cause cannot be confirmed; technomap uses "
    "the formula.")


# --------------------------------------------------------------------------- the table

@dataclass(frozen=True)
class QuoteRow:
    """One number the paper quotes and how technomap recomputes it.

    ``quantity``, ``paper_text``, ``paper``, ``tol``, ``note`` and ``abs_tol`` are constants
    or, where they depend on the configuration (the tilt, the grid), functions of the
    :class:`PaperSetup`; ``value`` always is one. ``tol`` is the relative precision of the
    verdict, ``abs_tol`` an absolute one used instead; ``status`` (a function of the setup)
    overrides the numeric verdict for quotes without a number (a sign).
    """

    key: str
    quantity: str | Callable
    where: str
    paper_text: str | Callable
    paper: float | None | Callable
    unit: str
    tol: float | Callable
    value: Callable
    method: str
    note: str | Callable = ""
    abs_tol: float | None | Callable = None
    status: Callable | None = None

    def evaluate(self, s: PaperSetup) -> Quote:
        """The :class:`~mission.paper.quote.Quote` of this row for the setup ``s``, with its verdict."""
        def get(v):
            return v(s) if callable(v) else v

        return make_quote(self.key, get(self.quantity), self.where, get(self.paper_text), get(self.paper),
                          self.value(s), self.unit, get(self.tol), self.method, get(self.note),
                          abs_tol=get(self.abs_tol), status=None if self.status is None else self.status(s))


def _rising(key, what, lat_deg, lon_deg, paper_text, hour, tol_h):
    """A Fig. 3 caption row: the hour at which a feature crosses the rising limb (within ``tol_h`` h)."""
    return QuoteRow(
        key, what, "Fig. 3 caption", paper_text, hour, "h", tol_h / hour,
        lambda s: _rising_time_h(lat_deg, lon_deg, s.planet, s.delta, s.rot),
        "truth.limb_crossings (delta beam): time of the blueshifted crossing",
        "Rising limb at longitude −90° − Ω t: t = ((−90° − lon) mod 360°) / 360° × P.",
        abs_tol=tol_h)


#: Every number the paper quotes, in the order the report prints them.
QUOTES: tuple[QuoteRow, ...] = (
    # ---- Sec. 1 / Sec. 5: equatorial speed and maximum fractional offset
    QuoteRow(
        "equatorial_speed", "Earth's equatorial rotation speed", "Secs. 1 and 5", "470 m/s", 470.0, "m/s",
        5 / 470, lambda s: s.R * s.omega,
        "R Ω with R = 6371 km (Planet.radius, IUGG mean radius) and the sidereal day",
        "470 m/s is 1.2% high: R Ω is 464.6 m/s for the mean radius and 465.1 m/s for the equatorial "
        "radius 6378.137 km (463.3 m/s with a 24 h day); 470 m/s would need R ≈ 6445 km. The slip "
        "carries into B: 470 m/s / c = 1.568e-6."),
    QuoteRow(
        "max_fractional_offset", "maximum fractional frequency offset B/f0", "Secs. 1, 2 and 5",
        "~1.6e-6", 1.6e-6, "1", 0.1 / 1.6, lambda s: s.b, "Planet.doppler_span = R Ω / c", _note_b),

    # ---- Sec. 2: dwell per crossing, rise-to-set interval, rotation period
    QuoteRow(
        "dwell_per_crossing", "visibility per limb crossing (equator, axis ⟂ line of sight)", "Sec. 2",
        "approximately 12 minutes", 12.0, "min", 1 / 12, _dwell_min,
        "truth.limb_crossings of an equatorial source, horizon beam 0 ≤ elevation ≤ γ: t_end − t_start",
        "γ/Ω = (2.9°/360°) × 23.934 h. A source at latitude α stays ≈ γ/(Ω cos α)."),
    QuoteRow(
        "rise_to_set", "rising (blueshifted) to setting (redshifted) limb crossing", "Sec. 2",
        "approximately 12 hours", 12.0, "h", 1 / 12, _rise_to_set_h,
        "truth.limb_crossings, delta beam, equatorial source: setting − rising time",
        "Half a sidereal rotation, P/2 = 11.97 h; the paper rounds the rotation to 24 h."),
    QuoteRow(
        "rotation_period", "rotation period spanned by the spectrogram", "Secs. 2 and 4", "24 h", 24.0, "h",
        1 / 24, lambda s: s.planet.period / 3600.0, "Planet.period (IERS sidereal day 86164.0905 s)",
        "The paper uses 24 h; the rotational signal repeats with the sidereal day (23.934 h)."),

    # ---- Sec. 4: grid and surface pixels
    QuoteRow(
        "time_bin", "time bin of the 1200 × 600 spectrogram", "Sec. 4", "72 sec", 72.0, "s", 0.5 / 72,
        lambda s: s.times.step, "TimeGrid.rotations(sidereal day, 1200).step",
        "The paper divides 24 h by 1200 (72 s exactly); one sidereal rotation gives 71.80 s."),
    QuoteRow(
        "pixel_lon", "surface pixel in longitude (equator)", "Sec. 4", "33 km", 33.0, "km", 0.5 / 33,
        lambda s: s.lon_km, "R Ω Δt: the distance the equator turns in one time bin (= 2πR/1200)",
        "At latitude α the longitude pixel is 33.4 cos α km."),
    QuoteRow(
        "pixel_lat_rows", "surface pixel in latitude: 600 rows over 180°", "Sec. 4", "50 km", 50.0, "km",
        0.5 / 50, lambda s: s.rows_km, "π R / n_channels", _note_lat_rows),
    QuoteRow(
        "pixel_lat_channel_mean", "surface pixel in latitude: mean latitude extent of one channel",
        "Sec. 4", "50 km", 50.0, "km", 0.5 / 50, lambda s: s.mean_km,
        "(π/2) R / (B/Δu), Δu = FrequencyGrid.symmetric(2e-6, 600).step",
        lambda s: (f"The physical reading of the paper's latitude pixel: 90° of latitude spread over the "
                   f"{s.n_half:.1f} channels between u = 0 and B gives {s.mean_km:.1f} km on average, "
                   f"{100 * (1 - s.mean_km / 50):.0f}% below 50 km (the constructions tried are listed in "
                   f"the row above).")),
    QuoteRow(
        "pixel_lat_50km_latitude", "latitude at which one channel spans 50 km", "Sec. 4", "—", None,
        "deg", float("nan"), lambda s: s.lat50, "asin(R Δu / (B × 50 km))",
        "Where the paper's 50 km would hold for the true channel extent."),
    QuoteRow(
        "pixel_area", "surface pixel area (longitude pixel × mean channel latitude extent)", "Sec. 4",
        "1650 km²", 1650.0, "km²", 50 / 1650, lambda s: s.lon_km * s.mean_km,
        "pixel_lon × pixel_lat_channel_mean",
        "The paper's 1650 km² is 33 km × 50 km; it inherits the unexplained 50 km."),
    QuoteRow(
        "limb_strip_length", "instantaneous visible limb segment (equator, in longitude)", "Sec. 4",
        "640 km", 640.0, "km", 5 / 640, lambda s: s.strip_km,
        "workers.plots.globe.visibility_segments (the red arcs of Fig. 2) at γ = 2.9°, equator: R × arc",
        "The horizon beam 0 ≤ x ≤ R sin γ gives an arc of γ in longitude, R γ = 322 km (at any "
        "latitude the arc is ≈ γ/cos α in longitude, so ≈ R γ in length). The paper's 640 km is "
        "2 R γ = 645 km: what its visibility condition 'x ≤ R γ' gives when read as |x| ≤ R γ, a band "
        "straddling the limb (like its Gaussian beam of Eq. 5, centred on x = 0) that counts sources "
        "up to γ behind the limb, whose signal the planet blocks. That reading contradicts the "
        "paper's own 12-minute dwell (it would give 23 min); R γ is consistent with it."),
    QuoteRow(
        "limb_strip_area", "limb strip summed in one pixel (strip length × 50 km)", "Sec. 4",
        "32,000 km²", 32000.0, "km²", 500 / 32000, lambda s: s.strip_km * 50.0,
        "limb_strip_length × the paper's 50 km latitude pixel",
        lambda s: (f"Half the paper's value because the strip is R γ = {s.strip_km:.0f} km, not 2 R γ. With "
                   f"the channel's mean latitude extent ({s.mean_km:.1f} km) instead of 50 km: "
                   f"{s.strip_km * s.mean_km:,.0f} km².")),

    # ---- Sec. 4: link budget (paper Eq. 17)
    QuoteRow(
        "d_max_airport_radar", "d_max, EIRP 1e10 W, SEFD 1.7 Jy, SNR 10, Δt 300 s, Δν 10 Hz",
        "Sec. 4, Eq. 17", "38.0 ly", 38.0, "ly", 0.05 / 38, lambda s: s.link["d_max_airport_radar"].formula_value,
        "linkbudget.max_distance via paper_quotes()", _LINK_BUDGET_NOTE),
    QuoteRow(
        "stars_within_d_max", "stars within d_max (scaled from the paper's ~500 within 38 ly)", "Sec. 4",
        "about 500 nearest stars", 500.0, "stars", 100 / 500,
        lambda s: 500.0 * (s.link["d_max_airport_radar"].formula_value / 38.0) ** 3,
        "500 × (d_max / 38 ly)³ (uniform stellar density; technomap has no star catalogue)",
        "A consequence of the d_max slip: with the formula's reach, a volume-limited sample holds "
        "(16.9/38)³ ≈ 9% as many stars as the paper says."),
    QuoteRow(
        "brightest_pixel_eirp", "brightest-pixel EIRP, d 10 ly, SEFD 1.7 Jy, SNR 5, Δt 72 s, Δν 10 Hz",
        "Sec. 4", "≈ 7e8 W", 7e8, "W", 1 / 7, lambda s: s.link["brightest_pixel_eirp"].formula_value,
        "linkbudget.min_eirp via paper_quotes()", "Same slip as d_max: quote/formula = 0.196 ≈ 1/5.04."),
    QuoteRow(
        "tv_equivalents", "brightest-pixel EIRP in TV broadcast transmitters (1e6 W each)", "Sec. 4",
        "about 700", 700.0, "transmitters", 100 / 700,
        lambda s: s.link["brightest_pixel_eirp"].formula_value / TV_TRANSMITTER_EIRP_W,
        "brightest_pixel_eirp / 1e6 W (paper Sec. 1 TV EIRP)",
        "Recomputed with the formula's EIRP: ~3,600 TV-class transmitters; the paper's 700 follows "
        "from its 7e8 W."),
    QuoteRow(
        "airport_radar_fraction", "brightest-pixel EIRP as a fraction of an airport radar (1e10 W)",
        "Sec. 4", "about 7%", 7.0, "%", 1 / 7,
        lambda s: 100.0 * s.link["brightest_pixel_eirp"].formula_value / AIRPORT_RADAR_EIRP_W,
        "100 × brightest_pixel_eirp / 1e10 W (paper Sec. 1 airport-radar EIRP)",
        "Recomputed with the formula's EIRP: ~36% of an airport radar; the paper's 7% follows from "
        "its 7e8 W."),

    # ---- Fig. 3 caption: where features sit in time and offset
    QuoteRow(
        "offset_90w_t0", "offset of an equatorial source at 90° W at t = 0", "Fig. 3 caption",
        "positive (blueshift)", None, "1", float("nan"), lambda s: s.offset_at_t0(-90.0),
        "geometry.fractional_offset(lat 0, lon −90°, t = 0)",
        lambda s: f"Positive, +B, as the caption says; 90° E gives {s.offset_at_t0(90.0):+.3g} (negative).",
        status=lambda s: "agrees" if (s.offset_at_t0(-90.0) > 0 > s.offset_at_t0(90.0)) else "differs"),
    QuoteRow(
        "desert_gap_offset", "offset of a 20° latitude source at the limb (desert gap)", "Fig. 3 caption",
        "about 1.4e-6", 1.4e-6, "1", 0.1 / 1.4, lambda s: s.b * math.cos(math.radians(20.0)),
        "B cos 20° (Planet.doppler_span)",
        "The Sahara spans ≈ 15–30° N: B cos 15°…cos 30° = 1.50e-6…1.34e-6."),
    _rising("tokyo_rising", "Japan (Tokyo 35.7° N, 139.7° E) at the rising limb", 35.7, 139.7,
            "around 08:00", 8.0, 1.0),
    _rising("india_rising", "India (Delhi 28.6° N, 77.2° E) at the rising limb", 28.6, 77.2,
            "near 13:00", 13.0, 0.5),
    _rising("sahara_rising", "Sahara centre (20° N, 10° E) at the rising limb", 20.0, 10.0,
            "between ~17:00 and 19:00", 18.0, 1.0),
    _rising("brazil_rising", "eastern tip of South America (7.2° S, 34.8° W) at the rising limb", -7.2, -34.8,
            "by ~20:00", 20.0, 1.0),

    # ---- Sec. 2 / Fig. 4: visible latitudes at the tilt
    QuoteRow(
        "tilt_band_south", lambda s: f"southernmost visible latitude, axis tilted {s.tilt_deg:g}°",
        "Sec. 2, Fig. 4", lambda s: f"{90 - s.tilt_deg:g}° S", lambda s: -(90.0 - s.tilt_deg), "deg",
        lambda s: s.beam_width_deg / (90 - s.tilt_deg), lambda s: s.tilt_band[0],
        "geometry.track over latitudes", _note_tilt_band, abs_tol=lambda s: s.beam_width_deg * 1.001),
    QuoteRow(
        "tilt_band_north", lambda s: f"northernmost visible latitude, axis tilted {s.tilt_deg:g}°",
        "Sec. 2, Fig. 4", lambda s: f"{90 - s.tilt_deg:g}° N (+O(γ))", lambda s: 90.0 - s.tilt_deg, "deg",
        lambda s: s.beam_width_deg / (90 - s.tilt_deg), lambda s: s.tilt_band[1],
        "geometry.track over latitudes", _note_tilt_band, abs_tol=lambda s: s.beam_width_deg * 1.001),
)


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
        note of the maximum-offset row (from :func:`~mission.paper.scores.simulation_facts`).

    Returns
    -------
    list of Quote
        In the order the report prints them (the order of :data:`QUOTES`).

    Notes
    -----
    Code paths used: :class:`workers.geometry.Planet` (R, Ω, B = RΩ/c),
    :class:`workers.grids.TimeGrid`/``FrequencyGrid`` (bin widths),
    :func:`workers.truth.limb_crossings` (dwell per crossing, rise/set and rising times),
    :func:`workers.plots.globe.visibility_segments` (the limb strip drawn in Fig. 2),
    :func:`workers.geometry.track` (visible latitudes at a tilt),
    :func:`workers.linkbudget.paper_quotes` (paper Eq. 17 as written).
    """
    setup = PaperSetup(beam_width_deg, tilt_deg, n_times, n_channels, half_span, observed_max_offset)
    return [row.evaluate(setup) for row in QUOTES]
