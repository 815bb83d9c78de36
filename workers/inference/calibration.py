r"""Structure above l_max in the planet likelihood: a sandwich calibration from the residuals.

Why. :class:`~.evidence.EvidenceModel` marginalises a map of degree ≤ l_max and treats
everything else in the data as white noise of the recorded σ. A real map (cities: point
sources) has power at every l. At high SNR that structure dominates the residual, and it is
*not* white: it is coherent over many channels and time bins, and repeats every rotation. The
evidence then moves by thousands of units between trial points, so its curvature gives
intervals 3–30× too narrow, and its cusps make secondary peaks (issue 14).

Model. Treat the residual structure as a zero-mean random field r(t, u) whose covariance is
estimated from the data's own residual at the maximum (noise plus structure above l_max). For
a parameter θ the estimate's spread under that field is the *sandwich* H_θ⁻¹ J_θ H_θ⁻¹ of
misspecified likelihoods [1]_, where H_θ = xᵀ W x is the curvature the white-noise evidence
uses and J_θ = Σ_{ij} x_i x_j w_i^{1/2} w_j^{1/2} C(i − j) the variance of the score under the
field, with x = ∂μ/∂θ the model's derivative *projected off* what the map can absorb (the
efficient score: the map is marginalised, so only the part of ∂μ/∂θ no map of degree ≤ l_max
reproduces carries information on θ). With the residual's (biased, hence positive
semi-definite) autocovariance Ĉ(k) = Σ_i R_i R_{i+k} / N of the whitened residual R = w^{1/2} r
on the (time, channel) lattice,

.. math:: T_\theta = \frac{J_\theta}{H_\theta} = \frac{\sum_f |\hat X(f)|^2\,|\hat R(f)|^2}
          {N \sum_f |\hat X(f)|^2},

(X = w^{1/2} x; hats: 2-D FFTs zero-padded to twice the lattice, so the correlations are
linear, not circular; N pixels). The field is *locally* stationary: its variance differs
between channels (structure piles up near the limb, where the edge template lives too), so
C_ij = s_i s_j ρ(i − j) with s² the residual's mean square per channel, and the formula is
applied to R/s and X·s. The periodogram |R̂|² is averaged over :data:`SMOOTHING_BINS` channel
frequencies (a lag window: one residual's periodogram scatters by 100 % per bin) but not
along time: a residual that repeats every rotation has sharp harmonic lines in time
frequency, exactly where the templates' power is, and smoothing them away would hide it. For a white residual of the recorded σ, E|R̂(f)|² = N and
T = 1: the evidence is used as it is. Otherwise log Z(θ)/T_θ is the calibrated log
likelihood of θ: its curvature is the sandwich's, and the fine structure that the unmodelled
field puts into log Z shrinks by the same factor. T is floored at 1 (the calibration never
narrows an interval). The lattice keeps lags of a full rotation and more, so a residual that
repeats every rotation is counted with its true coherence: it moves the inclination and the
edge coherently (large T) but hardly the period, whose efficient score (t − t̄)·∂μ/∂φ sums to
nothing over repeated rotations.

How sure is T. J_θ is estimated from one residual, and the structure above l_max that sets it
is concentrated on the few time-frequency lines where the template's power is (harmonics of
the rotation) — so T rests on few effective degrees of freedom: Satterthwaite's
ν = 2 (Σ c)² / Σ c² over the independent ordinates of c(f) = |X̂(f)|² S(f) (:func:`sandwich_terms`;
measured 8–170 on the city-map injections of ``tests/test_infer.py``, white noise ≫ 100).
Treating T as a scaled-inverse-χ²_ν estimate of the true ratio and marginalising it turns the
calibrated likelihood exp(ΔlogZ/T) into a Student-t kernel (1 − 2ΔlogZ/(Tν))^(−(ν+1)/2)
(:func:`~.driver._student`): intervals widen where T is uncertain and are unchanged in the
white-noise limit. What it cannot do: the field is treated as zero-mean, but point-like
sources near the limb bias the emission edge *one way* (inward, 0.3–0.8 channel at SNR 100
for the city map at l_max 5: mean edge pull −4.9), which no variance term removes.

This is the "empirically calibrated noise inflation" option of issue 14; the "C_l × kernels"
option (fitting an internal l_max ≈ 2.4 l_max as :mod:`workers.inversion` does) costs
O((2.4 l_max)⁶) per trial point when trial periods couple the harmonics — ~10 s at l_max 20 —
and still leaves point sources above it. Measured effect: ``benchmarks/bench_infer.py``.

Units: the temperatures are dimensionless; parameters SI/radians as in :mod:`.evidence`.

References
----------
.. [1] White, H. (1982), "Maximum likelihood estimation of misspecified models",
   Econometrica 50, 1 (the sandwich covariance).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.fft import next_fast_len, rfft2


#: periodogram smoothing [padded channel-frequency bins]: 9 padded bins ≈ 4.5 independent ones
SMOOTHING_BINS = 9
#: padded ordinates per independent one (×2 zero-padding in time and in channel)
PADDING_DOF = 4.0


def _lattice_index(rows):
    t = np.asarray(rows.time, float)
    idx = np.rint((t - t.min()) / rows.step).astype(np.int64)
    return idx, int(idx.max()) + 1


def _power2(img, idx, n_t):
    """|FFT|² (rfft half) of an image placed on the time lattice (zeros in gaps), zero-padded ×2."""
    lat = np.zeros((n_t, img.shape[1]))
    lat[idx] = img
    shape = (next_fast_len(2 * n_t), next_fast_len(2 * img.shape[1]))
    F = rfft2(lat, s=shape)
    return F.real ** 2 + F.imag ** 2


def _smooth_periodogram(p, width=SMOOTHING_BINS):
    """Box average of a periodogram over ``width`` (padded) channel-frequency bins (module notes)."""
    from scipy.ndimage import uniform_filter

    return uniform_filter(p, size=(1, width), mode=("wrap", "reflect"))


def _half_weights(n_cols, n_full):
    """Multiplicity of each rfft column in the full spectrum (Hermitian symmetry)."""
    w = np.full(n_cols, 2.0)
    w[0] = 1.0
    if n_full % 2 == 0:
        w[-1] = 1.0
    return w


def temperature(residual, templates, rows) -> dict:
    """Sandwich temperatures T_θ ≥ 1 (module notes) of whitened-residual ``residual``.

    Parameters
    ----------
    residual : ndarray (n_rows, n_chan)
        d − A x̂ at the maximum [power units].
    templates : dict name → ndarray (n_rows, n_chan)
        Efficient-score templates ∂μ/∂θ (projected off the map's span) [power units per θ unit].
    rows : RestFrameRows
        For the weights and the time lattice.

    Returns
    -------
    dict name → float
    """
    return {k: t for k, (t, _) in sandwich_terms(residual, templates, rows).items()}


def sandwich_terms(residual, templates, rows) -> dict:
    """(T_θ, ν_θ) per template: the temperature of :func:`temperature` and the effective degrees
    of freedom of the score variance it rests on (module notes, "How sure is T").

    ν is Satterthwaite's: J_θ is a sum over (padded) frequency ordinates of c_f = |X̂(f)|² S(f)
    (S the smoothed residual periodogram), each independent complex ordinate contributing an
    exponential (2-dof) variable, so ν = 2 (Σ c)² / Σ c², divided by the 4 of the ×2 padding
    in both axes (padded ordinates are not independent). A white residual spreads J over all
    ordinates (ν ≫ 1, the Gaussian limit); structure that repeats every rotation concentrates
    it on a few harmonic lines (ν of a few). ν = inf where T is the floor 1 (no calibration).
    """
    sw = np.sqrt(rows.weights)[:, None]
    idx, n_t = _lattice_index(rows)
    R = np.asarray(residual, float) * sw
    s_c = np.sqrt(np.mean(R * R, axis=0))  # residual rms per channel [recorded σ]
    s_c = np.where(s_c > 0, s_c, 1.0)
    R2 = _smooth_periodogram(_power2(R / s_c[None, :], idx, n_t))
    wf = _half_weights(R2.shape[1], next_fast_len(2 * residual.shape[1]))[None, :]
    N = residual.size
    out = {}
    for name, x in templates.items():
        X = np.asarray(x, float) * sw
        c = _power2(X * s_c[None, :], idx, n_t) * R2
        den = float(np.sum(wf * _power2(X, idx, n_t)))
        t = float(np.sum(wf * c)) / (N * den) if den > 0 else 1.0
        if not (math.isfinite(t) and t > 1.0):
            out[name] = (1.0, math.inf)
            continue
        half = 0.5 * wf  # each ordinate's share of an independent conjugate pair
        nu = 2.0 * float(np.sum(half * c)) ** 2 / float(np.sum(half * c * c)) / PADDING_DOF
        out[name] = (t, nu)
    return out


def efficient_template(ev, point, direction, h, x=None, fit=None):
    """Projected ∂μ/∂θ at ``point`` = (P, e, β): central difference along ``direction`` (a 3-vector
    of parameter steps per unit θ) with step ``h``, the map held at its posterior mean ``x``, minus
    its regularized map fit ``fit`` (the part a map of degree ≤ l_max absorbs; default
    :func:`_map_fitter`). Returns the image, or None where no map could be fitted."""
    x = ev.map_mean(*point) if x is None else x
    if x is None:
        return None
    fit = _map_fitter(ev, point) if fit is None else fit
    p = np.asarray(point, float)
    d = np.asarray(direction, float)
    v = (ev.predict(*(p + h * d), x) - ev.predict(*(p - h * d), x)) / (2 * h)
    return v - ev.predict(*point, fit(v))


def _map_fitter(ev, point):
    """image → posterior-mean map of that image taken as data (same prior; flat-prior a_00)."""
    ne = ev.normal_equations(*point)
    post, _ = ev.posterior(*point)
    beta = 1.0 / post.noise_scale ** 2
    prec = 1.0 / np.asarray(post.prior_var, float)
    prec[0] = 0.0
    inv = np.linalg.pinv(beta * ne.H + np.diag(prec), rcond=1e-12, hermitian=True)
    return lambda image: inv @ (beta * ev.adjoint(*point, image))


def residual_temperatures(ev, point, steps) -> dict:
    """T for ``rotation_period``, ``edge_offset`` and the inclination profile ``tilt`` at ``point``.

    ``steps``: name → (direction 3-vector, step h). The ``tilt`` direction should follow the
    profile ridge (dê/dβ in its edge component), the others are conditional.
    """
    x = ev.map_mean(*point)
    if x is None:
        return {k: 1.0 for k in steps}
    residual = np.asarray(ev.rows.power, float) - ev.predict(*point, x)
    fit = _map_fitter(ev, point)
    temps = {}
    templates = {}
    for name, (direction, h) in steps.items():
        v = efficient_template(ev, point, direction, h, x, fit)
        if v is None or not np.any(v):
            temps[name] = (1.0, math.inf)
        else:
            templates[name] = v
    temps.update(sandwich_terms(residual, templates, ev.rows))
    return temps
