"""Campaign specification: pydantic v2 models read from YAML or JSON.

Every physical field is stored as a float in the unit named in its description (the
canonical unit) and accepts either a bare number in that unit or a string with units that
astropy parses (``"10 lyr"``, ``"23.93 h"``, ``"1.42 GHz"``). Bounds are checked after the
conversion and reported with the field path (``observation.nights: ...``).

The JSON Schema in ``schemas/campaign.schema.json`` is generated from these models
(``python -m mission.schemas``); ``tests/test_schemas.py`` fails when they drift.
"""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import (AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError,
                      WithJsonSchema, field_validator, model_validator)

SCHEMA_VERSION = 1
SIDEREAL_DAY_H = 23.9344696


def _to_unit(unit: str):
    def convert(value: Any) -> Any:
        if isinstance(value, str):
            from workers.units import to_value

            text = value.strip()
            try:
                return float(text)
            except ValueError:
                pass
            try:  # astropy, with "ly" as an alias of "lyr" (workers.units)
                return to_value(text, unit)
            except ValueError as exc:
                raise ValueError(f"{exc} (e.g. '1 {unit}')") from None
        if isinstance(value, bool):
            raise ValueError("expected a number or a quantity string")
        return value

    return convert


def Q(unit: str, description: str, **bounds):
    """A float field in ``unit`` that also accepts astropy quantity strings."""
    parts = []
    for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if key in bounds:
            parts.append(f"{sym} {bounds[key]:g}")
    rng = f"; must be {' and '.join(parts)}" if parts else ""
    desc = f"{description} [{unit}]: a number in {unit} or a string with units{rng}"
    schema = {"anyOf": [{"type": "number", **{k: v for k, v in
                                             {"exclusiveMinimum": bounds.get("gt"), "minimum": bounds.get("ge"),
                                              "exclusiveMaximum": bounds.get("lt"), "maximum": bounds.get("le")}.items()
                                             if v is not None}},
                        {"type": "string"}], "description": desc, "x-unit": unit}
    return Annotated[float, BeforeValidator(_to_unit(unit)), Field(description=desc, allow_inf_nan=False, **bounds),
                     WithJsonSchema(schema)]


def _printable(value: str) -> str:
    """Names end up in file names, netCDF/HDF5 attributes and filterbank headers, which cannot
    carry control characters: a NUL in a campaign name made its ``stack.nc`` a permanent 409
    (issue 26). Refused here, at the spec, with the rule."""
    bad = sorted({f"U+{ord(c):04X}" for c in value if ord(c) < 0x20 or 0x7F <= ord(c) < 0xA0})
    if bad:
        raise ValueError(f"control characters are not allowed (found {', '.join(bad)}); use 1-200 printable "
                         "characters")
    if value != value.strip():
        raise ValueError("leading or trailing white space is not allowed; use 1-200 printable characters")
    return value


#: a name that products carry (campaign, study, telescope, band): 1-200 printable characters
Name = Annotated[str, Field(min_length=1, max_length=200, description="1-200 printable characters (no control "
                                                                          "characters, no leading or trailing space)"),
               AfterValidator(_printable)]


def _check_time(value: str, scale: str, message: str) -> str:
    """``value`` if astropy reads it as a time in ``scale``; else ValueError(message)."""
    from astropy.time import Time

    try:
        Time(value, scale=scale)
    except ValueError:
        raise ValueError(message) from None
    return value


#: bounds on a ``ylm`` catalogue string (admission work grows with terms x pixels)
YLM_MAX_TERMS, YLM_MAX_DEGREE, YLM_MAX_CHARS = 64, 90, 2000


