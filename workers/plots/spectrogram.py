"""Spectrogram figures in the style of paper Figs. 3, 4 (right) and 6 (left)."""
from __future__ import annotations

import numpy as np

from ..units import unit_label
from . import _pyplot


def plot_spectrogram(ds, path, *, variable="power", title=None, scale=1e6, log=True, dynamic_range=4.0,
                     norm: str | None = None, noise_sigma: float | None = None):
    """Draw ``ds[variable]`` with time in hours (vertical) and fractional offset (horizontal).

    Colour scales (``norm``; default ``"log"`` when ``log`` else ``"linear"``):

    ``"log"``
        log10(power/scale) for positive pixels (paper Fig. 3: populations divided by 1e6)
        over ``dynamic_range`` decades below the peak; empty pixels are blank.
    ``"asinh"``
        matplotlib's ``AsinhNorm``: linear within ±``noise_sigma`` (the noise stays visible
        as texture), logarithmic above (bright signal does not saturate), so a noisy
        spectrogram is not mostly black. Default linear width: the robust σ (1.4826 × MAD).
    ``"linear"``
        power itself.

    The title is wrapped to the axes width so it never runs into the colour-bar label.
    Returns ``path``.
    """
    import textwrap

    from matplotlib.colors import AsinhNorm, Normalize

    plt = _pyplot()
    p = np.asarray(ds[variable].values, float)
    t_h = ds["time"].values / 3600.0
    f = ds["frequency"].values
    kind = norm or ("log" if log else "linear")
    units = unit_label(ds[variable].attrs.get("units", ""))
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    if kind == "log":
        with np.errstate(divide="ignore", invalid="ignore"):
            img = np.where(p > 0, np.log10(p / scale), np.nan)
        label = f"log10({variable} / {scale:g})  [arbitrary units]"
        finite = img[np.isfinite(img)]
        vmax = float(finite.max()) if finite.size else 1.0
        cnorm = Normalize(vmin=vmax - dynamic_range, vmax=vmax)
    elif kind == "asinh":
        img = p
        finite = p[np.isfinite(p)]
        if noise_sigma is None or not noise_sigma > 0:
            med = float(np.median(finite)) if finite.size else 0.0
            noise_sigma = 1.4826 * float(np.median(np.abs(finite - med))) if finite.size else 1.0
        width = noise_sigma if noise_sigma > 0 else (float(np.max(np.abs(finite))) * 1e-3 if finite.size else 1.0)
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        cnorm = AsinhNorm(linear_width=width or 1.0, vmin=lo, vmax=hi if hi > lo else lo + 1.0)
        label = f"{variable} [{units}]  (asinh scale, linear within ±{width:.3g})"
    elif kind == "linear":
        img, cnorm = p, None
        label = f"{variable} [{units}]"
    else:
        raise ValueError(f"norm: must be 'log', 'asinh' or 'linear', got {norm!r}")
    dt, df = np.diff(t_h[:2]).item() if t_h.size > 1 else 1.0, np.diff(f[:2]).item()
    extent = [f[0] - df / 2, f[-1] + df / 2, t_h[-1] + dt / 2, t_h[0] - dt / 2]
    im = ax.imshow(img, aspect="auto", extent=extent, cmap="inferno", interpolation="nearest", norm=cnorm)
    ax.set_xlabel("fractional frequency offset Δf/f0 (positive = blueshift)")
    ax.set_ylabel("time [h]")
    text = title or f"{ds.attrs.get('model', '')} model, tilt {ds.attrs.get('tilt_deg', 0):g}°"
    ax.set_title("\n".join(textwrap.wrap(text, 60)), fontsize=10)
    fig.colorbar(im, ax=ax, label=label)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
