r"""What the observed geometry can see: singular spectrum, effective rank, condition number,
rotation-phase coverage, and the null space in words.

The data's information about the reported modes is the Fisher matrix F = β AᵀWA restricted
to l ≤ lmax (:attr:`~.posterior.Posterior.fisher`); its eigenvalues are the squared singular
values s_i² of the noise-whitened forward operator W^{1/2} A (exactly: F = (W^{1/2}A)ᵀ(W^{1/2}A)).
From them (thresholds relative to the largest s):

* ``n_exact_null``: s_i ≤ :data:`EXACT_NULL` s_max — directions no data of this geometry
  constrain (the delta-limit degeneracies, paper Sec. 3: odd l + m at θ = 0, odd zonal
  modes at any tilt; lifted only weakly by a finite beam);
* ``n_near_null``: s_i ≤ :data:`NEAR_NULL` s_max — also the ground the beam never sees
  (:func:`never_seen_caps`: the cap that never rises and the cap that never sets below the
  beam) and directions lost to partial phase coverage and gaps;
* ``effective_rank`` = n − ``n_near_null``;
* ``condition_number`` = s_max / min{s_i > EXACT_NULL s_max}: how much noise is amplified
  along the worst direction outside the exact null space.

These describe the geometry (and weights) only; which modes the *posterior* constrains is
:attr:`~.posterior.Posterior.constrained` (variance shrink against the prior).

Ground the beam never sees
--------------------------
A transmitter at latitude b sees the observer at elevation sine ξ = n·ô, which over a rotation
runs from −cos(b + s) to cos(b − s) (s the sub-observer latitude, README "Frame":
sin s = sin θ cos φ). It is received only while ξ is inside the beam's support
[ξ_lo, ξ_hi] (:attr:`model.support`; horizon beam: [0, sin γ]). So it is never received when
cos(b − s) < ξ_lo (it never rises into the beam: |b − s| > arccos ξ_lo) or when
−cos(b + s) > ξ_hi (it never sets into the beam, staying above it: |b + s| > arccos(−ξ_hi)).
For s > 0 and the horizon beam: south of s − 90° and north of 90° + γ − s (tilt 60°, γ = 2.9°:
south of −30° and north of +32.9°; tilt 85°: only −5°…+7.9° is ever seen). The data say
nothing about I there; :func:`cap_projections` gives how much of each Y_lm lies there.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["EXACT_NULL", "NEAR_NULL", "conditioning", "phase_coverage", "null_space_text", "sub_observer_latitude",
           "never_seen_caps", "cap_projections", "caps_text"]

#: relative singular value at or below which a direction counts as exactly unconstrained
EXACT_NULL = 1e-6
#: relative singular value at or below which a direction counts as (near-)null
NEAR_NULL = 1e-2


def conditioning(fisher) -> dict:
    """Singular-value summary of the whitened forward operator from its Fisher matrix.

    Parameters
    ----------
    fisher : ndarray, shape (n, n)
        β AᵀWA of the reported modes (real parametrisation) [power⁻² sr²].

    Returns
    -------
    dict
        ``n_modes``, ``effective_rank``, ``n_near_null``, ``n_exact_null``,
        ``condition_number`` (module notes) and ``singular_values`` (descending,
        [power⁻¹ sr]).
    """
    F = np.asarray(fisher, float)
    e = np.linalg.eigvalsh(0.5 * (F + F.T))
    s = np.sqrt(np.clip(e, 0.0, None))[::-1]
    smax = float(s[0]) if s.size else 0.0
    if smax <= 0:
        return {"n_modes": int(s.size), "effective_rank": 0, "n_near_null": int(s.size),
                "n_exact_null": int(s.size), "condition_number": math.inf, "singular_values": s}
    rel = s / smax
    outside = s[rel > EXACT_NULL]
    return {"n_modes": int(s.size), "effective_rank": int(np.sum(rel > NEAR_NULL)),
            "n_near_null": int(np.sum(rel <= NEAR_NULL)), "n_exact_null": int(np.sum(rel <= EXACT_NULL)),
            "condition_number": float(smax / outside[-1]), "singular_values": s}


def phase_coverage(times, period: float, mask=None, n_cells: int = 3600) -> float:
    """Fraction of the rotation phase [0, 2π) covered by the used time bins (0..1).

    ``times`` a :class:`~workers.grids.TimeGrid` [s]; ``mask`` (times.n,) bool (False: gap).
    Evaluated on ``n_cells`` phase cells: a cell counts when a used bin overlaps it.
    """
    t0 = times.start + times.step * np.arange(times.n)
    if mask is not None:
        t0 = t0[np.asarray(mask, bool)]
    if t0.size == 0:
        return 0.0
    if times.step * times.n >= period and mask is None:
        return 1.0
    cell = period / n_cells
    covered = np.zeros(n_cells, bool)
    n_sub = 2 * max(1, int(math.ceil(times.step / cell)))  # two samples per phase cell
    for j in range(n_sub):  # the cells a bin [t, t + step) overlaps
        tt = t0 + (j + 0.5) * times.step / n_sub
        covered[np.floor((tt % period) / cell).astype(int) % n_cells] = True
    return float(np.mean(covered))


def sub_observer_latitude(tilt: float, azimuth: float) -> float:
    """Sub-observer latitude s [rad], sin s = sin θ cos φ (README "Frame"; θ, φ [rad])."""
    return math.asin(max(-1.0, min(1.0, math.sin(tilt) * math.cos(azimuth))))


def never_seen_caps(sub_lat: float, support=(0.0, 0.0)) -> list[tuple[float, float, str]]:
    """Latitude bands [rad] the beam never sees over a whole rotation (module notes).

    ``sub_lat``: sub-observer latitude s [rad]; ``support``: the model's (ξ_lo, ξ_hi)
    (:attr:`model.support`, sine of the observer's elevation seen from the transmitter).
    Returns merged, disjoint ``(lat_lo, lat_hi, why)`` with ``why`` "never rise" (into the
    beam) or "always stay above the beam" (never set into it); empty when every latitude
    enters the beam.
    """
    lo, hi = (float(v) for v in support)
    a_lo = math.acos(max(-1.0, min(1.0, lo)))  # |b − s| beyond this: ξ never reaches ξ_lo
    a_hi = math.acos(max(-1.0, min(1.0, -hi)))  # |b + s| beyond this: ξ never falls to ξ_hi
    half = math.pi / 2
    bands = [(-half, sub_lat - a_lo, "never rise"), (sub_lat + a_lo, half, "never rise"),
             (a_hi - sub_lat, half, "always stay above the beam"), (-half, -a_hi - sub_lat, "always stay above the beam")]
    bands = sorted((max(b0, -half), min(b1, half), why) for b0, b1, why in bands if min(b1, half) > max(b0, -half) + 1e-12)
    merged: list[list] = []
    for b0, b1, why in bands:
        if merged and b0 <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b1)
            if why not in merged[-1][2]:
                merged[-1][2] += f" / {why}"
        else:
            merged.append([b0, b1, why])
    return [(b0, b1, why) for b0, b1, why in merged]


def cap_projections(lmax: int, caps) -> tuple[np.ndarray, np.ndarray]:
    """How much of each Y_lm lies on the never-seen ground ``caps`` (:func:`never_seen_caps`).

    Returns ``(u, y0)``: ``u`` (packed (lmax+1)², per l² + l + m) = ∫_caps |Y_lm|² dΩ, the
    fraction of the mode's power there (0: all seen, 1: never seen; u_00 = the unseen area
    fraction), and ``y0`` (lmax+1,) = ∫_caps Y_l0 dΩ [sr^½], the projection of a uniform
    intensity on the caps onto the zonal modes (∫_caps Y_lm dΩ = 0 for m ≠ 0: the caps are
    whole rings). Gauss–Legendre in μ = sin(lat) on each band, exact for these polynomials.
    """
    from ..harmonics import legendre_table, lm_arrays

    l, m = lm_arrays(lmax)
    u, y0 = np.zeros(l.size), np.zeros(lmax + 1)
    x, w = np.polynomial.legendre.leggauss(max(32, lmax + 8))
    zonal = l * l + l
    for b0, b1, _ in caps:
        m0, m1 = math.sin(b0), math.sin(b1)
        mu, wt = 0.5 * (m1 - m0) * x + 0.5 * (m1 + m0), 0.5 * (m1 - m0) * w
        lam = legendre_table(lmax, mu)
        u += 2 * math.pi * (lam ** 2 @ wt)
        y0 += 2 * math.pi * (lam[zonal[m == 0]] @ wt)
    return np.clip(u, 0.0, 1.0), y0


def caps_text(caps) -> str:
    """The never-seen bands in words, e.g. "latitudes south of -30.0 deg (they never rise) and
    north of +32.9 deg (they always stay above the beam)"; "" when there are none."""
    half = math.pi / 2 - 1e-9
    parts = []
    for b0, b1, why in caps:
        d0, d1 = math.degrees(b0), math.degrees(b1)
        if b0 <= -half and b1 >= half:
            where = "every latitude"
        elif b0 <= -half:
            where = f"south of {d1:+.1f} deg"
        elif b1 >= half:
            where = f"north of {d0:+.1f} deg"
        else:
            where = f"between {d0:+.1f} and {d1:+.1f} deg"
        parts.append(f"{where} (they {why})")
    return ("latitudes " + " and ".join(parts)) if parts else ""


