"""The observation an export describes: its fields (from the product or the options) and the
telescope pointing of each file (``technomap export``).

Real values only: a missing field is never filled with a placeholder. Every missing field is
listed in one error, with the option that supplies it and the ``simulate`` options that
record it in the product. The one code the formats define for "unknown" — sigproc's
``telescope_id = 0`` ("Fake") — is written only when asked for (``--telescope fake``) or
when a named telescope has no sigproc id (a note says so).
"""
from __future__ import annotations

from dataclasses import dataclass

import click

#: product attribute → (header field, the option that supplies it)
FIELDS = {"obs_start_mjd": ("tstart", "--tstart '60310.25 MJD'"), "source_name": ("source_name", "--source-name"),
          "ra_deg": ("src_raj", "--ra 150.5deg"), "dec_deg": ("src_dej", "--dec -12.5deg"),
          "telescope": ("telescope_id", "--telescope NAME, or 'fake'")}

FAKE = ("fake", "none", "unknown")


@dataclass
class Observation:
    tstart_mjd: float
    source_name: str
    ra_deg: float
    dec_deg: float
    telescope: str | None  # None: sigproc "Fake" (telescope_id 0), asked for explicitly


def resolve(attrs: dict, options: dict, record: str | None = None) -> Observation:
    """Each field from its option, else the product attribute; one error listing all missing.

    ``record`` says how the store could record them (default: the ``simulate`` options)."""
    values, missing = {}, []
    for key, (field, opt) in FIELDS.items():
        v = options.get(key)
        if v is None:
            v = attrs.get(key) or None
        if v is None:
            missing.append(f"{field} ({opt})")
        values[key] = v
    if missing:
        raise click.UsageError(
            f"the product has no observation for: {', '.join(missing)}; pass them, or "
            + (record or "record them with `technomap simulate --target NAME --start TIME --telescope NAME`")
            + " (real observation values only, no placeholders)")
    scope = str(values["telescope"])
    return Observation(float(values["obs_start_mjd"]), str(values["source_name"]), float(values["ra_deg"]),
                       float(values["dec_deg"]), None if scope.strip().lower() in FAKE else scope)


def site_of(telescope: str | None):
    """The catalogue telescope of that name, or None."""
    if not telescope:
        return None
    from mission.catalogs import get_telescope

    try:
        return get_telescope(telescope)
    except KeyError:
        return None


def pointing(site, ra_deg: float, dec_deg: float, mjd: float, coord=None) -> tuple[float, float]:
    """(az, za) [deg] of the ICRS direction (ra, dec) from ``site`` at ``mjd`` (UTC), astropy AltAz.

    ``coord`` (a SkyCoord with its space motion, a campaign's target) replaces (ra, dec): it is
    moved to ``mjd`` by its proper motion first, as the campaign's planner does."""
    import astropy.units as u
    from astropy.coordinates import AltAz, EarthLocation, SkyCoord
    from astropy.time import Time

    from mission.campaign.ephemeris import configure_offline, propagate_target

    configure_offline()
    loc = EarthLocation.from_geodetic(site.lon, site.lat, site.height)
    t = Time(mjd, format="mjd", scale="utc")
    src = SkyCoord(ra_deg * u.deg, dec_deg * u.deg, frame="icrs") if coord is None else propagate_target(coord, t)
    aa = src.transform_to(AltAz(obstime=t, location=loc))
    return float(aa.az.to_value(u.deg)), 90.0 - float(aa.alt.to_value(u.deg))
