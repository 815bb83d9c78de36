"""Harmonic response kernels K̃_lm,j(b) for any Doppler span b from one tabulation per latitude.

The spectrogram is linear in the map, P(t, u) = Σ a_lm e^{−imΩt} K_lm(u) (:mod:`workers.
inversion.kernels`; the closed form for the delta model at θ = 0 is paper Eq. 12). The
evidence scans of :mod:`.evidence` need the channel-integrated kernels of
:func:`workers.inversion.response_kernel` (beam, line width and channel integration included)
at many trial Doppler spans b; :class:`KernelFamily` evaluates them for any b at one
sub-observer latitude without rebuilding (method in its docstring), and :func:`_tone_matrix`
applies a Gaussian line width on a fixed tone grid.

Units: offsets fractional; kernels in the units of :func:`workers.inversion.response_kernel`.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr, roots_legendre

from ..grids import FrequencyGrid
from ..harmonics import legendre_table, lm_arrays


def _tone_matrix(edges, freqs: FrequencyGrid, line_sigma: float) -> np.ndarray:
    """Cell-averaged Gaussian line profile from tone cells ``edges`` to ``freqs`` channels.

    Row c, column j: the mean over tone cell c of Φ((e_{j+1} − u)/σ) − Φ((e_j − u)/σ), the
    formula of :func:`workers.inversion.kernels._tone_grid` on a fixed tone grid.
    """
    a = edges[:-1]
    h = float(edges[1] - edges[0])
    e = freqs.edges
    s = line_sigma

    def G(z):  # ∫ Φ dz
        return z * ndtr(z) + np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)

    cdf = (s / h) * (G((e[None, :] - a[:, None]) / s) - G((e[None, :] - a[:, None] - h) / s))
    M = np.diff(cdf, axis=1)
    M[np.abs(M) < 1e-16] = 0.0
    return M


_GL4 = roots_legendre(4)


class KernelFamily:
    """K̃_lm,j(b) for any Doppler span b at one sub-observer latitude, without rebuilding.

    The response of :func:`workers.inversion.response_kernel` sums, over thin beams ξ₀ and both
    limbs, integrals of f_lm(η) = Λ_lm(sin α(η)) e^{imχ_c(η)} over the generalised-latitude
    intervals that fall in each channel; f does not depend on b — only the map from η to
    |u| = b ρ cos η does. So the antiderivative A(η) = ∫_{−π/2}^{η} f is tabulated once per
    latitude (4-point Gauss–Legendre panels no wider than 0.2/l_max, cubic Hermite between
    panel ends with A' = f: relative error ≲ 1e-6), and for any b the channel integral is
    G(v_{j+1}) − G(v_j) with G(v) = A(π/2) − A(η(v)) + A(−η(v)) − A(−π/2), η(v) = arccos(v/bρ).
    A Gaussian line is applied by one fixed matrix from a tone grid spanning the band.
    The axis phase β is not included (K̃ in the kernel's notation, e^{imβ} undone).

    A rotating observer frame (Earth seen from the Moon) gives u = ±bρG cos(η ∓ δ)
    (:func:`workers.inversion.kernels.frame_doppler`): the caller passes b·G as b and δ to
    ``__call__``, and the table then spans η ∈ [−π/2 − margin, π/2 + margin] so that the
    shifted limits η′ ± δ stay inside it (|δ| ≤ ``margin``).

    Parameters
    ----------
    lmax : int
    lat : float
        Sub-observer latitude [rad] (s = sin lat; negative allowed).
    model : emission model
    freqs : FrequencyGrid
    n_beam : int, optional
        Beam nodes (as :func:`~workers.inversion.response_kernel`).
    tone_oversample : int
        Tone cells per min(channel, line σ) when a line width is applied.
    margin : float
        Extra η range [rad] tabulated on each side, the largest frame phase |δ| allowed in
        ``__call__`` (0: a fixed frame, the table of [−π/2, π/2] only).

    Notes
    -----
    Cost: tabulation O(n_beam l_max² · 60 l_max); each b O(n_beam l_max² n_edges).
    """

    def __init__(self, lmax: int, lat: float, model, freqs: FrequencyGrid, n_beam: int | None = None,
                 tone_oversample: int = 4, margin: float = 0.0):
        from ..inversion.kernels import _beam_nodes

        self.lmax, self.lat, self.freqs = int(lmax), float(lat), freqs
        s = math.sin(lat)
        kappa = math.sqrt(max(0.0, 1.0 - s * s))
        l, m = lm_arrays(self.lmax)
        self._rows = np.flatnonzero(m >= 0)
        self._mr = m[self._rows]
        self._pos = l * l + l + np.abs(m)  # slot → packed (l, |m|)
        self._rowpos = np.searchsorted(self._rows, self._pos)  # slot → row of the m ≥ 0 table
        if model.line_sigma > 0:
            h = min(freqs.step, model.line_sigma) / float(tone_oversample)
            pad = 6.0 * model.line_sigma + freqs.step
            n = int(math.ceil((freqs.end - freqs.start + 2 * pad) / h))
            self.edges = freqs.start - pad + h * np.arange(n + 1)
            self.M = _tone_matrix(self.edges, freqs, model.line_sigma)
        else:
            self.edges, self.M = freqs.edges, None
        xi0, gw = _beam_nodes(model, n_beam)
        self.margin = float(margin)
        width = math.pi + 2 * self.margin
        npan = int(math.ceil(width / (0.2 / max(self.lmax, 4))))
        hp = width / npan
        self._hp = hp
        bnd = -math.pi / 2 - self.margin + hp * np.arange(npan + 1)
        gx, gwt = _GL4
        inner = (bnd[:-1, None] + 0.5 * hp * (gx[None, :] + 1)).ravel()
        self._nodes = []
        for x0, g in zip(xi0, gw):
            rho = kappa * math.sqrt(max(0.0, 1.0 - x0 * x0))
            if rho <= 0 or g == 0:
                continue
            for sign in (1.0, -1.0):
                fb = self._f(bnd, s, x0, rho, sign)
                fi = self._f(inner, s, x0, rho, sign).reshape(fb.shape[0], npan, gx.size)
                panel = 0.5 * hp * (fi * gwt[None, None, :]).sum(2)
                A = np.concatenate([np.zeros((fb.shape[0], 1), complex), np.cumsum(panel, axis=1)], axis=1)
                # stored transposed, (panel edge, row): a gather of nodes copies whole rows
                self._nodes.append((rho, sign, g, np.ascontiguousarray(A.T), np.ascontiguousarray(fb.T)))

    def _f(self, eta, s, x0, rho, sign):
        sa = np.clip(s * x0 + rho * np.sin(eta), -1.0, 1.0)
        z = (x0 - s * sa) - 1j * sign * rho * np.cos(eta)
        z = z / np.where(np.abs(z) > 0, np.abs(z), 1.0)  # e^{iχ_c}
        lam = legendre_table(self.lmax, sa, negative_m=False)[self._rows]
        zp = np.empty((self.lmax + 1, z.size), complex)
        zp[0] = 1.0
        for k in range(1, self.lmax + 1):
            zp[k] = zp[k - 1] * z
        return lam * zp[self._mr]

    def _A(self, A, fb, eta):
        """Cubic Hermite interpolation of the tabulated antiderivative at ``eta``: shape
        (eta.size, rows), from the transposed tables ``A``, ``fb`` (panel edge, row)."""
        hp = self._hp
        x = (eta + math.pi / 2 + self.margin) / hp
        i = np.clip(np.floor(x).astype(int), 0, A.shape[0] - 2)
        t = (x - i)[:, None]
        t2, t3 = t * t, t * t * t
        h00, h10 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t
        h01, h11 = -2 * t3 + 3 * t2, t3 - t2
        return A[i] * h00 + fb[i] * (hp * h10) + A[i + 1] * h01 + fb[i + 1] * (hp * h11)

    def __call__(self, b: float, delta: float = 0.0):
        """(K_R, K_I), each (n_chan, (l_max+1)²), in the packed real-slot layout.

        ``b``: the Doppler span (times the frame's gain G); ``delta``: the frame's phase δ [rad]
        (class notes), |δ| ≤ ``margin``.
        """
        if abs(delta) > self.margin + 1e-12:
            raise ValueError(f"delta: |{delta!r}| rad exceeds the tabulated margin {self.margin!r} rad")
        ncell = self.edges.size - 1
        K = np.zeros((ncell, self._rows.size), complex)  # (cell, row): transposed
        n = self.edges.size
        G = np.empty((n, self._rows.size), complex)
        for rho, sign, g, A, fb in self._nodes:
            v = sign * self.edges / (b * rho)
            shift = sign * delta  # η = η′ ± δ: the limb's half-circle in the table's η
            if self.margin == 0.0:
                top, bot = A[-1], A[0]
            else:
                top, bot = self._A(A, fb, np.array([math.pi / 2 + shift, -math.pi / 2 + shift]))
            # beyond the track (v ≥ 1: η = 0) G is top − bot, behind it (v ≤ 0: η = π/2) 0;
            # only the edges in between need the interpolation
            G[v >= 1.0] = top - bot
            G[v <= 0.0] = 0.0
            act = np.flatnonzero((v > 0.0) & (v < 1.0))
            if act.size:
                eta = np.arccos(v[act])
                both = self._A(A, fb, np.concatenate([eta, -eta]) + shift if shift else
                               np.concatenate([eta, -eta]))  # one gather for ±η
                G[act] = (top - both[:act.size]) + (both[act.size:] - bot)
            K += g * sign * np.diff(G, axis=0)
        if self.M is not None:
            K = self.M.T @ K
        vals = K[:, self._rowpos]
        return np.ascontiguousarray(vals.real), np.ascontiguousarray(vals.imag)
