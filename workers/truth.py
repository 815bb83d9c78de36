"""Truth catalogue of limb crossings, for injection–recovery tests of detection pipelines.

For every transmitter and every visibility arc inside a spectrogram's time span this gives
when it starts and ends, the fractional frequency offsets it covers and its drift rate,
computed analytically from the track (no spectrogram is synthesized).

Geometry (README "Conventions"; :func:`workers.geometry.track`)
--------------------------------------------------------------
A transmitter at latitude α, longitude δ follows ξ = A cos χ + C, u = −B A sin χ, with
χ = Ω t + δ + β + ψ₀ and B = RΩ/c. The beam support ξ_lo ≤ ξ ≤ ξ_hi (the model's
``support``; the box horizon beam: 0 ≤ ξ ≤ sin γ) is the pair of arcs

    rising  (blueshifted, u > 0):  χ ∈ [−a₂, −a₁]
    setting (redshifted,  u < 0):  χ ∈ [ a₁,  a₂],   a₁ = arccos((ξ_hi − C)/A), a₂ = arccos((ξ_lo − C)/A),

exactly the arcs :func:`workers.spectrogram.pixel_deposits` integrates, unrolled over the
rotations t → t + nP. On an arc,

    mean offset  ū = (1/Δχ) ∫ u dχ = B A (cos χ_b − cos χ_a)/Δχ   (time mean; gain not weighted),
    offset range [min u, max u] (u is extremal at χ = ∓π/2 if the arc contains it),
    drift rate   (u_end − u_start)/(t_end − t_start)  [s⁻¹], the slope of the straight line a
                 drift search (turboSETI) fits; the instantaneous rate is −B A Ω cos χ.

For the delta model (g = W δ(ξ)) a crossing is an instant at ξ = 0: t_start = t_end,
and the drift rate is the instantaneous −B A Ω cos χ_c.

In a rotating observer frame (``Planet.frame_rate``, Earth seen from the Moon) the arcs are
the same and the offsets follow the range rate, u = −BD sin(χ − γ) + BD₀
(:meth:`workers.geometry.Track.doppler`): the formulas above with A → D, χ → χ − γ, plus BD₀.

Closed form (tests): an equatorial transmitter at tilt 0 with the box beam has A = 1, C = 0,
a₁ = π/2 − γ, a₂ = π/2, so each crossing lasts γ/Ω and its offsets span [B cos γ, B]
(rising) and [−B, −B cos γ] (setting).

Sources on the spin axis (A = 0) inside the beam sit at u = 0 all the time: one "steady"
row spanning the grid. Crossings cut by the grid's ends are clipped to it (``partial``).
"""
from __future__ import annotations

import numpy as np

from .emission import DeltaModel
from .geometry import Planet
from .grids import TimeGrid

#: column order of :func:`limb_crossings` (arrays of equal length, one entry per crossing)
COLUMNS = ("source", "crossing", "rotation", "t_start_s", "t_end_s", "partial", "u_start",
           "u_end", "u_mean", "u_min", "u_max", "drift_rate_per_s")


