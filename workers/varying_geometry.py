"""Normal equations of spectrogram rows whose viewing geometry changes sample by sample.

For Earth seen from the Moon the axis orientation (θ, φ), the observer distance and the
rotation phase all change through a block (φ by 3.8e-4 rad per 144-s bin), so no fixed
kernel fits a long run of rows (3-h segments were off by up to 1.0 of a row). The response
kernel of paper Eqs. 13-16 depends on the geometry in two ways (``workers.inversion.kernels``):

* through the sub-observer latitude sin θ cos φ, the beam's support in ξ (observer
  distance, :func:`workers.emission.at_distance`) and the Doppler of the rotating frame
  (the range rate: G, δ of :func:`workers.inversion.kernels.frame_doppler`, set by θ, φ and
  ω_f) — smoothly: these are evaluated exactly at nodes ``node_s`` apart and interpolated
  linearly in time between them;
* through the phase factor e^{−im(β + ψ₀)}, β = atan2(sin φ, cos θ cos φ), ψ₀ = ψ − Ωt —
  applied exactly for every row.

Error bound of the interpolation: the sub-observer latitude moves by at most
1.25e-6 rad s⁻¹ (sin 28° × the Moon's orbital rate), i.e. by 4.5e-3 rad between 1-h nodes;
the smooth part of the kernel then interpolates to (Δ²/8)·l², but the kernel's edge at
|u| = B cos(lat_obs) moves by 0.3 channel, so the largest error sits in the edge channels.
Measured against normal equations built from an exact kernel per row (200 rows of the Moon
example, lmax 6): ≤ 2.5e-3 of the largest entry of AᵀWA and ≤ 8.5e-3 of AᵀWd at 1-h nodes
(1.4e-3 / 5e-3 at 30 min; 1.7e-2 / 3.4e-2 at 2 h), exact (1e-15) with a node per row.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .emission import at_distance
from .geometry import Planet
from .grids import FrequencyGrid, TimeGrid
from .harmonics import lm_arrays


#: largest internal degree of a varying-geometry map. The per-row normal equations cost
#: O(n_nodes n² n_chan) with n = (L+1)² and one exact kernel per node, so the fixed-geometry
#: cap (48) would cost ~(49/25)⁴ ≈ 15× the cap used here
FIT_LMAX_CAP = 24


def varying_fit_lmax(lmax: int, times, freqs, planet) -> int:
    """Degree to accumulate varying-geometry normal equations at (the map's internal degree
    is then chosen ≤ this by the evidence, :func:`workers.inversion.fit_degree.select_fit_lmax`):
    :func:`~workers.inversion.fit_degree.default_fit_lmax` capped at :data:`FIT_LMAX_CAP`."""
    from workers.inversion.fit_degree import default_fit_lmax

    return max(lmax, min(default_fit_lmax(lmax, times, freqs, planet), FIT_LMAX_CAP))


def axis_phase(tilt, azimuth):
    """β = atan2(sin φ, cos θ cos φ) [rad]: the phase the axis orientation adds (geometry.track)."""
    return np.arctan2(np.sin(azimuth), np.cos(tilt) * np.cos(azimuth))


def varying_normal_equations(rows, t, step: float, lmax: int, model, rest: FrequencyGrid, psi, tilt, azimuth, rho,
                             radius: float, period: float, noise_sigma: float | None = None,
                             node_s: float = 3600.0, frame_rate=None):
    """Normal equations of rows (n, rest.n) whose every row has its own geometry.

    Parameters
    ----------
    rows : ndarray (n, rest.n)
        Rest-frame rows [power units]; rows with any NaN are skipped.
    t : ndarray (n,)
        Row centres [s], uniformly ``step`` apart; ``psi``, ``tilt``, ``azimuth`` [rad] and
        ``rho`` = R/D [1] per row.
    noise_sigma : float or None
        σ of every pixel (None: unit weights, scale estimated by the evidence).
    node_s : float
        Spacing [s] of the nodes where the kernels are built exactly.
    frame_rate : ndarray (n,) or None
        ω_f [rad/s] per row, the observer frame's rotation rate (Earth seen from the Moon:
        the Moon's orbital rate; :attr:`workers.geometry.Planet.frame_rate`), interpolated to
        the nodes like the axis; None: 0, a fixed frame.

    Returns
    -------
    workers.inversion.NormalEquations

    Notes
    -----
    Row i's model is A_i = Σ_a w_ia [K_R,a diag(c_R,i) + K_I,a diag(c_I,i)] (the real
    parametrisation of ``workers.inversion``): node kernels K_a with the axis phase removed,
    linear weights w_ia between the two nodes around t_i, and column factors c of the
    row's time shifted by its own phase (β + ψ₀)/Ω, which applies e^{−im(β+ψ₀)} exactly.
    Then AᵀWA = Σ_ab Σ_XY (Σ_i W_i w_ia w_ib c_X,i c_Y,iᵀ) ∘ (K_X,aᵀ K_Y,b): four n×n
    products per pair of neighbouring nodes instead of one set per row (O(n_nodes·n²·n_chan)),
    each pair formed once (the (b, a) term is the transpose of the (a, b) one).
    """
    from workers.inversion import NormalEquations, response_kernel
    from workers.inversion.kernels import _column_factors, _kernel_pos

    rows = np.asarray(rows, float)
    ok = np.all(np.isfinite(rows), axis=1)
    frame = np.zeros(np.shape(t)) if frame_rate is None else frame_rate
    t, psi, tilt, rho, frame = (np.asarray(x, float)[ok] for x in (t, psi, tilt, rho, frame))
    az = np.unwrap(np.asarray(azimuth, float)[ok])
    rows = rows[ok]
    if t.size == 0:
        return NormalEquations(lmax)
    omega = 2 * math.pi / period
    phase = np.unwrap(psi - omega * t) + np.unwrap(axis_phase(tilt, az))
    n_nodes = max(2, int(math.ceil((t[-1] - t[0]) / node_s)) + 1) if t[-1] > t[0] else 1
    nodes = np.linspace(t[0], t[-1], n_nodes)
    _, m = lm_arrays(lmax)
    KR, KI = [], []
    for tn in nodes:
        th, ph, r, fr = (float(np.interp(tn, t, x)) for x in (tilt, az, rho, frame))
        k = response_kernel(lmax, Planet(radius, period, th, ph, fr), at_distance(model, r), rest)
        kr, ki = _kernel_pos(dataclasses.replace(k, values=k.values * np.exp(1j * m * axis_phase(th, ph))[:, None]))
        KR.append(kr)
        KI.append(ki)
    if n_nodes == 1:
        j, w = np.zeros(t.size, int), np.zeros(t.size)
    else:
        j = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, n_nodes - 2)
        w = (t - nodes[j]) / (nodes[j + 1] - nodes[j])
    c = [_column_factors(lmax, TimeGrid(float(t[i] + phase[i] / omega - step / 2), step, 1), period)
         for i in range(t.size)]
    CR, CI = np.concatenate([x[0] for x in c]), np.concatenate([x[1] for x in c])
    wt = np.full(t.size, 1.0 if noise_sigma is None else 1.0 / float(noise_sigma) ** 2)
    n = CR.shape[1]
    H, rhs = np.zeros((n, n)), np.zeros(n)
    weights = [(j, 1 - w)] + ([(j + 1, w)] if n_nodes > 1 else [])
    M = {}  # node pair (a ≤ b) -> time-factor Grams M_XY = Σ_i W_i w_ia w_ib c_X,i c_Y,iᵀ (X, Y ∈ R, I)
    for a_idx, a_w in weights:
        for a in np.unique(a_idx):
            sel = a_idx == a
            rhs += (wt[sel, None] * a_w[sel, None] * (CR[sel] * (rows[sel] @ KR[a]) + CI[sel] * (rows[sel] @ KI[a]))).sum(0)
            for b_idx, b_w in weights:
                for b in np.unique(b_idx[sel]):
                    if b < a:  # the (b, a) term is the transpose of (a, b): formed once below
                        continue
                    s2 = sel & (b_idx == b)
                    f = (wt * a_w * b_w)[s2, None]
                    fR, fI = f * CR[s2], f * CI[s2]
                    g = (fR.T @ CR[s2], fR.T @ CI[s2], fI.T @ CR[s2], fI.T @ CI[s2])
                    M[a, b] = g if (a, b) not in M else tuple(x + y for x, y in zip(M[a, b], g))
    for (a, b), (mRR, mRI, mIR, mII) in M.items():
        RI = KR[a].T @ KI[b]
        IR = RI.T if a == b else KI[a].T @ KR[b]
        term = mRR * (KR[a].T @ KR[b]) + mRI * RI + mIR * IR + mII * (KI[a].T @ KI[b])
        H += term if a == b else term + term.T
    return NormalEquations(lmax, H, rhs, float(np.sum(wt[:, None] * rows * rows)), int(rows.size),
                           noise_sigma is not None, False)


