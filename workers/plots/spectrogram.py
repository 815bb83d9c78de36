"""Spectrogram figures in the style of paper Figs. 3, 4 (right) and 6 (left)."""
from __future__ import annotations

import numpy as np

from ..units import unit_label
from . import _pyplot

#: colour of pixels nothing was observed in (a masked array's "bad" colour): light grey, which
#: no colour map here uses, so an unobserved pixel never reads as measured zero power
UNOBSERVED_COLOR = "0.82"
#: legend text of that colour
UNOBSERVED_LABEL = "not observed"

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def power_of_ten(k: int) -> str:
    """10ᵏ as plain unicode text (10⁶, 10⁻³): a label without mathtext or an offset text."""
    return "10" + str(k).translate(_SUPERSCRIPT)


def sci_label(v: float) -> str:
    """A tick value as text: 0, 500, 2×10⁶, −10⁷ (no offset text, no mathtext)."""
    if v == 0:
        return "0"
    e = int(np.floor(np.log10(abs(v)) + 1e-9))
    if -2 <= e <= 3:
        return f"{v:g}".replace("-", "−")
    m = v / 10.0 ** e
    sign = "−" if m < 0 else ""
    mant = f"{abs(m):.2g}"
    return f"{sign}{'' if mant == '1' else mant + '×'}{power_of_ten(e)}"


def spread_ticks(norm, lo: float, hi: float, min_gap: float = 0.08) -> list[float]:
    """Colour-bar ticks of a nonlinear norm (asinh) that stay ``min_gap`` apart on the bar.

    Candidates are 0 and ±{1, 2, 5}×10^k within [lo, hi], taken 0 first, then from the largest
    magnitude down, each kept only when its position norm(v) ∈ [0, 1] is at least ``min_gap``
    from every tick kept so far: an asinh bar squeezes ±10⁶ and 0 into a few pixels, and
    matplotlib's own locator labels them all (issue 27)."""
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return []
    big = max(abs(lo), abs(hi))
    kmax = int(np.floor(np.log10(big))) if big > 0 else 0
    cands = [0.0] if lo <= 0 <= hi else []
    for k in range(kmax, kmax - 12, -1):
        for m in (5, 2, 1):
            for sgn in (1, -1):
                v = sgn * m * 10.0 ** k
                if lo <= v <= hi:
                    cands.append(v)
    kept: list[float] = []
    pos: list[float] = []
    for v in cands:
        x = float(norm(v))
        if all(abs(x - y) >= min_gap for y in pos):
            kept.append(v)
            pos.append(x)
    return sorted(kept)


def masked_cmap(name: str):
    """A copy of colour map ``name`` whose 'bad' (masked, NaN) colour is :data:`UNOBSERVED_COLOR`."""
    import matplotlib

    cmap = matplotlib.colormaps[name].copy()
    cmap.set_bad(UNOBSERVED_COLOR)
    return cmap


def add_unobserved_legend(ax, **kw) -> None:
    """A legend entry explaining the grey of unobserved pixels, under the axes."""
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(facecolor=UNOBSERVED_COLOR, edgecolor="0.5", label=UNOBSERVED_LABEL)],
              **{"loc": "upper right", "bbox_to_anchor": (1.0, -0.09), "fontsize": 8, "frameon": False, **kw})


