"""Map products: an :class:`~workers.inversion.InversionResult` as an xarray Dataset (pure coder).

Layout (``technomap_product = "map"``)
    ``alm(l, m)``            complex a_lm (NaN where |m| > l, and for unconstrained analytic modes)
    ``alm_sigma(l, m)``      posterior (regularized) or propagated (analytic) σ of a_lm
    ``constrained(l, m)``    1 where the data constrain the mode, 0 in the null space
    ``intensity(lat, lon)``  Σ a_lm Y_lm [power sr⁻¹] (not ``map``: that name hides ``Dataset.map``)
    ``intensity_sigma(lat, lon)``  pixel σ of the map (from the posterior covariance when available)
    ``power_spectrum(harmonic, frequency)``  |P̃(mΩ, Δf)|² (paper Fig. 5)
    attrs                    method, regularization value and name, lmax, conventions, the null
                             space of this configuration, ``warning`` (plain words, "" when the map
                             can be trusted as labelled), ``never_seen`` and ``unseen_fraction``
                             (ground the beam never sees), ``tau2_bounded`` (1: the evidence's
                             prior scale sat at its bound, nothing constrained), truth metrics
                             when a truth was given.
"""
from __future__ import annotations


import numpy as np
import xarray as xr

from . import cf
from .harmonics import lm_arrays
from .products import software_version
from .units import parse_unit, unit_string

CONVENTIONS = ("Y_lm as paper Eq. 11 with the Condon-Shortley phase (= scipy.special.sph_harm_y(l, m, "
               "pi/2 - lat, lon)); map = sum a_lm Y_lm in power units per steradian; a_{l,-m} = "
               "(-1)^m conj(a_lm); frequency = fractional offset, positive = blueshift")


def _lm_grid(values, lmax, fill=np.nan, dtype=float):
    l, m = lm_arrays(lmax)
    out = np.full((lmax + 1, 2 * lmax + 1), fill, dtype=dtype)
    out[l, m + lmax] = values
    return out


def null_space_description(tilt_rad: float, method: str, info: dict | None = None) -> str:
    """The modes this configuration cannot constrain, in words (paper Sec. 3; facts.md null
    space; :func:`workers.inversion.conditioning.null_space_text`). ``info``: the result's
    info (azimuth, effective rank, condition number, phase coverage) when known."""
    from .inversion.conditioning import null_space_text

    info = info or {}
    cond = info if "effective_rank" in info else None
    if cond is not None:
        cond = {**cond, "n_modes": cond["effective_rank"] + cond["n_near_null"]}
    return null_space_text(tilt_rad, float(info.get("azimuth", 0.0)), method, cond, info.get("phase_coverage"),
                           info.get("beam_support"), rotating_frame=bool(info.get("rotating_frame")))


GEOMETRY_ATTRS = ("effective_rank", "n_near_null", "n_exact_null", "condition_number", "phase_coverage",
                  "unseen_fraction", "tau2_bounded", "sigma_tail_factor", "median_variance_ratio")


def trust_attrs(result) -> dict:
    """Where the map cannot be trusted, as product attributes: ``warning`` (the plain-words
    warnings joined by "; ", "" when none), ``coverage_note`` (the part of them that says why
    σ under-covers, "" when nothing known does), ``never_seen`` (the latitudes the beam never
    sees, :func:`workers.inversion.conditioning.never_seen_caps`) when known."""
    info = result.info or {}
    out = {"warning": "; ".join(info.get("warnings") or []),
           "coverage_note": "; ".join(info.get("coverage_notes") or [])}
    if "never_seen" in info:
        out["never_seen"] = info["never_seen"] or "none"
    return out


