"""log p(d | P, e, β_obs): the regularized inversion's evidence as a planet likelihood (step 3).

:class:`EvidenceModel`: for trial (P, e, β_obs) the spectrogram model is
P(t_k, u_j) = Re Σ a_lm e^{−im(Ω t_k + χ_k)} sinc(mΩΔt/2) K̃_lm,j(s) — the map expansion of
paper Eq. 10 seen through the harmonic kernels (whose delta-model, θ = 0 closed form is paper
Eq. 12) — with the exact harmonic kernels of :func:`workers.inversion.response_kernel` (beam,
line width and channel integration included), evaluated for any b from one tabulation per
latitude (:class:`~.kernel_family.KernelFamily`), χ_k the known phase (0 for an unknown axis).
The data enter through sufficient statistics per trial period: Y = Φᵀ W d and G = Φᵀ W Φ with
Φ the 2l_max + 1 time functions {1, 2 Re E_μ, −2 Im E_μ} (:func:`_slot_maps` maps each real
slot to them); H = AᵀWA and AᵀWd are assembled from Y, G and K̃ without forming A (the
equations of :meth:`~workers.inversion.NormalEquations.add_block`, checked against it in the
tests), and :meth:`~workers.inversion.NormalEquations.solve` returns the log evidence [1]_ with
the map marginalised and τ² at its evidence maximum (prior slope fixed once, so the curves are
smooth; the mean brightness a_00 gets a flat prior, see :meth:`EvidenceModel.posterior`).
Kernels, Gram matrices and sufficient statistics are cached per trial value.
:meth:`~EvidenceModel.map_mean`, :meth:`~EvidenceModel.predict` (A x) and
:meth:`~EvidenceModel.adjoint` (Aᵀ W v) give the fitted map as an image, for the residual
calibration of :mod:`.calibration` (checked against ``add_block``'s H and r in the tests).

Units: SI and radians (period [s], edge fractional, tilt [rad]).

References
----------
.. [1] MacKay, D. J. C. (1992), "Bayesian interpolation", Neural Computation 4, 415 (evidence).
"""
from __future__ import annotations

import math

import numpy as np

from ..harmonics import lm_arrays
from ..inversion import NormalEquations
from .kernel_family import KernelFamily
from .rows import RestFrameRows

#: spacing [rad] of the (nearest) kernel nodes when the sub-observer latitude varies per row (known axis)
KERNEL_NODE_SPACING = math.radians(0.25)
#: node spacings of a rotating frame's Doppler gain G [1] and phase δ [rad] (Earth seen from the
#: Moon, :func:`workers.inversion.kernels.frame_doppler`): a row's node is within half a spacing,
#: which moves the edge by ≤ 1.25e-4 of b (0.03 channel of the Moon example) and a point's Doppler
#: by ≤ 2.5e-4 bρ
FRAME_GAIN_SPACING = 2.5e-4
FRAME_PHASE_SPACING = 5e-4
#: the η margin [rad] a rotating frame's kernel families tabulate (|δ| ≤ 0.03 for Earth–Moon)
FRAME_PHASE_MARGIN = 0.1


def _node_key(node):
    return tuple(round(x, 9) for x in node) if isinstance(node, tuple) else round(node, 9)


def _slot_maps(lmax):
    """(aR, aI, sI) of every packed real slot: c_R = φ[aR], c_I = sI·φ[aI] (module notes)."""
    l, m = lm_arrays(lmax)
    am = np.abs(m)
    # time functions: 0 → 1; 2μ−1 → 2 Re E_μ; 2μ → −2 Im E_μ
    c_idx, s_idx = 2 * am - 1, 2 * am
    aR = np.where(m == 0, 0, np.where(m > 0, c_idx, s_idx))
    aI = np.where(m == 0, 0, np.where(m > 0, s_idx, c_idx))
    sI = np.where(m == 0, 0.0, np.where(m > 0, 1.0, -1.0))
    return aR, aI, sI, l * l + l + am