def plot_spectrogram(ds, path, *, variable="power", title=None, scale=1e6, log=True, dynamic_range=4.0,
                     norm: str | None = None, noise_sigma: float | None = None, observed=None):
    """Draw ``ds[variable]`` with time in hours (vertical) and fractional offset (horizontal).

    Colour scales (``norm``; default ``"log"`` when ``log`` else ``"linear"``):

    ``"log"``
        log10(power/scale) for positive pixels (paper Fig. 3: populations divided by 1e6)
        over ``dynamic_range`` decades below the peak; observed pixels without power take the
        darkest colour (unobserved ones are grey, below).
    ``"asinh"``
        matplotlib's ``AsinhNorm``: linear within ±``noise_sigma`` (the noise stays visible
        as texture), logarithmic above (bright signal does not saturate), so a noisy
        spectrogram is not mostly black. Default linear width: the robust σ (1.4826 × MAD).
    ``"linear"``
        power itself.

    Pixels nothing was observed in — NaN in ``ds[variable]`` (an empty phase bin of a stack, a
    row below the horizon), or False in ``observed`` (same shape: a rest channel outside
    every observed band) — are masked and drawn in :data:`UNOBSERVED_COLOR`, with a legend
    entry, never in the colour of zero power. (In the log scale, zero power that *was*
    observed takes the darkest colour.)

    The title is wrapped to the axes width so it never runs into the colour-bar label; the
    colour bar's ticks are spaced so their labels never overlap (:func:`spread_ticks`).
    Returns ``path``.
    """
    import textwrap

    from matplotlib.colors import AsinhNorm, Normalize
    from matplotlib.ticker import FuncFormatter, NullLocator

    plt = _pyplot()
    p = np.asarray(ds[variable].values, float)
    unobserved = ~np.isfinite(p)
    if observed is not None:
        unobserved |= ~np.asarray(observed, bool)
        p = np.where(unobserved, np.nan, p)
    t_h = ds["time"].values / 3600.0
    f = ds["frequency"].values
    kind = norm or ("log" if log else "linear")
    units = unit_label(ds[variable].attrs.get("units", ""))
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    if kind == "log":
        with np.errstate(divide="ignore", invalid="ignore"):
            img = np.where(p > 0, np.log10(p / scale), -np.inf)
        label = f"log10({variable} / {scale:g})  [arbitrary units]"
        finite = img[np.isfinite(img)]
        vmax = float(finite.max()) if finite.size else 1.0
        cnorm = Normalize(vmin=vmax - dynamic_range, vmax=vmax)
        img = np.where(unobserved, np.nan, np.maximum(img, vmax - dynamic_range))  # observed zero: darkest
    elif kind == "asinh":
        img = p
        finite = p[np.isfinite(p)]
        if noise_sigma is None or not noise_sigma > 0:
            med = float(np.median(finite)) if finite.size else 0.0
            noise_sigma = 1.4826 * float(np.median(np.abs(finite - med))) if finite.size else 1.0
        width = noise_sigma if noise_sigma > 0 else (float(np.max(np.abs(finite))) * 1e-3 if finite.size else 1.0)
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        cnorm = AsinhNorm(linear_width=width or 1.0, vmin=lo, vmax=hi if hi > lo else lo + 1.0)
        label = f"{variable} [{units}]  (asinh scale, linear within ±{sci_label(float(f'{width:.3g}'))})"
    elif kind == "linear":
        img, cnorm = p, None
        label = f"{variable} [{units}]"
    else:
        raise ValueError(f"norm: must be 'log', 'asinh' or 'linear', got {norm!r}")
    dt, df = np.diff(t_h[:2]).item() if t_h.size > 1 else 1.0, np.diff(f[:2]).item()
    extent = [f[0] - df / 2, f[-1] + df / 2, t_h[-1] + dt / 2, t_h[0] - dt / 2]
    im = ax.imshow(np.ma.masked_invalid(img), aspect="auto", extent=extent, cmap=masked_cmap("inferno"),
                   interpolation="nearest", norm=cnorm)
    ax.set_xlabel("fractional frequency offset Δf/f0 (positive = blueshift)")
    ax.set_ylabel("time [h]")
    text = title or f"{ds.attrs.get('model', '')} model, tilt {ds.attrs.get('tilt_deg', 0):g}°"
    ax.set_title("\n".join(textwrap.wrap(text, 60)), fontsize=10)
    cb = fig.colorbar(im, ax=ax, label=label)
    if kind == "asinh":
        cb.set_ticks(spread_ticks(cnorm, cnorm.vmin, cnorm.vmax))
        cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: sci_label(v)))
        cb.ax.yaxis.set_minor_locator(NullLocator())
    if unobserved.any():
        add_unobserved_legend(ax)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
