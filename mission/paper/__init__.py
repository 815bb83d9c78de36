"""Reproduce the paper end to end (``technomap paper``); being split into modules by job."""
from .numbers import *  # noqa: F401,F403
from .numbers import __all__  # noqa: F401
