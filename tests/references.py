"""Outside references for the tests: quantities computed here from scipy and numpy only, never
from technomap's own kernels (so a test that compares against them is not self-referential)."""
from __future__ import annotations

import numpy as np
from scipy.special import sph_harm_y


def ylm_table(lmax: int, lat, lon) -> np.ndarray:
    """Y_lm(lat, lon) of paper Eq. 11 from ``scipy.special.sph_harm_y`` (polar = π/2 − lat),
    packed l² + l + m, shape ((lmax+1)², n_lat, n_lon); ``lat``, ``lon`` 1-d [rad]."""
    lat2, lon2 = np.meshgrid(np.asarray(lat, float), np.asarray(lon, float), indexing="ij")
    return np.array([sph_harm_y(l, m, np.pi / 2 - lat2, lon2) for l in range(lmax + 1) for m in range(-l, l + 1)])


def synthesize(alm, lmax: int, lat, lon) -> np.ndarray:
    """The map Σ a_lm Y_lm on lat × lon (complex; real for a real map)."""
    return np.tensordot(np.asarray(alm, complex), ylm_table(lmax, lat, lon), axes=1)


def real_slot_basis(lmax: int, lat, lon) -> np.ndarray:
    """Basis maps of the real parametrisation x (x[l,0] = Re a_l0, x[l,m] = Re a_lm,
    x[l,−m] = Im a_lm for m > 0): a real map is Σ_i x_i B_i, with B = Y_l0, 2 Re Y_lm and
    −2 Im Y_lm (from a_lm Y_lm + a_l,−m Y_l,−m = 2 Re(a_lm Y_lm)). Shape ((lmax+1)², n_lat, n_lon)."""
    Y = ylm_table(lmax, lat, lon)
    out = np.empty(Y.shape)
    for l in range(lmax + 1):
        for m in range(-l, l + 1):
            y = Y[l * l + l + abs(m)]
            out[l * l + l + m] = y.real if m == 0 else (2 * y.real if m > 0 else -2 * y.imag)
    return out


def catalogue_alm(tx, lmax: int) -> np.ndarray:
    """A point catalogue's a_lm = Σ_i p_i conj Y_lm(lat_i, lon_i) (README conventions) with
    ``sph_harm_y``, packed l² + l + m; ``tx`` has ``lat``, ``lon`` [rad] and ``power``."""
    polar = np.pi / 2 - np.asarray(tx.lat, float)
    return np.array([np.sum(tx.power * np.conj(sph_harm_y(l, m, polar, tx.lon)))
                     for l in range(lmax + 1) for m in range(-l, l + 1)])


def correlation(a, t) -> float:
    """Re Σ a t* / √(Σ|a|² Σ|t|²) of two coefficient vectors (select the modes before calling)."""
    a, t = np.asarray(a, complex), np.asarray(t, complex)
    return float(np.real(np.sum(a * np.conj(t))) / np.sqrt(np.sum(np.abs(a) ** 2) * np.sum(np.abs(t) ** 2)))


def best_rotation(got, ref, lmax: int, step_deg: float = 0.05) -> float:
    """The longitude rotation δ [deg] that best maps ``ref`` onto ``got`` (a_lm → a_lm e^{−imδ}),
    by a scan of the correlation over δ ∈ [−180°, 180°)."""
    m = np.array([m for l in range(lmax + 1) for m in range(-l, l + 1)])
    deltas = np.radians(np.arange(-180.0, 180.0, step_deg))
    got, ref = np.asarray(got, complex), np.asarray(ref, complex)
    score = [np.real(np.sum(got * np.conj(ref * np.exp(-1j * m * d)))) for d in deltas]
    return float(np.degrees(deltas[int(np.argmax(score))]))
