"""The ``moon_reflection`` observer: Earth's leakage reflected by the Moon into a ground telescope.

Issue 31; the paper's Discussion ("observations of Earth's moon-reflected radio emissions").
The planner (:func:`mission.campaign.planner.plan_campaign`) treats it as the Moon observer
(Earth seen from the Moon with parallax: the transmitters whose horizon beam holds the Moon)
plus, from :mod:`mission.campaign.ephemeris.moon_reflection`:

* windows: the Moon's centre above the telescope's elevation limit (and the Sun below
  ``observer.sun_max_altitude`` when given), one block per pass (:func:`moon_windows`);
* the Earth view at the reflection time t − d₂/c and the light-time d₁/c + d₂/c (≈ 2.5 s);
* the receiving leg's range rate v₂ in the common Doppler term β, corrected like an orbit;
* the lunar Doppler spread per sample (``Block.spread``: the semicircle half-width 2σ_ṙ/c as a
  fractional offset), convolving every line in the block task (``workers.moon_bounce``);
* the two-leg link budget (:func:`assign_noise`): paper Eq. 17 at d_eff² = 4π d₁² d₂²/σ_Moon,
  the Moon's thermal emission added to the SEFD.
"""
from __future__ import annotations

import numpy as np

#: observer kinds whose geometry is Earth seen from the Moon
MOON_KINDS = ("moon", "moon_reflection")
#: window search sampling, s (edges then bisected to < 1 s)
_WINDOW_STEP_S = 600.0
_LUNAR_DAY_S = 24.8412 * 3600.0


def moon_windows(spec, start, telescope) -> list[tuple[float, float]]:
    """The first ``observation.nights`` passes of the Moon above the telescope's elevation limit.

    (start, end) seconds since ``start``. The condition (Moon's centre at or above
    ``min_elevation``, geodetic normal, no refraction; the Sun at or below
    ``observer.sun_max_altitude`` when given) is sampled every 10 min and each change is
    bisected to 1 s, so a pass or gap shorter than 10 min can be missed. A pass under way at
    ``start`` begins there. Raises ValueError when the Moon never clears the limit in the
    ``nights`` + 2 lunar days searched (the planner makes it a PlanError).
    """
    import astropy.units as u

    from mission.campaign.ephemeris import sun_altitude
    from mission.campaign.ephemeris.moon_reflection import moon_elevation_deg

    nights = spec.observation.nights
    el_min = telescope.min_elevation.to_value("deg")
    sun = spec.observer.sun_max_altitude

    def ok(t_s):
        times = start + np.asarray(t_s, float) * u.s
        good = moon_elevation_deg(telescope.location, times) >= el_min
        if sun is not None:
            good &= np.asarray(sun_altitude(telescope.location, times)) <= sun
        return good

    t_s = np.arange(0.0, (nights + 2) * _LUNAR_DAY_S, _WINDOW_STEP_S)
    up = ok(t_s)
    change = np.flatnonzero(up[1:] != up[:-1])
    lo, hi = t_s[change], t_s[change + 1]
    for _ in range(10):  # bisect every change together: 600 s / 2^10 < 1 s
        if lo.size == 0:
            break
        mid = 0.5 * (lo + hi)
        same = ok(mid) == up[change]
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    edges = list(0.5 * (lo + hi))
    passes, begin = [], 0.0 if up[0] else None
    for k, e in zip(change, edges):
        if up[k]:  # a pass ends
            passes.append((begin, float(e)))
        else:
            begin = float(e)
    if up[-1]:
        passes.append((begin, float(t_s[-1])))
    if not passes:
        raise ValueError(f"observer.telescope: the Moon never rises above the minimum elevation {el_min:g} deg at "
                         f"{telescope.name} in the {nights + 2} lunar days from {spec.observation.start}"
                         f"{' with the Sun below %g deg' % sun if sun is not None else ''}; choose another start, "
                         "telescope or sun_max_altitude")
    return passes[:nights]


def reflection_terms(telescope, times):
    """:class:`~mission.campaign.ephemeris.moon_reflection.ReflectionGeometry` at the receiving ``times``."""
    from mission.campaign.ephemeris.moon_reflection import reflection_geometry

    return reflection_geometry(telescope.location, times)


def aperture_m2(name: str) -> float | None:
    """Effective area [m²] forming the telescope's beam (``mission/catalogs/apertures.csv``), or None."""
    from mission.catalogs import get_aperture

    return get_aperture(name)


def block_sefd_jy(plan, b) -> float:
    """The telescope's SEFD plus the Moon's thermal emission in its beam [Jy] (mean d₂ of the block)."""
    from workers.moon_bounce import moon_sefd_increment_jy

    area = aperture_m2(plan.telescope) if plan.telescope else None
    return float(plan.sefd_jy + moon_sefd_increment_jy(plan.f0_hz, float(np.mean(b.d2_m)), area))


def assign_noise(plan, unit_w: float, dnu: float, npol: int) -> None:
    """Per-block σ from the two-leg link budget (``workers.moon_bounce``; paper Eq. 17 at d_eff)."""
    from workers.linkbudget import pixel_noise_sigma
    from workers.moon_bounce import effective_distance

    for b in plan.blocks:
        d_eff = float(effective_distance(float(np.mean(b.distance_m)), float(np.mean(b.d2_m))))
        b.noise_sigma = float(pixel_noise_sigma(block_sefd_jy(plan, b), d_eff, unit_w, dnu, plan.time_step, npol))


def describe_block(plan, b) -> str:
    """The reflection part of a block's plan line: Moon elevation, d₂, v₂, spread, SEFD, expected SNR."""
    hz = 0.5 * np.mean(b.spread) * plan.f0_hz  # RMS = half-width / 2
    text = (f"  Moon el {b.elevation.min():.0f}..{b.elevation.max():.0f} deg  d2 {np.mean(b.d2_m) / 1e3:.0f} km  "
            f"v_rx {b.v_rx.min():+.0f}..{b.v_rx.max():+.0f} m/s  lunar spread rms {hz:.3g} Hz "
            f"({0.5 * np.mean(b.spread) / plan.rest.step:.2f} ch)  SEFD+Moon {block_sefd_jy(plan, b):.4g} Jy")
    if getattr(plan, "peak_power", None) and b.noise_sigma > 0:
        text += f"  expected peak SNR {plan.peak_power / b.noise_sigma:.3g}"
    return text


def sub_moon_note(plan) -> str:
    """One line on the illuminating geometry: which of Earth's limbs faces the Moon."""
    return ("  transmitters: those whose horizon beam holds the Moon (Earth seen from the Moon, with parallax); "
            "delay d1/c + d2/c = "
            f"{np.mean(np.concatenate([b.light_time_s for b in plan.blocks])):.3f} s; the receiving leg v_rx is "
            "in beta (corrected like an orbit), the lunar spread convolves every line")


def peak_snr_per_pixel(eirp_per_unit_w, peak_power, sefd_jy, d1_m, d2_m, dt_s, dnu_hz, npol=1) -> float:
    """Brightest-pixel SNR of a moon bounce: peak · EIRP-per-unit over the pixel's noise at d_eff."""
    from workers.linkbudget import pixel_noise_sigma
    from workers.moon_bounce import effective_distance

    return float(peak_power / pixel_noise_sigma(sefd_jy, effective_distance(d1_m, d2_m), eirp_per_unit_w,
                                                dnu_hz, dt_s, npol))


__all__ = ["MOON_KINDS", "moon_windows", "reflection_terms", "aperture_m2", "block_sefd_jy", "assign_noise",
           "describe_block", "sub_moon_note", "peak_snr_per_pixel"]
