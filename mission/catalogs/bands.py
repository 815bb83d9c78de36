"""Receiver bands of a telescope: frequency range and the SEFD within it.

A band is ``name:f_lo-f_hi:sefd``, frequencies in GHz and the SEFD in Jy, e.g.
``"L:0.95-1.76:1.7"``; a telescope lists one or more, separated by ``;`` (the ``bands``
column of ``telescopes.csv``, with its source in ``bands_source``). The SEFD applies over
the whole band (no scaling within it). :func:`band_at` picks the first band whose closed
range [f_lo, f_hi] holds a frequency and refuses one outside every band with a one-line
error naming the bands.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import astropy.units as u

__all__ = ["Band", "BandError", "parse_bands", "band_at", "describe_bands", "FM_BAND_GHZ"]

#: the FM broadcast band, GHz (ITU Region 2 and most of Region 1: 87.5-108 MHz): the brightest part of
#: Earth's leakage reflected by the Moon (McKinley et al. 2013, AJ 145, 23)
FM_BAND_GHZ = (0.0875, 0.108)


class BandError(ValueError):
    """A frequency outside every receiver band of a telescope (one line naming the bands)."""


@dataclass(frozen=True)
class Band:
    """One receiver band: ``name``, ``f_lo_ghz`` ≤ f ≤ ``f_hi_ghz`` (GHz), ``sefd_jy`` (Jy) within it."""

    name: str
    f_lo_ghz: float
    f_hi_ghz: float
    sefd_jy: float

    def __post_init__(self):
        if not (0 <= self.f_lo_ghz < self.f_hi_ghz) or math.isnan(self.f_hi_ghz):
            raise ValueError(f"bands: {self.name}: needs 0 <= f_lo < f_hi GHz, got {self.f_lo_ghz}-{self.f_hi_ghz}")
        if not (math.isfinite(self.sefd_jy) and self.sefd_jy > 0):
            raise ValueError(f"bands: {self.name}: SEFD must be a positive finite flux density, got {self.sefd_jy}")

    @property
    def sefd(self) -> u.Quantity:
        return self.sefd_jy * u.Jy

    def __str__(self) -> str:
        hi = "inf" if math.isinf(self.f_hi_ghz) else f"{self.f_hi_ghz:g}"
        return f"{self.name} {self.f_lo_ghz:g}-{hi} GHz ({self.sefd_jy:g} Jy)"


def parse_bands(text: str) -> tuple[Band, ...]:
    """``"L:0.95-1.76:1.7; S:1.7-3.5:2.0"`` → Bands (GHz, Jy); ValueError naming the entry."""
    out = []
    for entry in (e.strip() for e in str(text).split(";")):
        if not entry:
            continue
        try:
            name, rng, sefd = (p.strip() for p in entry.split(":"))
            lo, hi = (float(x) for x in rng.split("-"))
            out.append(Band(name, lo, hi, float(sefd)))
        except ValueError as exc:
            if str(exc).startswith("bands:"):
                raise
            raise ValueError(f"bands: {entry!r} is not name:f_lo-f_hi:sefd (GHz, Jy), e.g. L:0.95-1.76:1.7") from None
    return tuple(out)


def describe_bands(bands) -> str:
    return ", ".join(str(b) for b in bands)


def band_at(bands, freq, telescope: str = "the telescope", field: str = "f0") -> Band:
    """The first band holding ``freq`` (Quantity, or float in GHz); :class:`BandError` if none does."""
    f = float(freq.to_value(u.GHz)) if isinstance(freq, u.Quantity) else float(freq)
    for b in bands:
        if b.f_lo_ghz <= f <= b.f_hi_ghz:
            return b
    raise BandError(f"{field}: {f:g} GHz is outside every receiver band of {telescope} "
                    f"({describe_bands(bands)}); choose {field} inside a band or another telescope")