class _Model(BaseModel):
    """Base of every spec model: unknown keys, NaN/±inf and booleans given for numbers are refused.

    (pydantic's lax mode would read ``"nights": true`` as 1 and accept JSON ``Infinity``,
    which switched noise off silently.)
    """

    model_config = ConfigDict(extra="forbid", validate_default=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_booleans_for_numbers(cls, data):
        if isinstance(data, dict):
            for name, field in cls.model_fields.items():
                value = data.get(field.alias or name)
                if isinstance(value, bool) and not _takes_bool(field.annotation):
                    raise ValueError(f"{name}: expected a number or string, got the boolean {str(value).lower()}")
        return data


def _takes_bool(annotation) -> bool:
    import typing

    return annotation is bool or bool in typing.get_args(annotation)


class PlanetSpec(_Model):
    """The emitting planet (paper Section 2)."""

    radius: Q("km", "planet radius", gt=0, le=1e6) = 6371.0
    rotation_period: Q("h", "sidereal rotation period", gt=0, le=1e5) = SIDEREAL_DAY_H
    tilt: Q("deg", "axis polar angle θ (0 = perpendicular to the line of sight)", ge=0, le=180) = 0.0
    azimuth: Q("deg", "axis azimuth φ", ge=-360, le=360) = 0.0
    phase_at_start: Q("deg", "rotation angle of the prime meridian from the sub-observer meridian at the campaign start",
                      ge=-360, le=360) = 0.0


class OrbitSpec(_Model):
    """Keplerian orbit of the planet about its star (line-of-sight velocity of the transmitters)."""

    period: Q("d", "orbital period", gt=0, le=1e7)
    k_planet: Q("km/s", "planet line-of-sight velocity semi-amplitude", ge=0, le=1000)
    eccentricity: float = Field(0.0, ge=0, lt=1, description="orbital eccentricity [1], 0 <= e < 1")
    omega: Q("deg", "argument of periastron of the planet", ge=-360, le=360) = 90.0
    t_periastron: float = Field(61000.0, description="time of periastron [MJD in BJD_TDB: barycentric dynamical "
                                "time at the solar-system barycentre, BJD_TDB - 2400000.5, as published "
                                "ephemerides give it]", allow_inf_nan=False)
    systemic_rv: Q("km/s", "systemic radial velocity of the star (positive = receding)", ge=-1000, le=1000) = 0.0


class TargetSpec(_Model):
    """A catalogue target by name, or explicit coordinates, plus the planet and its orbit."""

    name: str | None = Field(None, description="catalogue target name (see `technomap targets`)")
    ra: Q("deg", "ICRS right ascension", ge=0, lt=360) | None = None
    dec: Q("deg", "ICRS declination", ge=-90, le=90) | None = None
    distance: Q("pc", "distance", gt=0, le=1e6) | None = None
    pm_ra_cosdec: Q("mas/yr", "proper motion in right ascension times cos(dec), with explicit ra/dec",
                    ge=-1e5, le=1e5) | None = None
    pm_dec: Q("mas/yr", "proper motion in declination, with explicit ra/dec", ge=-1e5, le=1e5) | None = None
    parallax: Q("mas", "parallax, with explicit ra/dec (sets the distance when 'distance' is not given)",
                gt=0, le=1e4) | None = None
    radial_velocity: Q("km/s", "star's radial velocity for its space motion (perspective acceleration), with "
                       "explicit ra/dec; the systemic Doppler term is orbit.systemic_rv", ge=-1e4, le=1e4) | None = None
    epoch: str = Field("J2000.0", description="epoch of ra/dec with proper motion (Julian year 'J2016.0' or ISO "
                       "8601 TDB), e.g. 'J2016.0' for Gaia DR3")
    planet: PlanetSpec = PlanetSpec()
    orbit: OrbitSpec | Literal["catalog", "none"] = Field(
        "catalog", description="Keplerian orbit, 'catalog' (from the target catalogue) or 'none'")

    @field_validator("epoch")
    @classmethod
    def _epoch(cls, v):
        return _check_time(v, "tdb", f"epoch: {v!r} is not a Julian epoch ('J2000.0') or an ISO 8601 time")

    @model_validator(mode="after")
    def _name_or_coordinates(self):
        motion = [k for k in ("pm_ra_cosdec", "pm_dec", "parallax", "radial_velocity") if getattr(self, k) is not None]
        if motion and (self.ra is None or self.dec is None):
            raise ValueError(f"target.{motion[0]}: needs explicit 'ra' and 'dec' (a catalogue target brings its "
                             "own proper motion)")
        if (self.pm_ra_cosdec is None) != (self.pm_dec is None):
            raise ValueError("target: give both 'pm_ra_cosdec' and 'pm_dec', or neither")
        if self.name is not None:
            from mission.catalogs import get_target

            try:
                get_target(self.name)
            except KeyError as exc:
                raise ValueError(str(exc)) from None
        return self


class TransmitterSpec(_Model):
    """Which transmitters the planet hosts (paper Fig. 1 by default)."""

    catalog: Literal["cities", "ylm", "csv"] = "cities"
    min_population: int = Field(100_000, ge=15_000, description="city threshold [people]; power = population")
    ylm: str | None = Field(None, max_length=YLM_MAX_CHARS,
                            description=f"for catalog 'ylm': terms 'L,M[,re|im][,coeff]' joined by '+' (at most "
                                        f"{YLM_MAX_TERMS} terms, degree L <= {YLM_MAX_DEGREE})")
    csv_path: str | None = Field(None, description="for catalog 'csv': file with columns lat, lon, power (deg)")

    @model_validator(mode="after")
    def _needs(self):
        if self.catalog == "ylm":
            if not self.ylm:
                raise ValueError("catalog 'ylm' needs the field 'ylm', e.g. '2,1,re'")
            from workers.transmitters import parse_ylm_terms

            if self.ylm.count("+") >= YLM_MAX_TERMS:  # bound the work before parsing
                raise ValueError(f"ylm: more than {YLM_MAX_TERMS} terms; the map is evaluated once per term per pixel")
            terms = parse_ylm_terms(self.ylm)
            top = max(t[0] for t in terms)
            if top > YLM_MAX_DEGREE:
                raise ValueError(f"ylm: degree L = {top} is above the limit of {YLM_MAX_DEGREE}")
        if self.catalog == "csv" and not self.csv_path:
            raise ValueError("catalog 'csv' needs the field 'csv_path'")
        return self

    def catalog_spec(self) -> str:
        return {"cities": "cities", "ylm": f"ylm:{self.ylm}", "csv": self.csv_path}[self.catalog]


class EmissionSpec(_Model):
    """Emission model (see workers.emission)."""

    model: Literal["horizon", "gaussian", "delta"] = "horizon"
    beam_width: Q("deg", "vertical beam width γ", gt=0, le=90) = 2.9
    beam_profile: Literal["box", "gaussian"] = "box"
    line_width: float = Field(0.0, ge=0, le=1e-4, description="Gaussian line σ as a fractional offset [1]")


class TelescopeSpec(_Model):
    """A user-defined telescope (same fields as the catalogue)."""

    name: Name
    sefd: Q("Jy", "system equivalent flux density", gt=0)
    sefd_freq: Q("GHz", "frequency the SEFD applies at", gt=0) = 1.4
    lat: Q("deg", "site geodetic latitude", ge=-90, le=90)
    lon: Q("deg", "site east longitude", ge=-180, le=360)
    height: Q("m", "site height", ge=-500, le=9000) = 0.0
    min_elevation: Q("deg", "minimum elevation", ge=0, lt=90) = 15.0
    channel: Q("Hz", "narrowest SETI channel", gt=0) | None = None
    bands: str | None = Field(
        None, max_length=500, description="receiver bands 'name:f_lo-f_hi:sefd' in GHz and Jy, ';'-separated "
        "(e.g. 'L:1-2:10; S:2-4:20'); observation.f0 must lie in one, whose SEFD is used. Default: one band "
        "over all frequencies with 'sefd'")

    @field_validator("bands")
    @classmethod
    def _bands(cls, v):
        if v is not None:
            from mission.catalogs import parse_bands

            if not parse_bands(v):
                raise ValueError("give at least one band 'name:f_lo-f_hi:sefd' (GHz, Jy)")
        return v

    def to_catalog_dict(self) -> dict:
        return {"name": self.name, "sefd_jy": self.sefd, "sefd_freq_ghz": self.sefd_freq, "lat_deg": self.lat,
                "lon_deg": self.lon, "height_m": self.height, "min_elevation_deg": self.min_elevation,
                "channel_hz": self.channel, "bands": self.bands}


#: most sites of one ground network
MAX_SITES = 16
_WINDOW = re.compile(r"^\s*([01]?\d|2[0-4]):([0-5]\d)\s*-\s*([01]?\d|2[0-4]):([0-5]\d)\s*$")


def parse_window(text: str) -> tuple[float, float]:
    """``"HH:MM-HH:MM"`` (local time) → (start, end) in hours; an end at or before the start
    runs past midnight (``"18:00-06:00"``); ValueError naming the rule."""
    m = _WINDOW.match(str(text))
    if not m or int(m[1]) * 60 + int(m[2]) > 1440 or int(m[3]) * 60 + int(m[4]) > 1440:
        raise ValueError(f"{text!r} is not a local-time window 'HH:MM-HH:MM' between 00:00 and 24:00, "
                         "e.g. '18:00-06:00'")
    a, b = int(m[1]) + int(m[2]) / 60, int(m[3]) + int(m[4]) / 60
    if a == b % 24 and a == b:
        raise ValueError(f"{text!r} is empty: its start equals its end (use '00:00-24:00' for all day)")
    return a, b


class SiteSpec(_Model):
    """One site of a ground network: a telescope at its own place, with its own receiver band and
    SEFD, elevation limit and local operating hours (``observer.network``)."""

    telescope: Union[str, TelescopeSpec] = Field(
        description="catalogue telescope name (see `technomap telescopes`) or a user-defined telescope")
    sefd: Q("Jy", "SEFD override for this site (default: the SEFD of the receiver band holding observation.f0)",
            gt=0) | None = None
    band: Name | None = Field(None, description="receiver band name (default: the band holding observation.f0, "
                              "which must lie in the band named)")
    min_elevation: Q("deg", "elevation limit at this site (default: the telescope's)", ge=0, lt=90) | None = None
    utc_offset: Q("h", "time zone of operation: local time = UTC + utc_offset (default: local mean solar time, "
                  "east longitude / 15 deg per hour)", ge=-14, le=14) | None = None
    windows: list[str] | None = Field(
        None, min_length=1, max_length=24, description="local-time operating windows 'HH:MM-HH:MM' (an end at or "
        "before the start runs past midnight, e.g. '18:00-06:00'); the site observes only inside them. Default: "
        "all day")

    @field_validator("windows")
    @classmethod
    def _windows(cls, v):
        for w in v or ():
            parse_window(w)
        return v

    def resolved_telescope(self):
        """The site's :class:`mission.catalogs.Telescope` (catalogue or user-defined)."""
        from mission.catalogs import Telescope, get_telescope

        tel = self.telescope
        return get_telescope(tel) if isinstance(tel, str) else Telescope.from_dict(tel.to_catalog_dict())

    def receiver(self, f0_ghz: float, field: str = "observation.f0") -> tuple[str, float]:
        """(band name, SEFD [Jy]) of this site at ``f0_ghz``: the named band (``f0_ghz`` must lie in
        it) or the band holding ``f0_ghz``; the SEFD is ``sefd`` when given. ValueError naming ``field``."""
        tel = self.resolved_telescope()
        if self.band is None:
            band = tel.band_at(f0_ghz, field=field)
        else:
            band = next(b for b in tel.bands if b.name == self.band)
            if not band.f_lo_ghz <= f0_ghz <= band.f_hi_ghz:
                raise ValueError(f"{field}: {f0_ghz:g} GHz is outside the band {band} of {tel.name}; choose {field} "
                                 "inside it or another band")
        return band.name, (float(self.sefd) if self.sefd is not None else float(band.sefd_jy))

    @model_validator(mode="after")
    def _known(self):
        if isinstance(self.telescope, str):
            from mission.catalogs import get_telescope

            try:
                get_telescope(self.telescope)
            except KeyError as exc:
                raise ValueError(str(exc)) from None
        if self.band is not None:
            names = [b.name for b in self.resolved_telescope().bands]
            if self.band not in names:
                raise ValueError(f"band: {self.band!r} is not a receiver band of {self.resolved_telescope().name} "
                                 f"(bands: {', '.join(names)})")
        return self


class ObserverSpec(_Model):
    """Where the spectra are taken: a ground telescope or network, the Moon (looking at Earth), or far away."""

    kind: Literal["ground", "moon", "distant", "moon_reflection"] = Field(
        "distant", description="ground: a telescope looking at a target; moon: Earth seen from the Moon; "
        "distant: far away; moon_reflection: Earth's leakage reflected by the Moon into the ground 'telescope'")
    telescope: Union[str, TelescopeSpec, None] = Field(
        None, description="catalogue telescope name or a user-defined telescope; its SEFD sets the link budget "
        "(a network of one site; give 'network' instead for several)")
    network: list[SiteSpec] | None = Field(
        None, min_length=1, max_length=MAX_SITES,
        description=f"ground: 1-{MAX_SITES} sites observing the same campaign, each with its own windows, band, SEFD, "
        "elevation limit and time zone; overlapping windows of different sites are separate blocks")
    sefd: Q("Jy", "SEFD for a moon/distant observer without a telescope", gt=0) | None = None
    sun_max_altitude: Q("deg", "observe only while the Sun is below this altitude (ground)", ge=-90, le=90) | None = None

    def sites(self) -> list[SiteSpec]:
        """The sites of the campaign: ``network`` as given, ``[SiteSpec(telescope=telescope)]`` for one
        telescope (a network of one), ``[]`` without either."""
        if self.network is not None:
            return list(self.network)
        return [SiteSpec(telescope=self.telescope)] if self.telescope is not None else []

    def resolved_telescope(self):
        """The catalogue or user-defined :class:`mission.catalogs.Telescope` (None without one);
        for a network, its first site's (:meth:`sites` lists them all)."""
        sites = self.sites()
        return sites[0].resolved_telescope() if sites else None

    @model_validator(mode="after")
    def _telescope(self):
        if self.network is not None and self.telescope is not None:
            raise ValueError("observer: give either 'telescope' (one site) or 'network' (several), not both")
        if self.network is not None and self.kind != "ground":
            raise ValueError(f"observer.network: only a ground observer has a network of sites (kind 'ground', "
                             f"got {self.kind!r})")
        if isinstance(self.telescope, str):
            from mission.catalogs import get_telescope

            try:
                get_telescope(self.telescope)
            except KeyError as exc:
                raise ValueError(str(exc)) from None
        if self.kind == "ground" and self.telescope is None and self.network is None:
            raise ValueError("a ground observer needs 'telescope' or 'network'")
        if self.kind == "moon_reflection" and not isinstance(self.telescope, (str, TelescopeSpec)):
            raise ValueError("a moon_reflection observer needs 'telescope' (the receiving telescope)")
        return self


#: letters of a cadence pattern: 'A' is the target (ON), every other letter an OFF position
CADENCE_LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
CADENCE_MAX_SCANS = 64


class CadenceSpec(_Model):
    """An ON–OFF cadence applied inside every observing window (Breakthrough Listen's ABACAD).

    The window is filled from its start with scans of ``dwell`` seconds separated by
    ``slew`` seconds, taking the pattern's letters in turn and repeating it; a scan that
    would end after the window is not taken (no partial scans). Only the ON scans ('A')
    give target data: each is a block of the campaign. OFF scans point ``off_offset`` away
    and hold radiometer noise only (`technomap export --cadence-set`).
    """

    pattern: str = Field(..., min_length=2, max_length=CADENCE_MAX_SCANS,
                         description=f"scan order, 2-{CADENCE_MAX_SCANS} capital letters: 'A' = the target (ON), "
                                     "any other letter = an OFF position, e.g. 'ABACAD' (needs at least one A and "
                                     "one OFF)")
    dwell: Q("s", "length of each scan (ON or OFF)", gt=0, le=86400)
    slew: Q("s", "time between consecutive scans (no data)", ge=0, le=86400) = 0.0
    off_offset: Q("arcmin", "angular distance of the OFF positions from the target (recorded in the OFF "
                  "files' positions, along declination)", gt=0, le=10800) = 30.0

    @field_validator("pattern")
    @classmethod
    def _pattern(cls, v):
        rule = (f"use 2-{CADENCE_MAX_SCANS} capital letters A-Z, 'A' = the target (ON) and other letters = OFF "
                "positions, e.g. 'ABACAD'")
        bad = sorted({c for c in v if c not in CADENCE_LETTERS})
        if bad:
            raise ValueError(f"{v!r} holds {', '.join(repr(c) for c in bad)}; {rule}")
        if "A" not in v or set(v) == {"A"}:
            raise ValueError(f"{v!r} needs at least one ON scan 'A' and one OFF scan; {rule}")
        return v

    @property
    def n_on(self) -> int:
        return self.pattern.count("A")


class ObservationSpec(_Model):
    """When and how finely the spectra are sampled."""

    start: str = Field("2027-01-15T00:00:00", description="campaign start (UTC, ISO 8601)")
    nights: int = Field(1, ge=1, le=3650, description="ground: nights; moon/distant: blocks")
    block_duration: Q("h", "moon/distant: length of each block", gt=0, le=240) = SIDEREAL_DAY_H
    time_step: Q("s", "time bin (default: rotation period / 1200)", gt=0, le=86400) | None = None
    channels: int = Field(600, ge=2, le=65536, description="rest-frame channels [1]")
    span: float = Field(2e-6, gt=0, le=1e-3, description="rest-frame band half-span as a fractional offset [1]")
    channel_width: Q("Hz", "channel width (overrides span)", gt=0) | None = None
    f0: Q("GHz", "rest frequency of the transmitters", gt=0, le=1000) = 1.0
    cadence: CadenceSpec | None = Field(
        None, description="ON-OFF cadence inside each window (e.g. pattern 'ABACAD', dwell '5 min', slew '1 min'); "
        "only ON scans give target data. Default: the target all window long")

    @field_validator("start")
    @classmethod
    def _iso(cls, v):
        return _check_time(v, "utc", f"start: {v!r} is not an ISO 8601 UTC time, e.g. '2027-01-15T00:00:00'")


class NoiseSpec(_Model):
    """Radiometer noise: none, a target brightest-pixel SNR (paper), or the link budget (Eq. 17)."""

    kind: Literal["none", "snr", "link_budget"] = "none"
    snr: float | None = Field(None, gt=0, description="brightest-pixel SNR per block (kind 'snr')")
    eirp_per_person: Q("W", "EIRP per unit source power (kind 'link_budget')", gt=0) | None = None
    eirp_total: Q("W", "total EIRP of all transmitters (kind 'link_budget')", gt=0) | None = None
    npol: Literal[1, 2] = 1
    statistics: Literal["gaussian", "chi2"] = "gaussian"

    @model_validator(mode="after")
    def _complete(self):
        if self.kind == "snr" and self.snr is None:
            raise ValueError("kind 'snr' needs 'snr'")
        if self.kind == "link_budget" and (self.eirp_per_person is None) == (self.eirp_total is None):
            raise ValueError("kind 'link_budget' needs exactly one of 'eirp_per_person' or 'eirp_total'")
        return self


class InversionSpec(_Model):
    lmax: int = Field(20, ge=1, le=60, description="largest spherical-harmonic degree")
    method: Literal["analytic", "regularized"] = "regularized"
    noise_scale: Literal["estimated", "known"] = Field(
        "estimated", description="regularized: 'estimated' lets the evidence fit the noise scale (the per-pixel σ "
        "only sets relative weights) where the data call for it; 'known' trusts σ exactly. Either way the map is "
        "fitted above lmax (about 2.4 lmax) and those modes are integrated out, which is what keeps high-SNR maps "
        "right; the noise scale alone does not")


class CampaignSpec(_Model):
    """A multi-night observing campaign of one planet's transmitters."""

    schema_version: Literal[1] = SCHEMA_VERSION
    name: Name = "campaign"
    target: TargetSpec = TargetSpec()
    transmitters: TransmitterSpec = TransmitterSpec()
    emission: EmissionSpec = EmissionSpec()
    observer: ObserverSpec = ObserverSpec()
    observation: ObservationSpec = ObservationSpec()
    noise: NoiseSpec = NoiseSpec()
    seed: int = Field(0, ge=0, le=2**63 - 1)
    inversion: InversionSpec = InversionSpec()

    @model_validator(mode="after")
    def _consistent(self):
        kind = self.observer.kind
        if kind == "ground" and self.target.name is None and (self.target.ra is None or self.target.dec is None):
            raise ValueError("target: a ground observer needs a catalogue 'name' or explicit 'ra' and 'dec'")
        if kind in ("moon", "moon_reflection") and self.target.name is not None:
            raise ValueError(f"target: a {kind} observer looks at Earth; leave 'target.name' empty")
        if self.observer.telescope is not None:  # f0 in one of its receiver bands (the band sets the SEFD)
            self.observer.resolved_telescope().band_at(self.observation.f0, field="observation.f0")
        for i, site in enumerate(self.observer.network or ()):  # each site's band holds f0 too
            site.receiver(self.observation.f0, field="observation.f0" if site.band is None
                          else f"observer.network.{i}.band")
        if self.noise.kind == "link_budget":
            if self.observer.telescope is None and self.observer.network is None and self.observer.sefd is None:
                raise ValueError("noise: a link budget needs observer.telescope, observer.network or observer.sefd")
            if kind not in ("moon", "moon_reflection") and self.target.name is None and self.target.distance is None:
                raise ValueError("noise: a link budget needs target.distance (or a catalogue target)")
        return self

    def spec_hash(self) -> str:
        """SHA-256 of the canonical JSON of the spec (identifies a campaign store)."""
        data = self.model_dump(mode="json")
        if data["observation"].get("cadence") is None:  # specs from before cadences keep their hash (and stores)
            data["observation"].pop("cadence", None)
        canon = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()


def _fields_at(model, loc) -> list[str]:
    """Field names of the sub-model that holds the field at ``loc`` (``[]`` when unknown)."""
    import typing

    for part in loc[:-1]:
        field = getattr(model, "model_fields", {}).get(part) if isinstance(part, str) else None
        if field is None:
            return []
        subs = [t for t in (field.annotation, *typing.get_args(field.annotation))
                if isinstance(t, type) and issubclass(t, BaseModel)]
        if not subs:
            return []
        model = subs[0]
    return list(getattr(model, "model_fields", {}))


def format_errors(exc: ValidationError, model=None) -> list[str]:
    """One line per error: ``field.path: message``; an unknown field of ``model`` names the
    nearest allowed field (a typo such as ``rotaton_period``)."""
    import difflib

    out = []
    for err in exc.errors():
        parts = [p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-"))]
        loc = ".".join(str(p) for p in parts)
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden" and model is not None and parts:
            allowed = _fields_at(model, parts)
            near = difflib.get_close_matches(str(parts[-1]), allowed, n=1, cutoff=0.6)
            msg = (f"unknown field; did you mean {near[0]!r}?" if near else
                   f"unknown field; allowed here: {', '.join(allowed)}" if allowed else msg)
        if not loc and re.match(r"[a-z_][\w.]*: ", msg):  # a cross-field check names its own field path
            out.append(msg)
        else:
            out.append(f"{loc or '<root>'}: {msg}")
    return out


class SpecError(ValueError):
    """A spec that does not validate; ``lines`` holds one ``path: message`` per error."""

    def __init__(self, lines: list[str], source: str = "spec"):
        self.lines = lines
        super().__init__(f"{source}: {len(lines)} error(s): " + "; ".join(lines))


def parse_spec(data: Any, source: str = "spec", model=CampaignSpec):
    """Validate a mapping (already parsed YAML/JSON) into ``model``; raise :class:`SpecError`."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_errors(exc, model), source) from None


def load_spec(path, model=CampaignSpec):
    """Read a campaign spec from a YAML or JSON file (by content; JSON is YAML)."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise SpecError([f"<file>: cannot read {p}: {exc.strerror}"], str(p)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpecError([f"<file>: not valid YAML/JSON: {str(exc).splitlines()[0]}"], str(p)) from None
    if not isinstance(data, dict):
        raise SpecError(["<root>: the spec must be a mapping"], str(p))
    return parse_spec(data, str(p), model)


def _units_of(schema: dict, node: dict, data, defs: dict):
    """Attach units to the numbers of ``data`` whose schema carries ``x-unit`` (in place)."""
    if "$ref" in node:
        node = defs[node["$ref"].rsplit("/", 1)[-1]]
    if isinstance(data, dict):
        for key, sub in node.get("properties", {}).items():
            if key not in data:
                continue
            options = [sub] + sub.get("anyOf", [])
            unit = next((o.get("x-unit") for o in options if "x-unit" in o), None)
            if unit is not None and isinstance(data[key], (int, float)) and not isinstance(data[key], bool):
                data[key] = f"{data[key]!r} {unit}"
                continue
            items = next((o["items"].get("x-unit") for o in options if "x-unit" in o.get("items", {})), None)
            if items is not None and isinstance(data[key], list):  # a list of quantities (a study axis)
                data[key] = [f"{v!r} {items}" if isinstance(v, (int, float)) and not isinstance(v, bool) else v
                             for v in data[key]]
                continue
            for o in options:
                if "$ref" in o or "properties" in o:
                    _units_of(schema, o, data[key], defs)


def dump_spec(spec: BaseModel, fmt: str = "yaml") -> str:
    """The spec as YAML or JSON, physical values written with their units (``"6371.0 km"``), in
    the units the spec chose where it records them (a study's ``axes.units``: ``"10.0 lyr"``)."""
    data = spec.model_dump(mode="json", exclude_none=True)
    schema = type(spec).model_json_schema()
    _units_of(schema, schema, data, schema.get("$defs", {}))
    if hasattr(spec, "in_display_units"):
        spec.in_display_units(data)
    if fmt == "json":
        return json.dumps(data, indent=2)
    import yaml

    return yaml.safe_dump(data, sort_keys=False)


def example_spec(observer: str = "distant") -> CampaignSpec:
    """A small valid campaign of each observer kind (each runs in well under a minute)."""
    if observer == "ground":
        return CampaignSpec(
            name="ska-proxima-b", target=TargetSpec(name="Proxima Cen b", orbit="catalog"),
            observer=ObserverSpec(kind="ground", telescope="SKA1-Mid"),
            observation=ObservationSpec(start="2027-03-01T00:00:00", nights=2, time_step=144.0, channels=400,
                                        f0=1.42),
            noise=NoiseSpec(kind="link_budget", eirp_per_person=1e5), inversion=InversionSpec(lmax=8))
    if observer == "network":  # the ground example on three sites spread in longitude (21 E, 148 E, 58 W)
        spec = example_spec("ground")
        spec.name = "network-proxima-b"
        spec.observer = ObserverSpec(kind="ground", network=[SiteSpec(telescope=t) for t in
                                                             ("SKA1-Mid", "Parkes", "IAR 30m")])
        return CampaignSpec.model_validate(spec.model_dump())
    if observer == "moon":
        return CampaignSpec(
            name="earth-from-the-moon", target=TargetSpec(orbit="none"),
            observer=ObserverSpec(kind="moon", sefd=10.0),
            observation=ObservationSpec(start="2027-01-15T00:00:00", nights=3, block_duration=24.84,
                                        time_step=144.0, channels=300, f0=1.0),
            noise=NoiseSpec(kind="snr", snr=20.0), inversion=InversionSpec(lmax=10))
    if observer == "distant":
        return CampaignSpec(
            name="distant-earth-twin", target=TargetSpec(orbit="none", planet=PlanetSpec(tilt=20.0)),
            observer=ObserverSpec(kind="distant", sefd=1.7),
            observation=ObservationSpec(nights=6, time_step=SIDEREAL_DAY_H * 3600 / 600, channels=300),
            noise=NoiseSpec(kind="snr", snr=10.0), inversion=InversionSpec(lmax=10))
    if observer == "moon_reflection":  # README "Test the method on Earth": the 1.4-GHz example, shortened
        return CampaignSpec(
            name="earth-by-moon-bounce", target=TargetSpec(orbit="none"),
            observer=ObserverSpec(kind="moon_reflection", telescope="FAST"),
            observation=ObservationSpec(start="2027-01-20T00:00:00", nights=2, time_step=144.0, channels=300,
                                        f0=1.42),
            noise=NoiseSpec(kind="snr", snr=20.0), inversion=InversionSpec(lmax=8))
    raise ValueError(f"observer: must be one of ground, network, moon, distant, moon_reflection, got {observer!r}")