class EvidenceModel:
    """log p(d | P, e, β_obs): the regularized inversion's evidence as a planet likelihood.

    Parameters
    ----------
    rows : RestFrameRows
    model : emission model
        Beam and line width of the transmitters (assumed known).
    lmax : int
        Degree of the marginalised map.
    prior_slope : float or "auto"
        Prior shape (l+1)^(−p) of :meth:`NormalEquations.solve`; fix it (``select_prior_slope``)
        before scanning so the evidence curves are smooth.
    n_beam : int, optional
        Beam nodes of the kernels (default as :func:`~workers.inversion.response_kernel`).

    Notes
    -----
    Cost per trial period: O(n (2l_max+1) n_chan) for the sufficient statistics (cached);
    per trial (e, β_obs): one :class:`KernelFamily` evaluation (a tabulation per new
    latitude), the assembly O(n_chan (l_max+1)⁴) and the solve (an eigendecomposition of
    H, O((l_max+1)⁶) when trial periods couple the harmonics). Measured (benchmarks/
    bench_infer.py, 9000 rows × 200 channels): 29 ms at l_max 10, 164 ms at l_max 20, against
    108 ms and 1.06 s for response_kernel + add_block + solve.
    """

    def __init__(self, rows: RestFrameRows, model, lmax: int, prior_slope="auto", n_beam: int | None = None):
        self.rows, self.model, self.lmax = rows, model, int(lmax)
        self.n_beam = n_beam
        self.prior_slope = prior_slope
        self._aR, self._aI, self._sI, self._pos = _slot_maps(self.lmax)
        self._w = rows.weights
        self._d = np.asarray(rows.power, float)
        self._t = np.asarray(rows.time, float)
        self._dWd = float(np.sum(self._w[:, None] * self._d ** 2))
        self._ndata = int(self._d.size)
        self._kcache: dict = {}
        self._gcache: dict = {}
        self._fcache: dict = {}
        self._scache: dict = {}
        self.n_evaluations = 0
        self._chi = np.zeros(rows.n) if rows.known_phase is None else np.asarray(rows.known_phase, float)
        if rows.axis_known:
            az, th = np.asarray(rows.azimuth, float), np.asarray(rows.tilt, float)
            self._lat = np.arcsin(np.sin(th) * np.cos(az))
            self._chi = self._chi + np.arctan2(np.sin(az), np.cos(th) * np.cos(az))  # β(θ_k, φ_k)
        self._gain = self._delta = None
        if rows.axis_known and rows.frame_ratio is not None and np.any(rows.frame_ratio):
            # a rotating frame: u = ±bρG cos(η ∓ δ) per row (the range rate, workers.geometry.track)
            from ..inversion.kernels import frame_gain_phase

            self._gain, self._delta = frame_gain_phase(rows.tilt, rows.azimuth, rows.frame_ratio)

    def share_kernels(self, cache: dict) -> None:
        """Use ``cache`` (a dict, filled on first use) for the kernel families, kernels and their
        channel Gram matrices: they depend only on (l_max, channels, emission model, b, latitude),
        not on the data, so models of replicate rows on the same channels share them."""
        key = (self.lmax, self.rows.freqs, repr(self.model), self.n_beam)
        if cache.get("key", key) != key:
            cache.clear()
        cache["key"] = key
        self._fcache = cache.setdefault("families", {})
        self._kcache = cache.setdefault("kernels", {})
        self._gcache = cache.setdefault("grams", {})

    # geometry -------------------------------------------------------------------------
    def sub_observer_latitude(self, tilt: float) -> np.ndarray:
        """Per-row sub-observer latitude [rad]: θ for an unknown axis, asin(sin θ_k cos φ_k) if known."""
        if self.rows.axis_known:
            return self._lat
        return np.full(self.rows.n, float(tilt))

    def kappa(self, tilt: float) -> float:
        """Weighted mean of cos(sub-observer latitude): edge e = b κ̄. In a rotating frame the
        largest offset of a row is bG cos(lat), and κ̄ is the weighted mean of G cos(lat)."""
        c = np.cos(self.sub_observer_latitude(tilt))
        if self._gain is not None:
            c = c * self._gain
        return float(np.sum(self._w * c) / self._w.sum())

    # kernels --------------------------------------------------------------------------
    def _kernel(self, b: float, node):
        """(K_R, K_I), each (n_chan, n), of K̃_lm(u) at ``node``: a sub-observer latitude, or in a
        rotating frame a tuple (latitude, G, δ) (the kernel at b·G, phase δ)."""
        lat_node, gain, delta = node if isinstance(node, tuple) else (node, 1.0, 0.0)
        margin = FRAME_PHASE_MARGIN if isinstance(node, tuple) else 0.0
        key = (round(b / self.rows.freqs.step, 9), _node_key(node))
        K = self._kcache.get(key)
        if K is None:
            fkey = round(lat_node, 9) if not margin else (round(lat_node, 9), margin)
            fam = self._fcache.get(fkey)
            if fam is None:
                fam = KernelFamily(self.lmax, lat_node, self.model, self.rows.freqs, n_beam=self.n_beam,
                                   margin=margin)
                if len(self._fcache) > 128:
                    self._fcache.clear()
                self._fcache[fkey] = fam
            K = fam(b) if not margin else fam(b * gain, delta)
            if len(self._kcache) > 256:
                self._kcache.clear()
                self._gcache.clear()
            self._kcache[key] = K
        return K

    def _grams(self, b, na, nb):
        """Channel Gram matrices (K_Rᵀ K'_R, K_Rᵀ K'_I, K_Iᵀ K'_R, K_Iᵀ K'_I) of two kernel nodes."""
        key = (round(b / self.rows.freqs.step, 9), _node_key(na), _node_key(nb))
        g = self._gcache.get(key)
        if g is None:
            (KR, KI), (LR, LI) = self._kernel(b, na), self._kernel(b, nb)
            g = (KR.T @ LR, KR.T @ LI, KI.T @ LR, KI.T @ LI)
            self._gcache[key] = g
        return g

    def _segments(self, tilt):
        """Rows sharing a kernel: [(node latitude, rows or None)]; one exact node for a fixed axis,
        nearest nodes every :data:`KERNEL_NODE_SPACING` when the geometry varies per row, and in a
        rotating frame nodes (latitude, G, δ) with :data:`FRAME_GAIN_SPACING`, :data:`FRAME_PHASE_SPACING`
        (:meth:`_frame_segments`; the Moon example: 61 nodes for 1863 rows, one per latitude)."""
        lat = self.sub_observer_latitude(tilt)
        if self._gain is not None:
            return self._frame_segments(lat)
        if not self.rows.axis_known or np.ptp(lat) < 1e-12:
            return [(float(lat[0]), None)]
        node = np.rint(lat / KERNEL_NODE_SPACING).astype(int)
        return [(k * KERNEL_NODE_SPACING, np.flatnonzero(node == k)) for k in np.unique(node)]

    def _frame_segments(self, lat):
        """Nodes (latitude, G, δ) of a rotating frame: per latitude node one (G, δ) at the middle of
        its rows' range when that spans ≤ one spacing, else the nearest multiples of the spacings;
        either way every row's G and δ are within half a spacing of its node's."""
        node = np.rint(lat / KERNEL_NODE_SPACING).astype(int)
        out = []
        for k in np.unique(node):
            sel = np.flatnonzero(node == k)
            g, d = self._gain[sel], self._delta[sel]
            if np.ptp(g) <= FRAME_GAIN_SPACING and np.ptp(d) <= FRAME_PHASE_SPACING:
                parts = [(sel, 0.5 * (g.min() + g.max()), 0.5 * (d.min() + d.max()))]
            else:
                idx = np.stack([np.rint(g / FRAME_GAIN_SPACING), np.rint(d / FRAME_PHASE_SPACING)], axis=1)
                keys, inv = np.unique(idx.astype(int), axis=0, return_inverse=True)
                parts = [(sel[inv.ravel() == i], q[0] * FRAME_GAIN_SPACING, q[1] * FRAME_PHASE_SPACING)
                         for i, q in enumerate(keys)]
            out += [((k * KERNEL_NODE_SPACING, float(gg), float(dd)), rows) for rows, gg, dd in parts]
        return out

    # sufficient statistics --------------------------------------------------------------
    def _phi(self, omega):
        """Time functions Φ (n, 2 l_max + 1) at Ω = ``omega`` (module notes)."""
        L = self.lmax
        mu = np.arange(1, L + 1)
        ph = omega * self._t + self._chi
        sinc = np.sinc(mu * omega * self.rows.step / (2 * math.pi))
        E = np.exp(-1j * ph[:, None] * mu[None, :]) * sinc[None, :]
        Phi = np.empty((self.rows.n, 2 * L + 1))
        Phi[:, 0] = 1.0
        Phi[:, 1::2] = 2 * E.real
        Phi[:, 2::2] = -2 * E.imag
        return Phi

    def _stats(self, omega, segments):
        """Per segment: G = Φᵀ W Φ and Y = Φᵀ W d of the time functions Φ (module notes)."""
        S = self._scache.get(omega)
        if S is None:
            Phi = self._phi(omega)
            S = []
            for _, sel in segments:
                Pg = Phi if sel is None else Phi[sel]
                wg = self._w if sel is None else self._w[sel]
                dg = self._d if sel is None else self._d[sel]
                PW = Pg * wg[:, None]
                S.append((PW.T @ Pg, PW.T @ dg))
            if len(self._scache) > 64:
                self._scache.clear()
            self._scache[omega] = S
        return S

    def _assemble(self, G, grams):
        aR, aI, sI = self._aR, self._aI, self._sI
        RR, RI, IR, II = grams
        return (G[np.ix_(aR, aR)] * RR
                + G[np.ix_(aR, aI)] * sI[None, :] * RI
                + G[np.ix_(aI, aR)] * sI[:, None] * IR
                + G[np.ix_(aI, aI)] * (sI[:, None] * sI[None, :]) * II)

    def _project(self, Y, b, node):
        KR, KI = self._kernel(b, node)
        return np.einsum("pj,jp->p", Y[self._aR], KR) + self._sI * np.einsum("pj,jp->p", Y[self._aI], KI)

    def normal_equations(self, period: float, edge: float, tilt: float) -> NormalEquations:
        """Normal equations of the map at trial (P [s], edge e [1], tilt θ [rad])."""
        omega = 2 * math.pi / period
        b = edge / self.kappa(tilt)
        segs = self._segments(tilt)
        n = self._aR.size
        H = np.zeros((n, n))
        rhs = np.zeros(n)
        for (node, _), (G, Y) in zip(segs, self._stats(omega, segs)):
            H += self._assemble(G, self._grams(b, node, node))
            rhs += self._project(Y, b, node)
        return NormalEquations(self.lmax, 0.5 * (H + H.T), rhs, self._dWd, self._ndata,
                               self.rows.noise_sigma is not None, False)

    def posterior(self, period, edge, tilt):
        """Map posterior (:class:`~workers.inversion.Posterior`) and log evidence at a trial point.

        Returns ``(posterior, log_evidence)``. The mean intensity a_00 gets a flat prior: it is
        eliminated from the normal equations (Schur complement, which leaves its slot with no
        data so :meth:`NormalEquations.solve` gives it no weight) and its Gaussian integral
        −½ ln(β H_00) is added to the evidence (β = 1/noise_scale²). A zero-mean prior on the
        mean brightness would otherwise tie τ² to it and make the Occam factor, not the data,
        pick the axis. Returns log evidence −inf where the kernels vanish (no emission in band).
        """
        self.n_evaluations += 1
        ne = self.normal_equations(period, edge, tilt)
        H, r = ne.H, ne.rhs
        h00 = H[0, 0]
        if not h00 > 0:
            return None, -math.inf
        h = H[:, 0].copy()
        ne.H = H - np.outer(h, h) / h00
        ne.H[0, :] = ne.H[:, 0] = 0.0
        ne.rhs = r - h * (r[0] / h00)
        ne.rhs[0] = 0.0
        ne.dWd = max(ne.dWd - r[0] ** 2 / h00, 1e-300)
        try:
            post = ne.solve(self.prior_slope)
        except ValueError:  # the data constrain no mode
            return None, -math.inf
        return post, float(post.log_evidence - 0.5 * math.log(h00 / post.noise_scale ** 2))

    def log_evidence(self, period, edge, tilt) -> float:
        """log evidence at trial (P [s], e [1], θ [rad]); constant terms dropped."""
        return self.posterior(period, edge, tilt)[1]

    # the fitted map as an image (for the residual calibration of :mod:`.calibration`) -----------
    def map_mean(self, period, edge, tilt) -> np.ndarray | None:
        """Posterior-mean map x̂ (packed real slots, a_00 included) at a trial point, or None."""
        ne = self.normal_equations(period, edge, tilt)
        post, _ = self.posterior(period, edge, tilt)
        if post is None:
            return None
        x = np.array(post.mean, float)
        x[0] = (ne.rhs[0] - ne.H[0, 1:] @ x[1:]) / ne.H[0, 0]  # the flat-prior mean brightness
        return x

    def predict(self, period, edge, tilt, x) -> np.ndarray:
        """Model image A(P, e, β) x, shape (n_rows, n_chan), for packed real slots ``x``."""
        b = edge / self.kappa(tilt)
        Phi = self._phi(2 * math.pi / period)
        out = np.zeros((self.rows.n, self.rows.freqs.n))
        for node, sel in self._segments(tilt):
            KR, KI = self._kernel(b, node)
            Pg = Phi if sel is None else Phi[sel]
            img = Pg[:, self._aR] @ (x[:, None] * KR.T) + Pg[:, self._aI] @ ((self._sI * x)[:, None] * KI.T)
            if sel is None:
                out = img
            else:
                out[sel] = img
        return out

    def adjoint(self, period, edge, tilt, image) -> np.ndarray:
        """Aᵀ W v of an image v (n_rows, n_chan): the right-hand side it would give as data."""
        b = edge / self.kappa(tilt)
        Phi = self._phi(2 * math.pi / period)
        v = np.asarray(image, float) * self._w[:, None]
        out = np.zeros(self._aR.size)
        for node, sel in self._segments(tilt):
            Pg, vg = (Phi, v) if sel is None else (Phi[sel], v[sel])
            out += self._project(Pg.T @ vg, b, node)
        return out


    def select_prior_slope(self, period, edge, tilt) -> float:
        """Choose the prior slope by evidence at one point and keep it fixed afterwards."""
        self.prior_slope = "auto"
        post, _ = self.posterior(period, edge, tilt)
        self.prior_slope = float(post.prior_slope) if post is not None else 2.0
        return self.prior_slope
