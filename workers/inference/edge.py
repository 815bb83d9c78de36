r"""The emission edge e = b cos β_obs, and its starting estimate (inference step 2).

The paper takes B "from the dynamic spectrum itself as the maximum frequency shift" (Sec. 3),
B ≡ f0 R Ω / c (introduced with paper Eq. 9). For a tilted axis the largest visible shift is
smaller than B. A point at latitude α crosses the limb ξ = 0 of the track
ξ = A cos χ + C, u = −b A sin χ (b = RΩ/c, A = cos α √(cos²θ cos²φ + sin²φ) = cos α κ,
C = s sin α, κ = √(1 − s²) = cos(sub-observer latitude)) at cos χ = −C/A, where

.. math:: |u| = b \sqrt{A^2 - C^2} = b \sqrt{\kappa^2 \cos^2\alpha - s^2 \sin^2\alpha} \le b\,\kappa,

with equality at α = 0; inside the horizon beam (0 ≤ ξ ≤ sin γ) |u| = b √(A² − (ξ − C)²) ≤ bA
≤ bκ as well. So the largest offset the observer can see is the *edge*

.. math:: e = b \cos\beta_{\rm obs},\qquad R = \frac{c\,e}{\Omega \cos\beta_{\rm obs}}
          = \frac{c\,B_{\rm Hz}}{f_0\,\Omega\,\cos\beta_{\rm obs}},

(β_obs the sub-observer latitude; B_Hz = e f0 the edge in Hz), the issue's formula. The
evidence (:mod:`.evidence`) is evaluated on (P, e, β_obs); :mod:`.driver` derives b and R.

:func:`edge_estimate`: the outermost channel whose time-averaged, ±u-folded power exceeds
5 σ — a starting value only, refined by the evidence. :func:`check_edge_resolved` refuses rows
whose channels do not resolve the edge (:class:`UnresolvedBand`).

Units: offsets fractional (u = Δf/f0).
"""
from __future__ import annotations

import math

import numpy as np

from .rows import RestFrameRows


def edge_estimate(rows: RestFrameRows, line_sigma: float = 0.0, nsigma: float = 5.0) -> float:
    """Starting value of the emission edge e = b cos β_obs (fractional offset; method step 2).

    The time-averaged spectrum m(u) = Σ_k w_k P(t_k, u)/Σ w_k is folded, f(v) = m(v) + m(−v),
    and the edge is the upper edge of the outermost channel with f > ``nsigma`` σ_f, less
    1.5 σ_line (a Gaussian line leaks that far past the edge at this threshold). σ_f is from
    the row σ (or, unknown, the scatter of f beyond the emission).
    """
    freqs = rows.freqs
    w = rows.weights
    m = (w[:, None] * np.asarray(rows.power, float)).sum(0) / w.sum()
    u = freqs.centers
    pos = u > 0
    v = u[pos]
    f = m[pos] + np.interp(-v, u, m)
    if rows.noise_sigma is not None:
        sig_f = math.sqrt(2.0 / w.sum())
    else:
        outer = f[v > 0.9 * v.max()]
        sig_f = 1.4826 * float(np.median(np.abs(outer - np.median(outer)))) if outer.size > 3 else 0.0
        sig_f = sig_f if sig_f > 0 else 1e-3 * float(np.max(np.abs(f)))
    hit = np.flatnonzero(f > nsigma * sig_f)
    if hit.size == 0:
        raise ValueError(f"power: no channel of the time-averaged spectrum exceeds {nsigma:g} sigma; no emission "
                         "edge (Doppler span) can be inferred")
    e = v[hit[-1]] + 0.5 * freqs.step - 1.5 * line_sigma
    return float(max(e, freqs.step))


class UnresolvedBand(ValueError):
    """The channels cannot resolve the emission edge (a usage error: the product, not the method)."""


def check_edge_resolved(rows: RestFrameRows, edge: float, lmax: int | None = None) -> None:
    """Refuse rows whose band cannot resolve the emission edge ``edge`` (from :func:`edge_estimate`).

    Three one-line refusals (:class:`UnresolvedBand`), in order:

    * the emission lies within one channel of zero offset on each side (the channel is at least
      as wide as the edge e = B cos β_obs): e, and so B and R = c e/(Ω cos β_obs), are not
      measured — the draws would run to negative spans;
    * the emission reaches the band's end: the edge is outside the band (the span and radius
      would only be lower bounds);
    * ``lmax`` given: fewer than l_max + 1 channels inside (−e, e) — the same guard as
      ``technomap invert`` at the recorded B (:meth:`workers.grids.FrequencyGrid.check_resolves`).
    """
    freqs = rows.freqs
    step = freqs.step
    top = min(freqs.end, -freqs.start)
    if edge < 1.5 * step:
        raise UnresolvedBand(
            f"channel_width: {step:.3g} (fractional) is as wide as the emission (its edge e <= {edge:.3g} lies in "
            f"the first channel from zero offset), so the Doppler span is not resolved; infer needs the emission "
            f"across >= 2 channels on each side (channel_width < e/2: more channels or a narrower band)")
    if edge > top - 0.5 * step:
        raise UnresolvedBand(
            f"edge_offset: the emission reaches the band's end (|df/f0| = {top:.3g}), so the Doppler span's edge "
            f"is outside the band; the band's half-span must exceed the emission edge (a wider band)")
    if lmax is not None:
        try:
            freqs.check_resolves(edge, lmax, "the emission edge (-e, e)")
        except ValueError as exc:
            raise UnresolvedBand(str(exc)) from None
