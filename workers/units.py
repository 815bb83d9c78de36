"""The unit vocabulary of technomap: one quantity parser and the custom units it stores.

Every stored ``units`` attribute is a string that :func:`parse_unit` (astropy's generic
format with the two additions below enabled) turns back into an ``astropy.units.Unit``;
``tests/test_products.py`` parses every attribute of every product kind this way.

Additions to astropy's registry (enabled only inside :func:`enabled`, never globally):

* ``population`` — the source power unit of the city catalogue: one person counts as one
  unit of transmitted power (paper Sec. 2, "power = population"). It is an irreducible
  custom unit made with ``u.def_unit``, so ``population sr-1`` (map intensity) and
  ``population2`` (power spectrum) are ordinary astropy units.
* ``ly`` — an alias of astropy's ``lyr`` (the paper writes "ly");
* ``degrees_north``, ``degrees_east`` — CF's latitude and longitude units (CF section 4.1),
  aliases of ``deg``.

In the netCDF downloads (``workers/netcdf.py``) ``units`` is what UDUNITS (CF section 3.1)
parses, from :func:`udunits`: ``population`` is a count of people, so it is dimensionless
there (``population sr-1`` → ``sr-1``, ``population2`` → ``1``), and the technomap unit is
kept beside it in ``technomap_units`` for astropy. Both views are the same quantity: one
person is one unit of source power, so the numbers are unchanged.

Outside technomap a reader enables them with::

    import astropy.units as u
    population = u.def_unit("population")
    aliases = {"ly": u.lyr, "degrees_north": u.deg, "degrees_east": u.deg}
    with u.add_enabled_units([population]), u.add_enabled_aliases(aliases):
        u.Unit(ds["intensity"].attrs["units"])
"""
from __future__ import annotations

import contextlib

import astropy.units as u

#: one person = one unit of source power (city catalogue); see the module docstring
population = u.def_unit("population", doc="source power of one person (technomap city catalogue)")

ALIASES = {"ly": u.lyr, "degrees_north": u.deg, "degrees_east": u.deg}

#: astropy names UDUNITS does not know, and the UDUNITS spelling of the same unit
UDUNITS_NAMES = {"Jy": "1e-26 W m-2 Hz-1", "pc": "parsec", "lyr": "light_year", "ly": "light_year"}


@contextlib.contextmanager
def enabled():
    """Context in which astropy parses ``population``, ``ly`` and the CF degrees (restored on exit)."""
    with u.add_enabled_units([population]), u.add_enabled_aliases(ALIASES):
        yield


def parse_unit(text: str) -> u.UnitBase:
    """A stored unit string as an astropy unit (``"1"`` is dimensionless)."""
    with enabled():
        return u.Unit(str(text))


def unit_string(unit) -> str:
    """The generic-format string of ``unit`` (a Unit or a string), which :func:`parse_unit` inverts.

    Dimensionless is written ``"1"`` (the CF convention), not astropy's empty string.
    """
    un = parse_unit(unit) if isinstance(unit, str) else u.Unit(unit)
    s = un.to_string("generic")
    return s if s else "1"


def udunits(text: str) -> str:
    """``text`` as a unit string UDUNITS parses (CF section 3.1), for the netCDF downloads.

    ``population`` is a dimensionless count (one person = one unit of source power), so it
    is dropped (``population / sr`` → ``sr-1``, ``1 / population2`` → ``1``); ``Jy``, ``pc``
    and ``lyr`` are spelled the UDUNITS way. Any other string is returned unchanged.
    Raises a one-line ``ValueError`` for text astropy cannot parse.
    """
    text = str(text)
    if text in UDUNITS_NAMES:
        return UDUNITS_NAMES[text]
    try:
        un = parse_unit(text)
    except ValueError:
        raise ValueError(f"units: {text!r} is not a unit astropy parses") from None
    bases = getattr(un, "bases", [un])
    if population not in bases:
        return text
    powers = getattr(un, "powers", [1])
    rest = u.CompositeUnit(getattr(un, "scale", 1.0), [b for b in bases if b is not population],
                           [p for b, p in zip(bases, powers) if b is not population])
    return rest.to_string("fits") or "1"


def parse_quantity(value) -> u.Quantity:
    """A quantity from a string (``"10 ly"``, ``"20deg"``, ``"1.42GHz"``), a Quantity or a number.

    A bare number comes back dimensionless; the caller decides whether that is allowed.
    Raises ``ValueError`` (one line) when the text is not a quantity.
    """
    if isinstance(value, u.Quantity):
        return value
    if isinstance(value, bool):
        raise ValueError(f"{value!r} is not a quantity")
    if isinstance(value, (int, float)):
        return u.Quantity(float(value))
    text = str(value).strip()
    with enabled():
        try:
            q = u.Quantity(text)
        except (TypeError, ValueError):
            raise ValueError(f"{value!r} is not a quantity") from None
    if not q.isscalar:
        raise ValueError(f"{value!r} is not a single quantity")
    return q


def to_value(value, unit: str, *, what: str = "value", allow_bare: bool = False,
             example: str | None = None) -> float:
    """``value`` (quantity string, Quantity or number) as a float in ``unit``.

    A bare number is taken in ``unit`` only when ``allow_bare``; otherwise it is refused with
    a message naming the unit. Raises a one-line ``ValueError``.
    """
    q = parse_quantity(value)
    target = u.Unit(unit) if unit != "ly" else u.lyr
    if q.unit == u.dimensionless_unscaled and target.physical_type != "dimensionless":
        if not allow_bare:
            raise ValueError(f"{value!r} has no unit; expected {what} with units, e.g. {example or '1' + unit}")
        x = float(q.value)
    else:
        try:
            x = float(q.to_value(target))
        except u.UnitsError:
            raise ValueError(f"{value!r} has units of {q.unit.physical_type}, expected "
                             f"{target.physical_type} ({unit})") from None
    return x


def unit_label(text: str) -> str:
    """A unit string as plot-label text in astropy's unicode format (``population sr⁻¹``),
    the form the paper's figures use; text astropy cannot parse is returned unchanged."""
    try:
        un = parse_unit(text)
    except (ValueError, TypeError):
        return str(text)
    return un.to_string("unicode") or str(text)
