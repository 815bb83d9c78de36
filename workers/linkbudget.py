r"""Narrowband link budgets: paper Eq. 17 in every direction, and per-pixel noise.

All kernels take plain floats or numpy arrays (broadcast together) in SI units, except the
system-equivalent flux density, which is given in jansky (``sefd_jy``; 1 Jy =
1e-26 W m⁻² Hz⁻¹) because that is how every telescope quotes it. Quantities belong to the API
edge (``mission/``). Inputs are validated before any arithmetic; bad input raises a one-line
``ValueError`` naming the argument and the allowed range.

Conventions
-----------
Two conventions for the radiometer noise are offered; both treat a transmitter whose power
falls inside one channel of width Δν, integrated for Δt.

``"paper"``
    Paper Eq. 17 exactly as written,

    .. math:: d = \sqrt{\frac{\rm EIRP}{4\pi\,{\rm SNR}\,{\rm SEFD}}\sqrt{\frac{\Delta t}{\Delta\nu}}},
    \qquad {\rm SNR} = \frac{\rm EIRP}{4\pi d^2\,{\rm SEFD}}\sqrt{\frac{\Delta t}{\Delta\nu}},

    i.e. the channel-integrated flux F = EIRP/(4π d²) [W m⁻²] divided by the radiometer
    noise of the channel-integrated flux for one polarisation, SEFD·Δν/sqrt(Δν Δt).
    This is selected with ``n_pol=None`` (the default) or ``convention="paper"``.

``"enriquez2017"``
    The same radiometer equation with an explicit number of summed polarisations n_pol,
    noise SEFD/sqrt(n_pol Δν Δt) on the channel-averaged flux density, as in the minimum
    detectable flux of Enriquez et al. (2017) [1]_ for a transmitter that fills one channel
    (δν_t = Δν):

    .. math:: {\rm SNR} = \frac{\rm EIRP}{4\pi d^2\,{\rm SEFD}}\sqrt{\frac{n_{\rm pol}\Delta t}{\Delta\nu}}.

    Selected with ``convention="enriquez2017"`` and ``n_pol`` ∈ {1, 2}, or simply by
    passing ``n_pol``. With n_pol = 1 it is identical to ``"paper"``; with n_pol = 2
    (dual polarisation, Enriquez et al.'s choice for the GBT) d_max is 2^{1/4} ≈ 1.19 times
    larger and the minimum EIRP sqrt(2) times smaller.

The paper's quoted figures versus Eq. 17
----------------------------------------
Evaluated exactly as written, Eq. 17 does **not** reproduce the numerical prefactor the
paper prints next to it. For EIRP = 1e10 W, SEFD = 1.7 Jy, SNR = 10, Δt = 300 s,
Δν = 10 Hz the formula gives d = 1.601e17 m = **16.92 ly**, not 38.0 ly: the quote is
2.245 times the formula (5.04 times in d², i.e. in EIRP/(SNR·SEFD)). The paper's second
figure, the brightest-pixel EIRP for d = 10 ly, SNR = 5, Δt = 72 s, Δν = 10 Hz, is
≈7e8 W in the paper but **3.56e9 W** from the formula (quote/formula = 0.196 ≈ 1/5.09).
The two quotes are consistent with each other (the paper's own scaling law with the 38.0 ly
prefactor gives 9.95 ly for 7e8 W), so a single slip in the prefactor propagated to both.
The slip is not the polarisation count (n_pol = 2 gives 20.1 ly) nor a dropped 4π (that
gives 60.0 ly). The closest simple explanation we found is an SNR of 2 in place of 10
(Eq. 17 gives 37.9 ly at SNR = 2), or equivalently an SEFD of 0.34 Jy; we cannot confirm
the cause. technomap always uses the formula, never the quoted prefactor;
:func:`paper_quotes` recomputes both figures.

References
----------
.. [1] Enriquez, J. E., et al. 2017, ApJ, 849, 104, "The Breakthrough Listen Search for
   Intelligent Life: 1.1–1.9 GHz Observations of 692 Nearby Stars".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "JANSKY",
    "LIGHT_YEAR_M",
    "CONVENTIONS",
    "resolve_n_pol",
    "noise_flux",
    "snr",
    "max_distance",
    "min_eirp",
    "pixel_noise_sigma",
    "eirp_scale_for_snr",
    "PaperQuote",
    "paper_quotes",
]

#: 1 jansky in W m⁻² Hz⁻¹.
JANSKY = 1e-26
#: IAU light-year (Julian year × c) in metres.
LIGHT_YEAR_M = 9_460_730_472_580_800.0
#: Names accepted by the ``convention`` argument.
CONVENTIONS = ("paper", "enriquez2017")


def _positive(name: str, value, what: str, unit: str) -> np.ndarray | float:
    """Return ``value`` as float(s) after checking it is finite and > 0 everywhere."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a positive finite {what} in {unit}, got {value!r}") from None
    if arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        if arr.ndim == 0:
            shown = f"{float(arr)!r} {unit}"
        else:
            bad = arr[~(np.isfinite(arr) & (arr > 0))] if arr.size else arr
            shown = f"an array containing {float(bad.flat[0])!r} {unit}" if bad.size else "an empty array"
        raise ValueError(f"{name}: must be a positive finite {what} in {unit}, got {shown}")
    return float(arr) if arr.ndim == 0 else arr


