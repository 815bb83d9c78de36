"""Spherical harmonics: one normalisation, one coefficient packing, stated once.

Normalisation (paper Eq. 11)
    Y_lm(ϑ, δ) = √((2l+1)/4π) √((l−m)!/(l+m)!) P_l^m(cos ϑ) e^{imδ},
    ϑ = π/2 − latitude, δ = east longitude. P_l^m includes the Condon–Shortley phase (−1)^m,
    as in ``scipy.special.lpmv``; so Y_lm here *is* ``scipy.special.sph_harm_y(l, m, ϑ, δ)``
    (argument order: degree, order, polar, azimuth). Y_{l,−m} = (−1)^m conj(Y_lm), and the
    Y_lm are orthonormal on the sphere.

Map expansion (paper Eq. 10)
    I(lat, lon) = Σ_l Σ_{m=−l..l} a_lm Y_lm. For a point catalogue I = Σ_i p_i δ²(n − n_i)
    the coefficients are a_lm = Σ_i p_i conj(Y_lm(n_i)) (:func:`alm_from_sources`).

Packing
    All (l, m) with 0 ≤ l ≤ lmax, −l ≤ m ≤ l are stored in one complex vector, l-major then
    m ascending: index(l, m) = l² + l + m. Example, lmax = 1: [(0,0), (1,−1), (1,0), (1,1)].
    :func:`lm_index` and :func:`lm_from_index` undo each other.
"""
from __future__ import annotations

import numpy as np
from scipy.special import sph_harm_y


def n_coeffs(lmax: int) -> int:
    """Number of packed coefficients, (lmax + 1)²."""
    return (lmax + 1) ** 2


def lm_index(l, m):
    """Packed index of (l, m): l² + l + m."""
    l, m = np.asarray(l), np.asarray(m)
    if np.any(np.abs(m) > l) or np.any(l < 0):
        raise ValueError("lm_index: needs l >= 0 and |m| <= l")
    return l * l + l + m


def lm_from_index(i):
    """(l, m) of packed index ``i`` (inverse of :func:`lm_index`)."""
    i = np.asarray(i)
    l = np.floor(np.sqrt(i)).astype(int)
    return l, i - l * l - l


def lm_arrays(lmax: int):
    """(l, m) integer arrays of every packed coefficient up to ``lmax``."""
    return lm_from_index(np.arange(n_coeffs(lmax)))


def ylm(l: int, m: int, lat, lon):
    """Complex Y_lm at latitude/longitude [rad] (paper Eq. 11, Condon–Shortley phase)."""
    return sph_harm_y(l, m, np.pi / 2 - np.asarray(lat, float), np.asarray(lon, float))


def legendre_rings(lmax: int, lat) -> np.ndarray:
    """Λ_lm(lat) = Y_lm(lat, 0) (real) for every packed (l, m); shape (n_coeffs, n_lat)."""
    lat = np.asarray(lat, float)
    l, m = lm_arrays(lmax)
    theta = np.pi / 2 - lat
    return np.array([sph_harm_y(li, mi, theta, 0.0).real for li, mi in zip(l, m)])


def alm_from_sources(lat, lon, power, lmax: int) -> np.ndarray:
    """Truth coefficients a_lm = Σ_i p_i conj(Y_lm(lat_i, lon_i)) of a point catalogue.

    Computed directly from the catalogue, independent of any forward model.
    Returns a complex array of shape ((lmax+1)²,).
    """
    lat, lon, power = (np.asarray(a, float).ravel() for a in (lat, lon, power))
    l, m = lm_arrays(lmax)
    theta = np.pi / 2 - lat
    out = np.empty(l.size, complex)
    phase = {}
    for i, (li, mi) in enumerate(zip(l, m)):
        if mi not in phase:
            phase[mi] = power * np.exp(-1j * mi * lon)
        out[i] = np.sum(sph_harm_y(li, mi, theta, 0.0).real * phase[mi])
    return out


