"""Power spectrum |P̃(mΩ, Δf)|² of a spectrogram (paper Fig. 5 and Fig. 6 right).

P̃(mΩ, Δf) is the Fourier transform of the spectrogram in time at the rotation harmonics
mΩ (paper Eq. 13). Each column (a fractional offset Δf/f0, i.e. a latitude |α| with
Δf/B = cos α for the axis perpendicular to the line of sight) holds the longitude structure
of the sources along that parallel: low m are large-scale features, high m finer ones.
"""
from __future__ import annotations

import numpy as np

from ..units import unit_label
from . import _pyplot


def plot_power_spectrum(power_spectrum2d, harmonics, frequency, path, *, log=True, m_max=None,
                        dynamic_range=6.0, title=None, units="arbitrary units", cmap="magma",
                        offset_scale=1e-6):
    """Draw |P̃(mΩ, Δf)|² with Δf/f0 horizontal and harmonic m vertical (paper Fig. 5).

    Parameters
    ----------
    power_spectrum2d : array_like or xarray.DataArray, shape (n_harmonic, n_frequency)
        |P̃|² (real, non-negative). A complex array is taken as P̃ itself and squared.
    harmonics : array_like of int, shape (n_harmonic,)
        Harmonic numbers m (rows). Only m ≥ 0 are drawn (|P̃|² is even in m for a real
        spectrogram), sorted upward from m = 0.
    frequency : array_like, shape (n_frequency,)
        Fractional frequency offsets Δf/f0 (columns, dimensionless, positive = blueshift),
        uniformly spaced.
    path : str or path-like
        Output image (PNG).
    log : bool
        Logarithmic colour scale over ``dynamic_range`` decades below the peak; pixels
        that are zero (or below the range) show the bottom colour.
    m_max : int, optional
        Largest harmonic drawn (default: all given).
    dynamic_range : float
        Decades shown when ``log``.
    title : str, optional
        Default: "Power spectrum |P̃(mΩ, Δf)|²".
    units : str
        Units of |P̃|² for the colour-bar label.
    cmap : str
        Colour map.
    offset_scale : float
        Horizontal axis unit: Δf/f0 is shown divided by this (default 1e-6, so the
        Earth's range is ±1.55).

    Returns
    -------
    path
    """
    from matplotlib.colors import LogNorm, Normalize

    plt = _pyplot()
    p = np.asarray(power_spectrum2d)
    if np.iscomplexobj(p):
        p = np.abs(p) ** 2
    p = np.asarray(p, float)
    m = np.asarray(harmonics).ravel()
    f = np.asarray(frequency, float).ravel()
    if p.shape != (m.size, f.size):
        raise ValueError(f"power_spectrum2d: expected shape (n_harmonic, n_frequency) = "
                         f"{(m.size, f.size)} to match harmonics and frequency, got {p.shape}")
    if not np.all(np.equal(np.mod(m, 1), 0)):
        raise ValueError(f"harmonics: must be integers m, got {m[:5]!r}...")
    m = m.astype(int)
    if np.any(p < 0) or not np.all(np.isfinite(p)):
        raise ValueError("power_spectrum2d: |P̃|² must be finite and non-negative")
    keep = m >= 0 if m_max is None else (m >= 0) & (m <= int(m_max))
    if not keep.any():
        raise ValueError(f"harmonics: no m within [0, {m_max}] to draw")
    order = np.argsort(m[keep], kind="stable")
    m, p = m[keep][order], p[keep][order]
    if f.size > 1 and f[1] < f[0]:
        f, p = f[::-1], p[:, ::-1]
    df = (f[-1] - f[0]) / max(f.size - 1, 1) if f.size > 1 else 1.0
    f_edges = np.concatenate([f - df / 2, [f[-1] + df / 2]]) / float(offset_scale)
    m_edges = np.concatenate([m - 0.5, [m[-1] + 0.5]])

    fig, ax = plt.subplots(figsize=(8.0, 6.0), dpi=115)
    vmax = float(p.max()) if p.max() > 0 else 1.0
    if log:
        vmin = vmax * 10.0 ** (-float(dynamic_range))
        norm = LogNorm(vmin=vmin, vmax=vmax)
        img = np.clip(p, vmin, None)
    else:
        norm, img = Normalize(vmin=0.0, vmax=vmax), p
    im = ax.pcolormesh(f_edges, m_edges, img, cmap=cmap, norm=norm, shading="flat",
                       rasterized=True)
    e = np.log10(float(offset_scale))
    scale_txt = ("" if offset_scale == 1 else f" [$10^{{{int(round(e))}}}$]" if abs(e - round(e)) < 1e-9
                 else f" [units of {offset_scale:g}]")
    ax.set_xlabel(f"fractional frequency offset Δf/f0{scale_txt} (positive = blueshift)")
    ax.set_ylabel("harmonic m of the rotation frequency (frequency mΩ)")
    ax.set_ylim(m_edges[0], m_edges[-1])
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # harmonics m are integers
    ax.set_title(title or "Power spectrum |P̃(mΩ, Δf)|²")
    cb = fig.colorbar(im, ax=ax)
    cb.set_label(f"|P̃(mΩ, Δf)|²  [{unit_label(units)}]" + ("  (log scale)" if log else ""))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
