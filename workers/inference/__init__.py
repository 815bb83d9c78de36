"""Host-planet inference (moving: workers/inference.py becomes this package; split by job next)."""
from .periodogram import (COARSE_LATITUDES_DEG, KERNEL_NODE_SPACING, MAX_LATITUDE, Curve, Estimate, EvidenceModel,
                          KernelFamily, PeriodNotFound, Periodogram, PlanetInference, RestFrameRows, blas_threads,
                          edge_estimate, harmonic_periodogram, hpd_interval, infer_planet, shortest_interval)

__all__ = ["RestFrameRows", "Periodogram", "PeriodNotFound", "Estimate", "Curve", "PlanetInference",
           "EvidenceModel", "KernelFamily", "harmonic_periodogram", "edge_estimate", "infer_planet",
           "shortest_interval", "hpd_interval", "blas_threads",
           "KERNEL_NODE_SPACING", "COARSE_LATITUDES_DEG", "MAX_LATITUDE"]
