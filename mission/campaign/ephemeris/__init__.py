"""Planner geometry from astropy, fully offline (moved from ``mission/ephemeris.py``; split next)."""

from .moon import *  # noqa: F401,F403
from .moon import __all__  # noqa: F401