def resolve_n_pol(convention: str | None = None, n_pol: int | None = None) -> int:
    """Return the number of polarisations implied by a convention and an ``n_pol`` argument.

    Parameters
    ----------
    convention : {"paper", "enriquez2017"} or None
        ``None`` picks ``"paper"`` when ``n_pol`` is None and ``"enriquez2017"`` otherwise.
    n_pol : int or None
        Number of summed polarisations. Must be None or 1 for ``"paper"`` and 1 or 2 for
        ``"enriquez2017"`` (where it is required).

    Returns
    -------
    int
        1 for the paper convention (Eq. 17 as written), else ``n_pol``.

    Raises
    ------
    ValueError
        Unknown convention, or an ``n_pol`` that the convention does not allow.
    """
    if convention is None:
        convention = "paper" if n_pol is None else "enriquez2017"
    if convention not in CONVENTIONS:
        raise ValueError(f"convention: must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    if convention == "paper":
        if n_pol not in (None, 1):
            raise ValueError(
                f"n_pol: the 'paper' convention is Eq. 17 as written (n_pol = 1), got {n_pol!r}; "
                "use convention='enriquez2017' for n_pol = 2"
            )
        return 1
    if isinstance(n_pol, bool) or n_pol not in (1, 2):
        raise ValueError(
            f"n_pol: the 'enriquez2017' convention needs an explicit number of polarisations, 1 or 2, got {n_pol!r}"
        )
    return int(n_pol)


def noise_flux(sefd_jy, dt_s, dnu_hz, n_pol: int = 1):
    r"""Radiometer noise (1σ) of the channel-integrated flux, in W m⁻².

    Parameters
    ----------
    sefd_jy : float or array_like
        System-equivalent flux density, Jy (> 0).
    dt_s : float or array_like
        Integration time per pixel, s (> 0).
    dnu_hz : float or array_like
        Channel width, Hz (> 0).
    n_pol : int, default 1
        Number of summed polarisations (1: paper Eq. 17; 1 or 2: Enriquez et al. 2017).

    Returns
    -------
    float or ndarray
        σ_F = SEFD · Δν / sqrt(n_pol Δν Δt) = SEFD · sqrt(Δν / (n_pol Δt)) in W m⁻²,
        broadcast over the inputs.

    Notes
    -----
    The radiometer equation: the channel-averaged flux density has noise
    SEFD / sqrt(n_pol Δν Δt); multiplying by Δν gives the noise of the channel-integrated flux.
    With n_pol = 1, F/σ_F is paper Eq. 17's SNR.
    """
    sefd = _positive("sefd_jy", sefd_jy, "flux density", "Jy")
    dt = _positive("dt_s", dt_s, "integration time", "s")
    dnu = _positive("dnu_hz", dnu_hz, "channel width", "Hz")
    n = resolve_n_pol("enriquez2017", n_pol)
    return sefd * JANSKY * np.sqrt(dnu / (n * dt))


def snr(eirp_w, distance_m, sefd_jy, dt_s, dnu_hz, n_pol: int | None = None, *, convention: str | None = None):
    r"""Signal-to-noise ratio of a narrowband transmitter (paper Eq. 17 solved for SNR).

    Parameters
    ----------
    eirp_w : float or array_like
        Equivalent isotropically radiated power within the channel, W (> 0).
    distance_m : float or array_like
        Distance to the transmitter, m (> 0).
    sefd_jy : float or array_like
        System-equivalent flux density, Jy (> 0).
    dt_s : float or array_like
        Integration time, s (> 0).
    dnu_hz : float or array_like
        Channel width, Hz (> 0).
    n_pol : int or None, default None
        None: paper convention (Eq. 17 as written). 1 or 2: Enriquez et al. (2017) convention.
    convention : {"paper", "enriquez2017"} or None, keyword-only
        Explicit convention; see :func:`resolve_n_pol`.

    Returns
    -------
    float or ndarray
        SNR = EIRP sqrt(n_pol Δt/Δν) / (4π d² SEFD), dimensionless, broadcast over inputs.

    Notes
    -----
    Paper Eq. 17 inverted; the module docstring describes both conventions.
    """
    n = resolve_n_pol(convention, n_pol)
    eirp = _positive("eirp_w", eirp_w, "power", "W")
    d = _positive("distance_m", distance_m, "distance", "m")
    flux = eirp / (4.0 * np.pi * d**2)  # W m^-2, channel-integrated
    return flux / noise_flux(sefd_jy, dt_s, dnu_hz, n)


def max_distance(eirp_w, sefd_jy, snr, dt_s, dnu_hz, n_pol: int | None = None, *, convention: str | None = None):
    r"""Largest distance at which a transmitter reaches a given SNR (paper Eq. 17).

    Parameters
    ----------
    eirp_w : float or array_like
        EIRP within the channel, W (> 0).
    sefd_jy : float or array_like
        System-equivalent flux density, Jy (> 0).
    snr : float or array_like
        Required signal-to-noise ratio (> 0).
    dt_s : float or array_like
        Integration time, s (> 0).
    dnu_hz : float or array_like
        Channel width, Hz (> 0).
    n_pol : int or None, default None
        None: paper convention; 1 or 2: Enriquez et al. (2017).
    convention : {"paper", "enriquez2017"} or None, keyword-only
        Explicit convention; see :func:`resolve_n_pol`.

    Returns
    -------
    float or ndarray
        d_max in metres: sqrt( EIRP / (4π SNR SEFD) · sqrt(n_pol Δt / Δν) ).

    Notes
    -----
    Paper Eq. 17 (first line) with n_pol = 1. d ∝ EIRP^½ SEFD^−½ SNR^−½ Δt^¼ Δν^−¼.
    Divide by :data:`LIGHT_YEAR_M` for light-years.
    """
    n = resolve_n_pol(convention, n_pol)
    eirp = _positive("eirp_w", eirp_w, "power", "W")
    s = _positive("snr", snr, "signal-to-noise ratio", "(dimensionless)")
    # Eq. 17: d^2 = EIRP / (4 pi SNR sigma_F), sigma_F = SEFD sqrt(dnu/(n_pol dt))
    return np.sqrt(eirp / (4.0 * np.pi * s * noise_flux(sefd_jy, dt_s, dnu_hz, n)))


def min_eirp(distance_m, sefd_jy, snr, dt_s, dnu_hz, n_pol: int | None = None, *, convention: str | None = None):
    r"""Smallest EIRP detectable at a given distance and SNR (paper Eq. 17 solved for EIRP).

    Parameters
    ----------
    distance_m : float or array_like
        Distance, m (> 0).
    sefd_jy, snr, dt_s, dnu_hz, n_pol, convention
        As in :func:`max_distance`.

    Returns
    -------
    float or ndarray
        EIRP_min in W: 4π d² SNR SEFD sqrt(Δν / (n_pol Δt)).

    Notes
    -----
    Paper Eq. 17; the paper's "brightest-pixel EIRP" (Sec. 4) is this quantity with
    Δt = 72 s, Δν = 10 Hz, SNR = 5.
    """
    n = resolve_n_pol(convention, n_pol)
    d = _positive("distance_m", distance_m, "distance", "m")
    s = _positive("snr", snr, "signal-to-noise ratio", "(dimensionless)")
    return 4.0 * np.pi * d**2 * s * noise_flux(sefd_jy, dt_s, dnu_hz, n)


def pixel_noise_sigma(sefd_jy, distance_m, power_unit_eirp_w, dnu_hz, dt_s, n_pol: int = 1):
    r"""Per-pixel radiometer noise σ expressed in the simulator's power units.

    Parameters
    ----------
    sefd_jy : float or array_like
        System-equivalent flux density, Jy (> 0).
    distance_m : float or array_like
        Distance to the planet, m (> 0).
    power_unit_eirp_w : float or array_like
        EIRP in W carried by one unit of simulated source power p (e.g. 1 W per person when
        p is population), > 0.
    dnu_hz : float or array_like
        Channel width of one frequency pixel, Hz (> 0).
    dt_s : float or array_like
        Integration time of one time pixel, s (> 0).
    n_pol : int, default 1
        Number of summed polarisations (1 = paper Eq. 17).

    Returns
    -------
    float or ndarray
        σ_pixel = SEFD sqrt(Δν / (n_pol Δt)) · 4π d² / power_unit_eirp_w, in the units of the
        ``power`` variable (README "Power" convention).

    Notes
    -----
    A pixel value P (units of p) is a channel-integrated flux
    F = P · power_unit_eirp_w / (4π d²) [W m⁻²]; its radiometer noise is
    σ_F = SEFD Δν / sqrt(n_pol Δν Δt) (:func:`noise_flux`). Dividing σ_F by the same
    conversion gives σ_pixel, so P/σ_pixel equals :func:`snr` of an EIRP P·power_unit_eirp_w
    (paper Eq. 17 for n_pol = 1).
    """
    d = _positive("distance_m", distance_m, "distance", "m")
    scale = _positive("power_unit_eirp_w", power_unit_eirp_w, "EIRP per unit of source power", "W")
    return noise_flux(sefd_jy, dt_s, dnu_hz, n_pol) * 4.0 * np.pi * d**2 / scale


def eirp_scale_for_snr(peak_power, snr, sefd_jy, distance_m, dt_s, dnu_hz, n_pol: int = 1):
    r"""EIRP per unit of simulated power that gives the brightest pixel a required SNR.

    Parameters
    ----------
    peak_power : float
        Brightest noise-free pixel, in simulated power units (> 0).
    snr : float
        Required SNR of that pixel (> 0), e.g. 5 as in paper Sec. 4.
    sefd_jy, distance_m, dt_s, dnu_hz, n_pol
        As in :func:`pixel_noise_sigma`.

    Returns
    -------
    float or ndarray
        power_unit_eirp_w = EIRP_min / peak_power in W per power unit, where EIRP_min is
        :func:`min_eirp` (paper Eq. 17). With it, :func:`pixel_noise_sigma` equals
        peak_power / snr, the paper's brightest-pixel σ.
    """
    peak = _positive("peak_power", peak_power, "power", "power units")
    return min_eirp(distance_m, sefd_jy, snr, dt_s, dnu_hz, n_pol) / peak


@dataclass(frozen=True)
class PaperQuote:
    """One numerical figure quoted in the paper next to Eq. 17, recomputed.

    Attributes
    ----------
    name : str
        Short identifier.
    description : str
        What was quoted, with its inputs.
    unit : str
        Unit of ``paper_value`` and ``formula_value`` ("lyr" or "W").
    paper_value : float
        The value printed in the paper.
    formula_value : float
        Eq. 17 evaluated exactly as written (paper convention).
    ratio : float
        paper_value / formula_value.
    """

    name: str
    description: str
    unit: str
    paper_value: float
    formula_value: float
    ratio: float


def paper_quotes() -> tuple[PaperQuote, ...]:
    """Recompute the paper's two quoted Eq. 17 figures with the formula as written.

    Returns
    -------
    tuple of PaperQuote
        ``d_max_airport_radar``: 38.0 ly quoted for EIRP 1e10 W, SEFD 1.7 Jy, SNR 10,
        Δt 300 s, Δν 10 Hz (paper Eq. 17, second line). ``brightest_pixel_eirp``: ≈7e8 W
        quoted for d 10 ly, SEFD 1.7 Jy, SNR 5, Δt 72 s, Δν 10 Hz (paper Sec. 4).

    Notes
    -----
    The formula gives 16.92 ly (quote/formula 2.245) and 3.56e9 W (quote/formula 0.196);
    see the module docstring for the discussion. The paper's values are never used in
    computation.
    """
    d = max_distance(1e10, 1.7, 10.0, 300.0, 10.0) / LIGHT_YEAR_M
    e = min_eirp(10.0 * LIGHT_YEAR_M, 1.7, 5.0, 72.0, 10.0)
    return (
        PaperQuote(
            "d_max_airport_radar",
            "d_max for EIRP 1e10 W, SEFD 1.7 Jy, SNR 10, dt 300 s, dnu 10 Hz (paper Eq. 17)",
            "lyr",
            38.0,
            float(d),
            38.0 / float(d),
        ),
        PaperQuote(
            "brightest_pixel_eirp",
            "EIRP for d 10 ly, SEFD 1.7 Jy, SNR 5, dt 72 s, dnu 10 Hz (paper Sec. 4)",
            "W",
            7e8,
            float(e),
            7e8 / float(e),
        ),
    )

