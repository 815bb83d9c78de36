"""Turn the noise options of a simulation (target SNR or link budget) into a noise function."""
from __future__ import annotations


def make_noise(*, snr=None, telescope=None, sefd=None, distance=None, eirp_per_unit=None,
               eirp_total=None, dnu=None, f0=None, freqs=None, times=None, total_power=None,
               npol=1, kind="gaussian", seed=0):
    """Return ``noise(signal) -> (observed, info)`` or None when no noise is requested.

    Two conventions (recorded in the product as ``noise_convention``):
    ``brightest_pixel`` — σ = max(signal)/snr (the paper's Figs. 6–7);
    ``link_budget`` — σ from the SEFD, distance, EIRP per unit power, channel width and
    time bin (paper Eq. 17 via :func:`workers.linkbudget.pixel_noise_sigma`).
    """
    budget = any(v is not None for v in (telescope, sefd, distance, eirp_per_unit, eirp_total))
    if snr is not None and budget:
        raise ValueError("noise: give either --snr (brightest-pixel convention) or a link budget, not both")
    if snr is None and not budget:
        return None
    from workers import noise as wn

    if snr is not None:
        def apply(signal):
            sigma = wn.brightest_pixel_sigma(signal, snr)
            observed = wn.add_noise(signal, sigma, seed, kind=kind, dof=None)
            return observed, {"convention": "brightest_pixel", "snr": snr, "sigma": sigma,
                              "seed": seed, "kind": kind}
        return apply

    from workers import linkbudget as lb

    if (telescope is None) == (sefd is None):
        raise ValueError("noise: a link budget needs exactly one of --telescope or --sefd")
    if distance is None:
        raise ValueError("distance: a link budget needs --distance (e.g. 10lyr)")
    if (eirp_per_unit is None) == (eirp_total is None):
        raise ValueError("eirp: a link budget needs exactly one of --eirp-per-person or --eirp-total")
    tel_name = None
    if telescope is not None:
        from mission.catalogs import get_telescope

        tel = get_telescope(telescope)
        # the receiver band holding f0 sets the SEFD; outside every band: one-line ValueError naming them
        sefd = tel.sefd if f0 is None else tel.sefd_at(f0, field="--f0")
        tel_name = tel.name
    unit_w = (eirp_per_unit.to_value("W") if eirp_per_unit is not None
              else eirp_total.to_value("W") / total_power)
    if dnu is None:
        if f0 is None:
            raise ValueError("channel_width: a link budget needs the channel width in Hz: give --channel-width or --f0")
        dnu_hz = freqs.step * f0.to_value("Hz")
    else:
        dnu_hz = dnu.to_value("Hz")
    sigma = lb.pixel_noise_sigma(sefd.to_value("Jy"), distance.to_value("m"), unit_w, dnu_hz,
                                 times.step, npol)
    dof = 2 * npol * dnu_hz * times.step

    def apply(signal):
        observed = wn.add_noise(signal, sigma, seed, kind=kind, dof=dof if kind == "chi2" else None)
        return observed, {"convention": "link_budget", "sigma": sigma, "seed": seed, "kind": kind,
                          "telescope": tel_name, "sefd_jy": sefd.to_value("Jy"),
                          "distance_m": distance.to_value("m"), "eirp_per_unit_w": unit_w,
                          "dnu_hz": dnu_hz, "dt_s": times.step, "npol": npol}
    return apply