def null_space_text(tilt: float, azimuth: float, method: str, cond: dict | None = None,
                    coverage: float | None = None, support=None, rotating_frame: bool = False) -> str:
    """The null space of this configuration in plain words (module notes; paper Sec. 3).

    ``tilt``, ``azimuth`` [rad] (README "Frame"); ``cond`` from :func:`conditioning`;
    ``coverage`` from :func:`phase_coverage`; ``support`` the beam's (ξ_lo, ξ_hi)
    (:attr:`model.support`; None: the delta limit (0, 0)), for the never-seen bands
    (:func:`never_seen_caps`). ``rotating_frame``: the observer's frame turns (Earth seen from the
    Moon, ``Planet.frame_rate``), whose Doppler shear δ ≈ 0.02 rad weakly breaks the half-turn
    symmetry, so m = 0 with odd l is constrained there, with a σ 2–10× the even modes'.
    """
    s_rad = sub_observer_latitude(tilt, azimuth)
    s_lat = math.degrees(s_rad)
    seen = caps_text(never_seen_caps(s_rad, (0.0, 0.0) if support is None else support))
    if method == "analytic" or abs(s_lat) < 1e-7:
        parts = ["delta-limit degeneracy: all odd l+m (axis perpendicular to the line of sight: the two "
                 "equal-Doppler limb points are north-south mirror images, so the map is seen north-south "
                 "symmetrised)"]
    else:
        parts = ["delta-limit degeneracy: m = 0 with odd l (the equal-Doppler limb points are related by a "
                 "half-turn" + ("; the observer frame's rotation breaks it weakly, so these modes are constrained "
                                "only with a larger sigma)" if rotating_frame else ")")]
    if seen:
        parts.append(f"never seen by the beam: {seen}")
    if coverage is not None and coverage < 0.999:
        parts.append(f"only {100 * coverage:.0f}% of the rotation phase observed (gaps or a partial rotation "
                     "mix the harmonics and leave more directions unconstrained)")
    if cond is not None:
        parts.append(f"effective rank {cond['effective_rank']} of {cond['n_modes']} (singular values above "
                     f"{NEAR_NULL:g} of the largest), {cond['n_exact_null']} exactly null (<= {EXACT_NULL:g}), "
                     f"condition number {cond['condition_number']:.3g} outside the exact null space")
    return "; ".join(parts)
