"""The brightest-pixel reference of a plan: the power that ``noise.kind: snr`` and the expected
SNR per block are quoted against.

Its own module so that the planner and the coverage report (:mod:`mission.campaign.network`)
both import it without importing each other.
"""
from __future__ import annotations

import numpy as np

from workers.emission import at_distance
from workers.geometry import Planet


def reference_peak(plan) -> float:
    """Brightest pixel of a noise-free rotation at the first block's geometry (SNR convention)."""
    from workers.blocks import cached_catalog
    from workers.grids import TimeGrid
    from workers.spectrogram import synthesize_catalog

    b = plan.blocks[0]
    planet = Planet(plan.planet.radius, plan.planet.period, float(np.mean(b.tilt)), float(np.mean(b.azimuth)),
                    float(np.mean(b.frame_rate)) if b.frame_rate is not None else 0.0)
    tx = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population)
    n = max(8, int(round(planet.period / plan.time_step)))
    model = at_distance(plan.model, plan.planet.radius / float(np.mean(b.distance_m)))
    sig = synthesize_catalog(tx, model, planet, TimeGrid.rotations(planet.period, n), plan.rest)
    return float(sig.max())
