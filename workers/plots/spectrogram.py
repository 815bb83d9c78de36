"""Spectrogram figures in the style of paper Figs. 3, 4 (right) and 6 (left)."""
from __future__ import annotations

import numpy as np

from . import _pyplot


def plot_spectrogram(ds, path, *, variable="power", title=None, scale=1e6, log=True, dynamic_range=4.0):
    """Draw ``ds[variable]`` with time in hours (vertical) and fractional offset (horizontal).

    The colour is log10(power/scale) for positive pixels (paper Fig. 3: populations
    divided by 1e6) over ``dynamic_range`` decades below the peak; empty pixels are blank.
    Returns ``path``.
    """
    plt = _pyplot()
    p = np.asarray(ds[variable].values, float)
    t_h = ds["time"].values / 3600.0
    f = ds["frequency"].values
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    if log:
        with np.errstate(divide="ignore", invalid="ignore"):
            img = np.where(p > 0, np.log10(p / scale), np.nan)
        label = f"log10({variable} / {scale:g})  [arbitrary units]"
    else:
        img, label = p, f"{variable} [{ds[variable].attrs.get('units', '')}]"
    dt, df = np.diff(t_h[:2]).item() if t_h.size > 1 else 1.0, np.diff(f[:2]).item()
    extent = [f[0] - df / 2, f[-1] + df / 2, t_h[-1] + dt / 2, t_h[0] - dt / 2]
    finite = img[np.isfinite(img)]
    vmax = float(finite.max()) if finite.size else 1.0
    vmin = vmax - dynamic_range if log else None
    im = ax.imshow(img, aspect="auto", extent=extent, cmap="inferno", interpolation="nearest",
                   vmin=vmin, vmax=vmax)
    ax.set_xlabel("fractional frequency offset Δf/f0 (positive = blueshift)")
    ax.set_ylabel("time [h]")
    ax.set_title(title or f"{ds.attrs.get('model', '')} model, tilt {ds.attrs.get('tilt_deg', 0):g}°")
    fig.colorbar(im, ax=ax, label=label)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
