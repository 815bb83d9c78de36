r"""What the observed geometry can see: singular spectrum, effective rank, condition number,
rotation-phase coverage, and the null space in words.

The data's information about the reported modes is the Fisher matrix F = β AᵀWA restricted
to l ≤ lmax (:attr:`~.posterior.Posterior.fisher`); its eigenvalues are the squared singular
values s_i² of the noise-whitened forward operator W^{1/2} A (exactly: F = (W^{1/2}A)ᵀ(W^{1/2}A)).
From them (thresholds relative to the largest s):

* ``n_exact_null``: s_i ≤ :data:`EXACT_NULL` s_max — directions no data of this geometry
  constrain (the delta-limit degeneracies, paper Sec. 3: odd l + m at θ = 0, odd zonal
  modes at any tilt; lifted only weakly by a finite beam);
* ``n_near_null``: s_i ≤ :data:`NEAR_NULL` s_max — also the never-visible polar cap
  (|lat| > 90° − |sub-observer latitude| on the far side: those sources never rise) and
  directions lost to partial phase coverage and gaps;
* ``effective_rank`` = n − ``n_near_null``;
* ``condition_number`` = s_max / min{s_i > EXACT_NULL s_max}: how much noise is amplified
  along the worst direction outside the exact null space.

These describe the geometry (and weights) only; which modes the *posterior* constrains is
:attr:`~.posterior.Posterior.constrained` (variance shrink against the prior).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["EXACT_NULL", "NEAR_NULL", "conditioning", "phase_coverage", "null_space_text"]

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


def null_space_text(tilt: float, azimuth: float, method: str, cond: dict | None = None,
                    coverage: float | None = None) -> str:
    """The null space of this configuration in plain words (module notes; paper Sec. 3).

    ``tilt``, ``azimuth`` [rad] (README "Frame"); ``cond`` from :func:`conditioning`;
    ``coverage`` from :func:`phase_coverage`.
    """
    s_lat = math.degrees(math.asin(math.sin(tilt) * math.cos(azimuth)))
    if method == "analytic" or abs(s_lat) < 1e-7:
        parts = ["delta-limit degeneracy: all odd l+m (axis perpendicular to the line of sight: the two "
                 "equal-Doppler limb points are north-south mirror images, so the map is seen north-south "
                 "symmetrised)"]
    else:
        parts = ["delta-limit degeneracy: m = 0 with odd l (the equal-Doppler limb points are related by a "
                 "half-turn)",
                 f"never visible: the polar cap beyond latitude {'-' if s_lat > 0 else '+'}{90 - abs(s_lat):.0f} deg "
                 "(it never rises)"]
    if coverage is not None and coverage < 0.999:
        parts.append(f"only {100 * coverage:.0f}% of the rotation phase observed (gaps or a partial rotation "
                     "mix the harmonics and leave more directions unconstrained)")
    if cond is not None:
        parts.append(f"effective rank {cond['effective_rank']} of {cond['n_modes']} (singular values above "
                     f"{NEAR_NULL:g} of the largest), {cond['n_exact_null']} exactly null (<= {EXACT_NULL:g}), "
                     f"condition number {cond['condition_number']:.3g} outside the exact null space")
    return "; ".join(parts)
