"""Telescope and target catalogs, with a source for every value.

The data live in ``telescopes.csv`` and ``targets.csv`` next to this module. Every value
column ``<field>`` has a companion ``<field>_source`` column holding a citation, a
derivation starting with ``"D:"``, or a string starting with ``"estimate"`` (a recalled or
assumed value to be checked before it is relied on). Empty values (e.g. an unknown SETI
channel width) are allowed only for optional fields and then carry ``"unknown: ..."``.

The Python API exposes frozen dataclasses holding astropy Quantities:

>>> from mission.catalogs import get_telescope, get_target
>>> get_telescope("ska1 mid").sefd                                # doctest: +SKIP
<Quantity 1.7 Jy>
>>> get_target("proxima-cen-b").distance                          # doctest: +SKIP
<Quantity 1.3012 pc>

Names are matched ignoring case, spaces, hyphens and other punctuation, against the
name and its aliases; unknown names raise :class:`UnknownNameError` (a ``KeyError``)
whose message lists the known names. A user-defined telescope (e.g. from a campaign spec)
is built with :meth:`Telescope.from_dict` from the float fields ``name, sefd_jy,
sefd_freq_ghz, lat_deg, lon_deg, height_m, min_elevation_deg, channel_hz``.

Conventions: coordinates are ICRS degrees at the stated epoch (J2000.0); longitudes are
east-positive geodetic (WGS84); ``sefd`` is the SEFD quoted at ``sefd_freq`` (the L band);
each telescope's receiver ``bands`` carry an SEFD each, which applies across its band (no
frequency scaling within it; :meth:`Telescope.sefd_at`, :mod:`.bands`).
"""
from __future__ import annotations

import csv
import functools
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from types import MappingProxyType
from typing import Any, Mapping

import astropy.units as u

from .bands import Band, BandError, band_at, parse_bands

__all__ = [
    "UnknownNameError",
    "Band",
    "BandError",
    "Telescope",
    "Target",
    "telescopes",
    "targets",
    "get_telescope",
    "parse_bands",
    "get_target",
    "normalize_name",
    "TELESCOPE_FIELDS",
    "TARGET_FIELDS",
]


class UnknownNameError(KeyError):
    """A telescope or target name that is not in the catalog; the message lists known names."""

    def __str__(self) -> str:  # KeyError would wrap the message in quotes
        return str(self.args[0]) if self.args else ""


def normalize_name(name: str) -> str:
    """Lookup key: case-folded, with everything but letters and digits removed.

    ``"Barnard's star b"``, ``"barnards-star-b"`` and ``"BARNARDS STAR B"`` share a key.
    """
    return re.sub(r"[^0-9a-z]", "", str(name).casefold())


#: Telescope float fields (CSV column / ``from_dict`` key -> (attribute, unit, optional)).
TELESCOPE_FIELDS: dict[str, tuple[str, u.UnitBase, bool]] = {
    "sefd_jy": ("sefd", u.Jy, False),
    "sefd_freq_ghz": ("sefd_freq", u.GHz, False),
    "lat_deg": ("lat", u.deg, False),
    "lon_deg": ("lon", u.deg, False),
    "height_m": ("height", u.m, False),
    "min_elevation_deg": ("min_elevation", u.deg, False),
    "channel_hz": ("channel", u.Hz, True),
}

#: Target float fields (CSV column -> (attribute, unit, optional)).
TARGET_FIELDS: dict[str, tuple[str, u.UnitBase, bool]] = {
    "ra_deg": ("ra", u.deg, False),
    "dec_deg": ("dec", u.deg, False),
    "distance_pc": ("distance", u.pc, False),
    "rv_kms": ("rv", u.km / u.s, False),
    "period_d": ("period", u.day, False),
    "k_ms": ("k", u.m / u.s, True),
    "mp_mearth": ("mp", u.earthMass, True),
    "a_au": ("a", u.AU, True),
    "mstar_msun": ("mstar", u.solMass, True),
    "pmra_masyr": ("pmra", u.mas / u.yr, True),
    "pmdec_masyr": ("pmdec", u.mas / u.yr, True),
}