def map_dataset(result, *, n_lat: int = 181, n_lon: int = 360, freqs=None, tilt: float = 0.0,
                power_unit: str = "1", attrs: dict | None = None) -> xr.Dataset:
    """Encode an inversion result with its map on an n_lat × n_lon grid (cell centres)."""
    lmax = result.lmax
    lat = np.linspace(-90, 90, n_lat)
    lon = -180 + 360 * (np.arange(n_lon) + 0.5) / n_lon
    lat_r, lon_r = np.radians(lat), np.radians(lon)
    the_map = result.map(lat_r, lon_r)
    if result.covariance is not None:
        from .inversion.kernels import real_basis_maps

        B = real_basis_maps(lmax, lat_r, lon_r).reshape(result.covariance.shape[0], -1)
        var = np.sum(B * (result.covariance @ B), axis=0)  # b_pᵀ C b_p per pixel, one BLAS product
        sigma = np.sqrt(np.maximum(var, 0.0)).reshape(n_lat, n_lon)
    else:
        from .harmonics import legendre_rings

        s2 = np.where(np.isfinite(result.alm_sigma), result.alm_sigma, 0.0) ** 2
        lam = legendre_rings(lmax, lat_r)  # |Y_lm| depends on latitude only
        sigma = np.broadcast_to(np.sqrt((s2[:, None] * lam ** 2).sum(0))[:, None], (n_lat, n_lon)).copy()
    pu = parse_unit(power_unit)  # astropy units throughout (workers.units: "population" is a def_unit)
    alm_units, ps_units = unit_string(pu / parse_unit("sr")), unit_string(pu ** 2)
    harm = np.asarray(result.harmonics)
    ps_freq = freqs.centers if freqs is not None else np.arange(result.power_spectrum.shape[1], dtype=float)
    ds = xr.Dataset(
        {"alm": (("l", "m"), _lm_grid(result.alm, lmax, np.nan + 0j, complex),
                 {"units": alm_units, "long_name": "spherical-harmonic coefficient a_lm (paper Eq. 11)"}),
         "alm_sigma": (("l", "m"), _lm_grid(result.alm_sigma, lmax),
                       {"units": alm_units, "long_name": "1-sigma uncertainty of a_lm"}),
         "constrained": (("l", "m"), _lm_grid(result.constrained.astype(np.int8), lmax, -1, np.int8),
                         {"units": "1", "long_name": "1 constrained, 0 null space, -1 |m| > l"}),
         "intensity": (("lat", "lon"), the_map,
                       {"units": alm_units, "long_name": f"transmitter intensity map (sum of a_lm Y_lm, l <= {lmax})"}),
         "intensity_sigma": (("lat", "lon"), sigma,
                             {"units": alm_units, "long_name": "1-sigma uncertainty of the intensity map",
                              "comment": "in null-space directions the posterior sigma is the prior's "
                                         "(prior-dominated): see the null_space attribute"}),
         "power_spectrum": (("harmonic", "frequency"), np.asarray(result.power_spectrum, float),
                            {"units": ps_units, "long_name": "|P~(m Omega, df)|^2 (paper Fig. 5)"})},
        coords={"l": ("l", np.arange(lmax + 1), {"units": "1", "long_name": "spherical-harmonic degree l"}),
                "m": ("m", np.arange(-lmax, lmax + 1), {"units": "1", "long_name": "spherical-harmonic order m"}),
                "lat": ("lat", lat, dict(cf.LAT)), "lon": ("lon", lon, dict(cf.LON)),
                "harmonic": ("harmonic", harm, {"units": "1", "long_name": "m (multiple of the rotation rate)"}),
                "frequency": ("frequency", ps_freq, {"units": "1", "long_name": "fractional frequency offset df/f0"})},
        attrs={**cf.global_attrs(f"technomap {result.method} map of transmitter intensity, l <= {lmax}"),
               "technomap_product": "map", "product_version": 1, "software_version": software_version(),
               "method": result.method, "lmax": lmax,
               "regularization": float(result.regularization), "regularization_name": result.regularization_name,
               "conventions": CONVENTIONS, "null_space": null_space_description(tilt, result.method, result.info),
               "n_constrained": int(np.count_nonzero(result.constrained)),
               **{k: (int(v) if isinstance(v, (bool, int, np.integer, np.bool_)) else float(v))
                  for k, v in (result.info or {}).items() if k in GEOMETRY_ATTRS},
               **trust_attrs(result), **(attrs or {})})
    return ds


def alm_from_dataset(ds: xr.Dataset) -> np.ndarray:
    """Packed complex a_lm back from a map product (inverse of the ``alm`` encoding)."""
    lmax = int(ds.attrs["lmax"])
    l, m = lm_arrays(lmax)
    return np.asarray(ds["alm"].values)[l, m + lmax]