def synthesize_map(alm, lmax: int, lat, lon) -> np.ndarray:
    """Map Σ a_lm Y_lm on the grid lat × lon [rad]; returns (n_lat, n_lon), complex.

    The real part is the map when ``alm`` obeys a_{l,−m} = (−1)^m conj(a_lm).
    """
    alm = np.asarray(alm)
    lat, lon = np.asarray(lat, float), np.asarray(lon, float)
    lam = legendre_rings(lmax, lat)  # (n_coeff, n_lat)
    l, m = lm_arrays(lmax)
    out = np.zeros((lat.size, lon.size), complex)
    for mi in range(-lmax, lmax + 1):
        sel = m == mi
        ring = (alm[sel, None] * lam[sel]).sum(axis=0)  # (n_lat,)
        out += ring[:, None] * np.exp(1j * mi * lon)[None, :]
    return out


def legendre_table(lmax: int, x, negative_m: bool = True) -> np.ndarray:
    """Λ_lm(x) = A_lm P_l^m(x) for every packed (l, m), by the stable normalised recurrence.

    The same numbers as :func:`legendre_rings` at ``x = sin(lat)`` (Condon–Shortley phase
    included, Λ_{l,−m} = (−1)^m Λ_lm), but O(lmax² N) vectorised work instead of one
    ``sph_harm_y`` call per mode; stable to lmax ≳ 1000.

    Parameters
    ----------
    lmax : int
        Largest degree (>= 0).
    x : array_like, shape (N,)
        cos(polar angle) = sin(latitude), within [−1, 1].
    negative_m : bool
        Fill the m < 0 rows (default). False leaves them zero (half the work).

    Returns
    -------
    ndarray, shape ((lmax+1)², N), float64
        Row index(l, m) = l² + l + m holds Λ_lm(x) = Y_lm(lat, lon = 0).

    Notes
    -----
    P̄_00 = 1/√(4π); P̄_mm = −√((2m+1)/(2m)) √(1−x²) P̄_{m−1,m−1};
    P̄_{m+1,m} = √(2m+3) x P̄_mm; P̄_lm = a_lm (x P̄_{l−1,m} − P̄_{l−2,m}/a_{l−1,m}),
    a_lm = √((4l²−1)/(l²−m²)).
    """
    if not (isinstance(lmax, (int, np.integer)) and lmax >= 0):
        raise ValueError(f"lmax: must be an integer >= 0, got {lmax!r}")
    x = np.asarray(x, float).ravel()
    if np.any(np.abs(x) > 1 + 1e-12):
        raise ValueError("x: must be within [-1, 1] (sin of latitude)")
    x = np.clip(x, -1.0, 1.0)
    sx = np.sqrt(1.0 - x * x)
    out = (np.empty if negative_m else np.zeros)((n_coeffs(lmax), x.size))
    pmm = np.full(x.size, 1.0 / np.sqrt(4 * np.pi))
    for m in range(lmax + 1):
        if m > 0:
            pmm = -np.sqrt((2 * m + 1) / (2 * m)) * sx * pmm
        out[m * m + 2 * m] = pmm
        if m < lmax:
            p1 = np.sqrt(2 * m + 3) * x * pmm
            out[(m + 1) ** 2 + (m + 1) + m] = p1
            p2, a_prev = pmm, np.sqrt(2 * m + 3)
            for l in range(m + 2, lmax + 1):
                a = np.sqrt((4 * l * l - 1) / (l * l - m * m))
                p = a * (x * p1 - p2 / a_prev)
                out[l * l + l + m] = p
                p2, p1, a_prev = p1, p, a
    for m in range(1, lmax + 1 if negative_m else 1):
        sign = -1.0 if m % 2 else 1.0
        for l in range(m, lmax + 1):
            out[l * l + l - m] = sign * out[l * l + l + m]
    return out