# Allowed ranges, as (low, high, low_inclusive, high_inclusive, description).
_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    "sefd_jy": (0.0, math.inf, False, False, "a positive finite flux density"),
    "sefd_freq_ghz": (0.0, math.inf, False, False, "a positive finite frequency"),
    "lat_deg": (-90.0, 90.0, True, True, "a latitude in [-90, 90]"),
    "lon_deg": (-180.0, 360.0, True, False, "a longitude in [-180, 360)"),
    "height_m": (-1000.0, 10000.0, True, True, "a site height in [-1000, 10000]"),
    "min_elevation_deg": (0.0, 90.0, True, False, "an elevation limit in [0, 90)"),
    "channel_hz": (0.0, math.inf, False, False, "a positive finite channel width"),
    "ra_deg": (0.0, 360.0, True, False, "a right ascension in [0, 360)"),
    "dec_deg": (-90.0, 90.0, True, True, "a declination in [-90, 90]"),
    "distance_pc": (0.0, math.inf, False, False, "a positive finite distance"),
    "rv_kms": (-1000.0, 1000.0, True, True, "a radial velocity in [-1000, 1000]"),
    "period_d": (0.0, math.inf, False, False, "a positive finite period"),
    "k_ms": (0.0, math.inf, False, False, "a positive finite semi-amplitude"),
    "mp_mearth": (0.0, math.inf, False, False, "a positive finite planet mass"),
    "a_au": (0.0, math.inf, False, False, "a positive finite semi-major axis"),
    "mstar_msun": (0.0, math.inf, False, False, "a positive finite stellar mass"),
    "pmra_masyr": (-1e5, 1e5, True, True, "a proper motion in [-1e5, 1e5]"),
    "pmdec_masyr": (-1e5, 1e5, True, True, "a proper motion in [-1e5, 1e5]"),
}


def _to_value(key: str, value: Any, unit: u.UnitBase) -> float:
    """Convert a float (in ``unit``), Quantity or quantity string to a checked float."""
    try:
        if isinstance(value, u.Quantity):
            x = value.to_value(unit)
        elif isinstance(value, str):
            from workers.units import parse_quantity  # "ly" is an alias of "lyr"

            q = parse_quantity(value)
            x = q.value if q.unit == u.dimensionless_unscaled else q.to_value(unit)
        else:
            x = float(value)
    except (u.UnitsError, TypeError, ValueError):
        raise ValueError(f"{key}: must be a number in {unit} or a Quantity convertible to {unit}, got {value!r}") from None
    lo, hi, lo_in, hi_in, what = _RANGES[key]
    ok = math.isfinite(x) and (x >= lo if lo_in else x > lo) and (x <= hi if hi_in else x < hi)
    if not ok:
        raise ValueError(f"{key}: must be {what} {unit}, got {x!r} {unit}")
    return x


def _check_fields(obj: Any, spec: Mapping[str, tuple[str, u.UnitBase, bool]]) -> None:
    """Normalise every Quantity attribute of a frozen dataclass to its canonical unit."""
    for key, (attr, unit, optional) in spec.items():
        value = getattr(obj, attr)
        if value is None:
            if not optional:
                raise ValueError(f"{key}: is required ({unit})")
            continue
        object.__setattr__(obj, attr, _to_value(key, value, unit) * unit)


def _is_estimate(sources: Mapping[str, str], key: str) -> bool:
    return sources.get(key, "").strip().lower().startswith("estimate")