def _unroll(t_s, t_e, times: TimeGrid, period: float):
    """Occurrences (arc index, rotation n, start, end) of arcs [t_s, t_e] + nP overlapping the grid."""
    n_min = np.ceil((times.start - t_e) / period)
    n_max = np.floor((times.end - t_s) / period)
    cnt = np.maximum(0, n_max - n_min + 1).astype(np.int64)
    arc = np.repeat(np.arange(t_s.size), cnt)
    within = np.arange(arc.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    n = n_min[arc] + within
    return arc, n.astype(np.int64), t_s[arc] + n * period, t_e[arc] + n * period


def limb_crossings(lat, lon, model, planet: Planet, times: TimeGrid, phase0: float = 0.0) -> dict:
    """Every visibility arc of every source inside ``times`` (analytic, pure).

    Parameters
    ----------
    lat, lon : array_like, shape (N,)
        Transmitter latitude and east longitude [rad].
    model : HorizonBeam, GaussianModel or DeltaModel
        Its ``support`` (ξ interval of non-zero gain) defines visibility.
    planet : Planet
    times : TimeGrid
        The spectrogram's time bins [s since the phase origin].
    phase0 : float
        Extra rotation angle [rad] added to Ω t (as in :func:`~workers.spectrogram.synthesize`).

    Returns
    -------
    dict of ndarray
        Keys :data:`COLUMNS`, sorted by source then start time. ``crossing`` is "rising"
        (blueshifted), "setting" (redshifted), "limb" (delta model, the rising/setting
        distinction is in the sign of u) or "steady" (pole source); ``rotation`` n is the
        turn: the crossing starts at t₀ + nP with t₀ = (χ_start − δ − β − ψ₀)/Ω and
        χ_start ∈ [−π, π]; times [s],
        offsets u = Δf/f0, drift [s⁻¹]. Times are clipped to the grid; ``partial`` marks
        clipped crossings.
    """
    lat = np.asarray(lat, float).ravel()
    lon = np.asarray(lon, float).ravel()
    if lat.shape != lon.shape:
        raise ValueError(f"sources: lat and lon must have equal lengths, got {lat.size}, {lon.size}")
    omega, b, P = planet.omega, planet.doppler_span, planet.period
    tr = planet.track(lat)
    A, C, beta = tr.amplitude, tr.offset, tr.beta
    rows = []
    moving = A >= 1e-12
    if isinstance(model, DeltaModel):
        with np.errstate(divide="ignore", invalid="ignore"):
            r = -C / A
        one = np.flatnonzero(moving & (np.abs(r) < 1.0))
        ac = np.arccos(r[one])
        src = np.concatenate([one, one])
        chi = np.concatenate([-ac, ac])
        t_c = (chi - lon[src] - beta[src] - phase0) / omega
        arc, n, ta, _ = _unroll(t_c, t_c, times, P)
        keep = (ta >= times.start) & (ta < times.end)
        arc, n, ta = arc[keep], n[keep], ta[keep]
        s = src[arc]
        u = tr.doppler(chi[arc], b, s)
        D, gam = tr.doppler_rate_bound(s)
        rate = -b * D * omega * np.cos(chi[arc] - gam)
        rows.append({"source": s, "crossing": np.full(s.size, "limb", dtype=object), "rotation": n,
                     "t_start_s": ta, "t_end_s": ta, "partial": np.zeros(s.size, bool),
                     "u_start": u, "u_end": u, "u_mean": u, "u_min": u, "u_max": u,
                     "drift_rate_per_s": rate})
    else:
        lo, hi = model.support
        pole = np.flatnonzero(~moving & (np.asarray(model.gain(C)) > 0))
        if pole.size:
            z = np.zeros(pole.size)
            rows.append({"source": pole, "crossing": np.full(pole.size, "steady", dtype=object),
                         "rotation": np.zeros(pole.size, np.int64),
                         "t_start_s": z + times.start, "t_end_s": z + times.end,
                         "partial": np.zeros(pole.size, bool), "u_start": z, "u_end": z,
                         "u_mean": z, "u_min": z, "u_max": z, "drift_rate_per_s": z})
        with np.errstate(divide="ignore", invalid="ignore"):
            c_lo, c_hi = (lo - C) / A, (hi - C) / A
        a1 = np.arccos(np.clip(c_hi, -1.0, 1.0))
        a2 = np.arccos(np.clip(c_lo, -1.0, 1.0))
        one = np.flatnonzero(moving & (c_lo <= 1.0) & (c_hi >= -1.0) & (a2 > a1))
        src = np.concatenate([one, one])
        chi_s = np.concatenate([-a2[one], a1[one]])
        chi_e = np.concatenate([-a1[one], a2[one]])
        kind = np.array(["rising"] * one.size + ["setting"] * one.size, dtype=object)
        base = (-lon[src] - beta[src] - phase0) / omega
        arc, n, ts, te = _unroll(base + chi_s / omega, base + chi_e / omega, times, P)
        ta, tb = np.maximum(ts, times.start), np.minimum(te, times.end)
        keep = tb > ta
        arc, n, ts, te, ta, tb = arc[keep], n[keep], ts[keep], te[keep], ta[keep], tb[keep]
        s = src[arc]
        ca = chi_s[arc] + omega * (ta - ts)
        cb = chi_s[arc] + omega * (tb - ts)
        ua, ub = tr.doppler(ca, b, s), tr.doppler(cb, b, s)
        umin, umax = np.minimum(ua, ub), np.maximum(ua, ub)
        # u = −bD sin(χ − γ) + bD₀ (fixed frame: D = A, γ = D₀ = 0) is extremal at χ − γ = −π/2
        # (max, bD + bD₀) and +π/2 (min, −bD + bD₀)
        D, gam = tr.doppler_rate_bound(s)
        bA = b * D
        u0 = 0.0 if tr.doppler_offset is None else b * tr.doppler_offset[s]
        ga, gb = ca - gam, cb - gam
        umax = np.where((ga <= -np.pi / 2) & (gb >= -np.pi / 2), bA + u0, umax)
        umin = np.where((ga <= np.pi / 2) & (gb >= np.pi / 2), -bA + u0, umin)
        umean = bA * (np.cos(gb) - np.cos(ga)) / (cb - ca) + u0
        rows.append({"source": s, "crossing": kind[arc], "rotation": n, "t_start_s": ta,
                     "t_end_s": tb, "partial": (ta > ts) | (tb < te),
                     "u_start": ua, "u_end": ub, "u_mean": umean, "u_min": umin, "u_max": umax,
                     "drift_rate_per_s": (ub - ua) / (tb - ta)})
    out = {k: np.concatenate([r[k] for r in rows]) if rows else np.array([]) for k in COLUMNS}
    if rows:
        order = np.lexsort((out["t_start_s"], out["source"]))
        out = {k: v[order] for k, v in out.items()}
    return out


def truth_table(truth, model, planet: Planet, times: TimeGrid, *, f0_hz: float | None = None,
                band: tuple[float, float] | None = None, phase0: float = 0.0) -> list[dict]:
    """One row per limb crossing of each transmitter of a product's ``truth`` group.

    Parameters
    ----------
    truth : mapping
        ``lat``, ``lon`` [deg], ``power`` arrays and optionally ``name`` (the truth group).
    f0_hz : float, optional
        Reference frequency [Hz]; adds ``f_mean_hz`` = f0 (1 + ū), ``df_min_hz``/``df_max_hz``
        (offsets f0·u) and ``drift_rate_hz_per_s`` = f0 · du/dt.
    band : (u_lo, u_hi), optional
        Band edges; adds ``in_band`` (the offset range overlaps the band).

    Returns
    -------
    list of dict
        Keys: ``name`` (if any), ``lat_deg``, ``lon_deg``, ``power`` and :data:`COLUMNS`
        (with ``source`` the index in the truth group), plus the f0/band columns.
    """
    lat = np.asarray(truth["lat"], float)
    lon = np.asarray(truth["lon"], float)
    power = np.asarray(truth["power"], float)
    names = np.asarray(truth["name"]) if "name" in truth else None
    cr = limb_crossings(np.radians(lat), np.radians(lon), model, planet, times, phase0)
    rows = []
    for i in range(cr["source"].size):
        s = int(cr["source"][i])
        row = {}
        if names is not None:
            row["name"] = str(names[s])
        row.update({"source": s, "lat_deg": float(lat[s]), "lon_deg": float(lon[s]),
                    "power": float(power[s])})
        for k in COLUMNS[1:]:
            v = cr[k][i]
            row[k] = v.item() if isinstance(v, np.generic) else v
        if f0_hz is not None:
            row["f_mean_hz"] = f0_hz * (1.0 + row["u_mean"])
            row["df_min_hz"] = f0_hz * row["u_min"]
            row["df_max_hz"] = f0_hz * row["u_max"]
            row["drift_rate_hz_per_s"] = f0_hz * row["drift_rate_per_s"]
        if band is not None:
            row["in_band"] = bool(row["u_max"] >= band[0] and row["u_min"] <= band[1])
        rows.append(row)
    return rows