@dataclass(frozen=True)
class Telescope:
    """A radio telescope (or phased array) for link budgets and visibility.

    Attributes
    ----------
    name : str
        Catalog name.
    sefd : Quantity [Jy]
        System-equivalent flux density (one polarisation's radiometer SEFD, as quoted).
    sefd_freq : Quantity [GHz]
        Frequency at which ``sefd`` applies.
    lat, lon : Quantity [deg]
        Geodetic (WGS84) site latitude and east longitude.
    height : Quantity [m]
        Site height above the ellipsoid.
    min_elevation : Quantity [deg]
        Lowest elevation the telescope can point to.
    channel : Quantity [Hz] or None
        Narrowest channel of its SETI backend, where known.
    aliases : tuple of str
        Other names accepted by :func:`get_telescope`.
    historical : bool
        True for instruments no longer operating (Arecibo).
    sources : Mapping[str, str]
        Source of each value, keyed by the ``from_dict`` field names (``"sefd_jy"``, ...,
        ``"bands"``).
    notes : str
        Free text.
    bands : tuple of :class:`~.bands.Band`
        Receiver bands with an SEFD each (``telescopes.csv`` column ``bands``,
        ``name:f_lo-f_hi:sefd`` in GHz and Jy). Empty (a user-defined telescope without
        bands): one band ``any`` over all frequencies with ``sefd``.
        :meth:`band_at` picks the band holding a frequency and refuses one outside every band.

    Notes
    -----
    Floats passed to the constructor are taken in the units above; Quantities are
    converted. Values are range-checked on construction (errors name the field).
    """

    name: str
    sefd: u.Quantity
    sefd_freq: u.Quantity
    lat: u.Quantity
    lon: u.Quantity
    height: u.Quantity
    min_elevation: u.Quantity
    channel: u.Quantity | None = None
    aliases: tuple[str, ...] = ()
    historical: bool = False
    sources: Mapping[str, str] = field(default_factory=dict)
    notes: str = ""
    bands: tuple = ()

    def __post_init__(self):
        if not isinstance(self.name, str) or not normalize_name(self.name):
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        _check_fields(self, TELESCOPE_FIELDS)
        bands = parse_bands(self.bands) if isinstance(self.bands, str) else tuple(self.bands)
        if not bands:
            bands = (Band("any", 0.0, math.inf, float(self.sefd.to_value(u.Jy))),)
        object.__setattr__(self, "bands", bands)
        object.__setattr__(self, "aliases", tuple(self.aliases))
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Telescope":
        """Build a (user-defined) telescope from plain fields.

        Parameters
        ----------
        d : Mapping
            Required: ``name``, ``sefd_jy``, ``sefd_freq_ghz``, ``lat_deg``, ``lon_deg``,
            ``height_m``, ``min_elevation_deg``. Optional: ``channel_hz`` (None if unknown),
            ``aliases``, ``historical``, ``sources`` (default ``"user-defined"`` for each
            given value), ``notes``. Numbers are in the unit named by the key; Quantities
            and quantity strings ("1.7 Jy") are converted.

        Raises
        ------
        ValueError
            A missing or unknown key, or a value out of range; the message names the field.
        """
        d = dict(d)
        allowed = {"name", "aliases", "historical", "sources", "notes", "bands", *TELESCOPE_FIELDS}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown telescope field; allowed: {', '.join(sorted(allowed))}")
        for key in ("name", *[k for k, (_, _, opt) in TELESCOPE_FIELDS.items() if not opt]):
            if d.get(key) is None:
                raise ValueError(f"{key}: is required for a telescope")
        kwargs = {attr: d.get(key) for key, (attr, _, _) in TELESCOPE_FIELDS.items()}
        sources = {k: "user-defined" for k in TELESCOPE_FIELDS if d.get(k) is not None}
        sources.update(d.get("sources") or {})
        aliases = d.get("aliases") or ()
        if isinstance(aliases, str):
            aliases = tuple(a.strip() for a in aliases.split(";") if a.strip())
        return cls(name=d["name"], aliases=tuple(aliases), historical=bool(d.get("historical", False)),
                   sources=sources, notes=str(d.get("notes") or ""), bands=d.get("bands") or (), **kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Plain-float fields (the inverse of :meth:`from_dict`), plus aliases and sources."""
        out: dict[str, Any] = {"name": self.name}
        for key, (attr, unit, _) in TELESCOPE_FIELDS.items():
            q = getattr(self, attr)
            out[key] = None if q is None else float(q.to_value(unit))
        out.update(aliases=list(self.aliases), historical=self.historical, sources=dict(self.sources), notes=self.notes,
                   bands="; ".join(f"{b.name}:{b.f_lo_ghz:g}-{b.f_hi_ghz:g}:{b.sefd_jy:g}" for b in self.bands))
        return out

    def is_estimate(self, key: str) -> bool:
        """True if the value of field ``key`` (e.g. ``"sefd_jy"``) is marked as an estimate."""
        return _is_estimate(self.sources, key)

    def band_at(self, freq, field: str = "f0") -> Band:
        """The receiver band holding ``freq`` (Quantity, or GHz); :class:`~.bands.BandError`
        (a ValueError, one line naming ``field`` and the bands) if it is outside every band."""
        return band_at(self.bands, freq, self.name, field)

    def sefd_at(self, freq, field: str = "f0") -> u.Quantity:
        """SEFD [Jy] of the band holding ``freq`` (see :meth:`band_at`)."""
        return self.band_at(freq, field).sefd

    @property
    def location(self):
        """The site as an :class:`astropy.coordinates.EarthLocation` (geodetic WGS84)."""
        from astropy.coordinates import EarthLocation

        return EarthLocation.from_geodetic(lon=self.lon, lat=self.lat, height=self.height)

    def max_elevation(self, dec: u.Quantity) -> u.Quantity:
        """Highest elevation (at upper culmination) of a source at declination ``dec``.

        90° − |lat − dec|, ignoring refraction; negative if the source never rises.
        """
        dec = u.Quantity(dec, u.deg)
        return 90 * u.deg - abs(self.lat - dec)

    def can_observe(self, dec: u.Quantity) -> bool:
        """True if a source at ``dec`` culminates at or above ``min_elevation``."""
        return bool(self.max_elevation(dec) >= self.min_elevation)


@dataclass(frozen=True)
class Target:
    """A nearby star with a (possibly candidate) rocky planet.

    Attributes
    ----------
    name : str
        Catalog name of the planet target (e.g. ``"Proxima Cen b"``).
    star, planet : str
        Host star and planet designation as compiled.
    status : str
        "confirmed", "candidate", "disputed", ...
    ra, dec : Quantity [deg]
        ICRS position at ``epoch``.
    epoch : str
        Epoch of the position (``"J2000.0"``); propagate with the proper motion.
    distance : Quantity [pc]
    rv : Quantity [km/s]
        Systemic (barycentric) radial velocity of the star; positive = receding.
    period : Quantity [d]
        Planet orbital period.
    k : Quantity [m/s] or None
        Stellar reflex RV semi-amplitude.
    mp : Quantity [earthMass] or None
        Planet (minimum) mass m sin i.
    a : Quantity [AU] or None
        Semi-major axis.
    mstar : Quantity [solMass] or None
        Stellar mass.
    pmra, pmdec : Quantity [mas/yr] or None
        Proper motion (pmra includes cos dec).
    aliases, sources, notes
        As for :class:`Telescope`; source keys are the CSV columns (``"ra_deg"``, ...).
    """

    name: str
    star: str
    planet: str
    ra: u.Quantity
    dec: u.Quantity
    distance: u.Quantity
    rv: u.Quantity
    period: u.Quantity
    k: u.Quantity | None = None
    mp: u.Quantity | None = None
    a: u.Quantity | None = None
    mstar: u.Quantity | None = None
    pmra: u.Quantity | None = None
    pmdec: u.Quantity | None = None
    epoch: str = "J2000.0"
    status: str = "confirmed"
    aliases: tuple[str, ...] = ()
    sources: Mapping[str, str] = field(default_factory=dict)
    notes: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not normalize_name(self.name):
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        _check_fields(self, TARGET_FIELDS)
        if self.k is None and (self.mp is None or self.a is None or self.mstar is None):
            raise ValueError(f"{self.name}: needs k_ms, or mp_mearth together with a_au and mstar_msun")
        object.__setattr__(self, "aliases", tuple(self.aliases))
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))

    def is_estimate(self, key: str) -> bool:
        """True if the value of field ``key`` (e.g. ``"rv_kms"``) is marked as an estimate."""
        return _is_estimate(self.sources, key)

    def to_dict(self) -> dict[str, Any]:
        """Plain-float fields keyed by CSV column, plus names, aliases and sources."""
        out: dict[str, Any] = {"name": self.name, "star": self.star, "planet": self.planet, "status": self.status,
                               "epoch": self.epoch}
        for key, (attr, unit, _) in TARGET_FIELDS.items():
            q = getattr(self, attr)
            out[key] = None if q is None else float(q.to_value(unit))
        out.update(aliases=list(self.aliases), sources=dict(self.sources), notes=self.notes)
        return out

    @property
    def skycoord(self):
        """:class:`astropy.coordinates.SkyCoord` (ICRS) with distance, RV and proper motion if known."""
        from astropy.coordinates import SkyCoord
        from astropy.time import Time

        kw: dict[str, Any] = dict(ra=self.ra, dec=self.dec, distance=self.distance, radial_velocity=self.rv,
                                  frame="icrs", obstime=Time(self.epoch))
        if self.pmra is not None and self.pmdec is not None:
            kw.update(pm_ra_cosdec=self.pmra, pm_dec=self.pmdec)
        return SkyCoord(**kw)


# ----------------------------------------------------------------------------- loading

_ESTIMATE_OR_UNKNOWN = ("estimate", "unknown")


def _read_csv(filename: str) -> list[dict[str, str]]:
    text = resources.files(__name__).joinpath(filename).read_text(encoding="utf-8")
    return list(csv.DictReader(text.splitlines()))


def _row_values(row: Mapping[str, str], spec, filename: str) -> tuple[dict[str, Any], dict[str, str]]:
    kwargs: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for key, (attr, unit, optional) in spec.items():
        raw = (row.get(key) or "").strip()
        src = (row.get(f"{key}_source") or "").strip()
        if raw and not src:
            raise ValueError(f"{filename}: {row['name']}: {key} has no {key}_source")
        if not raw and not optional:
            raise ValueError(f"{filename}: {row['name']}: {key} is required")
        kwargs[attr] = float(raw) * unit if raw else None
        if src:
            sources[key] = src
    return kwargs, sources


def _aliases(row: Mapping[str, str]) -> tuple[str, ...]:
    return tuple(a.strip() for a in (row.get("aliases") or "").split(";") if a.strip())


@functools.lru_cache(maxsize=None)
def telescopes() -> tuple[Telescope, ...]:
    """All catalog telescopes, in catalog order (``telescopes.csv``)."""
    out = []
    for row in _read_csv("telescopes.csv"):
        kwargs, sources = _row_values(row, TELESCOPE_FIELDS, "telescopes.csv")
        if not (row.get("bands") or "").strip() or not (row.get("bands_source") or "").strip():
            raise ValueError(f"telescopes.csv: {row['name']}: bands and bands_source are required")
        sources["bands"] = row["bands_source"].strip()
        kwargs["bands"] = parse_bands(row["bands"])
        out.append(Telescope(name=row["name"].strip(), aliases=_aliases(row),
                             historical=row.get("historical", "").strip().lower() in ("yes", "true", "1"),
                             sources=sources, notes=(row.get("notes") or "").strip(), **kwargs))
    return tuple(out)


@functools.lru_cache(maxsize=None)
def targets() -> tuple[Target, ...]:
    """All catalog targets, in catalog order (``targets.csv``), nearest first."""
    out = []
    for row in _read_csv("targets.csv"):
        kwargs, sources = _row_values(row, TARGET_FIELDS, "targets.csv")
        out.append(Target(name=row["name"].strip(), star=row["star"].strip(), planet=row["planet"].strip(),
                          status=(row.get("status") or "").strip(), epoch=(row.get("epoch") or "J2000.0").strip(),
                          aliases=_aliases(row), sources=sources, notes=(row.get("notes") or "").strip(), **kwargs))
    return tuple(sorted(out, key=lambda t: t.distance.to_value(u.pc)))


def _index(items, kind: str) -> dict[str, Any]:
    idx: dict[str, Any] = {}
    for item in items:
        for label in (item.name, *item.aliases):
            key = normalize_name(label)
            if key in idx and idx[key] is not item:
                raise ValueError(f"{kind} catalog: name {label!r} is ambiguous ({idx[key].name} and {item.name})")
            idx[key] = item
    return idx


@functools.lru_cache(maxsize=None)
def _telescope_index() -> dict[str, Telescope]:
    return _index(telescopes(), "telescope")


@functools.lru_cache(maxsize=None)
def _target_index() -> dict[str, Target]:
    return _index(targets(), "target")


def get_telescope(name: "str | Telescope") -> Telescope:
    """Look up a catalog telescope by name or alias (case/space/hyphen-insensitive).

    A :class:`Telescope` instance is returned unchanged (so user-defined telescopes pass).

    Raises
    ------
    UnknownNameError
        If no telescope matches; the message lists the known names.
    """
    if isinstance(name, Telescope):
        return name
    return _lookup(_telescope_index(), telescopes(), "telescope", name)


def get_target(name: "str | Target") -> Target:
    """Look up a catalog target by planet name, star name or alias (case/space/hyphen-insensitive).

    Raises
    ------
    UnknownNameError
        If no target matches; the message lists the known names.
    """
    if isinstance(name, Target):
        return name
    return _lookup(_target_index(), targets(), "target", name)


@functools.lru_cache(maxsize=None)
def _apertures() -> dict[str, float]:
    out = {}
    for row in _read_csv("apertures.csv"):
        if not (row.get("aperture_m2_source") or "").strip():
            raise ValueError(f"apertures.csv: {row['name']}: aperture_m2 has no aperture_m2_source")
        out[get_telescope(row["name"]).name] = float(row["aperture_m2"])
    return out


def get_aperture(name: "str | Telescope") -> float | None:
    """Effective area [m²] that forms the telescope's beam (``apertures.csv``, each with its source), or None.

    Used for the Moon's thermal emission in a moon-bounce link budget
    (``workers.moon_bounce.moon_sefd_increment_jy``); a user-defined telescope has none.
    """
    label = name.name if isinstance(name, Telescope) else str(name)
    try:
        return _apertures().get(get_telescope(label).name)
    except UnknownNameError:
        return None


def _lookup(index, items, kind: str, name):
    """``index[normalize_name(name)]``, or an :class:`UnknownNameError` listing the known names."""
    hit = index.get(normalize_name(name))
    if hit is None:
        known = ", ".join(t.name for t in items)
        raise UnknownNameError(f"unknown {kind} {name!r}; known {kind}s: {known}")
    return hit
